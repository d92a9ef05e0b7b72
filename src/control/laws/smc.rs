//! Sliding-mode ABS, Anwar & Zheng (2007) eqs. (8)-(13), with the SAT
//! boundary layer, and the ABS-mode detection around it.
//!
//! Surface S = kappa_th - kappa, reaching law dS/dt = -eta SAT(S / phi),
//! which gives the wheel torque of eq. (13):
//!
//!   Tb_i = R mu_i Fz_i + (Iw_i w_i / (Vx M)) sum_j mu_j Fz_j
//!        + eta (Iw_i / R) Vx SAT((kappa_th - kappa_i) / phi)
//!
//! with mu_i = alpha_i min(kappa_i, kappa_th), the piecewise-linear tire of
//! eq. (6). alpha_i is the configured value, or (by default) estimated
//! online from the wheel's own torque balance (see
//! [`crate::control::observer::FrictionObserver`]) as
//! alpha_i = mu_obs / min(kappa_i, kappa_th), so that the friction term is
//! the observed friction itself. With the estimate filtered slower than the
//! slip loop, the law gains integral action: the equivalent torque follows
//! what the tire carries and the SAT term moves it toward the surface.

use super::{AbsParams, SlipLaw, WheelState};

/// SAT(x): x inside the boundary layer |x| <= 1, sign(x) outside.
pub fn sat(x: f64) -> f64 {
    x.clamp(-1.0, 1.0)
}

/// sign(x), with sign(0) = 0 (the switching function of Lee & Park 1999).
pub fn sign(x: f64) -> f64 {
    if x > 0.0 {
        1.0
    } else if x < 0.0 {
        -1.0
    } else {
        0.0
    }
}

/// The friction terms eq. (13) is evaluated with: the wheel's own mu_i and
/// sum_j mu_j Fz_j (estimated, or the paper's fixed alpha).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Friction {
    /// mu_i of this wheel.
    pub mu: f64,
    /// sum_j mu_j Fz_j over all four wheels.
    pub total_force_n: f64,
}

/// Eq. (13) with a given switching term (SAT(S / phi), or sign(S)) and
/// convergence factor eta. Not clamped (the caller limits it to 0..driver).
pub fn eq13_torque_nm(i: &WheelState, f: Friction, eta_per_s: f64, switching: f64) -> f64 {
    let vx = i.speed_mps.max(0.1);
    i.radius_m * f.mu * i.normal_load_n
        + i.inertia_kgm2 * i.omega_radps / (vx * i.mass_kg) * f.total_force_n
        + eta_per_s * i.inertia_kgm2 / i.radius_m * vx * switching
}

/// The slip `lead_s` ahead: `kappa + lead_s dkappa/dt`, with
/// `dkappa/dt = (-R dw/dt - (1 - kappa) a) / Vx` from the filtered wheel
/// acceleration and the deceleration `a` the friction estimate gives
/// (`sum_j mu_j Fz_j / M`), so that a wheel held at constant slip has none.
///
/// Eq. (13) treats the torque as the input; on this plant it reaches the
/// wheel through the coil's L/R lag and a current loop, some 20-30 ms. A
/// wheel running into lock on ice gains 0.3 in slip in that time: seen at
/// the present slip, the release comes too late. The lead is a first-order
/// prediction over that lag (the sliding surface becomes
/// `kappa_th - kappa - lead dkappa/dt`, which also damps the slip loop).
///
/// Below [`LEAD_FULL_SPEED_MPS`] the lead fades out, to none at half that
/// speed: the tone wheels' edges grow sparse (one every 10 ms per wheel at
/// 5 m/s, 20 ms at 2.5 m/s) and the differentiated speed is mostly their
/// quantisation.
pub fn lead_slip(i: &WheelState, lead_s: f64) -> f64 {
    let fade = (2.0 * i.speed_mps / LEAD_FULL_SPEED_MPS - 1.0).clamp(0.0, 1.0);
    let lead_s = lead_s * fade;
    if lead_s <= 0.0 {
        return i.slip;
    }
    let vx = i.speed_mps.max(1.0);
    let decel = i.total_tire_force_n / i.mass_kg.max(1.0);
    let rate = (-i.radius_m * i.wheel_accel_radps2 - (1.0 - i.slip) * decel) / vx;
    i.slip + lead_s * rate
}

