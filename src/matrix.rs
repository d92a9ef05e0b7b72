//! The league's matrix: built-in sets of cases, each a scenario and the
//! changes to the configuration it runs with (docs/league.md).
//!
//! Every set is built here from the built-in surfaces
//! ([`crate::plant::tire::SURFACES`]); `abs-hil compare --list --set NAME`
//! prints one. A case's name is unique across [`SetName::All`] and safe as a
//! directory name (the overlay plots go to `DIR/<case>/`).
//!
//! The `faults` set is not a league: its cases each inject one fault
//! ([`fault_specs`]) and `compare --set faults` prints the fault matrix
//! (`league::faults`).
//!
//! Adding a set: a [`SetName`] variant, its arm in [`SetName::cases`] and
//! [`SetName::description`], and, if it changes the configuration in a new
//! way, a [`Modification`] variant with its arms.

use crate::config::Config;
use crate::fault::{FaultKind, FaultSpec};
use crate::plant::road::{Road, Segment, Side};
use crate::plant::tire::{self, Surface};
use crate::scenario::{PedalProfile, Scenario};
use crate::wheel::Wheel;
use crate::G_MPS2;
use serde::Serialize;

/// A change to the configuration a case runs with, on top of the base
/// configuration (`--config` or the defaults).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Modification {
    /// The plant's mass times this factor (a loaded truck); the
    /// controller's model of the vehicle stays as it was.
    PlantMass(f64),
    /// The controller's belief of the mass times this factor.
    ControllerMass(f64),
    /// The controller's torque map times this factor (`TorqueMap::scaled`).
    TorqueMap(f64),
    /// The controller's belief of the CG height times this factor.
    CgHeight(f64),
    /// Wheel-speed, current and accelerometer noise times this factor.
    SensorNoise(f64),
    /// Latency and jitter of every frame on the in-process bus.
    BusDelay {
        /// Fixed latency.
        latency_ms: f64,
        /// Largest extra delay.
        jitter_ms: f64,
    },
}

impl Modification {
    /// Applies the change to `cfg`.
    pub fn apply(self, cfg: &mut Config) {
        match self {
            Self::PlantMass(f) => cfg.vehicle.mass_kg *= f,
            Self::ControllerMass(f) => cfg.controller.vehicle.mass_kg *= f,
            Self::TorqueMap(f) => cfg.controller.actuator.torque_map = cfg.controller.actuator.torque_map.scaled(f),
            Self::CgHeight(f) => cfg.controller.vehicle.cg_height_m *= f,
            Self::SensorNoise(f) => {
                let s = &mut cfg.sensors;
                s.wheel_speed_noise_radps *= f;
                s.edge_jitter_s *= f;
                s.current_noise_a *= f;
                s.accel_noise_mps2 *= f;
            }
            Self::BusDelay { latency_ms, jitter_ms } => {
                cfg.bus.latency_ms = latency_ms;
                cfg.bus.jitter_ms = jitter_ms;
            }
        }
    }

    /// The part of a case name it gives (file-name safe).
    pub fn slug(self) -> String {
        match self {
            Self::PlantMass(f) => format!("plant-mass-x{f}"),
            Self::ControllerMass(f) => format!("ctrl-mass-x{f}"),
            Self::TorqueMap(f) => format!("ctrl-torque-map-x{f}"),
            Self::CgHeight(f) => format!("ctrl-cg-height-x{f}"),
            Self::SensorNoise(f) => format!("noise-x{f}"),
            Self::BusDelay { latency_ms, jitter_ms } => format!("bus-{latency_ms}ms-jitter-{jitter_ms}ms"),
        }
    }

    /// One phrase for the case's description.
    pub fn describe(self) -> String {
        let pct = |f: f64| format!("{:+.0} %", (f - 1.0) * 100.0);
        match self {
            Self::PlantMass(f) => format!("plant mass {} (controller's model nominal)", pct(f)),
            Self::ControllerMass(f) => format!("controller's mass {}", pct(f)),
            Self::TorqueMap(f) => format!("controller's torque map {}", pct(f)),
            Self::CgHeight(f) => format!("controller's CG height {}", pct(f)),
            Self::SensorNoise(f) => format!("{f} x the sensor noise"),
            Self::BusDelay { latency_ms, jitter_ms } => {
                format!("{latency_ms} ms bus latency with {jitter_ms} ms jitter")
            }
        }
    }
}

