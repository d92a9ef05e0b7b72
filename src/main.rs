//! `abs-hil`: command-line entry point. A thin clap layer over the library:
//! it parses, calls and prints; every run is a library function.

use abs_hil::cli::{self, ConfigArgs, ControllerArgs, Error, LogArgs, OutputArgs, RtArgs, ScenarioArgs};
use abs_hil::config::Config;
use abs_hil::hil::{self, HilRun, PlantStart, RunError};
use abs_hil::output::{self, Format};
use abs_hil::{can, plot, report::Report, results, scenario, sim};
use clap::{Parser, Subcommand};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{Duration, Instant};

/// Hardware-in-the-loop CAN bench for antilock braking on an eddy-current
/// brake-by-wire vehicle.
#[derive(Debug, Parser)]
#[command(name = "abs-hil", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run the brake controller node on SocketCAN in real time (until
    /// SIGINT/SIGTERM; then a final safe command and a summary).
    Controller {
        /// CAN interface, e.g. vcan0 or can0.
        #[arg(long)]
        iface: String,
        #[command(flatten)]
        config: ConfigArgs,
        #[command(flatten)]
        controller: ControllerArgs,
        #[command(flatten)]
        output: OutputArgs,
        #[command(flatten)]
        rt: RtArgs,
        #[command(flatten)]
        phase: cli::PhaseArgs,
        #[command(flatten)]
        log: LogArgs,
    },
    /// Run the plant emulator node on SocketCAN in real time; when the
    /// vehicle stops, print the same report as `sim`.
    Plant {
        /// CAN interface.
        #[arg(long)]
        iface: String,
        #[command(flatten)]
        scenario: ScenarioArgs,
        #[command(flatten)]
        config: ConfigArgs,
        #[command(flatten)]
        output: OutputArgs,
        /// Seconds to hold the scenario at t = 0 until the controller reports
        /// Armed (0: start at once; at most 3600).
        #[arg(long, default_value = "10", value_parser = cli::parse_wait)]
        wait_s: Duration,
        /// Name of the controller on the other end, for the report.
        #[arg(long, default_value = "external")]
        controller_label: String,
        #[command(flatten)]
        rt: RtArgs,
        #[command(flatten)]
        log: LogArgs,
    },
    /// Both nodes in one process, on two sockets of the same interface, each
    /// on its own real-time thread: the one-command HIL check.
    Bench {
        /// CAN interface.
        #[arg(long)]
        iface: String,
        #[command(flatten)]
        scenario: ScenarioArgs,
        #[command(flatten)]
        controller: ControllerArgs,
        #[command(flatten)]
        config: ConfigArgs,
        #[command(flatten)]
        output: OutputArgs,
        /// Write the run's figures as SVG into this directory.
        #[arg(long, value_name = "DIR")]
        plot: Option<PathBuf>,
        #[command(flatten)]
        rt: RtArgs,
        #[command(flatten)]
        log: LogArgs,
    },
    /// Run a stop in one process on the in-process bus, faster than real time.
    Sim {
        #[command(flatten)]
        scenario: ScenarioArgs,
        #[command(flatten)]
        controller: ControllerArgs,
        #[command(flatten)]
        output: OutputArgs,
        /// Write the paper's figures for the run as SVG into this directory.
        #[arg(long, value_name = "DIR")]
        plot: Option<PathBuf>,
        #[command(flatten)]
        config: ConfigArgs,
        /// Fixed latency of the in-process bus, in whole milliseconds (0..1000).
        #[arg(long, default_value_t = 0, value_parser = clap::value_parser!(u64).range(0..=cli::MAX_BUS_LATENCY_MS))]
        bus_latency_ms: u64,
        #[command(flatten)]
        log: LogArgs,
    },
    /// Shortcut of `compare --set all`: the table of docs/RESULTS.md.
    Results {
        #[command(flatten)]
        config: ConfigArgs,
        /// Seed of the sensor noise.
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
    /// Time the real-time loop with real work and no CAN: both nodes on the
    /// in-process bus inside one real-time thread (scripts/rt-bench.sh runs
    /// it next to cyclictest).
    RtBench {
        #[command(flatten)]
        bench: cli::RtBenchArgs,
        #[command(flatten)]
        scenario: ScenarioArgs,
        #[command(flatten)]
        output: OutputArgs,
        #[command(flatten)]
        rt: RtArgs,
    },
    #[command(flatten)]
    League(abs_hil::league::LeagueCommand),
    /// Print the default configuration as TOML.
    Config,
    /// List the built-in scenarios.
    Scenarios,
    /// Print the CAN message table and worst-case bus load (from the DBC).
    CanSpec,
    #[command(flatten)]
    Log(abs_hil::logcmd::LogCommand),
    #[command(flatten)]
    Calib(abs_hil::calib::CalibCommand),
    /// Run a scenario suite with pass/fail verdicts and JUnit XML for CI.
    Suite(abs_hil::suite::cmd::SuiteArgs),
    /// Rig profiles: a rig's own DBC and message set (docs/hil.md).
    #[command(subcommand)]
    Rig(abs_hil::rig::cmd::RigCommand),
}

