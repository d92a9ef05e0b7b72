//! The brake controller: supervisory, speed estimator, friction observer,
//! a slip law ([`laws`], the ABS) and the ECB actuator controller, one
//! [`Controller::step`] per control period. Pure code: it sees only what
//! arrives on the bus (wheel speeds, coil currents, accelerometer, pedal).

pub mod actuator;
pub mod estimator;
pub mod laws;
pub mod monitor;
pub mod noise;
pub mod observer;
pub mod preview;
pub mod supervisor;

use crate::plant::ecb::EcbParams;
use crate::vehicle::VehicleParams;
use crate::wheel::{Wheel, Wheels};
pub use actuator::ActuatorParams;
use actuator::EcbDriveController;
pub use estimator::EstimatorParams;
use estimator::SpeedEstimator;
pub use laws::{AbsParams, ControllerKind};
use laws::{SlipLaw, WheelState};
use observer::{FrictionObserver, SlopeEstimator, Track};
use serde::{Deserialize, Serialize};
pub use supervisor::SupervisorParams;

/// The brake controller.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerParams {
    /// What the controller believes about the vehicle: mass, wheel
    /// inertias, radius, CG height, wheelbase and static split (defaults:
    /// the nominal plant; the emulator's truth is `[vehicle]`).
    pub vehicle: VehicleParams,
    /// Supervisory controller.
    pub supervisor: SupervisorParams,
    /// Vehicle-speed estimator.
    pub estimator: EstimatorParams,
    /// Sliding-mode ABS and mode detection.
    pub abs: AbsParams,
    /// ECB actuator controller.
    pub actuator: ActuatorParams,
    /// Freshness and fault handling.
    pub faults: FaultParams,
}

impl Default for ControllerParams {
    fn default() -> Self {
        Self::with_identified_map(&EcbParams::default())
    }
}

impl ControllerParams {
    /// Defaults, with the actuator's torque map identified from `ecb` the way
    /// Anwar (2004) did on a dynamometer (see [`TorqueMap::identify`]).
    pub fn with_identified_map(ecb: &EcbParams) -> Self {
        Self {
            vehicle: VehicleParams::default(),
            supervisor: SupervisorParams::default(),
            estimator: EstimatorParams::default(),
            abs: AbsParams::default(),
            actuator: ActuatorParams::identified(ecb),
            faults: FaultParams::default(),
        }
    }
}

/// Freshness and fault handling of the controller node (docs/hil.md).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FaultParams {
    /// A 1 ms sensor message older than this is stale (5 cycles).
    pub sensor_timeout_ms: u32,
    /// Largest alive-counter gap still accepted (1 = none may be lost).
    pub max_counter_gap: u8,
    /// With the pedal frame stale, the last good pedal is held this long,
    /// then taken as released.
    pub pedal_hold_ms: u32,
    /// Duty per unit pedal on a wheel whose speed is unknown (no ABS, no
    /// torque map): moderate, open-loop braking the driver still modulates.
    pub backup_duty_per_pedal: f64,
    /// A wheel whose speed has gone stale keeps its last duty and its slip
    /// law's state this long (a gap of a few frames); only after it does the
    /// law reset and the backup duty apply.
    pub speed_hold_ms: u32,
    /// The bus's round trip that the coil monitor allows for beyond the
    /// built-in in-process bus's (a duty frame out, the current frame
    /// back: both latencies and both jitters, in whole milliseconds). Set
    /// it to a rig's measured figure; the monitor also allows for the
    /// in-process bus's `[bus]` delays, wherever it runs.
    pub round_trip_ms: u32,
}

impl Default for FaultParams {
    fn default() -> Self {
        Self {
            sensor_timeout_ms: 5,
            max_counter_gap: 3,
            pedal_hold_ms: 500,
            backup_duty_per_pedal: 0.3,
            speed_hold_ms: 30,
            round_trip_ms: 0,
        }
    }
}

