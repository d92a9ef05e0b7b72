//! The plant emulator: vehicle longitudinal dynamics with load transfer,
//! four wheels, Burckhardt tires, ECB coils and torque, sensors.
//!
//! Pure code: [`Plant::step`] advances by one control period with fixed
//! substeps and returns what the sensors read. Deterministic for a seed.

pub mod ecb;
pub mod road;
pub mod sensors;
pub mod tire;

use crate::vehicle::VehicleParams;
use crate::wheel::{Wheel, Wheels};
pub use ecb::EcbParams;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use road::Road;
pub use sensors::SensorParams;
use sensors::{Noise, ToneWheel};
use serde::{Deserialize, Serialize};

/// Plant emulator settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlantSettings {
    /// Integration substeps per 1 ms tick (10 gives 10 kHz).
    pub substeps: u32,
    /// Speed below which the tire slip uses this floor as its denominator
    /// (keeps the wheel equation well-posed near standstill).
    pub slip_speed_floor_mps: f64,
    /// The vehicle is at standstill below this speed (ends a run).
    pub standstill_speed_mps: f64,
    /// What the emulated ECB drivers do when duty frames stop arriving.
    pub duty_timeout_action: DutyTimeoutAction,
    /// Duty frames missing for this long trigger `duty_timeout_action`.
    pub duty_timeout_ms: u32,
    /// Duty per unit pedal in the `pedal-backup` safe state (0..1).
    pub backup_duty_per_pedal: f64,
}

impl Default for PlantSettings {
    fn default() -> Self {
        Self {
            substeps: 4,
            slip_speed_floor_mps: 1.0,
            standstill_speed_mps: 0.1,
            duty_timeout_action: DutyTimeoutAction::PedalBackup,
            duty_timeout_ms: 10,
            backup_duty_per_pedal: 0.3,
        }
    }
}

/// Safe state of the ECB drivers when the controller goes silent.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DutyTimeoutAction {
    /// All coils off (no ECB braking).
    Off,
    /// Hold the last good duty.
    Hold,
    /// A fixed, moderate duty proportional to the pedal on every wheel
    /// (`backup_duty_per_pedal`): braking the driver can modulate, low enough
    /// not to lock a wheel on a high-friction road.
    PedalBackup,
}

/// Per wheel, the state of the ECB coil the plant steps (fault injection).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum CoilFault {
    /// Healthy.
    #[default]
    None,
    /// Open: no current flows, no torque.
    Open,
    /// Shorted: no field current, no torque (the driver's current sensor
    /// sees an overcurrent: the fault injector sets that reading).
    Short,
}

/// What drives the plant during one step.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PlantInputs {
    /// ECB PWM duty ratio per wheel, 0..1 (averaged: the PWM frequency is far
    /// above the coil's bandwidth).
    pub duty: Wheels<f64>,
    /// Driver's pedal, 0..1 (only sensed, the ECBs do the braking).
    pub pedal: f64,
}

/// What the sensors read at the end of a step.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SensorReadings {
    /// Tone-wheel wheel speeds.
    pub wheel_speed_radps: Wheels<f64>,
    /// Coil currents.
    pub current_a: Wheels<f64>,
    /// Longitudinal accelerometer.
    pub long_accel_mps2: f64,
    /// Pedal sensor.
    pub pedal: f64,
}

/// The true state, for instrumentation and scoring.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Truth {
    /// Time since the start.
    pub time_s: f64,
    /// Distance of the front axle from the start.
    pub distance_m: f64,
    /// Vehicle speed.
    pub speed_mps: f64,
    /// Vehicle acceleration (negative when braking).
    pub accel_mps2: f64,
    /// Wheel angular speeds.
    pub omega_radps: Wheels<f64>,
    /// Kinematic slip (V - R w) / V (0 at standstill).
    pub slip: Wheels<f64>,
    /// Coil currents.
    pub current_a: Wheels<f64>,
    /// ECB brake torque.
    pub brake_torque_nm: Wheels<f64>,
    /// Normal loads.
    pub normal_load_n: Wheels<f64>,
    /// Longitudinal tire forces (positive: braking the vehicle).
    pub tire_force_n: Wheels<f64>,
    /// Peak friction of the surface under each wheel.
    pub peak_mu: Wheels<f64>,
    /// Whether the vehicle has come to rest.
    pub stopped: bool,
}

/// The plant emulator.
#[derive(Debug, Clone)]
pub struct Plant {
    vehicle: VehicleParams,
    ecb: EcbParams,
    settings: PlantSettings,
    road: Road,
    rng: ChaCha8Rng,
    tone: [ToneWheel; 4],
    edge_jitter: Noise,
    noise_speed: Noise,
    noise_current: Noise,
    noise_accel: Noise,
    accel_bias_mps2: f64,
    inertia: Wheels<f64>,
    truth: Truth,
    /// Per wheel: 1 for a healthy coil, 0 for an open or shorted one.
    coil_live: Wheels<f64>,
    /// The substep `coil_decay` was last worked out for, and its value.
    coil_decay: (f64, f64),
}

