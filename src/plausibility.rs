//! Plausibility of received signals: frames that pass E2E but cannot be
//! true, and signs of a second sender on an identifier.
//!
//! An 8-bit CRC and a 4-bit counter let one random frame in about 1300
//! through (1/256 for the CRC, then the counter gap), so a flood of random
//! data on a sensor identifier gets frames accepted every second. What
//! production ABS ECUs add is a check of each value against what physics
//! allows since the last accepted one:
//!
//! - a wheel speed changes by at most [`WHEEL_STEP_RADPS`] in its first
//!   cycle and [`WHEEL_RATE_RADPS`] in each one after, and a change beyond
//!   [`WHEEL_PROMPT_RADPS`] is used only once the next frame confirms it;
//! - a coil current by at most [`CURRENT_STEP_A`] per cycle, and never beyond
//!   what the supply can drive through the coil;
//! - the accelerometer by at most [`ACCEL_STEP_MPS2`] per cycle, within
//!   [`ACCEL_MAX_MPS2`];
//! - the pedal by at most [`PEDAL_STEP`] per cycle, within 0..1;
//! - the plant's duty command within 0..100 %.
//!
//! The "cycles" are those the E2E alive counter says passed (1 plus the
//! frames it counts lost), so bunched arrivals on a jittery host do not
//! shrink the window. The limits are about 1.5 times the largest change
//! seen in every case of `compare --set all` with every controller, sensor
//! noise 3x and 2 ms bus latency included (measured: 13.2 rad/s, 1.9 A,
//! 8.3 m/s^2, 0.02 pedal per cycle), and far below what random data gives.
//! A message's reference is acquired from two consecutive frames that
//! agree with each other, at the start of a run and again after the message
//! has timed out; until then nothing is used. (A run's first frame used to
//! be taken as it came: over vcan, under a flood started before the nodes,
//! that first frame was forged, the speed estimate started at 71 m/s
//! instead of 28, and converging down taught it a bias that lengthened the
//! stop by 9 %.)
//!
//! Why wheel speeds get more than a step per cycle: a window of 20 rad/s
//! per cycle takes four random values with a chance of 1 in 700 at one
//! cycle and almost surely after five (a sender 4 ms late: no timeout yet),
//! and one forged wheel speed taken 6-30 m/s too high moves the speed
//! estimate, which then trusts no slipping wheel until its next probe: in
//! the QEMU guest a `cangen` flood lengthened a stop by 22 %, and an
//! in-process run with such gaps and a valid-CRC frame every tick by up to
//! 148 %. The window now grows by the rate a wheel sustains, and the one
//! change a single frame may bring, a tone-wheel reading's jump, waits for
//! the next frame to confirm it: a genuine reading is confirmed, random
//! values are not.
//!
//! Second senders: a [`RateGuard`] per identifier lets frames through at
//! one per cycle with a burst of [`RATE_BURST`]; more means another node
//! sends on the identifier (or one babbles).

/// Largest plausible change of a wheel speed reading in one 1 ms cycle.
pub const WHEEL_STEP_RADPS: f64 = 20.0;
/// Largest plausible further change of a wheel speed per further 1 ms
/// cycle, once it has jumped by [`WHEEL_STEP_RADPS`]: 1.5 times the largest
/// sustained change of `compare --set all` (over n cycles, at most
/// 13.2 + 2 (n - 1) rad/s). A counter claiming lost frames, or a genuine
/// gap, widens the window by this much per cycle, not by a whole step.
pub const WHEEL_RATE_RADPS: f64 = 3.0;
/// Largest change of a wheel speed in one cycle used at once; a larger one
/// is held until the next frame confirms it. 4 frames in 100,000 of
/// `compare --set all` change by more (tone-wheel readings of a wheel
/// locking or spinning up: they wait 1 ms); four random values fall within
/// it of the reference once in 27,000, and a value it lets through is at
/// most 2.4 m/s off at the tire.
pub const WHEEL_PROMPT_RADPS: f64 = 8.0;
/// The wheel-speed limits.
pub const WHEEL_LIMITS: Limits<4> = Limits {
    step: [WHEEL_STEP_RADPS; 4],
    rate: [WHEEL_RATE_RADPS; 4],
    prompt: [WHEEL_PROMPT_RADPS; 4],
    range: [(0.0, f64::MAX); 4],
    cycle_ms: 1,
};
/// Largest plausible change of a coil current reading in one cycle.
pub const CURRENT_STEP_A: f64 = 4.0;
/// Margin over the supply's current (V / R) for a current reading.
pub const CURRENT_MARGIN_A: f64 = 2.0;
/// Largest plausible change of the accelerometer reading in one cycle (a
/// friction step from ice to dry asphalt changes it by about 8 m/s^2).
pub const ACCEL_STEP_MPS2: f64 = 15.0;
/// Largest plausible longitudinal acceleration, either sign (2 g).
pub const ACCEL_MAX_MPS2: f64 = 19.6;
/// Largest plausible change of the pedal reading in one cycle (full travel
/// in 10 ms).
pub const PEDAL_STEP: f64 = 0.1;
/// The accelerometer and pedal limits (per cycle, nothing held).
pub const CHASSIS_LIMITS: Limits<2> =
    Limits::linear([ACCEL_STEP_MPS2, PEDAL_STEP], [(-ACCEL_MAX_MPS2, ACCEL_MAX_MPS2), (0.0, 1.0005)]);
