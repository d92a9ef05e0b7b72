#![allow(clippy::unwrap_used)] // test helpers: a failed unwrap is a failed test
//! The peer controllers on the same plant, bus and actuator controller as
//! `smc`: the physical outcomes of a stop (lock-up, stopping distance),
//! that ABS never brakes harder than the driver, and that sign() chatters.

use abs_hil::bus::VirtualBus;
use abs_hil::config::{Config, ControllerKind};
use abs_hil::node::{self, ControllerNode, Outbox, PlantNode};
use abs_hil::report::Report;
use abs_hil::scenario::Scenario;
use abs_hil::sim::{self, SimOptions, SimRun};
use abs_hil::time::Tick;
use abs_hil::wheel::Wheel;

const PEERS: [ControllerKind; 4] =
    [ControllerKind::BangBang, ControllerKind::RuleBased, ControllerKind::SmcSign, ControllerKind::SmcPaper];

fn config(kind: ControllerKind) -> Config {
    let mut cfg = Config::default();
    cfg.controller.abs.kind = kind;
    cfg
}

fn run(name: &str, kind: ControllerKind) -> SimRun {
    let sc = Scenario::load(name).expect("built-in scenario");
    sim::run(&config(kind), &sc, SimOptions::default())
}

fn stop(name: &str, kind: ControllerKind) -> Report {
    Report::from_run(&run(name, kind), 1, 0.0)
}

fn max_lock_s(r: &Report) -> f64 {
    r.score.lock_time_s.0.iter().copied().fold(0.0, f64::max)
}

/// Total variation of the ECB duty over the stop, summed over the wheels.
fn duty_variation(run: &SimRun) -> f64 {
    run.trace
        .samples
        .windows(2)
        .map(|w| Wheel::ALL.into_iter().map(|i| (w[1].duty[i] - w[0].duty[i]).abs()).sum::<f64>())
        .sum()
}

#[test]
fn the_sliding_mode_and_rule_based_peers_stop_without_lock() {
    for kind in [ControllerKind::RuleBased, ControllerKind::SmcSign, ControllerKind::SmcPaper] {
        for name in ["wet-jennite", "dry-asphalt"] {
            let r = stop(name, kind);
            assert!(r.score.stopped, "{}: {name} did not stop", kind.name());
            assert!(max_lock_s(&r) <= 0.1, "{}: {name} locked {:?}", kind.name(), r.score.lock_time_s);
        }
    }
}

#[test]
fn bang_bang_locks_only_briefly_where_its_limit_cycle_crosses_the_peak() {
    // Dry asphalt: the fronts are ECB-limited and never lock; the rears'
    // integrator, saturated at a full pedal's 1.63 g, overshoots into lock
    // on some cycles, but far less than without ABS.
    let dry = stop("dry-asphalt", ControllerKind::BangBang);
    let dry_none = stop("dry-asphalt", ControllerKind::None);
    assert!(dry.score.stopped);
    let front = |r: &abs_hil::report::Report| r.score.lock_time_s.0[0].max(r.score.lock_time_s.0[1]);
    assert!(front(&dry) == 0.0, "dry asphalt {:?}", dry.score.lock_time_s);
    assert!(
        max_lock_s(&dry) < 0.5 * max_lock_s(&dry_none),
        "{:?} vs {:?}",
        dry.score.lock_time_s,
        dry_none.score.lock_time_s
    );
    // Wet jennite: each switching cycle overshoots past slip 0.5 for a
    // moment (relay and integrator around a 20 ms coil), but the wheels
    // never stay locked the way they do without ABS.
    let wet = stop("wet-jennite", ControllerKind::BangBang);
    let none = stop("wet-jennite", ControllerKind::None);
    assert!(wet.score.stopped);
    assert!(max_lock_s(&wet) < 1.0, "wet jennite {:?}", wet.score.lock_time_s);
    assert!(max_lock_s(&wet) < 0.25 * max_lock_s(&none), "{:?} vs {:?}", wet.score.lock_time_s, none.score.lock_time_s);
}

#[test]
fn every_peer_stops_shorter_than_no_abs_on_wet_jennite() {
    let none = stop("wet-jennite", ControllerKind::None);
    for kind in PEERS {
        let r = stop("wet-jennite", kind);
        assert!(
            r.score.stopping_distance_m < none.score.stopping_distance_m,
            "{}: {} m vs none {} m",
            kind.name(),
            r.score.stopping_distance_m,
            none.score.stopping_distance_m
        );
    }
}

/// Runs the nodes tick by tick and returns the largest excess of the torque
/// command over the driver's torque seen by the controller.
fn worst_excess_over_driver_nm(name: &str, kind: ControllerKind) -> f64 {
    let cfg = config(kind);
    let sc = Scenario::load(name).unwrap();
    let bus = VirtualBus::new(0);
    let (mut plant_port, mut ctrl_port) = (bus.port(), bus.port());
    let mut plant = PlantNode::new(&cfg, &sc, 1);
    let mut ctrl = ControllerNode::new(&cfg);
    let mut out = Outbox::default();
    let mut worst = f64::NEG_INFINITY;
    for i in 0..20_000 {
        node::exchange(&mut plant, &mut ctrl, &mut plant_port, &mut ctrl_port, Tick::at_1khz(i), &mut out);
        let o = &ctrl.last;
        for w in Wheel::ALL {
            assert!(o.torque_cmd_nm[w] >= 0.0, "{}: negative command", kind.name());
            worst = worst.max(o.torque_cmd_nm[w] - o.driver_torque_nm[w]);
        }
        if plant.truth().stopped {
            break;
        }
        bus.advance_ms();
    }
    worst
}

#[test]
fn no_peer_ever_commands_more_than_the_driver() {
    for kind in PEERS {
        for name in ["wet-jennite", "high-to-low"] {
            let excess = worst_excess_over_driver_nm(name, kind);
            assert!(excess <= 1e-9, "{} on {name}: {excess} N m over the driver", kind.name());
        }
    }
}

#[test]
fn sign_chatters_more_than_sat_on_wet_jennite() {
    let sat = duty_variation(&run("wet-jennite", ControllerKind::Smc));
    let sign = duty_variation(&run("wet-jennite", ControllerKind::SmcSign));
    eprintln!("duty total variation: smc {sat:.1}, smc-sign {sign:.1}");
    assert!(sign > 1.2 * sat, "smc-sign {sign} vs smc {sat}");
}
