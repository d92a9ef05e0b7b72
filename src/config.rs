//! The configuration schema: every parameter a run can be given, as one
//! TOML document, and its validation at load.
//!
//! The parameter types live with the code that uses them (the vehicle in
//! [`crate::vehicle`], the ECB and sensors in [`crate::plant`], the
//! controllers in [`crate::control`]); this module only composes them,
//! parses, checks ranges and names the line at fault. Defaults are the
//! Silverado-like values of `docs/models.md`, which gives the source of each.
//! `abs-hil config` prints them as TOML; a file passed with `--config` may set
//! any subset.

use crate::bus::BusParams;
/// The controller registry's kind, where tests and users expect it.
pub use crate::control::ControllerKind;
use crate::control::ControllerParams;
use crate::input::{self, line_of, InputError, Range, Shape, Violation};
use crate::plant::{EcbParams, PlantSettings, SensorParams};
use crate::vehicle::VehicleParams;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// A configuration file that could not be used.
pub type ConfigError = InputError;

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
    /// Delays of the in-process bus (`sim`).
    pub bus: BusParams,
    /// Brake controller.
    pub controller: ControllerParams,
    /// The message set both nodes speak: the built-in profile, or a rig's
    /// (`--rig FILE`; docs/can.md, "Rig profiles"). Not a TOML key.
    #[serde(skip)]
    pub rig: RigRef,
}

/// A compiled rig profile for the whole run. A profile is compiled once at
/// start and lives until the process exits (the command line leaks its one
/// allocation), so that the nodes hold a plain reference and their tick
/// never touches a reference count.
#[derive(Clone, Copy)]
pub struct RigRef(pub &'static crate::can::rig::Rig);

impl RigRef {
    /// Keeps a compiled profile for the rest of the process.
    pub fn leak(rig: crate::can::rig::Rig) -> Self {
        Self(Box::leak(Box::new(rig)))
    }

    /// Whether this is the built-in profile.
    pub fn is_builtin(&self) -> bool {
        std::ptr::eq(self.0, crate::can::rig::Rig::builtin())
    }
}

impl Default for RigRef {
    fn default() -> Self {
        Self(crate::can::rig::Rig::builtin())
    }
}

impl std::fmt::Debug for RigRef {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "RigRef({})", self.0.name)
    }
}

impl PartialEq for RigRef {
    fn eq(&self, other: &Self) -> bool {
        std::ptr::eq(self.0, other.0) || self.0 == other.0
    }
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
            bus: BusParams::default(),
            rig: RigRef::default(),
        }
    }
}

/// Every documented range of the configuration: [`VEHICLE_RANGES`], the
/// plant's [`PLANT_RANGES`], the controller's own model of the vehicle
/// ([`CONTROLLER_VEHICLE_RANGES`], the same table), [`CONTROLLER_RANGES`]
/// and the slip laws' own calibration ranges
/// ([`crate::control::laws::PARAM_RANGES`], declared next to each law).
/// docs/scenarios.md's "Ranges" table lists them in this order, for a
/// passenger car or pickup on a HIL bench. Every float not named here must
/// still be finite.
pub fn ranges() -> Vec<Range> {
    let laws = crate::control::laws::PARAM_RANGES.iter().flat_map(|r| r.iter());
    [&VEHICLE_RANGES[..], PLANT_RANGES, &CONTROLLER_VEHICLE_RANGES[..], CONTROLLER_RANGES]
        .into_iter()
        .flatten()
        .chain(laws)
        .copied()
        .collect()
}

/// The ranges of a `VehicleParams` table under `prefix`: the plant's truth
/// (`vehicle.`) and the controller's own model (`controller.vehicle.`) are
/// the same kind of truck, so they share one table.
macro_rules! vehicle_ranges {
    ($prefix:literal) => {
        [
            Range::closed(concat!($prefix, "mass_kg"), 500.0, 20_000.0, "kg"),
            Range::closed(concat!($prefix, "wheelbase_m"), 1.5, 6.0, "m"),
            Range::closed(concat!($prefix, "cg_height_m"), 0.2, 2.0, "m"),
            Range::closed(concat!($prefix, "front_weight_fraction"), 0.2, 0.8, ""),
            Range::closed(concat!($prefix, "wheel_radius_m"), 0.1, 1.0, "m"),
            Range::closed(concat!($prefix, "front_wheel_inertia_kgm2"), 0.1, 50.0, "kg m^2"),
            Range::closed(concat!($prefix, "rear_wheel_inertia_kgm2"), 0.1, 50.0, "kg m^2"),
            Range::closed(concat!($prefix, "rolling_resistance"), 0.0, 0.1, ""),
            Range::closed(concat!($prefix, "drag_area_m2"), 0.0, 10.0, "m^2"),
            Range::closed(concat!($prefix, "air_density_kgpm3"), 0.0, 2.0, "kg/m^3"),
        ]
    };
}