/// Frames of one identifier that may arrive in a burst above its cycle
/// rate (arrivals bunch when a receiver wakes late).
pub const RATE_BURST: f64 = 8.0;

/// A stuck wheel-speed reading is observable once the true speed has moved
/// this far (10 noise sigmas) from it (the fault matrix's threshold).
pub const STUCK_SPEED_RADPS: f64 = 0.5;
/// Below the signal's 0.025 rad/s resolution: a reading that stays within
/// it has not changed at all (a live one, with 0.05 rad/s of noise, changes
/// in six frames of seven, and its tone wheel gives an edge at least every
/// 6.5 ms above [`STUCK_MIN_RADPS`]).
pub const STUCK_BAND_RADPS: f64 = 0.01;
/// Frames a reading must stay unchanged (within [`STUCK_BAND_RADPS`]) to
/// be taken as frozen: a live one stays so for ten frames with a chance of
/// about 1e-8.
pub const STUCK_FRAMES: u32 = 10;
/// The change the accelerometer must say a rolling wheel would have made
/// over those frames (two steps of the signal's resolution): a coasting wheel
/// whose noiseless reading does not move is not stuck.
pub const STUCK_EXPECT_RADPS: f64 = 0.05;
/// Below this a wheel may be locked or its tone wheel's edges far apart (a
/// reading held between edges): no stuck check.
pub const STUCK_MIN_RADPS: f64 = 20.0;
/// A coil current this far outside what the commanded duty drives through
/// the coil (over the last few cycles, bus delay included) is wrong.
pub const CURRENT_RESIDUAL_A: f64 = 3.0;
/// Frames a coil-current reading must stay exactly the same (the signal's
/// 0.005 A resolution; a live one, with 0.05 A of noise, repeats one frame in
/// 35) while the model of the commanded current moves, to be frozen.
pub const CURRENT_STUCK_FRAMES: u32 = 6;
/// How far the commanded current must move over those frames.
pub const CURRENT_STUCK_MOVE_A: f64 = 0.5;
/// Below this reading a coil carries no current (an open coil reads noise).
pub const OPEN_COIL_A: f64 = 0.5;
/// A channel whose value jumps in this many frames running, while the
/// frames' other values agree with their reference, has failed (one bad
/// frame is dropped; a forged frame, its counter out of sequence, neither
/// counts nor is repeated).
pub const CHANNEL_HITS: u32 = 2;

/// The verdict on one frame's values.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Consistent with the reference: use it.
    Plausible,
    /// Cannot be true given the reference: drop it.
    Implausible,
    /// No reference yet: kept as the candidate, not used.
    Acquiring,
    /// Within the limits, but changed faster than a wheel can turn: held
    /// until the next frame confirms it, not used until then.
    Held,
}

/// The limits of one message's values (per millisecond: `cycles` below are
/// milliseconds since the reference).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits<const N: usize> {
    /// Largest change of each value in one millisecond: a reading's jump.
    pub step: [f64; N],
    /// Largest further change per further millisecond: the sustained rate.
    pub rate: [f64; N],
    /// Largest change in one millisecond that is used at once; a larger one
    /// (within `step`) is held until the next frame confirms it. At or above
    /// `step`, nothing is held.
    pub prompt: [f64; N],
    /// Each value's absolute range.
    pub range: [(f64, f64); N],
    /// The message's cycle time in milliseconds: two consecutive frames
    /// acquire a reference when they agree within `prompt` over it.
    pub cycle_ms: u8,
}

