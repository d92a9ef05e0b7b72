//! Scoring a stop: stopping distance against the best this vehicle can do,
//! R13-H adhesion utilisation against the best braking rate over the same
//! window, slip, lock-up, brake releases and duty chatter per wheel.
//!
//! The best braking ([`IdealBraking`]) is a bound no controller can beat on
//! this plant: each wheel at the slip that gives it the most force that the
//! ECB's full-current torque at the wheel speed of that slip can hold and
//! that the wheel can reach from rolling, the wheel's spin inertia, load transfer, rolling resistance and
//! drag, all as `plant::Plant::step` models them.

use crate::config::Config;
use crate::control::supervisor::driver_torques_nm;
use crate::plant::road::Road;
use crate::plant::tire::Burckhardt;
use crate::trace::{Sample, Trace};
use crate::wheel::{Wheel, Wheels};
use crate::G_MPS2;
use serde::Serialize;

/// Lock-up and slip figures are taken above this speed (R13-H, FMVSS 135).
pub const SCORING_MIN_SPEED_MPS: f64 = 15.0 / 3.6;
/// Slip above which a wheel counts as locked.
pub const LOCK_SLIP: f64 = 0.5;
/// Brake releases count only above this speed: below it the ECB torque
/// fades with wheel speed whatever the controller does.
pub const RELEASE_MIN_SPEED_MPS: f64 = 5.0 / 3.6;
/// A wheel counts as released below this share of the driver's torque...
pub const RELEASE_TORQUE_SHARE: f64 = 0.1;
/// ...while its slip is below this share of the target slip...
pub const RELEASE_SLIP_SHARE: f64 = 0.5;
/// ...and its tire gives less than this share of the surface's peak
/// friction.
pub const RELEASE_FRICTION_SHARE: f64 = 0.5;
/// The R13-H window: from 45 to 15 km/h.
pub const R13H_WINDOW_MPS: (f64, f64) = (45.0 / 3.6, 15.0 / 3.6);

/// The figures of one stop.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Score {
    /// Time of the first brake application.
    pub brake_start_s: f64,
    /// Whether the vehicle came to standstill within the run.
    pub stopped: bool,
    /// From the first brake application to standstill (or the end of the run).
    pub stop_time_s: f64,
    /// Distance over the same interval.
    pub stopping_distance_m: f64,
    /// The best stop from the same instant (see [`ideal_stop`]).
    pub ideal_stopping_distance_m: f64,
    /// Its duration.
    pub ideal_stop_time_s: f64,
    /// `stopping_distance_m / ideal_stopping_distance_m`.
    pub stopping_distance_ratio: f64,
    /// The ideal stop with the ECBs' coils rising no faster than they can
    /// from the first brake application (see
    /// [`IdealBraking::stop_with_coil_rise`]): at least the ideal, and no
    /// controller beats it either.
    pub coil_rise_stopping_distance_m: f64,
    /// Mean deceleration from 45 to 15 km/h in g (R13-H z_AL = 0.849 / t_m).
    pub z_al: Option<f64>,
    /// The best braking rate of this vehicle over the same window, in g: the
    /// time average of [`IdealBraking::decel_mps2`] / g along the recorded
    /// trajectory (R13-H k_M, with the same resistances and ECB limits).
    pub k_m: Option<f64>,
    /// `z_al / k_m`: at most 1 (R13-H passes at 0.75).
    pub adhesion_utilisation: Option<f64>,
    /// Largest slip above 15 km/h, per wheel.
    pub max_slip: Wheels<f64>,
    /// Time with slip above 0.5 while above 15 km/h, per wheel.
    pub lock_time_s: Wheels<f64>,
    /// Time in ABS mode, per wheel.
    pub abs_active_time_s: Wheels<f64>,
    /// RMS of slip minus target while in ABS mode, per wheel (None if never active).
    pub slip_rms_error: Wheels<Option<f64>>,
    /// Mean slip while in ABS mode, per wheel.
    pub mean_abs_slip: Wheels<Option<f64>>,
    /// Longest stretch, per wheel, with the pedal pressed, the brake torque
    /// below 10 % of the driver's torque and the slip below half the target,
    /// above 5 km/h, after the brake first took hold: it let go without cause.
    pub longest_release_s: Wheels<f64>,
    /// Total variation of the duty per second of braking (pedal pressed),
    /// per wheel: sum |duty(k) - duty(k-1)| / braking time.
    pub duty_chatter_per_s: Wheels<f64>,
}

/// A tire with its peak, computed once (it takes a logarithm and an
/// exponential).
#[derive(Debug, Clone, Copy)]
struct PeakTire {
    tire: Burckhardt,
    peak_slip: f64,
    peak_mu: f64,
}

impl PeakTire {
    fn new(tire: Burckhardt) -> Self {
        Self { tire, peak_slip: tire.peak_slip(), peak_mu: tire.peak_mu() }
    }
}

/// Per wheel, whether the wheel may be at any slip the ECB can hold it at.
///
/// A wheel starts a stop rolling, and from there it can only reach the
/// slips below the first point where the tire's force meets what the ECB
/// at full current brakes it with. Where the ECB cannot hold the tire's
/// peak (high friction at high speed, on this truck), the slips beyond that
/// point are out of reach: the tire spins the wheel back up. Once the ECB
/// has been able to brake a wheel to the slip of the ECB's own torque peak
/// on this stop (the wheel at the critical speed: a low friction surface,
/// a lower speed), the wheel may have been locked and
/// may carry any slip onto what follows, such as the high-slip branch of
/// the Kloss curve on a dry patch after ice.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Freed(pub Wheels<bool>);

impl Freed {
    /// Adds the wheels of `other`.
    pub fn join(&mut self, other: Freed) {
        for w in Wheel::ALL {
            self.0[w] |= other.0[w];
        }
    }
}

