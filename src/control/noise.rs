//! The wheel-speed reading's own noise, measured online per wheel.
//!
//! The slip a law acts on is `(V - R w) / V`: a wheel-speed noise of
//! sigma_w rad/s is a slip noise of `sigma_w R / V`, which grows as the
//! vehicle slows. A threshold on the slip (the dive release, the snow
//! target) that sits within a few of those sigmas of where the slip is
//! held is crossed by noise alone, and a brake let go on noise is a brake
//! let go with the pedal pressed. [`SpeedNoise`] measures sigma_w from the
//! readings themselves, so that such thresholds can keep
//! `abs.noise_margin` sigmas from the noise (docs/models.md 3.4, "Heavy
//! wheel-speed noise").
//!
//! The measure is the second difference of successive distinct readings,
//! `d2 = w_k - 2 w_(k-1) + w_(k-2)`: it removes the reading's level and
//! its slope (a wheel braking at constant deceleration gives none), and
//! for white noise of sigma it has a spread of sqrt(6) sigma. Its mean
//! absolute value, not its mean square, is averaged, so that the few large
//! values of a wheel diving into lock weigh little: for Gaussian noise
//! `E|d2| = sqrt(6) sigma sqrt(2 / pi)`. A reading equal to the last one
//! is a held frame (a rig whose wheel-speed message is slower than the
//! control period, or a tone wheel between two edges) and is skipped.

/// Memory of the noise estimate: long against the slip loop's cycles, short
/// against a stop.
pub const NOISE_TAU_S: f64 = 0.1;

/// `sigma = mean|d2| / (sqrt(6) sqrt(2 / pi))`, the Gaussian noise whose
/// second differences have that mean absolute value.
const MEAN_ABS_TO_SIGMA: f64 = 0.511_663_353_973_244_3;

/// Online estimate of one wheel's speed-reading noise, and the wheel's
/// unfiltered acceleration over its last few readings.
#[derive(Debug, Clone, Copy, Default)]
pub struct SpeedNoise {
    /// The last two distinct readings, the newest last.
    last: [Option<f64>; 2],
    /// Filtered |d2|, rad/s.
    mean_abs_d2: f64,
    /// The last [`RAW_HISTORY`] readings, one per step, the newest at
    /// `head`, each with the step that brought it; `filled` of them valid
    /// since the last gap.
    hist: [(f64, f64); RAW_HISTORY],
    head: usize,
    filled: usize,
    /// Readings running that came in a new frame (not held).
    unheld: usize,
}

/// Readings kept for [`SpeedNoise::raw_accel_radps2`]: 16 ms at 1 kHz.
pub const RAW_HISTORY: usize = 16;

impl SpeedNoise {
    /// Adds the reading `omega_radps` of this step; `held`: it is an
    /// earlier step's (no new frame since).
    pub fn update(&mut self, omega_radps: f64, held: bool, dt_s: f64) {
        if !omega_radps.is_finite() {
            return;
        }
        self.unheld = if held { 0 } else { self.unheld.saturating_add(1) };
        self.head = (self.head + 1) % RAW_HISTORY;
        self.hist[self.head] = (omega_radps, dt_s);
        self.filled = (self.filled + 1).min(RAW_HISTORY);
        if self.last[1] == Some(omega_radps) {
            return;
        }
        if let [Some(a), Some(b)] = self.last {
            let d2 = (omega_radps - 2.0 * b + a).abs();
            let k = (dt_s / NOISE_TAU_S).clamp(0.0, 1.0);
            self.mean_abs_d2 += k * (d2 - self.mean_abs_d2);
        }
        self.last = [self.last[1], Some(omega_radps)];
    }

    /// Forgets the last readings (a gap in them), keeping the level: the
    /// noise belongs to the sensor, not to the stretch that ended.
    pub fn gap(&mut self) {
        self.last = [None, None];
        self.filled = 0;
    }

    /// The step of the last reading, s (0 before the first).
    pub fn step_s(&self) -> f64 {
        if self.filled > 0 {
            self.hist[self.head].1
        } else {
            0.0
        }
    }

    /// The wheel's mean acceleration over the last `steps` steps (the
    /// newest reading less the one `steps` back, over that time), rad/s^2,
    /// unfiltered, and its standard deviation from the reading noise alone,
    /// `sqrt(2) sigma / span`; `None` until that many readings have come
    /// since the last gap, or while one of the readings it spans (the
    /// oldest included) was held from an earlier step (see
    /// [`crate::control::ControllerInputs::speed_held`]): its step's time is
    /// not the time its reading was taken. `steps` is clamped to
    /// 1..[`RAW_HISTORY`] - 1.
    ///
    /// The observer's filtered acceleration lags some 16 ms (two 8 ms
    /// filters). This one is as old as half its span: over one tone-wheel
    /// edge interval it holds each new edge's step for an interval, where a
    /// 1 ms difference sees an edge for one step and the reading's noise in
    /// between.
    pub fn raw_accel_radps2(&self, steps: usize) -> Option<(f64, f64)> {
        let steps = steps.clamp(1, RAW_HISTORY - 1);
        if self.filled <= steps || self.unheld <= steps {
            return None;
        }
        let at = |back: usize| self.hist[(self.head + RAW_HISTORY - back) % RAW_HISTORY];
        let span_s: f64 = (0..steps).map(|back| at(back).1).sum();
        if span_s <= 0.0 {
            return None;
        }
        let accel = (at(0).0 - at(steps).0) / span_s;
        Some((accel, std::f64::consts::SQRT_2 * self.sigma_radps() / span_s))
    }

