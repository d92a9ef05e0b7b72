//! The controller league: `abs-hil compare` runs a set of cases
//! ([`crate::matrix`]) with several controllers in parallel and prints the
//! league table; `abs-hil sweep` runs one controller over a grid of its
//! parameters. docs/league.md describes both.
//!
//! Everything that decides (the runs, the rows, the table, the sweep grid)
//! is plain data in [`compare`], [`table`] and [`sweep`]; this module holds
//! the command line, the files and the progress bar.

pub mod compare;
pub mod cycles;
pub mod faults;
pub mod sweep;
pub mod table;

use crate::config::{Config, ConfigError, ControllerKind};
use crate::matrix::{self, Case, SetName};
use crate::output::{self, OutputError};
use crate::plot::PlotError;
use crate::scenario::{Scenario, ScenarioError};
use clap::{Args, Subcommand};
use compare::{Plan, Shard};
use indicatif::{ProgressBar, ProgressStyle};
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use sweep::Param;

/// The league's commands, flattened into `abs-hil`'s.
#[derive(Debug, Subcommand)]
pub enum LeagueCommand {
    /// Run a set of cases with several controllers, in parallel, and print
    /// the league table (markdown; docs/league.md explains it).
    Compare(CompareArgs),
    /// Run one controller over a grid of configuration values on a set of
    /// cases: a CSV row per combination and a heat map (docs/league.md).
    Sweep(SweepArgs),
}

/// Which cases run, on what.
#[derive(Debug, Clone, Args)]
pub struct CaseArgs {
    /// Built-in set of cases (see `abs-hil compare --list --set NAME`).
    #[arg(long, value_enum, default_value = "reduced", conflicts_with = "scenarios")]
    pub set: SetName,
    /// Comma-separated cases instead of a set: case names of `--set all`,
    /// built-in scenario names or scenario TOML files.
    #[arg(long, value_delimiter = ',', value_name = "LIST")]
    pub scenarios: Vec<String>,
    /// Seed of the sensor noise (the same for every run).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Base configuration (TOML; see `abs-hil config`); each case's changes
    /// apply on top of it.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
}

impl CaseArgs {
    /// The cases, in their fixed order.
    pub fn cases(&self) -> Result<Vec<Case>, LeagueError> {
        if self.scenarios.is_empty() {
            return Ok(self.set.cases());
        }
        let one = |name: &String| match matrix::find(name) {
            Some(case) => Ok(case),
            None => Ok(Case::nominal(Scenario::load(name)?)),
        };
        self.scenarios.iter().map(one).collect()
    }

    /// The base configuration.
    pub fn base(&self) -> Result<Config, LeagueError> {
        Ok(self.config.as_deref().map_or_else(|| Ok(Config::default()), Config::load)?)
    }

    /// The flags that chose the cases, as `compare` or `sweep` is given them.
    fn flags(&self) -> String {
        let mut s = if self.scenarios.is_empty() {
            format!("--set {}", self.set.name())
        } else {
            format!("--scenarios {}", self.scenarios.join(","))
        };
        if self.seed != 1 {
            s += &format!(" --seed {}", self.seed);
        }
        if let Some(c) = &self.config {
            s += &format!(" --config {}", c.display());
        }
        s
    }
}

/// A list of controllers: `all` or names separated by commas.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ControllerList(pub Vec<ControllerKind>);

impl ControllerList {
    /// Every registered controller, in the registry's order.
    pub fn all() -> Self {
        Self(<ControllerKind as clap::ValueEnum>::value_variants().to_vec())
    }

    /// Parses `all` or `smc,none,...` (each name once).
    pub fn parse(s: &str) -> Result<Self, String> {
        if s.trim() == "all" {
            return Ok(Self::all());
        }
        let mut kinds = Vec::new();
        for name in s.split(',').map(str::trim) {
            let kind = <ControllerKind as clap::ValueEnum>::from_str(name, true).map_err(|_| {
                let names: Vec<_> = Self::all().0.iter().map(|k| k.name()).collect();
                format!("unknown controller '{name}' (known: all, {})", names.join(", "))
            })?;
            if !kinds.contains(&kind) {
                kinds.push(kind);
            }
        }
        Ok(Self(kinds))
    }

    fn flag(&self) -> String {
        self.0.iter().map(|k| k.name()).collect::<Vec<_>>().join(",")
    }
}