/// What a wheel's best force depends on besides its tire and speed.
#[derive(Debug, Clone, Copy)]
struct Load {
    /// Normal load.
    fz_n: f64,
    /// The vehicle's deceleration (m/s^2, >= 0 when braking).
    decel: f64,
    /// The wheel's spin inertia, kg m^2.
    inertia: f64,
}

/// The best braking this vehicle can do on a road: the deceleration bound
/// `A(x, v)` and the ideal stop it integrates to.
///
/// Per wheel, the best force at vehicle speed `v` is the tire's force
/// `mu(s') Fz` at the largest kinematic slip `s` the wheel can be held at
/// and reached from rolling, up to the tire's peak (`s' = s v / max(v, slip
/// floor)`, the plant's slip). A slip is held when the ECB at full current,
/// `(T_ecb,max(v (1 - s) / R) - I (1 - s) a / R) / R`, brakes at least as
/// hard as the tire's force: that is its torque at the wheel speed of that
/// slip, less the torque that decelerates the wheel's spin inertia `I`
/// along with the vehicle (`a` the deceleration, slip held). Where the ECB
/// cannot hold the tire's peak, the best is where the two curves first
/// meet; the slips beyond, up to the Kloss curve's high-slip crossing, are
/// not reachable (the tire spins the wheel back up). The loads `Fz`
/// follow the deceleration (fixed point), and rolling resistance and drag
/// add to the tire forces.
#[derive(Debug, Clone)]
pub struct IdealBraking<'a> {
    cfg: &'a Config,
    road: &'a Road,
    tires: Vec<PeakTire>,
    inertia_kgm2: Wheels<f64>,
    /// Front-axle positions where a wheel meets another surface, sorted.
    edges: Vec<f64>,
}

/// Largest time step of [`IdealBraking::stop_with_coil_rise`] while the
/// coils rise (RK4 in time; L / R is 20 ms by default).
pub const RISE_STEP_S: f64 = 0.002;
/// The rise is over when the torque share is within this of 1 (after about
/// 10 L / R); the rest of the stop, at full torque, can only be shorter.
const RISE_DONE: f64 = 1e-4;
/// Largest speed step of the ideal stop's integration (RK4 in speed).
const IDEAL_STEP_MPS: f64 = 0.5;
/// k_M evaluates the bound every this many samples between changes of surface.
const K_M_STRIDE: usize = 10;
/// Largest speed step relative to the speed (the ECB fades near standstill).
const IDEAL_STEP_REL: f64 = 0.05;

impl<'a> IdealBraking<'a> {
    /// The bound for a vehicle (`cfg.vehicle`, `cfg.ecb`, `cfg.plant`) on a road.
    pub fn new(cfg: &'a Config, road: &'a Road) -> Self {
        let tires = road.segments().iter().map(|s| PeakTire::new(s.tire)).collect();
        let wheelbase = cfg.vehicle.wheelbase_m;
        let mut edges: Vec<f64> = road.segments().iter().flat_map(|s| [s.from_m, s.from_m + wheelbase]).collect();
        edges.sort_by(f64::total_cmp);
        Self { cfg, road, tires, inertia_kgm2: cfg.vehicle.wheel_inertia_kgm2(), edges }
    }

    fn peak_tire(&self, position_m: f64, left: bool) -> PeakTire {
        let tire = self.road.tire_at(position_m, left);
        self.tires.iter().find(|p| p.tire == tire).copied().unwrap_or_else(|| PeakTire::new(tire))
    }

    /// The best deceleration (>= 0) this vehicle can have with its front
    /// axle at `position_m` and speed `speed_mps`: the sum of every wheel's
    /// best force and the resistances, over the mass. `freed` is the
    /// wheels' reach so far on this stop (start from `Freed::default()`);
    /// it is updated with the wheels whose ECB can lock them here.
    pub fn decel_mps2(&self, position_m: f64, speed_mps: f64, freed: &mut Freed) -> f64 {
        self.decel_with_torque_share(position_m, speed_mps, 1.0, freed)
    }

    /// [`Self::decel_mps2`] with every ECB able to give only `torque_share`
    /// of its full-current torque (the coil still rising: see
    /// [`crate::plant::ecb::EcbParams::fastest_torque_share`]).
    pub fn decel_with_torque_share(
        &self,
        position_m: f64,
        speed_mps: f64,
        torque_share: f64,
        freed: &mut Freed,
    ) -> f64 {
        let (decel, frees) = self.decel_from(position_m, speed_mps, 0.0, *freed, torque_share);
        freed.join(frees);
        decel
    }

    /// [`Self::decel_mps2`], solving the load-transfer fixed point from
    /// `guess`; also which wheels the ECB can take to any slip from there.
    fn decel_from(&self, position_m: f64, speed_mps: f64, guess: f64, freed: Freed, share: f64) -> (f64, Freed) {
        if speed_mps <= 0.0 {
            return (0.0, Freed::default());
        }
        let v = &self.cfg.vehicle;
        let tires = Wheel::ALL.map(|w| {
            let pos = if w.is_front() { position_m } else { position_m - v.wheelbase_m };
            self.peak_tire(pos, w.is_left())
        });
        let resistance = v.resistance_n(speed_mps);
        let wheels = |decel: f64| {
            let loads = v.normal_loads_n(-decel);
            Wheel::ALL.map(|w| {
                let load = Load { fz_n: loads[w], decel, inertia: self.inertia_kgm2[w] };
                self.wheel_force_n(&tires[w as usize], speed_mps, load, freed.0[w], share)
            })
        };
        let phi = |decel: f64| (wheels(decel).iter().map(|(f, _)| f).sum::<f64>() + resistance) / v.mass_kg;
        // decel = phi(decel); phi's slope is small (load transfer times mu,
        // about 0.2), so the secant method converges in a few steps.
        let (mut a0, mut r0) = (guess, phi(guess) - guess);
        let mut a1 = a0 + r0;
        for _ in 0..30 {
            let r1 = phi(a1) - a1;
            if r1.abs() <= 1e-12 * a1.abs().max(1.0) || r1 == r0 {
                break;
            }
            let next = a1 - r1 * (a1 - a0) / (r1 - r0);
            (a0, r0, a1) = (a1, r1, next);
        }
        (a1, Freed(Wheels(wheels(a1).map(|(_, frees)| frees))))
    }

