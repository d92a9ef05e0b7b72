//! Channel monitors of the controller node: faults that pass E2E and the
//! per-frame plausibility checks, found by comparing a signal with what the
//! controller itself commands or measures elsewhere (docs/scenarios.md, "What the
//! controller detects"):
//!
//! - [`CoilMonitor`]: each coil current against what the duty the controller
//!   sent drives through the coil (a first-order model, `L/R` from the
//!   actuator calibration): near zero where the duty drives current is an
//!   open coil; far above is a short; a frozen reading off the model is a
//!   stuck current sensor.
//! - [`StuckSpeed`]: a wheel-speed reading that does not move while the
//!   accelerometer says a wheel rolling with the vehicle would have.
//!
//! A failed channel is latched for the run.

use crate::fault::Detection;
use crate::plausibility as pl;
use crate::wheel::{Wheel, Wheels};

/// Cycles of model history a current reading is compared with on the
/// built-in bus (the round trip duty frame, coil, current frame, with a
/// few milliseconds of latency and jitter to spare), for currents every
/// cycle. Slower current frames add their own cycle, and a bus's known
/// round trip (`[bus]`, `controller.faults.round_trip_ms`) its own
/// milliseconds.
pub const WINDOW: usize = 8;

/// Longest history, in cycles: a current frame's cycle and the round trip
/// together up to 120 ms are monitored in full; beyond that the envelope
/// spans the newest 128 cycles.
pub const MAX_WINDOW: usize = 128;

/// The coil-current monitor.
#[derive(Debug, Clone, Copy)]
pub struct CoilMonitor {
    model_a: [f64; 4],
    window: [[f64; MAX_WINDOW]; 4],
    /// Per wheel: the duty's steady current over the window.
    targets: [[f64; MAX_WINDOW]; 4],
    /// Cycles of history in use.
    len: usize,
    at: usize,
    hits: [u8; 4],
    last: [[f64; 2]; 4],
    /// Per wheel: frames the reading has not changed, and the model's
    /// range over them.
    frozen: [(u32, f64, f64); 4],
    seeded: bool,
    full_a: f64,
    decay: f64,
    /// Per wheel: the latched fault.
    pub failed: [Option<Detection>; 4],
}

impl CoilMonitor {
    /// A monitor for coils of full current `full_a` and time constant `tau_s`
    /// on a `dt_s` cycle, with current frames every `current_cycles` cycles
    /// and a bus round trip of `round_trip_cycles` on top of the built-in
    /// bus's.
    pub fn new(full_a: f64, tau_s: f64, dt_s: f64, current_cycles: usize, round_trip_cycles: usize) -> Self {
        Self {
            model_a: [0.0; 4],
            window: [[0.0; MAX_WINDOW]; 4],
            targets: [[0.0; MAX_WINDOW]; 4],
            len: (WINDOW + current_cycles.saturating_sub(1)).saturating_add(round_trip_cycles).min(MAX_WINDOW),
            at: 0,
            hits: [0; 4],
            last: [[f64::NAN; 2]; 4],
            frozen: [(0, 0.0, 0.0); 4],
            seeded: false,
            full_a,
            decay: (-dt_s / tau_s.max(1e-6)).exp(),
            failed: [None; 4],
        }
    }

    /// One cycle: `duty_sent` is what the controller sent last cycle (what
    /// the plant applied in this one), `current` the newest readings,
    /// `input` whether they arrived this cycle. Returns a channel that
    /// failed now.
    pub fn step(&mut self, duty_sent: &Wheels<f64>, current: &Wheels<f64>, input: Input) -> Option<(Wheel, Detection)> {
        if matches!(input, Input::Stale | Input::Burst) {
            // Back from a gap the coils may have been in the plant's safe
            // state: the model restarts from what is measured (a burst
            // carries a reading to restart from at once).
            self.seeded = false;
            self.hits = [0; 4];
            if input == Input::Stale {
                return None;
            }
        }
        if !self.seeded && input == Input::Missing {
            return None;
        }
        self.at = (self.at + 1) % self.len;
        let mut newly = None;
        for (i, w) in Wheel::ALL.into_iter().enumerate() {
            let target = duty_sent[w].clamp(0.0, 1.0) * self.full_a;
            self.model_a[i] = if self.seeded { target + (self.model_a[i] - target) * self.decay } else { current[w] };
            if !self.seeded {
                self.window[i] = [current[w]; MAX_WINDOW];
                self.targets[i] = [current[w]; MAX_WINDOW];
            }
            self.window[i][self.at] = self.model_a[i];
            self.targets[i][self.at] = target;
            if input == Input::Missing {
                continue;
            }
            let c = current[w];
            let (lo, hi) = self.envelope(i);
            let off = c < lo - pl::CURRENT_RESIDUAL_A || c > hi + pl::CURRENT_RESIDUAL_A;
            self.hits[i] = if off { self.hits[i].saturating_add(1) } else { 0 };
            let m = self.model_a[i];
            let z = &mut self.frozen[i];
            *z = if c == self.last[i][0] && c >= pl::OPEN_COIL_A {
                (z.0 + 1, z.1.min(m), z.2.max(m))
            } else {
                (0, m, m)
            };
            let frozen = z.0 + 1 >= pl::CURRENT_STUCK_FRAMES && z.2 - z.1 > pl::CURRENT_STUCK_MOVE_A;
            if self.failed[i].is_none() && frozen {
                self.failed[i] = Some(Detection::CurrentSensor);
                newly = Some((w, Detection::CurrentSensor));
            } else if self.failed[i].is_none() && self.hits[i] >= 2 {
                let d = self.classify(w, c);
                self.failed[i] = Some(d);
                newly = Some((w, d));
            }
            self.last[i] = [c, self.last[i][0]];
        }
        self.seeded = true;
        newly
    }

