//! `abs-hil suite FILE [--junit OUT.xml] [--out DIR] [--json]`.

use super::{junit, run_one, Suite, SuiteError, Verdict};
use crate::config::Config;
use crate::output;
use clap::Args;
use rayon::prelude::*;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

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
        let results: Vec<_> = suite
            .cases
            .par_iter()
            .map(|c| {
                let r = run_one(c, &base, self.seed);
                bar.inc(1);
                r
            })
            .collect();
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
