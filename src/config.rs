//! Parameters of the vehicle, the ECBs, the sensors and the controllers.
//!
//! Defaults are the Silverado-like values of `docs/models.md`, which gives
//! the source of each. `abs-hil config` prints them as TOML; a file passed
//! with `--config` may set any subset.

use crate::control::actuator::TorqueMap;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Everything a run can be configured with.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// Vehicle body and wheels (the plant, and the controller's nominal model).
    pub vehicle: VehicleParams,
    /// Eddy-current brake, coil and driver (plant).
    pub ecb: EcbParams,
    /// Sensors (plant).
    pub sensors: SensorParams,
    /// Plant emulator settings.
    pub plant: PlantSettings,
    /// Brake controller.
    pub controller: ControllerParams,
}

impl Default for Config {
    fn default() -> Self {
        let ecb = EcbParams::default();
        Self {
            vehicle: VehicleParams::default(),
            controller: ControllerParams::with_identified_map(&ecb),
            ecb,
            sensors: SensorParams::default(),
            plant: PlantSettings::default(),
        }
    }
}

/// Vehicle parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VehicleParams {
    /// Total mass.
    pub mass_kg: f64,
    /// Wheelbase.
    pub wheelbase_m: f64,
    /// Centre-of-gravity height.
    pub cg_height_m: f64,
    /// Share of the static weight on the front axle (0..1).
    pub front_weight_fraction: f64,
    /// Effective rolling radius.
    pub wheel_radius_m: f64,
    /// Spin inertia of a front wheel with ECB rotor and half shaft.
    pub front_wheel_inertia_kgm2: f64,
    /// Spin inertia of a rear wheel with hub ECB rotor.
    pub rear_wheel_inertia_kgm2: f64,
    /// Rolling-resistance coefficient.
    pub rolling_resistance: f64,
    /// Drag coefficient times frontal area.
    pub drag_area_m2: f64,
    /// Air density.
    pub air_density_kgpm3: f64,
}

impl Default for VehicleParams {
    fn default() -> Self {
        Self {
            mass_kg: 2337.0,
            wheelbase_m: 3.66,
            cg_height_m: 0.71,
            front_weight_fraction: 0.57,
            wheel_radius_m: 0.385,
            front_wheel_inertia_kgm2: 2.8,
            rear_wheel_inertia_kgm2: 2.5,
            rolling_resistance: 0.012,
            drag_area_m2: 1.5,
            air_density_kgpm3: 1.2,
        }
    }
}

impl VehicleParams {
    /// Spin inertia of each wheel, FL FR RL RR.
    pub fn wheel_inertia_kgm2(&self) -> crate::wheel::Wheels<f64> {
        crate::wheel::Wheels::axles(self.front_wheel_inertia_kgm2, self.rear_wheel_inertia_kgm2)
    }

    /// Quasi-static normal load of each wheel at longitudinal acceleration
    /// `accel_mps2` (negative when braking moves load to the front).
    pub fn normal_loads_n(&self, accel_mps2: f64) -> crate::wheel::Wheels<f64> {
        let weight = self.mass_kg * crate::G_MPS2;
        let transfer = -self.mass_kg * accel_mps2 * self.cg_height_m / self.wheelbase_m;
        let front = ((weight * self.front_weight_fraction + transfer) / 2.0).max(0.0);
        let rear = ((weight * (1.0 - self.front_weight_fraction) - transfer) / 2.0).max(0.0);
        crate::wheel::Wheels::axles(front, rear)
    }

    /// Rolling resistance plus aerodynamic drag at `speed_mps` (>= 0).
    pub fn resistance_n(&self, speed_mps: f64) -> f64 {
        if speed_mps <= 0.0 {
            return 0.0;
        }
        self.rolling_resistance * self.mass_kg * crate::G_MPS2
            + 0.5 * self.air_density_kgpm3 * self.drag_area_m2 * speed_mps * speed_mps
    }
}

/// Eddy-current brake: coil, driver and torque characteristic.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EcbParams {
    /// Driver supply voltage (the paper's 36 V system).
    pub supply_voltage_v: f64,
    /// Coil resistance.
    pub coil_resistance_ohm: f64,
    /// Coil inductance.
    pub coil_inductance_h: f64,
    /// Torque at full current (supply / resistance) and the critical speed.
    pub peak_torque_nm: f64,
    /// Wheel speed of the torque peak (Kloss form).
    pub critical_speed_radps: f64,
    /// Magnetic saturation: torque ~ (1+k) x^2 / (1 + k x^2), x = i / i_full.
    pub saturation: f64,
}