/// Sensor values for one step, with their validity (freshness and E2E).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ControllerInputs {
    /// Wheel angular speeds.
    pub wheel_speed_radps: Wheels<f64>,
    /// Coil currents.
    pub current_a: Wheels<f64>,
    /// Longitudinal accelerometer.
    pub long_accel_mps2: f64,
    /// Pedal travel 0..1.
    pub pedal: f64,
    /// Per wheel: the speed is fresh and passed E2E.
    pub speed_ok: Wheels<bool>,
    /// Per wheel: the coil current is fresh and passed E2E.
    pub current_ok: Wheels<bool>,
    /// Pedal and accelerometer are fresh and passed E2E.
    pub chassis_ok: bool,
    /// The wheel speeds are those of an earlier step: no new wheel-speed
    /// frame came since (a lost or late frame, a stalled sender, a step
    /// that catches up after a stall of this thread). Only their timing
    /// says so; a new frame may repeat a value.
    pub speed_held: bool,
}

/// What one step decides.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ControllerOutputs {
    /// ECB duty ratio per wheel, 0..1.
    pub duty: Wheels<f64>,
    /// ABS mode per wheel.
    pub abs_active: Wheels<bool>,
    /// Torque command per wheel after ABS.
    pub torque_cmd_nm: Wheels<f64>,
    /// Driver's torque per wheel (supervisory controller).
    pub driver_torque_nm: Wheels<f64>,
    /// Estimated vehicle speed.
    pub est_speed_mps: f64,
    /// Estimated slip per wheel.
    pub slip: Wheels<f64>,
    /// Current reference per wheel.
    pub current_ref_a: Wheels<f64>,
    /// Friction estimate per wheel.
    pub mu_est: Wheels<f64>,
    /// Wheel released for a speed probe, if any.
    pub probe: Option<Wheel>,
}

/// A speed probe in progress: one rear wheel released until it rolls free.
#[derive(Debug, Clone, Copy)]
struct Probe {
    wheel: Wheel,
    elapsed_s: f64,
    /// How long its brake torque has been let go, running.
    released_s: f64,
    /// Ticks running that the wheel has decelerated with the vehicle.
    steady_ticks: u32,
    /// Samples fed to the estimator.
    settled_ticks: u32,
}

/// A released wheel is taken as rolling free once it has been released this
/// long (coil current decay, filter lag) and decelerates with the vehicle,
/// within [`PROBE_ACCEL_BAND_MPS2`], for [`PROBE_STEADY_TICKS`] running: a
/// wheel still braking (its release late on a slow bus) decelerates
/// faster, one spinning up decelerates slower.
const PROBE_MIN_S: f64 = 0.04;
/// How far a free-rolling wheel's deceleration may be from the vehicle's
/// (rolling resistance, the observer's noise: within 0.6 m/s^2 measured).
const PROBE_ACCEL_BAND_MPS2: f64 = 1.0;
/// Ticks running within the band before the wheel's speed is a sample.
const PROBE_STEADY_TICKS: u32 = 3;
/// How long the brake must have been let go before the wheel's filtered
/// acceleration says anything of it: the observer's two 8 ms filters.
const PROBE_RELEASED_S: f64 = 0.025;
/// A released wheel's brake torque, as a friction share of its load, below
/// which its tire holds no more than a rolling wheel's slip (on ice, 0.05
/// at its peak, a share of 0.02 is a slip of about 1 %).
const PROBE_RELEASED_MU: f64 = 0.02;
/// Ticks of free-rolling speed fed to the estimator per probe.
const PROBE_SAMPLES: u32 = 10;

/// Fewest steps the unfiltered wheel acceleration is taken over: one step
/// is mostly the reading's noise.
const RAW_ACCEL_MIN_STEPS: usize = 2;