/// One entry of the matrix: a stop and how the configuration differs.
#[derive(Debug, Clone, PartialEq)]
pub struct Case {
    /// Unique name (also the scenario's name in reports).
    pub name: String,
    /// The stop.
    pub scenario: Scenario,
    /// Changes to the base configuration, applied in order.
    pub modifications: Vec<Modification>,
    /// One line on what it tests.
    pub description: String,
}

impl Case {
    /// A case that runs `scenario` on the base configuration.
    pub fn nominal(scenario: Scenario) -> Self {
        Self { name: scenario.name.clone(), description: scenario.description.clone(), scenario, modifications: vec![] }
    }

    /// The configuration of this case on top of `base`.
    pub fn config(&self, base: &Config) -> Config {
        let mut cfg = base.clone();
        for m in &self.modifications {
            m.apply(&mut cfg);
        }
        cfg
    }

    fn with(mut self, m: Modification) -> Self {
        self.name = format!("{}-{}", self.name, m.slug());
        self.scenario.name.clone_from(&self.name);
        self.description = format!("{}; {}", self.description, m.describe());
        self.scenario.description.clone_from(&self.description);
        self.modifications.push(m);
        self
    }
}

/// The built-in sets (`--set NAME`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum SetName {
    /// Every built-in surface at 30, 50, 100 and 130 km/h.
    Surfaces,
    /// High-to-low and low-to-high mu jumps at 50, 100 and 130 km/h.
    MuJumps,
    /// Dry asphalt on the left track, a slippery surface on the right.
    SplitMu,
    /// Wet jennite with dry patches.
    Patches,
    /// Two surfaces alternating every few metres.
    Washboards,
    /// Plant and controller-model errors, noise and bus delay.
    Robustness,
    /// A 30 % pedal with three times the sensor noise: ABS must stay out.
    #[value(name = "pedal30-noise")]
    Pedal30Noise,
    /// Every kind of injected fault on a high- and a low-friction stop (not
    /// a league: `compare` prints the fault matrix, docs/RESULTS.md).
    Faults,
    /// Stops with the wheel speeds every 1, 5, 10 and 20 ms (not a league:
    /// `compare` prints what the slower frames cost, docs/RESULTS.md).
    #[value(name = "sensor-cycles")]
    SensorCycles,
    /// A small subset of the others, for CI.
    Reduced,
    /// Every set above except `reduced`.
    All,
}

impl SetName {
    /// Every set, in the order of `all`, then `reduced` and `all`.
    pub const EVERY: [SetName; 11] = [
        Self::Surfaces,
        Self::MuJumps,
        Self::SplitMu,
        Self::Patches,
        Self::Washboards,
        Self::Robustness,
        Self::Pedal30Noise,
        Self::Faults,
        Self::SensorCycles,
        Self::Reduced,
        Self::All,
    ];

    /// The name on the command line.
    pub fn name(self) -> String {
        clap::ValueEnum::to_possible_value(&self).map_or_else(String::new, |v| v.get_name().to_string())
    }

    /// One line on the set.
    pub fn description(self) -> &'static str {
        match self {
            Self::Surfaces => "every built-in surface at 30, 50, 100 and 130 km/h, full pedal at 0.2 s",
            Self::MuJumps => {
                "dry asphalt <-> wet jennite, snow and ice, both ways, at 50, 100 and 130 km/h (R13-H high-to-low at 50)"
            }
            Self::SplitMu => "dry asphalt on the left, wet jennite or ice on the right, at 50 and 100 km/h",
            Self::Patches => "wet jennite with 5 m of dry asphalt every 20 m, at 50 and 100 km/h",
            Self::Washboards => "ice/dry every 1 m and 5 m, wet jennite/dry every 2 m, at 50 and 100 km/h",
            Self::Robustness => {
                "wet jennite, dry asphalt, snow at 50 and 100 km/h with plant mass, model errors, noise, bus delay"
            }
            Self::Pedal30Noise => "30 % pedal, 3 x sensor noise, dry asphalt at 50 and 100 km/h: must never trigger ABS",
            Self::Faults => "every bus and model fault of docs/scenarios.md on dry asphalt, wet asphalt and snow at 100 km/h",
            Self::SensorCycles => {
                "dry, wet, snow, ice, a jump and split-mu with the wheel speeds every 1, 5, 10 and 20 ms (what slower frames cost)"
            }
            Self::Reduced => "a CI subset of the sets above",
            Self::All => "the union of every set but reduced",
        }
    }

    /// The cases of the set, in a fixed order.
    pub fn cases(self) -> Vec<Case> {
        match self {
            Self::Surfaces => surfaces(),
            Self::MuJumps => mu_jumps(),
            Self::SplitMu => split_mu(),
            Self::Patches => patches(),
            Self::Washboards => washboards(),
            Self::Robustness => robustness(),
            Self::Pedal30Noise => pedal30_noise(),
            Self::Faults => fault_cases(),
            Self::SensorCycles => {
                let all = Self::All.cases();
                SENSOR_CYCLE_CASES.iter().filter_map(|n| all.iter().find(|c| c.name == *n).cloned()).collect()
            }
            Self::Reduced => {
                let all = Self::All.cases();
                REDUCED.iter().filter_map(|name| all.iter().find(|c| c.name == *name).cloned()).collect()
            }
            Self::All => Self::EVERY.iter().filter(|s| s.in_all()).flat_map(|s| s.cases()).collect(),
        }
    }

    /// Whether `all` includes the set.
    pub fn in_all(self) -> bool {
        !matches!(self, Self::Reduced | Self::All | Self::Faults | Self::SensorCycles)
    }
}