impl Default for EcbParams {
    fn default() -> Self {
        Self {
            supply_voltage_v: 36.0,
            coil_resistance_ohm: 1.2,
            coil_inductance_h: 0.024,
            peak_torque_nm: 3000.0,
            critical_speed_radps: 30.0,
            saturation: 0.3,
        }
    }
}

impl EcbParams {
    /// Steady-state current at 100 % duty.
    pub fn full_current_a(&self) -> f64 {
        self.supply_voltage_v / self.coil_resistance_ohm
    }

    /// Brake torque (>= 0, opposing rotation) at wheel speed `omega_radps`
    /// and coil current `current_a`. Zero at standstill; Kloss form in speed,
    /// square law with saturation in current.
    pub fn torque_nm(&self, omega_radps: f64, current_a: f64) -> f64 {
        let w = omega_radps.abs() / self.critical_speed_radps;
        let speed_factor = 2.0 * w / (1.0 + w * w);
        let x = (current_a / self.full_current_a()).max(0.0);
        let x2 = x * x;
        let current_factor = (1.0 + self.saturation) * x2 / (1.0 + self.saturation * x2);
        self.peak_torque_nm * speed_factor * current_factor
    }

    /// Torque at full current: the most this ECB can give at `omega_radps`.
    pub fn max_torque_nm(&self, omega_radps: f64) -> f64 {
        self.torque_nm(omega_radps, self.full_current_a())
    }
}

/// Sensors of the plant.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorParams {
    /// Teeth on each tone wheel.
    pub tone_wheel_teeth: u32,
    /// Standard deviation of wheel-speed noise (tooth-period jitter).
    pub wheel_speed_noise_radps: f64,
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
            current_noise_a: 0.05,
            accel_noise_mps2: 0.05,
            accel_bias_mps2: 0.03,
        }
    }
}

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
            substeps: 10,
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

/// Which ABS law runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum ControllerKind {
    /// Sliding mode with a saturation boundary layer (Anwar & Zheng eq. 13).
    #[default]
    Smc,
    /// No ABS: the driver's torque passes straight through.
    None,
}

/// The brake controller.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerParams {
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
            supervisor: SupervisorParams::default(),
            estimator: EstimatorParams::default(),
            abs: AbsParams::default(),
            actuator: ActuatorParams::identified(ecb),
            faults: FaultParams::default(),
        }
    }
}

/// Supervisory controller: pedal to deceleration to wheel torques.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SupervisorParams {
    /// Deceleration asked for at full pedal.
    pub max_decel_mps2: f64,
    /// Pedal travel below which no braking is asked for.
    pub pedal_deadband: f64,
}

impl Default for SupervisorParams {
    fn default() -> Self {
        Self { max_decel_mps2: 12.0, pedal_deadband: 0.02 }
    }
}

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
            probe_max_s: 0.3,
        }
    }
}

/// Sliding-mode ABS (eq. 13) and its mode detection.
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
            min_speed_mps: 1.5,
        }
    }
}

/// ECB actuator controller.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ActuatorParams {
    /// Torque map, eqs. (19)-(20).
    pub torque_map: TorqueMap,
    /// Supply voltage the duty is scaled to.
    pub supply_voltage_v: f64,
    /// Coil resistance, for the current feed-forward.
    pub coil_resistance_ohm: f64,
    /// PI proportional gain, V/A.
    pub kp_v_per_a: f64,
    /// PI integral gain, V/(A s).
    pub ki_v_per_as: f64,
}

impl ActuatorParams {
    /// Defaults with the map identified from `ecb`; PI tuned for about
    /// 80 Hz bandwidth on that coil (kp = L w, ki = R w).
    pub fn identified(ecb: &EcbParams) -> Self {
        let w = 2.0 * std::f64::consts::PI * 80.0;
        Self {
            torque_map: TorqueMap::identify(ecb),
            supply_voltage_v: ecb.supply_voltage_v,
            coil_resistance_ohm: ecb.coil_resistance_ohm,
            kp_v_per_a: ecb.coil_inductance_h * w,
            ki_v_per_as: ecb.coil_resistance_ohm * w,
        }
    }
}

impl Default for ActuatorParams {
    fn default() -> Self {
        Self::identified(&EcbParams::default())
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
}

impl Default for FaultParams {
    fn default() -> Self {
        Self { sensor_timeout_ms: 5, max_counter_gap: 3, pedal_hold_ms: 500, backup_duty_per_pedal: 0.3 }
    }
}

/// An input file (configuration or scenario) that could not be used: the
/// file, and for a content error the line and what is wrong.
#[derive(Debug, thiserror::Error)]
pub enum InputError {
    /// The file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The file is not valid TOML of its kind, or a value is out of range.
    #[error("{path}:{line}: {message}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// 1-based line of the problem.
        line: usize,
        /// What is wrong.
        message: String,
    },
}

