#![allow(clippy::unwrap_used)] // test helpers: a failed unwrap is a failed test
//! The fault-injection matrix (issue 10, item 4): `[[fault]]` entries, what
//! they do to a stop, and the table of docs/RESULTS.md with its goal.

use abs_hil::config::Config;
use abs_hil::fault::{Detection, FaultKind, FaultSpec};
use abs_hil::input::InputError;
use abs_hil::league::faults;
use abs_hil::scenario::{Scenario, ScenarioError};
use abs_hil::sim::{self, SimOptions, SimRun};
use abs_hil::wheel::Wheel;
use std::path::Path;

#[path = "common/counting_alloc.rs"]
#[allow(dead_code)]
mod counting_alloc;

#[global_allocator]
static ALLOC: counting_alloc::Counting = counting_alloc::Counting;

fn run(scenario: &Scenario, seed: u64) -> SimRun {
    sim::run(&Config::default(), scenario, SimOptions { seed, bus_latency_ms: 0 })
}

fn with_fault(base: &str, f: FaultSpec) -> Scenario {
    let mut s = Scenario::load(base).unwrap();
    s.faults = vec![f];
    s
}

fn flagged(run: &SimRun) -> Vec<&'static str> {
    Detection::ALL.iter().zip(run.detections.count).filter(|(_, c)| *c > 0).map(|(d, _)| d.name()).collect()
}

fn parse(text: &str) -> Result<Scenario, ScenarioError> {
    Scenario::parse(text, Path::new("f.toml"))
}

fn error_line(r: Result<Scenario, ScenarioError>) -> (usize, String) {
    match r {
        Err(ScenarioError::File(InputError::Invalid { line, message, .. })) => (line, message),
        other => panic!("expected an error at a line, got {other:?}"),
    }
}

const FILE: &str = r#"initial_speed_kph = 100
[[road]]
from_m = 0.0
surface = "dry-asphalt"
[[fault]]
start_s = 1.0
duration_s = 0.3
kind = "frame-loss"
probability = 0.2
[[fault]]
start_s = 1.5
duration_s = 10
kind = "ecb-open"
wheel = "rl"
"#;

#[test]
fn fault_entries_parse_with_their_fields() {
    let s = parse(FILE).unwrap();
    assert_eq!(
        s.faults,
        vec![
            FaultSpec { start_s: 1.0, duration_s: 0.3, kind: FaultKind::FrameLoss { probability: 0.2 } },
            FaultSpec { start_s: 1.5, duration_s: 10.0, kind: FaultKind::EcbOpen { wheel: Wheel::RL } },
        ]
    );
    assert!(Scenario::load("dry-asphalt").unwrap().faults.is_empty());
}

#[test]
fn bad_fault_entries_name_their_line_and_range() {
    let (line, msg) = error_line(parse(&FILE.replace("probability = 0.2", "probability = 1.5")));
    assert_eq!(line, 9, "{msg}");
    assert!(msg.contains("[0, 1]"), "{msg}");
    let (line, msg) = error_line(parse(&FILE.replace("duration_s = 0.3", "duration_s = nan")));
    assert_eq!(line, 7, "{msg}");
    let (line, msg) = error_line(parse(&FILE.replace("\"ecb-open\"", "\"ecb-melt\"")));
    assert_eq!(line, 13, "{msg}");
    assert!(msg.contains("bus-off"), "lists the kinds: {msg}");
    let (line, msg) = error_line(parse(&FILE.replace("wheel = \"rl\"", "wheel = \"rx\"")));
    assert_eq!(line, 14, "{msg}");
    let (_, msg) = error_line(parse(&FILE.replace("wheel = \"rl\"", "")));
    assert!(msg.contains("needs `wheel`"), "{msg}");
    let (_, msg) = error_line(parse(&FILE.replace("probability = 0.2", "probability = 0.2\nwheel = \"fl\"")));
    assert!(msg.contains("does not take `wheel`"), "{msg}");
    let (line, msg) = error_line(parse(&FILE.replace("probability = 0.2", "probabilty = 0.2")));
    assert_eq!(line, 9, "{msg}");
}

#[test]
fn nominal_stops_flag_nothing_but_missing_frames() {
    for name in ["wet-asphalt-100", "dry-asphalt-100", "snow-100", "robust-dry-asphalt-100-bus-2ms-jitter-0.5ms"] {
        let case = abs_hil::matrix::find(name).unwrap();
        let cfg = case.config(&Config::default());
        let r = sim::run(&cfg, &case.scenario, SimOptions { seed: 1, bus_latency_ms: 0 });
        let f = flagged(&r);
        assert!(f.iter().all(|d| *d == "frame-missing"), "{name}: {f:?}");
    }
}

#[test]
fn random_faults_repeat_with_the_seed() {
    let s = with_fault(
        "wet-jennite",
        FaultSpec { start_s: 1.0, duration_s: 1.0, kind: FaultKind::Corruption { probability: 0.3 } },
    );
    let (a, b, c) = (run(&s, 4), run(&s, 4), run(&s, 5));
    assert_eq!(a.trace.samples.last(), b.trace.samples.last());
    assert_eq!(a.detections, b.detections);
    assert_ne!(a.detections.count, c.detections.count);
}