impl Plant {
    /// A plant rolling at `speed_mps` (wheels free-rolling) at the start of `road`.
    pub fn new(
        vehicle: &VehicleParams,
        ecb: &EcbParams,
        sensors: &SensorParams,
        settings: &PlantSettings,
        road: Road,
        speed_mps: f64,
        seed: u64,
    ) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let omega = speed_mps / vehicle.wheel_radius_m;
        let tone = [0; 4].map(|_| ToneWheel::new(sensors.tone_wheel_teeth, omega, &mut rng));
        let normal = vehicle.normal_loads_n(0.0);
        let mut truth = Truth {
            speed_mps,
            omega_radps: Wheels::splat(omega),
            normal_load_n: normal,
            stopped: speed_mps <= settings.standstill_speed_mps,
            ..Truth::default()
        };
        for w in Wheel::ALL {
            truth.peak_mu[w] = road.tire_and_peak_at(axle_position(&truth, vehicle, w), w.is_left()).1;
        }
        Self {
            vehicle: vehicle.clone(),
            ecb: ecb.clone(),
            settings: settings.clone(),
            road,
            rng,
            tone,
            edge_jitter: Noise::new(sensors.edge_jitter_s),
            noise_speed: Noise::new(sensors.wheel_speed_noise_radps),
            noise_current: Noise::new(sensors.current_noise_a),
            noise_accel: Noise::new(sensors.accel_noise_mps2),
            accel_bias_mps2: sensors.accel_bias_mps2,
            inertia: vehicle.wheel_inertia_kgm2(),
            truth,
            coil_live: Wheels::splat(1.0),
            coil_decay: (f64::NAN, 0.0),
        }
    }

    /// The true state.
    pub fn truth(&self) -> &Truth {
        &self.truth
    }

    /// Sets the coils' faults from the next step on.
    pub fn set_coil_faults(&mut self, faults: Wheels<CoilFault>) {
        self.coil_live = faults.map(|f| if f == CoilFault::None { 1.0 } else { 0.0 });
    }

    /// The road.
    pub fn road(&self) -> &Road {
        &self.road
    }

    /// Advances by `dt_s` (one control period) in `settings.substeps` fixed
    /// substeps; returns the sensor readings at the end.
    pub fn step(&mut self, inputs: &PlantInputs, dt_s: f64) -> SensorReadings {
        let n = self.settings.substeps.max(1);
        let h = dt_s / f64::from(n);
        let coil_decay = self.coil_decay(h);
        let v = &self.vehicle;
        let r = v.wheel_radius_m;
        let full = self.ecb.full_current_a();
        // What drives each coil is the same in every substep of the step.
        let coil_target = Wheel::ALL.map(|w| inputs.duty[w].clamp(0.0, 1.0) * full * self.coil_live[w]);
        let coil_keep = Wheel::ALL.map(|w| coil_decay * self.coil_live[w]);
        // The peak friction of the surface under each wheel in the last
        // substep that moved (the road works it out once per segment).
        let mut last_peak = [None; 4];
        for _ in 0..n {
            let t = &mut self.truth;
            if t.stopped {
                t.time_s += h;
                for w in Wheel::ALL {
                    let target = inputs.duty[w].clamp(0.0, 1.0) * full;
                    t.current_a[w] = target + (t.current_a[w] - target) * coil_decay;
                }
                continue;
            }
            // Load transfer from the previous substep's deceleration (pitch
            // dynamics neglected: quasi-static).
            t.normal_load_n = v.normal_loads_n(t.accel_mps2);
            let mut total_force = 0.0;
            for (i, w) in Wheel::ALL.into_iter().enumerate() {
                // Coil: exact solution of L di/dt = V d - R i over the substep;
                // the driver's flyback diode keeps i >= 0. Open or shorted: none.
                let target = coil_target[i];
                t.current_a[w] = (target + (t.current_a[w] - target) * coil_keep[i]).max(0.0);

                let (tire, peak_mu) = self.road.tire_and_peak_at(axle_position(t, v, w), w.is_left());
                let road =
                    RoadState { speed_mps: t.speed_mps, accel_mps2: t.accel_mps2, normal_load_n: t.normal_load_n[w] };
                let floor = self.settings.slip_speed_floor_mps;
                let (omega, force, torque) = wheel_substep(
                    t.omega_radps[w],
                    t.current_a[w],
                    &road,
                    &tire,
                    &self.ecb,
                    full,
                    self.inertia[w],
                    r,
                    floor,
                    h,
                );
                t.omega_radps[w] = omega;
                t.brake_torque_nm[w] = torque;
                t.tire_force_n[w] = force;
                last_peak[i] = Some(peak_mu);
                total_force += force;
            }
            let accel = -(total_force + v.resistance_n(t.speed_mps)) / v.mass_kg;
            t.accel_mps2 = accel;
            t.distance_m += (t.speed_mps + 0.5 * accel * h).max(0.0) * h;
            t.speed_mps = (t.speed_mps + accel * h).max(0.0);
            t.time_s += h;
            for (i, w) in Wheel::ALL.into_iter().enumerate() {
                self.tone[i].advance(t.omega_radps[w], h, t.time_s, &self.edge_jitter, &mut self.rng);
                t.slip[w] = if t.speed_mps > 1e-3 {
                    ((t.speed_mps - r * t.omega_radps[w]) / t.speed_mps).clamp(-1.0, 1.0)
                } else {
                    0.0
                };
            }
            if t.speed_mps <= self.settings.standstill_speed_mps {
                t.stopped = true;
                t.accel_mps2 = 0.0;
            }
        }
        for (w, peak_mu) in Wheel::ALL.into_iter().zip(last_peak) {
            self.truth.peak_mu[w] = peak_mu.unwrap_or(self.truth.peak_mu[w]);
        }
        self.read_sensors(inputs.pedal)
    }

    /// One period on a dynamometer: every wheel held at `omega_radps` (the
    /// vehicle rolling with it, no slip), every coil driven at `duty`
    /// whatever the controller sends; the ECB torque is what the dyno
    /// measures. `done` ends the run (the vehicle counts as stopped).
    pub fn step_dyno(&mut self, omega_radps: f64, duty: f64, dt_s: f64, done: bool) -> SensorReadings {
        let n = self.settings.substeps.max(1);
        let h = dt_s / f64::from(n);
        let r = self.vehicle.wheel_radius_m;
        let full = self.ecb.full_current_a();
        let coil_decay = self.coil_decay(h);
        for _ in 0..n {
            let t = &mut self.truth;
            let target = duty.clamp(0.0, 1.0) * full;
            t.speed_mps = omega_radps * r;
            t.accel_mps2 = 0.0;
            t.distance_m += t.speed_mps * h;
            t.time_s += h;
            for (i, w) in Wheel::ALL.into_iter().enumerate() {
                t.current_a[w] = (target + (t.current_a[w] - target) * coil_decay).max(0.0);
                t.omega_radps[w] = omega_radps;
                t.brake_torque_nm[w] = self.ecb.torque_nm(omega_radps, t.current_a[w]);
                t.tire_force_n[w] = 0.0;
                t.slip[w] = 0.0;
                self.tone[i].advance(omega_radps, h, t.time_s, &self.edge_jitter, &mut self.rng);
            }
        }
        self.truth.stopped = done;
        self.read_sensors(0.0)
    }

    /// The coil current's decay over a substep of `h_s`, exp(-h R / L):
    /// worked out on the first step and again only when the substep changes.
    fn coil_decay(&mut self, h_s: f64) -> f64 {
        let (at_h_s, decay) = self.coil_decay;
        if at_h_s.to_bits() == h_s.to_bits() {
            return decay;
        }
        let decay = (-h_s * self.ecb.coil_resistance_ohm / self.ecb.coil_inductance_h).exp();
        self.coil_decay = (h_s, decay);
        decay
    }

    fn read_sensors(&mut self, pedal: f64) -> SensorReadings {
        let t = &self.truth;
        let mut out = SensorReadings { pedal: pedal.clamp(0.0, 1.0), ..SensorReadings::default() };
        for (i, w) in Wheel::ALL.into_iter().enumerate() {
            let reading = self.tone[i].reading_radps(t.time_s);
            out.wheel_speed_radps[w] =
                if reading > 0.0 { (reading + self.noise_speed.sample(&mut self.rng)).max(0.0) } else { 0.0 };
            out.current_a[w] = (t.current_a[w] + self.noise_current.sample(&mut self.rng)).max(0.0);
        }
        out.long_accel_mps2 = t.accel_mps2 + self.accel_bias_mps2 + self.noise_accel.sample(&mut self.rng);
        out
    }
}

