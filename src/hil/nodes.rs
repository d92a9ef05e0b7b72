//! The two bench nodes as the real-time runner drives them: what each does
//! around its pure state machine (arming, the plant's hold and trace, the
//! controller's latency stamp) and what it reports to the monitor.

use super::runner::{RtNode, Snapshot};
use crate::bus::Received;
use crate::can::codec::{Faults, NodeState};
use crate::fault::Detection;
use crate::node::{ControllerNode, Outbox, PlantNode};
use crate::rt::Flow;
use crate::stats::{NsHistogram, SocketStats};
use crate::time::Tick;
use crate::trace::Trace;
use crate::wheel::{Wheel, Wheels};
use std::time::Duration;

/// The controller's input window: it wakes this long before each
/// deadline and ticks as soon as the period's sensor frames are in
/// ([`super::runner::run_triggered_tick`]), or at the deadline. The phase
/// lock ([`super::runner::PhaseLock`]) keeps the median arrival in the
/// middle of it, so that a frame up to a quarter period early or late
/// still starts its tick on arrival.
pub const SENSOR_WINDOW: Duration = Duration::from_micros(500);

/// The controller node on the runner.
#[derive(Debug)]
pub struct ControllerRt {
    /// The node.
    pub node: ControllerNode,
    fresh_sensor: bool,
    phase_lock: Option<Duration>,
    window: Option<Duration>,
    sync_timestamp: Option<Duration>,
    /// Ticks that ran with every 1 ms input of their period in
    /// ([`ControllerNode::period_inputs_in`]).
    pub ticks_with_inputs: u64,
}

impl ControllerRt {
    /// Wraps a controller node whose tick runs on the arrival of the
    /// sensor frames, within a [`SENSOR_WINDOW`] phase-locked around their
    /// median arrival: a sensor frame is answered as soon as its period's
    /// frames are in, instead of at a deadline anywhere up to a period
    /// later.
    pub fn new(node: ControllerNode) -> Self {
        Self {
            node,
            fresh_sensor: false,
            phase_lock: Some(SENSOR_WINDOW / 2),
            window: Some(SENSOR_WINDOW),
            sync_timestamp: None,
            ticks_with_inputs: 0,
        }
    }

    /// Wraps a controller node whose tick keeps the phase it started with
    /// and runs at its deadlines (the schedule before the phase lock and
    /// the input trigger; for comparison).
    pub fn free_running(node: ControllerNode) -> Self {
        Self { phase_lock: None, window: None, ..Self::new(node) }
    }
}

/// What the controller tick reports every snapshot period.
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
    pub abs_active: Wheels<bool>,
    /// Per wheel: the channel fault latched for the run.
    pub latched: Wheels<Option<Detection>>,
    /// Re-arms so far (`node::REARM_AFTER`).
    pub rearms: u64,
    /// Frames rejected so far.
    pub rejected: u64,
    /// Sensor timeouts so far (speeds, currents, chassis).
    pub sensor_timeouts: [u64; 3],
    /// Whether every input is within its timeout.
    pub inputs_fresh: bool,
    /// Socket counts.
    pub socket: SocketStats,
}

impl RtNode for ControllerRt {
    type Snapshot = ControllerSnapshot;

    fn on_frame(&mut self, rx: &Received, now: Tick) {
        let before = self.node.newest_sensor_timestamp;
        self.node.on_frame(rx, now);
        self.fresh_sensor = true;
        if self.node.newest_sensor_timestamp != before {
            // A sensor frame that decoded: the one the tick is to follow.
            self.sync_timestamp = self.node.newest_sensor_timestamp;
        }
    }

    fn tick(&mut self, now: Tick, out: &mut Outbox) -> Flow {
        self.ticks_with_inputs += u64::from(self.node.period_inputs_in(now));
        self.node.tick(now, out);
        Flow::Continue
    }

    fn phase_lock(&self) -> Option<Duration> {
        self.phase_lock
    }

    fn trigger_window(&self) -> Option<Duration> {
        self.window
    }