/// [`lead_slip`] on the wheel's unfiltered acceleration over its last
/// tone-wheel edge interval ([`WheelState::raw_wheel_accel`]) in place of
/// the observer's filtered one, and that lead's standard deviation from the
/// reading noise; `None` without such an acceleration. The filtered
/// acceleration is some 16 ms old (two 8 ms filters): a front wheel
/// running from dry asphalt onto ice loses 3 % of slip per millisecond,
/// and the dive release waited those milliseconds with the full brake on.
pub fn raw_lead_slip(i: &WheelState, lead_s: f64) -> Option<(f64, f64)> {
    let (accel, sigma) = i.raw_wheel_accel?;
    let fade = (2.0 * i.speed_mps / LEAD_FULL_SPEED_MPS - 1.0).clamp(0.0, 1.0);
    let lead_s = lead_s * fade;
    if lead_s <= 0.0 {
        return None;
    }
    let vx = i.speed_mps.max(1.0);
    let decel = i.total_tire_force_n / i.mass_kg.max(1.0);
    let rate = (-i.radius_m * accel - (1.0 - i.slip) * decel) / vx;
    Some((i.slip + lead_s * rate, lead_s * i.radius_m * sigma / vx))
}

/// Speed above which [`lead_slip`] leads by the full `slip_lead_s`.
pub const LEAD_FULL_SPEED_MPS: f64 = 5.0;

/// Eq. (13): the brake torque that makes the slip reach and stay on the
/// sliding surface, on the slip `slip_lead_s` ahead ([`lead_slip`]). Not
/// clamped (the caller limits it to 0..driver).
pub fn smc_torque(p: &AbsParams, i: &WheelState) -> f64 {
    smc_torque_to(p, i, scheduled_target(p, i))
}

/// `smc`'s slip target: `target_slip`, and `low_mu_target_slip` where
/// both the wheel's friction estimate and the vehicle's (`sum_j mu_j Fz_j`
/// over its weight) are within the band `low_mu_min..low_mu_max`, blended
/// linearly over `low_mu_ramp` outside each edge (docs/models.md 3.4, "The
/// slip target on snow").
///
/// A fixed target of 0.2 wastes 4 % of the friction on snow, whose
/// Burckhardt curve peaks at 0.06 (mu 0.182 at 0.2 against 0.190), and
/// `smc` stopped 1.04-1.05 of the ideal there, behind `rule-based` at
/// 130 km/h. Below the band is ice, whose curve is flat above a slip of
/// 0.02: a lower target buys it no friction, and measured, it cost (ice at
/// 50 km/h 1.007 of the ideal at 0.08, against 1.002 at 0.2). Both
/// estimates must agree because on a washboard of ice and dry asphalt a
/// wheel's estimate crosses the band at every strip, and the vehicle's
/// sits in it as the mean of the two surfaces: with the wheel's alone the
/// 1 m washboard at 50 km/h stopped at 1.288 of the ideal against 1.268,
/// and wet jennite at 50 km/h with a torque map 20 % low (read as 0.4)
/// at 1.036 against 1.026. The snow target is never within `noise_margin`
/// standard deviations of the slip's measured noise (`slip_noise`) of zero
/// slip, nor above `target_slip`.
pub fn scheduled_target(p: &AbsParams, w: &WheelState) -> f64 {
    let vehicle_mu = w.total_tire_force_n / (w.mass_kg * crate::G_MPS2).max(1.0);
    let k = band_weight(p, w.mu).min(band_weight(p, vehicle_mu));
    // Never closer to zero slip than the noise allows: at 30 times the
    // default wheel-speed noise a slip of 0.08 is within it at low speed.
    let low = p.low_mu_target_slip.max(p.noise_margin * w.slip_noise).min(p.target_slip.max(p.low_mu_target_slip));
    p.target_slip + k * (low - p.target_slip)
}

/// 1 within `low_mu_min..low_mu_max`, 0 beyond `low_mu_ramp` outside it,
/// linear between.
fn band_weight(p: &AbsParams, mu: f64) -> f64 {
    let ramp = p.low_mu_ramp.max(1e-9);
    let rise = ((mu - (p.low_mu_min - ramp)) / ramp).clamp(0.0, 1.0);
    let fall = (((p.low_mu_max + ramp) - mu) / ramp).clamp(0.0, 1.0);
    rise.min(fall)
}

/// [`smc_torque`] toward the slip target `target_slip` (`smc-adaptive`'s own).
pub fn smc_torque_to(p: &AbsParams, i: &WheelState, target_slip: f64) -> f64 {
    let lead = lead_slip(i, p.slip_lead_s);
    if dives(p, i, lead, target_slip) {
        return 0.0;
    }
    let s = target_slip - lead;
    let f = Friction { mu: i.mu, total_force_n: i.total_tire_force_n };
    let switching = reaching(p, i.speed_cycle_s, s);
    eq13_torque_nm(i, f, p.eta, switching)
}

