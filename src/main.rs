//! `abs-hil`: command-line entry point. Thin layer over the library.

use abs_hil::config::{Config, ControllerKind};
use abs_hil::hil::{self, NodeRunStats, PlantStart};
use abs_hil::linux_can::SocketCanBus;
use abs_hil::report::{HilSummary, Report};
use abs_hil::rt::RtOptions;
use abs_hil::scenario::{self, Scenario};
use abs_hil::sim::FrameCounts;
use abs_hil::{can, plot, sim};
use clap::{Args, Parser, Subcommand, ValueEnum};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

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

/// Real-time loop settings shared by the SocketCAN nodes.
#[derive(Debug, Clone, Copy, Args)]
struct RtArgs {
    /// Tick rate of the real-time loop.
    #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(u32).range(1..=10_000))]
    rate_hz: u32,
    /// Run the loop SCHED_FIFO at this priority (1..99; needs privileges,
    /// else a warning and SCHED_OTHER).
    #[arg(long, value_parser = clap::value_parser!(i32).range(1..=99))]
    rt_priority: Option<i32>,
    /// Pin the loop thread to this CPU (bench: the plant takes the next one).
    #[arg(long)]
    cpu: Option<usize>,
    /// Lock all memory (mlockall) before looping.
    #[arg(long)]
    mlock: bool,
}

impl RtArgs {
    fn options(&self) -> RtOptions {
        RtOptions { rate_hz: self.rate_hz, rt_priority: self.rt_priority, cpu: self.cpu, lock_memory: self.mlock }
    }
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run the brake controller node on SocketCAN in real time (until
    /// SIGINT/SIGTERM; then a final safe command and a summary).
    Controller {
        /// CAN interface, e.g. vcan0 or can0.
        #[arg(long)]
        iface: String,
        /// Vehicle, ECB and controller parameters (TOML).
        #[arg(long, value_name = "FILE")]
        config: Option<PathBuf>,
        /// ABS law.
        #[arg(long, value_enum, default_value = "smc")]
        controller: ControllerArg,
        /// Print the summary as one JSON object on stdout.
        #[arg(long)]
        json: bool,
        #[command(flatten)]
        rt: RtArgs,
    },
    /// Run the plant emulator node on SocketCAN in real time; when the
    /// vehicle stops, print the same report as `sim`.
    Plant {
        /// CAN interface.
        #[arg(long)]
        iface: String,
        /// Built-in scenario name or TOML file.
        #[arg(long)]
        scenario: String,
        /// Vehicle, ECB and controller parameters (TOML).
        #[arg(long, value_name = "FILE")]
        config: Option<PathBuf>,
        /// Seed of the sensor noise.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Print the report as one JSON object on stdout.
        #[arg(long)]
        json: bool,
        /// Seconds to hold the scenario at t = 0 until the controller reports
        /// Armed (0: start at once).
        #[arg(long, default_value_t = 10.0)]
        wait_s: f64,
        /// Name of the controller on the other end, for the report.
        #[arg(long, default_value = "external")]
        controller_label: String,
        #[command(flatten)]
        rt: RtArgs,
    },
    /// Both nodes in one process, on two sockets of the same interface, each
    /// on its own real-time thread: the one-command HIL check.
    Bench {
        /// CAN interface.
        #[arg(long)]
        iface: String,
        /// Built-in scenario name or TOML file.
        #[arg(long, default_value = "wet-jennite")]
        scenario: String,
        /// ABS law.
        #[arg(long, value_enum, default_value = "smc")]
        controller: ControllerArg,
        /// Vehicle, ECB and controller parameters (TOML).
        #[arg(long, value_name = "FILE")]
        config: Option<PathBuf>,
        /// Seed of the sensor noise.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Print the report as one JSON object on stdout.
        #[arg(long)]
        json: bool,
        /// Write the run's figures as SVG into this directory.
        #[arg(long, value_name = "DIR")]
        plot: Option<PathBuf>,
        #[command(flatten)]
        rt: RtArgs,
    },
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
    /// Time the real-time loop with real work and no CAN: both nodes on the
    /// in-process bus inside one real-time thread (scripts/rt-bench.sh runs
    /// it next to cyclictest).
    RtBench {
        /// How long to run.
        #[arg(long, default_value_t = 10.0)]
        seconds: f64,
        /// Built-in scenario name or TOML file (restarted at each standstill).
        #[arg(long, default_value = "wet-jennite")]
        scenario: String,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
        #[command(flatten)]
        rt: RtArgs,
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

fn init_logging() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into());
    let _ =
        tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr).with_target(false).try_init();
}

