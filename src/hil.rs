//! The nodes on real SocketCAN: each on its own real-time thread
//! ([`crate::rt`]), with tokio serving signals, the periodic status line and
//! statistics, talking to the ticks only through wait-free rings.
//!
//! Per tick nothing allocates, locks or formats: frames are drained into the
//! node, the node's outbox is written, and lateness, latency and a `Copy`
//! snapshot (every 100 ticks) are pushed into [`rtrb`] rings.

use crate::bus::CanBus;
use crate::can::codec::{Faults, NodeState};
use crate::can::frame::raw_id;
use crate::can::messages as m;
use crate::config::Config;
use crate::linux_can::{wall_clock, SocketCanBus, SocketStats};
use crate::node::{ControllerNode, Outbox, PlantNode};
use crate::rt::{self, Flow, RtOptions, RtReport};
use crate::scenario::Scenario;
use crate::sim::{Trace, PERIOD_S};
use hdrhistogram::Histogram;
use rtrb::{Consumer, Producer, RingBuffer};
use serde::Serialize;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

/// Most frames drained per tick (a bound on the tick's work).
pub const MAX_RX_PER_TICK: usize = 256;
/// Ticks between snapshots.
pub const SNAPSHOT_EVERY: u64 = 100;

/// Identifiers the controller consumes (its socket filter).
pub fn controller_ids() -> [u32; 3] {
    [raw_id(m::WheelSpeeds::MESSAGE_ID), raw_id(m::EcbCurrents::MESSAGE_ID), raw_id(m::ChassisSensors::MESSAGE_ID)]
}

/// Identifiers the plant consumes (its socket filter).
pub fn plant_ids() -> [u32; 3] {
    [raw_id(m::PwmDuty::MESSAGE_ID), raw_id(m::ControllerStatus::MESSAGE_ID), raw_id(m::ControllerTorque::MESSAGE_ID)]
}

/// What the controller tick reports every [`SNAPSHOT_EVERY`] ticks.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ControllerSnapshot {
    /// Tick.
    pub tick: u64,
    /// Node state.
    pub state: NodeState,
    /// Fault flags.
    pub faults: Faults,
    /// Estimated vehicle speed.
    pub est_speed_mps: f64,
    /// ABS mode flags.
    pub abs_active: crate::wheel::Wheels<bool>,
    /// Frames rejected so far.
    pub rejected: u64,
    /// Sensor timeouts so far (speeds, currents, chassis).
    pub sensor_timeouts: [u64; 3],
    /// Socket counts.
    pub socket: SocketStats,
}

/// What the plant tick reports every [`SNAPSHOT_EVERY`] ticks.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PlantSnapshot {
    /// Tick.
    pub tick: u64,
    /// Waiting for the controller to arm.
    pub hold: bool,
    /// Plant time.
    pub time_s: f64,
    /// True speed.
    pub speed_mps: f64,
    /// Duty timeout safe state applied.
    pub duty_timed_out: bool,
    /// Duty timeouts so far.
    pub duty_timeouts: u64,
    /// Frames rejected so far.
    pub rejected: u64,
    /// Socket counts.
    pub socket: SocketStats,
}

/// The receiving ends of one node's rings.
#[derive(Debug)]
pub struct Rings<S> {
    /// Wake-up lateness per tick, ns.
    pub lateness: Consumer<u32>,
    /// Sensor-frame-to-duty latency per duty frame, ns (controller only).
    pub latency: Consumer<u32>,
    /// Snapshots.
    pub snapshots: Consumer<S>,
}

struct Senders<S> {
    lateness: Producer<u32>,
    latency: Producer<u32>,
    snapshots: Producer<S>,
}

fn rings<S>() -> (Senders<S>, Rings<S>) {
    // Sized for several seconds of a stalled reader at 1 kHz.
    let (lt, lr) = RingBuffer::new(16_384);
    let (at, ar) = RingBuffer::new(16_384);
    let (st, sr) = RingBuffer::new(256);
    (Senders { lateness: lt, latency: at, snapshots: st }, Rings { lateness: lr, latency: ar, snapshots: sr })
}