/// Whether the wheel is diving into lock: its slip is past `target_slip`
/// and the slip `slip_lead_s` ahead is past it by more than `phi` plus
/// `dive_margin`, or the slip [`raw_lead_slip`] finds ahead is (see
/// `dives` for both). Eq. (13) still holds the old surface's friction then
/// (the friction estimate follows the torque balance through some 30 ms
/// of filters), and on a jump from dry asphalt to ice it asked for 2000
/// N m for 11 ms while the wheel lost half its speed: `smc` and
/// `smc-adaptive` command no torque while a wheel dives, and a front
/// wheel's dive is the rear axle's preview (docs/models.md 3.5).
pub fn diving(p: &AbsParams, i: &WheelState, target_slip: f64) -> bool {
    dives(p, i, lead_slip(i, p.slip_lead_s), target_slip)
}

/// [`diving`] with the lead already worked out. The slip's measured noise
/// (`slip_noise`) puts the threshold `noise_margin` standard deviations
/// further out, so that noise alone does not let the brake go. The same
/// test on [`raw_lead_slip`] adds that many of the raw lead's own sigmas,
/// and needs the slip only past the entry slip: a wheel that has just run
/// onto ice is past the target a few milliseconds later.
fn dives(p: &AbsParams, i: &WheelState, lead: f64, target_slip: f64) -> bool {
    let beyond = p.phi + p.dive_margin + p.noise_margin * i.slip_noise;
    if i.slip > target_slip && lead - target_slip > beyond {
        return true;
    }
    raw_dives(p, i, target_slip)
}

/// The [`raw_lead_slip`] half of [`dives`]: the slip past the entry slip
/// and the raw lead past the target by the dive threshold plus
/// `noise_margin` of its own sigmas.
fn raw_dives(p: &AbsParams, i: &WheelState, target_slip: f64) -> bool {
    let beyond = p.phi + p.dive_margin + p.noise_margin * i.slip_noise;
    i.slip > target_slip.min(p.entry_slip)
        && raw_lead_slip(i, p.slip_lead_s)
            .is_some_and(|(raw, sigma)| raw - target_slip > beyond + p.noise_margin * sigma)
}

/// The switching term of `smc` for the surface value `s`, in units of
/// `eta`: SAT(S / phi) inside the boundary layer, and outside it the
/// same plus `k / eta` times the distance beyond the layer
/// (`S - phi SAT(S / phi)`), so that the reaching rate is
/// `eta + k (|S| - phi)` (an exponential reaching law, Gao & Hung 1993,
/// confined to outside the layer: inside it the law is the paper's).
///
/// k is `reach_gain` on a rig that sends its wheel speeds every
/// millisecond (up to [`REACH_CYCLE_S`]), and 0 on a slower one, where
/// the slip the term acts on is held for up to a whole cycle: at 5-20 ms
/// it moved the ice stops of `--set sensor-cycles` both ways (a 0.06 s
/// lock became 2.0 s, a 0.06 s release 0.88 s), even scaled down by the
/// cycle, so a slower rig keeps the paper's constant-rate reaching
/// (docs/models.md 3.4).
pub fn reaching(p: &AbsParams, speed_cycle_s: f64, s: f64) -> f64 {
    let inside = sat(s / p.phi);
    if p.eta <= 0.0 {
        return inside;
    }
    let k = if speed_cycle_s <= REACH_CYCLE_S { p.reach_gain } else { 0.0 };
    inside + k / p.eta * (s - p.phi * inside)
}

/// Wheel-speed cycle up to which [`reaching`] applies `reach_gain` (a
/// 1 ms rig, with room for a timer that rounds its cycle up).
pub const REACH_CYCLE_S: f64 = 1.5e-3;

/// Per-wheel ABS mode detection.
///
/// - Entry: braking, estimated speed above `min_speed_mps`, the slip above
///   `entry_slip`, and eq. (13) asking for less than the wheel would get
///   without ABS (so that entry and exit agree on what "limiting" means).
/// - In ABS mode the command is min(driver, eq. 13): ABS never brakes
///   harder than the driver asks.
/// - Exit: for `exit_time_s` the ABS torque has been at or above what the
///   wheel would get without ABS, min(driver, ECB maximum at this wheel
///   speed): ABS is limiting nothing (the wheel can take all the driver
///   asks, or the ECB is saturated, as at low speed where its torque
///   fades). Also when the pedal is released or the speed falls below
///   `min_speed_mps`.
#[derive(Debug, Clone, Default)]
pub struct AbsMode {
    /// Whether ABS mode is on.
    pub active: bool,
    below_for_s: f64,
}

