//! Scenarios: initial speed, pedal profile and road. Built-in ones by name,
//! or TOML files (format in docs/scenarios.md).

use crate::fault::{FaultKind, FaultSpec, KIND_NAMES};
use crate::input::{self, line_of, InputError, Range, Shape};
use crate::plant::road::{Road, Segment, Side};
use crate::plant::tire::{self, Burckhardt};
use crate::wheel::Wheel;
use serde::Deserialize;
use std::path::Path;
use toml::Spanned;

/// A stop to run.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    /// Name, for reports.
    pub name: String,
    /// One line on what it tests.
    pub description: String,
    /// Speed at the start.
    pub initial_speed_mps: f64,
    /// The run ends here if the vehicle has not stopped.
    pub max_time_s: f64,
    /// Driver's pedal over time.
    pub pedal: PedalProfile,
    /// The road.
    pub road: Road,
    /// Faults injected during the run (`[[fault]]`), in file order.
    pub faults: Vec<FaultSpec>,
}

/// Pedal travel over time: (time s, pedal 0..1) points, linear between
/// points, the first value before the first point, held after the last.
#[derive(Debug, Clone, PartialEq)]
pub struct PedalProfile {
    points: Vec<(f64, f64)>,
}

impl PedalProfile {
    /// A profile from points sorted by time (checked by the parser).
    pub fn new(points: Vec<(f64, f64)>) -> Self {
        Self { points }
    }

    /// Full pedal from `t_s` on, reached in a 50 ms ramp.
    pub fn full_at(t_s: f64) -> Self {
        Self::new(vec![(0.0, 0.0), (t_s, 0.0), (t_s + 0.05, 1.0)])
    }

    /// Pedal at time `t_s`.
    pub fn at(&self, t_s: f64) -> f64 {
        let pts = &self.points;
        let Some(first) = pts.first() else { return 0.0 };
        if t_s <= first.0 {
            return first.1;
        }
        for w in pts.windows(2) {
            let ((t0, p0), (t1, p1)) = (w[0], w[1]);
            if t_s <= t1 {
                return if t1 > t0 { p0 + (p1 - p0) * (t_s - t0) / (t1 - t0) } else { p1 };
            }
        }
        pts[pts.len() - 1].1
    }

    /// First time the pedal is above zero (the first brake application).
    pub fn first_application_s(&self) -> Option<f64> {
        let pts = &self.points;
        if pts.first().is_some_and(|p| p.1 > 0.0) {
            return Some(0.0);
        }
        // The pedal leaves zero at the last zero point before a positive one.
        pts.windows(2).find(|w| w[1].1 > 0.0).map(|w| w[0].0)
    }
}

/// A scenario that could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// Neither a built-in name nor a readable file.
    #[error("unknown scenario '{name}': not a built-in ({available}) and no such file")]
    Unknown {
        /// What was asked for.
        name: String,
        /// The built-in names.
        available: String,
    },
    /// The file could not be read, or has an error at a line.
    #[error(transparent)]
    File(#[from] InputError),
}

