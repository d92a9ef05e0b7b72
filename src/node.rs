//! The two nodes of the bench as frame-in, frame-out state machines.
//!
//! Neither knows of sockets, threads or clocks: a runner feeds received
//! frames to `on_frame`, calls `tick` once per control period with its
//! [`Tick`], and sends what lands in the [`Outbox`]. The in-process
//! simulation, vcan and a real rig drive exactly this code. What each node
//! receives, which of it is E2E-protected and how often it sends its
//! status frames all come from the DBC's message table.

use crate::bus::{CanBus, Received};
use crate::can::codec::{
    self, ChassisMsg, Decoded, DutyMsg, EcbCurrentsMsg, Faults, NodeState, StatusMsg, WheelSpeedsMsg,
};
use crate::can::messages as m;
use crate::can::{CanFrame, E2eCheck, E2eReceiver, E2eSender, E2eStats};
use crate::config::Config;
use crate::control::monitor::{CoilMonitor, Input, StuckSpeed};
use crate::control::{Controller, ControllerInputs, ControllerOutputs};
use crate::fault::{Detection, Detections, FaultInjector, TxFrames};
use crate::plant::{DutyTimeoutAction, PlantSettings};
use crate::plant::{Plant, PlantInputs, Truth};
use crate::plausibility::{self as pl, Channels, RateGuard, Reference, Verdict};
use crate::scenario::Scenario;
use crate::time::Tick;
use crate::wheel::{Wheel, Wheels};
use std::time::Duration;

/// Frames a node wants sent this tick (fixed capacity, no allocation).
#[derive(Debug, Clone, Copy)]
pub struct Outbox {
    frames: [Option<CanFrame>; Outbox::CAPACITY],
    len: usize,
}

impl Default for Outbox {
    fn default() -> Self {
        Self { frames: [None; Self::CAPACITY], len: 0 }
    }
}

impl Outbox {
    /// Most frames one tick can produce.
    pub const CAPACITY: usize = crate::fault::TX_CAPACITY;

    fn push(&mut self, f: CanFrame) {
        // Each node sends at most 5 frames per tick, the fault injector's
        // duplicates and babble included at most 16.
        if self.len < Self::CAPACITY {
            self.frames[self.len] = Some(f);
            self.len += 1;
        }
    }

    /// Empties the outbox.
    pub fn clear(&mut self) {
        self.len = 0;
    }

    /// The frames, in order.
    pub fn iter(&self) -> impl Iterator<Item = &CanFrame> {
        self.frames[..self.len].iter().flatten()
    }

    /// Number of frames.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

/// Receive-side counts of a node.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RxStats {
    /// Frames received (any identifier).
    pub received: u64,
    /// Frames dropped by the E2E check.
    pub rejected_e2e: u64,
    /// Frames that did not decode (unknown identifier or wrong length).
    pub decode_errors: u64,
    /// Frames sent.
    pub sent: u64,
    /// Frames that passed the CRC but whose values cannot be true
    /// ([`crate::plausibility`]): dropped.
    pub implausible: u64,
    /// Frames beyond their identifier's cycle rate: a second sender or a
    /// babbling node (flagged; each frame is still checked on its own).
    pub too_fast: u64,
    /// Frames with a valid CRC and a repeated or out-of-sequence counter
    /// (interleaving counters of two senders, or a stuck one).
    pub counter_anomalies: u64,
    /// Logging frames (`ControllerStatus`, `ControllerTorque`) that the
    /// controller cannot have sent (plant only): not recorded.
    pub unexpected_sender: u64,
}

impl RxStats {
    /// All frames rejected.
    pub fn rejected(&self) -> u64 {
        self.rejected_e2e + self.decode_errors + self.implausible + self.unexpected_sender
    }
}

/// What a node consumes, from the DBC: each message it receives, with an
/// E2E receiver for the protected ones.
#[derive(Debug, Clone)]
struct RxSet {
    entries: Vec<(u32, Option<E2eReceiver>)>,
}

impl RxSet {
    /// The receive set of DBC node `node`, accepting counter gaps up to `gap`.
    fn of_node(node: &'static str, gap: u8) -> Self {
        let entries = crate::can::received_by(node).map(|m| (m.id, m.e2e_data_id.map(|d| E2eReceiver::new(d, gap))));
        Self { entries: entries.collect() }
    }

    fn receiver(&mut self, id: embedded_can::Id) -> Option<&mut E2eReceiver> {
        self.receiver_raw(crate::can::frame::raw_id(id))
    }

    fn receiver_raw(&mut self, id: u32) -> Option<&mut E2eReceiver> {
        self.entries.iter_mut().find(|(rid, _)| *rid == id).and_then(|(_, rx)| rx.as_mut())
    }

    fn e2e_stats(&self, id: embedded_can::Id) -> E2eStats {
        let id = crate::can::frame::raw_id(id);
        self.entries
            .iter()
            .find(|(rid, _)| *rid == id)
            .and_then(|(_, rx)| rx.as_ref())
            .map_or_else(E2eStats::default, |r| r.stats)
    }

