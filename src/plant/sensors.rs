//! Sensor models: tone-wheel wheel speed, coil current, accelerometer.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

/// Sensors of the plant.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorParams {
    /// Teeth on each tone wheel.
    pub tone_wheel_teeth: u32,
    /// Standard deviation of wheel-speed noise added to each reading.
    pub wheel_speed_noise_radps: f64,
    /// Standard deviation of each tooth edge's time stamp (sensor and
    /// capture jitter): the period error it gives grows with the square of
    /// the wheel speed.
    pub edge_jitter_s: f64,
    /// Standard deviation of coil-current noise.
    pub current_noise_a: f64,
    /// Standard deviation of accelerometer noise.
    pub accel_noise_mps2: f64,
    /// Constant accelerometer offset.
    pub accel_bias_mps2: f64,
}

impl Default for SensorParams {
    fn default() -> Self {
        Self {
            tone_wheel_teeth: 48,
            wheel_speed_noise_radps: 0.05,
            edge_jitter_s: 1e-6,
            current_noise_a: 0.05,
            accel_noise_mps2: 0.05,
            accel_bias_mps2: 0.03,
        }
    }
}

/// Gaussian noise with a given standard deviation (zero gives none).
#[derive(Debug, Clone, Copy)]
pub struct Noise(Option<Normal<f64>>);

impl Noise {
    /// Noise of standard deviation `sigma` (<= 0 or not finite: none).
    pub fn new(sigma: f64) -> Self {
        Self(if sigma > 0.0 && sigma.is_finite() { Normal::new(0.0, sigma).ok() } else { None })
    }

    /// One sample.
    pub fn sample(&self, rng: &mut ChaCha8Rng) -> f64 {
        self.0.map_or(0.0, |n| n.sample(rng))
    }
}

/// A tone wheel with `teeth` teeth read by period measurement: the speed is
/// one tooth pitch divided by the time between the last two edges, held
/// between edges; when the wheel slows so much that the next edge is
/// overdue, the reading falls as pitch / time-since-last-edge (what an ABS
/// ECU does to see a wheel lock without waiting for the edge).
#[derive(Debug, Clone)]
pub struct ToneWheel {
    pitch_rad: f64,
    phase_rad: f64,
    last_edge_s: f64,
    period_s: f64,
}

impl ToneWheel {
    /// A tone wheel turning at `omega_radps` at time 0.
    pub fn new(teeth: u32, omega_radps: f64, rng: &mut ChaCha8Rng) -> Self {
        let pitch_rad = std::f64::consts::TAU / f64::from(teeth.max(1));
        let period_s = if omega_radps > 0.0 { pitch_rad / omega_radps } else { f64::INFINITY };
        let frac: f64 = rng.gen();
        Self { pitch_rad, phase_rad: frac * pitch_rad, last_edge_s: -frac * period_s.min(1.0), period_s }
    }

    /// Advances by `dt_s` at angular speed `omega_radps` (the speed over the
    /// step); `t_s` is the time at the end of the step. Each edge's time
    /// stamp is off by a sample of `jitter` (seconds), kept after the last
    /// edge and no later than the step's end.
    pub fn advance(&mut self, omega_radps: f64, dt_s: f64, t_s: f64, jitter: &Noise, rng: &mut ChaCha8Rng) {
        let omega = omega_radps.max(0.0);
        self.phase_rad += omega * dt_s;
        while self.phase_rad >= self.pitch_rad {
            self.phase_rad -= self.pitch_rad;
            // Time of the edge inside the step, by linear interpolation.
            let exact_s = if omega > 0.0 { t_s - self.phase_rad / omega } else { t_s };
            let edge_s = (exact_s + jitter.sample(rng)).clamp(self.last_edge_s + 1e-7, t_s);
            self.period_s = (edge_s - self.last_edge_s).max(1e-6);
            self.last_edge_s = edge_s;
        }
    }

    /// Speed read at time `t_s`.
    pub fn reading_radps(&self, t_s: f64) -> f64 {
        let since = t_s - self.last_edge_s;
        let period = if since > self.period_s { since } else { self.period_s };
        if period.is_finite() && period > 0.0 {
            self.pitch_rad / period
        } else {
            0.0
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn tone_wheel_reads_steady_speed_and_sees_a_stop() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut tw = ToneWheel::new(48, 50.0, &mut rng);
        let dt = 1e-4;
        let mut t = 0.0;
        for _ in 0..1000 {
            t += dt;
            tw.advance(50.0, dt, t, &Noise::new(0.0), &mut rng);
        }
        assert!((tw.reading_radps(t) - 50.0).abs() < 0.01, "{}", tw.reading_radps(t));
        // Wheel stops: the reading falls without further edges.
        for _ in 0..1000 {
            t += dt;
            tw.advance(0.0, dt, t, &Noise::new(0.0), &mut rng);
        }
        assert!(tw.reading_radps(t) < 1.5, "{}", tw.reading_radps(t));
    }

    #[test]
    fn edge_jitter_grows_with_the_square_of_the_speed() {
        // The spread of the reading for 1 us of edge jitter: about
        // omega^2 sqrt(2) sigma / pitch (0.057 rad/s at 72 rad/s, 100 km/h).
        let spread = |omega: f64| {
            let mut rng = ChaCha8Rng::seed_from_u64(3);
            let jitter = Noise::new(1e-6);
            let mut tw = ToneWheel::new(48, omega, &mut rng);
            let (dt, mut t) = (1e-4, 0.0);
            let mut readings = Vec::new();
            for k in 0..20_000 {
                t += dt;
                tw.advance(omega, dt, t, &jitter, &mut rng);
                if k > 1000 && k % 10 == 0 {
                    readings.push(tw.reading_radps(t));
                }
            }
            let mean = readings.iter().sum::<f64>() / readings.len() as f64;
            (readings.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / readings.len() as f64).sqrt()
        };
        let (slow, fast) = (spread(18.0), spread(72.0));
        let expect_fast = 72.0_f64.powi(2) * 2f64.sqrt() * 1e-6 / (std::f64::consts::TAU / 48.0);
        assert!((fast / expect_fast - 1.0).abs() < 0.15, "{fast} vs {expect_fast}");
        assert!(fast > 10.0 * slow, "{fast} vs {slow}: four times the speed, sixteen times the spread");
    }

    #[test]
    fn quantisation_is_per_tooth_at_low_speed() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        // 1 rad/s on 48 teeth: one edge every 131 ms; reading held between.
        let mut tw = ToneWheel::new(48, 1.0, &mut rng);
        let dt = 1e-4;
        let mut t = 0.0;
        for _ in 0..3000 {
            t += dt;
            tw.advance(1.0, dt, t, &Noise::new(0.0), &mut rng);
        }
        let r = tw.reading_radps(t);
        assert!(r > 0.75 && r <= 1.0 + 1e-6, "{r}");
    }
}
