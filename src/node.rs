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
    self, ChassisMsg, Codec, Decoded, DutyMsg, EcbCurrentsMsg, Faults, NodeState, StatusMsg, WheelSpeedsMsg,
};
use crate::can::rig::{Group, Rig};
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

    /// Adds a frame the profile maps (an unmapped one is not sent).
    fn push_some(&mut self, f: Option<CanFrame>) {
        if let Some(f) = f {
            self.push(f);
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

/// An identifier as the profile's tables hold it: raw value and whether it
/// is a 29-bit one.
type IdKey = (u32, bool);

fn key_of(id: embedded_can::Id) -> IdKey {
    (crate::can::frame::raw_id(id), matches!(id, embedded_can::Id::Extended(_)))
}

fn frame_key(f: &CanFrame) -> IdKey {
    key_of(embedded_can::Frame::id(f))
}

/// What a node consumes, from its profile: each message it receives, with
/// an E2E receiver for the protected ones (the profile's CRC and counter
/// layout).
#[derive(Debug, Clone)]
struct RxSet {
    entries: Vec<(IdKey, Option<E2eReceiver>)>,
}

impl RxSet {
    /// The receive set of the messages carrying `groups` in `rig` (those it
    /// maps), accepting counter gaps up to `gap`.
    fn of_groups(rig: &Rig, groups: &[Group], gap: u8) -> Self {
        let entries = groups
            .iter()
            .filter_map(|g| {
                let (id, msg) = (rig.id_of(*g)?, rig.msg_of(*g)?);
                let rx = rig.e2e_layout(msg).map(|(data_id, l)| E2eReceiver::with_layout(data_id, gap, l));
                Some((key_of(id), rx))
            })
            .collect();
        Self { entries }
    }

    fn receiver(&mut self, id: IdKey) -> Option<&mut E2eReceiver> {
        self.entries.iter_mut().find(|(k, _)| *k == id).and_then(|(_, rx)| rx.as_mut())
    }

    fn e2e_stats(&self, id: IdKey) -> E2eStats {
        self.entries
            .iter()
            .find(|(k, _)| *k == id)
            .and_then(|(_, rx)| rx.as_ref())
            .map_or_else(E2eStats::default, |r| r.stats)
    }

    /// Decodes and, for protected identifiers, E2E-checks a frame.
    fn check_and_decode(&mut self, codec: Codec<'_>, frame: &CanFrame, stats: &mut RxStats) -> Option<Decoded> {
        stats.received += 1;
        if let Some(rx) = self.receiver(frame_key(frame)) {
            if !rx.check(embedded_can::Frame::data(frame)).accepted() {
                stats.rejected_e2e += 1;
                return None;
            }
        }
        match codec.decode(frame) {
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

/// Cycle time of a group in `rig`, `fallback` when it does not map it.
fn cycle_of(rig: &Rig, g: Group, fallback: Duration) -> Duration {
    rig.cycle_of(g).unwrap_or(fallback)
}

/// A timeout configured for the built-in 1 ms cycle, for a message of
/// `cycle`: as many of its own cycles (a 10 ms message with the default 5 ms
/// sensor timeout times out after 50 ms, never between two of its frames).
fn timeout_for(configured: Duration, cycle: Duration) -> Duration {
    let cycles = u32::try_from(cycle.as_millis().max(1)).unwrap_or(u32::MAX);
    configured.saturating_mul(cycles)
}

/// The controller's coil monitor (current frames every `currents_cycles`
/// ticks) and input checks, from its actuator calibration.
fn monitors(cfg: &Config, currents_cycles: usize, input_cycles: [Duration; 3]) -> (CoilMonitor, InputChecks) {
    let a = &cfg.controller.actuator;
    // The supply through the coil: the largest current a coil can carry.
    let full_a = a.supply_voltage_v / a.coil_resistance_ohm.max(1e-6);
    // kp = L w and ki = R w (actuator calibration): L / R = kp / ki.
    let tau_s = a.kp_v_per_a / a.ki_v_per_as.max(1e-9);
    // The round trip the bus adds: the configured one for a rig, or the
    // in-process bus's own delays, whichever is longer (whole cycles, up).
    let bus_ms = cfg.bus.round_trip().as_micros().div_ceil(1000);
    let round_trip_ms = u128::from(cfg.controller.faults.round_trip_ms).max(bus_ms);
    let round_trip_cycles = usize::try_from(round_trip_ms).unwrap_or(usize::MAX);
    let coils = CoilMonitor::new(full_a, tau_s, 1e-3, currents_cycles, round_trip_cycles);
    let cycle_ms = input_cycles.map(|c| u8::try_from(c.as_millis().max(1)).unwrap_or(u8::MAX));
    (coils, InputChecks { current_max_a: full_a, cycle_ms, ..InputChecks::default() })
}

/// The groups the controller reads, in the order of its per-input counters.
const CONTROLLER_INPUTS: [Group; 3] = [Group::WheelSpeeds, Group::EcbCurrents, Group::Chassis];

/// Every input silent this long: the stop is over (the plant or the rig's
/// sensors are gone). The controller goes back to `Idle` and starts afresh
/// on the next fresh frames, as at power-up: its speed estimate, slip laws,
/// monitors and latched channel faults belong to the stop that ended. A
/// real ECU re-arms on its ignition cycle; a bench node on the next stop.
pub const REARM_AFTER: Duration = Duration::from_secs(1);

/// Most periods of a stall of a node's thread that the node runs late in
/// one tick (the plant's physics, the controller's step): 0.25 s at 1 kHz,
/// well under a millisecond of work. A longer stall slows the node's time
/// against the wall by the rest; the runner counts every skipped period as
/// a missed deadline either way.
pub const MAX_CATCH_UP_PERIODS: u64 = 250;

/// The groups the plant reads.
const PLANT_INPUTS: [Group; 3] = [Group::Duty, Group::Status, Group::TorqueCmd];

/// Flag of a 29-bit identifier in [`receive_ids`] (the kernel's `CAN_EFF_FLAG`).
pub const EXTENDED_FLAG: u32 = 0x8000_0000;

/// The identifiers DBC node `node` ([`crate::can::CONTROLLER`] or
/// [`crate::can::PLANT`]) receives under `rig`, for its socket's receive
/// filter; a 29-bit one carries [`EXTENDED_FLAG`].
pub fn receive_ids(rig: &Rig, node: &str) -> Vec<u32> {
    let groups: &[Group] = if node == crate::can::PLANT { &PLANT_INPUTS } else { &CONTROLLER_INPUTS };
    groups
        .iter()
        .filter_map(|g| rig.id_of(*g))
        .map(|id| match key_of(id) {
            (raw, true) => raw | EXTENDED_FLAG,
            (raw, false) => raw,
        })
        .collect()
}

/// The brake-controller node.
#[derive(Debug)]
pub struct ControllerNode {
    ctrl: Controller,
    state: NodeState,
    codec: Codec<'static>,
    /// Per input (speeds, currents, chassis): identifier, cycle time and
    /// timeout.
    inputs: [IdKey; 3],
    input_cycles: [Duration; 3],
    timeouts: [Duration; 3],
    duty_cycle: Duration,
    rx: RxSet,
    speeds: (Freshness, WheelSpeedsMsg),
    /// The wheel-speed frame the controller last stepped on.
    speeds_stepped: Option<Duration>,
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
    /// Per input: the receive timestamp (bus clock) of its last accepted
    /// frame, which bounds how many lost frames a counter may claim.
    accepted_stamp: [Option<Duration>; 3],
    was_fresh: [bool; 3],
    /// Per input (speeds, currents, chassis): frames dropped as implausible.
    pub implausible: [u64; 3],
    /// Per input: frames held for the next one to confirm
    /// (`plausibility::Verdict::Held`; a genuine one is used with it).
    pub held: [u64; 3],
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
    /// Duty of the last duty frame sent (a duty slower than the loop).
    last_sent_duty: Wheels<f64>,
    /// The tick after the last one run.
    next_index: u64,
    /// Periods the controller stepped late, after a stall of its thread
    /// (see [`ControllerNode::tick`]).
    pub caught_up: u64,
    /// The monitors and checks as built, for a re-arm.
    coils_init: CoilMonitor,
    checks_init: InputChecks,
    /// Times the node went back to `Idle` after [`REARM_AFTER`] of silence.
    pub rearms: u64,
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
    /// Each input's cycle on the rig in ms (what two frames that acquire a
    /// reference are apart).
    cycle_ms: [u8; 3],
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
                let speeds = &s.speed_radps.0;
                let limits = pl::Limits { cycle_ms: self.cycle_ms[0].max(1), ..pl::WHEEL_LIMITS };
                let (v, newly) = self.speed_channels.check(&mut self.speeds, speeds, cycles, &limits, in_sequence);
                self.newly_failed = newly.then(|| (failed_index(&self.speed_channels), Detection::SpeedSensor));
                v
            }
            Decoded::EcbCurrents(c) => {
                let max = self.current_max_a + pl::CURRENT_MARGIN_A;
                let limits = pl::Limits {
                    cycle_ms: self.cycle_ms[1].max(1),
                    ..pl::Limits::linear([pl::CURRENT_STEP_A; 4], [(0.0, max); 4])
                };
                let currents = &c.current_a.0;
                let (v, newly) =
                    self.current_channels.check(&mut self.currents, currents, cycles, &limits, in_sequence);
                // Classified by the coil monitor (node tick).
                self.newly_failed = newly.then(|| (failed_index(&self.current_channels), Detection::CurrentSensor));
                v
            }
            Decoded::Chassis(c) => {
                let limits = pl::Limits { cycle_ms: self.cycle_ms[2].max(1), ..pl::CHASSIS_LIMITS };
                self.chassis.check(&[c.long_accel_mps2, c.pedal], cycles, &limits)
            }
            _ => Verdict::Plausible,
        }
    }
}

/// The newest failed channel (the last one of the mask: channels fail one
/// per frame).
fn failed_index(c: &Channels<4>) -> usize {
    c.failed.iter().rposition(|f| *f).unwrap_or(0)
}

impl ControllerNode {
    /// A controller node from a configuration.
    pub fn new(cfg: &Config) -> Self {
        let f = &cfg.controller.faults;
        let rig = cfg.rig.0;
        let timeout = Duration::from_millis(u64::from(f.sensor_timeout_ms));
        let input_cycles = CONTROLLER_INPUTS.map(|g| cycle_of(rig, g, crate::time::PERIOD_1KHZ));
        // The inputs are required signals: `Rig::compile` refuses a profile
        // without them, so the fallback identifier is never used.
        let inputs = CONTROLLER_INPUTS.map(|g| rig.id_of(g).map_or((u32::MAX, true), key_of));
        let currents_cycles = input_cycles[1].as_millis().clamp(1, 64) as usize;
        let (coils, checks) = monitors(cfg, currents_cycles, input_cycles);
        let mut ctrl = Controller::new(&cfg.controller);
        ctrl.set_wheel_speed_cycle(input_cycles[0]);
        Self {
            ctrl,
            state: NodeState::Idle,
            codec: Codec { rig },
            inputs,
            input_cycles,
            timeouts: input_cycles.map(|c| timeout_for(timeout, c)),
            duty_cycle: cycle_of(rig, Group::Duty, crate::time::PERIOD_1KHZ),
            rx: RxSet::of_groups(rig, &CONTROLLER_INPUTS, f.max_counter_gap),
            speeds: Default::default(),
            currents: Default::default(),
            chassis: Default::default(),
            tx_duty: E2eSender::default(),
            status_cycle: cycle_of(rig, Group::Status, Duration::from_millis(10)),
            e2e_rejects_since_status: 0,
            stats: RxStats::default(),
            last: ControllerOutputs::default(),
            faults: Faults::default(),
            degraded_ticks: 0,
            newest_sensor_timestamp: None,
            sensor_timeouts: [0; 3],
            accepted_stamp: [None; 3],
            was_fresh: [false; 3],
            implausible: [0; 3],
            held: [0; 3],
            too_fast: [0; 3],
            counter_anomalies: [0; 3],
            detections: Detections::default(),
            stuck: StuckSpeed::default(),
            sent_duty: Wheels::splat(0.0),
            currents_burst: false,
            last_sent_duty: Wheels::splat(0.0),
            next_index: 0,
            caught_up: 0,
            speeds_stepped: None,
            coils_init: coils,
            checks_init: checks.clone(),
            rearms: 0,
            coils,
            checks,
        }
    }

    /// Back to `Idle` after [`REARM_AFTER`] of silence on every input: the
    /// controller, monitors and checks as built (in place: nothing
    /// allocates); the counts and detections of the run are kept.
    fn rearm(&mut self) {
        self.state = NodeState::Idle;
        self.ctrl.reset();
        self.coils = self.coils_init;
        self.checks.clone_from(&self.checks_init);
        self.stuck = StuckSpeed::default();
        self.last = ControllerOutputs::default();
        self.faults = Faults::default();
        self.sent_duty = Wheels::splat(0.0);
        self.last_sent_duty = Wheels::splat(0.0);
        self.rearms += 1;
    }

    /// The node state.
    pub fn state(&self) -> NodeState {
        self.state
    }

    /// Whether every input was within its timeout at the last tick.
    pub fn inputs_fresh(&self) -> bool {
        self.was_fresh.iter().all(|f| *f)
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
        self.inputs.map(|id| self.rx.e2e_stats(id))
    }

    /// Feeds one received frame in tick `now`. An input frame is checked,
    /// in order: its rate (a second sender is flagged), its CRC, its values
    /// against the physics since the last accepted one (an implausible frame
    /// is dropped and its counter check undone), then its counter.
    pub fn on_frame(&mut self, rx: &Received, now: Tick) {
        let id = frame_key(&rx.frame);
        let decoded = match self.inputs.iter().position(|i| *i == id) {
            Some(input) => self.check_input(input, rx, now),
            None => {
                let rejected_before = self.stats.rejected_e2e;
                let d = self.rx.check_and_decode(self.codec, &rx.frame, &mut self.stats);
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
        if let Some(input) = self.inputs.iter().position(|i| *i == id) {
            self.accepted_stamp[input] = Some(rx.timestamp);
        }
        self.newest_sensor_timestamp = Some(rx.timestamp);
    }

    /// Milliseconds since an input's last accepted frame, for its
    /// plausibility limits (which are per 1 ms: a slower message may move as
    /// far in one of its cycles as ours in as many milliseconds): the frames
    /// its counter says passed, or without a counter the time since the
    /// last one, times its cycle.
    ///
    /// A counter is not authenticated: one random frame in 256 of a flood
    /// has a valid CRC, and its counter may claim up to 14 lost frames,
    /// which would widen the window 15 times (300 rad/s for a wheel speed:
    /// any value). So the claim counts only as far as the time since the
    /// last accepted frame allows, by its receive timestamp or by the tick
    /// (whichever is later: a backlog read in one tick has the first, a bus
    /// without timestamps the second), plus one cycle of jitter.
    fn plausibility_cycles(&self, input: usize, outcome: E2eCheck, counted: bool, now: Tick, stamp: Duration) -> u8 {
        let cycle = self.input_cycles[input];
        let cycles_in = |d: Duration| u8::try_from(d.as_micros().div_ceil(cycle.as_micros().max(1))).unwrap_or(u8::MAX);
        let last = [self.speeds.0, self.currents.0, self.chassis.0][input].last;
        let frames = match outcome {
            E2eCheck::OkSomeLost { lost } => {
                let claimed = lost.saturating_add(1);
                let by_stamp = self.accepted_stamp[input].map(|t| stamp.saturating_sub(t));
                let by_tick = last.map(|t| now.since(t));
                match by_stamp.max(by_tick) {
                    Some(elapsed) => claimed.min(cycles_in(elapsed).saturating_add(1)),
                    None => claimed,
                }
            }
            _ if !counted => {
                let since = last.map_or(cycle, |t| now.since(t).max(cycle));
                u8::try_from(since.as_millis() / cycle.as_millis().max(1)).unwrap_or(u8::MAX)
            }
            _ => 1,
        };
        frames.max(1).saturating_mul(self.checks.cycle_ms[input].max(1))
    }

    /// Notes a channel the last verdict failed (a current that jumps on one
    /// coil is classified: open, shorted or a sensor).
    fn note_failed_channel(&mut self, decoded: &Decoded, now: Tick) {
        if let Some((w, d)) = self.checks.newly_failed.take() {
            let d = match (d, decoded) {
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
    }

    /// The checks of one input frame (`input` indexes [`CONTROLLER_INPUTS`]);
    /// the decoded frame if it may be used.
    fn check_input(&mut self, input: usize, rx: &Received, now: Tick) -> Option<Decoded> {
        self.stats.received += 1;
        let cycle = self.input_cycles[input];
        if !self.checks.rate[input].admit(now.time().as_secs_f64(), cycle.as_secs_f64()) {
            self.detections.note(Detection::TooFast, now.time());
            self.too_fast[input] += 1;
            self.stats.too_fast += 1;
            self.checks.too_fast_since_status = true;
        }
        let id = frame_key(&rx.frame);
        let data = embedded_can::Frame::data(&rx.frame);
        // An input the profile leaves unprotected has no counter: every
        // frame is in sequence, its cycles counted from the time since the
        // last accepted one.
        let (before, outcome) = match self.rx.receiver(id) {
            Some(e2e) => (Some(e2e.seq()), e2e.check(data)),
            None => (None, E2eCheck::Ok),
        };
        let e2e_reject = |node: &mut Self, d: Detection| {
            node.detections.note(d, now.time());
            node.stats.rejected_e2e += 1;
            node.e2e_rejects_since_status += 1;
        };
        if matches!(outcome, E2eCheck::WrongCrc { .. } | E2eCheck::InvalidCounter(_)) {
            e2e_reject(self, Detection::E2e);
            return None;
        }
        let decoded = match self.codec.decode(&rx.frame) {
            Ok(d) => d,
            Err(_) => {
                self.stats.decode_errors += 1;
                return None;
            }
        };
        let cycles = self.plausibility_cycles(input, outcome, before.is_some(), now, rx.timestamp);
        let verdict = self.checks.verdict(&decoded, cycles, outcome.accepted());
        self.note_failed_channel(&decoded, now);
        // A dropped frame's counter check is undone: a forged frame must not
        // move the counter, or the genuine sender's next one would fail.
        let undo = |node: &mut Self| {
            if let (Some(e2e), Some(before)) = (node.rx.receiver(id), before) {
                e2e.undo(before, outcome);
            }
        };
        match verdict {
            Verdict::Implausible => {
                undo(self);
                self.detections.note(Detection::Implausible, now.time());
                self.implausible[input] += 1;
                self.stats.implausible += 1;
                self.checks.implausible_since_status = true;
                return None;
            }
            // A change faster than a wheel turns: it waits for the next
            // frame to confirm it, counted apart (`held`), with no flag.
            Verdict::Held if outcome.accepted() => {
                undo(self);
                self.held[input] += 1;
                return None;
            }
            Verdict::Acquiring | Verdict::Plausible | Verdict::Held if !outcome.accepted() => {
                // A valid CRC and plausible values on a repeated or
                // out-of-sequence counter: a stuck sender, lost frames, or
                // two senders' counters interleaving.
                self.counter_anomalies[input] += 1;
                self.stats.counter_anomalies += 1;
                self.checks.anomalies_since_status += 1;
                e2e_reject(self, Detection::CounterAnomaly);
                return None;
            }
            Verdict::Acquiring | Verdict::Held => return None,
            Verdict::Plausible => {}
        }
        Some(decoded)
    }

    /// Whether every input sent once per tick period (1 ms) has given an
    /// accepted frame in tick `now`: the inputs this period's step waits
    /// for. False when no input is that fast (then nothing is waited for).
    /// A frame rejected by its checks does not count: its tick runs at the
    /// deadline with the last good values, as without a trigger.
    pub fn period_inputs_in(&self, now: Tick) -> bool {
        let t = Some(now.time());
        let last = [self.speeds.0.last, self.currents.0.last, self.chassis.0.last];
        let mut waited = false;
        for (cycle, last) in self.input_cycles.iter().zip(last) {
            if *cycle <= now.period {
                waited = true;
                if last != t {
                    return false;
                }
            }
        }
        waited
    }

    /// Whether each input (speeds, currents, chassis) is within its timeout.
    fn fresh(&self, now: Tick) -> [bool; 3] {
        let to = self.timeouts;
        [self.speeds.0.fresh(now, to[0]), self.currents.0.fresh(now, to[1]), self.chassis.0.fresh(now, to[2])]
    }

    /// Input freshness: counts each input going stale (and resynchronises
    /// its E2E receiver: the sender may have restarted with any counter).
    fn freshness(&mut self, now: Tick) -> [bool; 3] {
        let ok = self.fresh(now);
        for (i, id) in self.inputs.into_iter().enumerate() {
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
    ///
    /// A tick after a stall of the node's thread (its index more than one
    /// past the last: periods the schedule skipped) first steps the
    /// controller through the skipped periods on the inputs it has, at
    /// most [`MAX_CATCH_UP_PERIODS`]: its estimator and timers keep the
    /// wall's time, as the plant's physics does, instead of running slow
    /// against the vehicle. Only this tick's outputs are sent.
    pub fn tick(&mut self, now: Tick, out: &mut Outbox) {
        out.clear();
        let first = self.next_index.min(now.index);
        let skipped = (now.index - first).min(MAX_CATCH_UP_PERIODS);
        self.next_index = now.index + 1;
        let fresh = self.fresh(now);
        let newest = [self.speeds.0.last, self.currents.0.last, self.chassis.0.last].into_iter().flatten().max();
        if self.state != NodeState::Idle && newest.is_some_and(|t| now.since(t) >= REARM_AFTER) {
            self.rearm();
        }
        let all_fresh = fresh.iter().all(|f| *f);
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
            speed_held: self.speeds.0.last == self.speeds_stepped,
        };
        self.speeds_stepped = self.speeds.0.last;
        if self.state == NodeState::Running {
            // The catch-up steps run on this period's frames: to them the
            // wheel speeds are held, not taken in their periods.
            let held = ControllerInputs { speed_held: true, ..inputs };
            for _ in 0..skipped {
                let _ = self.ctrl.step(&held, now.dt_s());
            }
            self.caught_up += skipped;
        }
        self.last = self.ctrl.step(&inputs, now.dt_s());
        for w in Wheel::ALL.into_iter().filter(|w| coil_off[*w]) {
            // A failed coil is switched off: a shorted one must not be
            // driven, an open one cannot brake. The other wheels keep ABS.
            self.last.duty[w] = 0.0;
            self.last.abs_active[w] = false;
        }
        self.sent_duty = Wheels::splat(0.0);
        if self.state == NodeState::Running && now.came_due_since(first, self.duty_cycle) {
            let duty = DutyMsg { duty: self.last.duty, abs_active: self.last.abs_active };
            out.push_some(self.codec.duty(&duty, &mut self.tx_duty));
            self.sent_duty = self.last.duty;
        } else if self.state == NodeState::Running {
            // A duty slower than the loop: the last one sent still applies.
            self.sent_duty = self.last_sent_duty;
        }
        self.last_sent_duty = self.sent_duty;
        if now.came_due_since(first, self.status_cycle) {
            out.push_some(self.codec.status(&self.status()));
            out.push_some(self.codec.torque_cmd(&codec::TorqueCmdMsg { torque_nm: self.last.torque_cmd_nm }));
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
        let last = [self.speeds.0.last, self.currents.0.last, self.chassis.0.last];
        let this_tick = last.map(|l| l == Some(t));
        // Overdue: no frame for a whole cycle of its own (every tick for a
        // 1 ms message).
        let overdue: [bool; 3] = std::array::from_fn(|i| last[i].is_none_or(|l| now.since(l) >= self.input_cycles[i]));
        if self.state == NodeState::Running && overdue.iter().any(|x| *x) {
            self.detections.note(Detection::FrameMissing, t);
        }
        let r = self.ctrl.params().vehicle.wheel_radius_m;
        let speeds_dt_s = self.input_cycles[0].as_secs_f64();
        if overdue[0] {
            self.stuck.reset();
        } else if this_tick[0]
            && self.stuck.step(&self.speeds.1.speed_radps, self.chassis.1.long_accel_mps2, r, speeds_dt_s).is_some()
        {
            self.detections.note(Detection::SpeedStuck, t);
        }
        let burst = std::mem::take(&mut self.currents_burst);
        let input = match (this_tick[1], self.currents.0.fresh(now, self.timeouts[1])) {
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
        out.push_some(self.codec.duty(&duty, &mut self.tx_duty));
        out.push_some(self.codec.status(&self.status()));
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
    codec: Codec<'static>,
    rx: RxSet,
    duty_id: IdKey,
    duty_cycle: Duration,
    duty_timeout: Duration,
    /// Cycle times of the sensor messages (speeds, currents, chassis) and
    /// of the instrumentation ones (wheel torques, truth).
    sensor_cycles: [Duration; 3],
    instrumentation_cycles: [Duration; 2],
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
    /// The first tick of a catch-up ([`PlantNode::catch_up`]) not yet
    /// published.
    catching_up_from: Option<u64>,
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
        let rig = cfg.rig.0;
        let period = crate::time::PERIOD_1KHZ;
        let duty_cycle = cycle_of(rig, Group::Duty, period);
        let duty_timeout = Duration::from_millis(u64::from(cfg.plant.duty_timeout_ms));
        let ten_ms = Duration::from_millis(10);
        Self {
            plant,
            scenario: scenario.clone(),
            settings: cfg.plant.clone(),
            codec: Codec { rig },
            rx: RxSet::of_groups(rig, &PLANT_INPUTS, cfg.controller.faults.max_counter_gap),
            // Duty is a required signal: `Rig::compile` refuses a profile
            // without it, so the fallback identifier is never used.
            duty_id: rig.id_of(Group::Duty).map_or((u32::MAX, true), key_of),
            duty_cycle,
            duty_timeout: timeout_for(duty_timeout, duty_cycle),
            sensor_cycles: CONTROLLER_INPUTS.map(|g| cycle_of(rig, g, period)),
            instrumentation_cycles: [Group::WheelTorques, Group::Truth].map(|g| cycle_of(rig, g, ten_ms)),
            status_cycle: cycle_of(rig, Group::Status, ten_ms),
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
            catching_up_from: None,
            pedal: 0.0,
            dyno: crate::scenario::DynoSweep::of(scenario),
            faults: FaultInjector::on(
                rig,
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
        let t_s = now.time().as_secs_f64();
        if frame_key(&rx.frame) == self.duty_id {
            if !self.rate[0].admit(t_s, self.duty_cycle.as_secs_f64()) {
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
        match self.rx.check_and_decode(self.codec, &rx.frame, &mut self.stats) {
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
        self.stats.received += 1;
        let codec = self.codec;
        // A duty message the profile leaves unprotected is always in
        // sequence.
        let (e2e, before, outcome) = match self.rx.receiver(self.duty_id) {
            Some(e2e) => {
                let before = e2e.seq();
                let outcome = e2e.check(embedded_can::Frame::data(&rx.frame));
                (Some(e2e), Some(before), outcome)
            }
            None => (None, None, E2eCheck::Ok),
        };
        if matches!(outcome, E2eCheck::WrongCrc { .. } | E2eCheck::InvalidCounter(_)) {
            self.stats.rejected_e2e += 1;
            return None;
        }
        let Ok(Decoded::Duty(d)) = codec.decode(&rx.frame) else {
            self.stats.decode_errors += 1;
            return None;
        };
        if d.duty.iter().any(|x| !(0.0..=1.0 + 1e-6).contains(x)) {
            if let (Some(e2e), Some(before)) = (e2e, before) {
                e2e.undo(before, outcome);
            }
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
        self.last_duty.is_some_and(|t| now.since(t) > self.duty_timeout)
    }

    /// One tick: applies the duty, steps the plant by one period, fills
    /// `out` with the sensor frames (every tick) and the instrumentation (at
    /// its DBC cycle time). After [`PlantNode::catch_up`] ticks it also
    /// sends what came due in them (once, at its newest value).
    pub fn tick(&mut self, now: Tick, out: &mut Outbox) {
        out.clear();
        let first = self.catching_up_from.take().unwrap_or(now.index);
        let (readings, t_s) = self.advance(now);
        self.publish(now, first, &readings, out);
        if !self.faults.is_empty() {
            self.inject(now, t_s, out);
        }
        self.stats.sent += out.len() as u64;
    }

    /// Tick `now`, which the node's thread did not run in time (a stall
    /// of whole periods), run late: the physics steps its period as in
    /// [`PlantNode::tick`], so that the emulated world keeps the wall's
    /// time (a real ECU's clock does not stop with ours), but nothing is
    /// sent; the next `tick` sends what came due.
    pub fn catch_up(&mut self, now: Tick) {
        self.catching_up_from.get_or_insert(now.index);
        let _ = self.advance(now);
    }

    /// The physics of one tick: the duty timeout, the pedal, the plant's
    /// step and the sensor faults. Returns the sensor readings and the
    /// scenario time the tick started at.
    fn advance(&mut self, now: Tick) -> (crate::plant::SensorReadings, f64) {
        let dt_s = now.dt_s();
        let timed_out = self.duty_timed_out(now);
        if timed_out && !self.telemetry.duty_timed_out {
            self.duty_timeouts += 1;
            if let Some(rx) = self.rx.receiver(self.duty_id) {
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
        (readings, t_s)
    }

    /// The sensor frames due in ticks `first` to `now` (each at its
    /// profile's cycle), and the instrumentation where the profile maps it.
    fn publish(&mut self, now: Tick, first: u64, readings: &crate::plant::SensorReadings, out: &mut Outbox) {
        let (c, cy) = (self.codec, self.sensor_cycles);
        let due = |cycle| now.came_due_since(first, cycle);
        if due(cy[0]) {
            let speeds = WheelSpeedsMsg { speed_radps: readings.wheel_speed_radps };
            out.push_some(c.wheel_speeds(&speeds, &mut self.tx_speeds));
        }
        if due(cy[1]) {
            out.push_some(c.ecb_currents(&EcbCurrentsMsg { current_a: readings.current_a }, &mut self.tx_currents));
        }
        if due(cy[2]) {
            let chassis = ChassisMsg { long_accel_mps2: readings.long_accel_mps2, pedal: readings.pedal };
            out.push_some(c.chassis(&chassis, &mut self.tx_chassis));
        }
        let t = self.plant.truth();
        if due(self.instrumentation_cycles[0]) {
            out.push_some(c.wheel_torques(&codec::WheelTorquesMsg { torque_nm: t.brake_torque_nm }));
        }
        if due(self.instrumentation_cycles[1]) {
            let truth = codec::TruthMsg { speed_mps: t.speed_mps, distance_m: t.distance_m, time_s: t.time_s };
            out.push_some(c.truth(&truth));
        }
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