fn init_logging() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into());
    let _ =
        tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr).with_target(false).try_init();
}

/// Runs a SocketCAN command on a current-thread tokio runtime (signals,
/// monitors; the ticks run on their own real-time threads).
fn on_runtime<T>(f: impl std::future::Future<Output = Result<T, Error>>) -> Result<T, Error> {
    init_logging();
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().map_err(Error::Runtime)?;
    rt.block_on(f)
}

fn plot_run(dir: &Path, title: &str, cfg: &Config, trace: &abs_hil::trace::Trace) -> Result<usize, Error> {
    let (slip, radius) = (cfg.controller.abs.target_slip, cfg.vehicle.wheel_radius_m);
    Ok(plot::write_figures(dir, title, &trace.samples, slip, radius)?.len())
}

fn run(command: Command) -> Result<(), Error> {
    match command {
        Command::Controller { iface, config, controller, output, rt, phase, log } => {
            let cfg = controller.apply(config.load()?);
            let (bus, tap) = (hil::open_for(&iface, cfg.rig.0, can::CONTROLLER)?, log.tap(&iface)?);
            let summary = on_runtime(async {
                Ok(hil::run_controller_with(&cfg, bus, &rt.node(&iface), phase.phase(), hil::stop_on_signals()).await?)
            })?;
            log.finish(tap)?;
            Ok(output::print(&output.format().render(&summary))?)
        }
        Command::Plant { iface, scenario, config, output, wait_s, controller_label, rt, log } => {
            let (cfg, sc) = (config.load()?, scenario.load()?);
            let wait = (!wait_s.is_zero()).then_some(wait_s);
            let start = PlantStart { wait_for_controller: wait, seed: scenario.seed };
            let (bus, tap) = (hil::open_for(&iface, cfg.rig.0, can::PLANT)?, log.tap(&iface)?);
            let o = rt.node(&iface);
            let run: HilRun = on_runtime(async {
                Ok(hil::run_plant(&cfg, &sc, bus, &o, start, &controller_label, hil::stop_on_signals()).await?)
            })?;
            log.finish(tap)?;
            Ok(output::print(&output.format().render(&run))?)
        }
        Command::Bench { iface, scenario, controller, config, output, plot, rt, log } => {
            let (cfg, sc) = (controller.apply(config.load()?), scenario.load()?);
            let (cbus, pbus) =
                (hil::open_for(&iface, cfg.rig.0, can::CONTROLLER)?, hil::open_for(&iface, cfg.rig.0, can::PLANT)?);
            let (o, tap) = (rt.node(&iface), log.tap(&iface)?);
            let run = on_runtime(async {
                Ok(hil::run_bench(&cfg, &sc, cbus, pbus, &o, scenario.seed, hil::stop_on_signals()).await?)
            })?;
            log.finish(tap)?;
            output::print(&output.format().render(&run))?;
            if let Some(dir) = plot {
                plot_run(&dir, &format!("{} ({}, {iface})", sc.name, run.report.controller), &cfg, &run.trace)?;
            }
            Ok(())
        }
        Command::Sim { scenario, controller, output, plot, config, bus_latency_ms, log } => {
            let (cfg, sc) = (controller.apply(config.load()?), scenario.load()?);
            let started = Instant::now();
            let opts = sim::SimOptions { seed: scenario.seed, bus_latency_ms };
            let (run, frames) = sim::run_logged(&cfg, &sc, opts, log.wanted());
            let report = Report::from_run(&run, scenario.seed, started.elapsed().as_secs_f64());
            log.write(&frames)?;
            output::print(&output.format().render(&report))?;
            if let Some(dir) = plot {
                let n = plot_run(&dir, &format!("{} ({})", sc.name, report.controller), &cfg, &run.trace)?;
                if output.format() == Format::Text {
                    output::print(&format!("  figures                {n} SVG files in {}\n", dir.display()))?;
                }
            }
            Ok(())
        }
        Command::Results { config, seed } => Ok(output::print(&results::table(&config.load()?, seed)?)?),
        Command::RtBench { bench, scenario, output, rt } => {
            let sc = scenario.load()?;
            let r = hil::run_inprocess_rt(&Config::default(), &sc, rt.options(), bench.seconds, bench.work)
                .map_err(RunError::Thread)?;
            Ok(output::print(&output.format().render(&r))?)
        }
        Command::League(league) => Ok(league.run()?),
        Command::Config => Ok(output::print(&Config::default().to_toml())?),
        Command::Scenarios => Ok(output::print(&scenario::listing())?),
        Command::CanSpec => Ok(output::print(&can::spec_markdown())?),
        Command::Log(cmd) => Ok(cmd.run()?),
        Command::Calib(cmd) => Ok(cmd.run()?),
        Command::Rig(cmd) => Ok(cmd.run()?),
        Command::Suite(args) => Ok(args.run()?),
    }
}

fn main() -> ExitCode {
    match Cli::try_parse() {
        Ok(cli) => run(cli.command).map_or_else(|e| e.report(), |()| ExitCode::SUCCESS),
        Err(e) => cli::report_usage(&e),
    }
}
