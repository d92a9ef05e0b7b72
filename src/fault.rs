//! Fault injection: the `[[fault]]` entries of a scenario (docs/scenarios.md)
//! and the injector the plant node applies them with, on the bus (its
//! transmit side: the sensor frames it sends) and in the model (sensors and
//! ECB coils). Plain code: the plant node calls it once per tick with the
//! scenario time; every random draw comes from a generator seeded from the
//! run's seed, so a run with faults is as repeatable as one without.
//!
//! The injector also records, per fault, when it first became observable:
//! the first tick it changed a frame (bus faults) or made a reading differ
//! from the healthy one by more than the threshold of the check that can
//! see it (model faults; see [`Observability`]). The controller node records
//! when it first flagged something ([`Detections`]); the matrix
//! (`compare --set faults`) reports the difference in cycles.

use crate::can::rig::{Group, Rig};
use crate::can::{self, CanFrame};
pub use crate::plant::CoilFault;
use crate::plausibility as pl;
use crate::wheel::{Wheel, Wheels};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::collections::VecDeque;
use std::time::Duration;

/// One injected fault: active from `start_s` for `duration_s` of scenario time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FaultSpec {
    /// Scenario time it starts.
    pub start_s: f64,
    /// How long it lasts.
    pub duration_s: f64,
    /// What it is.
    pub kind: FaultKind,
}

impl FaultSpec {
    /// Whether the fault is active at scenario time `t_s`.
    pub fn active(&self, t_s: f64) -> bool {
        t_s >= self.start_s && t_s < self.start_s + self.duration_s
    }
}

/// The kinds of fault. Bus faults act on the plant's three E2E-protected
/// sensor frames (`WheelSpeeds`, `EcbCurrents`, `ChassisSensors`) as they
/// leave the plant node; bus-off silences every frame the plant sends.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FaultKind {
    /// Each sensor frame lost with this probability.
    FrameLoss {
        /// Probability of losing a frame, 0..1.
        probability: f64,
    },
    /// Every sensor frame lost (a burst as long as the fault).
    BurstLoss,
    /// Every sensor frame delayed by `delay_ms` (the backlog drains in order
    /// at the end).
    Delay {
        /// Extra delay of each frame.
        delay_ms: u32,
    },
    /// Every sensor frame sent twice.
    Duplication,
    /// Each sensor message's frames swapped in pairs (the later one first).
    Reordering,
    /// One random bit of a sensor frame flipped, with this probability per frame.
    Corruption {
        /// Probability of corrupting a frame, 0..1.
        probability: f64,
    },
    /// The sensor frames' alive counters frozen (CRC recomputed: a sender
    /// whose counter stopped, not a corrupted frame).
    StuckCounter,
    /// A third node sending `frames_per_ms` frames of random data per
    /// millisecond on the `WheelSpeeds` identifier.
    Babbling {
        /// Frames per millisecond, 1..4.
        frames_per_ms: u32,
    },
    /// The plant's CAN controller bus-off: nothing leaves the plant for the
    /// fault's duration, then it recovers and sends again.
    BusOff,
    /// A wheel-speed sensor's signal lost: the reading is 0 (an active
    /// sensor's open wire).
    SpeedDropout {
        /// The wheel.
        wheel: Wheel,
    },
    /// A wheel-speed reading frozen at its last value.
    SpeedStuck {
        /// The wheel.
        wheel: Wheel,
    },
    /// Gaussian noise of `sigma_radps` added to a wheel-speed reading.
    SpeedNoise {
        /// The wheel.
        wheel: Wheel,
        /// Standard deviation of the added noise.
        sigma_radps: f64,
    },
    /// An ECB coil open: no current, no torque.
    EcbOpen {
        /// The wheel.
        wheel: Wheel,
    },
    /// An ECB coil shorted: no field (no torque), and the driver's current
    /// sensor reads [`SHORT_CURRENT_FACTOR`] times the current the duty
    /// would drive through a healthy coil (up to the sensor's range).
    EcbShort {
        /// The wheel.
        wheel: Wheel,
    },
    /// A coil-current reading frozen at its last value.
    CurrentStuck {
        /// The wheel.
        wheel: Wheel,
    },
    /// The pedal reading frozen at its last value.
    PedalStuck,
}

