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

/// Online estimate of one wheel's speed-reading noise.
#[derive(Debug, Clone, Copy, Default)]
pub struct SpeedNoise {
    /// The last two distinct readings, the newest last.
    last: [Option<f64>; 2],
    /// Filtered |d2|, rad/s.
    mean_abs_d2: f64,
}

impl SpeedNoise {
    /// Adds the reading `omega_radps` of this step.
    pub fn update(&mut self, omega_radps: f64, dt_s: f64) {
        if !omega_radps.is_finite() || self.last[1] == Some(omega_radps) {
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
            m.update(80.0 - decel * t + n, 1e-3);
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
            m.update(held, 1e-3);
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
}