    /// Decodes and, for protected identifiers, E2E-checks a frame.
    fn check_and_decode(&mut self, frame: &CanFrame, stats: &mut RxStats) -> Option<Decoded> {
        stats.received += 1;
        if let Some(rx) = self.receiver(embedded_can::Frame::id(frame)) {
            if !rx.check(embedded_can::Frame::data(frame)).accepted() {
                stats.rejected_e2e += 1;
                return None;
            }
        }
        match codec::decode(frame) {
            Ok(d) => Some(d),
            Err(_) => {
                stats.decode_errors += 1;
                None
            }
        }
    }
}

/// When a message was last accepted, for its timeout.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Freshness {
    /// Tick time of the newest accepted frame.
    pub last: Option<Duration>,
}

impl Freshness {
    fn fresh(&self, now: Tick, timeout: Duration) -> bool {
        self.last.is_some_and(|t| now.since(t) <= timeout)
    }
}

/// Cycle time of a generated message type, from the DBC.
fn cycle_of(id: embedded_can::Id) -> Duration {
    crate::can::spec_of(id).cycle_time()
}

/// The brake-controller node.
#[derive(Debug)]
pub struct ControllerNode {
    ctrl: Controller,
    state: NodeState,
    timeout: Duration,
    rx: RxSet,
    speeds: (Freshness, WheelSpeedsMsg),
    currents: (Freshness, EcbCurrentsMsg),
    chassis: (Freshness, ChassisMsg),
    tx_duty: E2eSender,
    status_cycle: Duration,
    e2e_rejects_since_status: u64,
    /// Frame counts.
    pub stats: RxStats,
    /// The last step's outputs.
    pub last: ControllerOutputs,
    /// The fault flags of the last tick.
    pub faults: Faults,
    /// Ticks spent with any fault flag set.
    pub degraded_ticks: u64,
    /// Newest sensor frame's arrival time (bus clock), for latency figures.
    pub newest_sensor_timestamp: Option<Duration>,
    /// Times each input went stale (fresh, then older than the timeout):
    /// wheel speeds, currents, chassis.
    pub sensor_timeouts: [u64; 3],
    was_fresh: [bool; 3],
    /// Per input (speeds, currents, chassis): frames dropped as implausible.
    pub implausible: [u64; 3],
    /// Per input: frames beyond the cycle rate (a second sender).
    pub too_fast: [u64; 3],
    /// Per input: valid-CRC frames with a repeated or out-of-sequence counter.
    pub counter_anomalies: [u64; 3],
    /// What the controller flagged and when (fault matrix, summary).
    pub detections: Detections,
    checks: InputChecks,
    coils: CoilMonitor,
    stuck: StuckSpeed,
    /// Duty sent last tick (what the plant applies this one).
    sent_duty: Wheels<f64>,
    /// More than one `EcbCurrents` frame was accepted this tick.
    currents_burst: bool,
}

/// The controller's plausibility state for its three inputs.
#[derive(Debug, Clone, Default)]
struct InputChecks {
    speeds: Reference<4>,
    currents: Reference<4>,
    chassis: Reference<2>,
    rate: [RateGuard; 3],
    /// Per wheel: failed speed and current channels.
    speed_channels: Channels<4>,
    current_channels: Channels<4>,
    /// A channel that failed in the last verdict.
    newly_failed: Option<(usize, Detection)>,
    /// Largest plausible coil current (the supply through the coil).
    current_max_a: f64,
    implausible_since_status: bool,
    too_fast_since_status: bool,
    anomalies_since_status: u32,
}

impl InputChecks {
    fn reset(&mut self, input: usize) {
        match input {
            0 => self.speeds.reset(),
            1 => self.currents.reset(),
            _ => self.chassis.reset(),
        }
    }

    /// The values of a decoded input frame against their reference.
    fn verdict(&mut self, d: &Decoded, cycles: u8, in_sequence: bool) -> Verdict {
        match d {
            Decoded::WheelSpeeds(s) => {
                let (steps, range) = (&[pl::WHEEL_STEP_RADPS; 4], &[(0.0, f64::MAX); 4]);
                let speeds = &s.speed_radps.0;
                let (v, newly) = self.speed_channels.check(&mut self.speeds, speeds, cycles, steps, range, in_sequence);
                self.newly_failed = newly.then(|| (failed_index(&self.speed_channels), Detection::SpeedSensor));
                v
            }
            Decoded::EcbCurrents(c) => {
                let max = self.current_max_a + pl::CURRENT_MARGIN_A;
                let (steps, range) = (&[pl::CURRENT_STEP_A; 4], &[(0.0, max); 4]);
                let currents = &c.current_a.0;
                let (v, newly) =
                    self.current_channels.check(&mut self.currents, currents, cycles, steps, range, in_sequence);
                // Classified by the coil monitor (node tick).
                self.newly_failed = newly.then(|| (failed_index(&self.current_channels), Detection::CurrentSensor));
                v
            }
            Decoded::Chassis(c) => self.chassis.check(
                &[c.long_accel_mps2, c.pedal],
                cycles,
                &[pl::ACCEL_STEP_MPS2, pl::PEDAL_STEP],
                &[(-pl::ACCEL_MAX_MPS2, pl::ACCEL_MAX_MPS2), (0.0, 1.0005)],
            ),
            _ => Verdict::Plausible,
        }
    }
}