impl AbsMode {
    /// One step: returns the torque command. `available_nm` is the ECB's
    /// maximum at the present wheel speed.
    #[allow(clippy::too_many_arguments)] // one scalar per signal of the mode rule
    pub fn step(
        &mut self,
        p: &AbsParams,
        driver_nm: f64,
        available_nm: f64,
        smc_nm: f64,
        slip: f64,
        speed_mps: f64,
        dt_s: f64,
    ) -> f64 {
        let entry = slip > p.entry_slip && smc_nm < driver_nm.min(available_nm);
        self.step_with_entry(p, driver_nm, available_nm, smc_nm, entry, speed_mps, dt_s)
    }

    /// [`AbsMode::step`] with the law's own entry condition `entry` (in
    /// place of "slip above `entry_slip` and the law asks for less than the
    /// wheel would get"); braking and the speed floor still apply, and so
    /// do the exit rules and the clamp to 0..driver.
    #[allow(clippy::too_many_arguments)] // one scalar per signal of the mode rule
    pub fn step_with_entry(
        &mut self,
        p: &AbsParams,
        driver_nm: f64,
        available_nm: f64,
        law_nm: f64,
        entry: bool,
        speed_mps: f64,
        dt_s: f64,
    ) -> f64 {
        let braking = driver_nm > 1.0;
        let unlimited_nm = driver_nm.min(available_nm);
        if !self.active {
            if braking && speed_mps > p.min_speed_mps && entry {
                self.active = true;
                self.below_for_s = 0.0;
            }
        } else {
            if unlimited_nm <= law_nm {
                self.below_for_s += dt_s;
            } else {
                self.below_for_s = 0.0;
            }
            if !braking || speed_mps < p.min_speed_mps || self.below_for_s >= p.exit_time_s {
                self.active = false;
            }
        }
        if self.active {
            law_nm.clamp(0.0, driver_nm)
        } else {
            driver_nm
        }
    }
}

/// What a law keeps between steps besides its ABS mode, and how it turns a
/// [`WheelState`] into a torque command. [`Moded`] runs it inside the
/// ABS-mode detection.
pub trait TorqueState: std::fmt::Debug + Send {
    /// Outside ABS mode: follow what the wheel gets without ABS, so that
    /// the law starts from there on entry.
    fn follow(&mut self, unlimited_nm: f64);
    /// One step: the torque command. `unlimited_nm` is what the wheel
    /// would get without ABS, min(driver, ECB maximum).
    fn step(&mut self, p: &AbsParams, w: &WheelState, unlimited_nm: f64, dt_s: f64) -> f64;
    /// The ABS-mode entry condition for this step's command `nm`: by
    /// default the slip is above `entry_slip` and the law asks for less
    /// than the wheel would get.
    fn entry(&self, p: &AbsParams, w: &WheelState, nm: f64, unlimited_nm: f64) -> bool {
        w.slip > p.entry_slip && nm < unlimited_nm
    }
    /// Whether the last step found the wheel diving into lock (and let its
    /// brake go); laws that do not look say no.
    fn diving(&self) -> bool {
        false
    }
}

/// A law's torque state inside the ABS-mode detection ([`AbsMode`]).
#[derive(Debug, Clone, Default)]
pub struct Moded<S> {
    /// The law's own state.
    pub state: S,
    mode: AbsMode,
}

impl<S> Moded<S> {
    /// The law with this state, out of ABS mode.
    pub fn new(state: S) -> Self {
        Self { state, mode: AbsMode::default() }
    }
}

impl<S: TorqueState> SlipLaw for Moded<S> {
    fn step(&mut self, p: &AbsParams, w: &WheelState, dt_s: f64) -> f64 {
        let unlimited_nm = w.driver_nm.min(w.available_nm).max(0.0);
        if !self.mode.active {
            self.state.follow(unlimited_nm);
        }
        let nm = self.state.step(p, w, unlimited_nm, dt_s);
        let entry = self.state.entry(p, w, nm, unlimited_nm);
        let cmd = self.mode.step_with_entry(p, w.driver_nm, w.available_nm, nm, entry, w.speed_mps, dt_s);
        if !self.mode.active {
            self.state.follow(unlimited_nm);
        }
        cmd
    }

    fn active(&self) -> bool {
        self.mode.active
    }