#[test]
fn an_open_coil_on_one_front_wheel_still_stops_the_truck_on_three() {
    let nominal = run(&Scenario::load("dry-asphalt").unwrap(), 1);
    let s = with_fault(
        "dry-asphalt",
        FaultSpec { start_s: 0.5, duration_s: 60.0, kind: FaultKind::EcbOpen { wheel: Wheel::FL } },
    );
    let r = run(&s, 1);
    let (t, n) = (r.trace.samples.last().unwrap().truth, nominal.trace.samples.last().unwrap().truth);
    assert!(t.stopped);
    // The front left wheel brakes no more; the others keep ABS. One front
    // wheel is a fifth or so of the braking: the stop is longer, not lost.
    assert!(t.distance_m < 1.35 * n.distance_m, "{} m vs {} m", t.distance_m, n.distance_m);
    assert!(r.detections.count[Detection::EcbOpen as usize] == 1, "{:?}", flagged(&r));
    let report = abs_hil::report::Report::from_run(&r, 1, 0.0);
    assert!(report.to_json().contains("[\"ecb-open\",1]"), "the report counts it: {}", report.to_json());
}

#[test]
fn stuck_current_sensors_cost_no_stopping_distance_and_lock_no_wheel() {
    // A current sensor says nothing of the braking itself: with its reading
    // latched invalid the current loop runs open and the friction observer
    // runs on the open loop's reference. Before, the observer was switched
    // off with it and the fixed-slope fallback let the slip collapse at low
    // speed: +19 % on wet asphalt, an 11.6 s lock on snow, and with all four
    // stuck, 108 m instead of 77 m on wet Jennite.
    for surface in ["dry-asphalt", "wet-jennite", "snow"] {
        let nominal = run(&Scenario::load(surface).unwrap(), 3);
        for wheels in [&[Wheel::FL][..], &Wheel::ALL[..]] {
            let mut s = Scenario::load(surface).unwrap();
            s.faults = wheels
                .iter()
                .map(|w| FaultSpec { start_s: 0.5, duration_s: 60.0, kind: FaultKind::CurrentStuck { wheel: *w } })
                .collect();
            let r = run(&s, 3);
            let (t, n) = (r.trace.samples.last().unwrap().truth, nominal.trace.samples.last().unwrap().truth);
            assert!(t.stopped, "{surface}, {wheels:?} stuck: not stopped");
            assert!(
                t.distance_m < 1.05 * n.distance_m,
                "{surface}, {wheels:?}: {} m vs {} m",
                t.distance_m,
                n.distance_m
            );
            let score = abs_hil::report::Report::from_run(&r, 3, 0.0).score;
            let lock = score.lock_time_s.0.iter().copied().fold(0.0, f64::max);
            assert!(lock <= 0.1, "{surface}, {wheels:?}: a wheel locked {lock} s");
        }
    }
}

#[test]
fn a_stuck_wheel_speed_is_latched_and_that_wheel_leaves_the_estimate() {
    let s = with_fault(
        "wet-asphalt",
        FaultSpec { start_s: 1.0, duration_s: 60.0, kind: FaultKind::SpeedStuck { wheel: Wheel::FR } },
    );
    let r = run(&s, 2);
    assert_eq!(r.detections.count[Detection::SpeedStuck as usize], 1, "{:?}", flagged(&r));
    assert!(r.trace.samples.last().unwrap().truth.stopped);
}

#[test]
fn the_tick_allocates_nothing_while_faults_are_injected() {
    use abs_hil::bus::VirtualBus;
    use abs_hil::node::{exchange, ControllerNode, Outbox, PlantNode};
    use abs_hil::time::Tick;
    let cfg = Config::default();
    let mut s = Scenario::load("wet-jennite").unwrap();
    let at = |start_s, kind| FaultSpec { start_s, duration_s: 0.2, kind };
    s.faults = vec![
        at(0.3, FaultKind::Delay { delay_ms: 50 }),
        at(0.3, FaultKind::Babbling { frames_per_ms: 4 }),
        at(0.3, FaultKind::Duplication),
        at(0.6, FaultKind::Reordering),
        at(0.6, FaultKind::Corruption { probability: 0.5 }),
        at(0.6, FaultKind::StuckCounter),
        at(0.9, FaultKind::SpeedNoise { wheel: Wheel::RR, sigma_radps: 30.0 }),
        at(0.9, FaultKind::EcbShort { wheel: Wheel::RL }),
        at(0.9, FaultKind::CurrentStuck { wheel: Wheel::FR }),
        at(1.2, FaultKind::BusOff),
    ];
    let (mut plant, mut ctrl) = (PlantNode::new(&cfg, &s, 1), ControllerNode::new(&cfg));
    let bus = VirtualBus::new(0);
    let (mut p, mut c) = (bus.port(), bus.port());
    let mut out = Outbox::default();
    let mut ticks = |range: std::ops::Range<u64>| {
        for k in range {
            exchange(&mut plant, &mut ctrl, &mut p, &mut c, Tick::at_1khz(k), &mut out);
            bus.advance_ms();
        }
    };
    ticks(0..200);
    let (n, ()) = counting_alloc::allocations(|| ticks(200..1600));
    assert_eq!(n, 0, "{n} allocations in 1400 ticks with faults");
    assert!(ctrl.detections.count.iter().filter(|c| **c > 0).count() >= 6, "{:?}", ctrl.detections.count);
}

#[test]
fn the_fault_matrix_meets_its_goal_and_docs_results_md_holds_it() {
    let rows = faults::rows(&Config::default(), 1);
    assert_eq!(rows.len(), 3 * 16);
    let failures = faults::goal_failures(&rows);
    assert!(failures.is_empty(), "{failures:#?}");
    let doc = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/docs/RESULTS.md")).unwrap();
    let (begin, end) = abs_hil::league::table::markers(faults::COMMAND);
    let i = doc.find(&begin).expect("docs/RESULTS.md has no fault matrix block") + begin.len();
    let j = doc[i..].find(&end).unwrap() + i;
    assert_eq!(
        &doc[i..j],
        faults::markdown(&rows),
        "docs/RESULTS.md's fault matrix is stale: regenerate it with \
         `cargo run --release -- compare --set faults --update-doc docs/RESULTS.md`"
    );
}
