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
//!   push = clamp(dmu/dkappa, -slope_limit, slope_limit) - bias
//!   d kappa_th / dt = (climb_gain if push > 0, else gain) push
//!   kappa_th in [min_target, max_target]
//!   slip target = clamp(kappa_th + dither_amplitude sin(2 pi dither_hz t))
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
//! Two additions make it usable off a single surface:
//!
//! - **A probe.** A slip held still gives no slope (the estimator needs the
//!   slip to move), so the target gets a small sine, `dither_amplitude` at
//!   `dither_hz`, the perturbation of classical extremum seeking. It costs
//!   a little friction where the target already sits at the peak (wet
//!   jennite about 1 %) and finds the peak on snow (0.06) and dry
//!   cobblestone (0.40) in the time a stop lasts.
//! - **A restart on a new surface.** When the friction estimate leaves its
//!   0.1 s average by more than `jump_ratio` of it, what the target learned
//!   belongs to the old surface: it restarts from `smc`'s target and
//!   holds for `settle_s` while the estimate settles. Without it a target
//!   learned on dry asphalt was carried onto ice or wet jennite, and on a
//!   washboard the average slope of two surfaces pulled it to its lower
//!   bound (1.35-1.64 of the ideal against `smc`'s 1.03-1.24).
//!
//! Failure modes (docs/models.md section 5): a biased friction observation
//! (a torque map error) biases the slope by as much; a surface that changes
//! faster than the estimate's memory restarts the target on every strip, so
//! that on a washboard the law is `smc` with its fixed target. The target
//! bounds keep a wrong estimate from releasing a wheel (the lower bound) or
//! locking it (the upper).

use super::smc::{diving, gated_entry, scheduled_target, smc_torque_to, Moded, TorqueState};
use super::{AbsParams, WheelState};
use crate::input::Range;
use serde::{Deserialize, Serialize};

/// The documented ranges of this law's calibration (checked at load).
pub const RANGES: &[Range] = &[
    Range::closed("controller.abs.smc_adaptive.gain", 0.0, 10.0, "1/s"),
    Range::closed("controller.abs.smc_adaptive.climb_gain", 0.0, 10.0, "1/s"),
    Range::closed("controller.abs.smc_adaptive.bias", -1.0, 5.0, ""),
    Range::above("controller.abs.smc_adaptive.slope_limit", 0.0, 100.0, ""),
    Range::closed("controller.abs.smc_adaptive.min_target", 0.01, 1.0, ""),
    Range::closed("controller.abs.smc_adaptive.max_target", 0.01, 1.0, ""),
    Range::closed("controller.abs.smc_adaptive.jump_ratio", 0.0, 10.0, ""),
    Range::closed("controller.abs.smc_adaptive.settle_s", 0.0, 10.0, "s"),
    Range::closed("controller.abs.smc_adaptive.dither_amplitude", 0.0, 0.2, ""),
    Range::closed("controller.abs.smc_adaptive.dither_hz", 0.0, 100.0, "Hz"),
];

/// Calibration of `smc-adaptive` (`[controller.abs.smc_adaptive]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SmcAdaptiveParams {
    /// Rate of the target per unit of friction slope, 1/s, while it falls
    /// (the slope below `bias`: at or past the peak).
    pub gain: f64,
    /// The same while it climbs (the slope above `bias`: on the rising
    /// flank, where more slip gives more friction).
    pub climb_gain: f64,
    /// Friction slope the target settles at (just short of the peak).
    pub bias: f64,
    /// The measured slope is clamped to +/- this before it moves the target.
    pub slope_limit: f64,
    /// Lowest target slip.
    pub min_target: f64,
    /// Highest target slip.
    pub max_target: f64,
    /// A change of the friction estimate by more than this fraction of its
    /// 0.1 s average is a new surface: the target restarts from `smc`'s
    /// ([`super::smc::scheduled_target`]; 0 turns this off).
    pub jump_ratio: f64,
    /// After such a jump the target holds for this long while the
    /// friction estimate settles.
    pub settle_s: f64,
    /// Amplitude of the sine added to the slip target, which keeps the slip
    /// moving so that the slope can be measured (0 turns it off).
    pub dither_amplitude: f64,
    /// Its frequency.
    pub dither_hz: f64,
}

impl Default for SmcAdaptiveParams {
    fn default() -> Self {
        Self {
            gain: 0.1,
            climb_gain: 0.2,
            bias: 0.3,
            slope_limit: 2.0,
            min_target: 0.05,
            max_target: 0.45,
            jump_ratio: 0.3,
            settle_s: 0.1,
            dither_amplitude: 0.02,
            dither_hz: 3.0,
        }
    }
}

/// The per-wheel state of `smc-adaptive`: its own slip target.
#[derive(Debug, Clone)]
pub struct Adaptive {
    /// The present slip target (None until the first step).
    target: Option<f64>,
    /// Out of ABS mode this step (set by `follow`): the target is kept.
    idle: bool,
    /// The friction estimate, filtered slower: a jump is a departure from it.
    mu_ref: Option<f64>,
    /// Time left before the target adapts again after a jump.
    settle_s: f64,
    /// Phase of the probing dither, in cycles.
    phase: f64,
    /// Whether the last step found the wheel diving into lock.
    dived: bool,
    /// Whether the target has moved on this surface (until then it is
    /// `smc`'s scheduled target).
    learned: bool,
}

impl Default for Adaptive {
    fn default() -> Self {
        Self { target: None, idle: true, mu_ref: None, settle_s: 0.0, phase: 0.0, dived: false, learned: false }
    }
}

impl Adaptive {
    /// The present slip target, if the law has run.
    pub fn target(&self) -> Option<f64> {
        self.target
    }
}

