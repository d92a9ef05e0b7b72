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
use crate::rt::{self, Flow, RtOptions, RtReport, Step};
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
    /// Whether the node's tick follows its input frames ([`PhaseLock`]),
    /// and how long after their arrival it is to wake.
    fn phase_lock(&self) -> Option<Duration> {
        None
    }
    /// Whether the node's tick runs on the arrival of its inputs: `Some(w)`
    /// opens a window `w` before each deadline in which the runner waits on
    /// the bus and ticks as soon as [`Self::inputs_complete`] says so, or
    /// at the deadline ([`run_triggered_tick`]).
    fn trigger_window(&self) -> Option<Duration> {
        None
    }
    /// Whether the inputs that tick `now` waits for have all arrived.
    fn inputs_complete(&self, now: Tick) -> bool {
        let _ = now;
        false
    }
    /// The receive timestamp of the newest input frame drained this tick
    /// that the tick's phase is to follow (taken: once per tick), for
    /// [`PhaseLock`].
    fn take_sync_timestamp(&mut self) -> Option<Duration> {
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
        let mut lock = node.phase_lock().map(|margin| PhaseLock::new(opts.period_ns(), margin));
        // The loop wakes at the window's opening; the tick's deadline is at
        // its end (a window of a period or more would overlap the next one).
        let window_ns = node
            .trigger_window()
            .map(|w| u64::try_from(w.as_nanos()).unwrap_or(u64::MAX))
            .filter(|w| *w < opts.period_ns());
        let lp = rt::run_loop_phased(&opts, &never, &mut lateness, |k, wake| {
            let stopping = stop.load(Ordering::Relaxed);
            let now = Tick::new(k, period);
            let deadline = wake + window_ns.unwrap_or(0);
            let flow = match window_ns {
                Some(_) if !stopping => run_triggered_tick(&mut node, &mut bus, &mut out, &mut tx, now, deadline),
                _ => run_tick(&mut node, &mut bus, &mut out, &mut tx, now, stopping),
            };
            let mut shift_ns = 0;
            if let (Some(lock), Some(ts)) = (lock.as_mut(), node.take_sync_timestamp()) {
                // The frame's arrival on CLOCK_MONOTONIC: its age on the
                // receive timestamps' clock (CLOCK_REALTIME), read back to back.
                let age = wall_clock().saturating_sub(ts).as_nanos();
                let arrival = rt::monotonic_ns().saturating_sub(u64::try_from(age).unwrap_or(u64::MAX));
                shift_ns = lock.observe(deadline, arrival);
            }
            Step { flow, shift_ns }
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
    // A deadline already passed: what waits is taken (up to the bound),
    // nothing is waited for.
    await_inputs(node, bus, now, 0);
    finish_tick(node, bus, out, tx, now, stopping)
}

/// [`run_tick`] for a node with a [`RtNode::trigger_window`]: drains the
/// bus into the node and, while the inputs it waits for are not all in,
/// blocks on the bus ([`CanBus::wait_readable`]) until CLOCK_MONOTONIC
/// reads `deadline_ns`; it ticks as soon as they are in, or at the
/// deadline. Frames already waiting when it starts are all taken (a
/// backlog behind a stall is caught up in one tick); a frame that arrives
/// during the wait and completes the inputs is answered at once, without
/// a further receive. At most [`MAX_RX_PER_TICK`] frames; nothing
/// allocates. Returns the node's flow.
pub fn run_triggered_tick<N: RtNode, B: CanBus>(
    node: &mut N,
    bus: &mut B,
    out: &mut Outbox,
    tx: &mut Senders<N::Snapshot>,
    now: Tick,
    deadline_ns: u64,
) -> Flow {
    await_inputs(node, bus, now, deadline_ns);
    finish_tick(node, bus, out, tx, now, false)
}

fn await_inputs<N: RtNode, B: CanBus>(node: &mut N, bus: &mut B, now: Tick, deadline_ns: u64) {
    let (mut drained, mut waited) = (0, false);
    loop {
        while drained < MAX_RX_PER_TICK {
            match bus.try_recv() {
                Ok(Some(rx)) => {
                    node.on_frame(&rx, now);
                    drained += 1;
                    // A frame that came while the tick waited, and completes
                    // its inputs: answered at once, without a receive to find
                    // the bus empty. What waited before the window opened is
                    // taken whole (frames queued behind a stall are caught up
                    // in one tick, not one period's frames a tick).
                    if waited && node.inputs_complete(now) {
                        return;
                    }
                }
                _ => break,
            }
        }
        if drained >= MAX_RX_PER_TICK || node.inputs_complete(now) || rt::monotonic_ns() >= deadline_ns {
            return;
        }
        waited = true;
        if !bus.wait_readable(deadline_ns) {
            // The time limit, or a bus that cannot wait: what came by the
            // deadline is drained next time round, then the tick runs.
            rt::sleep_until_ns(deadline_ns);
        }
    }
}

fn finish_tick<N: RtNode, B: CanBus>(
    node: &mut N,
    bus: &mut B,
    out: &mut Outbox,
    tx: &mut Senders<N::Snapshot>,
    now: Tick,
    stopping: bool,
) -> Flow {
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

/// Frames observed per phase correction of a [`PhaseLock`].
pub const PHASE_WINDOW: usize = 128;

/// Keeps a node's tick just after the arrival of its input frames: a
/// time-triggered node whose period equals its sender's, but whose phase
/// is free, waits for its next deadline a time anywhere in one period (on
/// average half of it) between a frame's arrival and its answer. The lock
/// takes the arrival of each tick's newest input frame relative to the
/// schedule and, every [`PHASE_WINDOW`] frames, moves the schedule by the
/// median error, so that the median frame arrives `margin` before a
/// deadline. The period stays the node's; the median, not the mean, so
/// that a stalled sender or a late tick moves it little. Fixed storage:
/// nothing allocates.
#[derive(Debug, Clone)]
pub struct PhaseLock {
    period_ns: i64,
    margin_ns: i64,
    errors: [i64; PHASE_WINDOW],
    n: usize,
    corrections: u64,
}

impl PhaseLock {
    /// A lock for a schedule of `period_ns` that wakes `margin` after the
    /// median arrival (at most half a period).
    pub fn new(period_ns: u64, margin: Duration) -> Self {
        let period_ns = i64::try_from(period_ns.max(1)).unwrap_or(i64::MAX);
        let margin_ns = i64::try_from(margin.as_nanos()).unwrap_or(i64::MAX).min(period_ns / 2);
        Self { period_ns, margin_ns, errors: [0; PHASE_WINDOW], n: 0, corrections: 0 }
    }

    /// One input frame that arrived at `arrival_ns` (CLOCK_MONOTONIC),
    /// drained by the tick of deadline `deadline_ns`. Returns the shift of
    /// the schedule to apply now (positive: later): zero until a window is
    /// full, then the window's median error, and the window starts again
    /// (its frames were seen at the old phase).
    pub fn observe(&mut self, deadline_ns: u64, arrival_ns: u64) -> i64 {
        let p = self.period_ns;
        // Where in the period (after a deadline) the frame arrived; wanted:
        // `margin` before a deadline, i.e. at p - margin.
        let at = (i128::from(arrival_ns) - i128::from(deadline_ns)).rem_euclid(i128::from(p)) as i64;
        let error = (at - (p - self.margin_ns) + p / 2).rem_euclid(p) - p / 2;
        self.errors[self.n] = error;
        self.n += 1;
        if self.n < PHASE_WINDOW {
            return 0;
        }
        self.n = 0;
        self.corrections += 1;
        let mut w = self.errors;
        *w.select_nth_unstable(PHASE_WINDOW / 2).1
    }

    /// Corrections made so far.
    pub fn corrections(&self) -> u64 {
        self.corrections
    }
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

#[cfg(test)]
mod tests {
    use super::*;

    const P: u64 = 1_000_000;

    /// Feeds a window of frames arriving `offset_ns` after each deadline
    /// (plus `jitter(i)`), returns the shift.
    fn window(lock: &mut PhaseLock, deadline0: u64, offset_ns: u64, jitter: impl Fn(usize) -> u64) -> i64 {
        let mut shift = 0;
        for i in 0..PHASE_WINDOW {
            let d = deadline0 + i as u64 * P;
            shift = lock.observe(d, d - P + offset_ns + jitter(i));
        }
        shift
    }

    /// A bus of queued frames whose wait never blocks (it reports the
    /// queue), counting receive calls.
    #[derive(Default)]
    struct Queue {
        frames: std::collections::VecDeque<Received>,
        recv_calls: usize,
        waits: usize,
    }

    impl CanBus for Queue {
        type Error = std::io::Error;
        fn send(&mut self, _frame: &crate::can::CanFrame) -> Result<(), Self::Error> {
            Ok(())
        }
        fn try_recv(&mut self) -> Result<Option<Received>, Self::Error> {
            self.recv_calls += 1;
            Ok(self.frames.pop_front())
        }
        fn wait_readable(&mut self, _until_ns: u64) -> bool {
            self.waits += 1;
            !self.frames.is_empty()
        }
    }

    #[derive(Debug, Clone, Copy)]
    struct NoSnapshot;
    impl Snapshot for NoSnapshot {
        fn initial() -> Self {
            NoSnapshot
        }
        fn log_changes(&self, _prev: &Self) {}
        fn log_status(&self, _lateness: &NsHistogram) {}
    }

    /// Complete once it has seen `needed` frames in the tick; records the
    /// frames seen before each tick.
    struct Counting {
        needed: usize,
        seen: usize,
        ticked_after: Vec<usize>,
    }

    impl RtNode for Counting {
        type Snapshot = NoSnapshot;
        fn on_frame(&mut self, _rx: &Received, _now: Tick) {
            self.seen += 1;
        }
        fn tick(&mut self, _now: Tick, _out: &mut Outbox) -> Flow {
            self.ticked_after.push(std::mem::take(&mut self.seen));
            Flow::Continue
        }
        fn shutdown(&mut self, _out: &mut Outbox) {}
        fn inputs_complete(&self, _now: Tick) -> bool {
            self.seen >= self.needed
        }
        fn snapshot(&self, _now: Tick, _socket: SocketStats) -> NoSnapshot {
            NoSnapshot
        }
    }

    fn queue(n: usize) -> Queue {
        let id = embedded_can::StandardId::new(0x100).unwrap();
        let frame = crate::can::CanFrame::from_parts(id, &[0]).unwrap();
        Queue { frames: (0..n).map(|_| Received { frame, timestamp: Duration::ZERO }).collect(), ..Queue::default() }
    }

    /// A [`Counting`] node with its outbox and rings, ticked through
    /// [`run_triggered_tick`].
    struct Harness {
        node: Counting,
        out: Outbox,
        tx: Senders<NoSnapshot>,
        _rings: Rings<NoSnapshot>,
    }

    impl Harness {
        fn new(needed: usize) -> Self {
            let (_l, tx, rings) = rings::<NoSnapshot>();
            let node = Counting { needed, seen: 0, ticked_after: Vec::new() };
            Self { node, out: Outbox::default(), tx, _rings: rings }
        }

        fn tick(&mut self, bus: &mut impl CanBus, k: u64, deadline_ns: u64) -> Vec<usize> {
            run_triggered_tick(&mut self.node, bus, &mut self.out, &mut self.tx, Tick::at_1khz(k), deadline_ns);
            self.node.ticked_after.clone()
        }
    }

    #[test]
    fn a_triggered_tick_runs_once_its_inputs_are_in_and_takes_a_backlog_whole() {
        let mut h = Harness::new(3);
        // Five frames waiting (a backlog: the inputs complete at the third):
        // the tick takes all five and runs without waiting on the bus, far
        // as its deadline is; one tick catches up what a stall queued.
        let mut bus = queue(5);
        let far = rt::monotonic_ns() + 60_000_000_000;
        assert_eq!((h.tick(&mut bus, 0, far), bus.recv_calls, bus.waits), (vec![5], 6, 0));
        // Two frames, the third to come: it waits on the bus (here a wait
        // that returns at once and says so), and ticks at the deadline.
        let mut bus = queue(2);
        assert_eq!((h.tick(&mut bus, 1, rt::monotonic_ns() + 1_000_000), bus.waits), (vec![5, 2], 1));
    }

    /// A bus empty until the tick waits, then holding `n` frames.
    struct Arriving(Queue, usize);

    impl CanBus for Arriving {
        type Error = std::io::Error;
        fn send(&mut self, frame: &crate::can::CanFrame) -> Result<(), Self::Error> {
            self.0.send(frame)
        }
        fn try_recv(&mut self) -> Result<Option<Received>, Self::Error> {
            self.0.try_recv()
        }
        fn wait_readable(&mut self, _until_ns: u64) -> bool {
            self.0.waits += 1;
            self.0.frames.extend(queue(self.1).frames);
            true
        }
    }

    #[test]
    fn a_frame_that_completes_the_inputs_during_the_wait_is_answered_without_another_receive() {
        let mut h = Harness::new(3);
        // Nothing at the window's opening; then five frames at once: the
        // tick runs on the third (one receive found the bus empty, three
        // took frames), and the other two wait for the next tick.
        let mut bus = Arriving(Queue::default(), 5);
        let ticked = h.tick(&mut bus, 0, u64::MAX);
        assert_eq!((ticked, bus.0.recv_calls, bus.0.waits, bus.0.frames.len()), (vec![3], 4, 1, 2));
    }

    #[test]
    fn a_triggered_tick_whose_inputs_never_come_runs_at_its_deadline_with_what_came() {
        let mut h = Harness::new(10);
        let mut bus = queue(4);
        // A deadline 2 ms ahead: the bus has nothing more after four frames,
        // its wait says so, the runner sleeps to the deadline and ticks.
        let deadline = rt::monotonic_ns() + 2_000_000;
        assert_eq!(h.tick(&mut bus, 0, deadline), vec![4]);
        assert!(rt::monotonic_ns() >= deadline);
        assert_eq!(bus.waits, 1);
        // A bound on the frames one tick takes, complete or not.
        h.node.needed = usize::MAX;
        let mut flood = queue(MAX_RX_PER_TICK + 10);
        assert_eq!(h.tick(&mut flood, 1, u64::MAX), vec![4, MAX_RX_PER_TICK]);
    }

    #[test]
    fn the_lock_moves_the_deadline_to_just_after_the_median_arrival() {
        let margin = Duration::from_micros(30);
        // Frames arrive 200 us after a deadline, so they wait 800 us for the
        // next: the lock moves the schedule 230 us later (the same phase as
        // 770 us earlier, the shorter way), to 30 us after the arrival.
        let mut lock = PhaseLock::new(P, margin);
        assert_eq!(window(&mut lock, 10 * P, 200_000, |_| 0), 230_000);
        // Frames arriving 990 us after a deadline (10 us before the next):
        // 20 us later.
        assert_eq!(window(&mut lock, 10 * P, 990_000, |_| 0), 20_000);
        // Already locked: no shift, whatever a third of the frames do.
        let jitter = |i: usize| if i.is_multiple_of(3) { 400_000 } else { 0 };
        assert_eq!(window(&mut lock, 10 * P, 970_000, jitter), 0);
        assert_eq!(lock.corrections(), 3);
        // Only a full window moves it.
        assert_eq!(lock.observe(10 * P, 10 * P + 1), 0);
    }
}