/// The plant's vehicle (`[vehicle]`).
pub const VEHICLE_RANGES: [Range; 10] = vehicle_ranges!("vehicle.");
/// The controller's own model of the vehicle (`[controller.vehicle]`).
pub const CONTROLLER_VEHICLE_RANGES: [Range; 10] = vehicle_ranges!("controller.vehicle.");

/// The plant's ECB, sensors and integration (`[ecb]`, `[sensors]`, `[plant]`).
pub const PLANT_RANGES: &[Range] = &[
    Range::closed("ecb.supply_voltage_v", 6.0, 60.0, "V"),
    Range::closed("ecb.coil_resistance_ohm", 0.1, 50.0, "ohm"),
    Range::closed("ecb.coil_inductance_h", 1e-4, 1.0, "H"),
    Range::closed("ecb.peak_torque_nm", 100.0, 10_000.0, "N m"),
    Range::closed("ecb.critical_speed_radps", 1.0, 1000.0, "rad/s"),
    Range::closed("ecb.saturation", 0.0, 10.0, ""),
    Range::closed("sensors.tone_wheel_teeth", 1.0, 1000.0, "teeth"),
    Range::closed("sensors.wheel_speed_noise_radps", 0.0, 10.0, "rad/s"),
    Range::closed("sensors.edge_jitter_s", 0.0, 1e-3, "s"),
    Range::closed("sensors.current_noise_a", 0.0, 10.0, "A"),
    Range::closed("sensors.accel_noise_mps2", 0.0, 10.0, "m/s^2"),
    Range::closed("sensors.accel_bias_mps2", -5.0, 5.0, "m/s^2"),
    Range::closed("plant.substeps", 1.0, 1000.0, ""),
    Range::closed("plant.slip_speed_floor_mps", 0.1, 5.0, "m/s"),
    Range::closed("plant.standstill_speed_mps", 0.01, 2.0, "m/s"),
    Range::closed("plant.duty_timeout_ms", 1.0, 1000.0, "ms"),
    Range::closed("plant.backup_duty_per_pedal", 0.0, 1.0, ""),
];

