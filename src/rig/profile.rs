//! The rig profile file: a TOML file that names the rig's DBC and maps the
//! signals the nodes exchange onto its messages.
//!
//! ```toml
//! dbc = "my_ecu.dbc"            # relative to this file
//! bitrate_bps = 500000          # optional, for bus-load figures (500 kbit/s)
//! data_bitrate_bps = 2000000    # optional, the CAN FD data phase (2 Mbit/s)
//! [signals]                     # our name = message, signal, unit of the DBC value
//! wheel_speed_fl = { message = "WHEEL_SPEEDS", signal = "WS_FL", unit = "km/h" }
//! [e2e.WHEEL_SPEEDS]            # optional: none, counter, or crc8-j1850
//! profile = "crc8-j1850"
//! crc = "WS_CRC"
//! counter = "WS_ALIVE"
//! data_id = 0x1234
//! [cycle_ms]                    # optional overrides of GenMsgCycleTime
//! WHEEL_SPEEDS = 10
//! ```

use super::{E2eMap, E2eProfile, Mapping, Rig, RigError, Sig, SignalMap, SIGNALS};
use crate::can::plan::Plan;
use crate::input::{self, InputError};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Largest DBC read, in bytes (a whole vehicle's DBC is a few MiB).
pub const MAX_DBC_BYTES: u64 = 16 << 20;

/// Bus bit rate when a profile gives none.
pub const DEFAULT_BITRATE_BPS: u32 = 500_000;

/// CAN FD data-phase bit rate when a profile gives none.
pub const DEFAULT_DATA_BITRATE_BPS: u32 = 2_000_000;

/// Allowed bit rates: 10 kbit/s to 8 Mbit/s (a CAN FD data phase).
pub const BITRATE_RANGE_BPS: (u32, u32) = (10_000, 8_000_000);

/// Allowed cycle times, ms.
pub const CYCLE_RANGE_MS: (u32, u32) = (1, 10_000);

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    dbc: String,
    bitrate_bps: Option<i64>,
    data_bitrate_bps: Option<i64>,
    #[serde(default)]
    signals: BTreeMap<String, SigEntry>,
    #[serde(default)]
    e2e: BTreeMap<String, E2eEntry>,
    #[serde(default)]
    cycle_ms: BTreeMap<String, i64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SigEntry {
    message: String,
    signal: String,
    unit: Option<String>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct E2eEntry {
    profile: String,
    crc: Option<String>,
    counter: Option<String>,
    data_id: Option<i64>,
}

/// A profile file, read and checked for syntax and ranges, with its DBC
/// compiled; [`Rig::compile`] then checks the mapping against the DBC.
#[derive(Debug, Clone)]
pub struct Profile {
    /// The profile file.
    pub path: PathBuf,
    /// The DBC it names, resolved against the profile's directory.
    pub dbc_path: PathBuf,
    /// The DBC, compiled.
    pub plan: Plan,
    /// The mapping.
    pub mapping: Mapping,
}

fn bad(path: &Path, line: usize, key: impl Into<String>, problem: impl Into<String>) -> RigError {
    RigError::Profile { path: path.into(), line, key: key.into(), problem: problem.into() }
}

/// The line of a key of the profile (0 when it is not written).
type LineOf<'a> = &'a dyn Fn(&str) -> usize;

impl Profile {
    /// Reads a profile and its DBC.
    pub fn read(path: &Path) -> Result<Self, RigError> {
        let toml: input::TomlFile<File> = input::read_toml(path)?;
        let line = |key: &str| toml.line(key);
        let file = &toml.value;
        let bitrate_bps = bitrate_of(file.bitrate_bps, DEFAULT_BITRATE_BPS, "bitrate_bps", path, &line)?;
        let data_bitrate_bps = bitrate_of(
            file.data_bitrate_bps,
            DEFAULT_DATA_BITRATE_BPS.max(bitrate_bps),
            "data_bitrate_bps",
            path,
            &line,
        )?;
        if data_bitrate_bps < bitrate_bps {
            return Err(bad(
                path,
                line("data_bitrate_bps"),
                "data_bitrate_bps",
                format!("{data_bitrate_bps} bit/s is below the nominal bitrate_bps {bitrate_bps}: the CAN FD data phase is at least as fast"),
            ));
        }
        let mapping = Mapping {
            signals: signals_of(file, path, &line)?,
            e2e: e2e_of(file, path, &line)?,
            cycle_ms: cycles_of(file, path, &line)?,
            bitrate_bps,
            data_bitrate_bps,
        };
        let dbc_path = path.parent().unwrap_or(Path::new(".")).join(&file.dbc);
        let dbc_text = input::read_text_limited(&dbc_path, MAX_DBC_BYTES).map_err(|e| match e {
            InputError::Io { source, .. } => bad(path, line("dbc"), "dbc", format!("{}: {source}", dbc_path.display())),
            other => RigError::Input(other),
        })?;
        let plan = Plan::from_dbc(&dbc_text, &dbc_path.display().to_string())?;
        Ok(Self { path: path.into(), dbc_path, plan, mapping })
    }

    /// Compiles the profile; `wheel_radius_m` converts wheel surface speeds
    /// to angular speed.
    pub fn compile(self, wheel_radius_m: f64) -> Result<Rig, RigError> {
        Rig::compile(self.plan, &self.mapping, wheel_radius_m, &self.path)
    }
}

fn bitrate_of(value: Option<i64>, default: u32, key: &str, path: &Path, line: LineOf) -> Result<u32, RigError> {
    let Some(b) = value else { return Ok(default) };
    u32::try_from(b).ok().filter(|b| (BITRATE_RANGE_BPS.0..=BITRATE_RANGE_BPS.1).contains(b)).ok_or_else(|| {
        let (lo, hi) = BITRATE_RANGE_BPS;
        bad(path, line(key), key, format!("{b} is outside {lo} to {hi} bit/s"))
    })
}

fn signals_of(file: &File, path: &Path, line: LineOf) -> Result<Vec<SignalMap>, RigError> {
    let mut signals = Vec::with_capacity(file.signals.len());
    for (key, e) in &file.signals {
        let k = format!("signals.{key}");
        let sig = Sig::by_key(key)
            .ok_or_else(|| bad(path, line(&k), &k, "not a signal the nodes exchange (docs/can.md lists them)"))?;
        let (message, signal, unit) = (e.message.clone(), e.signal.clone(), e.unit.clone());
        signals.push(SignalMap { sig, message, signal, unit, line: line(&k) });
    }
    Ok(signals)
}

fn e2e_of(file: &File, path: &Path, line: LineOf) -> Result<Vec<E2eMap>, RigError> {
    let mut e2e = Vec::with_capacity(file.e2e.len());
    for (message, e) in &file.e2e {
        let k = format!("e2e.{message}");
        let field = |f: &str| (line(&format!("{k}.{f}")), format!("{k}.{f}"));
        let profile = match e.profile.as_str() {
            "none" => None,
            "counter" => Some(E2eProfile::Counter),
            "crc8-j1850" => Some(E2eProfile::Crc8J1850),
            other => {
                let (l, key) = field("profile");
                return Err(bad(path, l, key, format!("\"{other}\": one of none, counter, crc8-j1850")));
            }
        };
        let data_id = match e.data_id {
            None if profile == Some(E2eProfile::Crc8J1850) => {
                return Err(bad(path, line(&k), format!("{k}.data_id"), "required by crc8-j1850 (0 to 65535)"))
            }
            None => 0,
            Some(d) => u16::try_from(d).map_err(|_| {
                let (l, key) = field("data_id");
                bad(path, l, key, format!("{d} is outside 0 to 65535"))
            })?,
        };
        let (crc, counter) = (e.crc.clone(), e.counter.clone());
        e2e.push(E2eMap { message: message.clone(), profile, crc, counter, data_id, line: line(&k) });
    }
    Ok(e2e)
}

fn cycles_of(file: &File, path: &Path, line: LineOf) -> Result<Vec<(String, u32, usize)>, RigError> {
    let mut cycle_ms = Vec::with_capacity(file.cycle_ms.len());
    for (message, ms) in &file.cycle_ms {
        let k = format!("cycle_ms.{message}");
        let (lo, hi) = CYCLE_RANGE_MS;
        let v = u32::try_from(*ms)
            .ok()
            .filter(|v| (lo..=hi).contains(v))
            .ok_or_else(|| bad(path, line(&k), &k, format!("{ms} is outside {lo} to {hi} ms")))?;
        cycle_ms.push((message.clone(), v, line(&k)));
    }
    Ok(cycle_ms)
}

/// Reads and compiles a profile.
pub fn load(path: &Path, wheel_radius_m: f64) -> Result<Rig, RigError> {
    Profile::read(path)?.compile(wheel_radius_m)
}

/// The signal keys, for messages: required ones first.
pub fn keys_markdown() -> String {
    use std::fmt::Write as _;
    let mut o =
        String::from("| key | frame | quantity | required | built-in message.signal |\n|---|---|---|---|---|\n");
    for s in SIGNALS {
        let _ = writeln!(
            o,
            "| `{}` | {:?} | {} | {} | {}.{} |",
            s.key,
            s.group,
            super::units::internal_unit(s.quantity),
            if s.required { "yes" } else { "no" },
            s.builtin.0,
            s.builtin.1
        );
    }
    o
}