    fn inputs_complete(&self, now: Tick) -> bool {
        self.node.period_inputs_in(now)
    }

    fn take_sync_timestamp(&mut self) -> Option<Duration> {
        self.sync_timestamp.take()
    }

    fn shutdown(&mut self, out: &mut Outbox) {
        self.node.shutdown(out);
    }

    fn take_answered_timestamp(&mut self) -> Option<Duration> {
        let fresh = std::mem::take(&mut self.fresh_sensor);
        if fresh && self.node.state() == NodeState::Running {
            self.node.newest_sensor_timestamp
        } else {
            None
        }
    }

    fn snapshot(&self, now: Tick, socket: SocketStats) -> ControllerSnapshot {
        let n = &self.node;
        ControllerSnapshot {
            tick: now.index,
            state: n.state(),
            faults: n.faults,
            est_speed_mps: n.last.est_speed_mps,
            abs_active: n.last.abs_active,
            latched: n.latched(),
            rearms: n.rearms,
            rejected: n.stats.rejected(),
            sensor_timeouts: n.sensor_timeouts,
            inputs_fresh: n.inputs_fresh(),
            socket,
        }
    }
}

fn log_link(socket: &SocketStats, prev: &SocketStats) {
    if socket.link_down_events > prev.link_down_events {
        tracing::warn!("CAN link down; reopening with backoff");
    }
    if socket.reopens > prev.reopens {
        tracing::info!("CAN link reopened");
    }
}

impl Snapshot for ControllerSnapshot {
    fn initial() -> Self {
        Self::default()
    }

    fn log_changes(&self, prev: &Self) {
        if self.state != prev.state {
            tracing::info!(state = ?self.state, "controller state");
            if prev.state == NodeState::Idle && self.rearms > 0 {
                tracing::info!("sensors back: armed again after a stop ended");
            }
            if self.state == NodeState::Idle {
                tracing::warn!(
                    "no sensor frames for {:?}: the stop is over; Idle, re-armed, until fresh frames (docs/hil.md)",
                    crate::node::REARM_AFTER
                );
            }
        }
        for (i, what) in ["wheel speeds", "ECB currents", "pedal/accelerometer"].iter().enumerate() {
            if self.sensor_timeouts[i] > prev.sensor_timeouts[i] {
                tracing::warn!("sensor timeout: no valid {what} frames; degraded mode (docs/hil.md)");
            }
        }
        for w in Wheel::ALL {
            if let (Some(d), None) = (self.latched[w], prev.latched[w]) {
                let reaction = match d {
                    Detection::EcbOpen | Detection::EcbShort => "coil switched off, ABS on the other wheels",
                    Detection::CurrentSensor => "current loop open (feed-forward)",
                    _ => "no ABS on this wheel, backup duty",
                };
                tracing::warn!("wheel {}: {} latched for the run: {reaction} (docs/scenarios.md)", w.name(), d.name());
            }
        }
        // A timeout that ended, also one that began and ended between two
        // snapshots.
        let timed_out = self.sensor_timeouts.iter().any(|t| *t > 0);
        let ended = !prev.inputs_fresh || self.sensor_timeouts != prev.sensor_timeouts;
        if timed_out && ended && self.inputs_fresh && self.state != NodeState::Idle {
            // What a timeout ends, whatever else is still flagged (a coil
            // fault latched for the run keeps `faults` set).
            tracing::info!("sensors back: fresh frames on every input");
        }
        if prev.faults.any() && !self.faults.any() && self.state != NodeState::Idle {
            tracing::info!("faults clear: degraded mode left");
        }
        log_link(&self.socket, &prev.socket);
    }

    fn log_status(&self, lateness: &NsHistogram) {
        tracing::info!(
            "controller tick {} state {:?} v_est {:.2} m/s abs {:?} faults {} rejected {} lateness p99 {:.0} us",
            self.tick,
            self.state,
            self.est_speed_mps,
            self.abs_active.0,
            self.faults.any(),
            self.rejected,
            lateness.percentiles().p99_us
        );
    }
}

