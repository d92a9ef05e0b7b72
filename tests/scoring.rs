#![allow(clippy::unwrap_used)] // test helpers: a failed unwrap is a failed test
//! The scoring holds up: no controller beats the ideal stop or the
//! coil-rise bound, adhesion utilisation stays at or below 1, the ideal
//! agrees with a hand calculation, and both bounds with a fine integration.

use abs_hil::config::{Config, ControllerKind};
use abs_hil::metrics::{ideal_stop, Freed, IdealBraking};
use abs_hil::plant::road::Road;
use abs_hil::plant::tire::surface;
use abs_hil::report::Report;
use abs_hil::scenario::{self, Scenario};
use abs_hil::sim::{self, SimOptions};
use abs_hil::G_MPS2;
use clap::ValueEnum;

fn stop(name: &str, kind: ControllerKind, opts: SimOptions) -> Report {
    let mut cfg = Config::default();
    cfg.controller.abs.kind = kind;
    let sc = Scenario::load(name).unwrap();
    Report::from_run(&sim::run(&cfg, &sc, opts), opts.seed, 0.0)
}

/// No run beats the ideal stop, and none decelerates more than the best
/// braking rate over the R13-H window.
fn assert_bounded(r: &Report) {
    let s = &r.score;
    let what = format!("{} / {} / seed {}", r.scenario, r.controller, r.seed);
    assert!(s.stopped, "{what}: did not stop");
    assert!(s.stopping_distance_ratio >= 0.995, "{what}: beat the ideal stop, ratio {}", s.stopping_distance_ratio);
    // Nor the tighter bound with the coils' fastest rise.
    let rise = s.stopping_distance_m / s.coil_rise_stopping_distance_m;
    assert!(
        rise >= 0.995,
        "{what}: beat the coil-rise bound, {} m against {} m",
        s.stopping_distance_m,
        s.coil_rise_stopping_distance_m
    );
    assert!(s.coil_rise_stopping_distance_m >= s.ideal_stopping_distance_m, "{what}: the rise shortened the ideal");
    let eps = s.adhesion_utilisation.unwrap_or_else(|| panic!("{what}: no 45-15 km/h window"));
    assert!(eps <= 1.005, "{what}: adhesion utilisation {eps} (z_AL {:?}, k_M {:?})", s.z_al, s.k_m);
    assert!(eps > 0.5, "{what}: adhesion utilisation {eps}");
}

#[test]
fn no_controller_beats_the_ideal_on_any_builtin() {
    for &(name, _) in scenario::BUILTINS {
        for &kind in ControllerKind::value_variants() {
            let r = stop(name, kind, SimOptions { seed: 1, bus_latency_ms: 0 });
            assert_bounded(&r);
        }
    }
}

#[test]
fn the_bounds_hold_with_bus_latency_and_other_seeds() {
    for name in ["wet-jennite", "dry-asphalt", "high-to-low", "split-mu"] {
        for &kind in ControllerKind::value_variants() {
            for seed in 1..=3 {
                assert_bounded(&stop(name, kind, SimOptions { seed, bus_latency_ms: 2 }));
            }
        }
    }
}

#[test]
fn without_abs_no_brake_is_ever_let_go() {
    for &(name, _) in scenario::BUILTINS {
        let r = stop(name, ControllerKind::None, SimOptions::default());
        assert!(r.score.longest_release_s.iter().all(|t| *t == 0.0), "{name}: {:?}", r.score.longest_release_s);
    }
}

#[test]
fn ideal_stop_with_constant_friction_and_unlimited_brakes_is_v2_over_2a() {
    let mut cfg = Config::default();
    cfg.ecb.peak_torque_nm = 1e9;
    cfg.vehicle.drag_area_m2 = 0.0;
    let tire = surface("wet-jennite").unwrap().tire;
    let road = Road::uniform("wet-jennite", tire);
    let (v0, v_end) = (100.0 / 3.6, cfg.plant.standstill_speed_mps);
    let (d, t) = ideal_stop(&cfg, &road, v0, 0.0);
    let decel = (tire.peak_mu() + cfg.vehicle.rolling_resistance) * G_MPS2;
    let expect_d = (v0 * v0 - v_end * v_end) / (2.0 * decel);
    let expect_t = (v0 - v_end) / decel;
    assert!((d / expect_d - 1.0).abs() < 0.005, "{d} m vs {expect_d} m");
    assert!((t / expect_t - 1.0).abs() < 0.005, "{t} s vs {expect_t} s");
}