    /// The lowest and highest current a healthy coil can carry now: over the
    /// window, the model's and the duty's steady currents (a coil's current
    /// always lies between where it was and where the duty drives it, so a
    /// node that runs late, its model behind the plant, stays inside).
    fn envelope(&self, i: usize) -> (f64, f64) {
        // Four lanes, folded at the end, and a comparison in place of
        // `f64::min`/`max` (which test for NaN: a NaN never wins either
        // way, so the lanes hold no NaN and the result is that of one
        // `min`/`max` fold in order, but for the sign of a zero, which no
        // comparison with them sees). It vectorises; the fold ran on every
        // wheel and tick.
        let lower = |a: f64, b: f64| if b < a { b } else { a };
        let upper = |a: f64, b: f64| if b > a { b } else { a };
        let (mut lo, mut hi) = ([f64::INFINITY; 4], [f64::NEG_INFINITY; 4]);
        for values in [&self.window[i][..self.len], &self.targets[i][..self.len]] {
            let mut quads = values.chunks_exact(4);
            for q in &mut quads {
                for k in 0..4 {
                    lo[k] = lower(lo[k], q[k]);
                    hi[k] = upper(hi[k], q[k]);
                }
            }
            for (k, v) in quads.remainder().iter().enumerate() {
                lo[k] = lower(lo[k], *v);
                hi[k] = upper(hi[k], *v);
            }
        }
        (lower(lower(lo[0], lo[1]), lower(lo[2], lo[3])), upper(upper(hi[0], hi[1]), upper(hi[2], hi[3])))
    }

    /// What a reading `c` of wheel `w` that is off the model means: near zero
    /// where the duty drives current, an open coil; frozen (the same value
    /// three frames running), a stuck sensor; above, a short.
    pub fn classify(&self, w: Wheel, c: f64) -> Detection {
        let i = w as usize;
        let (lo, hi) = self.envelope(i);
        let [prev, prev2] = self.last[i];
        if c < pl::OPEN_COIL_A && lo > pl::CURRENT_RESIDUAL_A {
            Detection::EcbOpen
        } else if c == prev && c == prev2 {
            Detection::CurrentSensor
        } else if c > hi + pl::CURRENT_RESIDUAL_A {
            Detection::EcbShort
        } else {
            Detection::CurrentSensor
        }
    }

    /// Marks a channel failed by another check (a reading that broke its
    /// plausibility limits).
    pub fn fail(&mut self, w: Wheel, d: Detection) {
        self.failed[w as usize].get_or_insert(d);
    }
}

/// Whether an input's frame arrived this cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Input {
    /// A new frame this cycle.
    New,
    /// None this cycle, but the input is fresh (within its timeout).
    Missing,
    /// Older than its timeout.
    Stale,
    /// More than one new frame this cycle: this node ran late (a stall,
    /// a descheduled thread) and read the frames that waited in the
    /// socket. The plant may have run its duty timeout's safe state in
    /// the gap, which this node cannot see: the coils carry currents its
    /// own duty did not drive, so the model restarts from the newest.
    Burst,
}

/// The stuck wheel-speed monitor.
#[derive(Debug, Clone, Copy, Default)]
pub struct StuckSpeed {
    anchor: [Option<f64>; 4],
    frames: [u32; 4],
    expected_radps: [f64; 4],
    /// Per wheel: the reading is stuck (latched).
    pub failed: [bool; 4],
}