impl<const N: usize> Limits<N> {
    /// Limits that grow by `step` per millisecond and hold nothing.
    pub const fn linear(step: [f64; N], range: [(f64, f64); N]) -> Self {
        Self { step, rate: step, prompt: step, range, cycle_ms: 1 }
    }

    fn window(&self, i: usize, cycles: u8) -> f64 {
        self.step[i] + self.rate[i] * f64::from(cycles.max(1) - 1)
    }

    fn prompt_window(&self, i: usize, cycles: u8) -> f64 {
        self.prompt[i].min(self.step[i]) + self.rate[i] * f64::from(cycles.max(1) - 1)
    }

    fn in_range(&self, values: &[f64; N]) -> bool {
        values.iter().enumerate().all(|(i, v)| self.value_in_range(i, *v))
    }

    fn value_in_range(&self, i: usize, v: f64) -> bool {
        let (lo, hi) = self.range[i];
        v.is_finite() && v >= lo && v <= hi
    }
}

/// The last accepted values of one message, the reference its next frame
/// is checked against.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Reference<const N: usize> {
    accepted: Option<[f64; N]>,
    candidate: Option<[f64; N]>,
    held: Option<[f64; N]>,
}

impl<const N: usize> Reference<N> {
    /// Checks `values` against the reference, `cycles` milliseconds after
    /// it; updates the reference with a plausible frame.
    ///
    /// A value may move by `step` in the first millisecond (a reading's
    /// jump) and by `rate` in each one after (what the physics sustains).
    /// A frame that moves a value further than `prompt` in that time is held,
    /// and used when the next frame lies within `prompt` of it: a genuine
    /// jump is confirmed by the frame after it, a forged frame's random
    /// values are not. Without a reference, two frames that agree within
    /// one cycle's `prompt` acquire it.
    pub fn check(&mut self, values: &[f64; N], cycles: u8, limits: &Limits<N>) -> Verdict {
        if !limits.in_range(values) {
            return Verdict::Implausible;
        }
        let near = |r: &[f64; N], window: &dyn Fn(usize) -> f64| {
            values.iter().zip(r).enumerate().all(|(i, (v, r))| (v - r).abs() <= window(i))
        };
        let loose = |i: usize| limits.window(i, cycles);
        let prompt = |i: usize| limits.prompt_window(i, cycles);
        let agree = |i: usize| limits.prompt_window(i, limits.cycle_ms);
        match (self.accepted, self.candidate) {
            (Some(r), _) if near(&r, &prompt) => {}
            (Some(_), _) if self.held.is_some_and(|h| near(&h, &prompt)) => {}
            (Some(r), _) if near(&r, &loose) => {
                self.held = Some(*values);
                return Verdict::Held;
            }
            (Some(_), _) => return Verdict::Implausible,
            (None, Some(c)) if near(&c, &agree) => {}
            (None, _) => {
                self.candidate = Some(*values);
                return Verdict::Acquiring;
            }
        }
        self.accepted = Some(*values);
        self.candidate = None;
        self.held = None;
        Verdict::Plausible
    }

    /// Per value: whether it breaks its range, or its step from the
    /// reference (none held: range only).
    pub fn violations(&self, values: &[f64; N], cycles: u8, limits: &Limits<N>) -> [bool; N] {
        std::array::from_fn(|i| {
            let v = values[i];
            !limits.value_in_range(i, v) || self.accepted.is_some_and(|r| (v - r[i]).abs() > limits.window(i, cycles))
        })
    }

    /// The accepted values, if any.
    pub fn accepted(&self) -> Option<[f64; N]> {
        self.accepted
    }

    /// Forgets the reference (its message timed out: the next values are
    /// checked only against each other).
    pub fn reset(&mut self) {
        *self = Self::default();
    }

    /// Whether a reference is held.
    pub fn acquired(&self) -> bool {
        self.accepted.is_some()
    }
}

/// Per channel (wheel) of a message: which values broke their limits in the
/// last frames, and which channels have failed (latched for the run, as a
/// production ECU latches a sensor fault until the next ignition cycle).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Channels<const N: usize> {
    history: [u8; N],
    /// Failed channels.
    pub failed: [bool; N],
}