fn runtime() -> Result<tokio::runtime::Runtime, Fail> {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| Fail(1, format!("tokio runtime: {e}")))
}

/// Sets `stop` on SIGINT or SIGTERM.
fn watch_signals(stop: Arc<AtomicBool>) {
    tokio::spawn(async move {
        use tokio::signal::unix::{signal, SignalKind};
        let (Ok(mut term), Ok(mut int)) = (signal(SignalKind::terminate()), signal(SignalKind::interrupt())) else {
            tracing::warn!("cannot install signal handlers");
            return;
        };
        tokio::select! {
            _ = term.recv() => tracing::info!("SIGTERM: stopping"),
            _ = int.recv() => tracing::info!("SIGINT: stopping"),
        }
        stop.store(true, Ordering::Release);
    });
}

fn open(iface: &str, ids: &[u32]) -> Result<SocketCanBus, Fail> {
    SocketCanBus::open(iface, ids).map_err(|e| Fail(2, e.to_string()))
}

fn join<T>(h: std::thread::JoinHandle<T>) -> Result<T, Fail> {
    h.join().map_err(|_| Fail(1, "real-time thread panicked".into()))
}

fn controller_stats(
    iface: &str,
    rt: &RtOptions,
    r: &abs_hil::rt::RtReport,
    node: &abs_hil::node::ControllerNode,
    bus: &SocketCanBus,
    late: &hil::NsHistogram,
    lat: &hil::NsHistogram,
) -> NodeRunStats {
    let mut s = NodeRunStats::new(iface, rt, r, &bus.stats, &node.stats, late);
    s.sensor_to_duty_latency = Some(lat.percentiles());
    s.sensor_timeouts = Some(node.sensor_timeouts);
    s.degraded_ticks = Some(node.degraded_ticks);
    s
}

fn run_controller(iface: &str, cfg: &Config, rt_opts: RtOptions, json: bool) -> Result<(), Fail> {
    init_logging();
    let bus = open(iface, &hil::controller_ids())?;
    let rt = runtime()?;
    rt.block_on(async {
        let stop = Arc::new(AtomicBool::new(false));
        let done = Arc::new(AtomicBool::new(false));
        watch_signals(stop.clone());
        let (handle, rings) = hil::spawn_controller(cfg, bus, rt_opts, stop, done.clone())
            .map_err(|e| Fail(1, format!("cannot start the real-time thread: {e}")))?;
        tracing::info!(iface, rate_hz = rt_opts.rate_hz, "controller started: Idle until fresh sensor frames arrive");
        let (late, lat) = hil::monitor_controller(rings, done).await;
        let (r, node, bus) = join(handle)?;
        for w in &r.warnings {
            tracing::warn!("{w}");
        }
        let stats = controller_stats(iface, &rt_opts, &r, &node, &bus, &late, &lat);
        if json {
            println!("{}", serde_json::to_string(&stats).map_err(|e| Fail(1, e.to_string()))?);
        } else {
            print!("{}", stats.to_text("controller"));
        }
        Ok(())
    })
}

