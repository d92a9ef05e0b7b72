//! One runner for every node on a real-time thread: it drains the bus into
//! the node, ticks it on absolute deadlines ([`crate::rt`]), sends its
//! outbox, and hands lateness, latency and a `Copy` snapshot (every
//! [`SNAPSHOT_EVERY`] ticks) to the tokio side through wait-free rings.
//! [`monitor`] is that tokio side: it histograms the samples and logs what
//! the snapshots say changed.
//!
//! Per tick nothing allocates, locks or formats.

use crate::bus::{CanBus, Received};
use crate::linux_can::wall_clock;
use crate::node::Outbox;
use crate::rt::{self, Flow, RtOptions, RtReport};
use crate::stats::{NsHistogram, SocketStats};
use crate::time::Tick;
use rtrb::{Consumer, Producer, RingBuffer};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

/// Most frames drained per tick (a bound on the tick's work).
pub const MAX_RX_PER_TICK: usize = 256;
/// Ticks between snapshots.
pub const SNAPSHOT_EVERY: u64 = 100;

/// A node as the real-time runner drives it.
pub trait RtNode: Send + 'static {
    /// What the tick reports to the monitor every [`SNAPSHOT_EVERY`] ticks.
    type Snapshot: Snapshot;
    /// One received frame, in tick `now`.
    fn on_frame(&mut self, rx: &Received, now: Tick);
    /// One period: fills `out` with the frames to send; says whether the
    /// run goes on.
    fn tick(&mut self, now: Tick, out: &mut Outbox) -> Flow;
    /// The run was asked to stop: the final frames (a safe command).
    fn shutdown(&mut self, out: &mut Outbox);
    /// The receive timestamp of the sensor frame this tick's output answered,
    /// if any (taken: once per frame), for the sensor-to-output latency.
    fn take_answered_timestamp(&mut self) -> Option<Duration> {
        None
    }
    /// The snapshot at tick `now` with the socket's counts.
    fn snapshot(&self, now: Tick, socket: SocketStats) -> Self::Snapshot;
}

/// A node's periodic report, read by [`monitor`].
pub trait Snapshot: Copy + Send + 'static {
    /// The state before the first snapshot.
    fn initial() -> Self;
    /// Logs what changed since `prev` (state, faults, link events).
    fn log_changes(&self, prev: &Self);
    /// Logs the periodic status line; `lateness` so far.
    fn log_status(&self, lateness: &NsHistogram);
}

/// The receiving ends of one node's rings.
#[derive(Debug)]
pub struct Rings<S> {
    /// Wake-up lateness per tick, ns.
    pub lateness: Consumer<u32>,
    /// Sensor-frame-to-output latency per answered frame, ns.
    pub latency: Consumer<u32>,
    /// Snapshots.
    pub snapshots: Consumer<S>,
}

/// The tick's ends of one node's rings (the loop itself holds the
/// lateness ring's).
#[derive(Debug)]
pub struct Senders<S> {
    latency: Producer<u32>,
    snapshots: Producer<S>,
}

/// One node's rings: the loop's lateness end, the tick's ends and the
/// monitor's.
pub fn rings<S>() -> (Producer<u32>, Senders<S>, Rings<S>) {
    // Sized for several seconds of a stalled reader at 1 kHz.
    let (lt, lr) = RingBuffer::new(16_384);
    let (at, ar) = RingBuffer::new(16_384);
    let (st, sr) = RingBuffer::new(256);
    (lt, Senders { latency: at, snapshots: st }, Rings { lateness: lr, latency: ar, snapshots: sr })
}

/// What a node thread returns: the loop's counts, the node and its bus.
#[derive(Debug)]
pub struct Finished<N, B> {
    /// Loop counts and setup warnings.
    pub report: RtReport,
    /// The node, with its counters.
    pub node: N,
    /// The bus, with its counters.
    pub bus: B,
}

/// A running node: its thread, its rings and the flag it sets when done.
#[derive(Debug)]
pub struct Spawned<N, B, S> {
    /// Join for the node, its bus and the loop report.
    pub thread: JoinHandle<Finished<N, B>>,
    /// The monitor's ends of the rings.
    pub rings: Rings<S>,
    /// Set by the thread when it has finished.
    pub done: Arc<AtomicBool>,
}