/// The newest failed channel (the last one of the mask: channels fail one
/// per frame).
fn failed_index(c: &Channels<4>) -> usize {
    c.failed.iter().rposition(|f| *f).unwrap_or(0)
}

/// The controller's inputs, in the order of its per-input counters.
const CONTROLLER_INPUTS: [embedded_can::Id; 3] =
    [m::WheelSpeeds::MESSAGE_ID, m::EcbCurrents::MESSAGE_ID, m::ChassisSensors::MESSAGE_ID];

impl ControllerNode {
    /// A controller node from a configuration.
    pub fn new(cfg: &Config) -> Self {
        let f = &cfg.controller.faults;
        Self {
            ctrl: Controller::new(&cfg.controller),
            state: NodeState::Idle,
            timeout: Duration::from_millis(u64::from(f.sensor_timeout_ms)),
            rx: RxSet::of_node(crate::can::CONTROLLER, f.max_counter_gap),
            speeds: Default::default(),
            currents: Default::default(),
            chassis: Default::default(),
            tx_duty: E2eSender::default(),
            status_cycle: cycle_of(m::ControllerStatus::MESSAGE_ID),
            e2e_rejects_since_status: 0,
            stats: RxStats::default(),
            last: ControllerOutputs::default(),
            faults: Faults::default(),
            degraded_ticks: 0,
            newest_sensor_timestamp: None,
            sensor_timeouts: [0; 3],
            was_fresh: [false; 3],
            implausible: [0; 3],
            too_fast: [0; 3],
            counter_anomalies: [0; 3],
            detections: Detections::default(),
            coils: CoilMonitor::new(
                cfg.controller.actuator.supply_voltage_v / cfg.controller.actuator.coil_resistance_ohm.max(1e-6),
                // kp = L w and ki = R w (actuator calibration): L / R = kp / ki.
                cfg.controller.actuator.kp_v_per_a / cfg.controller.actuator.ki_v_per_as.max(1e-9),
                1e-3,
            ),
            stuck: StuckSpeed::default(),
            sent_duty: Wheels::splat(0.0),
            currents_burst: false,
            checks: InputChecks {
                current_max_a: cfg.controller.actuator.supply_voltage_v
                    / cfg.controller.actuator.coil_resistance_ohm.max(1e-6),
                ..InputChecks::default()
            },
        }
    }

    /// The node state.
    pub fn state(&self) -> NodeState {
        self.state
    }

    /// Per wheel, the channel fault latched for the run, if any: a coil
    /// switched off (`EcbOpen`, `EcbShort`), a current sensor taken as
    /// invalid (`CurrentSensor`), a speed sensor failed (`SpeedSensor`,
    /// `SpeedStuck`). The coil comes first: it is what stops the braking.
    pub fn latched(&self) -> Wheels<Option<Detection>> {
        Wheels(std::array::from_fn(|i| {
            self.coils.failed[i]
                .or((self.checks.current_channels.failed[i]).then_some(Detection::CurrentSensor))
                .or((self.checks.speed_channels.failed[i]).then_some(Detection::SpeedSensor))
                .or(self.stuck.failed[i].then_some(Detection::SpeedStuck))
        }))
    }

    /// E2E counts per protected input: wheel speeds, currents, chassis.
    pub fn e2e_stats(&self) -> [E2eStats; 3] {
        CONTROLLER_INPUTS.map(|id| self.rx.e2e_stats(id))
    }

    /// Feeds one received frame in tick `now`. An input frame is checked,
    /// in order: its rate (a second sender is flagged), its CRC, its values
    /// against the physics since the last accepted one (an implausible frame
    /// is dropped and its counter check undone), then its counter.
    pub fn on_frame(&mut self, rx: &Received, now: Tick) {
        let id = crate::can::frame::raw_id(embedded_can::Frame::id(&rx.frame));
        let decoded = match CONTROLLER_INPUTS.iter().position(|i| crate::can::frame::raw_id(*i) == id) {
            Some(input) => self.check_input(input, rx, now),
            None => {
                let rejected_before = self.stats.rejected_e2e;
                let d = self.rx.check_and_decode(&rx.frame, &mut self.stats);
                self.e2e_rejects_since_status += self.stats.rejected_e2e - rejected_before;
                d
            }
        };
        let fresh = Freshness { last: Some(now.time()) };
        match decoded {
            Some(Decoded::WheelSpeeds(s)) => self.speeds = (fresh, s),
            Some(Decoded::EcbCurrents(c)) => {
                self.currents_burst |= self.currents.0 == fresh;
                self.currents = (fresh, c);
            }
            Some(Decoded::Chassis(c)) => self.chassis = (fresh, c),
            _ => return,
        }
        self.newest_sensor_timestamp = Some(rx.timestamp);
    }