#[allow(clippy::too_many_arguments)]
fn run_plant(
    iface: &str,
    cfg: &Config,
    sc: &Scenario,
    seed: u64,
    wait: Option<Duration>,
    label: &str,
    rt_opts: RtOptions,
    json: bool,
) -> Result<(), Fail> {
    init_logging();
    let bus = open(iface, &hil::plant_ids())?;
    let rt = runtime()?;
    rt.block_on(async {
        let stop = Arc::new(AtomicBool::new(false));
        let done = Arc::new(AtomicBool::new(false));
        watch_signals(stop.clone());
        let started = Instant::now();
        let (handle, rings) =
            hil::spawn_plant(cfg, sc, bus, rt_opts, PlantStart { wait_for_controller: wait, seed }, stop, done.clone())
                .map_err(|e| Fail(1, format!("cannot start the real-time thread: {e}")))?;
        tracing::info!(iface, scenario = %sc.name, "plant started");
        let late = hil::monitor_plant(rings, done).await;
        let (r, node, bus, trace) = join(handle)?;
        let mut stats = NodeRunStats::new(iface, &rt_opts, &r, &bus.stats, &node.stats, &late);
        stats.duty_timeouts = Some(node.duty_timeouts);
        let frames =
            FrameCounts { sent: node.stats.sent, received: node.stats.received, rejected: node.stats.rejected() };
        let mut report =
            Report::from_trace(sc, label, cfg, &trace.samples, frames, seed, started.elapsed().as_secs_f64());
        report.hil = Some(HilSummary { plant: stats, controller: None });
        emit(&report, json);
        Ok(())
    })
}

fn emit(report: &Report, json: bool) {
    if json {
        println!("{}", report.to_json());
    } else {
        print!("{}", report.to_text());
    }
}

#[allow(clippy::too_many_arguments)]
fn run_bench(
    iface: &str,
    cfg: &Config,
    sc: &Scenario,
    seed: u64,
    rt_opts: RtOptions,
    json: bool,
    plot_dir: Option<&PathBuf>,
) -> Result<(), Fail> {
    init_logging();
    let ctrl_bus = open(iface, &hil::controller_ids())?;
    let plant_bus = open(iface, &hil::plant_ids())?;
    let plant_opts = RtOptions { cpu: rt_opts.cpu.map(|c| c + 1), ..rt_opts };
    let rt = runtime()?;
    rt.block_on(async {
        let stop_plant = Arc::new(AtomicBool::new(false));
        let (plant_done, ctrl_done) = (Arc::new(AtomicBool::new(false)), Arc::new(AtomicBool::new(false)));
        // The plant finishing the stop is what stops the controller (its
        // final safe command), within one tick.
        let stop_ctrl = plant_done.clone();
        watch_signals(stop_plant.clone());
        let started = Instant::now();
        let thread_err = |e: std::io::Error| Fail(1, format!("cannot start a real-time thread: {e}"));
        let (ch, crings) =
            hil::spawn_controller(cfg, ctrl_bus, rt_opts, stop_ctrl.clone(), ctrl_done.clone()).map_err(thread_err)?;
        let (ph, prings) = hil::spawn_plant(
            cfg,
            sc,
            plant_bus,
            plant_opts,
            PlantStart { wait_for_controller: Some(Duration::from_secs(10)), seed },
            stop_plant,
            plant_done.clone(),
        )
        .map_err(thread_err)?;
        let cmon = tokio::spawn(hil::monitor_controller(crings, ctrl_done));
        let late_p = hil::monitor_plant(prings, plant_done).await;
        let (late_c, lat_c) = cmon.await.map_err(|e| Fail(1, format!("monitor: {e}")))?;
        let (pr, pnode, pbus, trace) = join(ph)?;
        let (cr, cnode, cbus) = join(ch)?;
        let mut pstats = NodeRunStats::new(iface, &plant_opts, &pr, &pbus.stats, &pnode.stats, &late_p);
        pstats.duty_timeouts = Some(pnode.duty_timeouts);
        let cstats = controller_stats(iface, &rt_opts, &cr, &cnode, &cbus, &late_c, &lat_c);
        let frames = FrameCounts {
            sent: pnode.stats.sent + cnode.stats.sent,
            received: pnode.stats.received + cnode.stats.received,
            rejected: pnode.stats.rejected() + cnode.stats.rejected(),
        };
        let label = abs_hil::report::controller_name(cfg.controller.abs.kind);
        let mut report =
            Report::from_trace(sc, label, cfg, &trace.samples, frames, seed, started.elapsed().as_secs_f64());
        report.hil = Some(HilSummary { plant: pstats, controller: Some(cstats) });
        emit(&report, json);
        if let Some(dir) = plot_dir {
            let title = format!("{} ({}, {iface})", sc.name, label);
            plot::write_figures(
                dir,
                &title,
                &trace.samples,
                cfg.controller.abs.target_slip,
                cfg.vehicle.wheel_radius_m,
            )
            .map_err(|e| Fail(1, e.to_string()))?;
        }
        Ok(())
    })
}