    fn reset(&mut self) {
        self.mode.active = false;
    }

    fn diving(&self) -> bool {
        self.mode.active && self.state.diving()
    }
}

/// A torque law of the eq. (13) family (not clamped; the mode clamps it to
/// 0..driver).
pub type TorqueLaw = fn(&AbsParams, &WheelState) -> f64;

/// An eq. (13) law: stateless, a torque function of the present step.
#[derive(Debug, Clone, Copy)]
pub struct Eq13 {
    /// The torque function.
    pub torque: TorqueLaw,
    /// Enter ABS mode below `entry_slip_hard` only on an unstable wheel
    /// (see [`AbsParams::stable_slope`]); `smc` does, the published laws
    /// enter on slip alone.
    pub gated_entry: bool,
    /// The torque releases a wheel that dives into lock ([`diving`], at
    /// `target_slip`); `smc`'s does, the published laws' do not.
    pub dives: bool,
    /// Whether the last step found the wheel diving.
    dived: bool,
}

impl TorqueState for Eq13 {
    fn follow(&mut self, _unlimited_nm: f64) {}

    fn step(&mut self, p: &AbsParams, w: &WheelState, _unlimited_nm: f64, _dt_s: f64) -> f64 {
        self.dived = self.dives && diving(p, w, scheduled_target(p, w));
        (self.torque)(p, w)
    }

    fn diving(&self) -> bool {
        self.dived
    }

    fn entry(&self, p: &AbsParams, w: &WheelState, nm: f64, unlimited_nm: f64) -> bool {
        if !self.gated_entry {
            return w.slip > p.entry_slip && nm < unlimited_nm;
        }
        gated_entry(p, w, nm, unlimited_nm)
    }
}

/// The ABS-mode entry of `smc` and `smc-adaptive`: the slip above
/// `entry_slip`, and either the slip [`lead_slip`] ahead above
/// `entry_slip_hard` or the wheel unstable (its friction slope below
/// `stable_slope`, or unknown); and the law asking for less than the wheel
/// would get.
pub fn gated_entry(p: &AbsParams, w: &WheelState, nm: f64, unlimited_nm: f64) -> bool {
    let unstable = w.friction_slope.is_some_and(|s| s < p.stable_slope);
    // A wheel running into lock is seen ahead by the lead, but a slip
    // that is still small never enters on the prediction alone.
    let ahead = lead_slip(w, p.slip_lead_s).max(w.slip);
    // The unfiltered lead enters only on a dive: against the lower entry
    // threshold its noise entered ABS early at 30 km/h with 20 times the
    // wheel-speed noise (dry asphalt 1.070 of the ideal against 1.053).
    let dive = raw_dives(p, w, scheduled_target(p, w));
    let slipping = w.slip > p.entry_slip && (ahead > p.entry_slip_hard || unstable || dive);
    slipping && nm < unlimited_nm
}

/// An eq. (13) law inside the ABS-mode detection: `smc` (the default, with
/// [`smc_torque`]); `smc-sign` and `smc-paper` with their own torque.
pub type Smc = Moded<Eq13>;

impl Smc {
    /// A published law with this torque, entering ABS mode on slip alone.
    pub fn with(torque: TorqueLaw) -> Self {
        Self::new(Eq13 { torque, gated_entry: false, dives: false, dived: false })
    }
}