/// A node thread's handle: join it for the node, its bus and the loop report.
pub type NodeThread<N> = JoinHandle<(RtReport, N, SocketCanBus)>;
/// The plant thread's handle: also the recorded trace.
pub type PlantThread = JoinHandle<(RtReport, PlantNode, SocketCanBus, Trace)>;

/// Starts the controller node on its own real-time thread. It runs until
/// `stop` is set, then sends its final safe command and returns.
pub fn spawn_controller(
    cfg: &Config,
    bus: SocketCanBus,
    opts: RtOptions,
    stop: Arc<AtomicBool>,
    done: Arc<AtomicBool>,
) -> std::io::Result<(NodeThread<ControllerNode>, Rings<ControllerSnapshot>)> {
    let (mut tx, rx) = rings::<ControllerSnapshot>();
    let mut node = ControllerNode::new(cfg);
    let mut bus = bus;
    let handle = std::thread::Builder::new().name("abs-controller".into()).spawn(move || {
        let mut report = RtReport { warnings: rt::setup_thread(&opts), ..RtReport::default() };
        let ms_per_tick = 1000 / u64::from(opts.rate_hz.max(1)).min(1000);
        let dt_s = 1.0 / f64::from(opts.rate_hz.max(1));
        let mut out = Outbox::default();
        let never = AtomicBool::new(false);
        let lp = rt::run_loop(&opts, &never, &mut tx.lateness, |k| {
            let now_ms = k * ms_per_tick.max(1);
            let mut fresh_sensor = false;
            for _ in 0..MAX_RX_PER_TICK {
                match bus.try_recv() {
                    Ok(Some(rx)) => {
                        node.on_frame(&rx.frame, now_ms, rx.timestamp);
                        fresh_sensor = true;
                    }
                    _ => break,
                }
            }
            if stop.load(Ordering::Relaxed) {
                node.shutdown(&mut out);
                for f in out.iter() {
                    let _ = bus.send(f);
                }
                return Flow::Stop;
            }
            node.tick(now_ms, dt_s, &mut out);
            for f in out.iter() {
                let _ = bus.send(f);
            }
            if fresh_sensor && node.state() == NodeState::Running {
                if let Some(ts) = node.newest_sensor_timestamp {
                    let lat = wall_clock().saturating_sub(ts).as_nanos().min(u128::from(u32::MAX)) as u32;
                    let _ = tx.latency.push(lat);
                }
            }
            if k % SNAPSHOT_EVERY == 0 {
                let _ = tx.snapshots.push(ControllerSnapshot {
                    tick: k,
                    state: node.state(),
                    faults: node.faults,
                    est_speed_mps: node.last.est_speed_mps,
                    abs_active: node.last.abs_active,
                    rejected: node.stats.rejected(),
                    sensor_timeouts: node.sensor_timeouts,
                    socket: bus.stats,
                });
            }
            Flow::Continue
        });
        report.cycles = lp.cycles;
        report.missed_deadlines = lp.missed_deadlines;
        report.lateness_dropped = lp.lateness_dropped;
        done.store(true, Ordering::Release);
        (report, node, bus)
    })?;
    Ok((handle, rx))
}

/// How the plant process starts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantStart {
    /// Hold the scenario clock at 0 until the controller says it is armed,
    /// for at most this long (then run anyway). `None`: start at once.
    pub wait_for_controller: Option<Duration>,
    /// Seed of the sensor noise.
    pub seed: u64,
}

