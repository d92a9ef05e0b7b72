//! `smc-adaptive`: `smc` with a slip target that seeks the friction peak.
//!
//! The paper holds every wheel at a fixed kappa_th = 0.2. The peak of the
//! mu-slip curve is at 0.06 on snow, 0.17 on dry asphalt and 0.40 on dry
//! cobblestone, so a fixed target wastes friction on all but a few
//! surfaces. Per wheel, this law moves its own target along the local
//! slope dmu/dkappa that the controller measures (the
//! [`crate::control::observer::SlopeEstimator`]: least squares over the
//! last 30 ms of slip against the friction of the torque balance):
//!
//!   d kappa_th / dt = gain (clamp(dmu/dkappa, -slope_limit, slope_limit) - bias)
//!   kappa_th in [min_target, max_target]
//!
//! This is gradient-ascent extremum seeking. On the rising flank the slope
//! is positive and the target climbs; past the peak it is negative and the
//! target falls back. The bias makes the target settle where the slope is
//! `bias`, just short of the peak, on the stable side: on a flat-topped
//! curve (ice, whose Burckhardt curve never falls) the target drifts down
//! to where the friction starts to drop, instead of wandering up at no gain.
//! The target adapts only in ABS mode, where the slip loop's own motion
//! excites the estimate; it is kept between ABS spells, so that a wheel
//! re-entering on the same surface starts from what it learned, and after
//! a mu jump it follows the new slope.
//!
//! Failure modes (docs/models.md section 5): with no slip motion the slope
//! is unknown and the target stays where it is; a biased friction
//! observation (a torque map error) biases the slope by as much; a surface
//! that changes faster than the estimate's memory (a washboard of 1 m
//! strips at 100 km/h) gives an average slope, and the target hunts between
//! the two peaks. The target bounds keep a wrong estimate from releasing a
//! wheel (the lower bound) or locking it (the upper).

use super::smc::{gated_entry, smc_torque_to, Moded, TorqueState};
use super::{AbsParams, WheelState};
use crate::input::Range;
use serde::{Deserialize, Serialize};

/// The documented ranges of this law's calibration (checked at load).
pub const RANGES: &[Range] = &[
    Range::closed("controller.abs.smc_adaptive.gain", 0.0, 10.0, "1/s"),
    Range::closed("controller.abs.smc_adaptive.bias", -1.0, 5.0, ""),
    Range::above("controller.abs.smc_adaptive.slope_limit", 0.0, 100.0, ""),
    Range::closed("controller.abs.smc_adaptive.min_target", 0.01, 1.0, ""),
    Range::closed("controller.abs.smc_adaptive.max_target", 0.01, 1.0, ""),
];

/// Calibration of `smc-adaptive` (`[controller.abs.smc_adaptive]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SmcAdaptiveParams {
    /// Rate of the target per unit of friction slope, 1/s.
    pub gain: f64,
    /// Friction slope the target settles at (just short of the peak).
    pub bias: f64,
    /// The measured slope is clamped to +/- this before it moves the target.
    pub slope_limit: f64,
    /// Lowest target slip.
    pub min_target: f64,
    /// Highest target slip.
    pub max_target: f64,
}

impl Default for SmcAdaptiveParams {
    fn default() -> Self {
        Self { gain: 0.1, bias: 0.3, slope_limit: 2.0, min_target: 0.05, max_target: 0.45 }
    }
}

/// The per-wheel state of `smc-adaptive`: its own slip target.
#[derive(Debug, Clone)]
pub struct Adaptive {
    /// The present slip target (None until the first step: then `abs.target_slip`).
    target: Option<f64>,
    /// Out of ABS mode this step (set by `follow`): the target is kept.
    idle: bool,
}

impl Default for Adaptive {
    fn default() -> Self {
        Self { target: None, idle: true }
    }
}

impl Adaptive {
    /// The present slip target, if the law has run.
    pub fn target(&self) -> Option<f64> {
        self.target
    }
}

impl TorqueState for Adaptive {
    fn follow(&mut self, _unlimited_nm: f64) {
        self.idle = true;
    }

    fn step(&mut self, p: &AbsParams, w: &WheelState, _unlimited_nm: f64, dt_s: f64) -> f64 {
        let c = &p.smc_adaptive;
        let (lo, hi) = (c.min_target.min(c.max_target), c.max_target.max(c.min_target));
        let mut target = self.target.unwrap_or(p.target_slip).clamp(lo, hi);
        if !self.idle {
            if let Some(slope) = w.friction_slope {
                let push = slope.clamp(-c.slope_limit, c.slope_limit) - c.bias;
                target = (target + dt_s * c.gain * push).clamp(lo, hi);
            }
        }
        self.idle = false;
        self.target = Some(target);
        smc_torque_to(p, w, target)
    }

    fn entry(&self, p: &AbsParams, w: &WheelState, nm: f64, unlimited_nm: f64) -> bool {
        gated_entry(p, w, nm, unlimited_nm)
    }
}

/// The `smc-adaptive` law: [`Adaptive`] inside the ABS-mode detection.
pub fn law() -> Moded<Adaptive> {
    Moded::new(Adaptive::default())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::laws::{test_wheel, SlipLaw};

    fn run(slope: f64, slip: f64, steps: usize) -> f64 {
        let p = AbsParams::default();
        let mut law = law();
        let mut w = test_wheel(slip);
        w.friction_slope = Some(slope);
        for _ in 0..steps {
            law.step(&p, &w, 1e-3);
        }
        assert!(law.active(), "slip {slip} above entry: ABS mode");
        law.state.target().unwrap()
    }

    #[test]
    fn the_target_climbs_on_the_rising_flank_and_falls_past_the_peak() {
        let p = AbsParams::default();
        let c = &p.smc_adaptive;
        // Rising flank (slope 1, an unstable entry needs a slip past 0.25):
        // after 0.5 s the target has climbed by gain (1 - bias) 0.5.
        let up = run(1.0, 0.3, 500);
        let expect = p.target_slip + c.gain * (1.0 - c.bias) * 0.499;
        assert!((up - expect).abs() < 2e-3, "{up} vs {expect}");
        // Past the peak the target falls, down to its lower bound at most.
        let down = run(-1.0, 0.3, 500);
        let expect = p.target_slip - c.gain * (1.0 + c.bias) * 0.499;
        assert!((down - expect).abs() < 2e-3, "{down} vs {expect}");
        assert!(run(-2.0, 0.3, 5000) >= c.min_target - 1e-12);
        assert!(run(2.0, 0.3, 5000) <= c.max_target + 1e-12);
    }

    #[test]
    fn out_of_abs_mode_the_target_is_kept() {
        let p = AbsParams::default();
        let mut law = law();
        let mut w = test_wheel(0.02);
        w.friction_slope = Some(2.0);
        for _ in 0..1000 {
            law.step(&p, &w, 1e-3);
        }
        assert!(!law.active());
        assert_eq!(law.state.target(), Some(p.target_slip));
    }
}