/// Road position of a wheel: the front axle is at `distance_m`, the rear one
/// a wheelbase behind, so the front wheels meet a change first.
fn axle_position(t: &Truth, v: &VehicleParams, w: Wheel) -> f64 {
    if w.is_front() {
        t.distance_m
    } else {
        t.distance_m - v.wheelbase_m
    }
}

/// What a wheel's substep needs of the vehicle.
struct RoadState {
    speed_mps: f64,
    accel_mps2: f64,
    normal_load_n: f64,
}

/// One substep of one wheel: its new speed, the tire force and the ECB
/// torque at the start of the substep.
///
/// Linearly implicit Euler on the tire's stiffness (models.md 2.2): the tire
/// force pulls omega towards the slip its torque balances at the rate
/// k = -dω'/dω, where forward Euler needs h k < 2. The step solves the
/// linearised equation implicitly in omega, with the road speed's known
/// change (the previous substep's deceleration) as the equilibrium's drift,
/// so that a wheel tracking its equilibrium slip is stepped without lag.
/// Beyond the friction peak (mu' < 0: the wheel's own instability) it is
/// forward Euler.
#[allow(clippy::too_many_arguments)]
#[inline]
fn wheel_substep(
    omega: f64,
    current_a: f64,
    road: &RoadState,
    tire: &tire::Burckhardt,
    ecb: &EcbParams,
    full_current_a: f64,
    inertia: f64,
    r: f64,
    floor_mps: f64,
    h: f64,
) -> (f64, f64, f64) {
    let v = road.speed_mps;
    let denom = v.max(r * omega).max(floor_mps);
    let slip = (v - r * omega) / denom;
    let (mu, slope) = tire.mu_and_slope(slip);
    let force = mu * road.normal_load_n;
    let torque = ecb.torque_at_full_nm(omega, current_a, full_current_a);
    let omega_dot = (force * r - torque) / inertia;
    let pull = road.normal_load_n * slope.max(0.0) * r / inertia;
    let (ds_domega, ds_dv) = if r * omega > v && r * omega >= floor_mps {
        (-v / (r * omega * omega), 1.0 / (r * omega))
    } else if v >= floor_mps {
        (-r / denom, r * omega / (denom * denom))
    } else {
        (-r / denom, 1.0 / denom)
    };
    let (k, drift) = (-pull * ds_domega, pull * ds_dv * road.accel_mps2);
    ((omega + h * (omega_dot + h * drift) / (1.0 + h * k)).max(0.0), force, torque)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;

    fn plant(surface: &str, speed: f64) -> Plant {
        let c = Config::default();
        let tire = tire::surface(surface).unwrap().tire;
        Plant::new(&c.vehicle, &c.ecb, &c.sensors, &c.plant, Road::uniform(surface, tire), speed, 7)
    }

    #[test]
    fn coasting_slows_only_by_resistance() {
        let mut p = plant("dry-asphalt", 20.0);
        for _ in 0..1000 {
            p.step(&PlantInputs::default(), 1e-3);
        }
        let t = p.truth();
        // The spinning wheels add I / R^2 each to the mass being slowed.
        let v = Config::default().vehicle;
        let inertia: f64 = v.wheel_inertia_kgm2().iter().sum();
        let mass = v.mass_kg + inertia / (v.wheel_radius_m * v.wheel_radius_m);
        let expect = 0.5 * (v.resistance_n(20.0) + v.resistance_n(t.speed_mps)) / mass;
        assert!((20.0 - t.speed_mps - expect).abs() < 0.002, "{} vs {}", t.speed_mps, 20.0 - expect);
        assert!(t.slip.iter().all(|s| s.abs() < 0.01));
    }

    #[test]
    fn full_duty_without_abs_drives_front_slip_high_on_wet_jennite() {
        let mut p = plant("wet-jennite", 27.8);
        let full = PlantInputs { duty: Wheels::splat(1.0), pedal: 1.0 };
        let mut max_front_slip: f64 = 0.0;
        for _ in 0..1500 {
            p.step(&full, 1e-3);
            max_front_slip = max_front_slip.max(p.truth().slip[Wheel::FL]);
        }
        assert!(max_front_slip > 0.7, "{max_front_slip}");
    }

    #[test]
    fn ecb_torque_is_zero_at_standstill_and_follows_current() {
        let e = EcbParams::default();
        assert_eq!(e.torque_nm(0.0, 30.0), 0.0);
        assert!((e.torque_nm(e.critical_speed_radps, e.full_current_a()) - e.peak_torque_nm).abs() < 1e-9);
        assert!(e.torque_nm(20.0, 10.0) < e.torque_nm(20.0, 20.0));
    }

    #[test]
    fn same_seed_same_run() {
        let run = |seed| {
            let c = Config::default();
            let tire = tire::surface("snow").unwrap().tire;
            let mut p = Plant::new(&c.vehicle, &c.ecb, &c.sensors, &c.plant, Road::uniform("snow", tire), 20.0, seed);
            let inp = PlantInputs { duty: Wheels::splat(0.4), pedal: 1.0 };
            (0..300).map(|_| p.step(&inp, 1e-3).wheel_speed_radps[Wheel::FL]).collect::<Vec<_>>()
        };
        assert_eq!(run(3), run(3));
        assert_ne!(run(3), run(4));
    }
}
