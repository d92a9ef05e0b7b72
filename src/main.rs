//! `abs-hil`: command-line entry point. Thin layer over the library.

use abs_hil::config::{Config, ControllerKind};
use abs_hil::report::Report;
use abs_hil::scenario::{self, Scenario};
use abs_hil::{can, plot, sim};
use clap::{Parser, Subcommand, ValueEnum};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

/// Hardware-in-the-loop CAN bench for antilock braking on an eddy-current
/// brake-by-wire vehicle.
#[derive(Debug, Parser)]
#[command(name = "abs-hil", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum ControllerArg {
    /// Sliding mode with SAT boundary layer (Anwar & Zheng 2007).
    Smc,
    /// No ABS: the driver's torque passes straight through.
    None,
}

impl From<ControllerArg> for ControllerKind {
    fn from(c: ControllerArg) -> Self {
        match c {
            ControllerArg::Smc => ControllerKind::Smc,
            ControllerArg::None => ControllerKind::None,
        }
    }
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run a stop in one process on the in-process bus, faster than real time.
    Sim {
        /// Built-in scenario name (see `abs-hil scenarios`) or a TOML file.
        #[arg(long, default_value = "wet-jennite")]
        scenario: String,
        /// ABS law.
        #[arg(long, value_enum, default_value = "smc")]
        controller: ControllerArg,
        /// Print exactly one JSON object on stdout instead of the text report.
        #[arg(long)]
        json: bool,
        /// Write the paper's figures for the run as SVG into this directory.
        #[arg(long, value_name = "DIR")]
        plot: Option<PathBuf>,
        /// Vehicle, ECB and controller parameters (TOML; see `abs-hil config`).
        #[arg(long, value_name = "FILE")]
        config: Option<PathBuf>,
        /// Seed of the sensor noise.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Fixed latency of the in-process bus, in whole milliseconds.
        #[arg(long, default_value_t = 0)]
        bus_latency_ms: u64,
    },
    /// Run every built-in scenario with `smc` and `none` and print the
    /// markdown table of docs/RESULTS.md.
    Results {
        /// Vehicle, ECB and controller parameters (TOML).
        #[arg(long, value_name = "FILE")]
        config: Option<PathBuf>,
        /// Seed of the sensor noise.
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
    /// Print the default configuration as TOML.
    Config,
    /// List the built-in scenarios.
    Scenarios,
    /// Print the CAN message table and worst-case bus load (from the DBC).
    CanSpec,
}

/// An error that ends the program: message and exit code.
struct Fail(u8, String);

fn load_config(path: Option<&PathBuf>) -> Result<Config, Fail> {
    match path {
        Some(p) => Config::load(p).map_err(|e| Fail(2, e.to_string())),
        None => Ok(Config::default()),
    }
}

fn run() -> Result<(), Fail> {
    let cli = Cli::parse();
    match cli.command {
        Command::Sim { scenario, controller, json, plot: plot_dir, config, seed, bus_latency_ms } => {
            let mut cfg = load_config(config.as_ref())?;
            cfg.controller.abs.kind = controller.into();
            let sc = Scenario::load(&scenario).map_err(|e| Fail(2, e.to_string()))?;
            let started = Instant::now();
            let run = sim::run(&cfg, &sc, sim::SimOptions { seed, bus_latency_ms });
            let wall = started.elapsed().as_secs_f64();
            let report = Report::from_run(&run, seed, wall);
            if json {
                println!("{}", report.to_json());
            } else {
                print!("{}", report.to_text());
            }
            if let Some(dir) = plot_dir {
                let title = format!("{} ({})", sc.name, report.controller);
                let files = plot::write_figures(
                    &dir,
                    &title,
                    &run.trace.samples,
                    cfg.controller.abs.target_slip,
                    cfg.vehicle.wheel_radius_m,
                )
                .map_err(|e| Fail(1, e.to_string()))?;
                if !json {
                    println!("  figures                {} SVG files in {}", files.len(), dir.display());
                }
            }
            Ok(())
        }
        Command::Results { config, seed } => {
            let base = load_config(config.as_ref())?;
            let mut reports = Vec::new();
            for (name, _) in scenario::BUILTINS {
                let sc = Scenario::load(name).map_err(|e| Fail(2, e.to_string()))?;
                for kind in [ControllerKind::Smc, ControllerKind::None] {
                    let mut cfg = base.clone();
                    cfg.controller.abs.kind = kind;
                    let started = Instant::now();
                    let run = sim::run(&cfg, &sc, sim::SimOptions { seed, bus_latency_ms: 0 });
                    reports.push(Report::from_run(&run, seed, started.elapsed().as_secs_f64()));
                }
            }
            print!("{}", abs_hil::report::results_table(&reports));
            Ok(())
        }
        Command::Config => {
            print!("{}", Config::default().to_toml());
            Ok(())
        }
        Command::Scenarios => {
            for (name, desc) in scenario::BUILTINS {
                println!("{name:<16} {desc}");
            }
            Ok(())
        }
        Command::CanSpec => {
            print!("{}", can::spec_markdown());
            Ok(())
        }
    }
}

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(Fail(code, msg)) => {
            eprintln!("abs-hil: error: {msg}");
            ExitCode::from(code)
        }
    }
}