impl<const N: usize> Default for Channels<N> {
    fn default() -> Self {
        Self { history: [0; N], failed: [false; N] }
    }
}

impl<const N: usize> Channels<N> {
    /// Checks a frame channel by channel against `r`: a frame with one live
    /// channel out of its limits is dropped, unless that channel alone has
    /// jumped by more than one cycle's step in the last [`CHANNEL_HITS`]
    /// frames (`in_sequence`: this one's alive counter follows the last
    /// accepted one): then it fails, and the frame is used for the others.
    /// Two or more live channels out: the frame is implausible (random
    /// data). Returns the verdict and whether a channel failed just now.
    pub fn check(
        &mut self,
        r: &mut Reference<N>,
        values: &[f64; N],
        cycles: u8,
        limits: &Limits<N>,
        in_sequence: bool,
    ) -> (Verdict, bool) {
        let bad = r.violations(values, cycles, limits);
        // A hit is a jump beyond one cycle's step whatever was lost between:
        // a frame dropped for a jump doubles the next one's allowance, which
        // a noisy channel would otherwise slip through. One cycle of the
        // message's own: a coil current every 5 ms may move five
        // milliseconds' worth between two frames (one millisecond's step
        // there latched a false sensor fault on a rear coil whenever ABS
        // worked it hard, e.g. with 3 ms of bus latency).
        let hits = r.violations(values, limits.cycle_ms, limits);
        let mut live = (0..N).filter(|i| hits[*i] && !self.failed[*i]);
        let (first, second) = (live.next(), live.next());
        let alone = |i: usize| in_sequence && first == Some(i) && second.is_none();
        for (i, h) in self.history.iter_mut().enumerate() {
            *h = ((*h << 1) | u8::from(alone(i))) & ((1 << CHANNEL_HITS) - 1);
        }
        let mut newly = false;
        if let (Some(i), None) = (first, second) {
            if self.history[i].count_ones() >= CHANNEL_HITS {
                self.failed[i] = true;
                newly = true;
            }
        }
        if (0..N).any(|i| bad[i] && !self.failed[i]) {
            return (Verdict::Implausible, newly);
        }
        // Failed channels take the reference's value (or the low end of
        // their range): they no longer say anything.
        let reference = r.accepted();
        let masked: [f64; N] =
            std::array::from_fn(
                |i| if self.failed[i] { reference.map_or(limits.range[i].0, |a| a[i]) } else { values[i] },
            );
        (r.check(&masked, cycles, limits), newly)
    }
}

/// Frames of one identifier against its cycle time: a token bucket that
/// fills at one frame per cycle up to [`RATE_BURST`].
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RateGuard {
    tokens: f64,
    last_s: Option<f64>,
}

