//! The bench on real SocketCAN (or any [`CanBus`]): the controller, the
//! plant, or both, each node on its own real-time thread ([`runner`]), with
//! tokio serving signals, the periodic status line and statistics.
//!
//! These are the runs behind `abs-hil controller`, `plant` and `bench`, as
//! library functions that take a configuration, a scenario, options and a
//! bus, so that tests and other front-ends call exactly what the CLI calls.

pub mod nodes;
pub mod rt_bench;
pub mod runner;

use crate::bus::CanBus;
use crate::config::Config;
use crate::linux_can::{SocketCanBus, SocketCanError};
use crate::node::{ControllerNode, PlantNode, RxStats};
use crate::report::{HilSummary, Report};
use crate::rt::{self, RtOptions};
use crate::scenario::Scenario;
use crate::stats::{CpuCost, NodeRunStats, ERROR_CLASSES};
use crate::time::{Tick, PERIOD_1KHZ};
use crate::trace::{FrameCounts, Trace};
use nodes::{ControllerRt, PlantRt};
pub use rt_bench::{run_inprocess_rt, RtBenchResult};
use runner::{Finished, Histograms};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Why a real-time run could not be done.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The interface could not be opened.
    #[error(transparent)]
    Open(#[from] SocketCanError),
    /// The plant asked to run at another rate than its frames' cycle time.
    #[error("--rate-hz {rate_hz}: the plant runs at 1000 Hz, the DBC cycle time of its frames")]
    PlantRate {
        /// The rate asked for.
        rate_hz: u32,
    },
    /// The real-time thread could not be started.
    #[error("cannot start the real-time thread: {0}")]
    Thread(#[source] std::io::Error),
    /// A real-time thread or its monitor died.
    #[error("the {0} thread panicked")]
    Panicked(&'static str),
}

impl RunError {
    /// 2 for what the user asked (no such interface, a bad rate), 1 for a
    /// failure while running.
    pub fn exit_code(&self) -> u8 {
        match self {
            Self::Open(_) | Self::PlantRate { .. } => 2,
            Self::Thread(_) | Self::Panicked(_) => 1,
        }
    }
}

/// A flag that SIGINT or SIGTERM sets (a task on the current tokio
/// runtime; call it inside one).
pub fn stop_on_signals() -> Arc<AtomicBool> {
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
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
        flag.store(true, std::sync::atomic::Ordering::Release);
    });
    stop
}

/// Opens a SocketCAN endpoint for a DBC node: its receive filter is what
/// the DBC says the node consumes. A rig with CAN FD frames needs an
/// interface that carries them (MTU 72): anything else is an error here,
/// before the first frame.
pub fn open_for(iface: &str, rig: &crate::can::rig::Rig, node: &'static str) -> Result<SocketCanBus, RunError> {
    if rig.uses_fd() {
        crate::linux_can::require_fd(iface)?;
    }
    Ok(SocketCanBus::open(iface, &crate::node::receive_ids(rig, node))?)
}

/// How a node runs: where (for the summary) and on what loop.
#[derive(Debug, Clone)]
pub struct NodeOptions {
    /// Interface name, for the summary.
    pub iface: String,
    /// The real-time loop.
    pub rt: RtOptions,
}

/// How the plant starts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantStart {
    /// Hold the scenario clock at 0 until the controller says it is armed,
    /// for at most this long (then run anyway). `None`: start at once.
    pub wait_for_controller: Option<Duration>,
    /// Seed of the sensor noise.
    pub seed: u64,
}

/// The plant's frames carry a 1 kHz physics step: it runs at the DBC's
/// cycle time of its frames, and no other rate.
fn check_plant_rate(rt: &RtOptions) -> Result<(), RunError> {
    if Tick::period_of_rate(rt.rate_hz) == PERIOD_1KHZ {
        Ok(())
    } else {
        Err(RunError::PlantRate { rate_hz: rt.rate_hz })
    }
}

/// Frames waiting in a node's socket once its loop has ended, read and
/// counted (at most [`DRAIN_MAX`]: a third node may still be sending).
fn drain<B: CanBus>(bus: &mut B) -> u64 {
    let mut n = 0;
    while n < DRAIN_MAX && matches!(bus.try_recv(), Ok(Some(_))) {
        n += 1;
    }
    n
}

/// Most frames [`drain`] reads: far more than a socket's receive buffer
/// holds.
const DRAIN_MAX: u64 = 100_000;

fn join<T>(h: std::thread::JoinHandle<T>, what: &'static str) -> Result<T, RunError> {
    h.join().map_err(|_| RunError::Panicked(what))
}