/// The stops of the `sensor-cycles` set: high and low friction at two
/// speeds, a jump and split-mu.
pub const SENSOR_CYCLE_CASES: [&str; 8] = [
    "dry-asphalt-50",
    "dry-asphalt-100",
    "wet-jennite-100",
    "snow-100",
    "ice-50",
    "ice-100",
    "jump-dry-asphalt-to-ice-100",
    "split-dry-asphalt-ice-100",
];

/// Surfaces of the `faults` set; the first two are high-friction.
pub const FAULT_SURFACES: [&str; 3] = ["dry-asphalt", "wet-asphalt", "snow"];
/// When every fault of the `faults` set starts: 0.8 s after the full pedal,
/// with ABS working on every surface.
pub const FAULT_AT_S: f64 = 1.0;

/// The faults of the `faults` set: each kind once (the per-wheel ones on the
/// front left wheel, which carries the most braking), bus faults for a
/// spell, model faults for the rest of the stop.
pub fn fault_specs() -> Vec<FaultSpec> {
    let w = Wheel::FL;
    let spell = |duration_s, kind| FaultSpec { start_s: FAULT_AT_S, duration_s, kind };
    let rest = |kind| FaultSpec { start_s: FAULT_AT_S, duration_s: 3600.0, kind };
    vec![
        spell(0.5, FaultKind::FrameLoss { probability: 0.2 }),
        spell(0.02, FaultKind::BurstLoss),
        spell(0.3, FaultKind::Delay { delay_ms: 5 }),
        spell(0.3, FaultKind::Duplication),
        spell(0.3, FaultKind::Reordering),
        spell(0.5, FaultKind::Corruption { probability: 0.2 }),
        spell(0.1, FaultKind::StuckCounter),
        spell(0.3, FaultKind::Babbling { frames_per_ms: 2 }),
        spell(0.05, FaultKind::BusOff),
        rest(FaultKind::SpeedDropout { wheel: w }),
        rest(FaultKind::SpeedStuck { wheel: w }),
        spell(0.3, FaultKind::SpeedNoise { wheel: w, sigma_radps: 30.0 }),
        rest(FaultKind::EcbOpen { wheel: w }),
        rest(FaultKind::EcbShort { wheel: w }),
        rest(FaultKind::CurrentStuck { wheel: w }),
        rest(FaultKind::PedalStuck),
    ]
}

/// The name of a fault in case names: its kind, and its wheel.
pub fn fault_slug(f: &FaultSpec) -> String {
    match f.kind.wheel() {
        Some(w) => format!("{}-{}", f.kind.name(), w.name().to_lowercase()),
        None => f.kind.name().to_string(),
    }
}

fn fault_cases() -> Vec<Case> {
    let mut cases = Vec::new();
    for surface in FAULT_SURFACES {
        for f in fault_specs() {
            let mut case = uniform(surface, 100.0);
            case.name = format!("fault-{}-{}", fault_slug(&f), case.name);
            case.description = format!("{} from {FAULT_AT_S} s on {}", f.kind.name(), case.description);
            case.scenario.name = case.name.clone();
            case.scenario.faults = vec![f];
            cases.push(case);
        }
    }
    cases
}