/// The brake controller.
#[derive(Debug)]
pub struct Controller {
    params: ControllerParams,
    vehicle: VehicleParams,
    estimator: SpeedEstimator,
    observers: [FrictionObserver; 4],
    slopes: [SlopeEstimator; 4],
    peak_slopes: [SlopeEstimator; 4],
    /// Each wheel-speed reading's measured noise.
    noise: [noise::SpeedNoise; 4],
    laws: [Box<dyn SlipLaw>; 4],
    drives: [EcbDriveController; 4],
    accel_filtered_mps2: f64,
    /// Wheel linear speeds low-passed for the speed estimate (`None` until
    /// the first valid reading).
    wheel_lpf_mps: Wheels<Option<f64>>,
    /// The wheel-speed message's cycle, s (1 ms unless the rig's is slower).
    speed_cycle_s: f64,
    last_pedal: f64,
    pedal_stale_s: f64,
    probe: Option<Probe>,
    unobserved_s: f64,
    probe_left_next: bool,
    /// Per wheel: how long its speed has been stale.
    speed_stale_s: [f64; 4],
    /// Per wheel: the last duty and command while its speed was good.
    held: [(f64, f64); 4],
    /// What the front wheels found, for the rear ones.
    preview: preview::AxlePreview,
}

/// The tire forces of one step, as the controller models them.
#[derive(Debug, Clone, Copy)]
struct Forces {
    /// Friction per wheel (estimated or piecewise, as configured).
    mu: Wheels<f64>,
    /// Friction per wheel of the piecewise model with the configured alpha.
    piecewise: Wheels<f64>,
    /// sum_j mu_j Fz_j.
    total_n: f64,
    /// sum_j piecewise_j Fz_j.
    total_piecewise_n: f64,
}

/// Below this fraction of the target slip the friction estimate follows its
/// observation fast both ways (see [`Track::Fast`]).
const FAST_TRACK_BELOW: f64 = 1.0;

/// A wheel in ABS mode whose slip is more than this many boundary layers
/// `phi` above the target is running into lock (slip 0.4 by default: past
/// the friction peak of every built-in surface but dry cobblestone's, at
/// 0.4 itself), and its friction estimate falls at once to what the torque
/// balance observes (see [`Track::Release`]). One layer (0.3) gave about
/// the same locks but cost `smc-adaptive` 1.3 % on the wet-jennite/dry
/// asphalt washboard at 50 km/h (it then stopped longer than no ABS).
/// Only with a fresh wheel speed and above
/// [`laws::smc::LEAD_FULL_SPEED_MPS`]: below it the tone wheel's edges are
/// 10 ms or more apart and one late edge reads as a deep slip (the lead
/// fades there for the same reason).
const RUNAWAY_LAYERS: f64 = 2.0;

/// A wheel in ABS mode whose slip is more than this many boundary layers
/// below the target (slip 0.05 by default: deep in the linear range of
/// every surface but snow and ice, whose peaks are near it) follows a large
/// rise of the observed friction at once (see [`Track::Apply`]). Only with
/// a valid current: on the open loop's reference the observation follows
/// the command and would ratchet it up (with the raw observation and
/// without this condition, the stuck-current fault on snow locked 1.5 s).
/// One layer (0.1) fixed the same claims at seed 1 but failed new ones at
/// seeds 2 and 3 (docs/models.md section 3.3).
const APPLY_LAYERS: f64 = 1.5;

/// Time constant of the wheel-speed filter in front of the speed estimator.
const WHEEL_LPF_TAU_S: f64 = 0.008;

/// Standard deviations of a low-passed wheel speed's measured noise taken
/// off it before it can be the fastest wheel the speed estimate follows.
/// The fastest of four reads high by about one (the mean of the largest of
/// four normal draws is 1.03 sigma), and the estimator follows a wheel
/// above its prediction more closely than one below, so the estimate
/// ratchets up on noise. At 2 rad/s of noise (40 times the default), with
/// the noise margin of the slip laws, brakes were let go in 11 of 64 stops
/// without it and in none with one or two sigmas (mean ratio 1.111, 1.077,
/// 1.064); without the margin, in 58, 47 and 2. At the default noise it is
/// 1 cm/s (docs/models.md 3.2 and 3.4).
const FASTEST_NOISE_SIGMAS: f64 = 2.0;

/// Time constant of the accelerometer filter used for load transfer.
const ACCEL_TAU_S: f64 = 0.02;
/// Slip denominator floor (matches the plant's default).
const SLIP_SPEED_FLOOR_MPS: f64 = 1.0;

/// One friction observer per wheel, for the controller's tone wheels.
fn observers(e: &EstimatorParams) -> [FrictionObserver; 4] {
    [(); 4].map(|_| FrictionObserver::with_tone_wheel(e.tone_wheel_teeth))
}