    /// The checks of one input frame (`input` indexes [`CONTROLLER_INPUTS`]);
    /// the decoded frame if it may be used.
    fn check_input(&mut self, input: usize, rx: &Received, now: Tick) -> Option<Decoded> {
        self.stats.received += 1;
        let cycle_s = cycle_of(CONTROLLER_INPUTS[input]).as_secs_f64();
        if !self.checks.rate[input].admit(now.time().as_secs_f64(), cycle_s) {
            self.detections.note(Detection::TooFast, now.time());
            self.too_fast[input] += 1;
            self.stats.too_fast += 1;
            self.checks.too_fast_since_status = true;
        }
        let id = crate::can::frame::raw_id(embedded_can::Frame::id(&rx.frame));
        let data = embedded_can::Frame::data(&rx.frame);
        let e2e = self.rx.receiver_raw(id)?;
        let before = e2e.seq();
        let outcome = e2e.check(data);
        let e2e_reject = |node: &mut Self, d: Detection| {
            node.detections.note(d, now.time());
            node.stats.rejected_e2e += 1;
            node.e2e_rejects_since_status += 1;
        };
        if matches!(outcome, E2eCheck::WrongCrc { .. } | E2eCheck::InvalidCounter(_)) {
            e2e_reject(self, Detection::E2e);
            return None;
        }
        let decoded = match codec::decode(&rx.frame) {
            Ok(d) => d,
            Err(_) => {
                self.stats.decode_errors += 1;
                return None;
            }
        };
        let cycles = match outcome {
            E2eCheck::OkSomeLost { lost } => lost.saturating_add(1),
            _ => 1,
        };
        let verdict = self.checks.verdict(&decoded, cycles, outcome.accepted());
        if let Some((w, d)) = self.checks.newly_failed.take() {
            let d = match (d, &decoded) {
                // A current that jumps on one coil: open, shorted or a sensor.
                (Detection::CurrentSensor, Decoded::EcbCurrents(c)) => {
                    let w = Wheel::ALL[w];
                    let d = self.coils.classify(w, c.current_a[w]);
                    self.coils.fail(w, d);
                    d
                }
                _ => d,
            };
            self.detections.note(d, now.time());
        }
        match verdict {
            Verdict::Implausible => {
                self.detections.note(Detection::Implausible, now.time());
                if let Some(e2e) = self.rx.receiver_raw(id) {
                    e2e.undo(before, outcome);
                }
                self.implausible[input] += 1;
                self.stats.implausible += 1;
                self.checks.implausible_since_status = true;
                return None;
            }
            Verdict::Acquiring | Verdict::Plausible if !outcome.accepted() => {
                // A valid CRC and plausible values on a repeated or
                // out-of-sequence counter: a stuck sender, lost frames, or
                // two senders' counters interleaving.
                self.counter_anomalies[input] += 1;
                self.stats.counter_anomalies += 1;
                self.checks.anomalies_since_status += 1;
                e2e_reject(self, Detection::CounterAnomaly);
                return None;
            }
            Verdict::Acquiring => return None,
            Verdict::Plausible => {}
        }
        Some(decoded)
    }

    /// Input freshness: counts each input going stale (and resynchronises
    /// its E2E receiver: the sender may have restarted with any counter).
    fn freshness(&mut self, now: Tick) -> [bool; 3] {
        let to = self.timeout;
        let ok = [self.speeds.0.fresh(now, to), self.currents.0.fresh(now, to), self.chassis.0.fresh(now, to)];
        for (i, id) in CONTROLLER_INPUTS.into_iter().enumerate() {
            if self.was_fresh[i] && !ok[i] {
                self.detections.note(Detection::Timeout, now.time());
                self.sensor_timeouts[i] += 1;
                if let Some(rx) = self.rx.receiver(id) {
                    rx.resync();
                }
                // Its next values are checked against each other, not
                // against values from before the gap.
                self.checks.reset(i);
            }
            self.was_fresh[i] = ok[i];
        }
        ok
    }