/// A configuration file that could not be used.
pub type ConfigError = InputError;

/// 1-based line of byte offset `pos` in `text`.
pub fn line_of(text: &str, pos: usize) -> usize {
    text[..pos.min(text.len())].bytes().filter(|b| *b == b'\n').count() + 1
}

/// Line of `key = ...` inside table `[section]` of `text`, or 1.
fn line_of_key(text: &str, section: &str, key: &str) -> usize {
    let mut in_section = section.is_empty();
    for (i, line) in text.lines().enumerate() {
        let l = line.trim_start();
        if l.starts_with('[') {
            in_section = l.trim_start_matches('[').trim_end().trim_end_matches(']').trim() == section;
            continue;
        }
        if in_section && l.strip_prefix(key).is_some_and(|rest| rest.trim_start().starts_with('=')) {
            return i + 1;
        }
    }
    1
}

/// A value out of range: its table, key and what is wrong.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RangeError {
    /// The TOML table, e.g. "vehicle" or "controller.abs".
    pub section: &'static str,
    /// The key.
    pub key: &'static str,
    /// What is wrong.
    pub message: String,
}

fn positive(section: &'static str, key: &'static str, value: f64) -> Result<(), RangeError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(RangeError { section, key, message: format!("must be a positive number, got {value}") })
    }
}