/// One node's summary from what its thread and monitor returned.
fn node_stats<N, B: CanBus>(o: &NodeOptions, f: &Finished<N, B>, rx: &RxStats, h: &Histograms) -> NodeRunStats {
    let sock = f.bus.counters();
    NodeRunStats {
        iface: o.iface.clone(),
        rate_hz: o.rt.rate_hz,
        cycles: f.report.cycles,
        missed_deadlines: f.report.missed_deadlines,
        lateness: h.lateness.percentiles(),
        frames_received: rx.received,
        frames_sent: rx.sent,
        rejected_e2e: rx.rejected_e2e,
        decode_errors: rx.decode_errors,
        tx_retries: sock.tx_retries,
        tx_dropped: sock.tx_dropped,
        error_frames: sock.error_frames,
        error_classes: ERROR_CLASSES
            .iter()
            .zip(sock.error_classes)
            .filter(|(_, n)| *n > 0)
            .map(|(c, n)| (*c, n))
            .collect(),
        link_down_events: sock.link_down_events,
        reopens: sock.reopens,
        warnings: f.report.warnings.clone(),
        cpu: CpuCost::of(f.report.thread_cpu, rt::cpu_time(rt::CpuScope::Process), f.report.wall),
        ..NodeRunStats::default()
    }
}

fn controller_stats<B: CanBus>(o: &NodeOptions, f: &Finished<ControllerRt, B>, h: &Histograms) -> NodeRunStats {
    let node = &f.node.node;
    NodeRunStats {
        sensor_to_duty_latency: Some(h.latency.percentiles()),
        sensor_timeouts: Some(node.sensor_timeouts),
        degraded_ticks: Some(node.degraded_ticks),
        ticks_with_inputs: Some(f.node.ticks_with_inputs),
        caught_up: node.caught_up,
        implausible: Some(node.implausible),
        held: Some(node.held),
        too_fast: Some(node.too_fast),
        counter_anomalies: Some(node.counter_anomalies),
        ..node_stats(o, f, &node.stats, h)
    }
}

fn plant_stats<B: CanBus>(o: &NodeOptions, f: &Finished<PlantRt, B>, h: &Histograms) -> NodeRunStats {
    let node = &f.node.node;
    let st = &node.stats;
    NodeRunStats {
        duty_timeouts: Some(node.duty_timeouts),
        caught_up: f.node.caught_up,
        implausible: Some([st.implausible, 0, 0]),
        too_fast: Some([st.too_fast, 0, 0]),
        counter_anomalies: Some([st.counter_anomalies, 0, 0]),
        unexpected_sender: Some(st.unexpected_sender),
        ..node_stats(o, f, st, h)
    }
}

/// The summary of a controller run (`abs-hil controller`).
#[derive(Debug, Clone, serde::Serialize)]
#[serde(transparent)]
pub struct ControllerSummary(pub NodeRunStats);

impl crate::output::Render for ControllerSummary {
    fn text(&self) -> String {
        self.0.to_text("controller")
    }
}

impl crate::output::Render for HilRun {
    fn text(&self) -> String {
        self.report.to_text()
    }
}

/// Runs the controller node, its tick phase-locked to the sensor frames
/// ([`ControllerRt::new`]), until `stop` is set, then sends its final safe
/// command; returns its summary.
pub async fn run_controller<B: CanBus + Send + 'static>(
    cfg: &Config,
    bus: B,
    o: &NodeOptions,
    stop: Arc<AtomicBool>,
) -> Result<ControllerSummary, RunError> {
    run_controller_with(cfg, bus, o, TickPhase::SensorLocked, stop).await
}

/// How the controller's tick is placed in time.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TickPhase {
    /// Just after the sensor frames arrive ([`ControllerRt::new`]).
    SensorLocked,
    /// Wherever the loop started ([`ControllerRt::free_running`]).
    FreeRunning,
}

/// [`run_controller`] with the tick phase chosen.
pub async fn run_controller_with<B: CanBus + Send + 'static>(
    cfg: &Config,
    bus: B,
    o: &NodeOptions,
    phase: TickPhase,
    stop: Arc<AtomicBool>,
) -> Result<ControllerSummary, RunError> {
    let node = match phase {
        TickPhase::SensorLocked => ControllerRt::new(ControllerNode::new(cfg)),
        TickPhase::FreeRunning => ControllerRt::free_running(ControllerNode::new(cfg)),
    };
    let s = runner::spawn("abs-controller", node, bus, o.rt, stop).map_err(RunError::Thread)?;
    tracing::info!(
        iface = o.iface,
        rate_hz = o.rt.rate_hz,
        "controller started: Idle until fresh sensor frames arrive"
    );
    let h = runner::monitor(s.rings, s.done).await;
    let f = join(s.thread, "controller")?;
    for w in &f.report.warnings {
        tracing::warn!("{w}");
    }
    Ok(ControllerSummary(controller_stats(o, &f, &h)))
}