    /// The best braking force of one wheel (see the type's documentation),
    /// and whether the ECB at full current can brake the wheel from here to
    /// the slip of its own torque peak (and so, on any surface, to any slip
    /// it can hold). `freed`: the wheel
    /// may be at any slip the ECB can hold it at (see [`Freed`]).
    fn wheel_force_n(&self, t: &PeakTire, speed_mps: f64, load: Load, freed: bool, share: f64) -> (f64, bool) {
        let Load { fz_n, decel, inertia } = load;
        let (ecb, r) = (&self.cfg.ecb, self.cfg.vehicle.wheel_radius_m);
        let scale = speed_mps / speed_mps.max(self.cfg.plant.slip_speed_floor_mps);
        let spin = inertia * decel.max(0.0) / r;
        let tire = |s: f64| t.tire.mu(s * scale) * fz_n;
        let brake = |s: f64| (share * ecb.max_torque_nm(speed_mps * (1.0 - s) / r) - spin * (1.0 - s)) / r;
        // The tire's force rises up to its peak: the tire's peak is the best
        // held force when the ECB can hold it there.
        let s_tire = (t.peak_slip / scale).min(1.0);
        // Above the slip floor the tire's peak is reachable and known.
        let f_tire = if scale >= 1.0 { t.peak_mu * fz_n } else { tire(s_tire) };
        let b_tire = brake(s_tire);
        if f_tire <= b_tire {
            return (f_tire.max(0.0), true);
        }
        let s_brake = self.brake_peak_slip(speed_mps, spin / share.max(1e-12));
        if freed {
            // Any held slip: both curves are unimodal in s, so the best of
            // their minimum is the brake's peak or where they cross between
            // the tire's peak and the brake's (the Kloss characteristic
            // gives a slipping wheel more torque above the critical speed).
            let (f_brake, b_brake) = (tire(s_brake), brake(s_brake));
            if b_brake <= f_brake {
                return (b_brake.max(0.0), true);
            }
            let (_, force) = crossing(tire, brake, (s_tire, f_tire - b_tire), (s_brake, f_brake - b_brake));
            return (force.max(0.0), true);
        }
        // From rolling, the wheel can only be held where the tire's force is
        // at most what the ECB holds it with, on the first such stretch from
        // zero slip: between it and the tire's peak the tire turns the wheel
        // back up however hard the ECB brakes. So the best is where the
        // rising tire curve first meets the brake's. If that is at or past
        // the brake's own peak (the wheel below the critical speed, as on
        // ice), the wheel can be taken to any slip the brake holds anywhere.
        let b_zero = brake(0.0);
        if b_zero <= 0.0 {
            return (0.0, false);
        }
        let (s_held, force) = crossing(tire, brake, (0.0, tire(0.0) - b_zero), (s_tire, f_tire - b_tire));
        (force.max(0.0), s_held >= s_brake)
    }

    /// Slip at which `T_ecb,max(v (1 - s) / R) - spin (1 - s)` peaks: with
    /// `w = omega / omega_c`, where `2 (1 - w^2) / (1 + w^2)^2 = c`,
    /// `c = spin omega_c R / (v T_peak)` (`w = 1`, the critical speed, without
    /// spin inertia). Safeguarded Newton on 0 <= w <= 1.
    fn brake_peak_slip(&self, speed_mps: f64, spin: f64) -> f64 {
        let ecb = &self.cfg.ecb;
        let r = self.cfg.vehicle.wheel_radius_m;
        let w_free = speed_mps / (r * ecb.critical_speed_radps);
        let peak_nm = ecb.max_torque_nm(ecb.critical_speed_radps);
        let c = spin / (w_free * peak_nm);
        let (mut lo, mut hi, mut w) = (0.0_f64, 1.0_f64, 1.0_f64);
        for _ in 0..40 {
            let q = 1.0 + w * w;
            let g = 2.0 * (1.0 - w * w) / (q * q) - c;
            if g.abs() < 1e-14 {
                break;
            }
            if g > 0.0 {
                lo = w;
            } else {
                hi = w;
            }
            let dg = -4.0 * w * (3.0 - w * w) / (q * q * q);
            let newton = if dg < 0.0 { w - g / dg } else { f64::NAN };
            w = if newton > lo && newton < hi { newton } else { 0.5 * (lo + hi) };
            if hi - lo < 1e-13 {
                break;
            }
        }
        (1.0 - w / w_free).clamp(0.0, 1.0)
    }

    /// The ideal stop from `speed_mps` with the front axle at `position_m`:
    /// (distance, time) to `cfg.plant.standstill_speed_mps`. Integrated in
    /// the speed domain (`dx/dv = -v / A`, `dt/dv = -1 / A`) with RK4, in
    /// steps that land on every change of surface under either axle.
    pub fn stop(&self, speed_mps: f64, position_m: f64) -> (f64, f64) {
        let (x, t) = self.stop_from(speed_mps, position_m, 0.0, Freed::default());
        (x - position_m, t)
    }