/// A shorted coil's current reading, in multiples of the healthy current for
/// the same duty.
pub const SHORT_CURRENT_FACTOR: f64 = 4.0;
/// Largest coil-current reading the `EcbCurrents` signal holds.
pub const CURRENT_SENSOR_MAX_A: f64 = 40.95;
/// Most frames the injector holds back (delay, reordering).
pub const QUEUE_CAPACITY: usize = 256;
/// Most frames the plant node sends in one tick, injected ones included.
pub const TX_CAPACITY: usize = 16;

/// The names of the kinds in scenario files, in [`FaultKind`] order.
pub const KIND_NAMES: [&str; 16] = [
    "frame-loss",
    "burst-loss",
    "delay",
    "duplication",
    "reordering",
    "corruption",
    "stuck-counter",
    "babbling",
    "bus-off",
    "speed-dropout",
    "speed-stuck",
    "speed-noise",
    "ecb-open",
    "ecb-short",
    "current-stuck",
    "pedal-stuck",
];

impl FaultKind {
    /// The name in scenario files.
    pub fn name(&self) -> &'static str {
        KIND_NAMES[self.index()]
    }

    fn index(&self) -> usize {
        match self {
            Self::FrameLoss { .. } => 0,
            Self::BurstLoss => 1,
            Self::Delay { .. } => 2,
            Self::Duplication => 3,
            Self::Reordering => 4,
            Self::Corruption { .. } => 5,
            Self::StuckCounter => 6,
            Self::Babbling { .. } => 7,
            Self::BusOff => 8,
            Self::SpeedDropout { .. } => 9,
            Self::SpeedStuck { .. } => 10,
            Self::SpeedNoise { .. } => 11,
            Self::EcbOpen { .. } => 12,
            Self::EcbShort { .. } => 13,
            Self::CurrentStuck { .. } => 14,
            Self::PedalStuck => 15,
        }
    }

    /// The wheel of a per-wheel kind.
    pub fn wheel(&self) -> Option<Wheel> {
        match *self {
            Self::SpeedDropout { wheel }
            | Self::SpeedStuck { wheel }
            | Self::SpeedNoise { wheel, .. }
            | Self::EcbOpen { wheel }
            | Self::EcbShort { wheel }
            | Self::CurrentStuck { wheel } => Some(wheel),
            _ => None,
        }
    }

    /// Whether it acts on frames (not on the model).
    pub fn is_bus(&self) -> bool {
        self.index() <= 8
    }

    /// What makes it observable (the matrix's detection time counts from it).
    pub fn observability(&self) -> Observability {
        match self {
            k if k.is_bus() => Observability::FirstFrameChanged,
            Self::SpeedDropout { .. } | Self::SpeedNoise { .. } => {
                Observability::ReadingOff { threshold: pl::WHEEL_STEP_RADPS }
            }
            Self::SpeedStuck { .. } => Observability::ReadingOff { threshold: pl::STUCK_SPEED_RADPS },
            Self::EcbOpen { .. } | Self::EcbShort { .. } | Self::CurrentStuck { .. } => {
                Observability::ReadingOff { threshold: pl::CURRENT_RESIDUAL_A }
            }
            _ => Observability::Never,
        }
    }
}

/// When a fault becomes observable.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Observability {
    /// The first tick the injector changed a frame (lost, held, repeated,
    /// corrupted, added).
    FirstFrameChanged,
    /// The first tick the faulty reading differs from the healthy one (the
    /// true wheel speed; the current a healthy coil would carry) by more than
    /// `threshold`, the margin of the check that sees it.
    ReadingOff {
        /// Radians per second or amperes.
        threshold: f64,
    },
    /// Never: nothing the controller receives can tell (a single pedal
    /// sensor stuck at a value the driver could hold).
    Never,
}

