//! The slip laws (the ABS controllers) and their registry.
//!
//! Every law implements [`SlipLaw`]: one wheel, one step, from a
//! [`WheelState`] to a torque command. The same supervisory controller,
//! speed estimator, friction observer and ECB actuator controller
//! ([`super::Controller`]) serve every law. Adding a law is one file in this
//! folder and its line in [`ControllerKind`] and [`ControllerKind::build`].

pub mod bang_bang;
pub mod none;
pub mod rule_based;
pub mod smc;
pub mod smc_adaptive;
pub mod smc_paper;
pub mod smc_sign;

use crate::input::Range;
use serde::{Deserialize, Serialize};

/// Each law's own calibration ranges (`RANGES` in its file), which the
/// configuration checks at load.
pub const PARAM_RANGES: &[&[Range]] = &[bang_bang::RANGES, rule_based::RANGES, smc_paper::RANGES, smc_adaptive::RANGES];

/// Which slip law runs (the `--controller` values).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum ControllerKind {
    /// Sliding mode with a saturation boundary layer (Anwar & Zheng eq. 13).
    #[default]
    Smc,
    /// No ABS: the driver's torque passes straight through.
    None,
    /// Bang-bang on sign(kappa_th - kappa) through a lag, integrated
    /// (MathWorks sldemo_absbrake).
    BangBang,
    /// Bosch-style phase logic on wheel deceleration and slip thresholds.
    RuleBased,
    /// Sliding mode with sign() instead of SAT (Lee & Park 1999).
    SmcSign,
    /// Eq. (13) as published: fixed alpha, its own eta and phi.
    SmcPaper,
    /// `smc` with a slip target that seeks each wheel's friction peak.
    SmcAdaptive,
}

impl ControllerKind {
    /// The name on the command line, in reports and in the configuration.
    pub fn name(self) -> &'static str {
        match self {
            Self::Smc => "smc",
            Self::None => "none",
            Self::BangBang => "bang-bang",
            Self::RuleBased => "rule-based",
            Self::SmcSign => "smc-sign",
            Self::SmcPaper => "smc-paper",
            Self::SmcAdaptive => "smc-adaptive",
        }
    }

    /// A fresh instance of the law, for one wheel.
    pub fn build(self) -> Box<dyn SlipLaw> {
        match self {
            Self::Smc => Box::new(smc::Smc::default()),
            Self::None => Box::new(none::NoAbs),
            Self::BangBang => Box::new(bang_bang::BangBang::default()),
            Self::RuleBased => Box::new(rule_based::RuleBased::default()),
            Self::SmcSign => Box::new(smc_sign::law()),
            Self::SmcPaper => Box::new(smc_paper::law()),
            Self::SmcAdaptive => Box::new(smc_adaptive::law()),
        }
    }
}

/// One wheel's slip law.
pub trait SlipLaw: std::fmt::Debug + Send {
    /// One step: the torque command for this wheel, 0..driver.
    fn step(&mut self, p: &AbsParams, w: &WheelState, dt_s: f64) -> f64;
    /// Whether the law is modulating the brake (ABS mode), for the duty
    /// frame's flags and the report.
    fn active(&self) -> bool;
    /// Whether the last step found the wheel diving into lock and let its
    /// brake go: on a front wheel, the rear axle's preview of the surface
    /// (`control::preview`). Laws that do not look say no.
    fn diving(&self) -> bool {
        false
    }
    /// The wheel's speed is not valid: the law is bypassed (ABS mode off).
    fn reset(&mut self);
    /// Whether the law ever modulates (false for `none`): the controller's
    /// speed probes are for laws that hold every wheel in slip.
    fn modulates(&self) -> bool {
        true
    }
}

