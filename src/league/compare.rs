//! `abs-hil compare`: every case with every controller, in parallel, each
//! a [`sim::run`] scored by [`Report::from_run`]; the rows, shards and their
//! merge, and the overlay plots.

use super::{create_dir, progress, LeagueError};
use crate::config::{Config, ControllerKind};
use crate::matrix::Case;
use crate::plot::{self, Curve};
use crate::report::Report;
use crate::sim::{self, SimOptions, SimRun};
use crate::wheel::{Wheel, Wheels};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// What to run.
#[derive(Debug, Clone, Copy)]
pub struct Plan<'a> {
    /// Base configuration; each case's changes apply on top.
    pub base: &'a Config,
    /// The cases, in order (a shard takes every n-th).
    pub cases: &'a [Case],
    /// The controllers, in column order.
    pub controllers: &'a [ControllerKind],
    /// Seed of every run.
    pub seed: u64,
}

/// Part `index` of `count`: the cases k with k % count == index.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    /// i.
    pub index: usize,
    /// n.
    pub count: usize,
}

impl Shard {
    /// Parses `i/n` with 0 <= i < n.
    pub fn parse(s: &str) -> Result<Self, String> {
        let (i, n) = s.split_once('/').ok_or_else(|| format!("'{s}' is not i/n (e.g. 0/2)"))?;
        let num = |v: &str| v.trim().parse::<usize>().map_err(|_| format!("'{v}' in '{s}' is not a whole number"));
        let (index, count) = (num(i)?, num(n)?);
        if count == 0 || index >= count {
            return Err(format!("'{s}': need 0 <= i < n, got i = {index}, n = {count}"));
        }
        Ok(Self { index, count })
    }

    /// Whether case `k` is in this part.
    pub fn includes(self, k: usize) -> bool {
        k % self.count == self.index
    }
}

/// One case with one controller. Per-wheel figures are the worst wheel's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Row {
    /// Case name.
    pub case: String,
    /// Controller name.
    pub controller: String,
    /// The case asks for full pedal (else the ratio measures the driver).
    pub full_pedal: bool,
    /// Came to standstill within the case's time.
    pub stopped: bool,
    /// From the first brake application.
    pub stopping_distance_m: f64,
    /// The best stop of this vehicle on this road.
    pub ideal_stopping_distance_m: f64,
    /// Distance over ideal.
    pub ratio: f64,
    /// The coil-rise bound over the ideal: the share of every controller's
    /// ratio that is the coils' rise (the same for every controller of a
    /// case; 0 in parts written before it existed).
    #[serde(default)]
    pub coil_rise_ratio: f64,
    /// R13-H epsilon (none below 45 km/h).
    pub adhesion_utilisation: Option<f64>,
    /// Largest slip above 15 km/h.
    pub max_slip: f64,
    /// The worst wheel's total time locked (slip > 0.5 above 15 km/h), all
    /// its locks added up.
    pub lock_time_s: f64,
    /// Longest time in ABS mode.
    pub abs_active_s: f64,
    /// RMS of slip minus target in ABS mode (none if never in ABS).
    pub slip_rms_error: Option<f64>,
    /// Total variation of the duty per second of braking.
    pub duty_chatter_per_s: f64,
    /// Longest release without cause (none when the report has no such figure).
    pub longest_release_s: Option<f64>,
    /// Simulated time of the run.
    pub sim_time_s: f64,
}

/// How long the runs took (not part of the table).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Timing {
    /// Runs made.
    pub runs: usize,
    /// Their simulated time.
    pub sim_time_s: f64,
    /// Their wall time, summed over the threads.
    pub run_wall_time_s: f64,
    /// Wall time from start to end (of the longest part, when merged).
    pub elapsed_s: f64,
    /// Worker threads.
    pub threads: usize,
}

impl Timing {
    /// Simulated over wall time of one run thread.
    pub fn real_time_factor(&self) -> f64 {
        self.sim_time_s / self.run_wall_time_s.max(1e-9)
    }

    /// Runs per second of elapsed time.
    pub fn runs_per_s(&self) -> f64 {
        self.runs as f64 / self.elapsed_s.max(1e-9)
    }
}

/// A comparison, or a shard of one: what `--json` prints.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Comparison {
    /// The command that makes it (what a generated document block names).
    pub command: String,
    /// Seed of every run.
    pub seed: u64,
    /// Controllers, in column order.
    pub controllers: Vec<String>,
    /// Every case of the plan, in order (a shard's rows cover some).
    pub cases: Vec<String>,
    /// The part, if sharded.
    pub shard: Option<Shard>,
    /// Case-major, controllers in order.
    pub rows: Vec<Row>,
    /// How long it took.
    pub timing: Timing,
}