impl Config {
    /// Reads and checks a configuration file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io { path: path.into(), source })?;
        Self::parse(&text, path)
    }

    /// Parses and checks configuration text; `path` is only used in errors.
    ///
    /// The actuator's ECB knowledge follows the file's `[ecb]`: without a
    /// `[controller.actuator]` table it is derived from it whole (map
    /// identified, PI tuned, supply and resistance copied); with the table
    /// but no `torque_map`, the map is identified from it.
    pub fn parse(text: &str, path: &Path) -> Result<Self, ConfigError> {
        let syntax = |e: toml::de::Error| ConfigError::Invalid {
            path: path.into(),
            line: e.span().map_or(1, |s| line_of(text, s.start)),
            message: e.message().to_string(),
        };
        let mut cfg: Config = toml::from_str(text).map_err(syntax)?;
        let table: toml::Table = toml::from_str(text).map_err(syntax)?;
        let actuator = table.get("controller").and_then(|c| c.get("actuator"));
        match actuator {
            None => cfg.controller.actuator = ActuatorParams::identified(&cfg.ecb),
            Some(a) if a.get("torque_map").is_none() => {
                cfg.controller.actuator.torque_map = TorqueMap::identify(&cfg.ecb)
            }
            Some(_) => {}
        }
        cfg.validate().map_err(|e| ConfigError::Invalid {
            path: path.into(),
            line: line_of_key(text, e.section, e.key),
            message: format!("[{}] {}: {}", e.section, e.key, e.message),
        })?;
        Ok(cfg)
    }

    /// Checks physical ranges; on failure names the offending table and key.
    pub fn validate(&self) -> Result<(), RangeError> {
        let v = &self.vehicle;
        let e = &self.ecb;
        let a = &self.controller.actuator;
        for (section, key, value) in [
            ("vehicle", "mass_kg", v.mass_kg),
            ("vehicle", "wheelbase_m", v.wheelbase_m),
            ("vehicle", "cg_height_m", v.cg_height_m),
            ("vehicle", "wheel_radius_m", v.wheel_radius_m),
            ("vehicle", "front_wheel_inertia_kgm2", v.front_wheel_inertia_kgm2),
            ("vehicle", "rear_wheel_inertia_kgm2", v.rear_wheel_inertia_kgm2),
            ("ecb", "supply_voltage_v", e.supply_voltage_v),
            ("ecb", "coil_resistance_ohm", e.coil_resistance_ohm),
            ("ecb", "coil_inductance_h", e.coil_inductance_h),
            ("ecb", "peak_torque_nm", e.peak_torque_nm),
            ("ecb", "critical_speed_radps", e.critical_speed_radps),
            ("plant", "slip_speed_floor_mps", self.plant.slip_speed_floor_mps),
            ("plant", "standstill_speed_mps", self.plant.standstill_speed_mps),
            ("controller.abs", "target_slip", self.controller.abs.target_slip),
            ("controller.abs", "phi", self.controller.abs.phi),
            ("controller.abs", "eta", self.controller.abs.eta),
            ("controller.supervisor", "max_decel_mps2", self.controller.supervisor.max_decel_mps2),
            ("controller.actuator", "supply_voltage_v", a.supply_voltage_v),
            ("controller.actuator", "coil_resistance_ohm", a.coil_resistance_ohm),
            ("controller.actuator", "kp_v_per_a", a.kp_v_per_a),
            ("controller.actuator", "ki_v_per_as", a.ki_v_per_as),
            ("controller.estimator", "r_wheel_above", self.controller.estimator.r_wheel_above),
            ("controller.estimator", "r_wheel_below", self.controller.estimator.r_wheel_below),
        ] {
            positive(section, key, value)?;
        }
        let range = |section, key, ok: bool, value: String, want: &str| {
            if ok {
                Ok(())
            } else {
                Err(RangeError { section, key, message: format!("must be {want}, got {value}") })
            }
        };
        range(
            "vehicle",
            "front_weight_fraction",
            (0.0..=1.0).contains(&v.front_weight_fraction),
            v.front_weight_fraction.to_string(),
            "within 0..1",
        )?;
        range("ecb", "saturation", e.saturation >= 0.0, e.saturation.to_string(), ">= 0")?;
        range(
            "plant",
            "substeps",
            (1..=1000).contains(&self.plant.substeps),
            self.plant.substeps.to_string(),
            "within 1..1000",
        )?;
        range(
            "sensors",
            "tone_wheel_teeth",
            self.sensors.tone_wheel_teeth > 0,
            self.sensors.tone_wheel_teeth.to_string(),
            "at least 1",
        )?;
        let t = self.controller.abs.target_slip;
        range("controller.abs", "target_slip", t < 1.0, t.to_string(), "below 1")?;
        let m = &a.torque_map;
        range(
            "controller.actuator.torque_map",
            "max_speed_radps",
            m.min_speed_radps > 0.0 && m.max_speed_radps > m.min_speed_radps && m.max_current_a > 0.0,
            format!("{}..{} rad/s, {} A", m.min_speed_radps, m.max_speed_radps, m.max_current_a),
            "a speed range 0 < min < max and a positive current",
        )?;
        let f = &self.controller.faults;
        range(
            "controller.faults",
            "sensor_timeout_ms",
            f.sensor_timeout_ms > 0,
            f.sensor_timeout_ms.to_string(),
            "at least 1",
        )?;
        range(
            "plant",
            "duty_timeout_ms",
            self.plant.duty_timeout_ms > 0,
            self.plant.duty_timeout_ms.to_string(),
            "at least 1",
        )?;
        Ok(())
    }

    /// The configuration as TOML text.
    pub fn to_toml(&self) -> String {
        // Serialising plain structs of numbers, bools and enums cannot fail.
        toml::to_string_pretty(self).unwrap_or_else(|e| format!("# could not serialise: {e}\n"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Config, ConfigError> {
        Config::parse(text, Path::new("c.toml"))
    }

    #[test]
    fn a_range_error_names_the_key_in_its_own_table() {
        // supply_voltage_v exists in [ecb] and [controller.actuator].
        let text = "[ecb]\nsupply_voltage_v = 36.0\n\n[controller.actuator]\nsupply_voltage_v = 0.0\n";
        match parse(text) {
            Err(ConfigError::Invalid { line, message, .. }) => {
                assert_eq!(line, 5, "{message}");
                assert!(message.contains("[controller.actuator] supply_voltage_v"), "{message}");
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn the_actuator_follows_the_files_ecb() {
        let text = "# a comment that mentions torque_map\n[ecb]\ncoil_resistance_ohm = 2.0\npeak_torque_nm = 2000.0\n";
        let cfg = parse(text).unwrap();
        let ecb = EcbParams { coil_resistance_ohm: 2.0, peak_torque_nm: 2000.0, ..EcbParams::default() };
        assert_eq!(cfg.controller.actuator, ActuatorParams::identified(&ecb));
        // An explicit actuator table keeps its values; only the map is re-identified.
        let cfg = parse("[ecb]\npeak_torque_nm = 2000.0\n[controller.actuator]\nkp_v_per_a = 5.0\n").unwrap();
        assert_eq!(cfg.controller.actuator.kp_v_per_a, 5.0);
        assert_eq!(cfg.controller.actuator.torque_map, TorqueMap::identify(&ecb_with_peak(2000.0)));
    }

    fn ecb_with_peak(peak: f64) -> EcbParams {
        EcbParams { peak_torque_nm: peak, ..EcbParams::default() }
    }

    #[test]
    fn defaults_round_trip_through_toml() {
        let d = Config::default();
        assert_eq!(parse(&d.to_toml()).unwrap(), d);
    }
}