/// A case of `all` by name.
pub fn find(name: &str) -> Option<Case> {
    SetName::All.cases().into_iter().find(|c| c.name == name)
}

/// The cases of `reduced`: every set is represented.
pub const REDUCED: &[&str] = &[
    "wet-jennite-100",
    "dry-asphalt-130",
    "dry-cobblestone-100",
    "snow-50",
    "ice-30",
    "jump-dry-asphalt-to-wet-jennite-50",
    "jump-ice-to-dry-asphalt-100",
    "jump-dry-asphalt-to-snow-130",
    "split-dry-asphalt-wet-jennite-100",
    "split-dry-asphalt-ice-50",
    "patches-wet-jennite-dry-asphalt-5m-per-20m-100",
    "washboard-ice-dry-asphalt-1m-100",
    "robust-wet-jennite-100-plant-mass-x1.3",
    "robust-snow-50-ctrl-torque-map-x0.8",
    "robust-dry-asphalt-100-bus-2ms-jitter-0.5ms",
    "pedal30-noise-dry-asphalt-100",
];

/// Speeds of the `surfaces` set.
pub const SURFACE_SPEEDS_KPH: [f64; 4] = [30.0, 50.0, 100.0, 130.0];
/// Speeds of the `mu-jumps` set.
pub const JUMP_SPEEDS_KPH: [f64; 3] = [50.0, 100.0, 130.0];
/// Speeds of the other sets.
pub const SPEEDS_KPH: [f64; 2] = [100.0, 50.0];
/// Time of the full pedal application in every case.
pub const BRAKE_AT_S: f64 = 0.2;
/// Where a mu jump lies: this long at the initial speed from the start, so
/// that the front axle reaches it about 0.3 s into the stop.
pub const JUMP_AFTER_S: f64 = 0.5;

fn surf(name: &str) -> &'static Surface {
    // Every name below is a built-in surface (checked by the tests).
    tire::surface(name).unwrap_or(&tire::SURFACES[0])
}

fn seg(from_m: f64, s: &Surface, side: Side) -> Segment {
    Segment { from_m, tire: s.tire, surface: s.name.into(), side }
}

/// Time long enough for any controller to stop: 1.5 times the stop at the
/// lowest peak friction of the road (scaled by the pedal), plus 3 s,
/// rounded up to a whole second. Ice from 130 km/h gets 114 s.
pub fn max_time_s(kph: f64, lowest_peak_mu: f64) -> f64 {
    (1.5 * kph / 3.6 / (lowest_peak_mu * G_MPS2) + 3.0).ceil()
}

fn scenario(name: &str, description: &str, kph: f64, pedal: PedalProfile, pedal_max: f64, segs: Vec<Segment>) -> Case {
    let lowest = segs.iter().map(|s| s.tire.peak_mu()).fold(f64::INFINITY, f64::min);
    let road = Road::new(segs).unwrap_or_else(|_| Road::uniform(tire::SURFACES[0].name, tire::SURFACES[0].tire));
    Case::nominal(Scenario {
        name: name.into(),
        description: description.into(),
        initial_speed_mps: kph / 3.6,
        max_time_s: max_time_s(kph, lowest * pedal_max),
        pedal,
        road,
        faults: Vec::new(),
    })
}

fn full_stop(name: &str, description: &str, kph: f64, segs: Vec<Segment>) -> Case {
    scenario(name, description, kph, PedalProfile::full_at(BRAKE_AT_S), 1.0, segs)
}

fn uniform(surface: &str, kph: f64) -> Case {
    let s = surf(surface);
    full_stop(
        &format!("{}-{kph}", s.name),
        &format!("full stop from {kph} km/h on {}", s.name),
        kph,
        vec![seg(0.0, s, Side::Both)],
    )
}

fn surfaces() -> Vec<Case> {
    tire::SURFACES.iter().flat_map(|s| SURFACE_SPEEDS_KPH.map(|kph| uniform(s.name, kph))).collect()
}