impl ScenarioError {
    /// Bad input: exit code 2.
    pub fn exit_code(&self) -> u8 {
        2
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ScenarioFile {
    name: Option<String>,
    description: Option<String>,
    initial_speed_kph: f64,
    max_time_s: Option<f64>,
    pedal: Option<PedalFile>,
    road: Spanned<Vec<RoadFile>>,
    #[serde(default)]
    fault: Vec<Spanned<FaultFile>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FaultFile {
    start_s: f64,
    duration_s: f64,
    kind: Spanned<String>,
    wheel: Option<Spanned<String>>,
    probability: Option<f64>,
    delay_ms: Option<u32>,
    frames_per_ms: Option<u32>,
    sigma_radps: Option<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct PedalFile {
    points: Spanned<Vec<Spanned<[f64; 2]>>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RoadFile {
    from_m: Spanned<f64>,
    surface: Option<Spanned<String>>,
    burckhardt: Option<[f64; 3]>,
    #[serde(default)]
    side: Side,
}

/// The documented range of every number of a scenario file
/// (docs/scenarios.md, "Ranges"). Every other float must still be finite.
pub const RANGES: &[Range] = &[
    Range::above("initial_speed_kph", 0.0, 250.0, "km/h"),
    Range::above("max_time_s", 0.0, 3600.0, "s"),
    Range::closed("pedal.points[][0]", 0.0, 3600.0, "s"),
    Range::closed("pedal.points[][1]", 0.0, 1.0, ""),
    Range::closed("road[].from_m", -1e6, 1e6, "m"),
    Range::above("road[].burckhardt[0]", 0.0, 3.0, ""),
    Range::above("road[].burckhardt[1]", 0.0, 1000.0, ""),
    Range::closed("road[].burckhardt[2]", 0.0, 3.0, ""),
    Range::closed("fault[].start_s", 0.0, 3600.0, "s"),
    Range::above("fault[].duration_s", 0.0, 3600.0, "s"),
    Range::closed("fault[].probability", 0.0, 1.0, ""),
    Range::closed("fault[].delay_ms", 1.0, 50.0, "ms"),
    Range::closed("fault[].frames_per_ms", 1.0, 4.0, "frames"),
    Range::above("fault[].sigma_radps", 0.0, 100.0, "rad/s"),
];

/// Most `[[fault]]` entries a scenario may have.
pub const MAX_FAULTS: usize = 32;

/// The arrays of a scenario file and their lengths (a longer array is an
/// error, not silently cut).
pub const SHAPES: &[Shape] = &[Shape { key: "pedal.points[]", len: 2 }, Shape { key: "road[].burckhardt", len: 3 }];

/// The built-in scenarios, one per line with its description
/// (`abs-hil scenarios`).
pub fn listing() -> String {
    BUILTINS.iter().chain(RIGS).map(|(name, desc)| format!("{name:<16} {desc}\n")).collect()
}

/// Default run length when a file gives none.
pub const DEFAULT_MAX_TIME_S: f64 = 15.0;

fn surface_names() -> String {
    tire::SURFACES.iter().map(|s| s.name).collect::<Vec<_>>().join(", ")
}

impl Scenario {
    /// A built-in scenario name, or a TOML file (a regular file of at most
    /// [`crate::input::MAX_INPUT_BYTES`]).
    pub fn load(name_or_path: &str) -> Result<Self, ScenarioError> {
        if let Some(s) = builtin(name_or_path) {
            return Ok(s);
        }
        let path = Path::new(name_or_path);
        if !path.exists() {
            return Err(ScenarioError::Unknown {
                name: name_or_path.into(),
                available: builtin_names().into_iter().chain(RIGS.iter().map(|r| r.0)).collect::<Vec<_>>().join(", "),
            });
        }
        Self::parse(&input::read_text(path)?, path)
    }

    /// Parses scenario TOML; `path` names the file in errors.
    pub fn parse(text: &str, path: &Path) -> Result<Self, ScenarioError> {
        let at = At { text, path };
        let file: ScenarioFile = toml::from_str(text)
            .map_err(|e| at.invalid(e.span().map_or(0, |s| s.start), e.message().trim().to_string()))?;
        let entries = input::entries_of_text(text).map_err(|(pos, message)| at.invalid(pos, message))?;
        input::check(&entries, RANGES, SHAPES).map_err(|v| at.invalid(v.offset.unwrap_or(0), v.message))?;

        let pedal = match file.pedal {
            None => PedalProfile::full_at(0.2),
            Some(p) => at.pedal(&p)?,
        };
        if file.road.get_ref().is_empty() {
            return Err(at.invalid(file.road.span().start, "road needs at least one [[road]] segment".into()));
        }
        let segments = file.road.get_ref().iter().map(|seg| at.segment(seg)).collect::<Result<Vec<_>, _>>()?;
        let road = Road::new(segments).map_err(|e| at.invalid(file.road.span().start, e.to_string()))?;
        if file.fault.len() > MAX_FAULTS {
            return Err(
                at.invalid(file.fault[MAX_FAULTS].span().start, format!("at most {MAX_FAULTS} [[fault]] entries"))
            );
        }
        let faults = file.fault.iter().map(|f| at.fault(f)).collect::<Result<Vec<_>, _>>()?;
        let name = file.name.unwrap_or_else(|| {
            path.file_stem().map_or_else(|| "scenario".into(), |s| s.to_string_lossy().into_owned())
        });
        Ok(Scenario {
            name,
            description: file.description.unwrap_or_default(),
            initial_speed_mps: file.initial_speed_kph / 3.6,
            max_time_s: file.max_time_s.unwrap_or(DEFAULT_MAX_TIME_S),
            pedal,
            road,
            faults,
        })
    }
}

/// Where a scenario file's errors point: its text (for the line) and path.
struct At<'a> {
    text: &'a str,
    path: &'a Path,
}

impl At<'_> {
    fn invalid(&self, pos: usize, message: String) -> ScenarioError {
        ScenarioError::File(InputError::Invalid { path: self.path.into(), line: line_of(self.text, pos), message })
    }

    /// The points (each a pair in range: checked by [`RANGES`] and
    /// [`SHAPES`]), in time order.
    fn pedal(&self, p: &PedalFile) -> Result<PedalProfile, ScenarioError> {
        if p.points.get_ref().is_empty() {
            return Err(
                self.invalid(p.points.span().start, "pedal.points needs at least one [time_s, pedal] point".into())
            );
        }
        let mut pts = Vec::new();
        let mut last_t = f64::NEG_INFINITY;
        for pt in p.points.get_ref() {
            let [t, v] = *pt.get_ref();
            if t < last_t {
                return Err(self.invalid(
                    pt.span().start,
                    format!("pedal point time {t} s must not be before the previous point ({last_t} s)"),
                ));
            }
            last_t = t;
            pts.push((t, v));
        }
        Ok(PedalProfile::new(pts))
    }

    /// A fault entry (its numbers in range: checked by [`RANGES`]): its kind
    /// and exactly the fields that kind takes.
    fn fault(&self, f: &Spanned<FaultFile>) -> Result<FaultSpec, ScenarioError> {
        let (pos, ff) = (f.span().start, f.get_ref());
        let name = ff.kind.get_ref().as_str();
        let wheel = match &ff.wheel {
            None => None,
            Some(w) => Some(wheel_named(w.get_ref()).ok_or_else(|| {
                self.invalid(w.span().start, format!("unknown wheel '{}' (fl, fr, rl, rr)", w.get_ref()))
            })?),
        };
        let given = [
            ("wheel", ff.wheel.is_some()),
            ("probability", ff.probability.is_some()),
            ("delay_ms", ff.delay_ms.is_some()),
            ("frames_per_ms", ff.frames_per_ms.is_some()),
            ("sigma_radps", ff.sigma_radps.is_some()),
        ];
        let kind = fault_kind(name, wheel, ff).ok_or_else(|| {
            self.invalid(
                ff.kind.span().start,
                format!("unknown fault kind '{name}' (known: {})", KIND_NAMES.join(", ")),
            )
        })?;
        let takes = fault_fields(&kind);
        for (field, present) in given {
            if present != takes.contains(&field) {
                let what = if present { "does not take" } else { "needs" };
                return Err(self.invalid(pos, format!("a `{name}` fault {what} `{field}`")));
            }
        }
        Ok(FaultSpec { start_s: ff.start_s, duration_s: ff.duration_s, kind })
    }

    /// A segment (its numbers in range: checked by [`RANGES`]).
    fn segment(&self, seg: &RoadFile) -> Result<Segment, ScenarioError> {
        let from_m = *seg.from_m.get_ref();
        let (tire, surface) = match (&seg.surface, &seg.burckhardt) {
            (Some(name), None) => {
                let s = tire::surface(name.get_ref()).ok_or_else(|| {
                    self.invalid(
                        name.span().start,
                        format!("unknown surface '{}' (built-in: {})", name.get_ref(), surface_names()),
                    )
                })?;
                (s.tire, s.name.to_string())
            }
            (None, Some(c)) => {
                let [c1, c2, c3] = *c;
                (Burckhardt { c1, c2, c3 }, format!("burckhardt[{c1}, {c2}, {c3}]"))
            }
            (Some(name), Some(_)) => {
                return Err(self.invalid(
                    name.span().start,
                    "a road segment takes either `surface` or `burckhardt`, not both".into(),
                ));
            }
            (None, None) => {
                return Err(self.invalid(
                    seg.from_m.span().start,
                    "a road segment needs `surface = \"NAME\"` or `burckhardt = [c1, c2, c3]`".into(),
                ));
            }
        };
        Ok(Segment { from_m, tire, surface, side: seg.side })
    }
}

fn wheel_named(name: &str) -> Option<Wheel> {
    Wheel::ALL.into_iter().find(|w| w.name().eq_ignore_ascii_case(name))
}

/// The kind named `name` with the fields of `f` (missing ones as 0: the
/// field check then names them).
fn fault_kind(name: &str, wheel: Option<Wheel>, f: &FaultFile) -> Option<FaultKind> {
    let w = wheel.unwrap_or(Wheel::FL);
    Some(match name {
        "frame-loss" => FaultKind::FrameLoss { probability: f.probability.unwrap_or(0.0) },
        "burst-loss" => FaultKind::BurstLoss,
        "delay" => FaultKind::Delay { delay_ms: f.delay_ms.unwrap_or(1) },
        "duplication" => FaultKind::Duplication,
        "reordering" => FaultKind::Reordering,
        "corruption" => FaultKind::Corruption { probability: f.probability.unwrap_or(0.0) },
        "stuck-counter" => FaultKind::StuckCounter,
        "babbling" => FaultKind::Babbling { frames_per_ms: f.frames_per_ms.unwrap_or(1) },
        "bus-off" => FaultKind::BusOff,
        "speed-dropout" => FaultKind::SpeedDropout { wheel: w },
        "speed-stuck" => FaultKind::SpeedStuck { wheel: w },
        "speed-noise" => FaultKind::SpeedNoise { wheel: w, sigma_radps: f.sigma_radps.unwrap_or(0.0) },
        "ecb-open" => FaultKind::EcbOpen { wheel: w },
        "ecb-short" => FaultKind::EcbShort { wheel: w },
        "current-stuck" => FaultKind::CurrentStuck { wheel: w },
        "pedal-stuck" => FaultKind::PedalStuck,
        _ => return None,
    })
}

/// The fields a fault kind takes besides `start_s`, `duration_s` and `kind`.
pub fn fault_fields(kind: &FaultKind) -> &'static [&'static str] {
    match kind {
        FaultKind::FrameLoss { .. } | FaultKind::Corruption { .. } => &["probability"],
        FaultKind::Delay { .. } => &["delay_ms"],
        FaultKind::Babbling { .. } => &["frames_per_ms"],
        FaultKind::SpeedNoise { .. } => &["wheel", "sigma_radps"],
        k if k.wheel().is_some() => &["wheel"],
        _ => &[],
    }
}

fn uniform(name: &str, surface: &str, kph: f64, max_time_s: f64, description: &str) -> Scenario {
    let s = tire::surface(surface).unwrap_or(&tire::SURFACES[0]);
    Scenario {
        name: name.into(),
        description: description.into(),
        initial_speed_mps: kph / 3.6,
        max_time_s,
        pedal: PedalProfile::full_at(0.2),
        road: Road::uniform(s.name, s.tire),
        faults: Vec::new(),
    }
}

fn seg(from_m: f64, surface: &str, side: Side) -> Segment {
    let s = tire::surface(surface).unwrap_or(&tire::SURFACES[0]);
    Segment { from_m, tire: s.tire, surface: s.name.into(), side }
}

fn mixed(name: &str, kph: f64, segments: Vec<Segment>, description: &str) -> Scenario {
    Scenario {
        name: name.into(),
        description: description.into(),
        initial_speed_mps: kph / 3.6,
        max_time_s: 20.0,
        pedal: PedalProfile::full_at(0.2),
        // Built-in segments all start the tracks at 0 m.
        road: Road::new(segments).unwrap_or_else(|_| Road::uniform("dry-asphalt", tire::SURFACES[0].tire)),
        faults: Vec::new(),
    }
}

/// Names of the built-in scenarios.
pub fn builtin_names() -> Vec<&'static str> {
    BUILTINS.iter().map(|b| b.0).collect()
}

/// The built-ins: name and a description.
pub const BUILTINS: &[(&str, &str)] = &[
    ("wet-jennite", "the paper's test: full pedal at 0.2 s, 100 km/h on wet jennite (mu 0.5 at slip 0.2)"),
    ("dry-asphalt", "full stop from 100 km/h on dry asphalt (ECB-torque limited at the front)"),
    ("wet-asphalt", "full stop from 100 km/h on wet asphalt"),
    ("dry-concrete", "full stop from 100 km/h on dry concrete"),
    ("dry-cobblestone", "full stop from 100 km/h on dry cobblestone (peak slip 0.4)"),
    ("wet-cobblestone", "full stop from 100 km/h on wet cobblestone"),
    ("snow", "full stop from 100 km/h on snow (peak slip 0.06)"),
    ("ice", "full stop from 100 km/h on ice (mu 0.05)"),
    ("high-to-low", "100 km/h, dry asphalt then wet jennite from 25 m (front axle first)"),
    ("low-to-high", "100 km/h, wet jennite then dry asphalt from 40 m"),
    ("split-mu", "100 km/h, dry asphalt on the left track, wet jennite on the right"),
];

/// The built-in bench runs that are not stops (not scored as one, not in
/// the league): name and a description.
pub const RIGS: &[(&str, &str)] = &[(
    DYNO,
    "ECB calibration on a dynamometer: wheel speed held at 5..100 rad/s in steps of 5, the ECB duty \
     stepped 0..1 at each speed by the plant itself (ignoring the controller); log it for `fit-ecb`",
)];

/// Name of the dynamometer built-in.
pub const DYNO: &str = "dyno";

/// The schedule of the dynamometer built-in: each speed held while the
/// duty steps through its levels, each level for `dwell_s`.
#[derive(Debug, Clone, PartialEq)]
pub struct DynoSweep {
    /// Wheel speeds held, rad/s, in order.
    pub speeds_radps: Vec<f64>,
    /// Duty levels applied at each speed, in order.
    pub duties: Vec<f64>,
    /// How long each duty level is held.
    pub dwell_s: f64,
}

impl DynoSweep {
    /// The built-in sweep: 5..100 rad/s in 20 steps, duty 0..1 in 11 levels
    /// of 0.15 s (7 coil time constants of the nominal ECB).
    pub fn builtin() -> Self {
        Self {
            speeds_radps: (1..=20).map(|k| 5.0 * f64::from(k)).collect(),
            duties: (0..=10).map(|k| 0.1 * f64::from(k)).collect(),
            dwell_s: 0.15,
        }
    }