/// The curves of one case for its overlay figures.
#[derive(Debug, Clone, PartialEq)]
pub struct CasePlots {
    /// Case name (the directory).
    pub case: String,
    /// Target slip of the configuration.
    pub target_slip: f64,
    /// Front-left slip of every controller.
    pub slip_fl: Vec<Curve>,
    /// Rear-left slip of every controller.
    pub slip_rl: Vec<Curve>,
    /// Vehicle speed (km/h) of every controller.
    pub speed: Vec<Curve>,
}

/// The worst wheel's value (the largest).
pub(crate) fn worst(w: &Wheels<f64>) -> f64 {
    w.iter().copied().fold(0.0, f64::max)
}

/// A per-wheel key of the report's JSON object, worst wheel; for keys that
/// other branches add to the score (read by name so this compiles either way).
fn report_key(report: &serde_json::Value, key: &str) -> Option<f64> {
    match report.get(key)? {
        serde_json::Value::Array(a) => a.iter().filter_map(serde_json::Value::as_f64).reduce(f64::max),
        v => v.as_f64(),
    }
}

/// Total variation of the duty per second of braking (pedal past its
/// deadband), worst wheel.
pub fn duty_chatter_per_s(run: &SimRun) -> f64 {
    let deadband = run.config.controller.supervisor.pedal_deadband;
    let dt = run.trace.period.as_secs_f64();
    let (mut variation, mut braking_s) = (Wheels::splat(0.0), 0.0);
    let mut previous: Option<Wheels<f64>> = None;
    for s in &run.trace.samples {
        let pressed = s.pedal > deadband;
        if let (true, Some(p)) = (pressed, previous) {
            for w in Wheel::ALL {
                variation[w] += (s.duty[w] - p[w]).abs();
            }
        }
        if pressed {
            braking_s += dt;
        }
        previous = pressed.then_some(s.duty);
    }
    if braking_s > 0.0 {
        worst(&variation) / braking_s
    } else {
        0.0
    }
}

impl Row {
    /// The row of a run and its report.
    pub fn of(case: &Case, run: &SimRun, report: &Report) -> Self {
        let json = serde_json::to_value(report).unwrap_or_default();
        let s = &report.score;
        Self {
            case: case.name.clone(),
            controller: report.controller.clone(),
            full_pedal: case.scenario.pedal.at(case.scenario.max_time_s) >= 1.0,
            stopped: s.stopped,
            stopping_distance_m: s.stopping_distance_m,
            ideal_stopping_distance_m: s.ideal_stopping_distance_m,
            ratio: s.stopping_distance_ratio,
            coil_rise_ratio: s.coil_rise_stopping_distance_m / s.ideal_stopping_distance_m.max(1e-9),
            adhesion_utilisation: s.adhesion_utilisation,
            max_slip: worst(&s.max_slip),
            lock_time_s: worst(&s.lock_time_s),
            abs_active_s: worst(&s.abs_active_time_s),
            slip_rms_error: s.slip_rms_error.iter().flatten().copied().reduce(f64::max),
            duty_chatter_per_s: report_key(&json, "duty_chatter_per_s").unwrap_or_else(|| duty_chatter_per_s(run)),
            longest_release_s: report_key(&json, "longest_release_s"),
            sim_time_s: run.trace.samples.last().map_or(0.0, |x| x.truth.time_s),
        }
    }
}

/// The overlay curves of a run, one point every 10 ms.
fn curves(run: &SimRun, label: &str) -> [Curve; 3] {
    let samples = || run.trace.samples.iter().step_by(10);
    let curve = |f: &dyn Fn(&crate::trace::Sample) -> f64| Curve {
        label: label.into(),
        points: samples().map(|s| (s.truth.time_s, f(s))).collect(),
    };
    [curve(&|s| s.truth.slip[Wheel::FL]), curve(&|s| s.truth.slip[Wheel::RL]), curve(&|s| s.truth.speed_mps * 3.6)]
}

/// What one run gives: its row, wall time and (if asked) its curves.
struct Outcome {
    row: Row,
    wall_s: f64,
    curves: Option<[Curve; 3]>,
    target_slip: f64,
}

/// Runs `case` with `kind` on `base`.
pub fn run_case(base: &Config, case: &Case, kind: ControllerKind, seed: u64) -> (SimRun, Report) {
    run_case_with(base, case, kind, seed, None)
}