/// Which slip law runs, and the parameters of the laws.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AbsParams {
    /// Which law runs.
    pub kind: ControllerKind,
    /// Target slip kappa_th.
    pub target_slip: f64,
    /// Convergence factor eta, 1/s.
    pub eta: f64,
    /// Boundary-layer width phi.
    pub phi: f64,
    /// Friction slope alpha of the piecewise-linear tire model (eq. 6) used
    /// until an estimate is available.
    pub alpha: f64,
    /// Estimate alpha online from the wheel's torque balance.
    pub estimate_alpha: bool,
    /// Enter ABS mode when the wheel's slip exceeds this.
    pub entry_slip: f64,
    /// Leave ABS mode after the driver asks for less than the ABS torque for this long.
    pub exit_time_s: f64,
    /// No ABS below this estimated vehicle speed.
    pub min_speed_mps: f64,
    /// ABS mode is entered on a slip above `entry_slip` only if the wheel is
    /// unstable: its friction slope is below this (or unknown). A wheel on
    /// the rising flank of its curve (cobblestone's peak is at 0.4) is left
    /// to the driver; above `entry_slip_hard` ABS engages whatever the slope.
    pub stable_slope: f64,
    /// Slip above which ABS mode is entered whatever the friction slope.
    pub entry_slip_hard: f64,
    /// Lead of the slip `smc` acts on: it sees the slip this far ahead,
    /// `kappa + slip_lead_s dkappa/dt`, which makes up for the ECB coil's
    /// lag and the current loop (see `smc::lead_slip`). Zero: the present
    /// slip, as in the paper.
    pub slip_lead_s: f64,
    /// Proportional reaching gain outside the boundary layer, 1/s: on a
    /// rig with wheel speeds every millisecond `smc` and `smc-adaptive`
    /// reach the surface at
    /// `dS/dt = -eta SAT(S / phi) - reach_gain (S - phi SAT(S / phi))`;
    /// on a slower rig, and with 0 here, at the paper's constant rate (see
    /// `smc::reaching`).
    pub reach_gain: f64,
    /// `smc` and `smc-adaptive` let a wheel's brake go while its slip is
    /// past the target and the slip `slip_lead_s` ahead is past it by more
    /// than `phi` plus this: the wheel is diving into lock (`smc::diving`),
    /// and a front wheel's dive caps its rear wheel's command a wheelbase
    /// later (`control::preview`).
    pub dive_margin: f64,
    /// `smc`'s slip target on snow-like surfaces: where the wheel's and
    /// the vehicle's friction estimates are within `low_mu_min..low_mu_max`,
    /// `smc` holds this slip instead of `target_slip`, blended over
    /// `low_mu_ramp` at each edge (`smc::scheduled_target`; docs/models.md
    /// 3.4, "The slip target on snow"). Set it to `target_slip` for the
    /// paper's fixed target.
    pub low_mu_target_slip: f64,
    /// Lowest friction estimate of that band (below it, ice: `target_slip`).
    pub low_mu_min: f64,
    /// Highest friction estimate of that band (at least `low_mu_min`).
    pub low_mu_max: f64,
    /// Width of the blend at each edge of the band.
    pub low_mu_ramp: f64,
    /// How many standard deviations of the slip's measured noise
    /// (`WheelState::slip_noise`) `smc` and `smc-adaptive` keep between
    /// the slip they hold and a threshold that lets the brake go: the dive
    /// release fires that much later, and the snow target is at least
    /// this many sigmas (docs/models.md 3.4, "Heavy wheel-speed noise").
    /// 0 turns it off.
    pub noise_margin: f64,
    /// Calibration of `bang-bang`.
    pub bang_bang: bang_bang::BangBangParams,
    /// Calibration of `rule-based`.
    pub rule_based: rule_based::RuleBasedParams,
    /// Calibration of `smc-paper`.
    pub smc_paper: smc_paper::SmcPaperParams,
    /// Calibration of `smc-adaptive`.
    pub smc_adaptive: smc_adaptive::SmcAdaptiveParams,
}

impl Default for AbsParams {
    fn default() -> Self {
        Self {
            kind: ControllerKind::Smc,
            target_slip: 0.2,
            eta: 3.0,
            phi: 0.1,
            alpha: 2.5,
            estimate_alpha: true,
            entry_slip: 0.12,
            exit_time_s: 0.15,
            min_speed_mps: 2.0,
            stable_slope: 0.5,
            entry_slip_hard: 0.25,
            slip_lead_s: 0.02,
            reach_gain: 30.0,
            dive_margin: 0.05,
            low_mu_target_slip: 0.08,
            low_mu_min: 0.14,
            low_mu_max: 0.26,
            low_mu_ramp: 0.06,
            noise_margin: 2.0,
            bang_bang: bang_bang::BangBangParams::default(),
            rule_based: rule_based::RuleBasedParams::default(),
            smc_paper: smc_paper::SmcPaperParams::default(),
            smc_adaptive: smc_adaptive::SmcAdaptiveParams::default(),
        }
    }
}