/// Time constant of the reference a friction jump is measured against.
pub const MU_REF_TAU_S: f64 = 0.1;
/// Floor of that reference in the jump test (ice's friction is 0.05).
const MU_REF_FLOOR: f64 = 0.05;

impl Adaptive {
    /// Whether the friction estimate `mu` has left its slower reference by
    /// more than `jump_ratio` of it (a mu jump, or the next strip of a
    /// washboard); the reference restarts from `mu` when it has, and
    /// follows it with [`MU_REF_TAU_S`] when it has not.
    fn surface_changed(&mut self, c: &SmcAdaptiveParams, mu: f64, dt_s: f64) -> bool {
        let reference = self.mu_ref.unwrap_or(mu);
        let jumped = c.jump_ratio > 0.0 && (mu - reference).abs() > c.jump_ratio * reference.max(MU_REF_FLOOR);
        let k = (dt_s / MU_REF_TAU_S).min(1.0);
        self.mu_ref = Some(if jumped { mu } else { reference + k * (mu - reference) });
        jumped
    }
}

impl TorqueState for Adaptive {
    fn follow(&mut self, _unlimited_nm: f64) {
        self.idle = true;
    }

    fn step(&mut self, p: &AbsParams, w: &WheelState, _unlimited_nm: f64, dt_s: f64) -> f64 {
        let c = &p.smc_adaptive;
        let (lo, hi) = (c.min_target.min(c.max_target), c.max_target.max(c.min_target));
        // Until it has learned anything, the target is `smc`'s.
        let start = scheduled_target(p, w).clamp(lo, hi);
        let mut target = if self.learned { self.target.unwrap_or(start).clamp(lo, hi) } else { start };
        if self.surface_changed(c, w.mu, dt_s) {
            // What was learned about the peak belongs to the old surface.
            target = start;
            self.learned = false;
            self.settle_s = c.settle_s;
        }
        self.settle_s = (self.settle_s - dt_s).max(0.0);
        if !self.idle && self.settle_s <= 0.0 {
            if let Some(slope) = w.peak_slope {
                let push = slope.clamp(-c.slope_limit, c.slope_limit) - c.bias;
                let gain = if push > 0.0 { c.climb_gain } else { c.gain };
                target = (target + dt_s * gain * push).clamp(lo, hi);
                self.learned = true;
            }
        }
        self.idle = false;
        self.target = Some(target);
        // The probe: a slip held still gives no slope to climb on.
        self.phase = (self.phase + dt_s * c.dither_hz).fract();
        let probe = c.dither_amplitude * (std::f64::consts::TAU * self.phase).sin();
        let target = (target + probe).clamp(lo, hi);
        self.dived = diving(p, w, target);
        smc_torque_to(p, w, target)
    }

    fn diving(&self) -> bool {
        self.dived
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
        w.peak_slope = Some(slope);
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
        // after 0.5 s the target has climbed by climb_gain (1 - bias) 0.5.
        let up = run(1.0, 0.3, 500);
        let expect = p.target_slip + c.climb_gain * (1.0 - c.bias) * 0.499;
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
        w.peak_slope = Some(2.0);
        for _ in 0..1000 {
            law.step(&p, &w, 1e-3);
        }
        assert!(!law.active());
        assert_eq!(law.state.target(), Some(p.target_slip));
    }

    #[test]
    fn a_friction_jump_restarts_the_target_from_the_fixed_one_and_holds_it_to_settle() {
        let p = AbsParams::default();
        let c = &p.smc_adaptive;
        let mut law = law();
        let mut w = test_wheel(0.3);
        w.friction_slope = Some(1.0);
        w.peak_slope = Some(1.0);
        for _ in 0..500 {
            law.step(&p, &w, 1e-3);
        }
        let learned = law.state.target().unwrap();
        assert!(learned > p.target_slip + 0.03, "climbed on the rising flank: {learned}");
        // A smaller change than jump_ratio is the same surface.
        w.mu *= 1.0 - 0.5 * c.jump_ratio;
        law.step(&p, &w, 1e-3);
        assert!(law.state.target().unwrap() > learned, "kept and still climbing");
        // The friction halves (onto wet jennite, the next washboard strip).
        w.mu *= 0.5;
        law.step(&p, &w, 1e-3);
        assert_eq!(law.state.target(), Some(p.target_slip), "restarted");
        let settle_steps = (c.settle_s / 1e-3) as usize;
        for _ in 0..settle_steps - 2 {
            law.step(&p, &w, 1e-3);
        }
        assert_eq!(law.state.target(), Some(p.target_slip), "held while the estimate settles");
        for _ in 0..100 {
            law.step(&p, &w, 1e-3);
        }
        assert!(law.state.target().unwrap() > p.target_slip, "adapting again on the new surface");
    }

    #[test]
    fn the_dither_swings_the_command_between_the_targets_either_side() {
        let p = AbsParams::default();
        let c = &p.smc_adaptive;
        let mut law = law();
        // No slope yet: the target stays, only the probe moves the command.
        let w = test_wheel(0.3);
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for _ in 0..(1.0 / c.dither_hz / 1e-3) as usize {
            let nm = law.state.step(&p, &w, 0.0, 1e-3);
            (lo, hi) = (lo.min(nm), hi.max(nm));
        }
        let below = smc_torque_to(&p, &w, p.target_slip - c.dither_amplitude);
        let above = smc_torque_to(&p, &w, p.target_slip + c.dither_amplitude);
        assert!((lo - below).abs() < 0.01 * below.abs().max(1.0), "{lo} vs {below}");
        assert!((hi - above).abs() < 0.01 * above.abs().max(1.0), "{hi} vs {above}");
        assert!(hi - lo > 1.0, "the probe moves the command: {lo}..{hi} N m");
    }
}