    /// One control period: steps the controller and fills `out` with the
    /// duty frame (every tick once running) and the status and torque frames
    /// (at their DBC cycle time).
    pub fn tick(&mut self, now: Tick, out: &mut Outbox) {
        out.clear();
        let to = self.timeout;
        let all_fresh = self.speeds.0.fresh(now, to) && self.currents.0.fresh(now, to) && self.chassis.0.fresh(now, to);
        match self.state {
            NodeState::Idle if all_fresh => self.state = NodeState::Armed,
            NodeState::Idle => return,
            NodeState::Armed => self.state = NodeState::Running,
            NodeState::Running | NodeState::SafeStop => {}
        }
        let [speeds_ok, currents_ok, chassis_ok] = self.freshness(now);
        let (speed_ok, current_ok, coil_off) = self.monitor(now);
        self.faults = Faults {
            wheel: Wheels(Wheel::ALL.map(|w| !(speed_ok[w] && current_ok[w] && speeds_ok && currents_ok))),
            pedal: !chassis_ok,
            accel: !chassis_ok,
            all_wheels: !speeds_ok,
            e2e: self.e2e_rejects_since_status > 0,
            implausible: self.checks.implausible_since_status,
            // One counter anomaly is a burst of lost frames; interleaving
            // counters give one per frame of the second sender.
            second_sender: self.checks.too_fast_since_status || self.checks.anomalies_since_status >= 2,
        };
        if self.faults.any() {
            self.degraded_ticks += 1;
        }
        let inputs = ControllerInputs {
            wheel_speed_radps: self.speeds.1.speed_radps,
            current_a: self.currents.1.current_a,
            long_accel_mps2: self.chassis.1.long_accel_mps2,
            pedal: self.chassis.1.pedal,
            speed_ok: speed_ok.map(|ok| ok && speeds_ok),
            current_ok: current_ok.map(|ok| ok && currents_ok),
            chassis_ok,
        };
        self.last = self.ctrl.step(&inputs, now.dt_s());
        for w in Wheel::ALL.into_iter().filter(|w| coil_off[*w]) {
            // A failed coil is switched off: a shorted one must not be
            // driven, an open one cannot brake. The other wheels keep ABS.
            self.last.duty[w] = 0.0;
            self.last.abs_active[w] = false;
        }
        self.sent_duty = Wheels::splat(0.0);
        if self.state == NodeState::Running {
            let duty = DutyMsg { duty: self.last.duty, abs_active: self.last.abs_active };
            out.push(codec::encode_duty(&duty, &mut self.tx_duty));
            self.sent_duty = self.last.duty;
        }
        if now.is_due(self.status_cycle) {
            out.push(codec::encode_status(&self.status()));
            out.push(codec::encode_torque_cmd(&codec::TorqueCmdMsg { torque_nm: self.last.torque_cmd_nm }));
            self.e2e_rejects_since_status = 0;
            self.checks.implausible_since_status = false;
            self.checks.too_fast_since_status = false;
            self.checks.anomalies_since_status = 0;
        }
        self.stats.sent += out.len() as u64;
    }

    /// The per-channel monitors of this tick (docs/scenarios.md, "What the
    /// controller detects"): frames missing, stuck speeds, coil currents against the
    /// duty. Returns per wheel whether its speed and its current may be
    /// used, and whether its coil has failed.
    fn monitor(&mut self, now: Tick) -> (Wheels<bool>, Wheels<bool>, Wheels<bool>) {
        let t = now.time();
        let this_tick = [self.speeds.0.last, self.currents.0.last, self.chassis.0.last].map(|l| l == Some(t));
        if self.state == NodeState::Running && this_tick.iter().any(|x| !x) {
            self.detections.note(Detection::FrameMissing, t);
        }
        let r = self.ctrl.params().vehicle.wheel_radius_m;
        if !this_tick[0] {
            self.stuck.reset();
        } else if self.stuck.step(&self.speeds.1.speed_radps, self.chassis.1.long_accel_mps2, r, now.dt_s()).is_some() {
            self.detections.note(Detection::SpeedStuck, t);
        }
        let burst = std::mem::take(&mut self.currents_burst);
        let input = match (this_tick[1], self.currents.0.fresh(now, self.timeout)) {
            (true, _) if burst => Input::Burst,
            (true, _) => Input::New,
            (false, true) => Input::Missing,
            (false, false) => Input::Stale,
        };
        if let Some((_, d)) = self.coils.step(&self.sent_duty, &self.currents.1.current_a, input) {
            self.detections.note(d, t);
        }
        let mut ok = (Wheels::splat(true), Wheels::splat(true), Wheels::splat(false));
        for (i, w) in Wheel::ALL.into_iter().enumerate() {
            ok.0[w] = !(self.checks.speed_channels.failed[i] || self.stuck.failed[i]);
            let coil = self.coils.failed[i];
            ok.2[w] = matches!(coil, Some(Detection::EcbOpen | Detection::EcbShort));
            ok.1[w] = !(self.checks.current_channels.failed[i] || coil.is_some());
        }
        ok
    }

    fn status(&self) -> StatusMsg {
        StatusMsg {
            abs_mode: self.last.abs_active,
            state: self.state,
            faults: self.faults,
            est_speed_mps: self.last.est_speed_mps,
            slip: self.last.slip,
        }
    }

    /// Final safe command on shutdown: every ECB off (zero duty; the plant
    /// side's own duty timeout then applies its safe state) and a status
    /// frame saying `SafeStop`.
    pub fn shutdown(&mut self, out: &mut Outbox) {
        out.clear();
        self.state = NodeState::SafeStop;
        // Nothing is regulated any more: the status says so.
        self.last.abs_active = Wheels::splat(false);
        let duty = DutyMsg { duty: Wheels::splat(0.0), abs_active: Wheels::splat(false) };
        out.push(codec::encode_duty(&duty, &mut self.tx_duty));
        out.push(codec::encode_status(&self.status()));
        self.stats.sent += out.len() as u64;
    }
}

/// How long after its status frame the controller's torque frame may come.
const PAIRING_TICK: Duration = Duration::from_millis(1);