/// The bound integrated in time at dt = 1e-5 s (midpoint rule), to
/// standstill, every ECB at `share(t)` of its full-current torque:
/// (distance, time).
fn fine_reference(b: &IdealBraking<'_>, cfg: &Config, v0: f64, x0: f64, share: &dyn Fn(f64) -> f64) -> (f64, f64) {
    let dt = 1e-5;
    let v_end = cfg.plant.standstill_speed_mps;
    let (mut v, mut x, mut t) = (v0, x0, 0.0);
    let mut freed = Freed::default();
    loop {
        let a1 = b.decel_with_torque_share(x, v, share(t), &mut freed);
        let (vm, xm) = (v - 0.5 * dt * a1, x + 0.5 * dt * v);
        let am = b.decel_with_torque_share(xm, vm, share(t + 0.5 * dt), &mut freed);
        let (v_next, x_next) = (v - dt * am, x + dt * vm);
        if v_next <= v_end {
            // The last step, cut where the speed reaches standstill.
            let frac = (v - v_end) / (v - v_next);
            return (x + frac * (x_next - x) - x0, t + frac * dt);
        }
        (v, x, t) = (v_next, x_next, t + dt);
    }
}

#[test]
fn both_bounds_agree_with_a_fine_time_integration() {
    let cfg = Config::default();
    let rise = |t: f64| cfg.ecb.fastest_torque_share(t);
    for name in ["dry-asphalt", "high-to-low", "low-to-high", "split-mu"] {
        let sc = Scenario::load(name).unwrap();
        let b = IdealBraking::new(&cfg, &sc.road);
        let (v0, x0) = (sc.initial_speed_mps, 5.5);
        for (label, (d, t), share) in [
            ("ideal", b.stop(v0, x0), &(|_| 1.0) as &dyn Fn(f64) -> f64),
            ("coil-rise bound", b.stop_with_coil_rise(v0, x0), &rise),
        ] {
            let (d_ref, t_ref) = fine_reference(&b, &cfg, v0, x0, share);
            assert!((d / d_ref - 1.0).abs() < 1e-3, "{name} {label}: {d} m vs {d_ref} m");
            assert!((t / t_ref - 1.0).abs() < 1e-3, "{name} {label}: {t} s vs {t_ref} s");
        }
    }
    // From 100 km/h on dry asphalt, where the front ECBs set the limit, the
    // rise costs more than 1 % of the ideal (20 ms of L / R at 28 m/s).
    let sc = Scenario::load("dry-asphalt").unwrap();
    let b = IdealBraking::new(&cfg, &sc.road);
    let (ideal, _) = b.stop(sc.initial_speed_mps, 5.5);
    let (with_rise, _) = b.stop_with_coil_rise(sc.initial_speed_mps, 5.5);
    assert!(with_rise / ideal > 1.01, "{with_rise} m against {ideal} m");
}

/// The coil-rise bound's time integration checked where it must agree with
/// the ideal: with a coil of L / R = 1 us the ECBs have all their torque at
/// once, so the two bounds are the same stop, on every kind of road.
#[test]
fn with_an_instant_coil_the_coil_rise_bound_is_the_ideal() {
    for name in [
        "dry-asphalt-50",
        "wet-jennite-100",
        "ice-30",
        "washboard-ice-dry-asphalt-5m-100",
        "washboard-ice-dry-asphalt-1m-50",
        "split-dry-asphalt-ice-100",
        "jump-dry-asphalt-to-ice-50",
        "jump-ice-to-dry-asphalt-100",
    ] {
        let case = abs_hil::matrix::find(name).unwrap();
        let mut cfg = case.config(&Config::default());
        cfg.ecb.coil_inductance_h = 1e-6 * cfg.ecb.coil_resistance_ohm;
        let b = IdealBraking::new(&cfg, &case.scenario.road);
        let v0 = case.scenario.initial_speed_mps;
        let (ideal_m, _) = b.stop(v0, 2.0);
        let (rise_m, _) = b.stop_with_coil_rise(v0, 2.0);
        assert!((rise_m / ideal_m - 1.0).abs() < 1e-4, "{name}: {rise_m} m with the rise, {ideal_m} m without");
    }
}
