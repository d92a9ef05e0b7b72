//! `abs-hil rig check FILE` and `abs-hil rig template FILE.dbc`.

use super::{profile, template, Group, Rig, RigError};
use crate::can::plan::MessagePlan;
use crate::config::ConfigError;
use crate::output::{self, OutputError};
use clap::Subcommand;
use std::fmt::Write as _;
use std::path::PathBuf;

/// Rig profiles: check one, or start one from a DBC.
#[derive(Debug, Subcommand)]
pub enum RigCommand {
    /// Validate a rig profile and print its frame table and bus load.
    Check {
        /// The profile (TOML).
        file: PathBuf,
        /// Vehicle configuration (TOML; its wheel radius converts wheel
        /// surface speeds). May be given several times, as elsewhere.
        #[arg(long, value_name = "FILE")]
        config: Vec<PathBuf>,
    },
    /// Print the signals a profile maps (key, frame, internal unit, whether
    /// required), as docs/can.md lists them.
    Signals,
    /// Write a starting profile for a DBC by matching its signal names, on
    /// stdout, for the user to check and complete.
    Template {
        /// The rig's DBC.
        dbc: PathBuf,
        /// Write the profile here instead of stdout (refuses to overwrite).
        #[arg(long)]
        out: Option<PathBuf>,
    },
}