/// What the plant node saw of the controller, for recording.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Telemetry {
    /// Duty applied this tick.
    pub duty: Wheels<f64>,
    /// ABS mode flags of the last accepted duty frame while duty frames
    /// are fresh; all off once the duty timeout has fired (the ECB drivers'
    /// safe state, not the controller, is then what brakes the wheels).
    pub abs_active: Wheels<bool>,
    /// Torque commands of the last `ControllerTorque` frame, zero once it is
    /// older than [`PlantNode::LOGGING_TIMEOUT_CYCLES`] cycles.
    pub torque_cmd_nm: Wheels<f64>,
    /// Last `ControllerStatus` frame; its ABS mode bits cleared once it is
    /// older than [`PlantNode::LOGGING_TIMEOUT_CYCLES`] cycles.
    pub status: StatusMsg,
    /// Whether the duty timeout's safe state is applied.
    pub duty_timed_out: bool,
}

/// The plant-emulator node.
#[derive(Debug)]
pub struct PlantNode {
    plant: Plant,
    scenario: Scenario,
    settings: PlantSettings,
    rx: RxSet,
    instrumentation_cycle: Duration,
    status_cycle: Duration,
    tx_speeds: E2eSender,
    tx_currents: E2eSender,
    tx_chassis: E2eSender,
    last_duty: Option<Duration>,
    good_duty: Wheels<f64>,
    /// ABS flags of the last accepted duty frame (whether fresh or not),
    /// and of the one before.
    duty_abs: Wheels<bool>,
    prev_duty_abs: Wheels<bool>,
    /// A status frame was accepted and its torque frame has not come yet.
    torque_due: bool,
    /// Rates of the duty, status and torque frames.
    rate: [RateGuard; 3],
    /// Tick times of the last accepted `ControllerStatus` and
    /// `ControllerTorque` frames.
    last_status: Option<Duration>,
    last_torque: Option<Duration>,
    /// The logging frames as received (the telemetry holds what is fresh).
    rx_status: StatusMsg,
    rx_torque: Wheels<f64>,
    /// What the controller said, as received.
    pub telemetry: Telemetry,
    /// Frame counts.
    pub stats: RxStats,
    /// Times the duty timeout fired (entries into the safe state).
    pub duty_timeouts: u64,
    /// While set, the plant publishes its sensors but its clock and physics
    /// stand still (a plant process waiting for its controller to arm).
    pub hold: bool,
    elapsed_ticks: u64,
    pedal: f64,
    dyno: Option<crate::scenario::DynoSweep>,
    /// The scenario's `[[fault]]` entries, applied on the model and on
    /// the frames this node sends.
    pub faults: FaultInjector,
    tx: TxFrames,
}

impl PlantNode {
    /// A plant node running `scenario` with `seed` for the sensor noise.
    pub fn new(cfg: &Config, scenario: &Scenario, seed: u64) -> Self {
        let plant = Plant::new(
            &cfg.vehicle,
            &cfg.ecb,
            &cfg.sensors,
            &cfg.plant,
            scenario.road.clone(),
            scenario.initial_speed_mps,
            seed,
        );
        Self {
            plant,
            scenario: scenario.clone(),
            settings: cfg.plant.clone(),
            rx: RxSet::of_node(crate::can::PLANT, cfg.controller.faults.max_counter_gap),
            instrumentation_cycle: cycle_of(m::WheelTorques::MESSAGE_ID),
            status_cycle: cycle_of(m::ControllerStatus::MESSAGE_ID),
            tx_speeds: E2eSender::default(),
            tx_currents: E2eSender::default(),
            tx_chassis: E2eSender::default(),
            last_duty: None,
            good_duty: Wheels::splat(0.0),
            duty_abs: Wheels::splat(false),
            prev_duty_abs: Wheels::splat(false),
            torque_due: false,
            rate: [RateGuard::default(); 3],
            last_status: None,
            last_torque: None,
            rx_status: StatusMsg::default(),
            rx_torque: Wheels::splat(0.0),
            telemetry: Telemetry::default(),
            stats: RxStats::default(),
            duty_timeouts: 0,
            hold: false,
            elapsed_ticks: 0,
            pedal: 0.0,
            dyno: crate::scenario::DynoSweep::of(scenario),
            faults: FaultInjector::new(
                &scenario.faults,
                seed,
                cfg.ecb.full_current_a(),
                cfg.ecb.coil_inductance_h / cfg.ecb.coil_resistance_ohm.max(1e-9),
            ),
            tx: TxFrames::default(),
        }
    }

    /// Whether the controller has said (in `ControllerStatus`) that it is
    /// armed or running.
    pub fn controller_ready(&self) -> bool {
        matches!(self.rx_status.state, NodeState::Armed | NodeState::Running)
    }

    /// The plant's true state.
    pub fn truth(&self) -> &Truth {
        self.plant.truth()
    }

    /// The plant.
    pub fn plant(&self) -> &Plant {
        &self.plant
    }

    /// Pedal applied in the last tick.
    pub fn pedal(&self) -> f64 {
        self.pedal
    }