/// Per fault: what the injector holds.
#[derive(Debug, Clone, Copy, Default)]
struct State {
    /// Scenario time it first became observable.
    observable_s: Option<f64>,
    /// Frozen value (speed, current, pedal) of a stuck reading.
    frozen: Option<f64>,
    /// Frozen alive counters of the three sensor messages.
    counters: [Option<u8>; 3],
    /// Frames held for reordering, per sensor message.
    held: [Option<CanFrame>; 3],
    /// Frames this fault changed.
    frames: u64,
}

/// What one fault did in a run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Injected {
    /// The fault.
    pub spec: FaultSpec,
    /// Scenario time it first became observable (`None`: never).
    pub observable_s: Option<f64>,
    /// Frames it lost, held, repeated, corrupted or added.
    pub frames: u64,
}

/// The three sensor messages the bus faults act on.
const SENSOR_GROUPS: [Group; 3] = [Group::WheelSpeeds, Group::EcbCurrents, Group::Chassis];

/// The plant node's fault injector.
#[derive(Debug, Clone)]
pub struct FaultInjector {
    rig: &'static Rig,
    sensor_ids: [Option<embedded_can::Id>; 3],
    faults: Vec<FaultSpec>,
    state: Vec<State>,
    rng: ChaCha8Rng,
    /// Held frames and the tick index they are due.
    queue: VecDeque<(u64, CanFrame)>,
    /// The readings of the previous tick (what a stuck reading freezes at).
    last: crate::plant::SensorReadings,
    /// Per wheel: the current a healthy coil would carry.
    healthy_a: Wheels<f64>,
    /// Full current and per-tick decay factor of the coil.
    full_a: f64,
    decay: f64,
}

impl FaultInjector {
    /// An injector for `faults`, its draws seeded from `seed`; `full_a` is
    /// the coil's full current and `tau_s` its time constant (for the
    /// healthy-current reference of the ECB faults).
    pub fn new(faults: &[FaultSpec], seed: u64, full_a: f64, tau_s: f64) -> Self {
        Self::on(Rig::builtin(), faults, seed, full_a, tau_s)
    }

    /// [`FaultInjector::new`] for the frames of profile `rig`: its sensor
    /// identifiers, its counter and CRC layout.
    pub fn on(rig: &'static Rig, faults: &[FaultSpec], seed: u64, full_a: f64, tau_s: f64) -> Self {
        Self {
            rig,
            sensor_ids: SENSOR_GROUPS.map(|g| rig.id_of(g)),
            faults: faults.to_vec(),
            state: vec![State::default(); faults.len()],
            rng: ChaCha8Rng::seed_from_u64(seed ^ 0x3c6e_f372_fe94_f82b),
            queue: VecDeque::with_capacity(if faults.is_empty() { 0 } else { QUEUE_CAPACITY }),
            last: Default::default(),
            healthy_a: Wheels::splat(0.0),
            full_a,
            decay: (-1e-3 / tau_s.max(1e-6)).exp(),
        }
    }

    /// Whether there is anything to inject.
    pub fn is_empty(&self) -> bool {
        self.faults.is_empty()
    }

    /// What each fault did so far.
    pub fn injected(&self) -> Vec<Injected> {
        self.faults
            .iter()
            .zip(&self.state)
            .map(|(spec, s)| Injected { spec: *spec, observable_s: s.observable_s, frames: s.frames })
            .collect()
    }

    /// The coil faults at scenario time `t_s`.
    pub fn coils(&self, t_s: f64) -> Wheels<CoilFault> {
        let mut c = Wheels::splat(CoilFault::None);
        for f in self.faults.iter().filter(|f| f.active(t_s)) {
            match f.kind {
                FaultKind::EcbOpen { wheel } => c[wheel] = CoilFault::Open,
                FaultKind::EcbShort { wheel } => c[wheel] = CoilFault::Short,
                _ => {}
            }
        }
        c
    }