impl AbsParams {
    /// The lowest slip target the law holds a wheel at on purpose: the
    /// fixed `target_slip`, or `smc-adaptive`'s lower bound. The score's
    /// release rule (a brake let go with the slip below half the target)
    /// and slip error take it as the target.
    pub fn lowest_target_slip(&self) -> f64 {
        match self.kind {
            ControllerKind::SmcAdaptive => self.target_slip.min(self.smc_adaptive.min_target),
            _ => self.target_slip,
        }
    }
}

/// What a slip law sees of one wheel in one step: the terms of eq. (13)
/// and the two torques ABS works between.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WheelState {
    /// Wheel radius R.
    pub radius_m: f64,
    /// Wheel spin inertia Iw_i.
    pub inertia_kgm2: f64,
    /// Vehicle mass M.
    pub mass_kg: f64,
    /// Vehicle speed Vx (estimated).
    pub speed_mps: f64,
    /// Wheel speed w_i.
    pub omega_radps: f64,
    /// Slip kappa_i.
    pub slip: f64,
    /// Normal load Fz_i.
    pub normal_load_n: f64,
    /// Friction coefficient alpha_i min(kappa_i, kappa_th) of this wheel
    /// (see [`crate::control::observer::piecewise_mu`]; with an estimated alpha, the observed friction).
    pub mu: f64,
    /// sum_j mu_j Fz_j over all four wheels.
    pub total_tire_force_n: f64,
    /// Friction of the piecewise-linear model with the configured slope
    /// alpha (eq. 6), whatever `estimate_alpha` says: for laws that use the
    /// paper's fixed alpha.
    pub mu_piecewise: f64,
    /// sum_j alpha kappa_j Fz_j with the configured alpha (eq. 6).
    pub total_piecewise_force_n: f64,
    /// Filtered wheel angular acceleration (negative while the wheel slows).
    pub wheel_accel_radps2: f64,
    /// Local slope dmu/dslip of the wheel's friction curve over the last
    /// tens of milliseconds (`None` while the slip has not moved enough).
    pub friction_slope: Option<f64>,
    /// The same slope with each brake torque paired with the wheel-speed
    /// reading of its moment (a tone wheel's reading is one edge period
    /// old: `FrictionObserver::slope_mu`): what `smc-adaptive`'s target
    /// follows. The ABS-mode entry keeps [`Self::friction_slope`].
    pub peak_slope: Option<f64>,
    /// The driver's torque for this wheel (supervisory controller).
    pub driver_nm: f64,
    /// The most the ECB can give at this wheel speed (torque map).
    pub available_nm: f64,
    /// The wheel-speed message's cycle, s: how old the slip can be.
    pub speed_cycle_s: f64,
    /// Standard deviation of the slip's noise at this speed, from the
    /// wheel-speed reading's measured noise
    /// ([`crate::control::noise::SpeedNoise`]).
    pub slip_noise: f64,
    /// The wheel's acceleration over its last tone-wheel edge interval,
    /// unfiltered, and its standard deviation from the reading noise,
    /// rad/s^2 (`None` on a rig slower than the control step, or while a
    /// held reading is in the span;
    /// [`crate::control::noise::SpeedNoise::raw_accel_radps2`]).
    pub raw_wheel_accel: Option<(f64, f64)>,
}

/// A wheel at 20 m/s with this slip, for the laws' unit tests: fixed
/// friction estimate (as the observer's slow filter holds it), the fixed-
/// alpha terms of eq. (6) with alpha = 2.5, no acceleration.
#[cfg(test)]
pub(crate) fn test_wheel(slip: f64) -> WheelState {
    WheelState {
        radius_m: 0.385,
        inertia_kgm2: 2.8,
        mass_kg: 2337.0,
        speed_mps: 20.0,
        omega_radps: 20.0 * (1.0 - slip) / 0.385,
        slip,
        normal_load_n: 7500.0,
        mu: 0.5,
        total_tire_force_n: 11000.0,
        mu_piecewise: super::observer::piecewise_mu(2.5, slip, 0.2),
        total_piecewise_force_n: 11000.0,
        wheel_accel_radps2: 0.0,
        friction_slope: None,
        peak_slope: None,
        driver_nm: 3000.0,
        available_nm: 5000.0,
        speed_cycle_s: 1e-3,
        slip_noise: 0.0,
        raw_wheel_accel: None,
    }
}