/// The plant steps its physics, and is scored, in 1 ms ticks: the DBC's
/// cycle time.
fn plant_rate(rt: &RtArgs) -> Result<(), Fail> {
    if rt.rate_hz == 1000 {
        Ok(())
    } else {
        Err(Fail(2, format!("--rate-hz {}: the plant runs at 1000 Hz, the DBC cycle time of its frames", rt.rate_hz)))
    }
}

fn run() -> Result<(), Fail> {
    let cli = Cli::parse();
    match cli.command {
        Command::Controller { iface, config, controller, json, rt } => {
            let mut cfg = load_config(config.as_ref())?;
            cfg.controller.abs.kind = controller.into();
            run_controller(&iface, &cfg, rt.options(), json)
        }
        Command::Plant { iface, scenario, config, seed, json, wait_s, controller_label, rt } => {
            plant_rate(&rt)?;
            let cfg = load_config(config.as_ref())?;
            let sc = Scenario::load(&scenario).map_err(|e| Fail(2, e.to_string()))?;
            let wait = (wait_s > 0.0).then(|| Duration::from_secs_f64(wait_s));
            run_plant(&iface, &cfg, &sc, seed, wait, &controller_label, rt.options(), json)
        }
        Command::Bench { iface, scenario, controller, config, seed, json, plot, rt } => {
            plant_rate(&rt)?;
            let mut cfg = load_config(config.as_ref())?;
            cfg.controller.abs.kind = controller.into();
            let sc = Scenario::load(&scenario).map_err(|e| Fail(2, e.to_string()))?;
            run_bench(&iface, &cfg, &sc, seed, rt.options(), json, plot.as_ref())
        }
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
        Command::RtBench { seconds, scenario, json, rt } => {
            let sc = Scenario::load(&scenario).map_err(|e| Fail(2, e.to_string()))?;
            let r = hil::run_inprocess_rt(&Config::default(), &sc, rt.options(), seconds)
                .map_err(|e| Fail(1, format!("cannot start the real-time thread: {e}")))?;
            if json {
                println!("{}", serde_json::to_string(&r).map_err(|e| Fail(1, e.to_string()))?);
            } else {
                let p = |x: &hil::Percentiles| {
                    format!(
                        "p50 {:.1} us, p99 {:.1} us, p99.9 {:.1} us, max {:.1} us",
                        x.p50_us, x.p99_us, x.p999_us, x.max_us
                    )
                };
                println!(
                    "rt-bench: {} Hz, {} cycles, {} missed deadlines, {} stops",
                    r.rate_hz, r.cycles, r.missed_deadlines, r.stops
                );
                println!("  wake-up lateness  {}", p(&r.lateness));
                println!("  tick work         {}", p(&r.tick_work));
                for w in &r.warnings {
                    println!("  warning: {w}");
                }
            }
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