    /// Length of the whole sweep.
    pub fn duration_s(&self) -> f64 {
        (self.speeds_radps.len() * self.duties.len()) as f64 * self.dwell_s
    }

    /// Wheel speed and duty at `t_s`; `None` once the sweep is over.
    pub fn at(&self, t_s: f64) -> Option<(f64, f64)> {
        let step = (t_s.max(0.0) / self.dwell_s).floor() as usize;
        let n = self.duties.len().max(1);
        Some((*self.speeds_radps.get(step / n)?, *self.duties.get(step % n)?))
    }

    /// The sweep of a scenario: the dyno built-in's, none for any other.
    pub fn of(scenario: &Scenario) -> Option<Self> {
        (scenario.name == DYNO).then(Self::builtin)
    }
}

fn dyno(desc: &str) -> Scenario {
    let sweep = DynoSweep::builtin();
    let s = &tire::SURFACES[0];
    Scenario {
        name: DYNO.into(),
        description: desc.into(),
        initial_speed_mps: 5.0 * 0.385,
        max_time_s: sweep.duration_s() + 1.0,
        pedal: PedalProfile::new(vec![(0.0, 0.0)]),
        road: Road::uniform(s.name, s.tire),
        faults: Vec::new(),
    }
}

/// A built-in scenario by name.
pub fn builtin(name: &str) -> Option<Scenario> {
    let desc = BUILTINS.iter().chain(RIGS).find(|b| b.0 == name)?.1;
    Some(match name {
        "high-to-low" => {
            mixed(name, 100.0, vec![seg(0.0, "dry-asphalt", Side::Both), seg(25.0, "wet-jennite", Side::Both)], desc)
        }
        "low-to-high" => {
            mixed(name, 100.0, vec![seg(0.0, "wet-jennite", Side::Both), seg(40.0, "dry-asphalt", Side::Both)], desc)
        }
        "split-mu" => {
            mixed(name, 100.0, vec![seg(0.0, "dry-asphalt", Side::Left), seg(0.0, "wet-jennite", Side::Right)], desc)
        }
        DYNO => dyno(desc),
        "snow" => uniform(name, name, 100.0, 30.0, desc),
        "ice" => uniform(name, name, 100.0, 90.0, desc),
        "wet-cobblestone" => uniform(name, name, 100.0, 20.0, desc),
        _ => uniform(name, name, 100.0, DEFAULT_MAX_TIME_S, desc),
    })
}

/// Whether a built-in runs on one surface everywhere.
pub fn is_single_surface(s: &Scenario) -> bool {
    s.road.segments().len() == 1
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Scenario, ScenarioError> {
        Scenario::parse(text, Path::new("t.toml"))
    }

    fn line(r: Result<Scenario, ScenarioError>) -> (usize, String) {
        match r {
            Err(ScenarioError::File(InputError::Invalid { line, message, .. })) => (line, message),
            other => panic!("expected an Invalid error, got {other:?}"),
        }
    }

    const GOOD: &str = r#"
name = "my-stop"
initial_speed_kph = 100.0
max_time_s = 15.0
[pedal]
points = [[0.0, 0.0], [0.2, 0.0], [0.25, 1.0]]
[[road]]
from_m = 0.0
surface = "wet-asphalt"
[[road]]
from_m = 40.0
burckhardt = [0.4004, 33.708, 0.1204]
side = "left"
"#;

    #[test]
    fn issue_example_parses() {
        let s = parse(GOOD).unwrap();
        assert_eq!(s.name, "my-stop");
        assert!((s.initial_speed_mps - 27.777).abs() < 1e-2);
        assert_eq!(s.pedal.at(0.225), 0.5);
        assert_eq!(s.pedal.at(5.0), 1.0);
        assert_eq!(s.pedal.first_application_s(), Some(0.2));
        assert_eq!(s.road.tire_at(41.0, true).c1, 0.4004);
        assert_eq!(s.road.tire_at(41.0, false).c1, 0.857);
    }

    #[test]
    fn errors_name_the_line() {
        assert_eq!(line(parse(&GOOD.replace("\"wet-asphalt\"", "\"lava\""))).0, 9);
        assert_eq!(line(parse(&GOOD.replace("0.25, 1.0", "0.25, 1.5"))).0, 6);
        assert_eq!(line(parse(&GOOD.replace("initial_speed_kph = 100.0", "initial_speed_kph = -3"))).0, 3);
        assert_eq!(line(parse(&GOOD.replace("side = \"left\"", "side = \"up\""))).0, 13);
        assert_eq!(line(parse(&GOOD.replace("max_time_s", "max_tme_s"))).0, 4);
        let (l, msg) = line(parse("initial_speed_kph = 50\n[[road]]\nfrom_m = 5.0\nsurface = \"snow\"\n"));
        assert_eq!(l, 2, "{msg}");
        assert!(msg.contains("does not cover"), "{msg}");
    }

    #[test]
    fn every_builtin_loads() {
        for name in builtin_names() {
            let s = Scenario::load(name).unwrap();
            assert!(s.initial_speed_mps > 20.0 && s.pedal.first_application_s() == Some(0.2), "{name}");
        }
        assert!(matches!(Scenario::load("nope"), Err(ScenarioError::Unknown { .. })));
    }
}