    /// [`Self::stop`] with the ECBs' coils rising no faster than they can
    /// from no current at the first brake application: each ECB's torque is
    /// at most [`crate::plant::ecb::EcbParams::fastest_torque_share`] of its
    /// full-current torque, the coil driven at 100 % duty from `t = 0`. A
    /// bound no controller on this plant beats either (no driver raises the
    /// current faster), closer to what any of them reaches: the share of a
    /// stop that goes to the coil's rise is the same for every controller.
    ///
    /// Integrated in time with RK4 in steps of [`RISE_STEP_S`] (or L / (10 R)
    /// if less) while the share is below 1 - [`RISE_DONE`] (about 10 L/R),
    /// then as [`Self::stop`].
    pub fn stop_with_coil_rise(&self, speed_mps: f64, position_m: f64) -> (f64, f64) {
        let v_end = self.cfg.plant.standstill_speed_mps.max(1e-6);
        let ecb = &self.cfg.ecb;
        let (mut v, mut x, mut t) = (speed_mps, position_m, 0.0);
        let mut freed = Freed::default();
        let share = |t: f64| ecb.fastest_torque_share(t);
        // Steps of a tenth of L / R at most: the share is smooth on that scale.
        let h = RISE_STEP_S.min(ecb.coil_time_constant_s() / 10.0);
        let mut a = 0.0;
        while share(t) < 1.0 - RISE_DONE {
            // The reach is that at the step's start, as in `stop_from`; each
            // stage's load-transfer fixed point starts from the last.
            let (a1, frees) = self.decel_from(x, v, a, freed, share(t));
            freed.join(frees);
            a = a1;
            let reach = freed;
            let accel = |x: f64, v: f64, t: f64| -self.decel_from(x, v.max(0.0), a, reach, share(t)).0;
            let (k1x, k1v) = (v, -a1);
            let (k2x, k2v) = (v + 0.5 * h * k1v, accel(x + 0.5 * h * k1x, v + 0.5 * h * k1v, t + 0.5 * h));
            let (k3x, k3v) = (v + 0.5 * h * k2v, accel(x + 0.5 * h * k2x, v + 0.5 * h * k2v, t + 0.5 * h));
            let (k4x, k4v) = (v + h * k3v, accel(x + h * k3x, v + h * k3v, t + h));
            let x_next = x + h / 6.0 * (k1x + 2.0 * k2x + 2.0 * k3x + k4x);
            let v_next = v + h / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v);
            if v_next <= v_end {
                // Standstill within the rise: the last step, cut there.
                let frac = (v - v_end) / (v - v_next);
                return (x + frac * (x_next - x) - position_m, t + frac * h);
            }
            (x, v, t) = (x_next, v_next, t + h);
        }
        let (x_end, t_end) = self.stop_from(v, x, t, freed);
        (x_end - position_m, t_end)
    }

    /// The speed-domain integration of [`Self::stop`] from speed `speed_mps`
    /// at `position_m`, time `t0_s` and reach `freed`: the end position and
    /// time.
    fn stop_from(&self, speed_mps: f64, position_m: f64, t0_s: f64, mut freed: Freed) -> (f64, f64) {
        let v_end = self.cfg.plant.standstill_speed_mps.max(1e-6);
        let edges: Vec<f64> = self.edges.iter().copied().filter(|e| *e > position_m).collect();
        let (mut v, mut x, mut t, mut a) = (speed_mps, position_m, t0_s, 0.0);
        // The surfaces a step sees are those between the last edge passed
        // and the next: a step never straddles a change of friction.
        let (mut next_edge, mut floor) = (0, f64::NEG_INFINITY);
        while v > v_end + 1e-12 {
            let ceiling = edges.get(next_edge).map_or(f64::INFINITY, |e| e - 1e-9);
            // The reach is that at the step's start: a wheel that becomes
            // free on the step is at the tire's peak, where both agree.
            let reach = freed;
            let slope = |x: f64, v: f64, guess: f64| {
                let (a, frees) = self.decel_from(x.max(floor).min(ceiling), v, guess, reach, 1.0);
                let a = a.max(1e-9);
                (v / a, 1.0 / a, a, frees)
            };
            let mut h = IDEAL_STEP_MPS.min(IDEAL_STEP_REL * v).min(v - v_end);
            let (k1x, k1t, a1, frees) = slope(x, v, a);
            a = a1;
            freed.join(frees);
            // Shorten the step to end on the next edge (Euler estimate; what
            // is left over is covered by the next step).
            if x + h * k1x > ceiling {
                h = ((ceiling - x) / k1x).max(1e-9);
            }
            let (k2x, k2t, _, _) = slope(x + 0.5 * h * k1x, v - 0.5 * h, a);
            let (k3x, k3t, _, _) = slope(x + 0.5 * h * k2x, v - 0.5 * h, a);
            let (k4x, k4t, _, _) = slope(x + h * k3x, v - h, a);
            x += h / 6.0 * (k1x + 2.0 * k2x + 2.0 * k3x + k4x);
            t += h / 6.0 * (k1t + 2.0 * k2t + 2.0 * k3t + k4t);
            v -= h;
            while let Some(&e) = edges.get(next_edge).filter(|e| **e <= x + 1e-6) {
                (floor, next_edge) = (e, next_edge + 1);
            }
        }
        (x, t)
    }
}

/// The slip where `f - g` changes sign between the two (slip, f - g)
/// brackets, and the value of `min(f, g)` there: Illinois regula falsi.
fn crossing(f: impl Fn(f64) -> f64, g: impl Fn(f64) -> f64, a: (f64, f64), b: (f64, f64)) -> (f64, f64) {
    let ((mut lo, mut d_lo), (mut hi, mut d_hi)) = (a, b);
    let mut iterations = 0;
    loop {
        let s = hi - d_hi * (hi - lo) / (d_hi - d_lo);
        let (fs, gs) = (f(s), g(s));
        let d = fs - gs;
        iterations += 1;
        if d.abs() <= 1e-9 * fs.abs().max(1.0) || (hi - lo).abs() < 1e-13 || iterations >= 60 {
            return (s, fs.min(gs));
        }
        if (d > 0.0) == (d_hi > 0.0) {
            (hi, d_hi) = (s, d);
            d_lo *= 0.5;
        } else {
            (lo, d_lo, hi, d_hi) = (hi, d_hi, s, d);
        }
    }
}