    /// Feeds one received frame in tick `now`.
    pub fn on_frame(&mut self, rx: &Received, now: Tick) {
        let id = crate::can::frame::raw_id(embedded_can::Frame::id(&rx.frame));
        let t_s = now.time().as_secs_f64();
        if id == crate::can::frame::raw_id(m::PwmDuty::MESSAGE_ID) {
            if !self.rate[0].admit(t_s, cycle_of(m::PwmDuty::MESSAGE_ID).as_secs_f64()) {
                self.stats.too_fast += 1;
            }
            if let Some(d) = self.check_duty(rx) {
                self.prev_duty_abs = self.duty_abs;
                self.good_duty = d.duty;
                self.duty_abs = d.abs_active;
                self.last_duty = Some(now.time());
            }
            return;
        }
        let logging_cycle_s = self.status_cycle.as_secs_f64();
        match self.rx.check_and_decode(&rx.frame, &mut self.stats) {
            Some(Decoded::Status(s)) => {
                let in_rate = self.rate[1].admit(t_s, logging_cycle_s);
                if in_rate && self.status_fits_duty(&s, now) {
                    self.rx_status = s;
                    self.last_status = Some(now.time());
                    self.torque_due = true;
                } else {
                    self.stats.unexpected_sender += 1;
                }
            }
            Some(Decoded::TorqueCmd(t)) => {
                let in_rate = self.rate[2].admit(t_s, logging_cycle_s);
                // The controller sends its torque frame right after its
                // status frame, once per status frame.
                let paired = self.torque_due && self.last_status.is_some_and(|st| now.since(st) <= 2 * PAIRING_TICK);
                if in_rate && paired {
                    self.rx_torque = t.torque_nm;
                    self.last_torque = Some(now.time());
                    self.torque_due = false;
                } else {
                    self.stats.unexpected_sender += 1;
                }
            }
            _ => {}
        }
    }

    /// E2E and range check of a duty frame: a duty above 100 % cannot have
    /// been commanded (the 10-bit signal holds up to 102.3 %); such a frame
    /// is dropped and its counter check undone.
    fn check_duty(&mut self, rx: &Received) -> Option<DutyMsg> {
        let e2e = self.rx.receiver(m::PwmDuty::MESSAGE_ID)?;
        self.stats.received += 1;
        let before = e2e.seq();
        let outcome = e2e.check(embedded_can::Frame::data(&rx.frame));
        if matches!(outcome, E2eCheck::WrongCrc { .. } | E2eCheck::InvalidCounter(_)) {
            self.stats.rejected_e2e += 1;
            return None;
        }
        let Ok(Decoded::Duty(d)) = codec::decode(&rx.frame) else {
            self.stats.decode_errors += 1;
            return None;
        };
        if d.duty.iter().any(|x| !(0.0..=1.0 + 1e-6).contains(x)) {
            e2e.undo(before, outcome);
            self.stats.implausible += 1;
            return None;
        }
        if !outcome.accepted() {
            self.stats.counter_anomalies += 1;
            self.stats.rejected_e2e += 1;
            return None;
        }
        Some(d)
    }

    /// Whether a `ControllerStatus` frame agrees with the duty frames the
    /// controller is sending: while they are fresh, it says Running (or
    /// SafeStop), with the ABS mode of the newest or the one before.
    /// Another node's status frame would not.
    fn status_fits_duty(&self, s: &StatusMsg, now: Tick) -> bool {
        let duty_fresh = self.last_duty.is_some() && !self.duty_timed_out(now);
        !duty_fresh
            || (matches!(s.state, NodeState::Running | NodeState::SafeStop)
                && (s.abs_mode == self.duty_abs || s.abs_mode == self.prev_duty_abs))
    }

    /// A logging frame (`ControllerStatus`, `ControllerTorque`, 10 ms) is
    /// stale once this many of its cycles have passed without one.
    pub const LOGGING_TIMEOUT_CYCLES: u32 = 3;

    /// What the controller is doing as far as the plant can tell at `now`:
    /// the ABS flags only while duty frames are fresh (`timed_out` false),
    /// the logging frames only while younger than
    /// [`Self::LOGGING_TIMEOUT_CYCLES`] cycles. A stale frame says nothing
    /// about the present, so the record and the scores never count it.
    fn refresh_telemetry(&mut self, now: Tick, timed_out: bool) {
        let fresh = |t: Option<Duration>, cycle: Duration| {
            t.is_some_and(|t| now.since(t) <= cycle * Self::LOGGING_TIMEOUT_CYCLES)
        };
        let duty_fresh = self.last_duty.is_some() && !timed_out;
        self.telemetry.abs_active = if duty_fresh { self.duty_abs } else { Wheels::splat(false) };
        self.telemetry.status = self.rx_status;
        if !fresh(self.last_status, self.status_cycle) {
            self.telemetry.status.abs_mode = Wheels::splat(false);
        }
        self.telemetry.torque_cmd_nm =
            if fresh(self.last_torque, self.status_cycle) { self.rx_torque } else { Wheels::splat(0.0) };
    }