/// [`run_case`], with the bounds from `memo` when given.
pub(crate) fn run_case_with(
    base: &Config,
    case: &Case,
    kind: ControllerKind,
    seed: u64,
    memo: Option<&IdealMemo>,
) -> (SimRun, Report) {
    let mut cfg = case.config(base);
    cfg.controller.abs.kind = kind;
    let started = Instant::now();
    let run = sim::run(&cfg, &case.scenario, SimOptions { seed, bus_latency_ms: 0 });
    let wall = started.elapsed().as_secs_f64();
    let report = match memo {
        Some(m) => Report::from_run_with(&run, seed, wall, &|v, x| m.get(case, &cfg, v, x)),
        None => Report::from_run(&run, seed, wall),
    };
    (run, report)
}

/// The bounds of the stops of one comparison or sweep, remembered per case
/// and vehicle: they depend on the road, on the vehicle, ECB and plant
/// settings (keyed by their exact `Debug` text, which prints every number
/// to the bit) and on the speed and position at which the pedal is
/// applied, which are keyed to the bit. Worked out once per case and
/// vehicle instead of once per run; the result is the same to the bit.
#[derive(Debug, Default)]
pub(crate) struct IdealMemo(std::sync::Mutex<std::collections::HashMap<IdealKey, crate::metrics::Bounds>>);

/// Case name, the vehicle, ECB and plant settings, and the speed and
/// position at the pedal's application, as bits.
type IdealKey = (String, String, u64, u64);

impl IdealMemo {
    fn get(&self, case: &Case, cfg: &Config, speed_mps: f64, position_m: f64) -> crate::metrics::Bounds {
        let vehicle = format!("{:?}{:?}{:?}", cfg.vehicle, cfg.ecb, cfg.plant);
        let key = (case.name.clone(), vehicle, speed_mps.to_bits(), position_m.to_bits());
        // A poisoned lock only means another run panicked; the map is still
        // whole (entries are inserted complete), so it is used as it is.
        if let Some(v) = self.0.lock().unwrap_or_else(|e| e.into_inner()).get(&key) {
            return *v;
        }
        // Computed outside the lock: two threads may both compute a case's
        // bounds once, with the same result.
        let v = crate::metrics::bounds(cfg, &case.scenario.road, speed_mps, position_m);
        self.0.lock().unwrap_or_else(|e| e.into_inner()).insert(key, v);
        v
    }
}

fn run_one(plan: &Plan<'_>, memo: &IdealMemo, case: &Case, kind: ControllerKind, with_curves: bool) -> Outcome {
    let started = Instant::now();
    let (run, report) = run_case_with(plan.base, case, kind, plan.seed, Some(memo));
    let row = Row::of(case, &run, &report);
    let curves = with_curves.then(|| curves(&run, kind.name()));
    Outcome { row, wall_s: started.elapsed().as_secs_f64(), curves, target_slip: run.config.controller.abs.target_slip }
}

/// Runs the plan (the shard's cases only, if given) in parallel with a
/// progress bar; with `with_curves`, also returns each case's curves.
pub fn run(plan: &Plan<'_>, command: &str, shard: Option<Shard>, with_curves: bool) -> (Comparison, Vec<CasePlots>) {
    let started = Instant::now();
    let cases: Vec<&Case> =
        plan.cases.iter().enumerate().filter(|(k, _)| shard.is_none_or(|s| s.includes(*k))).map(|(_, c)| c).collect();
    let jobs: Vec<(&Case, ControllerKind)> =
        cases.iter().flat_map(|c| plan.controllers.iter().map(move |k| (*c, *k))).collect();
    let bar = progress(jobs.len(), "compare");
    let memo = IdealMemo::default();
    let outcomes: Vec<Outcome> = jobs
        .par_iter()
        .map(|(case, kind)| {
            let o = run_one(plan, &memo, case, *kind, with_curves);
            bar.inc(1);
            o
        })
        .collect();
    bar.finish_and_clear();
    let timing = Timing {
        runs: outcomes.len(),
        sim_time_s: outcomes.iter().map(|o| o.row.sim_time_s).sum(),
        run_wall_time_s: outcomes.iter().map(|o| o.wall_s).sum(),
        elapsed_s: started.elapsed().as_secs_f64(),
        threads: rayon::current_num_threads(),
    };
    let plots = if with_curves { case_plots(&cases, plan.controllers.len(), &outcomes) } else { vec![] };
    let comparison = Comparison {
        command: command.into(),
        seed: plan.seed,
        controllers: plan.controllers.iter().map(|k| k.name().to_string()).collect(),
        cases: plan.cases.iter().map(|c| c.name.clone()).collect(),
        shard,
        rows: outcomes.into_iter().map(|o| o.row).collect(),
        timing,
    };
    (comparison, plots)
}