/// The bounds a stop is scored against, from the state just before its
/// first brake application.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bounds {
    /// The ideal stop ([`IdealBraking::stop`]): distance, m.
    pub ideal_m: f64,
    /// Its duration, s.
    pub ideal_s: f64,
    /// The ideal with the coils' fastest rise
    /// ([`IdealBraking::stop_with_coil_rise`]): distance, m.
    pub coil_rise_m: f64,
}

/// Both bounds of a stop from `speed_mps` at `position_m`.
pub fn bounds(cfg: &Config, road: &Road, speed_mps: f64, position_m: f64) -> Bounds {
    let b = IdealBraking::new(cfg, road);
    let (ideal_m, ideal_s) = b.stop(speed_mps, position_m);
    let (coil_rise_m, _) = b.stop_with_coil_rise(speed_mps, position_m);
    Bounds { ideal_m, ideal_s, coil_rise_m }
}

/// The best stop (see [`IdealBraking`]) from `speed_mps` at `position_m`:
/// (distance, time). No controller on this plant stops shorter.
pub fn ideal_stop(cfg: &Config, road: &Road, speed_mps: f64, position_m: f64) -> (f64, f64) {
    IdealBraking::new(cfg, road).stop(speed_mps, position_m)
}

/// Scores a recorded stop, with the bounds from `ideal_of(speed_mps,
/// position_m)`: [`bounds`] for this configuration and road, or a matrix
/// runner's memo of them across the controllers and seeds of a case.
pub fn score(
    cfg: &Config,
    road: &Road,
    trace: &Trace,
    brake_start_s: f64,
    target_slip: f64,
    ideal_of: &dyn Fn(f64, f64) -> Bounds,
) -> Score {
    let samples = &trace.samples[..];
    let dt = trace.period.as_secs_f64();
    let start = samples.iter().position(|s| s.truth.time_s >= brake_start_s - 1e-9).unwrap_or(0);
    let first = samples.get(start).map(|s| s.truth).unwrap_or_default();
    // State at the instant of application: the sample before `start`, if any.
    let at_brake = if start > 0 { samples[start - 1].truth } else { first };
    let last = samples.last().map(|s| s.truth).unwrap_or_default();
    let ideal = IdealBraking::new(cfg, road);
    let bounds = ideal_of(at_brake.speed_mps, at_brake.distance_m);
    let (ideal_d, ideal_t) = (bounds.ideal_m, bounds.ideal_s);
    let stopping_distance_m = last.distance_m - at_brake.distance_m;
    let braking = &samples[start..];
    let (z_al, k_m) = if at_brake.speed_mps > R13H_WINDOW_MPS.0 { adhesion(&ideal, braking, dt) } else { (None, None) };
    let slip = SlipFigures::of(braking, target_slip, dt);
    let (longest_release_s, duty_chatter_per_s) = releases_and_chatter(cfg, braking, target_slip, dt);
    Score {
        brake_start_s,
        stopped: last.stopped,
        stop_time_s: last.time_s - at_brake.time_s,
        stopping_distance_m,
        ideal_stopping_distance_m: ideal_d,
        ideal_stop_time_s: ideal_t,
        stopping_distance_ratio: stopping_distance_m / ideal_d.max(1e-9),
        coil_rise_stopping_distance_m: bounds.coil_rise_m,
        z_al,
        k_m,
        adhesion_utilisation: z_al.zip(k_m).map(|(z, k)| z / k),
        max_slip: slip.max,
        lock_time_s: slip.lock_s,
        abs_active_time_s: slip.active_s,
        slip_rms_error: slip.rms_error,
        mean_abs_slip: slip.mean,
        longest_release_s,
        duty_chatter_per_s,
    }
}

/// The time the speed first falls to `speed_mps`, interpolated between samples.
fn crossing_time_s(braking: &[Sample], speed_mps: f64) -> Option<f64> {
    let i = braking.iter().position(|s| s.truth.speed_mps <= speed_mps)?;
    let now = braking[i].truth;
    let Some(before) = i.checked_sub(1).map(|j| braking[j].truth) else { return Some(now.time_s) };
    let dv = before.speed_mps - now.speed_mps;
    let frac = if dv > 0.0 { ((before.speed_mps - speed_mps) / dv).clamp(0.0, 1.0) } else { 1.0 };
    Some(before.time_s + frac * (now.time_s - before.time_s))
}