    /// The estimated standard deviation of the reading, rad/s.
    pub fn sigma_radps(&self) -> f64 {
        self.mean_abs_d2 * MEAN_ABS_TO_SIGMA
    }

    /// That noise as slip noise at the vehicle speed `speed_mps` (floored at
    /// `floor_mps`, as the slip's denominator is) on a wheel of radius
    /// `radius_m`.
    pub fn slip_sigma(&self, radius_m: f64, speed_mps: f64, floor_mps: f64) -> f64 {
        self.sigma_radps() * radius_m / speed_mps.max(floor_mps)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};

    /// A wheel braking at `decel` rad/s^2 from 80 rad/s, read with Gaussian
    /// noise of `sigma` every millisecond for 1 s.
    fn measured(sigma: f64, decel: f64, seed: u64) -> f64 {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let noise = Normal::new(0.0, sigma.max(1e-12)).unwrap();
        let mut m = SpeedNoise::default();
        for k in 0..1000 {
            let t = f64::from(k) * 1e-3;
            let n = if sigma > 0.0 { noise.sample(&mut rng) } else { 0.0 };
            m.update(80.0 - decel * t + n, false, 1e-3);
        }
        m.sigma_radps()
    }

    #[test]
    fn it_reads_the_noise_of_a_braking_wheel_and_not_its_deceleration() {
        for sigma in [0.05, 0.5, 1.5] {
            for seed in 1..4 {
                let got = measured(sigma, 60.0, seed);
                assert!((got / sigma - 1.0).abs() < 0.2, "sigma {sigma}, seed {seed}: measured {got}");
            }
        }
        // A clean deceleration of 60 rad/s^2 has no second difference.
        assert!(measured(0.0, 60.0, 1) < 1e-9);
    }

    #[test]
    fn held_readings_are_skipped_so_a_slower_message_reads_the_same_noise() {
        // The same noise, but each reading held for 10 steps (a 10 ms rig).
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let noise = Normal::new(0.0, 0.5).unwrap();
        let mut m = SpeedNoise::default();
        let mut held = 0.0;
        for k in 0..10_000 {
            if k % 10 == 0 {
                held = 60.0 + noise.sample(&mut rng);
            }
            m.update(held, false, 1e-3);
        }
        let got = m.sigma_radps();
        assert!((got / 0.5 - 1.0).abs() < 0.2, "measured {got}");
    }

    #[test]
    fn slip_noise_grows_as_the_vehicle_slows() {
        let m = SpeedNoise { mean_abs_d2: 1.0 / MEAN_ABS_TO_SIGMA, ..SpeedNoise::default() }; // sigma 1 rad/s
        assert!((m.slip_sigma(0.3, 10.0, 1.0) - 0.03).abs() < 1e-12);
        assert!((m.slip_sigma(0.3, 2.0, 1.0) - 0.15).abs() < 1e-12);
        assert!((m.slip_sigma(0.3, 0.1, 1.0) - 0.3).abs() < 1e-12, "floored as the slip is");
    }

    #[test]
    fn the_raw_acceleration_is_the_mean_over_its_steps_and_none_across_a_held_reading() {
        let mut m = SpeedNoise::default();
        let at = |k: u32| 30.0 - 1000.0 * f64::from(k) * 1e-3;
        for k in 0..5 {
            m.update(at(k), false, 1e-3);
        }
        // Five readings: a span of up to four steps.
        assert_eq!(m.raw_accel_radps2(5), None);
        let (accel, sigma) = m.raw_accel_radps2(4).unwrap();
        assert!((accel + 1000.0).abs() < 1e-6, "{accel}");
        assert_eq!(sigma, 0.0, "a clean ramp has no measured noise");
        // A step on the last frame (a stalled sender, a catch-up step): no
        // span that reaches back across it has the readings' own timing.
        m.update(at(4), true, 1e-3);
        for k in 5..7 {
            m.update(at(k), false, 1e-3);
            assert_eq!(m.raw_accel_radps2(2), None, "step {k}");
        }
        m.update(at(7), false, 1e-3);
        let (accel, _) = m.raw_accel_radps2(2).unwrap();
        assert!((accel + 1000.0).abs() < 1e-6, "{accel}");
        // A gap forgets the readings; the span is the steps' own time.
        m.gap();
        assert_eq!(m.raw_accel_radps2(1), None);
        m.update(20.0, false, 2e-3);
        m.update(19.0, false, 2e-3);
        let (accel, _) = m.raw_accel_radps2(1).unwrap();
        assert!((accel + 500.0).abs() < 1e-6, "{accel}");
    }

    #[test]
    fn the_raw_accelerations_noise_is_the_readings_over_its_span() {
        let mut m = SpeedNoise::default();
        for k in 0..6 {
            m.update(10.0 + f64::from(k), false, 1e-3);
        }
        m.mean_abs_d2 = 0.1 / MEAN_ABS_TO_SIGMA; // sigma 0.1 rad/s
        let (_, over_two) = m.raw_accel_radps2(2).unwrap();
        let (_, over_four) = m.raw_accel_radps2(4).unwrap();
        // sqrt(2) sigma / span: 70.7 and 35.4 rad/s^2.
        assert!((over_two - std::f64::consts::SQRT_2 * 0.1 / 2e-3).abs() < 1e-9, "{over_two}");
        assert!((over_four - std::f64::consts::SQRT_2 * 0.1 / 4e-3).abs() < 1e-9, "{over_four}");
    }
}