/// Starts the plant node on its own real-time thread; it returns when the
/// vehicle has stopped, the scenario's time is up, or `stop` is set.
pub fn spawn_plant(
    cfg: &Config,
    scenario: &Scenario,
    bus: SocketCanBus,
    opts: RtOptions,
    start: PlantStart,
    stop: Arc<AtomicBool>,
    done: Arc<AtomicBool>,
) -> std::io::Result<(PlantThread, Rings<PlantSnapshot>)> {
    let (mut tx, rx) = rings::<PlantSnapshot>();
    let mut node = PlantNode::new(cfg, scenario, start.seed);
    let max_ticks = (scenario.max_time_s / PERIOD_S).ceil() as u64;
    let mut trace = Trace::with_capacity(max_ticks as usize + 1);
    let mut bus = bus;
    let handle = std::thread::Builder::new().name("abs-plant".into()).spawn(move || {
        let mut report = RtReport { warnings: rt::setup_thread(&opts), ..RtReport::default() };
        let mut out = Outbox::default();
        let wait_ticks = start.wait_for_controller.map_or(0, |d| d.as_millis() as u64);
        let mut armed_seen = start.wait_for_controller.is_none();
        let mut run_ticks = 0u64;
        let lp = rt::run_loop(&opts, &stop, &mut tx.lateness, |k| {
            for _ in 0..MAX_RX_PER_TICK {
                match bus.try_recv() {
                    Ok(Some(rx)) => node.on_frame(&rx.frame, k),
                    _ => break,
                }
            }
            armed_seen |= node.controller_ready() || k >= wait_ticks;
            node.hold = !armed_seen;
            node.tick(k, PERIOD_S, &mut out);
            for f in out.iter() {
                let _ = bus.send(f);
            }
            if !node.hold {
                // Capacity covers max_time_s: no reallocation in the loop.
                if trace.samples.len() < trace.samples.capacity() {
                    trace.record(&node);
                }
                run_ticks += 1;
            }
            if k % SNAPSHOT_EVERY == 0 {
                let t = node.truth();
                let _ = tx.snapshots.push(PlantSnapshot {
                    tick: k,
                    hold: node.hold,
                    time_s: t.time_s,
                    speed_mps: t.speed_mps,
                    duty_timed_out: node.telemetry.duty_timed_out,
                    duty_timeouts: node.duty_timeouts,
                    rejected: node.stats.rejected(),
                    socket: bus.stats,
                });
            }
            if node.truth().stopped || run_ticks >= max_ticks {
                Flow::Stop
            } else {
                Flow::Continue
            }
        });
        report.cycles = lp.cycles;
        report.missed_deadlines = lp.missed_deadlines;
        report.lateness_dropped = lp.lateness_dropped;
        done.store(true, Ordering::Release);
        (report, node, bus, trace)
    })?;
    Ok((handle, rx))
}

/// Percentiles of a distribution, microseconds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Percentiles {
    /// Samples.
    pub count: u64,
    /// Median.
    pub p50_us: f64,
    /// 99th percentile.
    pub p99_us: f64,
    /// 99.9th percentile.
    pub p999_us: f64,
    /// Largest.
    pub max_us: f64,
}

/// A histogram of nanosecond samples.
#[derive(Debug, Clone)]
pub struct NsHistogram(Histogram<u64>);

impl Default for NsHistogram {
    fn default() -> Self {
        // 1 ns .. 10 s at 3 significant digits; these bounds are valid, so
        // creation cannot fail.
        Self(Histogram::new_with_bounds(1, 10_000_000_000, 3).unwrap_or_else(|_| unreachable!("valid bounds")))
    }
}

impl NsHistogram {
    /// Drains a ring into the histogram.
    pub fn drain(&mut self, ring: &mut Consumer<u32>) {
        while let Ok(v) = ring.pop() {
            self.0.saturating_record(u64::from(v).max(1));
        }
    }

    /// The percentiles so far.
    pub fn percentiles(&self) -> Percentiles {
        let us = |q: f64| self.0.value_at_quantile(q) as f64 / 1000.0;
        Percentiles {
            count: self.0.len(),
            p50_us: us(0.5),
            p99_us: us(0.99),
            p999_us: us(0.999),
            max_us: self.0.max() as f64 / 1000.0,
        }
    }
}