/// R13-H over the 45 -> 15 km/h window: z_AL, the mean deceleration in g
/// (30 km/h over the time taken), and k_M, the time average of the best
/// deceleration in g at the recorded position and speed.
fn adhesion(ideal: &IdealBraking<'_>, braking: &[Sample], dt: f64) -> (Option<f64>, Option<f64>) {
    let (Some(a), Some(b)) = (crossing_time_s(braking, R13H_WINDOW_MPS.0), crossing_time_s(braking, R13H_WINDOW_MPS.1))
    else {
        return (None, None);
    };
    if b <= a {
        return (None, None);
    }
    let z_al = (R13H_WINDOW_MPS.0 - R13H_WINDOW_MPS.1) / G_MPS2 / (b - a);
    // Each sample stands for the tick that ends at it.
    let overlap = |s: &Sample| (s.truth.time_s.min(b) - (s.truth.time_s - dt).max(a)).max(0.0);
    let (Some(lo), Some(hi)) =
        (braking.iter().position(|s| overlap(s) > 0.0), braking.iter().rposition(|s| overlap(s) > 0.0))
    else {
        return (Some(z_al), None);
    };
    let (mut sum, mut weight) = (0.0, 0.0);
    let mut add = |s: &Sample, decel: f64| {
        sum += decel * overlap(s);
        weight += overlap(s);
    };
    // The bound is smooth along the trajectory between changes of surface:
    // it is evaluated every K_M_STRIDE samples and interpolated in between,
    // and at every sample where an axle crosses onto another surface. The
    // wheels' reach (see [`Freed`]) builds up from the start of braking.
    let mut freed = Freed::default();
    let mut at = |s: &Sample, guess: f64| {
        let (decel, frees) = ideal.decel_from(s.truth.distance_m, s.truth.speed_mps, guess, freed, 1.0);
        freed.join(frees);
        decel
    };
    let (mut k, mut decel_k) = (0, at(&braking[0], 0.0));
    add(&braking[0], decel_k);
    while k < hi {
        let next = (k + K_M_STRIDE).min(hi);
        let (x0, x1) = (braking[k].truth.distance_m, braking[next].truth.distance_m);
        if ideal.edges.iter().any(|e| *e > x0 && *e <= x1) || (k < lo && next >= lo) {
            for s in &braking[k + 1..=next] {
                decel_k = at(s, decel_k);
                add(s, decel_k);
            }
        } else {
            let decel_next = at(&braking[next], decel_k);
            for (j, s) in braking[k + 1..=next].iter().enumerate() {
                let frac = (j + 1) as f64 / (next - k) as f64;
                add(s, decel_k + frac * (decel_next - decel_k));
            }
            decel_k = decel_next;
        }
        k = next;
    }
    let k_m = (weight > 0.0).then(|| sum / weight / G_MPS2);
    (Some(z_al), k_m)
}

/// Slip, lock-up and ABS-mode figures per wheel.
struct SlipFigures {
    max: Wheels<f64>,
    lock_s: Wheels<f64>,
    active_s: Wheels<f64>,
    rms_error: Wheels<Option<f64>>,
    mean: Wheels<Option<f64>>,
}

impl SlipFigures {
    fn of(braking: &[Sample], target_slip: f64, dt: f64) -> Self {
        let mut max = Wheels::splat(0.0_f64);
        let mut lock_s = Wheels::splat(0.0);
        let mut active_s = Wheels::splat(0.0);
        let mut err2 = Wheels::splat(0.0);
        let mut slip_sum = Wheels::splat(0.0);
        let mut n_active = Wheels::splat(0_u64);
        for s in braking {
            for w in Wheel::ALL {
                let slip = s.truth.slip[w];
                if s.truth.speed_mps > SCORING_MIN_SPEED_MPS {
                    max[w] = max[w].max(slip);
                    if slip > LOCK_SLIP {
                        lock_s[w] += dt;
                    }
                }
                if s.abs_active[w] {
                    active_s[w] += dt;
                    err2[w] += (slip - target_slip).powi(2);
                    slip_sum[w] += slip;
                    n_active[w] += 1;
                }
            }
        }
        let per_active = |sum: Wheels<f64>, f: fn(f64) -> f64| {
            Wheels(Wheel::ALL.map(|w| (n_active[w] > 0).then(|| f(sum[w] / n_active[w] as f64))))
        };
        Self { max, lock_s, active_s, rms_error: per_active(err2, f64::sqrt), mean: per_active(slip_sum, |x| x) }
    }
}

