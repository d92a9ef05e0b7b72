//! `abs-hil suite FILE [--junit OUT.xml] [--out DIR] [--json]`.

use super::{junit, run_one, run_one_with, RigChoice, Suite, SuiteError, Verdict};
use crate::config::{Config, RigRef};
use crate::hil::{self, RunError};
use crate::matrix::Case;
use crate::output;
use crate::report::Report;
use crate::sim::SimRun;
use clap::Args;
use rayon::prelude::*;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

/// Run a scenario suite with pass/fail verdicts (exit 0 all pass, 1 any
/// fails, 2 bad input).
#[derive(Debug, Args)]
pub struct SuiteArgs {
    /// The suite (TOML; see suites/ and docs/scenarios.md).
    pub file: PathBuf,
    /// Write the verdicts as JUnit XML here.
    #[arg(long, value_name = "OUT.xml")]
    pub junit: Option<PathBuf>,
    /// Write a markdown report here, with the plots of the failed cases.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Print the verdicts as JSON.
    #[arg(long)]
    pub json: bool,
    /// Seed of the sensor noise of the first repetition (then +1 each).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Base configuration (TOML); each case's changes apply on top of it.
    #[arg(long, value_name = "FILE")]
    pub config: Vec<PathBuf>,
    /// A rig profile for every case that does not name its own (`rig` key).
    #[arg(long, value_name = "FILE")]
    pub rig: Option<PathBuf>,
    /// Run the plant over SocketCAN on this interface, one case after the
    /// other, against the controller already on the bus (the rig's ECU):
    /// the cases' `controller` does not apply.
    #[arg(long, value_name = "IF")]
    pub iface: Option<String>,
}

/// The profiles of the cases, compiled once each (a case's own, else
/// `--rig`, else the built-in one), with the base configuration's wheel
/// radius.
fn profiles(suite: &Suite, base: &Config, cli_rig: Option<&PathBuf>) -> Result<Vec<RigRef>, SuiteError> {
    let mut compiled: Vec<(PathBuf, RigRef)> = Vec::new();
    let mut out = Vec::with_capacity(suite.cases.len());
    for c in &suite.cases {
        let choice =
            c.rig.clone().or_else(|| cli_rig.map(|p| RigChoice { path: p.clone(), key: "--rig".into(), line: 0 }));
        let Some(choice) = choice else {
            out.push(RigRef::default());
            continue;
        };
        if let Some((_, r)) = compiled.iter().find(|(p, _)| *p == choice.path) {
            out.push(*r);
            continue;
        }
        let rig =
            crate::rig::profile::load(&choice.path, base.vehicle.wheel_radius_m).map_err(|e| SuiteError::Invalid {
                path: suite.path.clone(),
                line: choice.line,
                key: choice.key.clone(),
                problem: e.to_string(),
            })?;
        let r = RigRef::leak(rig);
        compiled.push((choice.path, r));
        out.push(r);
    }
    Ok(out)
}

/// One repetition of a case as the plant over SocketCAN on `iface`, against
/// the controller on the bus; the plant waits up to 10 s for it to arm.
fn plant_over(iface: &str, cfg: &Config, case: &Case, seed: u64) -> Result<(SimRun, Report), RunError> {
    let bus = hil::open_for(iface, cfg.rig.0, crate::can::PLANT)?;
    let o = hil::NodeOptions { iface: iface.into(), rt: crate::rt::RtOptions::default() };
    let start = hil::PlantStart { wait_for_controller: Some(std::time::Duration::from_secs(10)), seed };
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().map_err(RunError::Thread)?;
    let label = format!("external ({iface})");
    let stop = Arc::new(AtomicBool::new(false));
    let run = rt.block_on(hil::run_plant(cfg, &case.scenario, bus, &o, start, &label, stop))?;
    let sim = SimRun {
        scenario: case.scenario.clone(),
        controller: cfg.controller.abs.kind,
        config: cfg.clone(),
        trace: run.trace,
        frames: Default::default(),
        detections: Default::default(),
        injected: Vec::new(),
    };
    Ok((sim, run.report))
}

/// Now in UTC as ISO 8601 (`2026-12-15T04:20:00`), for JUnit's timestamp.
fn utc_now() -> String {
    let secs = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs());
    let days = i64::try_from(secs / 86_400).unwrap_or(0);
    let (y, m, d) = crate::log::io::civil_from_days(days);
    let t = secs % 86_400;
    format!("{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}", t / 3600, t / 60 % 60, t % 60)
}

fn write_file(path: &Path, text: &str) -> Result<(), SuiteError> {
    std::fs::write(path, text).map_err(|source| SuiteError::Write { path: path.into(), source })
}

fn text_report(suite: &Suite, verdicts: &[Verdict]) -> String {
    let mut o = String::new();
    let _ = writeln!(o, "suite {} ({})", suite.name, suite.path.display());
    for v in verdicts {
        let mark = if v.passed { "PASS" } else { "FAIL" };
        let _ = writeln!(o, "  {mark}  {:<48} ratio {:.3}  lock {:.2} s", v.name, v.row.ratio, v.row.lock_time_s);
        for f in &v.failures {
            let _ = writeln!(o, "          {f}");
        }
    }
    let failed = verdicts.iter().filter(|v| !v.passed).count();
    let _ = writeln!(o, "{} passed, {failed} failed", verdicts.len() - failed);
    o
}