impl StuckSpeed {
    /// One cycle with fresh speeds `omega`, accelerometer `accel_mps2` and
    /// wheel radius `r_m`; returns a wheel found stuck now.
    pub fn step(&mut self, omega: &Wheels<f64>, accel_mps2: f64, r_m: f64, dt_s: f64) -> Option<Wheel> {
        let mut newly = None;
        for (i, w) in Wheel::ALL.into_iter().enumerate() {
            let v = omega[w];
            if self.failed[i] {
                continue;
            }
            match self.anchor[i] {
                _ if v < pl::STUCK_MIN_RADPS => self.anchor[i] = None,
                Some(a) if (v - a).abs() <= pl::STUCK_BAND_RADPS => {
                    self.expected_radps[i] += accel_mps2 * dt_s / r_m.max(1e-3);
                    self.frames[i] += 1;
                    if self.frames[i] >= pl::STUCK_FRAMES && self.expected_radps[i].abs() > pl::STUCK_EXPECT_RADPS {
                        self.failed[i] = true;
                        newly = Some(w);
                    }
                }
                _ => {
                    self.anchor[i] = Some(v);
                    self.expected_radps[i] = 0.0;
                    self.frames[i] = 0;
                }
            }
        }
        newly
    }

    /// Forgets the anchors (the speeds went stale).
    pub fn reset(&mut self) {
        self.anchor = [None; 4];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The envelope in four lanes is the plain fold in order, on windows of
    /// every length a current cycle gives (remainders of 0-3 included).
    #[test]
    fn envelope_is_the_fold_in_order() {
        let mut x: u64 = 0x9e37_79b9_7f4a_7c15;
        let mut next = move || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x >> 11) as f64 / (1u64 << 53) as f64
        };
        for (current_cycles, round_trip) in [(1, 0), (2, 0), (3, 1), (4, 0), (5, 13), (9, 0), (57, 0), (80, 50)] {
            let mut m = CoilMonitor::new(30.0, 0.02, 1e-3, current_cycles, round_trip);
            for tick in 0..300 {
                let duty = Wheels::splat(0.0).map(|_: f64| next() * 1.2 - 0.1);
                let mut current = Wheels::splat(0.0).map(|_: f64| next() * 35.0);
                if tick % 11 == 5 {
                    current[Wheel::RL] = f64::NAN;
                }
                let input = if tick % 7 == 3 { Input::Missing } else { Input::New };
                m.step(&duty, &current, input);
                for i in 0..4 {
                    let all = m.window[i][..m.len].iter().chain(&m.targets[i][..m.len]).copied();
                    let (lo, hi) = all.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| (lo.min(v), hi.max(v)));
                    let (lo4, hi4) = m.envelope(i);
                    assert!(lo4 == lo || (lo4.is_nan() && lo.is_nan()), "len {} tick {tick} wheel {i}", m.len);
                    assert!(hi4 == hi || (hi4.is_nan() && hi.is_nan()), "len {} tick {tick} wheel {i}", m.len);
                }
            }
        }
    }

    /// Steps a coil of 30 A full current and a 20 ms time constant whose
    /// readings come back `delay` cycles after the duty (a bus round trip),
    /// the duty stepped from 0 to `duty` at cycle 10. `open`: the coil
    /// carries nothing. Returns the cycle the monitor latched a fault.
    fn latch_cycle(round_trip: usize, delay: usize, duty: f64, open: bool) -> Option<(usize, Detection)> {
        let mut m = CoilMonitor::new(30.0, 0.02, 1e-3, 1, round_trip);
        let decay = (-1e-3f64 / 0.02).exp();
        let mut coil = 0.0;
        let mut history = vec![0.0; delay + 1];
        for cycle in 0..300 {
            let d = if cycle >= 10 { duty } else { 0.0 };
            coil = d * 30.0 + (coil - d * 30.0) * decay;
            history.push(if open { 0.0 } else { coil });
            let reading = history[history.len() - 1 - delay];
            if let Some((_, det)) = m.step(&Wheels::splat(d), &Wheels::splat(reading), Input::New) {
                return Some((cycle, det));
            }
        }
        None
    }

    /// A healthy coil whose readings come back 13 cycles late (6 ms each
    /// way) is an open coil to the built-in envelope, and healthy to one
    /// that allows the bus's round trip; a coil that is open is found
    /// either way, later by the round trip it allows.
    #[test]
    fn the_envelope_allows_the_round_trip_it_is_given_and_no_more() {
        assert_eq!(
            latch_cycle(0, 13, 0.8, false).map(|l| l.1),
            Some(Detection::EcbOpen),
            "a late healthy coil on the built-in envelope"
        );
        assert_eq!(latch_cycle(13, 13, 0.8, false), None, "a late healthy coil, its round trip allowed");
        assert_eq!(latch_cycle(0, 1, 0.8, false), None, "a healthy coil on time");
        let (at_built_in, d) = latch_cycle(0, 1, 0.8, true).expect("an open coil is found");
        assert_eq!(d, Detection::EcbOpen);
        let (at_allowed, d) = latch_cycle(13, 1, 0.8, true).expect("an open coil is found with the round trip allowed");
        assert_eq!(d, Detection::EcbOpen);
        assert!(at_allowed > at_built_in && at_allowed <= at_built_in + 13, "{at_built_in} then {at_allowed}");
    }
}