/// Per wheel: the longest release without cause (see
/// [`Score::longest_release_s`]) and the duty's total variation per second
/// of braking.
fn releases_and_chatter(cfg: &Config, braking: &[Sample], target_slip: f64, dt: f64) -> (Wheels<f64>, Wheels<f64>) {
    let sup = &cfg.controller.supervisor;
    let mut run = Wheels::splat(0.0_f64);
    let mut longest = Wheels::splat(0.0_f64);
    let mut variation = Wheels::splat(0.0);
    let mut braking_s = 0.0;
    let mut previous: Option<Wheels<f64>> = None;
    // A brake can only let go once it has taken hold: the coil's rise at
    // the first application is not a release.
    let mut applied = Wheels::splat(false);
    for s in braking {
        let pressed = s.pedal > sup.pedal_deadband;
        let demand = driver_torques_nm(sup, &cfg.vehicle, s.pedal, s.truth.accel_mps2);
        for w in Wheel::ALL {
            let low_torque = s.truth.brake_torque_nm[w] < RELEASE_TORQUE_SHARE * demand[w];
            applied[w] |= pressed && !low_torque;
            // A tire that still gives most of its peak friction has not been
            // let go, whatever its slip: ice's curve is flat from 1-2 % slip,
            // so a wheel held there sits below half the target at its peak.
            let friction_use = s.truth.tire_force_n[w].abs() / s.truth.normal_load_n[w].max(1.0);
            let released = applied[w]
                && pressed
                && low_torque
                && s.truth.speed_mps > RELEASE_MIN_SPEED_MPS
                && s.truth.slip[w] < RELEASE_SLIP_SHARE * target_slip
                && friction_use < RELEASE_FRICTION_SHARE * s.truth.peak_mu[w];
            run[w] = if released { run[w] + dt } else { 0.0 };
            longest[w] = longest[w].max(run[w]);
            if let (true, Some(p)) = (pressed, previous) {
                variation[w] += (s.duty[w] - p[w]).abs();
            }
        }
        if pressed {
            braking_s += dt;
        }
        previous = pressed.then_some(s.duty);
    }
    let chatter = variation.map(|v| if braking_s > 0.0 { v / braking_s } else { 0.0 });
    (longest, chatter)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::tire::surface;
    use crate::trace::Sample;

    fn uniform(name: &str) -> Road {
        Road::uniform(name, surface(name).unwrap().tire)
    }

    #[test]
    fn ideal_stop_on_wet_jennite_is_near_the_friction_bound() {
        let cfg = Config::default();
        let road = uniform("wet-jennite");
        let v0: f64 = 100.0 / 3.6;
        let (d, t) = ideal_stop(&cfg, &road, v0, 0.0);
        // mu 0.5 gives v^2 / (2 mu g) = 78.7 m; resistance shortens it, the
        // ECB's fading torque below ~11 km/h lengthens it a little.
        assert!(d > 70.0 && d < 80.0, "{d}");
        assert!(t > 5.0 && t < 6.5, "{t}");
    }

    #[test]
    fn ideal_stop_on_dry_asphalt_is_ecb_limited() {
        let cfg = Config::default();
        let road = uniform("dry-asphalt");
        let v0: f64 = 100.0 / 3.6;
        let (d, _) = ideal_stop(&cfg, &road, v0, 0.0);
        let tire_bound = v0 * v0 / (2.0 * 1.17 * crate::G_MPS2);
        assert!(d > tire_bound * 1.05, "ECB torque limits the front: {d} vs {tire_bound}");
    }

    /// (tire force, ECB force) over a fine slip grid from 0 to 1.
    fn grid(b: &IdealBraking<'_>, t: &PeakTire, v: f64, fz: f64, decel: f64, inertia: f64) -> Vec<(f64, f64)> {
        let (cfg, r) = (b.cfg, b.cfg.vehicle.wheel_radius_m);
        let scale = v / v.max(cfg.plant.slip_speed_floor_mps);
        (0..=200_000)
            .map(|i| {
                let s = f64::from(i) / 200_000.0;
                let brake = (cfg.ecb.max_torque_nm(v * (1.0 - s) / r) - inertia * decel / r * (1.0 - s)) / r;
                (t.tire.mu(s * scale) * fz, brake)
            })
            .collect()
    }

    /// The best force of a freed wheel by brute force: the best of
    /// min(tire, ECB) over every slip.
    fn grid_force(b: &IdealBraking<'_>, t: &PeakTire, v: f64, fz: f64, decel: f64, inertia: f64) -> f64 {
        grid(b, t, v, fz, decel, inertia).iter().map(|(f, g)| f.min(*g)).fold(0.0, f64::max)
    }

    /// The best force of a wheel from rolling by brute force: the best tire
    /// force over the slips reached from zero without passing a slip the
    /// ECB cannot hold.
    fn grid_force_rolling(b: &IdealBraking<'_>, t: &PeakTire, v: f64, fz: f64, decel: f64, inertia: f64) -> f64 {
        let g = grid(b, t, v, fz, decel, inertia);
        // Up to and including the first slip the ECB cannot hold (where
        // the tire meets the ECB, min(tire, ECB) is the crossing force).
        let reach = g.iter().position(|(f, brake)| f > brake).map_or(g.len(), |i| i + 1);
        g[..reach].iter().map(|(f, brake)| f.min(*brake)).fold(0.0, f64::max)
    }

    #[test]
    fn best_wheel_force_is_the_maximum_over_slip() {
        let cfg = Config::default();
        let road = uniform("dry-asphalt");
        let b = IdealBraking::new(&cfg, &road);
        for name in ["dry-asphalt", "wet-jennite", "snow", "ice", "dry-cobblestone"] {
            let tire = surface(name).unwrap().tire;
            let t = PeakTire::new(tire);
            for v in [0.3, 0.8, 3.0, 8.0, 11.0, 15.0, 27.8, 40.0] {
                for (fz, decel) in [(9000.0, 11.0), (5000.0, 4.0), (2000.0, 0.5)] {
                    let (fast, _) = b.wheel_force_n(&t, v, Load { fz_n: fz, decel, inertia: 2.8 }, true, 1.0);
                    let slow = grid_force(&b, &t, v, fz, decel, 2.8);
                    assert!(fast >= slow - 1e-6 && fast <= slow * (1.0 + 1e-5) + 1e-6, "{name} {v}: {fast} vs {slow}");
                    let (fast, _) = b.wheel_force_n(&t, v, Load { fz_n: fz, decel, inertia: 2.8 }, false, 1.0);
                    let slow = grid_force_rolling(&b, &t, v, fz, decel, 2.8);
                    let tol = 2e-4 * slow + 1e-6;
                    assert!((fast - slow).abs() <= tol, "{name} {v} from rolling: {fast} vs {slow}");
                }
            }
        }
    }

    #[test]
    fn a_slipping_wheel_gets_more_ecb_force_than_a_free_rolling_one_at_speed() {
        let cfg = Config::default();
        let road = uniform("dry-asphalt");
        let b = IdealBraking::new(&cfg, &road);
        let tire = surface("dry-asphalt").unwrap().tire;
        let t = PeakTire::new(tire);
        let v = 100.0 / 3.6;
        let free_rolling = cfg.ecb.max_torque_nm(v / cfg.vehicle.wheel_radius_m) / cfg.vehicle.wheel_radius_m;
        let (best, _) = b.wheel_force_n(&t, v, Load { fz_n: 9000.0, decel: 0.0, inertia: 0.0 }, true, 1.0);
        assert!(best > 1.2 * free_rolling, "{best} vs {free_rolling}");
        // The ECB's own peak is the most it can give.
        assert!(best <= cfg.ecb.peak_torque_nm / cfg.vehicle.wheel_radius_m + 1e-9);
        // From rolling the wheel only reaches the first crossing: a little
        // more than the free-rolling torque (the wheel turns slower), far
        // less than the high-slip branch, and the wheel is not freed.
        let (rolling, frees) = b.wheel_force_n(&t, v, Load { fz_n: 9000.0, decel: 0.0, inertia: 0.0 }, false, 1.0);
        assert!(rolling > free_rolling && rolling < 1.1 * free_rolling, "{rolling} vs {free_rolling}");
        assert!(!frees);
        // On ice the ECB takes the wheel anywhere: freed.
        let ice = PeakTire::new(surface("ice").unwrap().tire);
        assert!(b.wheel_force_n(&ice, v, Load { fz_n: 9000.0, decel: 0.0, inertia: 0.0 }, false, 1.0).1);
    }

    #[test]
    fn no_mixture_of_two_slips_beats_the_best_single_slip() {
        // Cycling between two slips (the spin inertia carrying the torque
        // difference) averages both the tire force and the ECB force: if the
        // mix gave more than the best single slip, the bound would not hold.
        // Up to 100 km/h no mix gains more than 1e-5; at 126 km/h on wet
        // asphalt (ECB torque convex in speed far above its peak) 0.13 %.
        let cfg = Config::default();
        let r = cfg.vehicle.wheel_radius_m;
        let road = uniform("dry-asphalt");
        let b = IdealBraking::new(&cfg, &road);
        for name in ["dry-asphalt", "dry-concrete", "dry-cobblestone", "wet-asphalt", "wet-jennite"] {
            let tire = surface(name).unwrap().tire;
            let t = PeakTire::new(tire);
            for v in [5.0, 12.0, 20.0, 27.8, 35.0] {
                let fz = 9000.0;
                let pts: Vec<(f64, f64)> = (0..=400)
                    .map(|i| {
                        let s = f64::from(i) / 400.0;
                        (tire.mu(s) * fz, cfg.ecb.max_torque_nm(v * (1.0 - s) / r) / r)
                    })
                    .collect();
                let (best, _) = b.wheel_force_n(&t, v, Load { fz_n: fz, decel: 0.0, inertia: 0.0 }, true, 1.0);
                for p in &pts {
                    for q in &pts {
                        for k in 1..10 {
                            let l = f64::from(k) / 10.0;
                            let mix = (l * p.0 + (1.0 - l) * q.0).min(l * p.1 + (1.0 - l) * q.1);
                            assert!(mix <= best * (1.0 + 2e-3), "{name} {v}: mix {mix} vs {best}");
                        }
                    }
                }
            }
        }
    }

    /// A braking sample on a surface of peak friction 0.8, whose FL and RL
    /// have `torque_nm` at `slip` (RL at 0.45) and give `friction` (a share
    /// of the normal load; the others give 0.75).
    fn braking_sample_with(time_s: f64, torque_nm: f64, slip: f64, friction: f64) -> Sample {
        let truth = crate::plant::Truth {
            time_s,
            speed_mps: 20.0,
            accel_mps2: -5.0,
            brake_torque_nm: Wheels::splat(2000.0),
            slip: Wheels::splat(0.15),
            normal_load_n: Wheels::splat(5000.0),
            tire_force_n: Wheels::splat(0.75 * 5000.0),
            peak_mu: Wheels::splat(0.8),
            ..Default::default()
        };
        let mut s = Sample {
            truth,
            pedal: 1.0,
            duty: Wheels::splat(0.5),
            abs_active: Wheels::splat(false),
            torque_cmd_nm: Wheels::splat(0.0),
            est_speed_mps: 20.0,
            duty_timed_out: false,
        };
        s.truth.brake_torque_nm.0[0] = torque_nm;
        s.truth.slip.0[0] = slip;
        s.truth.tire_force_n.0[0] = friction * 5000.0;
        s.truth.brake_torque_nm.0[2] = torque_nm;
        s.truth.slip.0[2] = 0.45;
        s.truth.tire_force_n.0[2] = friction * 5000.0;
        s
    }

    fn braking_sample(time_s: f64, torque_nm: f64, slip: f64) -> Sample {
        // A brake let go: little torque, little friction.
        let friction = if torque_nm < 100.0 { 0.05 } else { 0.75 };
        braking_sample_with(time_s, torque_nm, slip, friction)
    }

    #[test]
    fn a_brake_let_go_without_cause_is_a_release_one_recovering_a_lock_is_not() {
        let cfg = Config::default();
        let samples: Vec<Sample> = (1..=1000)
            .map(|k| {
                let t = f64::from(k) * 1e-3;
                if (0.3..0.4).contains(&t) {
                    braking_sample(t, 0.0, 0.02)
                } else {
                    braking_sample(t, 2000.0, 0.15)
                }
            })
            .collect();
        let (release, chatter) = releases_and_chatter(&cfg, &samples, 0.2, 1e-3);
        // FL: torque gone at slip 0.02 for 0.1 s. RL: torque gone, but at
        // slip 0.45 (the law letting a locking wheel recover).
        assert!((release[Wheel::FL] - 0.1).abs() < 1.5e-3, "{release:?}");
        assert_eq!(release[Wheel::RL], 0.0);
        assert_eq!(release[Wheel::FR], 0.0);
        assert_eq!(chatter, Wheels::splat(0.0), "constant duty does not chatter");
    }

    #[test]
    fn a_wheel_at_its_peak_friction_is_not_released_however_low_its_slip() {
        // Ice: the curve is flat from 1-2 % slip, so a wheel held there
        // gives its peak friction with little torque and a slip far below
        // half the target. Not a release; the same wheel giving a tenth of
        // its peak is one.
        let cfg = Config::default();
        let run = |friction: f64| {
            let samples: Vec<Sample> = (1..=1000)
                .map(|k| {
                    let t = f64::from(k) * 1e-3;
                    braking_sample_with(t, if t < 0.3 { 2000.0 } else { 50.0 }, 0.015, friction)
                })
                .collect();
            releases_and_chatter(&cfg, &samples, 0.2, 1e-3).0[Wheel::FL]
        };
        assert_eq!(run(0.79), 0.0);
        assert!((run(0.08) - 0.7).abs() < 1.5e-3, "{}", run(0.08));
    }
}