/// The plant node on the runner: it holds the scenario at t = 0 until the
/// controller arms (or the wait is over), records the trace, and stops when
/// the vehicle does or the scenario's time is up.
#[derive(Debug)]
pub struct PlantRt {
    /// The node.
    pub node: PlantNode,
    /// The record of the run (capacity for the whole scenario: recording
    /// never reallocates).
    pub trace: Trace,
    wait_ticks: u64,
    armed_seen: bool,
    run_ticks: u64,
    max_ticks: u64,
    /// The tick the schedule is to run next (the one after the last run).
    next_index: u64,
    /// Ticks of the schedule the thread did not run in time and the
    /// physics ran late ([`PlantNode::catch_up`]).
    pub caught_up: u64,
}

impl PlantRt {
    /// Wraps a plant node running a scenario of `max_time_s` at `period`;
    /// `wait` is how long to hold for the controller (`None`: start at once).
    pub fn new(node: PlantNode, max_time_s: f64, period: Duration, wait: Option<Duration>) -> Self {
        let max_ticks = Trace::ticks_for(max_time_s, period);
        let wait_ticks = wait.map_or(0, |d| (d.as_nanos() / period.as_nanos().max(1)) as u64);
        Self {
            node,
            trace: Trace::with_capacity(period, max_ticks as usize + 1),
            wait_ticks,
            armed_seen: wait.is_none(),
            run_ticks: 0,
            max_ticks,
            next_index: 0,
            caught_up: 0,
        }
    }

    /// One tick of the schedule, run on time (`out`: its frames) or late.
    fn step(&mut self, now: Tick, out: Option<&mut Outbox>) -> Flow {
        self.armed_seen |= self.node.controller_ready() || now.index >= self.wait_ticks;
        self.node.hold = !self.armed_seen;
        match out {
            Some(out) => self.node.tick(now, out),
            None => self.node.catch_up(now),
        }
        if !self.node.hold {
            self.trace.try_record(&self.node);
            self.run_ticks += 1;
        }
        if self.node.truth().stopped || self.run_ticks >= self.max_ticks {
            Flow::Stop
        } else {
            Flow::Continue
        }
    }
}

/// What the plant tick reports every snapshot period.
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

impl RtNode for PlantRt {
    type Snapshot = PlantSnapshot;

    fn on_frame(&mut self, rx: &Received, now: Tick) {
        self.node.on_frame(rx, now);
    }

    fn tick(&mut self, now: Tick, out: &mut Outbox) -> Flow {
        // The periods a stall of this thread skipped: the vehicle did not
        // stop moving meanwhile, so the physics runs them now, and the
        // trace records them, before this tick's frames go out.
        let skipped = now.index.saturating_sub(self.next_index).min(crate::node::MAX_CATCH_UP_PERIODS);
        self.next_index = now.index + 1;
        for late in (now.index - skipped)..now.index {
            self.caught_up += 1;
            if self.step(Tick::new(late, now.period), None) == Flow::Stop {
                out.clear();
                return Flow::Stop;
            }
        }
        self.step(now, Some(out))
    }

    fn shutdown(&mut self, out: &mut Outbox) {
        // The plant sends nothing more: the controller's duty timeout and
        // the ECB drivers' safe state are the rig's.
        out.clear();
    }

    fn snapshot(&self, now: Tick, socket: SocketStats) -> PlantSnapshot {
        let t = self.node.truth();
        PlantSnapshot {
            tick: now.index,
            hold: self.node.hold,
            time_s: t.time_s,
            speed_mps: t.speed_mps,
            duty_timed_out: self.node.telemetry.duty_timed_out,
            duty_timeouts: self.node.duty_timeouts,
            rejected: self.node.stats.rejected(),
            socket,
        }
    }
}

impl Snapshot for PlantSnapshot {
    fn initial() -> Self {
        Self { hold: true, ..Self::default() }
    }