fn jump(from: &Surface, to: &Surface, kph: f64) -> Case {
    let at_m = kph / 3.6 * JUMP_AFTER_S;
    let (k_from, k_to) = (from.tire.peak_mu(), to.tire.peak_mu());
    let mut description = format!("{kph} km/h, {} then {} from {at_m:.1} m", from.name, to.name);
    if kph == 50.0 && k_from >= 0.5 && k_from / k_to >= 2.0 {
        description += &format!(" (R13-H high-to-low: k_H {k_from:.2} >= 0.5, k_H/k_L {:.1} >= 2)", k_from / k_to);
    }
    full_stop(
        &format!("jump-{}-to-{}-{kph}", from.name, to.name),
        &description,
        kph,
        vec![seg(0.0, from, Side::Both), seg(at_m, to, Side::Both)],
    )
}

fn mu_jumps() -> Vec<Case> {
    let dry = surf("dry-asphalt");
    let mut cases = Vec::new();
    for low in ["wet-jennite", "snow", "ice"].map(surf) {
        for kph in JUMP_SPEEDS_KPH {
            cases.push(jump(dry, low, kph));
            cases.push(jump(low, dry, kph));
        }
    }
    cases
}

fn split_mu() -> Vec<Case> {
    let dry = surf("dry-asphalt");
    let mut cases = Vec::new();
    for low in ["wet-jennite", "ice"].map(surf) {
        for kph in SPEEDS_KPH {
            cases.push(full_stop(
                &format!("split-{}-{}-{kph}", dry.name, low.name),
                &format!("{kph} km/h, {} on the left track, {} on the right", dry.name, low.name),
                kph,
                vec![seg(0.0, dry, Side::Left), seg(0.0, low, Side::Right)],
            ));
        }
    }
    cases
}

/// A road of `a` for `a_m`, then `b` for `b_m`, repeated over both tracks
/// for three times the stop at the length-weighted mean peak friction plus
/// a second of travel (beyond it `b` goes on).
fn alternating(a: &Surface, a_m: f64, b: &Surface, b_m: f64, kph: f64) -> Vec<Segment> {
    let v = kph / 3.6;
    let mean_mu = (a.tire.peak_mu() * a_m + b.tire.peak_mu() * b_m) / (a_m + b_m);
    let length_m = 3.0 * v * v / (2.0 * mean_mu * G_MPS2) + v;
    let mut segs = Vec::new();
    let mut x = 0.0;
    while x < length_m {
        segs.push(seg(x, a, Side::Both));
        segs.push(seg(x + a_m, b, Side::Both));
        x += a_m + b_m;
    }
    segs
}

fn patches() -> Vec<Case> {
    let (wet, dry) = (surf("wet-jennite"), surf("dry-asphalt"));
    SPEEDS_KPH
        .map(|kph| {
            full_stop(
                &format!("patches-{}-{}-5m-per-20m-{kph}", wet.name, dry.name),
                &format!("{kph} km/h, the paper's {} with 5 m of {} every 20 m", wet.name, dry.name),
                kph,
                alternating(wet, 15.0, dry, 5.0, kph),
            )
        })
        .to_vec()
}

fn washboards() -> Vec<Case> {
    let dry = surf("dry-asphalt");
    let mut cases = Vec::new();
    for (low, strip_m) in [(surf("ice"), 1.0), (surf("ice"), 5.0), (surf("wet-jennite"), 2.0)] {
        for kph in SPEEDS_KPH {
            cases.push(full_stop(
                &format!("washboard-{}-{}-{strip_m}m-{kph}", low.name, dry.name),
                &format!("{kph} km/h, {} and {} alternating every {strip_m} m", low.name, dry.name),
                kph,
                alternating(low, strip_m, dry, strip_m, kph),
            ));
        }
    }
    cases
}

/// The changes of the `robustness` set, each on its own.
pub const ROBUSTNESS: [Modification; 9] = [
    Modification::PlantMass(1.3),
    Modification::ControllerMass(1.2),
    Modification::ControllerMass(0.8),
    Modification::TorqueMap(1.2),
    Modification::TorqueMap(0.8),
    Modification::CgHeight(1.2),
    Modification::CgHeight(0.8),
    Modification::SensorNoise(3.0),
    Modification::BusDelay { latency_ms: 2.0, jitter_ms: 0.5 },
];

fn robustness() -> Vec<Case> {
    let mut cases = Vec::new();
    for surface in ["wet-jennite", "dry-asphalt", "snow"] {
        for kph in SPEEDS_KPH {
            for m in ROBUSTNESS {
                let mut base = uniform(surface, kph);
                base.name = format!("robust-{}", base.name);
                cases.push(base.with(m));
            }
        }
    }
    cases
}