impl Controller {
    /// A controller with these parameters (its vehicle model is
    /// `params.vehicle`); the slip law is `params.abs.kind`.
    pub fn new(params: &ControllerParams) -> Self {
        Self {
            params: params.clone(),
            vehicle: params.vehicle.clone(),
            estimator: SpeedEstimator::default(),
            observers: observers(&params.estimator),
            slopes: Default::default(),
            peak_slopes: Default::default(),
            noise: Default::default(),
            laws: [(); 4].map(|_| params.abs.kind.build()),
            drives: Default::default(),
            accel_filtered_mps2: 0.0,
            wheel_lpf_mps: Wheels::splat(None),
            speed_cycle_s: crate::time::PERIOD_1KHZ.as_secs_f64(),
            last_pedal: 0.0,
            pedal_stale_s: 0.0,
            probe: None,
            unobserved_s: 0.0,
            probe_left_next: false,
            speed_stale_s: [0.0; 4],
            held: [(0.0, 0.0); 4],
            preview: preview::AxlePreview::default(),
        }
    }

    /// The cycle of the wheel-speed message on this rig (1 ms by
    /// default): `smc`'s proportional reaching acts only on a slip
    /// measured every millisecond (`smc::reaching`).
    pub fn set_wheel_speed_cycle(&mut self, cycle: std::time::Duration) {
        self.speed_cycle_s = cycle.as_secs_f64().max(1e-4);
    }

    /// The parameters.
    pub fn params(&self) -> &ControllerParams {
        &self.params
    }

    /// Back to the state [`Controller::new`] gives, with the same
    /// parameters and laws, in place: nothing allocates, so the real-time
    /// tick may call it (a node re-arming after its inputs fell silent).
    pub fn reset(&mut self) {
        self.estimator = SpeedEstimator::default();
        self.observers = observers(&self.params.estimator);
        self.slopes = Default::default();
        self.peak_slopes = Default::default();
        self.noise = Default::default();
        for law in &mut self.laws {
            law.reset();
        }
        self.drives = Default::default();
        self.accel_filtered_mps2 = 0.0;
        self.wheel_lpf_mps = Wheels::splat(None);
        self.last_pedal = 0.0;
        self.pedal_stale_s = 0.0;
        self.probe = None;
        self.unobserved_s = 0.0;
        self.probe_left_next = false;
        self.speed_stale_s = [0.0; 4];
        self.held = [(0.0, 0.0); 4];
        self.preview = preview::AxlePreview::default();
    }

    /// The pedal, held for `pedal_hold_ms` while stale, then released.
    fn pedal(&mut self, inp: &ControllerInputs, dt_s: f64) -> f64 {
        let pedal = if inp.chassis_ok {
            self.pedal_stale_s = 0.0;
            inp.pedal
        } else {
            self.pedal_stale_s += dt_s;
            if self.pedal_stale_s * 1000.0 > f64::from(self.params.faults.pedal_hold_ms) {
                0.0
            } else {
                self.last_pedal
            }
        };
        self.last_pedal = pedal;
        pedal
    }