/// Groups the outcomes (case-major, `per_case` controllers each) by case.
fn case_plots(cases: &[&Case], per_case: usize, outcomes: &[Outcome]) -> Vec<CasePlots> {
    cases
        .iter()
        .zip(outcomes.chunks(per_case.max(1)))
        .map(|(case, runs)| {
            let mut p = CasePlots {
                case: case.name.clone(),
                target_slip: runs.first().map_or(0.0, |o| o.target_slip),
                slip_fl: vec![],
                slip_rl: vec![],
                speed: vec![],
            };
            for [fl, rl, v] in runs.iter().filter_map(|o| o.curves.clone()) {
                p.slip_fl.push(fl);
                p.slip_rl.push(rl);
                p.speed.push(v);
            }
            p
        })
        .collect()
}

/// Writes each case's three overlay figures into `dir/<case>/`, in parallel.
pub fn write_plots(dir: &Path, plots: &[CasePlots]) -> Result<(), LeagueError> {
    plots.par_iter().try_for_each(|p| {
        let d = dir.join(&p.case);
        create_dir(&d)?;
        let target = format!("target {}", p.target_slip);
        let reference = Some((target.as_str(), p.target_slip));
        plot::overlay(&d.join("slip_fl.svg"), &format!("{}: slip FL", p.case), "slip (-)", &p.slip_fl, reference)?;
        plot::overlay(&d.join("slip_rl.svg"), &format!("{}: slip RL", p.case), "slip (-)", &p.slip_rl, reference)?;
        let title = format!("{}: vehicle speed", p.case);
        plot::overlay(&d.join("vehicle_speed.svg"), &title, "speed (km/h)", &p.speed, None)?;
        Ok(())
    })
}

/// Reads the JSON parts of `--merge`.
pub fn read_parts(paths: &[PathBuf]) -> Result<Vec<(PathBuf, Comparison)>, LeagueError> {
    paths
        .iter()
        .map(|path| {
            let bad = |message: String| LeagueError::Merge { path: path.clone(), message };
            let text = std::fs::read_to_string(path).map_err(|e| bad(e.to_string()))?;
            let part = serde_json::from_str(&text).map_err(|e| bad(format!("not a `compare --json` part: {e}")))?;
            Ok((path.clone(), part))
        })
        .collect()
}

/// Joins parts of one comparison: the same command, seed, controllers and
/// cases, every (case, controller) exactly once. The rows come out in the
/// order of an unsharded run.
pub fn merge(parts: &[(PathBuf, Comparison)]) -> Result<Comparison, LeagueError> {
    let Some((first_path, first)) = parts.first() else {
        return Err(LeagueError::Merge { path: PathBuf::new(), message: "no parts given".into() });
    };
    let mut rows: Vec<Row> = Vec::new();
    let mut timing = Timing { threads: first.timing.threads, ..Timing::default() };
    for (path, part) in parts {
        let bad = |message: String| LeagueError::Merge { path: path.clone(), message };
        if (&part.command, part.seed, &part.controllers, &part.cases)
            != (&first.command, first.seed, &first.controllers, &first.cases)
        {
            return Err(bad(format!(
                "not a part of the same comparison as {} (`{}`, seed {})",
                first_path.display(),
                first.command,
                first.seed
            )));
        }
        for r in &part.rows {
            if !first.cases.contains(&r.case) || !first.controllers.contains(&r.controller) {
                return Err(bad(format!("{} with {} is not a run of `{}`", r.case, r.controller, first.command)));
            }
            if rows.iter().any(|x| x.case == r.case && x.controller == r.controller) {
                return Err(bad(format!("{} with {} is in two parts", r.case, r.controller)));
            }
            rows.push(r.clone());
        }
        timing.runs += part.timing.runs;
        timing.sim_time_s += part.timing.sim_time_s;
        timing.run_wall_time_s += part.timing.run_wall_time_s;
        timing.elapsed_s = timing.elapsed_s.max(part.timing.elapsed_s);
    }
    let expected = first.cases.len() * first.controllers.len();
    if rows.len() != expected {
        let message = format!("the parts hold {} of the {expected} runs: a shard is missing", rows.len());
        return Err(LeagueError::Merge { path: first_path.clone(), message });
    }
    let position = |r: &Row| {
        let case = first.cases.iter().position(|c| *c == r.case).unwrap_or(usize::MAX);
        (case, first.controllers.iter().position(|c| *c == r.controller).unwrap_or(usize::MAX))
    };
    rows.sort_by_key(position);
    Ok(Comparison { shard: None, rows, timing, ..first.clone() })
}