/// The bus and the controller (`[bus]`, `[controller.*]`).
pub const CONTROLLER_RANGES: &[Range] = &[
    Range::closed("bus.latency_ms", 0.0, 100.0, "ms"),
    Range::closed("bus.jitter_ms", 0.0, 100.0, "ms"),
    Range::closed("bus.sensor_latency_ms", 0.0, 100.0, "ms"),
    Range::closed("bus.sensor_jitter_ms", 0.0, 100.0, "ms"),
    Range::closed("bus.command_latency_ms", 0.0, 100.0, "ms"),
    Range::closed("bus.command_jitter_ms", 0.0, 100.0, "ms"),
    Range::closed("controller.supervisor.max_decel_mps2", 1.0, 20.0, "m/s^2"),
    Range::closed("controller.supervisor.pedal_deadband", 0.0, 0.5, ""),
    Range::closed("controller.estimator.q_speed", 0.0, 100.0, "m^2/s^3"),
    Range::closed("controller.estimator.q_bias", 0.0, 100.0, "m^2/s^5"),
    Range::closed("controller.estimator.r_wheel_above", 1e-6, 1e6, "m^2/s^2"),
    Range::closed("controller.estimator.r_wheel_below", 1e-6, 1e6, "m^2/s^2"),
    Range::closed("controller.estimator.gate_mps", 0.0, 10.0, "m/s"),
    Range::closed("controller.estimator.gate_fraction", 0.0, 1.0, ""),
    Range::closed("controller.estimator.probe_interval_s", 0.1, 60.0, "s"),
    Range::closed("controller.estimator.probe_max_s", 0.0, 5.0, "s"),
    Range::closed("controller.estimator.tone_wheel_teeth", 0.0, 1000.0, "teeth"),
    Range::closed("controller.abs.target_slip", 0.01, 0.9, ""),
    Range::above("controller.abs.eta", 0.0, 1000.0, "1/s"),
    Range::above("controller.abs.phi", 0.0, 1.0, ""),
    Range::closed("controller.abs.alpha", 0.0, 100.0, ""),
    Range::closed("controller.abs.entry_slip", 0.0, 1.0, ""),
    Range::closed("controller.abs.exit_time_s", 0.0, 10.0, "s"),
    Range::closed("controller.abs.min_speed_mps", 0.0, 20.0, "m/s"),
    Range::closed("controller.abs.stable_slope", -10.0, 100.0, ""),
    Range::closed("controller.abs.entry_slip_hard", 0.0, 1.0, ""),
    Range::closed("controller.abs.slip_lead_s", 0.0, 0.1, "s"),
    Range::closed("controller.abs.reach_gain", 0.0, 1000.0, "1/s"),
    Range::closed("controller.abs.dive_margin", 0.0, 1.0, ""),
    Range::closed("controller.abs.low_mu_target_slip", 0.01, 1.0, ""),
    Range::closed("controller.abs.low_mu_min", 0.0, 2.0, ""),
    Range::closed("controller.abs.low_mu_max", 0.0, 2.0, ""),
    Range::closed("controller.abs.low_mu_ramp", 0.0, 1.0, ""),
    Range::closed("controller.abs.noise_margin", 0.0, 10.0, ""),
    Range::closed("controller.actuator.supply_voltage_v", 6.0, 60.0, "V"),
    Range::closed("controller.actuator.coil_resistance_ohm", 0.1, 50.0, "ohm"),
    Range::above("controller.actuator.kp_v_per_a", 0.0, 1000.0, "V/A"),
    Range::above("controller.actuator.ki_v_per_as", 0.0, 1e5, "V/(A s)"),
    Range::closed("controller.actuator.torque_map.a[][]", -1e6, 1e6, "N m / (A^k (rad/s)^j)"),
    Range::closed("controller.actuator.torque_map.min_speed_radps", 0.1, 1000.0, "rad/s"),
    Range::closed("controller.actuator.torque_map.max_speed_radps", 0.1, 1000.0, "rad/s"),
    Range::closed("controller.actuator.torque_map.max_current_a", 0.1, 1000.0, "A"),
    Range::closed("controller.faults.sensor_timeout_ms", 1.0, 1000.0, "ms"),
    Range::closed("controller.faults.max_counter_gap", 1.0, 14.0, "frames"),
    Range::closed("controller.faults.pedal_hold_ms", 0.0, 10_000.0, "ms"),
    Range::closed("controller.faults.speed_hold_ms", 0.0, 1_000.0, "ms"),
    Range::closed("controller.faults.round_trip_ms", 0.0, 100.0, "ms"),
    Range::closed("controller.faults.backup_duty_per_pedal", 0.0, 1.0, ""),
];

/// The arrays of the configuration and their lengths: the torque map is
/// 3 x 3 (a longer row is not silently cut).
pub const SHAPES: &[Shape] = &[
    Shape { key: "controller.actuator.torque_map.a", len: 3 },
    Shape { key: "controller.actuator.torque_map.a[]", len: 3 },
];