    /// Vehicle speed from the fastest valid wheel, the accelerometer and the
    /// probes; returns it with the normal loads it implies.
    fn estimate_speed(&mut self, inp: &ControllerInputs, braking: bool, dt_s: f64) -> (f64, Wheels<f64>) {
        let r = self.vehicle.wheel_radius_m;
        let accel = if inp.chassis_ok { inp.long_accel_mps2 } else { self.accel_filtered_mps2 };
        // Each wheel low-passed, its lag made good with the vehicle's
        // deceleration: the fastest of four noisy wheels reads high by about
        // one noise sigma, and the estimator trusts a wheel above it.
        let k = dt_s / (WHEEL_LPF_TAU_S + dt_s);
        // The filter passes `k / (2 - k)` of a white input's variance.
        let lpf_noise_gain = (k / (2.0 - k)).sqrt();
        let mut fastest: Option<f64> = None;
        let mut fastest_in_abs = false;
        for w in Wheel::ALL {
            if !inp.speed_ok[w] {
                self.wheel_lpf_mps[w] = None;
                continue;
            }
            let z = inp.wheel_speed_radps[w] * r;
            let f = self.wheel_lpf_mps[w].map_or(z, |f| f + k * (z - f));
            self.wheel_lpf_mps[w] = Some(f);
            // Less the low-passed reading's own noise (its measured sigma
            // through the filter): the fastest of four reads high by about
            // one sigma, and the estimator follows a wheel above it more
            // than one below.
            let lpf_sigma_mps = self.noise[w as usize].sigma_radps() * r * lpf_noise_gain;
            let lead = f + WHEEL_LPF_TAU_S * self.accel_filtered_mps2.min(0.0) - FASTEST_NOISE_SIGMAS * lpf_sigma_mps;
            if fastest.is_none_or(|m| lead > m) {
                fastest = Some(lead);
                fastest_in_abs = self.laws[w as usize].active();
            }
        }
        let probe_mps = self.advance_probe(inp, braking, dt_s);
        let speed = self.estimator.step(&self.params.estimator, accel, fastest, braking, probe_mps, dt_s);
        // A wheel that ABS holds below the prediction by more than the
        // gate's relative part is no sight of the vehicle's speed, though
        // the gate's fixed part (9 % of the speed at 16 km/h) lets it be
        // used: counted as one, it kept the probes away while the estimate
        // rode down with the wheels on ice (docs/models.md 3.2).
        let e = &self.estimator;
        let slipping = fastest_in_abs && e.wheel_below_share > self.params.estimator.gate_fraction;
        let seen = e.wheel_used && !slipping;
        self.unobserved_s = if braking && !seen { self.unobserved_s + dt_s } else { 0.0 };
        self.accel_filtered_mps2 += dt_s / (ACCEL_TAU_S + dt_s) * (accel - self.accel_filtered_mps2);
        (speed, self.vehicle.normal_loads_n(self.accel_filtered_mps2 - self.estimator.bias_mps2()))
    }

    /// Friction per wheel: alpha_i min(kappa_i, kappa_th) with alpha_i the
    /// configured slope, or estimated from the wheel's torque balance as
    /// mu_obs / min(kappa_i, kappa_th), which makes the term mu_obs.
    fn friction(
        &mut self,
        inp: &ControllerInputs,
        out: &mut ControllerOutputs,
        loads: &Wheels<f64>,
        dt_s: f64,
    ) -> Wheels<f64> {
        let (p, r) = (&self.params, self.vehicle.wheel_radius_m);
        let inertia = self.vehicle.wheel_inertia_kgm2();
        let mut mu = Wheels::splat(0.0);
        for (i, w) in Wheel::ALL.into_iter().enumerate() {
            let tb = self.brake_torque_nm(inp, w);
            let track = if out.probe == Some(w) {
                Track::Hold
            } else if self.laws[i].active()
                && inp.speed_ok[w]
                && inp.current_ok[w]
                && out.slip[w] < p.abs.target_slip - APPLY_LAYERS * p.abs.phi
            {
                Track::Apply
            } else if !self.laws[i].active() || out.slip[w] < FAST_TRACK_BELOW * p.abs.target_slip {
                Track::Fast
            } else if inp.speed_ok[w]
                && out.est_speed_mps > laws::smc::LEAD_FULL_SPEED_MPS
                && out.slip[w] > p.abs.target_slip + RUNAWAY_LAYERS * p.abs.phi
            {
                Track::Release
            } else {
                Track::Slow
            };
            let observed = self.observers[i].step(inp.wheel_speed_radps[w], tb, inertia[w], loads[w], r, track, dt_s);
            out.mu_est[w] = observed;
            let matched_slip = self.observers[i].matched_slip(out.slip[w], dt_s);
            if out.driver_torque_nm[w] > 0.0 && inp.speed_ok[w] {
                self.slopes[i].update(matched_slip, self.observers[i].matched_mu, dt_s);
                self.peak_slopes[i].update(matched_slip, self.observers[i].slope_mu, dt_s);
            } else {
                self.slopes[i].reset();
                self.peak_slopes[i].reset();
            }
            mu[w] = if p.abs.estimate_alpha && inp.speed_ok[w] {
                observed
            } else {
                observer::piecewise_mu(p.abs.alpha, out.slip[w], p.abs.target_slip)
            };
        }
        mu
    }

