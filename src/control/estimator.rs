//! Vehicle-speed estimator: a two-state Kalman filter (speed, accelerometer
//! bias) driven by the accelerometer and corrected by the fastest wheel.
//!
//! Under braking every wheel runs slower than the vehicle, and in ABS all
//! four may slip for the whole stop, so while braking the fastest wheel is
//! used only when it is within a gate below the prediction, trusted far less
//! below it than above, and never to learn the accelerometer bias (a
//! consistent slip would otherwise be mistaken for bias). Outside the gate
//! the filter coasts on the accelerometer. The bias is learnt while not
//! braking, when free-rolling wheels give the speed, and from probes: a
//! wheel the controller has released until it rolls free (see
//! [`super::Controller`]) is a trusted measurement, used without the gate.

use nalgebra::{Matrix2, Vector2};
use serde::{Deserialize, Serialize};

/// Vehicle-speed Kalman filter.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EstimatorParams {
    /// Process noise on speed (accelerometer noise), per second.
    pub q_speed: f64,
    /// Process noise on the accelerometer bias, per second.
    pub q_bias: f64,
    /// Variance of a wheel-speed measurement at or above the prediction.
    pub r_wheel_above: f64,
    /// Variance of a wheel-speed measurement below the prediction (braked
    /// wheels run slow, so they are trusted less).
    pub r_wheel_below: f64,
    /// Fixed part of the gate: a fastest wheel further below the prediction
    /// than this (plus the relative part) is slipping and not used.
    pub gate_mps: f64,
    /// Relative part of the gate.
    pub gate_fraction: f64,
    /// Probe for the vehicle speed: when braking has gone this long without
    /// a usable wheel (all slipping), release one rear wheel briefly and use
    /// its free-rolling speed (0 disables probing).
    pub probe_interval_s: f64,
    /// Longest release of a probe.
    pub probe_max_s: f64,
    /// Teeth of the tone wheels the wheel speeds are measured on (0: a
    /// speed sensor without the period measurement's delay). The friction
    /// slope pairs each brake torque with the speed reading of its moment,
    /// one edge period old (docs/models.md 3.3).
    pub tone_wheel_teeth: f64,
}

impl Default for EstimatorParams {
    fn default() -> Self {
        Self {
            q_speed: 0.01,
            q_bias: 0.001,
            r_wheel_above: 0.01,
            r_wheel_below: 1000.0,
            gate_mps: 0.3,
            gate_fraction: 0.02,
            probe_interval_s: 1.5,
            probe_max_s: 0.12,
            tone_wheel_teeth: 48.0,
        }
    }
}

/// The estimator state.
#[derive(Debug, Clone)]
pub struct SpeedEstimator {
    x: Vector2<f64>,
    p: Matrix2<f64>,
    started: bool,
    /// Whether the last step used a wheel-speed measurement.
    pub wheel_used: bool,
    /// How far below the prediction that wheel read, as a share of the
    /// prediction (0 at or above it, or while not braking).
    pub wheel_below_share: f64,
}

impl Default for SpeedEstimator {
    fn default() -> Self {
        Self {
            x: Vector2::zeros(),
            p: Matrix2::from_diagonal(&Vector2::new(1.0, 0.01)),
            started: false,
            wheel_used: false,
            wheel_below_share: 0.0,
        }
    }
}

impl SpeedEstimator {
    /// Estimated vehicle speed.
    pub fn speed_mps(&self) -> f64 {
        self.x[0]
    }

    /// Estimated accelerometer bias.
    pub fn bias_mps2(&self) -> f64 {
        self.x[1]
    }

    /// One step: accelerometer reading and the fastest valid wheel's linear
    /// speed (`None` if no wheel is valid).
    pub fn step(
        &mut self,
        p: &EstimatorParams,
        accel_mps2: f64,
        fastest_wheel_mps: Option<f64>,
        braking: bool,
        probe_mps: Option<f64>,
        dt_s: f64,
    ) -> f64 {
        if !self.started {
            if let Some(z) = fastest_wheel_mps {
                self.x = Vector2::new(z, 0.0);
                self.started = true;
            }
            return self.x[0];
        }
        // Predict: v' = v + (a_meas - b) dt, b' = b.
        let f = Matrix2::new(1.0, -dt_s, 0.0, 1.0);
        self.x = Vector2::new(self.x[0] + (accel_mps2 - self.x[1]) * dt_s, self.x[1]);
        self.p = f * self.p * f.transpose() + Matrix2::from_diagonal(&Vector2::new(p.q_speed * dt_s, p.q_bias * dt_s));
        self.wheel_used = false;
        self.wheel_below_share = 0.0;
        if let Some(z) = probe_mps {
            self.update(z, p.r_wheel_above, true);
            self.wheel_used = true;
        } else if let Some(z) = fastest_wheel_mps {
            let pred = self.x[0];
            let gate = p.gate_mps + p.gate_fraction * pred.abs();
            if !braking || z >= pred - gate {
                let r = if !braking || z >= pred { p.r_wheel_above } else { p.r_wheel_below };
                self.update(z, r, !braking);
                self.wheel_used = true;
                if braking && z < pred {
                    self.wheel_below_share = (pred - z) / pred.max(1e-3);
                }
            }
        }
        self.x[0] = self.x[0].max(0.0);
        self.x[0]
    }