impl Config {
    /// Reads and checks a configuration file (a regular file of at most
    /// [`crate::input::MAX_INPUT_BYTES`]).
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        Self::parse(&input::read_text(path)?, path)
    }

    /// Parses and checks configuration text; `path` is only used in errors.
    ///
    /// What the controller believes (`[controller.vehicle]`,
    /// `[controller.actuator]` with its torque map) is its own and defaults
    /// to the nominal plant, whatever the file's `[vehicle]` and `[ecb]`
    /// (the emulator's truth) say: a rig's ECBs are unknown until measured
    /// (`abs-hil fit-ecb`).
    pub fn parse(text: &str, path: &Path) -> Result<Self, ConfigError> {
        let invalid =
            |pos: usize, message: String| ConfigError::Invalid { path: path.into(), line: line_of(text, pos), message };
        let cfg: Config = toml::from_str(text)
            .map_err(|e| invalid(e.span().map_or(0, |s| s.start), e.message().trim().to_string()))?;
        let entries = input::entries_of_text(text).map_err(|(pos, message)| invalid(pos, message))?;
        // The file's own values first, at their own lines; only then is
        // anything derived from them.
        input::check(&entries, &ranges(), SHAPES).map_err(|v| invalid(v.offset.unwrap_or(0), v.message))?;
        let has = |p: &str| entries.iter().any(|e| e.path == p);
        // What the run will use, defaults included; a value not in the file
        // is reported at its nearest table that is.
        cfg.validate().map_err(|v| {
            let derived = if has(&v.path) { "" } else { " (not in the file: a default)" };
            invalid(input::offset_of(&entries, &v.path).unwrap_or(0), format!("{}{derived}", v.message))
        })?;
        Ok(cfg)
    }

    /// Checks every number against [`ranges`] (and every float for being
    /// finite, named there or not), the torque map's speed range and the
    /// snow band's order.
    pub fn validate(&self) -> Result<(), Violation> {
        let value = toml::Value::try_from(self).map_err(|e| Violation {
            path: String::new(),
            offset: None,
            message: format!("cannot check the configuration: {e}"),
        })?;
        input::check(&input::entries_of_value(&value), &ranges(), SHAPES)?;
        // Pairs of keys in one order: (path of the upper one, its value,
        // the lower one's name and value, whether equal is allowed).
        let a = &self.controller.abs;
        let m = &self.controller.actuator.torque_map;
        let ordered = [
            ("controller.abs.low_mu_max", a.low_mu_max, "low_mu_min", a.low_mu_min, true),
            (
                "controller.actuator.torque_map.max_speed_radps",
                m.max_speed_radps,
                "min_speed_radps",
                m.min_speed_radps,
                false,
            ),
        ];
        for (path, upper, lower_name, lower, equal_ok) in ordered {
            if upper < lower || (upper == lower && !equal_ok) {
                let relation = if equal_ok { "at least" } else { "above" };
                return Err(Violation {
                    path: path.into(),
                    offset: None,
                    message: format!(
                        "{} = {} must be {relation} {lower_name} = {}",
                        input::display_path(path),
                        input::number(upper),
                        input::number(lower)
                    ),
                });
            }
        }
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

    /// The line and message of the `Invalid` error `text` must give.
    fn invalid(text: &str) -> (usize, String) {
        match parse(text) {
            Err(ConfigError::Invalid { line, message, .. }) => (line, message),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn a_snow_band_upside_down_is_an_error_at_its_line() {
        let (line, message) = invalid("[controller.abs]\nlow_mu_min = 0.3\nlow_mu_max = 0.1\n");
        assert_eq!(line, 3, "{message}");
        assert!(message.contains("low_mu_max") && message.contains("0.3"), "{message}");
    }

    #[test]
    fn a_torque_map_with_no_speed_range_is_an_error() {
        let mut c = Config::default();
        let m = &mut c.controller.actuator.torque_map;
        m.max_speed_radps = m.min_speed_radps;
        let v = c.validate().unwrap_err();
        assert_eq!(v.path, "controller.actuator.torque_map.max_speed_radps");
        assert!(v.message.contains("must be above min_speed_radps"), "{}", v.message);
    }

    #[test]
    fn a_range_error_names_the_key_in_its_own_table() {
        // supply_voltage_v exists in [ecb] and [controller.actuator].
        let text = "[ecb]\nsupply_voltage_v = 36.0\n\n[controller.actuator]\nsupply_voltage_v = 0.0\n";
        let (line, message) = invalid(text);
        assert_eq!(line, 5, "{message}");
        assert!(message.contains("[controller.actuator] supply_voltage_v"), "{message}");
    }

    #[test]
    fn the_controllers_knowledge_stays_nominal_when_the_plant_changes() {
        let text = "[ecb]\ncoil_resistance_ohm = 2.0\npeak_torque_nm = 2000.0\n[vehicle]\nmass_kg = 3000.0\n";
        let cfg = parse(text).unwrap();
        let nominal = Config::default();
        assert_eq!(cfg.ecb.peak_torque_nm, 2000.0);
        assert_eq!(cfg.vehicle.mass_kg, 3000.0);
        assert_eq!(cfg.controller, nominal.controller, "the controller still believes the nominal plant");
        // Its own table changes only what it names.
        let cfg = parse("[controller.vehicle]\nmass_kg = 2500.0\n[controller.actuator]\nkp_v_per_a = 5.0\n").unwrap();
        assert_eq!((cfg.controller.vehicle.mass_kg, cfg.controller.actuator.kp_v_per_a), (2500.0, 5.0));
        assert_eq!(cfg.controller.actuator.torque_map, nominal.controller.actuator.torque_map);
        assert_eq!(cfg.vehicle, nominal.vehicle);
    }

    #[test]
    fn defaults_round_trip_through_toml() {
        let d = Config::default();
        assert_eq!(parse(&d.to_toml()).unwrap(), d);
    }

    /// Paths whose parameters belong to the slip laws, which may gain
    /// parameters without a range row here (they are still checked finite).
    fn owned_by_the_laws(path: &str) -> bool {
        path.starts_with("controller.abs.")
    }

    #[test]
    fn the_defaults_are_within_every_range() {
        assert_eq!(Config::default().validate(), Ok(()));
    }

    #[test]
    fn every_number_has_a_range_and_every_range_a_number() {
        let value = toml::Value::try_from(Config::default()).unwrap();
        let entries = input::entries_of_value(&value);
        for e in &entries {
            if matches!(e.leaf, input::Leaf::Number(_)) && !owned_by_the_laws(&e.path) {
                assert!(ranges().iter().any(|r| input::matches(r.key, &e.path)), "no range for {}", e.path);
            }
        }
        // The per-direction bus delays are options, absent from the defaults.
        let optional = |k: &str| k.starts_with("bus.sensor_") || k.starts_with("bus.command_");
        for r in ranges().iter().filter(|r| !owned_by_the_laws(r.key) && !optional(r.key)) {
            assert!(entries.iter().any(|e| input::matches(r.key, &e.path)), "range for no key: {}", r.key);
        }
    }

    #[test]
    fn the_derived_actuator_is_in_range_at_every_corner_of_the_ecb_ranges() {
        let ends = |key: &str| {
            let r = PLANT_RANGES.iter().find(|r| r.key == key).unwrap();
            let v = |b| match b {
                input::Bound::Incl(v) | input::Bound::Excl(v) => v,
            };
            [v(r.lo), v(r.hi)]
        };
        for supply_voltage_v in ends("ecb.supply_voltage_v") {
            for coil_resistance_ohm in ends("ecb.coil_resistance_ohm") {
                for coil_inductance_h in ends("ecb.coil_inductance_h") {
                    for peak_torque_nm in ends("ecb.peak_torque_nm") {
                        for critical_speed_radps in ends("ecb.critical_speed_radps") {
                            for saturation in ends("ecb.saturation") {
                                let ecb = EcbParams {
                                    supply_voltage_v,
                                    coil_resistance_ohm,
                                    coil_inductance_h,
                                    peak_torque_nm,
                                    critical_speed_radps,
                                    saturation,
                                };
                                let cfg = Config {
                                    controller: ControllerParams::with_identified_map(&ecb),
                                    ecb,
                                    ..Config::default()
                                };
                                assert_eq!(cfg.validate(), Ok(()), "{:?}", cfg.ecb);
                            }
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn the_range_table_of_the_docs_is_this_one() {
        let doc = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/docs/scenarios.md")).unwrap();
        let block = |name: &str| {
            let begin = format!("<!-- generated from {name}: begin -->\n");
            let i = doc.find(&begin).unwrap_or_else(|| panic!("no begin marker for {name}")) + begin.len();
            let j = doc[i..].find(&format!("<!-- generated from {name}: end -->")).unwrap() + i;
            doc[i..j].to_string()
        };
        assert_eq!(
            block("config::ranges()"),
            input::ranges_markdown(&ranges()),
            "docs/scenarios.md, Ranges: regenerate"
        );
        assert_eq!(
            block("scenario::RANGES"),
            input::ranges_markdown(crate::scenario::RANGES),
            "docs/scenarios.md, Ranges: regenerate"
        );
    }
}
