//! The fault-injection matrix: `abs-hil compare --set faults` runs every
//! case of [`SetName::Faults`] (one injected fault each) and the same stops
//! without a fault, and prints, per fault, when it became observable, what
//! the controller flagged first and how many cycles later, its reaction,
//! and the stop's outcome. docs/RESULTS.md holds the table; tests/faults.rs
//! checks that it is current and that it meets the goal ([`goal_failures`]).

use crate::config::Config;
use crate::fault::{Detection, Detections, FaultKind, Observability};
use crate::matrix::{self, Case, SetName};
use crate::report::Report;
use crate::sim::{self, SimOptions};
use rayon::prelude::*;
use std::fmt::Write as _;
use std::time::Duration;

/// The command that makes the table (its markers in docs/RESULTS.md).
pub const COMMAND: &str = "abs-hil compare --set faults";

/// Longest lock allowed on a high-friction surface with a fault.
pub const LOCK_GOAL_S: f64 = 0.1;
/// Most cycles from observable to the first flag.
pub const CYCLES_GOAL: u64 = 3;

/// One fault on one surface.
#[derive(Debug, Clone, PartialEq)]
pub struct FaultRow {
    /// The fault (kind and wheel).
    pub fault: String,
    /// The kind.
    pub kind: FaultKind,
    /// The surface.
    pub surface: String,
    /// Whether the surface is a high-friction one (the lock goal applies).
    pub high_mu: bool,
    /// Scenario time the fault became observable (`None`: never).
    pub observable_s: Option<f64>,
    /// The first flag at or after the fault's start, and its time.
    pub detected: Option<(Detection, f64)>,
    /// Every detection that fired after the fault's start, with its count.
    pub flags: Vec<(Detection, u64)>,
    /// Stopping distance.
    pub distance_m: f64,
    /// Stopping distance of the same stop without a fault.
    pub nominal_m: f64,
    /// Whether the vehicle stopped.
    pub stopped: bool,
    /// Longest lock of any wheel.
    pub lock_s: f64,
    /// Longest release of any wheel.
    pub longest_release_s: f64,
}

impl FaultRow {
    /// Cycles (1 ms) from observable to detected; a flag before the
    /// observable threshold counts 0.
    pub fn cycles(&self) -> Option<u64> {
        let (o, (_, d)) = (self.observable_s?, self.detected?);
        Some(((d - o) * 1000.0).round().max(0.0) as u64)
    }
}

/// The reaction the controller has to a kind of fault (docs/scenarios.md, "What the
/// controller detects").
pub fn reaction(kind: &FaultKind) -> &'static str {
    match kind {
        FaultKind::FrameLoss { .. } | FaultKind::BurstLoss | FaultKind::Delay { .. } | FaultKind::Reordering => {
            "last frame held; 5 ms: input stale, per-wheel hold 30 ms then backup duty"
        }
        FaultKind::Duplication | FaultKind::StuckCounter => "repeated counters dropped; stale after 5 ms",
        FaultKind::Corruption { .. } | FaultKind::Babbling { .. } => "frame dropped (CRC, rate); FaultE2e/SecondSender",
        FaultKind::BusOff => "inputs stale after 5 ms: hold, then backup duty; resync on recovery",
        FaultKind::SpeedDropout { .. } | FaultKind::SpeedNoise { .. } | FaultKind::SpeedStuck { .. } => {
            "wheel's speed latched invalid: no ABS on it, backup duty (pedal x 0.3); FaultWheel"
        }
        FaultKind::EcbOpen { .. } | FaultKind::EcbShort { .. } => {
            "coil latched off, ABS on the other three; FaultWheel (yaw moment from the axle's imbalance)"
        }
        FaultKind::CurrentStuck { .. } => {
            "wheel's current latched invalid: open-loop current (feed-forward), observer on i_ref; FaultWheel"
        }
        FaultKind::PedalStuck => "none: a single pedal sensor stuck is not observable",
    }
}

fn surface_of(case: &Case) -> String {
    case.scenario.road.segments().first().map_or_else(String::new, |s| s.surface.clone())
}

fn run(cfg: &Config, case: &Case, seed: u64) -> (sim::SimRun, Report) {
    let run = sim::run(&case.config(cfg), &case.scenario, SimOptions { seed, bus_latency_ms: 0 });
    let report = Report::from_run(&run, seed, 0.0);
    (run, report)
}

/// The flags that detect a kind: any for a bus fault; the channel checks for
/// a model fault (a dropped frame on the way is not yet the detection).
pub fn detects(kind: &FaultKind, d: Detection) -> bool {
    match kind {
        k if k.is_bus() => true,
        FaultKind::SpeedDropout { .. } | FaultKind::SpeedStuck { .. } | FaultKind::SpeedNoise { .. } => {
            matches!(d, Detection::SpeedSensor | Detection::SpeedStuck)
        }
        _ => matches!(d, Detection::EcbOpen | Detection::EcbShort | Detection::CurrentSensor),
    }
}

fn first_flag(det: &Detections, kind: Option<FaultKind>, from: Duration) -> Option<(Detection, f64)> {
    let kind = kind?;
    Detection::ALL
        .iter()
        .filter(|d| detects(&kind, **d))
        .filter_map(|d| det.first[*d as usize].filter(|t| *t >= from).map(|t| (*d, t.as_secs_f64())))
        .min_by(|a, b| a.1.total_cmp(&b.1))
}