    /// Applies the model faults to the readings of the step that ended at
    /// scenario time `t_s`, with `duty` applied and `omega_radps` the true
    /// wheel speeds.
    pub fn sensors(
        &mut self,
        t_s: f64,
        duty: &Wheels<f64>,
        omega_radps: &Wheels<f64>,
        r: &mut crate::plant::SensorReadings,
    ) {
        for w in Wheel::ALL {
            let target = duty[w].clamp(0.0, 1.0) * self.full_a;
            self.healthy_a[w] = target + (self.healthy_a[w] - target) * self.decay;
        }
        let healthy = *r;
        for i in 0..self.faults.len() {
            let f = self.faults[i];
            if !f.active(t_s) || f.kind.is_bus() {
                continue;
            }
            let (last, healthy_a) = (self.last, self.healthy_a);
            let s = &mut self.state[i];
            let off = match f.kind {
                FaultKind::SpeedDropout { wheel } => {
                    r.wheel_speed_radps[wheel] = 0.0;
                    (healthy.wheel_speed_radps[wheel] - 0.0).abs()
                }
                FaultKind::SpeedStuck { wheel } => {
                    let v = *s.frozen.get_or_insert(last.wheel_speed_radps[wheel]);
                    r.wheel_speed_radps[wheel] = v;
                    (omega_radps[wheel] - v).abs()
                }
                FaultKind::SpeedNoise { wheel, sigma_radps } => {
                    let n = crate::plant::sensors::Noise::new(sigma_radps).sample(&mut self.rng);
                    r.wheel_speed_radps[wheel] = (r.wheel_speed_radps[wheel] + n).clamp(0.0, 204.0);
                    (r.wheel_speed_radps[wheel] - healthy.wheel_speed_radps[wheel]).abs()
                }
                FaultKind::EcbOpen { wheel } => (r.current_a[wheel] - healthy_a[wheel]).abs(),
                FaultKind::EcbShort { wheel } => {
                    let target = duty[wheel].clamp(0.0, 1.0) * self.full_a;
                    r.current_a[wheel] = (target * SHORT_CURRENT_FACTOR).min(CURRENT_SENSOR_MAX_A);
                    (r.current_a[wheel] - healthy_a[wheel]).abs()
                }
                FaultKind::CurrentStuck { wheel } => {
                    let v = *s.frozen.get_or_insert(last.current_a[wheel]);
                    r.current_a[wheel] = v;
                    (v - healthy_a[wheel]).abs()
                }
                FaultKind::PedalStuck => {
                    r.pedal = *s.frozen.get_or_insert(last.pedal);
                    0.0
                }
                _ => 0.0,
            };
            if let Observability::ReadingOff { threshold } = f.kind.observability() {
                if off > threshold && s.observable_s.is_none() {
                    s.observable_s = Some(t_s);
                }
            }
        }
        self.last = healthy;
    }

    /// Applies the bus faults at tick `index` (scenario time `t_s`) to the
    /// frames the plant is about to send, `frames`; what is sent instead
    /// goes to `out`.
    pub fn transmit(&mut self, index: u64, t_s: f64, frames: impl Iterator<Item = CanFrame>, out: &mut TxFrames) {
        out.clear();
        // The held frames that are due go first (a CAN controller's queue
        // is sent in order).
        while out.len < TX_CAPACITY {
            match self.queue.front() {
                Some((due, _)) if *due <= index => {
                    if let Some((_, f)) = self.queue.pop_front() {
                        out.push(f);
                    }
                }
                _ => break,
            }
        }
        for f in frames {
            self.one_frame(index, t_s, f, out);
        }
        for i in 0..self.faults.len() {
            if let FaultKind::Babbling { frames_per_ms } = self.faults[i].kind {
                if self.faults[i].active(t_s) {
                    for _ in 0..frames_per_ms.min(4) {
                        // Random bytes framed as the rig frames its wheel
                        // speeds (classic or CAN FD, the same length).
                        let id = self.sensor_ids[0].unwrap_or(can::messages::WheelSpeeds::MESSAGE_ID);
                        let m = self.rig.message_of(Group::WheelSpeeds);
                        let n = m.map_or(8, |m| m.size.min(can::frame::MAX_DATA));
                        let mut data = [0u8; can::frame::MAX_DATA];
                        // Eight bytes drawn as one (the random stream of a
                        // classic rig), the rest of an FD payload after.
                        let first: [u8; 8] = self.rng.gen();
                        data[..8].copy_from_slice(&first);
                        if n > 8 {
                            self.rng.fill(&mut data[8..n]);
                        }
                        let f = match m {
                            Some(m) if m.fd => CanFrame::fd(id, &data[..n], m.brs),
                            _ => CanFrame::from_parts(id, &data[..n]),
                        };
                        if let Some(f) = f {
                            out.push(f);
                        }
                    }
                    self.changed(i, t_s);
                }
            }
        }
    }