    fn log_changes(&self, prev: &Self) {
        if prev.hold && !self.hold {
            tracing::info!("plant running (controller armed, or wait over)");
        }
        if self.duty_timed_out && !prev.duty_timed_out {
            tracing::warn!("duty timeout: no valid duty frames; ECB drivers in their safe state");
        }
        if !self.duty_timed_out && prev.duty_timed_out {
            tracing::info!("duty frames back: safe state left");
        }
        log_link(&self.socket, &prev.socket);
    }

    fn log_status(&self, _lateness: &NsHistogram) {
        tracing::info!(
            "plant t {:.2} s v {:.2} m/s duty timeouts {} rejected {}",
            self.time_s,
            self.speed_mps,
            self.duty_timeouts,
            self.rejected
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bus::{CanBus, VirtualBus};
    use crate::config::Config;

    /// A wet-jennite stop with both nodes driven as their threads drive
    /// them, on the in-process bus, each thread stalling as `stalls(k)`
    /// says for its tick `k` (a stalled tick is not run: the next one's
    /// index jumps past it). Returns the stopping distance, the plant's
    /// scenario time at the stop and the wall's (the schedule's index).
    fn stop_with_stalls(plant_stalls: impl Fn(u64) -> bool, ctrl_stalls: impl Fn(u64) -> bool) -> (f64, f64, f64) {
        let cfg = Config::default();
        let sc = crate::scenario::builtin("wet-jennite").unwrap();
        let mut plant = PlantRt::new(PlantNode::new(&cfg, &sc, 1), sc.max_time_s, crate::time::PERIOD_1KHZ, None);
        let mut ctrl = ControllerRt::new(ControllerNode::new(&cfg));
        let bus = VirtualBus::new(0);
        let (mut plant_port, mut ctrl_port) = (bus.port(), bus.port());
        let mut out = Outbox::default();
        for k in 0..20_000 {
            let now = Tick::at_1khz(k);
            if !plant_stalls(k) {
                while let Some(rx) = plant_port.try_recv().unwrap() {
                    plant.on_frame(&rx, now);
                }
                let flow = plant.tick(now, &mut out);
                for f in out.iter() {
                    plant_port.send(f).unwrap();
                }
                if flow == Flow::Stop {
                    let t = plant.node.truth();
                    return (t.distance_m, t.time_s, now.time().as_secs_f64());
                }
            }
            if !ctrl_stalls(k) {
                while let Some(rx) = ctrl_port.try_recv().unwrap() {
                    ctrl.on_frame(&rx, now);
                }
                ctrl.tick(now, &mut out);
                for f in out.iter() {
                    ctrl_port.send(f).unwrap();
                }
            }
            bus.advance(crate::time::PERIOD_1KHZ);
        }
        panic!("no stop in 20 s");
    }

    /// A stall of 3 periods in every 10 after the first 0.2 s: 30 % of the
    /// deadlines missed, more than the 18 % a loaded CI guest showed.
    fn stalled(k: u64) -> bool {
        k > 200 && k % 10 >= 7
    }

    #[test]
    fn a_node_whose_thread_stalls_keeps_the_walls_time_and_the_stop_is_the_same() {
        let (d0, t0, wall0) = stop_with_stalls(|_| false, |_| false);
        assert!((t0 - wall0).abs() < 0.002, "no stalls: plant time {t0} s, wall {wall0} s");
        // Stalls of the plant's thread, of the controller's, and of both at
        // different times: the world's time stays the wall's and the stop
        // within 1.5 % of the one without stalls. Measured: +1.1 % (the
        // sensor frames the stalled plant could not send), +0.0 % and
        // +0.4 %. A node whose time stood still through its stalls, as
        // before, made these +1.2 % with the plant's time 2.8 s behind the
        // wall, +5.5 % and +0.1 % with it 2.7 s behind.
        type Stalls<'a> = &'a dyn Fn(u64) -> bool;
        let cases: [(&str, Stalls, Stalls); 3] = [
            ("plant", &stalled, &|_| false),
            ("controller", &|_| false, &stalled),
            ("both", &stalled, &|k| stalled(k + 5)),
        ];
        for (who, p, c) in cases {
            let (d, t, wall) = stop_with_stalls(p, c);
            assert!((t - wall).abs() < 0.002, "{who} stalls: plant time {t} s against the wall's {wall} s");
            assert!((d / d0 - 1.0).abs() < 0.015, "{who} stalls: stopped in {d} m against {d0} m without");
        }
    }

    #[test]
    fn the_controllers_tick_waits_for_all_three_sensor_frames_of_its_period() {
        let cfg = Config::default();
        let sc = crate::scenario::builtin("wet-jennite").unwrap();
        let mut plant = PlantNode::new(&cfg, &sc, 1);
        let mut ctrl = ControllerRt::new(ControllerNode::new(&cfg));
        assert_eq!(ctrl.trigger_window(), Some(SENSOR_WINDOW));
        let bus = VirtualBus::new(0);
        let (mut plant_port, mut ctrl_port) = (bus.port(), bus.port());
        let mut out = Outbox::default();
        for k in 0..8 {
            let now = Tick::at_1khz(k);
            plant.tick(now, &mut out);
            for f in out.iter() {
                plant_port.send(f).unwrap();
            }
            // Wheel speeds, currents, chassis: complete at the third only,
            // and only for the tick that received them.
            let mut complete = Vec::new();
            while let Some(rx) = ctrl_port.try_recv().unwrap() {
                ctrl.on_frame(&rx, now);
                complete.push(ctrl.inputs_complete(now));
            }
            if k == 0 {
                // The first frame of each input only starts its plausibility
                // reference (and the plant's first tick sends its status
                // too): nothing accepted, nothing to tick on.
                assert!(!complete.iter().any(|c| *c), "{complete:?}");
            } else {
                assert_eq!(complete, [false, false, true], "tick {k}");
            }
            assert!(!ctrl.inputs_complete(Tick::at_1khz(k + 1)));
            ctrl.tick(now, &mut out);
            bus.advance_ms();
        }
        assert_eq!(ctrl.ticks_with_inputs, 7);
        // Without the trigger the node says so, and the runner ticks it at
        // its deadlines.
        assert_eq!(ControllerRt::free_running(ControllerNode::new(&cfg)).trigger_window(), None);
    }
}

#[cfg(test)]
mod log_tests {
    use super::*;
    use std::sync::{Arc, Mutex};

    /// What `log_changes(prev)` logs, as text.
    fn logged(now: &ControllerSnapshot, prev: &ControllerSnapshot) -> String {
        let buf = Arc::new(Mutex::new(Vec::<u8>::new()));
        let sink = buf.clone();
        let subscriber =
            tracing_subscriber::fmt().with_writer(move || Sink(sink.clone())).with_ansi(false).without_time().finish();
        tracing::subscriber::with_default(subscriber, || now.log_changes(prev));
        let text = String::from_utf8_lossy(&buf.lock().unwrap()).into_owned();
        text
    }

    struct Sink(Arc<Mutex<Vec<u8>>>);

    impl std::io::Write for Sink {
        fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
            self.0.lock().unwrap().extend_from_slice(b);
            Ok(b.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    #[test]
    fn the_end_of_a_timeout_is_logged_though_a_latched_coil_fault_keeps_a_flag_set() {
        let running = ControllerSnapshot { state: NodeState::Running, inputs_fresh: true, ..Default::default() };
        let mut stale = running;
        stale.inputs_fresh = false;
        stale.sensor_timeouts = [1, 1, 1];
        let mut back = stale;
        back.inputs_fresh = true;
        // The link flap's guest stall latched a coil fault: a flag stays set.
        back.faults.wheel.0[2] = true;
        stale.faults.wheel.0[2] = true;
        let text = logged(&back, &stale);
        assert!(text.contains("sensors back: fresh frames on every input"), "{text}");
        assert!(!text.contains("degraded mode left"), "{text}");
        // A timeout that began and ended between two snapshots.
        let mut brief = running;
        brief.sensor_timeouts = [1, 0, 0];
        assert!(logged(&brief, &running).contains("sensors back"));
        // At the start of a run, nothing of sensors coming back.
        assert!(!logged(&running, &ControllerSnapshot::initial()).contains("sensors back"));
    }
}