    /// One control period.
    ///
    /// Degraded modes (docs/hil.md): a wheel with no valid speed gets no ABS
    /// and an open-loop backup duty (pedal x `backup_duty_per_pedal`); a
    /// wheel with no valid current runs its current loop open
    /// (feed-forward); a stale pedal is held for `pedal_hold_ms`, then taken
    /// as released.
    pub fn step(&mut self, inp: &ControllerInputs, dt_s: f64) -> ControllerOutputs {
        let pedal = self.pedal(inp, dt_s);
        let bias = self.estimator.bias_mps2();
        let driver = supervisor::driver_torques_nm(
            &self.params.supervisor,
            &self.vehicle,
            pedal,
            self.accel_filtered_mps2 - bias,
        );
        let braking = driver.iter().any(|t| *t > 0.0);
        let (speed, loads) = self.estimate_speed(inp, braking, dt_s);
        let probed = self.probe.map(|pr| pr.wheel);
        let mut out =
            ControllerOutputs { driver_torque_nm: driver, est_speed_mps: speed, probe: probed, ..Default::default() };
        self.preview.advance(speed, dt_s);
        if !braking {
            self.preview.clear();
        }
        let (r, denom) = (self.vehicle.wheel_radius_m, speed.max(SLIP_SPEED_FLOOR_MPS));
        for (i, w) in Wheel::ALL.into_iter().enumerate() {
            out.slip[w] = ((speed - r * inp.wheel_speed_radps[w]) / denom).clamp(-1.0, 1.0);
            if inp.speed_ok[w] {
                self.noise[i].update(inp.wheel_speed_radps[w], inp.speed_held, dt_s);
            } else {
                self.noise[i].gap();
            }
        }
        let mu = self.friction(inp, &mut out, &loads, dt_s);
        let abs_p = &self.params.abs;
        let piecewise = out.slip.map(|s| observer::piecewise_mu(abs_p.alpha, s, abs_p.target_slip));
        let total_force: f64 = Wheel::ALL.into_iter().map(|w| mu[w] * loads[w]).sum();
        let forces = Forces {
            mu,
            piecewise,
            total_n: total_force,
            total_piecewise_n: Wheel::ALL.into_iter().map(|w| piecewise[w] * loads[w]).sum(),
        };
        for (i, w) in Wheel::ALL.into_iter().enumerate() {
            if !inp.speed_ok[w] {
                self.speed_stale_s[i] += dt_s;
                if self.speed_stale_s[i] * 1000.0 <= f64::from(self.params.faults.speed_hold_ms) {
                    // A gap of a few frames: ride through it on the last
                    // command, the law's state kept (resetting it would
                    // hand the wheel the driver's full torque on return).
                    (out.duty[w], out.torque_cmd_nm[w]) = self.held[i];
                    out.abs_active[w] = self.laws[i].active();
                    out.current_ref_a[w] = self.drives[i].current_ref_a;
                    continue;
                }
                // No speed: neither slip nor the torque map can be evaluated.
                self.laws[i].reset();
                out.torque_cmd_nm[w] = driver[w];
                out.duty[w] = (pedal * self.params.faults.backup_duty_per_pedal).clamp(0.0, 1.0);
                out.current_ref_a[w] = 0.0;
                continue;
            }
            self.speed_stale_s[i] = 0.0;
            let state = self.wheel_state(inp, &out, w, &forces, loads[w]);
            let mut cmd = if probed == Some(w) {
                // Released for the probe; the law is frozen.
                0.0
            } else {
                self.laws[i].step(&self.params.abs, &state, dt_s)
            };
            if w.is_front() {
                self.preview.front(w, self.laws[i].diving(), state.mu);
            } else if let Some(cap_mu) = self.preview.rear_cap_mu(w, self.vehicle.wheelbase_m) {
                // The surface its front wheel dived on is coming.
                cmd = cmd.min(cap_mu * state.normal_load_n * state.radius_m);
            }
            out.abs_active[w] = self.laws[i].active();
            out.torque_cmd_nm[w] = cmd;
            let current = inp.current_ok[w].then_some(inp.current_a[w]);
            out.duty[w] = self.drives[i].step(&self.params.actuator, cmd, inp.wheel_speed_radps[w], current, dt_s);
            out.current_ref_a[w] = self.drives[i].current_ref_a;
            self.held[i] = (out.duty[w], cmd);
        }
        out
    }