fn plant_node(cfg: &Config, sc: &Scenario, start: PlantStart) -> PlantRt {
    PlantRt::new(PlantNode::new(cfg, sc, start.seed), sc.max_time_s, PERIOD_1KHZ, start.wait_for_controller)
}

/// A finished SocketCAN stop: its report and its trace.
#[derive(Debug, serde::Serialize)]
pub struct HilRun {
    /// The scored report with the nodes' statistics.
    #[serde(flatten)]
    pub report: Report,
    /// The plant's record of the stop.
    #[serde(skip)]
    pub trace: Trace,
}

/// Runs the plant node through `sc` until the vehicle stops, the scenario's
/// time is up or `stop` is set; scores the stop for a controller named
/// `label` (the other end of the bus).
pub async fn run_plant<B: CanBus + Send + 'static>(
    cfg: &Config,
    sc: &Scenario,
    bus: B,
    o: &NodeOptions,
    start: PlantStart,
    label: &str,
    stop: Arc<AtomicBool>,
) -> Result<HilRun, RunError> {
    check_plant_rate(&o.rt)?;
    let started = Instant::now();
    let s = runner::spawn("abs-plant", plant_node(cfg, sc, start), bus, o.rt, stop).map_err(RunError::Thread)?;
    tracing::info!(iface = o.iface, scenario = %sc.name, "plant started");
    let h = runner::monitor(s.rings, s.done).await;
    let f = join(s.thread, "plant")?;
    let frames = FrameCounts::of(&f.node.node.stats, &RxStats::default());
    let wall = started.elapsed().as_secs_f64();
    let mut report = Report::from_trace(sc, label, cfg, &f.node.trace, frames, start.seed, wall);
    report.hil = Some(HilSummary { plant: plant_stats(o, &f, &h), controller: None });
    Ok(HilRun { report, trace: f.node.trace })
}

/// Both nodes in one process, each on its own thread and bus endpoint (the
/// plant on the CPU after the controller's when `--cpu` is given): the
/// one-command HIL check. The plant finishing the stop stops the
/// controller (its final safe command) within one tick; `stop` ends both.
pub async fn run_bench<B: CanBus + Send + 'static>(
    cfg: &Config,
    sc: &Scenario,
    ctrl_bus: B,
    plant_bus: B,
    o: &NodeOptions,
    seed: u64,
    stop: Arc<AtomicBool>,
) -> Result<HilRun, RunError> {
    check_plant_rate(&o.rt)?;
    let plant_o = NodeOptions { rt: RtOptions { cpu: o.rt.cpu.map(|c| c + 1), ..o.rt }, ..o.clone() };
    let started = Instant::now();
    let start = PlantStart { wait_for_controller: Some(Duration::from_secs(10)), seed };
    let p = runner::spawn("abs-plant", plant_node(cfg, sc, start), plant_bus, plant_o.rt, stop)
        .map_err(RunError::Thread)?;
    let ctrl = ControllerRt::new(ControllerNode::new(cfg));
    let c = runner::spawn("abs-controller", ctrl, ctrl_bus, o.rt, p.done.clone()).map_err(RunError::Thread)?;
    let cmon = tokio::spawn(runner::monitor(c.rings, c.done));
    let hp = runner::monitor(p.rings, p.done).await;
    let hc = cmon.await.map_err(|_| RunError::Panicked("controller monitor"))?;
    let mut pf = join(p.thread, "plant")?;
    let cf = join(c.thread, "controller")?;
    // The plant's socket is still open: what the controller sent after the
    // plant's last tick waits in it.
    let after_stop = drain(&mut pf.bus);
    let frames = FrameCounts::of(&pf.node.node.stats, &cf.node.node.stats);
    let label = cfg.controller.abs.kind.name();
    let wall = started.elapsed().as_secs_f64();
    let mut report = Report::from_trace(sc, label, cfg, &pf.node.trace, frames, seed, wall);
    let plant = NodeRunStats { frames_after_stop: Some(after_stop), ..plant_stats(&plant_o, &pf, &hp) };
    let summary = HilSummary { plant, controller: Some(controller_stats(o, &cf, &hc)) };
    report.hil = Some(summary);
    Ok(HilRun { report, trace: pf.node.trace })
}
