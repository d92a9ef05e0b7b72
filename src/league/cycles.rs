//! What slower wheel-speed frames cost: `abs-hil compare --set
//! sensor-cycles` runs a set of stops with our own frames, the wheel speeds
//! every 1, 5, 10 and 20 ms (the built-in profile with the cycle time of
//! `WheelSpeeds` overridden, the same mechanism as a rig profile's
//! `[cycle_ms]`), on the in-process bus, and tabulates each stop against
//! the 1 ms one. The controller still runs at 1 kHz and holds the last
//! speeds between frames; its timeouts scale with the message's cycle
//! (docs/hil.md). docs/RESULTS.md holds the table.

use crate::can::rig::{Rig, RigError};
use crate::config::{Config, RigRef};
use crate::league::compare::worst;
use crate::matrix::{self, Case};
use crate::report::Report;
use crate::sim::{self, SimOptions};
use rayon::prelude::*;
use std::fmt::Write as _;
use std::sync::OnceLock;

/// The command that makes the table (its markers in docs/RESULTS.md).
pub const COMMAND: &str = "abs-hil compare --set sensor-cycles";

/// The wheel-speed cycle times compared, ms; the first is the reference.
pub const CYCLES_MS: [u32; 4] = [1, 5, 10, 20];

/// The built-in profile with wheel speeds every `ms` (one compile per cycle
/// time for the process).
pub fn profile(ms: u32) -> Result<&'static Rig, RigError> {
    static PROFILES: [OnceLock<Result<Rig, RigError>>; CYCLES_MS.len()] =
        [OnceLock::new(), OnceLock::new(), OnceLock::new(), OnceLock::new()];
    let bad = |problem: String| RigError::Profile {
        path: COMMAND.into(),
        line: 0,
        key: "cycle_ms.WheelSpeeds".into(),
        problem,
    };
    let Some(i) = CYCLES_MS.iter().position(|c| *c == ms) else {
        return Err(bad(format!("{ms} ms is not one of {CYCLES_MS:?}")));
    };
    PROFILES[i]
        .get_or_init(|| Rig::builtin_with_cycles(&[("WheelSpeeds", ms)]))
        .as_ref()
        .map_err(|e| bad(e.to_string()))
}

/// One stop at one wheel-speed cycle.
#[derive(Debug, Clone, PartialEq)]
pub struct CycleRow {
    /// The case.
    pub case: String,
    /// Wheel-speed cycle time, ms.
    pub cycle_ms: u32,
    /// Stopping distance.
    pub distance_m: f64,
    /// Ratio to the ideal stop.
    pub ratio: f64,
    /// Whether the vehicle stopped.
    pub stopped: bool,
    /// Longest lock of any wheel.
    pub lock_s: f64,
    /// Longest release of any wheel.
    pub longest_release_s: f64,
    /// Largest slip of any wheel above 15 km/h.
    pub max_slip: f64,
}

/// Runs every case at every cycle time on `base` (in parallel).
pub fn rows(base: &Config, seed: u64) -> Result<Vec<CycleRow>, RigError> {
    let profiles: Vec<(u32, &'static Rig)> =
        CYCLES_MS.iter().map(|ms| profile(*ms).map(|r| (*ms, r))).collect::<Result<_, _>>()?;
    let cases: Vec<Case> = matrix::SetName::SensorCycles.cases();
    let jobs: Vec<(&Case, u32, &'static Rig)> =
        cases.iter().flat_map(|c| profiles.iter().map(move |(ms, r)| (c, *ms, *r))).collect();
    Ok(jobs
        .par_iter()
        .map(|(case, ms, rig)| {
            let mut cfg = case.config(base);
            cfg.rig = RigRef(rig);
            let run = sim::run(&cfg, &case.scenario, SimOptions { seed, bus_latency_ms: 0 });
            let s = Report::from_run(&run, seed, 0.0).score;
            CycleRow {
                case: case.name.clone(),
                cycle_ms: *ms,
                distance_m: s.stopping_distance_m,
                ratio: s.stopping_distance_ratio,
                stopped: s.stopped,
                lock_s: worst(&s.lock_time_s),
                longest_release_s: worst(&s.longest_release_s),
                max_slip: worst(&s.max_slip),
            }
        })
        .collect())
}

/// The table of `rows`: one line per case and cycle, against the same
/// case's 1 ms stop.
pub fn markdown(rows: &[CycleRow]) -> String {
    let mut o = String::from(
        "| stop | wheel speeds every (ms) | stopped | distance (m) | vs 1 ms | ratio | lock (s) | longest release (s) | max slip |\n\
         |---|---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        let reference = rows.iter().find(|x| x.case == r.case && x.cycle_ms == CYCLES_MS[0]);
        let vs =
            reference.map_or_else(|| "-".into(), |x| format!("{:+.1} %", (r.distance_m / x.distance_m - 1.0) * 100.0));
        let _ = writeln!(
            o,
            "| {} | {} | {} | {:.2} | {vs} | {:.3} | {:.3} | {:.3} | {:.3} |",
            r.case,
            r.cycle_ms,
            if r.stopped { "yes" } else { "no" },
            r.distance_m,
            r.ratio,
            r.lock_s,
            r.longest_release_s,
            r.max_slip
        );
    }
    o
}

/// The table on `base` with `seed`.
pub fn table(base: &Config, seed: u64) -> Result<String, RigError> {
    Ok(markdown(&rows(base, seed)?))
}