/// Statistics of one node's run, for the summary.
#[derive(Debug, Clone, Default, Serialize)]
pub struct NodeRunStats {
    /// Interface.
    pub iface: String,
    /// Tick rate.
    pub rate_hz: u32,
    /// Ticks run.
    pub cycles: u64,
    /// Deadlines missed.
    pub missed_deadlines: u64,
    /// Wake-up lateness.
    pub lateness: Percentiles,
    /// Newest sensor frame (kernel receive timestamp) to duty frame sent
    /// (controller only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sensor_to_duty_latency: Option<Percentiles>,
    /// Frames received by the node.
    pub frames_received: u64,
    /// Frames sent by the node.
    pub frames_sent: u64,
    /// Frames rejected by E2E checks.
    pub rejected_e2e: u64,
    /// Frames that did not decode.
    pub decode_errors: u64,
    /// Socket counts: writes retried after ENOBUFS.
    pub tx_retries: u64,
    /// Frames dropped on write.
    pub tx_dropped: u64,
    /// Error frames received.
    pub error_frames: u64,
    /// Error frames by class (`linux/can/error.h`), the non-zero ones.
    pub error_classes: Vec<(&'static str, u64)>,
    /// Link-down events.
    pub link_down_events: u64,
    /// Reopens after link-down.
    pub reopens: u64,
    /// Controller: times each input timed out (speeds, currents, chassis).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sensor_timeouts: Option<[u64; 3]>,
    /// Controller: ticks with any fault flag.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub degraded_ticks: Option<u64>,
    /// Plant: duty timeouts (safe state entered).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub duty_timeouts: Option<u64>,
    /// Setup warnings (priority, affinity, memory lock).
    pub warnings: Vec<String>,
}

impl NodeRunStats {
    /// Common part from a loop report, a socket and the node's counts.
    pub fn new(
        iface: &str,
        opts: &RtOptions,
        rt: &RtReport,
        sock: &SocketStats,
        rx: &crate::node::RxStats,
        lateness: &NsHistogram,
    ) -> Self {
        Self {
            iface: iface.into(),
            rate_hz: opts.rate_hz,
            cycles: rt.cycles,
            missed_deadlines: rt.missed_deadlines,
            lateness: lateness.percentiles(),
            frames_received: rx.received,
            frames_sent: rx.sent,
            rejected_e2e: rx.rejected_e2e,
            decode_errors: rx.decode_errors,
            tx_retries: sock.tx_retries,
            tx_dropped: sock.tx_dropped,
            error_frames: sock.error_frames,
            error_classes: crate::linux_can::ERROR_CLASSES
                .iter()
                .zip(sock.error_classes)
                .filter(|(_, n)| *n > 0)
                .map(|(c, n)| (*c, n))
                .collect(),
            link_down_events: sock.link_down_events,
            reopens: sock.reopens,
            warnings: rt.warnings.clone(),
            ..Self::default()
        }
    }