    /// Whether duty frames are overdue at tick `now`. Before the first
    /// duty frame the ECBs are simply off (the controller has not armed).
    fn duty_timed_out(&self, now: Tick) -> bool {
        let timeout = Duration::from_millis(u64::from(self.settings.duty_timeout_ms));
        self.last_duty.is_some_and(|t| now.since(t) > timeout)
    }

    /// One tick: applies the duty, steps the plant by one period, fills
    /// `out` with the sensor frames (every tick) and the instrumentation (at
    /// its DBC cycle time).
    pub fn tick(&mut self, now: Tick, out: &mut Outbox) {
        out.clear();
        let dt_s = now.dt_s();
        let timed_out = self.duty_timed_out(now);
        if timed_out && !self.telemetry.duty_timed_out {
            self.duty_timeouts += 1;
            if let Some(rx) = self.rx.receiver(m::PwmDuty::MESSAGE_ID) {
                rx.resync();
            }
        }
        self.telemetry.duty_timed_out = timed_out;
        self.refresh_telemetry(now, timed_out);
        // Scenario time counts only the ticks the plant has run.
        let t_s = self.elapsed_ticks as f64 * dt_s;
        let dt_s = if self.hold { 0.0 } else { dt_s };
        if !self.hold {
            self.elapsed_ticks += 1;
        }
        self.pedal = if self.hold { 0.0 } else { self.scenario.pedal.at(t_s) };
        let duty = if timed_out {
            match self.settings.duty_timeout_action {
                DutyTimeoutAction::Off => Wheels::splat(0.0),
                DutyTimeoutAction::Hold => self.good_duty,
                DutyTimeoutAction::PedalBackup => {
                    Wheels::splat((self.pedal * self.settings.backup_duty_per_pedal).clamp(0.0, 1.0))
                }
            }
        } else {
            self.good_duty
        };
        self.telemetry.duty = duty;
        if !self.faults.is_empty() {
            self.plant.set_coil_faults(self.faults.coils(t_s));
        }
        let mut readings = match &self.dyno {
            // On the dyno the plant drives the coils itself.
            Some(sweep) => {
                let last = sweep.speeds_radps.last().copied().unwrap_or(0.0);
                let (omega, d) = sweep.at(t_s).map_or((last, 0.0), |x| x);
                self.plant.step_dyno(omega, d, dt_s, sweep.at(t_s).is_none())
            }
            None => self.plant.step(&PlantInputs { duty, pedal: self.pedal }, dt_s),
        };
        if !self.faults.is_empty() {
            self.faults.sensors(t_s, &duty, &self.plant.truth().omega_radps, &mut readings);
        }
        out.push(codec::encode_wheel_speeds(
            &WheelSpeedsMsg { speed_radps: readings.wheel_speed_radps },
            &mut self.tx_speeds,
        ));
        out.push(codec::encode_ecb_currents(&EcbCurrentsMsg { current_a: readings.current_a }, &mut self.tx_currents));
        out.push(codec::encode_chassis(
            &ChassisMsg { long_accel_mps2: readings.long_accel_mps2, pedal: readings.pedal },
            &mut self.tx_chassis,
        ));
        if now.is_due(self.instrumentation_cycle) {
            let t = self.plant.truth();
            out.push(codec::encode_wheel_torques(&codec::WheelTorquesMsg { torque_nm: t.brake_torque_nm }));
            out.push(codec::encode_truth(&codec::TruthMsg {
                speed_mps: t.speed_mps,
                distance_m: t.distance_m,
                time_s: t.time_s,
            }));
        }
        if !self.faults.is_empty() {
            self.inject(now, t_s, out);
        }
        self.stats.sent += out.len() as u64;
    }

    /// The bus faults on this tick's frames (fixed buffers: no allocation).
    fn inject(&mut self, now: Tick, t_s: f64, out: &mut Outbox) {
        self.faults.transmit(now.index, t_s, out.iter().copied(), &mut self.tx);
        out.clear();
        for f in self.tx.iter() {
            out.push(*f);
        }
    }
}

/// One tick of both nodes on a shared bus: the plant reads what arrived and
/// publishes its sensors, then the controller reads them and publishes its
/// commands (applied by the plant next tick). What the in-process
/// simulation and the in-process real-time bench run every period.
pub fn exchange<B: CanBus>(
    plant: &mut PlantNode,
    ctrl: &mut ControllerNode,
    plant_port: &mut B,
    ctrl_port: &mut B,
    now: Tick,
    out: &mut Outbox,
) {
    // A failed receive ends the drain; a failed send is the bus's to count
    // (the nodes' freshness checks see any lasting loss).
    while let Ok(Some(rx)) = plant_port.try_recv() {
        plant.on_frame(&rx, now);
    }
    plant.tick(now, out);
    for f in out.iter() {
        let _ = plant_port.send(f);
    }
    while let Ok(Some(rx)) = ctrl_port.try_recv() {
        ctrl.on_frame(&rx, now);
    }
    ctrl.tick(now, out);
    for f in out.iter() {
        let _ = ctrl_port.send(f);
    }
}