impl Default for Eq13 {
    /// The `smc` law.
    fn default() -> Self {
        Self { torque: smc_torque, gated_entry: true, dives: true, dived: false }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::laws::test_wheel as inputs;

    #[test]
    fn the_target_drops_on_snow_and_stays_on_dry_asphalt_ice_and_one_snowy_wheel() {
        let p = AbsParams::default();
        // Wheel and vehicle friction estimates of one surface.
        let on = |mu: f64, vehicle_mu: f64| {
            let mut w = inputs(0.1);
            w.mu = mu;
            w.total_tire_force_n = vehicle_mu * w.mass_kg * crate::G_MPS2;
            scheduled_target(&p, &w)
        };
        assert_eq!(on(1.1, 1.1), p.target_slip, "dry asphalt");
        assert_eq!(on(0.5, 0.5), p.target_slip, "wet jennite, whose peak is at 0.2");
        assert_eq!(on(0.05, 0.05), p.target_slip, "ice, flat above 0.02");
        assert_eq!(on(0.18, 0.18), p.low_mu_target_slip, "snow, peak at 0.06");
        assert_eq!(on(0.18, 0.9), p.target_slip, "a snowy wheel on a dry road: a washboard's crossing");
        // Halfway up the ramp below the band: halfway between the targets.
        let half = on(p.low_mu_min - p.low_mu_ramp / 2.0, 0.18);
        assert!((half - (p.target_slip + p.low_mu_target_slip) / 2.0).abs() < 1e-9, "{half}");
        // The paper's fixed target when asked.
        let fixed = AbsParams { low_mu_target_slip: p.target_slip, ..p.clone() };
        let mut w = inputs(0.1);
        (w.mu, w.total_tire_force_n) = (0.18, 0.18 * w.mass_kg * crate::G_MPS2);
        assert_eq!(scheduled_target(&fixed, &w), p.target_slip);
    }

    #[test]
    fn sat_is_linear_inside_and_sign_outside() {
        assert_eq!(sat(0.3), 0.3);
        assert_eq!(sat(-0.7), -0.7);
        assert_eq!(sat(4.0), 1.0);
        assert_eq!(sat(-4.0), -1.0);
    }

    #[test]
    fn eq13_brakes_harder_below_target_and_softer_above() {
        // Eq. (13) on the present slip (no lead), reaching as published,
        // and no dive release (which would let the deep slips go).
        let p = AbsParams { slip_lead_s: 0.0, reach_gain: 0.0, dive_margin: 1.0, ..AbsParams::default() };
        let at = |slip| smc_torque(&p, &inputs(slip));
        let on = at(p.target_slip);
        // On the surface the SAT term is zero: only the equivalent torque.
        let i = inputs(p.target_slip);
        let eq = i.radius_m * 0.5 * 7500.0 + i.inertia_kgm2 * i.omega_radps / (20.0 * 2337.0) * 11000.0;
        assert!((on - eq).abs() < 1e-9);
        assert!(at(0.1) > on, "below target slip the torque rises");
        assert!(at(0.3) < on, "above target slip the torque falls");
        // Outside the boundary layer the correction saturates at eta Iw Vx / R.
        let full = p.eta * 2.8 / 0.385 * 20.0;
        let deep_above = smc_torque(&p, &inputs(0.9));
        let i9 = inputs(0.9);
        let eq9 = 0.385 * 0.5 * 7500.0 + 2.8 * i9.omega_radps / (20.0 * 2337.0) * 11000.0;
        assert!((deep_above - (eq9 - full)).abs() < 1e-9);
        // Inside it the correction is proportional to S / phi.
        let half = inputs(p.target_slip - 0.5 * p.phi);
        let eqh = 0.385 * 0.5 * 7500.0 + 2.8 * half.omega_radps / (20.0 * 2337.0) * 11000.0;
        assert!((smc_torque(&p, &half) - (eqh + 0.5 * full)).abs() < 1e-9);
    }

    #[test]
    fn reaching_is_the_papers_inside_the_layer_and_faster_outside() {
        let p = AbsParams::default();
        assert!(p.reach_gain > 0.0);
        let paper = AbsParams { reach_gain: 0.0, ..p.clone() };
        // Inside the boundary layer: SAT(S / phi), as in eq. (13).
        for s in [-p.phi, -0.05, 0.0, 0.03, p.phi] {
            assert!((reaching(&p, 1e-3, s) - sat(s / p.phi)).abs() < 1e-12, "{s}");
        }
        // Continuous at the layer's edges, and outside it the rate is
        // eta + reach_gain (|S| - phi).
        assert!((reaching(&p, 1e-3, -p.phi - 1e-9) - (-1.0)).abs() < 1e-6);
        let deep = -0.5;
        let rate = p.eta * reaching(&p, 1e-3, deep);
        assert!((rate - (-(p.eta + p.reach_gain * (0.5 - p.phi)))).abs() < 1e-9, "{rate}");
        assert_eq!(reaching(&paper, 1e-3, deep), -1.0);
        // A rig with wheel speeds every 5 ms or slower reaches as the
        // paper does.
        assert_eq!(reaching(&p, 5e-3, deep), -1.0);
        assert_eq!(reaching(&p, 20e-3, deep), -1.0);
        // So a wheel deep in slip gets less torque than the paper's law
        // gives it, and one near the target gets the same.
        // (The dive release off: it lets a slip of 0.7 go outright.)
        let lead0 = AbsParams { slip_lead_s: 0.0, dive_margin: 1.0, ..p.clone() };
        let lead0_paper = AbsParams { slip_lead_s: 0.0, dive_margin: 1.0, ..paper };
        let w = inputs(0.7);
        let cut = smc_torque(&lead0_paper, &w) - smc_torque(&lead0, &w);
        let expect = p.reach_gain * (0.5 - p.phi) * w.inertia_kgm2 / w.radius_m * w.speed_mps;
        assert!((cut - expect).abs() < 1e-6, "{cut} vs {expect}");
        let near = inputs(p.target_slip + 0.05);
        assert!((smc_torque(&lead0_paper, &near) - smc_torque(&lead0, &near)).abs() < 1e-9);
    }

    #[test]
    fn the_lead_sees_a_wheel_running_into_lock_and_nothing_on_a_steady_one() {
        let lead = AbsParams::default().slip_lead_s;
        // Held at constant slip while the truck decelerates at sum F / M:
        // the wheel slows with it and the slip does not move.
        let mut w = inputs(0.15);
        let decel = w.total_tire_force_n / w.mass_kg;
        w.wheel_accel_radps2 = -(1.0 - w.slip) * decel / w.radius_m;
        assert!((lead_slip(&w, lead) - 0.15).abs() < 1e-9);
        // Slowing 300 rad/s^2 faster than that (running into lock): the
        // slip 20 ms ahead is 0.115 higher, and eq. (13) brakes less.
        w.wheel_accel_radps2 -= 300.0;
        let ahead = lead_slip(&w, lead);
        assert!((ahead - (0.15 + lead * 300.0 * w.radius_m / w.speed_mps)).abs() < 1e-9, "{ahead}");
        let p = AbsParams::default();
        assert!(smc_torque(&p, &w) < smc_torque(&AbsParams { slip_lead_s: 0.0, ..p.clone() }, &w));
        // Near standstill the tone wheels are too sparse to differentiate.
        w.speed_mps = 2.0;
        assert_eq!(lead_slip(&w, lead), w.slip);
    }

    #[test]
    fn a_wheel_running_into_lock_is_diving_and_one_at_its_target_is_not() {
        let p = AbsParams::default();
        // Past the target and slowing 1000 rad/s^2 faster than the truck
        // (dry asphalt to ice at full torque): the lead slip is far past
        // target + phi + margin, the law lets the brake go, and the law
        // reports the dive for the rear axle's preview.
        let mut w = inputs(0.24);
        let decel = w.total_tire_force_n / w.mass_kg;
        w.wheel_accel_radps2 = -(1.0 - w.slip) * decel / w.radius_m - 1000.0;
        assert!(diving(&p, &w, p.target_slip));
        assert_eq!(smc_torque(&p, &w), 0.0);
        let mut law = Smc::default();
        law.step(&p, &w, 1e-3);
        assert!(law.active() && law.diving(), "{law:?}");
        // The same slip held still, and a wheel short of its target however
        // fast it slows, are no dive.
        w.wheel_accel_radps2 = -(1.0 - w.slip) * decel / w.radius_m;
        assert!(!diving(&p, &w, p.target_slip));
        assert!(smc_torque(&p, &w) > 0.0);
        let mut short = inputs(0.15);
        short.wheel_accel_radps2 = -3000.0;
        assert!(!diving(&p, &short, p.target_slip));
        // The published laws do not look.
        let mut sign = crate::control::laws::smc_sign::law();
        sign.step(&p, &inputs(0.24), 1e-3);
        assert!(!sign.diving());
    }

    #[test]
    fn measured_slip_noise_holds_the_brake_release_and_the_snow_target_off_it() {
        let p = AbsParams::default();
        // A wheel whose lead slip is just past target + phi + margin: a dive
        // on a clean sensor, noise on one with a slip sigma of 0.02.
        let mut w = inputs(0.24);
        let decel = w.total_tire_force_n / w.mass_kg;
        let wanted_lead = p.target_slip + p.phi + p.dive_margin + 0.01;
        let rate = (wanted_lead - w.slip) / p.slip_lead_s;
        w.wheel_accel_radps2 = -(rate * w.speed_mps + (1.0 - w.slip) * decel) / w.radius_m;
        assert!((lead_slip(&w, p.slip_lead_s) - wanted_lead).abs() < 1e-9);
        assert!(diving(&p, &w, p.target_slip));
        w.slip_noise = 0.02;
        assert!(!diving(&p, &w, p.target_slip), "0.01 past the threshold is within 2 sigmas of 0.02");
        assert!(diving(&AbsParams { noise_margin: 0.0, ..p.clone() }, &w, p.target_slip), "margin 0: as before");
        // On snow the target stays 2 sigmas clear of zero slip, up to the
        // paper's target, and a clean sensor gets the snow target.
        let snow = |slip_noise: f64| {
            let mut w = inputs(0.1);
            (w.mu, w.total_tire_force_n, w.slip_noise) = (0.18, 0.18 * w.mass_kg * crate::G_MPS2, slip_noise);
            scheduled_target(&p, &w)
        };
        assert_eq!(snow(0.0), p.low_mu_target_slip);
        assert_eq!(snow(0.03), p.low_mu_target_slip, "2 x 0.03 is below 0.08");
        assert!((snow(0.05) - 0.10).abs() < 1e-12, "{}", snow(0.05));
        assert_eq!(snow(0.2), p.target_slip, "never above the paper's target");
        // Dry asphalt keeps the paper's target whatever the noise.
        let mut dry = inputs(0.1);
        (dry.mu, dry.total_tire_force_n, dry.slip_noise) = (1.1, 1.1 * dry.mass_kg * crate::G_MPS2, 0.2);
        assert_eq!(scheduled_target(&p, &dry), p.target_slip);
    }

    #[test]
    fn the_unfiltered_acceleration_lets_a_wheel_go_the_filtered_one_has_not_seen_fall() {
        let p = AbsParams::default();
        // Past the entry slip, below the target, the filtered acceleration
        // still that of a wheel held at its slip: no dive on it alone.
        let mut w = inputs(0.15);
        let decel = w.total_tire_force_n / w.mass_kg;
        w.wheel_accel_radps2 = -(1.0 - w.slip) * decel / w.radius_m;
        assert!(!diving(&p, &w, p.target_slip));
        // The tone wheel's last edge interval shows it falling at
        // 1000 rad/s^2 (onto ice): a slip rate of 19 /s, 0.38 in 20 ms.
        w.raw_wheel_accel = Some((-1000.0, 0.0));
        let (raw, sigma) = raw_lead_slip(&w, p.slip_lead_s).unwrap();
        assert!(raw > p.target_slip + p.phi + p.dive_margin && sigma == 0.0, "{raw}");
        assert!(diving(&p, &w, p.target_slip));
        assert_eq!(smc_torque(&p, &w), 0.0, "the brake let go");
        let mut entry = w;
        entry.friction_slope = Some(2.0); // stable: only the lead enters
        assert!(gated_entry(&p, &entry, 100.0, 1000.0), "and ABS entered on it");
        // The same reading within 2 sigmas of its noise: no dive.
        w.raw_wheel_accel = Some((-1000.0, 300.0));
        assert!(!diving(&p, &w, p.target_slip));
        // Below the entry slip a fall is the brake's apply, not a dive.
        let mut applying = inputs(0.1);
        applying.raw_wheel_accel = Some((-1000.0, 0.0));
        assert!(!diving(&p, &applying, p.target_slip));
        // Below half of LEAD_FULL_SPEED_MPS there is no lead of either kind.
        w.raw_wheel_accel = Some((-1000.0, 0.0));
        w.speed_mps = 0.4 * LEAD_FULL_SPEED_MPS;
        assert_eq!(raw_lead_slip(&w, p.slip_lead_s), None);
    }

    #[test]
    fn mode_enters_on_slip_and_never_exceeds_driver() {
        let p = AbsParams::default();
        let mut m = AbsMode::default();
        let ecb = 5000.0;
        assert_eq!(m.step(&p, 3000.0, ecb, 500.0, 0.05, 20.0, 1e-3), 3000.0);
        assert!(!m.active);
        assert_eq!(m.step(&p, 3000.0, ecb, 500.0, 0.15, 20.0, 1e-3), 500.0);
        assert!(m.active);
        assert_eq!(m.step(&p, 3000.0, ecb, 9000.0, 0.15, 20.0, 1e-3), 3000.0);
        // Driver below ABS torque long enough: exit, and no re-entry while
        // ABS would limit nothing.
        for _ in 0..200 {
            m.step(&p, 3000.0, ecb, 9000.0, 0.15, 20.0, 1e-3);
        }
        assert!(!m.active);
        // ECB saturated below the ABS torque (low speed): exit too.
        m.step(&p, 3000.0, ecb, 500.0, 0.15, 20.0, 1e-3);
        assert!(m.active);
        for _ in 0..200 {
            m.step(&p, 3000.0, 800.0, 1000.0, 0.15, 5.0, 1e-3);
        }
        assert!(!m.active);
        // No entry at low speed.
        assert_eq!(m.step(&p, 3000.0, ecb, 500.0, 0.5, 1.0, 1e-3), 3000.0);
        assert!(!m.active);
    }
}