/// Starts `node` on its own real-time thread named `name`, on `bus`. It
/// runs until the node says stop, or `stop` is set (then it sends the
/// node's final frames first).
pub fn spawn<N: RtNode, B: CanBus + Send + 'static>(
    name: &str,
    mut node: N,
    mut bus: B,
    opts: RtOptions,
    stop: Arc<AtomicBool>,
) -> std::io::Result<Spawned<N, B, N::Snapshot>> {
    let (mut lateness, mut tx, rings) = rings::<N::Snapshot>();
    let done = Arc::new(AtomicBool::new(false));
    let done_t = done.clone();
    let thread = std::thread::Builder::new().name(name.into()).spawn(move || {
        // Held for the loop's life: it keeps the CPU wake-up latency request.
        let mut setup = rt::setup_thread(&opts);
        let mut report = RtReport { warnings: std::mem::take(&mut setup.warnings), ..RtReport::default() };
        let period = Tick::period_of_rate(opts.rate_hz);
        let mut out = Outbox::default();
        let never = AtomicBool::new(false);
        let lp = rt::run_loop(&opts, &never, &mut lateness, |k| {
            let stopping = stop.load(Ordering::Relaxed);
            run_tick(&mut node, &mut bus, &mut out, &mut tx, Tick::new(k, period), stopping)
        });
        report.cycles = lp.cycles;
        report.missed_deadlines = lp.missed_deadlines;
        report.lateness_dropped = lp.lateness_dropped;
        report.thread_cpu = lp.thread_cpu;
        report.wall = lp.wall;
        done_t.store(true, Ordering::Release);
        Finished { report, node, bus }
    })?;
    Ok(Spawned { thread, rings, done })
}

/// One tick of a node on its real-time thread, as [`spawn`]'s loop runs it
/// (public so that tests can drive it without the sleep): drains the bus
/// into the node, ticks it (or, when `stopping`, takes its final frames),
/// sends its outbox and pushes the latency sample and, every
/// [`SNAPSHOT_EVERY`] ticks, a snapshot to the monitor's rings. Nothing
/// here allocates, locks or formats.
pub fn run_tick<N: RtNode, B: CanBus>(
    node: &mut N,
    bus: &mut B,
    out: &mut Outbox,
    tx: &mut Senders<N::Snapshot>,
    now: Tick,
    stopping: bool,
) -> Flow {
    for _ in 0..MAX_RX_PER_TICK {
        match bus.try_recv() {
            Ok(Some(rx)) => node.on_frame(&rx, now),
            _ => break,
        }
    }
    let flow = if stopping {
        node.shutdown(out);
        Flow::Stop
    } else {
        node.tick(now, out)
    };
    for f in out.iter() {
        // The bus counts what it could not send.
        let _ = bus.send(f);
    }
    if let Some(ts) = node.take_answered_timestamp() {
        let lat = wall_clock().saturating_sub(ts).as_nanos().min(u128::from(u32::MAX)) as u32;
        let _ = tx.latency.push(lat);
    }
    if now.index.is_multiple_of(SNAPSHOT_EVERY) {
        let _ = tx.snapshots.push(node.snapshot(now, bus.counters()));
    }
    flow
}

/// The histograms the monitor collected.
#[derive(Debug, Clone, Default)]
pub struct Histograms {
    /// Wake-up lateness per tick.
    pub lateness: NsHistogram,
    /// Sensor-to-output latency (nodes that answer sensor frames).
    pub latency: NsHistogram,
}

pub(crate) fn drain(h: &mut NsHistogram, ring: &mut Consumer<u32>) {
    while let Ok(v) = ring.pop() {
        h.record(u64::from(v));
    }
}

/// The tokio side of one node: every 250 ms drains its rings and logs what
/// the snapshots say changed, every second a status line, until `done`.
pub async fn monitor<S: Snapshot>(mut rings: Rings<S>, done: Arc<AtomicBool>) -> Histograms {
    let mut h = Histograms::default();
    let mut last = S::initial();
    let mut interval = tokio::time::interval(Duration::from_millis(250));
    let mut n = 0u64;
    loop {
        interval.tick().await;
        drain(&mut h.lateness, &mut rings.lateness);
        drain(&mut h.latency, &mut rings.latency);
        while let Ok(s) = rings.snapshots.pop() {
            s.log_changes(&last);
            last = s;
        }
        n += 1;
        if n.is_multiple_of(4) {
            last.log_status(&h.lateness);
        }
        if done.load(Ordering::Acquire) {
            drain(&mut h.lateness, &mut rings.lateness);
            drain(&mut h.latency, &mut rings.latency);
            return h;
        }
    }
}