    fn changed(&mut self, i: usize, t_s: f64) {
        let s = &mut self.state[i];
        s.frames += 1;
        s.observable_s.get_or_insert(t_s);
    }

    /// One frame through every active bus fault.
    fn one_frame(&mut self, index: u64, t_s: f64, mut f: CanFrame, out: &mut TxFrames) {
        let id = Some(embedded_can::Frame::id(&f));
        let sensor = self.sensor_ids.iter().position(|s| *s == id);
        let mut copies = 1;
        let mut due = index;
        for i in 0..self.faults.len() {
            let spec = self.faults[i];
            if !spec.active(t_s) {
                continue;
            }
            let Some(k) = sensor else {
                if spec.kind == FaultKind::BusOff {
                    self.changed(i, t_s);
                    return;
                }
                continue;
            };
            let lost = match spec.kind {
                FaultKind::BusOff | FaultKind::BurstLoss => true,
                FaultKind::FrameLoss { probability } => self.rng.gen::<f64>() < probability,
                _ => false,
            };
            if lost {
                self.changed(i, t_s);
                return;
            }
            match spec.kind {
                FaultKind::Duplication => copies = 2,
                FaultKind::Delay { delay_ms } => due = index + u64::from(delay_ms),
                FaultKind::Corruption { probability } if self.rng.gen::<f64>() < probability => {
                    let bit = self.rng.gen_range(0..embedded_can::Frame::dlc(&f) * 8);
                    f = flip(&f, bit);
                }
                FaultKind::StuckCounter => {
                    if let Some(now) = self.rig.counter_of(&f) {
                        let c = *self.state[i].counters[k].get_or_insert(now.wrapping_sub(1));
                        f = self.rig.with_counter(&f, c).unwrap_or(f);
                    }
                }
                FaultKind::Reordering => match self.state[i].held[k].take() {
                    None => {
                        self.state[i].held[k] = Some(f);
                        self.changed(i, t_s);
                        return;
                    }
                    Some(older) => {
                        out.push(f);
                        f = older;
                    }
                },
                _ => continue,
            }
            self.changed(i, t_s);
        }
        // Once frames are held, later ones queue behind them (order kept).
        if due > index || !self.queue.is_empty() {
            for _ in 0..copies {
                if self.queue.len() < QUEUE_CAPACITY {
                    self.queue.push_back((due, f));
                }
            }
            return;
        }
        for _ in 0..copies {
            out.push(f);
        }
    }
}

/// `f` with bit `bit` of its payload flipped (classic or CAN FD).
fn flip(f: &CanFrame, bit: usize) -> CanFrame {
    let id = embedded_can::Frame::id(f);
    let mut data = [0u8; can::frame::MAX_DATA];
    let d = embedded_can::Frame::data(f);
    // A frame's payload is at most MAX_DATA bytes.
    data[..d.len()].copy_from_slice(d);
    if let Some(b) = data[..d.len()].get_mut(bit / 8) {
        *b ^= 1 << (bit % 8);
    }
    let flipped = if f.is_fd() {
        CanFrame::fd(id, &data[..d.len()], f.is_brs())
    } else {
        CanFrame::from_parts(id, &data[..d.len()])
    };
    flipped.unwrap_or(*f)
}