/// `abs-hil compare`.
#[derive(Debug, Clone, Args)]
pub struct CompareArgs {
    /// The cases.
    #[command(flatten)]
    pub cases: CaseArgs,
    /// Controllers: `all` (every registered one) or a comma-separated list.
    #[arg(long, value_name = "LIST|all", default_value = "all", value_parser = ControllerList::parse)]
    pub controllers: ControllerList,
    /// Print exactly one JSON object with every row instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Also write DIR/compare.md, DIR/compare.json and the overlay plots
    /// `DIR/<case>/{slip_fl,slip_rl,vehicle_speed}.svg`.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Run only the cases k with k % n == i (0 <= i < n) and print that
    /// part; `--merge` joins the parts' JSON.
    #[arg(long, value_name = "i/n", value_parser = Shard::parse)]
    pub shard: Option<Shard>,
    /// Join the JSON parts of sharded runs (`--shard i/n --json`) into the
    /// one table, instead of running anything.
    #[arg(long, num_args = 1.., value_name = "FILE", conflicts_with_all = ["shard", "list", "scenarios", "set", "controllers", "seed", "config"])]
    pub merge: Vec<PathBuf>,
    /// List the cases of the set (or `--scenarios`) and exit.
    #[arg(long)]
    pub list: bool,
    /// Replace the block of FILE generated by this very command (markers
    /// `<!-- generated by `abs-hil compare ...`: begin/end -->`) with the
    /// table: `--set all --update-doc docs/RESULTS.md`.
    #[arg(long, value_name = "FILE", conflicts_with = "shard")]
    pub update_doc: Option<PathBuf>,
}

impl CompareArgs {
    /// The command line that makes this table (without shard, output and
    /// merge flags): what a generated block of a document is marked with.
    pub fn command(&self) -> String {
        let mut s = format!("abs-hil compare {}", self.cases.flags());
        if self.controllers != ControllerList::all() {
            s += &format!(" --controllers {}", self.controllers.flag());
        }
        s
    }
}