/// Why a `rig` command failed.
#[derive(Debug, thiserror::Error)]
pub enum RigCmdError {
    /// The profile or DBC.
    #[error(transparent)]
    Rig(#[from] RigError),
    /// The configuration.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// Writing the result.
    #[error(transparent)]
    Output(#[from] OutputError),
    /// `--out` exists or cannot be written.
    #[error("{path}: {source}")]
    Write {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
}

impl RigCmdError {
    /// 2 for bad input, 1 for output failures.
    pub fn exit_code(&self) -> u8 {
        match self {
            Self::Rig(e) => e.exit_code(),
            Self::Config(e) => e.exit_code(),
            Self::Output(e) => e.exit_code(),
            Self::Write { .. } => 1,
        }
    }
}

impl RigCommand {
    /// Runs the command.
    pub fn run(&self) -> Result<(), RigCmdError> {
        match self {
            Self::Check { file, config } => {
                let radius = crate::calib::load_merged(config)?.vehicle.wheel_radius_m;
                let rig = profile::load(file, radius)?;
                Ok(output::print(&frame_table(&rig))?)
            }
            Self::Signals => Ok(output::print(&profile::keys_markdown())?),
            Self::Template { dbc, out } => {
                let text = crate::input::read_text_limited(dbc, profile::MAX_DBC_BYTES).map_err(RigError::from)?;
                let plan =
                    crate::can::plan::Plan::from_dbc(&text, &dbc.display().to_string()).map_err(RigError::from)?;
                let name =
                    dbc.file_name().map_or_else(|| dbc.display().to_string(), |n| n.to_string_lossy().into_owned());
                let t = template::template(&plan, &name);
                match out {
                    None => Ok(output::print(&t)?),
                    Some(path) => {
                        use std::io::Write as _;
                        let write = || -> std::io::Result<()> {
                            let mut f = std::fs::OpenOptions::new().write(true).create_new(true).open(path)?;
                            f.write_all(t.as_bytes())?;
                            f.sync_all()
                        };
                        write().map_err(|source| RigCmdError::Write { path: path.clone(), source })
                    }
                }
            }
        }
    }
}

/// Worst-case length in bits of a classic data frame with `dlc` bytes and
/// bit stuffing: 55 + 10 n with an 11-bit identifier (canbusload's figure,
/// as `crate::can::worst_case_frame_bits`), 80 + 10 n with a 29-bit one.
pub fn worst_case_bits(dlc: usize, extended: bool) -> u32 {
    let n = u32::try_from(dlc).unwrap_or(u32::MAX / 20);
    if extended {
        80 + 10 * n
    } else {
        55 + 10 * n
    }
}

/// Worst-case length in bits of a CAN FD data frame with `len` bytes, with
/// bit stuffing, as (bits at the nominal rate, bits at the data rate when
/// the bit-rate switch is on). Nominal phase: SOF, identifier, RRS, IDE,
/// FDF, res, BRS (17 bits with an 11-bit identifier, 36 with a 29-bit one)
/// with a stuff bit every 4 bits after the first, then CRC delimiter, ACK,
/// ACK delimiter, EOF and intermission (13). Data phase: ESI, DLC and the
/// payload (5 + 8 n) with a stuff bit every 4 bits, then the stuff count and
/// the CRC-17 (up to 16 bytes) or CRC-21 with their fixed stuff bits (27 or
/// 32). ISO 11898-1:2015; the same count as canbusload's for FD.
pub fn worst_case_fd_bits(len: usize, extended: bool) -> (u32, u32) {
    let n = u32::try_from(len).unwrap_or(64).min(64);
    let arb = if extended { 36 } else { 17 };
    let data = 5 + 8 * n;
    let crc = if n <= 16 { 27 } else { 32 };
    (arb + (arb - 1) / 4 + 13, data + (data - 1) / 4 + crc)
}

/// The time a message's frame holds the bus at worst, in seconds, and its
/// worst-case bits as the frame table prints them.
fn frame_time_s(rig: &Rig, m: &MessagePlan) -> (f64, String) {
    if m.fd {
        let (nominal, data) = worst_case_fd_bits(m.size, m.extended);
        let data_rate = if m.brs { rig.data_bitrate_bps } else { rig.bitrate_bps };
        let t = f64::from(nominal) / f64::from(rig.bitrate_bps) + f64::from(data) / f64::from(data_rate);
        (t, format!("{nominal} + {data} (FD{})", if m.brs { ", BRS" } else { "" }))
    } else {
        let bits = worst_case_bits(m.size, m.extended);
        (f64::from(bits) / f64::from(rig.bitrate_bps), bits.to_string())
    }
}

/// The frames a profile puts on the bus, at its cycle times, with the
/// worst-case bus load at its bit rate (and, for CAN FD frames with the
/// bit-rate switch, the data phase at its data bit rate).
pub fn frame_table(rig: &Rig) -> String {
    let mut o = String::new();
    let _ = writeln!(o, "rig profile {} (DBC {})\n", rig.name, rig.plan.source_name);
    let _ = writeln!(o, "| ID | message | DLC | cycle (ms) | sender | carries | E2E | worst-case bits | load |");
    let _ = writeln!(o, "|---|---|---|---|---|---|---|---|---|");
    let mut total = 0.0;
    for g in Group::ALL {
        let Some(m) = rig.message_of(g) else { continue };
        let Some(mi) = rig.plan.index_of(m.id, m.extended) else { continue };
        let (t, bits) = frame_time_s(rig, m);
        let cycle = rig.cycle_ms(mi).max(1);
        let load = t * 1000.0 / f64::from(cycle);
        total += load;
        let e2e = match rig.e2e(mi) {
            None => "none".to_string(),
            Some(e) => format!("{:?} (counter 0..{})", e.profile, e.counter_max),
        };
        let id = if m.extended { format!("0x{:08X}", m.id) } else { format!("0x{:03X}", m.id) };
        let sender = if g.from_plant() { "plant" } else { "controller" };
        let _ = writeln!(
            o,
            "| {id} | {} | {} | {cycle} | {sender} | {g:?} | {e2e} | {bits} | {:.1} % |",
            m.name,
            m.size,
            load * 100.0
        );
    }
    let data_phase = if rig.uses_fd() {
        format!(", CAN FD data phase {} kbit/s", rig.data_bitrate_bps / 1000)
    } else {
        String::new()
    };
    let _ =
        writeln!(o, "\nworst-case bus load at {} kbit/s{data_phase}: {:.1} %", rig.bitrate_bps / 1000, total * 100.0);
    let missing: Vec<&str> = Group::ALL
        .iter()
        .filter(|g| rig.message_of(**g).is_none())
        .map(|g| match g {
            Group::Status => "Status (not sent)",
            Group::TorqueCmd => "TorqueCmd (not sent)",
            Group::WheelTorques => "WheelTorques (not sent; torque not scored)",
            Group::Truth => "Truth (not sent)",
            _ => "?",
        })
        .collect();
    if !missing.is_empty() {
        let _ = writeln!(o, "optional groups left out: {}", missing.join(", "));
    }
    o
}