    /// What the slip law sees of wheel `w` this step.
    fn wheel_state(
        &self,
        inp: &ControllerInputs,
        out: &ControllerOutputs,
        w: Wheel,
        f: &Forces,
        load_n: f64,
    ) -> WheelState {
        let v = &self.vehicle;
        WheelState {
            radius_m: v.wheel_radius_m,
            inertia_kgm2: v.wheel_inertia_kgm2()[w],
            mass_kg: v.mass_kg,
            speed_mps: out.est_speed_mps,
            omega_radps: inp.wheel_speed_radps[w],
            slip: out.slip[w],
            normal_load_n: load_n,
            mu: f.mu[w],
            total_tire_force_n: f.total_n,
            mu_piecewise: f.piecewise[w],
            total_piecewise_force_n: f.total_piecewise_n,
            wheel_accel_radps2: self.observers[w as usize].omega_dot_radps2(),
            friction_slope: self.slopes[w as usize].slope(),
            peak_slope: self.peak_slopes[w as usize].slope(),
            driver_nm: out.driver_torque_nm[w],
            available_nm: self.params.actuator.torque_map.max_torque_nm(inp.wheel_speed_radps[w]),
            speed_cycle_s: self.speed_cycle_s,
            slip_noise: self.noise[w as usize].slip_sigma(v.wheel_radius_m, out.est_speed_mps, SLIP_SPEED_FLOOR_MPS),
            raw_wheel_accel: self.raw_wheel_accel(inp, w),
        }
    }

    /// Wheel `w`'s unfiltered acceleration over one tone-wheel edge interval
    /// (at least [`RAW_ACCEL_MIN_STEPS`] steps) and its noise, on a rig that
    /// sends its wheel speeds every control step; `None` on a slower one,
    /// where a held frame would read as a wheel at constant speed.
    fn raw_wheel_accel(&self, inp: &ControllerInputs, w: Wheel) -> Option<(f64, f64)> {
        if self.speed_cycle_s > laws::smc::REACH_CYCLE_S || !inp.speed_ok[w] {
            return None;
        }
        let dt_s = self.noise[w as usize].step_s();
        let edge_s = self.observers[w as usize].edge_interval_s(inp.wheel_speed_radps[w]);
        let steps = if dt_s > 0.0 { (edge_s / dt_s).round() as usize } else { 0 };
        self.noise[w as usize].raw_accel_radps2(steps.max(RAW_ACCEL_MIN_STEPS))
    }

    /// Wheel `w`'s brake torque: the torque map at its measured current. An
    /// invalid current (a stuck or failed sensor) says nothing of the brake
    /// torque: the open loop's own reference stands in.
    fn brake_torque_nm(&self, inp: &ControllerInputs, w: Wheel) -> f64 {
        let current_a = if inp.current_ok[w] { inp.current_a[w] } else { self.drives[w as usize].current_ref_a };
        self.params.actuator.torque_map.torque_nm(inp.wheel_speed_radps[w], current_a)
    }