    /// Kalman update with speed measurement `z` of variance `r`; the bias is
    /// corrected only when `learn_bias`.
    fn update(&mut self, z: f64, r: f64, learn_bias: bool) {
        let s = self.p[(0, 0)] + r;
        let k_bias = if learn_bias { self.p[(1, 0)] / s } else { 0.0 };
        let k = Vector2::new(self.p[(0, 0)] / s, k_bias);
        self.x += k * (z - self.x[0]);
        // Joseph form: stays symmetric and positive definite even with the
        // bias gain forced to zero (a suboptimal gain).
        let h = nalgebra::RowVector2::new(1.0, 0.0);
        let a = Matrix2::identity() - k * h;
        self.p = a * self.p * a.transpose() + k * k.transpose() * r;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn coasts_through_slipping_wheels_on_the_accelerometer() {
        let p = EstimatorParams::default();
        let mut e = SpeedEstimator::default();
        let dt = 1e-3;
        let mut v: f64 = 25.0;
        e.step(&p, 0.0, Some(v), false, None, dt);
        for k in 0..3000 {
            let braking = k >= 200;
            let a = if braking { -5.0 } else { 0.0 };
            v += a * dt;
            // After braking starts every wheel runs at 20 % slip.
            let wheel = if braking { 0.8 * v } else { v };
            e.step(&p, a + 0.03, Some(wheel), braking, None, dt);
        }
        assert!((e.speed_mps() - v).abs() < 0.2, "est {} true {v}", e.speed_mps());
    }

    #[test]
    fn a_consistent_small_slip_is_not_taken_for_speed() {
        // ECB braking without ABS: every wheel 4 % slow for 3 s.
        let p = EstimatorParams::default();
        let mut e = SpeedEstimator::default();
        let dt = 1e-3;
        let mut v: f64 = 27.0;
        e.step(&p, 0.0, Some(v), false, None, dt);
        for k in 0..3000 {
            let braking = k >= 200;
            let a = if braking { -7.0 } else { 0.0 };
            v += a * dt;
            e.step(&p, a, Some(if braking { 0.96 * v } else { v }), braking, None, dt);
        }
        let wheel = 0.96 * v;
        assert!((e.speed_mps() - v).abs() < 0.4 * (v - wheel), "est {} true {v} wheel {wheel}", e.speed_mps());
    }

    #[test]
    fn probes_correct_the_drift_of_a_long_abs_stop() {
        // 30 s at 0.5 m/s^2 with every wheel at 20 % slip and a 0.03 m/s^2
        // accelerometer bias; a true-speed probe every 1.5 s.
        let p = EstimatorParams::default();
        let run = |probe: bool| {
            let mut e = SpeedEstimator::default();
            let dt = 1e-3;
            let mut v: f64 = 27.0;
            e.step(&p, 0.0, Some(v), false, None, dt);
            for k in 0..30_000 {
                v -= 0.5 * dt;
                let z = (probe && k % 1500 == 1499).then_some(v);
                e.step(&p, -0.5 + 0.03, Some(0.8 * v), true, z, dt);
            }
            (e.speed_mps() - v).abs()
        };
        let (without, with) = (run(false), run(true));
        assert!(without > 0.5, "the drift this guards against: {without}");
        assert!(with < 0.1, "probed error {with}");
    }

    #[test]
    fn follows_free_rolling_wheels() {
        let p = EstimatorParams::default();
        let mut e = SpeedEstimator::default();
        for k in 0..2000 {
            let v = 20.0 - 0.002 * k as f64;
            e.step(&p, -2.0 + 0.2, Some(v), false, None, 1e-3);
        }
        assert!((e.speed_mps() - 16.0).abs() < 0.1, "{}", e.speed_mps());
        assert!((e.bias_mps2() - 0.2).abs() < 0.1, "bias {}", e.bias_mps2());
    }
}