/// `abs-hil sweep`.
#[derive(Debug, Clone, Args)]
pub struct SweepArgs {
    /// The cases.
    #[command(flatten)]
    pub cases: CaseArgs,
    /// A configuration key and its values, `controller.abs.eta=1,3,10`
    /// (any key of `abs-hil config`); repeat for a grid.
    #[arg(long, required = true, value_name = "KEY=LIST", value_parser = Param::parse)]
    pub param: Vec<Param>,
    /// The controller swept.
    #[arg(long, value_enum, default_value_t = ControllerKind::Smc)]
    pub controller: ControllerKind,
    /// Also write DIR/sweep.csv and the heat map DIR/sweep.svg.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

/// What ends a league command.
#[derive(Debug, thiserror::Error)]
pub enum LeagueError {
    /// The base configuration.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// A scenario of `--scenarios`.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// A `--param` value that does not make a valid configuration.
    #[error("--param {param}: {message}")]
    Param {
        /// The key and value.
        param: String,
        /// Why.
        message: String,
    },
    /// A `--merge` part that cannot be read or does not fit the others.
    #[error("--merge {path}: {message}")]
    Merge {
        /// The part.
        path: PathBuf,
        /// Why.
        message: String,
    },
    /// An `--update-doc` file without this command's markers.
    #[error("--update-doc {path}: {message}")]
    Doc {
        /// The document.
        path: PathBuf,
        /// Why.
        message: String,
    },
    /// A result file could not be written.
    #[error("{path}: {source}")]
    Write {
        /// The file or directory.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// A figure.
    #[error(transparent)]
    Plot(#[from] PlotError),
    /// Standard output.
    #[error(transparent)]
    Output(#[from] OutputError),
    /// A profile of `--set sensor-cycles`.
    #[error(transparent)]
    Rig(#[from] crate::can::rig::RigError),
}

impl LeagueError {
    /// 2 for bad input (configuration, scenarios, parameters, parts,
    /// documents), 1 for failures to write.
    pub fn exit_code(&self) -> u8 {
        match self {
            Self::Config(e) => e.exit_code(),
            Self::Scenario(e) => e.exit_code(),
            Self::Param { .. } | Self::Merge { .. } | Self::Doc { .. } => 2,
            Self::Write { .. } => 1,
            Self::Plot(e) => e.exit_code(),
            Self::Output(e) => e.exit_code(),
            Self::Rig(e) => e.exit_code(),
        }
    }
}

impl LeagueCommand {
    /// Runs the command; prints to stdout, the progress bar to stderr.
    pub fn run(self) -> Result<(), LeagueError> {
        match self {
            Self::Compare(args) => compare_command(&args),
            Self::Sweep(args) => sweep_command(&args),
        }
    }
}

/// A progress bar on stderr, hidden when stderr is not a terminal.
pub(crate) fn progress(runs: usize, what: &str) -> ProgressBar {
    if !std::io::stderr().is_terminal() {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new(runs as u64);
    if let Ok(style) = ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} runs, {elapsed} (ETA {eta})") {
        bar.set_style(style.progress_chars("=> "));
    }
    bar.set_message(what.to_string());
    bar
}

pub(crate) fn write(path: &Path, text: &str) -> Result<(), LeagueError> {
    std::fs::write(path, text).map_err(|source| LeagueError::Write { path: path.into(), source })
}

pub(crate) fn create_dir(dir: &Path) -> Result<(), LeagueError> {
    std::fs::create_dir_all(dir).map_err(|source| LeagueError::Write { path: dir.into(), source })
}

fn compare_command(args: &CompareArgs) -> Result<(), LeagueError> {
    if args.list {
        return Ok(output::print(&table::listing(&args.cases.cases()?))?);
    }
    if args.merge.is_empty() && args.cases.scenarios.is_empty() && args.cases.set == SetName::Faults {
        return fault_matrix(args);
    }
    if args.merge.is_empty() && args.cases.scenarios.is_empty() && args.cases.set == SetName::SensorCycles {
        return sensor_cycles(args);
    }
    let (result, plots) = if args.merge.is_empty() {
        let (base, cases) = (args.cases.base()?, args.cases.cases()?);
        let plan = Plan { base: &base, cases: &cases, controllers: &args.controllers.0, seed: args.cases.seed };
        compare::run(&plan, &args.command(), args.shard, args.out.is_some())
    } else {
        (compare::merge(&compare::read_parts(&args.merge)?)?, vec![])
    };
    let text = table::markdown(&result) + &table::timing(&result);
    let json = serde_json::to_string(&result).unwrap_or_else(|e| format!("{{\"error\":\"{e}\"}}")) + "\n";
    if let Some(dir) = &args.out {
        create_dir(dir)?;
        write(&dir.join("compare.md"), &text)?;
        write(&dir.join("compare.json"), &json)?;
        compare::write_plots(dir, &plots)?;
    }
    if let Some(doc) = &args.update_doc {
        table::update_doc(doc, &result.command, &table::markdown(&result))?;
    }
    Ok(output::print(if args.json { &json } else { &text })?)
}

/// `compare --set faults`: the fault matrix with the base configuration's
/// controller (not a league: `--controllers` does not apply).
fn fault_matrix(args: &CompareArgs) -> Result<(), LeagueError> {
    let text = faults::table(&args.cases.base()?, args.cases.seed);
    if let Some(doc) = &args.update_doc {
        table::update_doc(doc, faults::COMMAND, &text)?;
    }
    Ok(output::print(&text)?)
}

/// `compare --set sensor-cycles`: what slower wheel-speed frames cost, with
/// the base configuration's controller.
fn sensor_cycles(args: &CompareArgs) -> Result<(), LeagueError> {
    let text = cycles::table(&args.cases.base()?, args.cases.seed)?;
    if let Some(doc) = &args.update_doc {
        table::update_doc(doc, cycles::COMMAND, &text)?;
    }
    Ok(output::print(&text)?)
}

fn sweep_command(args: &SweepArgs) -> Result<(), LeagueError> {
    let (mut base, cases) = (args.cases.base()?, args.cases.cases()?);
    base.controller.abs.kind = args.controller;
    let grid = sweep::grid(&base, &args.param)?;
    let rows = sweep::run(&grid, &cases, args.cases.seed);
    let csv = sweep::csv(&args.param, &rows);
    if let Some(dir) = &args.out {
        create_dir(dir)?;
        write(&dir.join("sweep.csv"), &csv)?;
        let title = format!("mean distance ratio, {} on {}", args.controller.name(), args.cases.flags());
        sweep::heat_map(&dir.join("sweep.svg"), &title, &args.param, &rows)?;
    }
    Ok(output::print(&csv)?)
}