    /// Runs the speed probe: starts one when braking has gone
    /// `probe_interval_s` without a usable wheel while ABS is working, and
    /// returns the released wheel's speed once it rolls free.
    fn advance_probe(&mut self, inp: &ControllerInputs, braking: bool, dt_s: f64) -> Option<f64> {
        let p = &self.params;
        let r = self.vehicle.wheel_radius_m;
        let abs_on = self.laws.iter().any(|l| l.active());
        let enabled = p.estimator.probe_interval_s > 0.0 && self.laws.iter().any(|l| l.modulates());
        if !(enabled && braking && abs_on && self.estimator.speed_mps() > p.abs.min_speed_mps) {
            self.probe = None;
            return None;
        }
        if let Some(mut pr) = self.probe {
            pr.elapsed_s += dt_s;
            let w = pr.wheel;
            if !inp.speed_ok[w] || pr.elapsed_s > p.estimator.probe_max_s {
                // Did not roll free in time (a slow spin-up on ice): no sample.
                self.probe = None;
                return None;
            }
            // Rolling free: the wheel decelerates with the vehicle instead of
            // spinning up.
            let wheel_accel = self.observers[w as usize].omega_dot_radps2() * r;
            // Its brake let go: on a slow bus the coil is still carrying
            // current well after the release was sent, and the wheel's
            // deceleration crosses the vehicle's on its way from braking
            // to spinning up. A failed current sensor leaves the
            // reference (zero once released).
            let brake_nm = self.brake_torque_nm(inp, w);
            let load_n = self.vehicle.normal_loads_n(self.accel_filtered_mps2)[w];
            let released = brake_nm <= PROBE_RELEASED_MU * load_n * r;
            pr.released_s = if released { pr.released_s + dt_s } else { 0.0 };
            let steady = pr.released_s >= PROBE_RELEASED_S
                && (wheel_accel - self.accel_filtered_mps2).abs() <= PROBE_ACCEL_BAND_MPS2;
            pr.steady_ticks = if pr.elapsed_s >= PROBE_MIN_S && steady { pr.steady_ticks + 1 } else { 0 };
            let sample = pr.steady_ticks >= PROBE_STEADY_TICKS;
            if sample {
                pr.settled_ticks += 1;
            }
            self.probe = (pr.settled_ticks < PROBE_SAMPLES).then_some(pr);
            return sample.then(|| inp.wheel_speed_radps[w] * r);
        }
        if self.unobserved_s >= p.estimator.probe_interval_s {
            let wheel = if self.probe_left_next { Wheel::RL } else { Wheel::RR };
            self.probe_left_next = !self.probe_left_next;
            if inp.speed_ok[wheel] {
                self.probe = Some(Probe { wheel, elapsed_s: 0.0, released_s: 0.0, steady_ticks: 0, settled_ticks: 0 });
                self.unobserved_s = 0.0;
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;

    #[test]
    fn a_short_speed_gap_is_ridden_through_and_a_long_one_falls_back() {
        let cfg = Config::default();
        let mut ctrl = Controller::new(&cfg.controller);
        // Rolling at 100 km/h, then the wheels slow while the truck does not:
        // the slip grows and ABS takes over.
        let rolling = 27.78 / cfg.controller.vehicle.wheel_radius_m;
        let mut inp = ControllerInputs {
            wheel_speed_radps: Wheels::splat(rolling),
            current_a: Wheels::splat(0.0),
            long_accel_mps2: 0.0,
            pedal: 0.0,
            speed_ok: Wheels::splat(true),
            current_ok: Wheels::splat(true),
            chassis_ok: true,
            speed_held: false,
        };
        for _ in 0..200 {
            ctrl.step(&inp, 1e-3);
        }
        inp.pedal = 1.0;
        inp.long_accel_mps2 = -8.0;
        let mut out = ctrl.step(&inp, 1e-3);
        for k in 0..300 {
            inp.wheel_speed_radps = Wheels::splat(rolling * (1.0 - 0.3 * f64::from(k.min(100)) / 100.0));
            out = ctrl.step(&inp, 1e-3);
        }
        assert!(out.abs_active.iter().all(|a| *a), "ABS should be on: {out:?}");
        let held = out.duty;
        inp.speed_ok = Wheels::splat(false);
        for _ in 0..20 {
            out = ctrl.step(&inp, 1e-3);
            assert_eq!(out.duty, held, "a 20 ms gap keeps the last duty");
            assert!(out.abs_active.iter().all(|a| *a), "and the law's state");
        }
        for _ in 0..20 {
            out = ctrl.step(&inp, 1e-3);
        }
        let backup = cfg.controller.faults.backup_duty_per_pedal;
        assert!(out.duty.iter().all(|d| (d - backup).abs() < 1e-12), "after 40 ms the backup duty: {:?}", out.duty);
        assert!(out.abs_active.iter().all(|a| !a));
    }
}