fn pedal30_noise() -> Vec<Case> {
    let dry = surf("dry-asphalt");
    SPEEDS_KPH
        .map(|kph| {
            let pedal = PedalProfile::new(vec![(0.0, 0.0), (BRAKE_AT_S, 0.0), (BRAKE_AT_S + 0.05, 0.3)]);
            let mut case = scenario(
                &format!("pedal30-noise-{}-{kph}", dry.name),
                &format!("{kph} km/h on {}, 30 % pedal at 0.2 s: ABS must not engage", dry.name),
                kph,
                pedal,
                0.3,
                vec![seg(0.0, dry, Side::Both)],
            );
            case.description += &format!("; {}", Modification::SensorNoise(3.0).describe());
            case.scenario.description.clone_from(&case.description);
            case.modifications.push(Modification::SensorNoise(3.0));
            case
        })
        .to_vec()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeSet;

    #[test]
    fn names_are_unique_and_reduced_draws_from_every_set() {
        let all = SetName::All.cases();
        let names: BTreeSet<_> = all.iter().map(|c| c.name.as_str()).collect();
        assert_eq!(names.len(), all.len(), "duplicate case names");
        assert!(names.iter().all(|n| n.chars().all(|c| c.is_ascii_alphanumeric() || "-.".contains(c))));
        let reduced = SetName::Reduced.cases();
        assert_eq!(reduced.len(), REDUCED.len(), "every reduced name is a case of all");
        for set in SetName::EVERY.into_iter().filter(|s| s.in_all()) {
            let of_set: BTreeSet<_> = set.cases().into_iter().map(|c| c.name).collect();
            assert!(reduced.iter().any(|c| of_set.contains(&c.name)), "reduced has no case of {}", set.name());
        }
        assert_eq!(find("wet-jennite-100").map(|c| c.scenario.initial_speed_mps * 3.6), Some(100.0));
    }

    #[test]
    fn sets_hold_what_the_issue_asks() {
        let surfaces = SetName::Surfaces.cases();
        assert_eq!(surfaces.len(), tire::SURFACES.len() * 4);
        for s in tire::SURFACES {
            let on: Vec<_> = surfaces.iter().filter(|c| c.scenario.road.segments()[0].surface == s.name).collect();
            assert_eq!(on.len(), 4, "{}", s.name);
        }
        let ice130 = surfaces.iter().find(|c| c.name == "ice-130").unwrap();
        assert!(ice130.scenario.max_time_s >= 100.0, "{}", ice130.scenario.max_time_s);
        assert_eq!(SetName::MuJumps.cases().len(), 18);
        let r13h = find("jump-dry-asphalt-to-wet-jennite-50").unwrap();
        assert!(r13h.description.contains("R13-H"), "{}", r13h.description);
        assert_eq!(SetName::Robustness.cases().len(), 3 * 2 * 9);
        let wash = find("washboard-ice-dry-asphalt-1m-100").unwrap();
        let road = &wash.scenario.road;
        assert_ne!(road.tire_at(10.5, true), road.tire_at(11.5, true), "alternates every metre");
        assert_eq!(road.tire_at(10.5, true), road.tire_at(12.5, true));
    }

    #[test]
    fn modifications_change_what_they_name() {
        let base = Config::default();
        let c = find("robust-wet-jennite-100-plant-mass-x1.3").unwrap().config(&base);
        assert!((c.vehicle.mass_kg - base.vehicle.mass_kg * 1.3).abs() < 1e-9);
        assert_eq!(c.controller, base.controller, "the controller's model stays nominal");
        let c = find("robust-snow-50-ctrl-torque-map-x0.8").unwrap().config(&base);
        assert_eq!(c.controller.actuator.torque_map, base.controller.actuator.torque_map.scaled(0.8));
        let p = find("pedal30-noise-dry-asphalt-50").unwrap();
        assert_eq!(p.scenario.pedal.at(10.0), 0.3);
        assert!((p.config(&base).sensors.accel_noise_mps2 - 3.0 * base.sensors.accel_noise_mps2).abs() < 1e-12);
        let bus = find("robust-dry-asphalt-100-bus-2ms-jitter-0.5ms").unwrap().config(&base).bus;
        assert_eq!((bus.latency_ms, bus.jitter_ms), (2.0, 0.5));
    }
}
