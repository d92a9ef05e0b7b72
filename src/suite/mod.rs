//! Scenario suites with pass/fail verdicts, for CI: `abs-hil suite FILE`.
//!
//! A suite is a TOML file that lists cases: a scenario (a case of
//! `compare --set all`, a built-in scenario or a scenario file, optionally
//! at another speed), the controller, the repetitions and the pass criteria.
//! Each case runs in process (in parallel); it passes when every repetition
//! meets every criterion. The verdicts go to the terminal, to JUnit XML
//! ([`junit`]) and to a markdown report with the plots of the failed cases.

pub mod cmd;
pub mod junit;

use crate::control::laws::ControllerKind;
use crate::input::{self, InputError};
use crate::league::compare::{run_case, Row};
use crate::matrix::{self, Case};
use crate::scenario::Scenario;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Most cases in one suite, and most repetitions of one case.
pub const MAX_CASES: usize = 1000;
/// Most repetitions of one case.
pub const MAX_REPETITIONS: u32 = 100;
/// Initial speeds a case may set, km/h.
pub const SPEED_RANGE_KPH: (f64, f64) = (5.0, 250.0);

/// Why a suite could not run, or that it failed.
#[derive(Debug, thiserror::Error)]
pub enum SuiteError {
    /// The suite file could not be read or is not a suite.
    #[error(transparent)]
    Input(#[from] InputError),
    /// A value of the suite is wrong.
    #[error("{path}:{line}: {key}: {problem}")]
    Invalid {
        /// The suite file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// The key, e.g. `case[2].scenario`.
        key: String,
        /// What is wrong.
        problem: String,
    },
    /// Some cases failed their criteria.
    #[error("{failed} of {total} cases failed")]
    Failed {
        /// Cases that failed.
        failed: usize,
        /// Cases run.
        total: usize,
    },
    /// Writing the JUnit file or the report.
    #[error("{path}: {source}")]
    Write {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// A case over SocketCAN could not run (`--iface`).
    #[error("{iface}: case \"{case}\": {problem}")]
    Run {
        /// The interface.
        iface: String,
        /// The case.
        case: String,
        /// What went wrong.
        problem: String,
    },
    /// The plots of a failed case.
    #[error(transparent)]
    Plot(#[from] crate::plot::PlotError),
    /// Printing the verdicts.
    #[error(transparent)]
    Output(#[from] crate::output::OutputError),
}

impl SuiteError {
    /// 1 when cases failed or output failed, 2 for a bad suite.
    pub fn exit_code(&self) -> u8 {
        match self {
            Self::Input(_) | Self::Invalid { .. } => 2,
            Self::Output(e) => e.exit_code(),
            Self::Failed { .. } | Self::Write { .. } | Self::Plot(_) | Self::Run { .. } => 1,
        }
    }
}

/// Pass criteria of a case; each one left out is not checked.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Criteria {
    /// Longest wheel lock (slip > 0.5 above 15 km/h), s.
    pub max_lock_s: Option<f64>,
    /// Stopping distance over the ideal stop.
    pub max_ratio: Option<f64>,
    /// R13-H adhesion utilisation (measured from 45 to 15 km/h).
    pub min_epsilon: Option<f64>,
    /// Largest slip above 15 km/h.
    pub max_slip: Option<f64>,
    /// Stopping distance, m.
    pub max_distance_m: Option<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    name: Option<String>,
    #[serde(default)]
    defaults: Defaults,
    #[serde(default)]
    case: Vec<CaseEntry>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct Defaults {
    controller: Option<ControllerKind>,
    rig: Option<PathBuf>,
    repetitions: Option<i64>,
    #[serde(default)]
    criteria: Criteria,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct CaseEntry {
    name: Option<String>,
    scenario: String,
    speed_kph: Option<f64>,
    controller: Option<ControllerKind>,
    rig: Option<PathBuf>,
    repetitions: Option<i64>,
    #[serde(default)]
    criteria: Criteria,
}

/// A case's rig profile: the file (relative to the suite) and the key that
/// named it, for errors.
#[derive(Debug, Clone, PartialEq)]
pub struct RigChoice {
    /// The profile file.
    pub path: PathBuf,
    /// `case[N].rig` or `defaults.rig`.
    pub key: String,
    /// Its line in the suite.
    pub line: usize,
}

/// One case of a suite, resolved.
#[derive(Debug, Clone)]
pub struct SuiteCase {
    /// Its name in the verdicts.
    pub name: String,
    /// Whether the suite named it (else the name says the scenario and the
    /// controller).
    pub named: bool,
    /// The stop.
    pub case: Case,
    /// The slip law.
    pub controller: ControllerKind,
    /// The rig profile both nodes speak (`None`: the built-in one, or the
    /// command line's `--rig`).
    pub rig: Option<RigChoice>,
    /// Runs (seeds `seed`, `seed + 1`, ...).
    pub repetitions: u32,
    /// What it must meet (the suite's defaults, then the case's own).
    pub criteria: Criteria,
}

/// A suite, resolved.
#[derive(Debug, Clone)]
pub struct Suite {
    /// Its name (the file stem unless the file names it).
    pub name: String,
    /// The file.
    pub path: PathBuf,
    /// Its cases, in file order.
    pub cases: Vec<SuiteCase>,
}

fn merge(base: Criteria, over: Criteria) -> Criteria {
    Criteria {
        max_lock_s: over.max_lock_s.or(base.max_lock_s),
        max_ratio: over.max_ratio.or(base.max_ratio),
        min_epsilon: over.min_epsilon.or(base.min_epsilon),
        max_slip: over.max_slip.or(base.max_slip),
        max_distance_m: over.max_distance_m.or(base.max_distance_m),
    }
}

/// Checks a criterion value: finite and in its range.
fn check_criteria(c: &Criteria, key: &str) -> Result<(), (String, String)> {
    let items = [
        ("max_lock_s", c.max_lock_s, 0.0, 1000.0),
        ("max_ratio", c.max_ratio, 0.5, 100.0),
        ("min_epsilon", c.min_epsilon, 0.0, 2.0),
        ("max_slip", c.max_slip, 0.0, 1.0),
        ("max_distance_m", c.max_distance_m, 0.0, 10_000.0),
    ];
    for (name, v, lo, hi) in items {
        if let Some(v) = v {
            if !(v.is_finite() && (lo..=hi).contains(&v)) {
                return Err((format!("{key}.criteria.{name}"), format!("{v} is outside {lo} to {hi}")));
            }
        }
    }
    Ok(())
}

impl Suite {
    /// Reads a suite file; scenario files it names are relative to it.
    pub fn load(path: &Path) -> Result<Self, SuiteError> {
        let toml: input::TomlFile<File> = input::read_toml(path)?;
        let line = |key: &str| toml.line(key);
        let file = &toml.value;
        let bad =
            |key: String, problem: String| SuiteError::Invalid { path: path.into(), line: line(&key), key, problem };
        if file.case.is_empty() || file.case.len() > MAX_CASES {
            return Err(bad("case".into(), format!("{} cases: a suite has 1 to {MAX_CASES}", file.case.len())));
        }
        check_criteria(&file.defaults.criteria, "defaults").map_err(|(k, p)| bad(k, p))?;
        let reps = |r: Option<i64>, key: String| -> Result<Option<u32>, SuiteError> {
            r.map(|r| {
                u32::try_from(r)
                    .ok()
                    .filter(|r| (1..=MAX_REPETITIONS).contains(r))
                    .ok_or_else(|| bad(key, format!("{r} is outside 1 to {MAX_REPETITIONS}")))
            })
            .transpose()
        };
        let default_reps = reps(file.defaults.repetitions, "defaults.repetitions".into())?.unwrap_or(1);
        let dir = path.parent().unwrap_or(Path::new("."));
        let mut cases = Vec::with_capacity(file.case.len());
        for (i, e) in file.case.iter().enumerate() {
            let key = format!("case[{i}]");
            check_criteria(&e.criteria, &key).map_err(|(k, p)| bad(k, p))?;
            let case = resolve(&e.scenario, e.speed_kph, dir).map_err(|p| bad(format!("{key}.scenario"), p))?;
            let controller = e.controller.or(file.defaults.controller).unwrap_or_default();
            let name = e.name.clone().unwrap_or_else(|| format!("{} ({})", case.name, controller.name()));
            let rig = match (&e.rig, &file.defaults.rig) {
                (Some(p), _) => Some((p, format!("{key}.rig"))),
                (None, Some(p)) => Some((p, "defaults.rig".to_string())),
                (None, None) => None,
            }
            .map(|(p, k)| RigChoice { path: dir.join(p), line: line(&k), key: k });
            cases.push(SuiteCase {
                name,
                named: e.name.is_some(),
                case,
                controller,
                rig,
                repetitions: reps(e.repetitions, format!("{key}.repetitions"))?.unwrap_or(default_reps),
                criteria: merge(file.defaults.criteria, e.criteria),
            });
        }
        let stem = path.file_stem().map_or_else(|| "suite".into(), |s| s.to_string_lossy().into_owned());
        Ok(Self { name: file.name.clone().unwrap_or(stem), path: path.into(), cases })
    }
}

/// A case of the matrix, a built-in scenario or a scenario file (relative
/// to the suite), at `speed_kph` if given.
fn resolve(scenario: &str, speed_kph: Option<f64>, dir: &Path) -> Result<Case, String> {
    let mut case = match matrix::find(scenario) {
        Some(c) => c,
        None => {
            let rel = dir.join(scenario);
            let name = if crate::scenario::builtin(scenario).is_none() && rel.exists() {
                rel.display().to_string()
            } else {
                scenario.to_string()
            };
            Case::nominal(Scenario::load(&name).map_err(|e| e.to_string())?)
        }
    };
    if let Some(kph) = speed_kph {
        let (lo, hi) = SPEED_RANGE_KPH;
        if !(kph.is_finite() && (lo..=hi).contains(&kph)) {
            return Err(format!("speed_kph {kph} is outside {lo} to {hi} km/h"));
        }
        case.scenario.initial_speed_mps = kph / 3.6;
        case.name = format!("{}@{kph}kph", case.name);
        case.scenario.name = case.name.clone();
    }
    Ok(case)
}

/// One failed criterion: what, the limit and the measured value.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Failure {
    /// The criterion, e.g. `max_lock_s`.
    pub criterion: String,
    /// Its limit.
    pub limit: f64,
    /// The measured value (`None` when it cannot be measured on this stop).
    pub measured: Option<f64>,
    /// Repetition (seed) it failed on.
    pub seed: u64,
}

impl std::fmt::Display for Failure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let (cmp, what) = if self.criterion.starts_with("min_") { ("<", "minimum") } else { (">", "maximum") };
        match self.measured {
            Some(v) => write!(f, "{} = {v:.4} {cmp} {what} {} (seed {})", self.criterion, self.limit, self.seed),
            None => write!(
                f,
                "{}: not measured on this stop (ε needs a stop through 45 to 15 km/h; seed {})",
                self.criterion, self.seed
            ),
        }
    }
}

/// The outcome of one case.
#[derive(Debug, Clone, Serialize)]
pub struct Verdict {
    /// The case's name.
    pub name: String,
    /// Its scenario (case) name.
    pub scenario: String,
    /// The controller.
    pub controller: String,
    /// Every criterion met in every repetition.
    pub passed: bool,
    /// The failures, in criterion order.
    pub failures: Vec<Failure>,
    /// The worst repetition's row (largest ratio).
    pub row: Row,
    /// Wall time of all repetitions, s.
    pub wall_s: f64,
}

/// The criteria `row` fails.
pub fn failures(c: &Criteria, row: &Row, seed: u64) -> Vec<Failure> {
    let mut out = Vec::new();
    let mut check = |name: &str, limit: Option<f64>, measured: Option<f64>, max: bool| {
        let Some(limit) = limit else { return };
        let bad = match measured {
            None => true,
            Some(v) => !v.is_finite() || if max { v > limit } else { v < limit },
        };
        if bad {
            out.push(Failure { criterion: name.into(), limit, measured, seed });
        }
    };
    check("max_lock_s", c.max_lock_s, Some(row.lock_time_s), true);
    check("max_ratio", c.max_ratio, Some(row.ratio), true);
    check("min_epsilon", c.min_epsilon, row.adhesion_utilisation, false);
    check("max_slip", c.max_slip, Some(row.max_slip), true);
    check("max_distance_m", c.max_distance_m, Some(row.stopping_distance_m), true);
    if !row.stopped {
        out.push(Failure { criterion: "stopped".into(), limit: 1.0, measured: Some(0.0), seed });
    }
    out
}

/// Runs one case's repetitions: the verdict, and the worst repetition's
/// run (for the plots of a failed case).
pub fn run_one(sc: &SuiteCase, base: &crate::config::Config, seed: u64) -> (Verdict, crate::sim::SimRun) {
    run_one_with(sc, seed, &mut |s| run_case(base, &sc.case, sc.controller, s))
}

/// [`run_one`] with each repetition run by `run` (given its seed): in
/// process, or the plant over SocketCAN against an external controller.
pub fn run_one_with(
    sc: &SuiteCase,
    seed: u64,
    run: &mut dyn FnMut(u64) -> (crate::sim::SimRun, crate::report::Report),
) -> (Verdict, crate::sim::SimRun) {
    let started = std::time::Instant::now();
    let mut worst: Option<(Row, crate::sim::SimRun)> = None;
    let mut fails = Vec::new();
    for k in 0..u64::from(sc.repetitions) {
        let s = seed.wrapping_add(k);
        let (run, report) = run(s);
        let row = Row::of(&sc.case, &run, &report);
        fails.extend(failures(&sc.criteria, &row, s));
        if worst.as_ref().is_none_or(|(w, _)| row.ratio > w.ratio) {
            worst = Some((row, run));
        }
    }
    // `repetitions` is at least 1 (checked at load), so `worst` is set; the
    // fallback runs the case once more rather than fail.
    let (row, run) = worst.unwrap_or_else(|| {
        let (run, report) = run(seed);
        (Row::of(&sc.case, &run, &report), run)
    });
    let verdict = Verdict {
        name: sc.name.clone(),
        scenario: sc.case.name.clone(),
        controller: row.controller.clone(),
        passed: fails.is_empty(),
        failures: fails,
        row,
        wall_s: started.elapsed().as_secs_f64(),
    };
    (verdict, run)
}