/// The frames the plant node sends in one tick after injection (fixed
/// capacity: nothing allocates in the tick).
#[derive(Debug, Clone, Copy)]
pub struct TxFrames {
    frames: [Option<CanFrame>; TX_CAPACITY],
    len: usize,
    /// Frames that did not fit (counted, not sent).
    pub overflow: u64,
}

impl Default for TxFrames {
    fn default() -> Self {
        Self { frames: [None; TX_CAPACITY], len: 0, overflow: 0 }
    }
}

impl TxFrames {
    fn clear(&mut self) {
        self.len = 0;
    }

    fn push(&mut self, f: CanFrame) {
        if self.len < TX_CAPACITY {
            self.frames[self.len] = Some(f);
            self.len += 1;
        } else {
            self.overflow += 1;
        }
    }

    /// The frames, in order.
    pub fn iter(&self) -> impl Iterator<Item = &CanFrame> {
        self.frames[..self.len].iter().flatten()
    }
}

/// What the controller node flagged, for the matrix: the first time of
/// each detection and how often it fired.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Detections {
    /// Per [`Detection`]: time of the first flag (bus clock of the tick).
    pub first: [Option<Duration>; Detection::COUNT],
    /// Per [`Detection`]: how many times it fired.
    pub count: [u64; Detection::COUNT],
    /// Detections before this time are not recorded as first ones (the
    /// matrix sets it to the first fault's start).
    pub from: Duration,
}

/// Everything the controller node can flag.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Detection {
    /// A sensor frame due this tick did not come.
    FrameMissing,
    /// A sensor input older than the timeout.
    Timeout,
    /// A frame failed its CRC.
    E2e,
    /// A valid-CRC frame with a repeated or out-of-sequence counter.
    CounterAnomaly,
    /// Frames faster than their cycle (a second sender, a babbling node).
    TooFast,
    /// A frame with values that cannot be true, dropped.
    Implausible,
    /// A wheel-speed sensor failed (jumps on one wheel, latched).
    SpeedSensor,
    /// A wheel-speed reading stuck while the vehicle decelerates.
    SpeedStuck,
    /// A coil current near zero where the duty drives current (open coil).
    EcbOpen,
    /// A coil current far above what the duty drives (shorted coil).
    EcbShort,
    /// A coil-current reading that cannot be true: frozen while the duty
    /// moves the current, or off what the duty drives.
    CurrentSensor,
}

impl Detection {
    /// How many there are.
    pub const COUNT: usize = 11;
    /// All of them, in order.
    pub const ALL: [Detection; Self::COUNT] = [
        Self::FrameMissing,
        Self::Timeout,
        Self::E2e,
        Self::CounterAnomaly,
        Self::TooFast,
        Self::Implausible,
        Self::SpeedSensor,
        Self::SpeedStuck,
        Self::EcbOpen,
        Self::EcbShort,
        Self::CurrentSensor,
    ];

    /// Name in tables.
    pub fn name(self) -> &'static str {
        [
            "frame-missing",
            "timeout",
            "e2e",
            "counter",
            "too-fast",
            "implausible",
            "speed-sensor",
            "speed-stuck",
            "ecb-open",
            "ecb-short",
            "current-sensor",
        ][self as usize]
    }
}

impl Detections {
    /// Records detection `d` at time `now`.
    pub fn note(&mut self, d: Detection, now: Duration) {
        let i = d as usize;
        self.count[i] += 1;
        if now >= self.from {
            self.first[i].get_or_insert(now);
        }
    }

    /// The first detection at or after `from`, if any: which and when.
    pub fn first_after(&self, from: Duration) -> Option<(Detection, Duration)> {
        Detection::ALL
            .iter()
            .filter_map(|d| self.first[*d as usize].filter(|t| *t >= from).map(|t| (*d, t)))
            .min_by_key(|(_, t)| *t)
    }
}