impl RateGuard {
    /// A frame arrived at `now_s` for a message of cycle `cycle_s`: whether
    /// it fits the rate (false: too fast for one sender).
    pub fn admit(&mut self, now_s: f64, cycle_s: f64) -> bool {
        let refill = self.last_s.map_or(RATE_BURST, |t| (now_s - t) / cycle_s.max(1e-6));
        self.tokens = (self.tokens + refill.max(0.0)).min(RATE_BURST);
        self.last_s = Some(now_s);
        if self.tokens >= 1.0 {
            self.tokens -= 1.0;
            true
        } else {
            false
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_reference_is_acquired_from_two_agreeing_frames_and_rejects_jumps() {
        // At the start of a run, as after a timeout (`reset`).
        let mut r = Reference::<2>::default();
        let l = &Limits::linear([1.0, 1.0], [(0.0, 100.0); 2]);
        assert_eq!(r.check(&[10.0, 10.0], 1, l), Verdict::Acquiring);
        // A random frame replaces the candidate; two agreeing frames win.
        assert_eq!(r.check(&[90.0, 3.0], 1, l), Verdict::Acquiring);
        assert_eq!(r.check(&[10.5, 10.0], 1, l), Verdict::Acquiring);
        assert_eq!(r.check(&[11.0, 10.5], 1, l), Verdict::Plausible);
        assert_eq!(r.check(&[50.0, 10.5], 1, l), Verdict::Implausible);
        // Two cycles allow twice the step; the range is absolute.
        assert_eq!(r.check(&[12.9, 10.5], 2, l), Verdict::Plausible);
        assert_eq!(r.check(&[12.9, f64::NAN], 1, l), Verdict::Implausible);
        assert_eq!(r.check(&[12.9, -1.0], 1, l), Verdict::Implausible);
    }

    #[test]
    fn a_coil_current_every_5_ms_may_move_five_milliseconds_worth_without_failing_its_channel() {
        // Coil currents every 5 ms: 4 A a millisecond, 20 A between frames.
        let l = &Limits { cycle_ms: 5, ..Limits::linear([4.0; 2], [(0.0, 60.0); 2]) };
        let (mut r, mut c) = (Reference::<2>::default(), Channels::<2>::default());
        assert_eq!(c.check(&mut r, &[10.0, 10.0], 5, l, true), (Verdict::Acquiring, false));
        assert_eq!(c.check(&mut r, &[10.0, 10.0], 5, l, true), (Verdict::Plausible, false));
        // One coil worked hard by ABS while the other holds: 12 A a frame,
        // up and down, is what the coil does in 5 ms, not a sensor fault
        // (one millisecond's 4 A failed the channel at the second frame).
        for (k, a) in [22.0, 34.0, 22.0, 10.0, 22.0, 34.0].into_iter().enumerate() {
            assert_eq!(c.check(&mut r, &[a, 10.0], 5, l, true), (Verdict::Plausible, false), "frame {k}");
        }
        assert_eq!(c.failed, [false, false]);
        // More than five milliseconds' worth, twice in a row on that coil
        // alone: its sensor has failed.
        assert_eq!(c.check(&mut r, &[58.0, 10.0], 5, l, true), (Verdict::Implausible, false));
        assert!(c.check(&mut r, &[58.0, 10.0], 5, l, true).1, "the second jump fails the channel");
        assert_eq!(c.failed, [true, false]);
    }

    #[test]
    fn a_gap_widens_the_window_by_the_rate_and_a_fast_change_waits_for_the_next_frame() {
        let l = &Limits { step: [20.0], rate: [3.0], prompt: [4.0], range: [(0.0, 200.0)], cycle_ms: 1 };
        let mut r = Reference::<1>::default();
        assert_eq!(r.check(&[90.0], 1, l), Verdict::Acquiring);
        assert_eq!(r.check(&[91.0], 1, l), Verdict::Plausible);
        // Five cycles later: 20 + 4 x 3 = 32 rad/s at most (not 5 x 20).
        assert_eq!(r.check(&[124.0], 5, l), Verdict::Implausible);
        // A jump of 15 in one cycle is held; a frame that does not confirm it
        // is judged against the reference (and itself held)...
        assert_eq!(r.check(&[106.0], 1, l), Verdict::Held);
        assert_eq!(r.check(&[76.0], 2, l), Verdict::Held);
        assert_eq!(r.check(&[91.5], 3, l), Verdict::Plausible);
        // ...one that does, is used.
        assert_eq!(r.check(&[105.0], 1, l), Verdict::Held);
        assert_eq!(r.check(&[104.0], 2, l), Verdict::Plausible);
        assert_eq!(r.accepted(), Some([104.0]));
        // Two agreeing frames acquire a reference only within `prompt`.
        r.reset();
        assert_eq!(r.check(&[90.0], 1, l), Verdict::Acquiring);
        assert_eq!(r.check(&[100.0], 1, l), Verdict::Acquiring);
        assert_eq!(r.check(&[103.5], 9, l), Verdict::Plausible);
        // A rig whose frames come every 10 ms: two frames agree within
        // 4 + 3 x 9 = 31 rad/s.
        let slow = &Limits { cycle_ms: 10, ..*l };
        r.reset();
        assert_eq!(r.check(&[90.0], 10, slow), Verdict::Acquiring);
        assert_eq!(r.check(&[115.0], 10, slow), Verdict::Plausible);
    }

    #[test]
    fn the_rate_guard_passes_one_frame_per_cycle_with_a_burst() {
        let mut g = RateGuard::default();
        // Steady 1 ms frames, and a bunch of 8 after a late wake-up.
        for k in 0..100 {
            assert!(g.admit(f64::from(k) * 1e-3, 1e-3));
        }
        assert!((0..8).all(|_| g.admit(0.108, 1e-3)));
        // A second sender at the same rate runs the bucket dry.
        let admitted = (0..200).filter(|k| g.admit(0.2 + f64::from(*k / 2) * 1e-3, 1e-3)).count();
        assert!(admitted < 120, "{admitted}");
    }
}