fn markdown(suite: &Suite, verdicts: &[Verdict], plots: &[(String, String)]) -> String {
    let mut o = format!("# Suite {}\n\n`abs-hil suite {}`\n\n", suite.name, suite.path.display());
    o.push_str("| case | controller | verdict | ratio | ε | lock s | max slip | failed criteria |\n|---|---|---|---|---|---|---|---|\n");
    for v in verdicts {
        let r = &v.row;
        let eps = crate::league::table::f3(r.adhesion_utilisation);
        let why: Vec<String> = v.failures.iter().map(|f| f.to_string()).collect();
        let _ = writeln!(
            o,
            "| {} | {} | {} | {:.3} | {eps} | {:.2} | {:.2} | {} |",
            v.name,
            v.controller,
            if v.passed { "pass" } else { "**fail**" },
            r.ratio,
            r.lock_time_s,
            r.max_slip,
            why.join("; ")
        );
    }
    for (name, dir) in plots {
        let _ = writeln!(o, "\n## {name} (failed)\n\n![slip]({dir}/slip.svg)\n![speed]({dir}/speed.svg)");
    }
    o
}

/// The cases one after the other as the plant over SocketCAN on `iface`,
/// against the controller on the bus.
fn over_iface(
    suite: &Suite,
    base: &Config,
    rigs: &[RigRef],
    iface: &str,
    seed: u64,
    bar: &indicatif::ProgressBar,
) -> Result<Vec<(Verdict, SimRun)>, SuiteError> {
    let mut out = Vec::with_capacity(suite.cases.len());
    for (k, (c, rig)) in suite.cases.iter().zip(rigs).enumerate() {
        if k > 0 {
            // The plant stays silent between stops long enough
            // for the controller to see the stop end and re-arm
            // (`node::REARM_AFTER`; docs/scenarios.md).
            std::thread::sleep(crate::node::REARM_AFTER + std::time::Duration::from_millis(500));
        }
        let cfg = Config { rig: *rig, ..c.case.config(base) };
        let renamed;
        let c = if c.named {
            c
        } else {
            renamed = super::SuiteCase { name: format!("{} (external)", c.case.name), ..c.clone() };
            &renamed
        };
        let mut failed = None;
        let r = run_one_with(c, seed, &mut |seed| {
            plant_over(iface, &cfg, &c.case, seed).unwrap_or_else(|e| {
                failed.get_or_insert(e.to_string());
                crate::league::compare::run_case(&cfg, &c.case, c.controller, seed)
            })
        });
        if let Some(problem) = failed {
            return Err(SuiteError::Run { iface: iface.to_string(), case: c.name.clone(), problem });
        }
        out.push(r);
        bar.inc(1);
    }
    Ok(out)
}

impl SuiteArgs {
    /// Runs the suite: verdicts printed, JUnit and the report written; an
    /// error (exit 1) when any case failed.
    pub fn run(&self) -> Result<(), SuiteError> {
        let suite = Suite::load(&self.file)?;
        let base: Config = crate::calib::load_merged(&self.config).map_err(|e| SuiteError::Invalid {
            path: self.file.clone(),
            line: 0,
            key: "--config".into(),
            problem: e.to_string(),
        })?;
        let started = std::time::Instant::now();
        let timestamp = utc_now();
        let bar = indicatif::ProgressBar::new(suite.cases.len() as u64);
        bar.set_style(
            indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} cases {elapsed}")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        let rigs = profiles(&suite, &base, self.rig.as_ref())?;
        let results: Vec<_> = match &self.iface {
            None => suite
                .cases
                .par_iter()
                .zip(&rigs)
                .map(|(c, rig)| {
                    let r = run_one(c, &Config { rig: *rig, ..base.clone() }, self.seed);
                    bar.inc(1);
                    r
                })
                .collect(),
            Some(iface) => over_iface(&suite, &base, &rigs, iface, self.seed, &bar)?,
        };
        bar.finish_and_clear();
        let wall = started.elapsed().as_secs_f64();
        let verdicts: Vec<Verdict> = results.iter().map(|(v, _)| v.clone()).collect();
        if let Some(path) = &self.junit {
            write_file(path, &junit::document(&suite.name, &verdicts, wall, &timestamp))?;
        }
        if let Some(dir) = &self.out {
            std::fs::create_dir_all(dir).map_err(|source| SuiteError::Write { path: dir.clone(), source })?;
            let mut plots = Vec::new();
            for (k, (v, run)) in results.iter().enumerate().filter(|(_, (v, _))| !v.passed) {
                let sub = format!("case-{k:03}");
                let cfg = &run.config;
                let (slip, radius) = (cfg.controller.abs.target_slip, cfg.vehicle.wheel_radius_m);
                crate::plot::write_figures(&dir.join(&sub), &v.name, &run.trace.samples, slip, radius)?;
                plots.push((v.name.clone(), sub));
            }
            write_file(&dir.join("report.md"), &markdown(&suite, &verdicts, &plots))?;
        }
        let text = if self.json {
            serde_json::to_string_pretty(&verdicts).unwrap_or_default() + "\n"
        } else {
            text_report(&suite, &verdicts)
        };
        output::print(&text)?;
        let failed = verdicts.iter().filter(|v| !v.passed).count();
        if failed > 0 {
            return Err(SuiteError::Failed { failed, total: verdicts.len() });
        }
        Ok(())
    }
}