/// Runs the matrix on `base` with `seed` (in parallel).
pub fn rows(base: &Config, seed: u64) -> Vec<FaultRow> {
    let cases = SetName::Faults.cases();
    let nominal: Vec<(String, f64)> = matrix::FAULT_SURFACES
        .par_iter()
        .filter_map(|s| matrix::find(&format!("{s}-100")))
        .map(|c| (surface_of(&c), run(base, &c, seed).1.score.stopping_distance_m))
        .collect();
    cases
        .par_iter()
        .map(|case| {
            let (run, report) = run(base, case, seed);
            let injected = run.injected.first().copied();
            let spec = injected.map(|i| i.spec);
            let start = spec.map_or(0.0, |s| s.start_s);
            let from = Duration::from_secs_f64(start);
            let surface = surface_of(case);
            let score = &report.score;
            FaultRow {
                fault: spec.map_or_else(String::new, |s| matrix::fault_slug(&s)),
                kind: spec.map_or(FaultKind::PedalStuck, |s| s.kind),
                high_mu: surface != "snow",
                observable_s: injected.and_then(|i| i.observable_s),
                detected: first_flag(&run.detections, spec.map(|s| s.kind), from),
                flags: Detection::ALL
                    .iter()
                    .filter(|d| run.detections.first[**d as usize].is_some())
                    .map(|d| (*d, run.detections.count[*d as usize]))
                    .collect(),
                distance_m: score.stopping_distance_m,
                nominal_m: nominal.iter().find(|n| n.0 == surface).map_or(f64::NAN, |n| n.1),
                stopped: score.stopped,
                lock_s: score.lock_time_s.iter().copied().fold(0.0, f64::max),
                longest_release_s: score.longest_release_s.iter().copied().fold(0.0, f64::max),
                surface,
            }
        })
        .collect()
}

/// What keeps a row from the goal: detected within [`CYCLES_GOAL`] cycles
/// of becoming observable (a fault that never becomes observable, by its
/// kind or in that run, is exempt, and the table says so), stopped, and no
/// lock above [`LOCK_GOAL_S`] on a high-friction surface.
pub fn goal_failures(rows: &[FaultRow]) -> Vec<String> {
    let mut out = Vec::new();
    for r in rows {
        let at = format!("{} on {}", r.fault, r.surface);
        let observable = r.kind.observability() != Observability::Never;
        match (observable, r.observable_s, r.cycles()) {
            (false, _, _) => {}
            (true, None, _) => {}
            (true, Some(_), None) => out.push(format!("{at}: not detected")),
            (true, Some(_), Some(c)) if c > CYCLES_GOAL => out.push(format!("{at}: detected after {c} cycles")),
            _ => {}
        }
        if !r.stopped {
            out.push(format!("{at}: did not stop"));
        }
        if r.high_mu && r.lock_s > LOCK_GOAL_S {
            out.push(format!("{at}: a wheel locked {:.3} s", r.lock_s));
        }
    }
    out
}

fn opt_s(v: Option<f64>) -> String {
    v.map_or_else(|| "never".into(), |t| format!("{t:.3}"))
}

/// The markdown table of `rows`.
pub fn markdown(rows: &[FaultRow]) -> String {
    let mut o = String::from(
        "| fault | surface | observable at (s) | first flag | at (s) | cycles | other flags (count) | reaction | \
         distance (m) | vs no fault | lock (s) | longest release (s) |\n\
         |---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        let (flag, at) =
            r.detected.map_or(("none".into(), "-".into()), |(d, t)| (d.name().to_string(), format!("{t:.3}")));
        let cycles = match (r.kind.observability(), r.cycles()) {
            (Observability::Never, _) => "n/a (not observable)".into(),
            (_, None) if r.observable_s.is_none() => "n/a (not observable in this stop)".into(),
            (_, Some(c)) => c.to_string(),
            (_, None) => "not detected".into(),
        };
        let others: Vec<String> = r
            .flags
            .iter()
            .filter(|(d, _)| Some(*d) != r.detected.map(|x| x.0))
            .map(|(d, n)| format!("{} ({n})", d.name()))
            .collect();
        let distance = if r.stopped { format!("{:.2}", r.distance_m) } else { "no stop".into() };
        let _ = writeln!(
            o,
            "| {} | {} | {} | {flag} | {at} | {cycles} | {} | {} | {distance} | {:+.1} % | {:.3} | {:.3} |",
            r.fault,
            r.surface,
            opt_s(r.observable_s),
            if others.is_empty() { "-".into() } else { others.join(", ") },
            reaction(&r.kind),
            (r.distance_m / r.nominal_m - 1.0) * 100.0,
            r.lock_s,
            r.longest_release_s,
        );
    }
    let failures = goal_failures(rows);
    let _ =
        writeln!(
        o,
        "\nGoal (detected within {CYCLES_GOAL} cycles of becoming observable, stopped, no lock above {LOCK_GOAL_S} s \
         on dry and wet asphalt): {}\n",
        if failures.is_empty() { "met by every row.".to_string() } else { format!("not met: {}.", failures.join("; ")) }
    );
    o
}

/// The table of docs/RESULTS.md for `base` and `seed`.
pub fn table(base: &Config, seed: u64) -> String {
    markdown(&rows(base, seed))
}