    /// Text lines of the summary.
    pub fn to_text(&self, name: &str) -> String {
        let p = |x: &Percentiles| {
            format!(
                "p50 {:.0} us, p99 {:.0} us, p99.9 {:.0} us, max {:.0} us ({} samples)",
                x.p50_us, x.p99_us, x.p999_us, x.max_us, x.count
            )
        };
        let mut s = format!(
            "{name} on {} at {} Hz: {} cycles, {} missed deadlines\n  wake-up lateness      {}\n",
            self.iface,
            self.rate_hz,
            self.cycles,
            self.missed_deadlines,
            p(&self.lateness)
        );
        if let Some(l) = &self.sensor_to_duty_latency {
            s += &format!("  sensor->duty latency  {}\n", p(l));
        }
        s += &format!(
            "  frames                {} received, {} sent, {} rejected by E2E, {} undecodable\n  socket                {} ENOBUFS retries, {} dropped, {} error frames, {} link-down, {} reopens\n",
            self.frames_received, self.frames_sent, self.rejected_e2e, self.decode_errors, self.tx_retries, self.tx_dropped, self.error_frames, self.link_down_events, self.reopens
        );
        if !self.error_classes.is_empty() {
            let classes: Vec<String> = self.error_classes.iter().map(|(c, n)| format!("{c} {n}")).collect();
            s += &format!("  error frames by class {}\n", classes.join(", "));
        }
        if let (Some(t), Some(d)) = (self.sensor_timeouts, self.degraded_ticks) {
            s += &format!(
                "  faults                sensor timeouts speeds/currents/chassis {}/{}/{}, {} degraded ticks\n",
                t[0], t[1], t[2], d
            );
        }
        if let Some(d) = self.duty_timeouts {
            s += &format!("  faults                {d} duty timeouts\n");
        }
        for w in &self.warnings {
            s += &format!("  warning: {w}\n");
        }
        s
    }
}

/// The tokio side of one node: drains its rings each second, logs a status
/// line and any change of fault state, until `done`.
pub async fn monitor_controller(
    mut rings: Rings<ControllerSnapshot>,
    done: Arc<AtomicBool>,
) -> (NsHistogram, NsHistogram) {
    let (mut late, mut lat) = (NsHistogram::default(), NsHistogram::default());
    let mut last = ControllerSnapshot::default();
    let mut tick = tokio::time::interval(Duration::from_millis(250));
    let mut n = 0u64;
    loop {
        tick.tick().await;
        late.drain(&mut rings.lateness);
        lat.drain(&mut rings.latency);
        while let Ok(s) = rings.snapshots.pop() {
            if s.state != last.state {
                tracing::info!(state = ?s.state, "controller state");
            }
            for (i, what) in ["wheel speeds", "ECB currents", "pedal/accelerometer"].iter().enumerate() {
                if s.sensor_timeouts[i] > last.sensor_timeouts[i] {
                    tracing::warn!("sensor timeout: no valid {what} frames; degraded mode (docs/hil.md)");
                }
            }
            if last.faults.any() && !s.faults.any() {
                tracing::info!("sensors back: degraded mode left");
            }
            if s.socket.link_down_events > last.socket.link_down_events {
                tracing::warn!("CAN link down; reopening with backoff");
            }
            if s.socket.reopens > last.socket.reopens {
                tracing::info!("CAN link reopened");
            }
            last = s;
        }
        n += 1;
        if n.is_multiple_of(4) {
            let l = late.percentiles();
            tracing::info!(
                "controller tick {} state {:?} v_est {:.2} m/s abs {:?} faults {} rejected {} lateness p99 {:.0} us",
                last.tick,
                last.state,
                last.est_speed_mps,
                last.abs_active.0,
                last.faults.any(),
                last.rejected,
                l.p99_us
            );
        }
        if done.load(Ordering::Acquire) {
            late.drain(&mut rings.lateness);
            lat.drain(&mut rings.latency);
            return (late, lat);
        }
    }
}

/// The tokio side of the plant node (see [`monitor_controller`]).
pub async fn monitor_plant(mut rings: Rings<PlantSnapshot>, done: Arc<AtomicBool>) -> NsHistogram {
    let mut late = NsHistogram::default();
    let mut last = PlantSnapshot { hold: true, ..PlantSnapshot::default() };
    let mut tick = tokio::time::interval(Duration::from_millis(250));
    let mut n = 0u64;
    loop {
        tick.tick().await;
        late.drain(&mut rings.lateness);
        while let Ok(s) = rings.snapshots.pop() {
            if last.hold && !s.hold {
                tracing::info!("plant running (controller armed, or wait over)");
            }
            if s.duty_timed_out && !last.duty_timed_out {
                tracing::warn!("duty timeout: no valid duty frames; ECB drivers in their safe state");
            }
            if !s.duty_timed_out && last.duty_timed_out {
                tracing::info!("duty frames back: safe state left");
            }
            if s.socket.link_down_events > last.socket.link_down_events {
                tracing::warn!("CAN link down; reopening with backoff");
            }
            last = s;
        }
        n += 1;
        if n.is_multiple_of(4) {
            tracing::info!(
                "plant t {:.2} s v {:.2} m/s duty timeouts {} rejected {}",
                last.time_s,
                last.speed_mps,
                last.duty_timeouts,
                last.rejected
            );
        }
        if done.load(Ordering::Acquire) {
            late.drain(&mut rings.lateness);
            return late;
        }
    }
}

/// Result of [`run_inprocess_rt`].
#[derive(Debug, Clone, Serialize)]
pub struct RtBenchResult {
    /// Tick rate.
    pub rate_hz: u32,
    /// Ticks run.
    pub cycles: u64,
    /// Deadlines missed.
    pub missed_deadlines: u64,
    /// Wake-up lateness.
    pub lateness: Percentiles,
    /// Work per tick (both nodes, frames over the virtual bus).
    pub tick_work: Percentiles,
    /// Stops completed.
    pub stops: u64,
    /// Setup warnings.
    pub warnings: Vec<String>,
}

/// The real-time loop with real work and no CAN: both nodes on a
/// [`crate::bus::VirtualBus`] inside one real-time thread, one tick per
/// period, the scenario restarted at each standstill. For timing figures on
/// a host without CAN (the QEMU guest's are not valid), next to cyclictest.
pub fn run_inprocess_rt(
    cfg: &Config,
    scenario: &Scenario,
    opts: RtOptions,
    seconds: f64,
) -> std::io::Result<RtBenchResult> {
    let cfg = cfg.clone();
    let scenario = scenario.clone();
    let ticks = (seconds * f64::from(opts.rate_hz)).ceil() as u64;
    let (mut late_tx, mut late_rx) = RingBuffer::<u32>::new(4096);
    let (mut work_tx, mut work_rx) = RingBuffer::<u32>::new(4096);
    let done = Arc::new(AtomicBool::new(false));
    let done_t = done.clone();
    let handle = std::thread::Builder::new().name("abs-rt-bench".into()).spawn(move || {
        use crate::bus::VirtualBus;
        let warnings = rt::setup_thread(&opts);
        let bus = VirtualBus::new(0);
        let (mut pp, mut cp) = (bus.port(), bus.port());
        let mut plant = PlantNode::new(&cfg, &scenario, 1);
        let mut ctrl = ControllerNode::new(&cfg);
        let mut out = Outbox::default();
        let mut stops = 0u64;
        let mut t0 = 0u64;
        let never = AtomicBool::new(false);
        let r = rt::run_loop(&opts, &never, &mut late_tx, |k| {
            let start = rt::monotonic_ns();
            crate::sim::step_pair(&mut plant, &mut ctrl, &mut pp, &mut cp, k - t0, &mut out);
            bus.advance_ms();
            if plant.truth().stopped {
                // A new stop: rebuilding the nodes allocates, so it is done
                // outside the measured work and counted separately.
                stops += 1;
                plant = PlantNode::new(&cfg, &scenario, 1 + stops);
                ctrl = ControllerNode::new(&cfg);
                while let Ok(Some(_)) = cp.try_recv() {}
                while let Ok(Some(_)) = pp.try_recv() {}
                t0 = k + 1;
            } else {
                let _ = work_tx.push((rt::monotonic_ns() - start).min(u64::from(u32::MAX)) as u32);
            }
            if k + 1 >= ticks {
                Flow::Stop
            } else {
                Flow::Continue
            }
        });
        done_t.store(true, Ordering::Release);
        (r, stops, warnings)
    })?;
    let (mut late, mut work) = (NsHistogram::default(), NsHistogram::default());
    while !done.load(Ordering::Acquire) {
        // Not the real-time thread: a plain sleep paces the reader.
        std::thread::sleep(Duration::from_millis(100));
        late.drain(&mut late_rx);
        work.drain(&mut work_rx);
    }
    let (r, stops, warnings) = handle.join().map_err(|_| std::io::Error::other("real-time thread panicked"))?;
    late.drain(&mut late_rx);
    work.drain(&mut work_rx);
    Ok(RtBenchResult {
        rate_hz: opts.rate_hz,
        cycles: r.cycles,
        missed_deadlines: r.missed_deadlines,
        lateness: late.percentiles(),
        tick_work: work.percentiles(),
        stops,
        warnings,
    })
}
