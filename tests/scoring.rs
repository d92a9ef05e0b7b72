#![allow(clippy::unwrap_used)] // test helpers: a failed unwrap is a failed test
//! The scoring holds up: no controller beats the ideal stop, adhesion
//! utilisation stays at or below 1, the ideal agrees with a hand
//! calculation and with a fine integration of the same bound.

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
/// standstill: (distance, time).
fn fine_reference(b: &IdealBraking<'_>, cfg: &Config, v0: f64, x0: f64) -> (f64, f64) {
    let dt = 1e-5;
    let v_end = cfg.plant.standstill_speed_mps;
    let (mut v, mut x, mut t) = (v0, x0, 0.0);
    let mut freed = Freed::default();
    loop {
        let a1 = b.decel_mps2(x, v, &mut freed);
        let (vm, xm) = (v - 0.5 * dt * a1, x + 0.5 * dt * v);
        let am = b.decel_mps2(xm, vm, &mut freed);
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
fn ideal_stop_agrees_with_a_fine_time_integration() {
    let cfg = Config::default();
    for name in ["dry-asphalt", "high-to-low", "low-to-high"] {
        let sc = Scenario::load(name).unwrap();
        let b = IdealBraking::new(&cfg, &sc.road);
        let (v0, x0) = (sc.initial_speed_mps, 5.5);
        let (d, t) = b.stop(v0, x0);
        let (d_ref, t_ref) = fine_reference(&b, &cfg, v0, x0);
        assert!((d / d_ref - 1.0).abs() < 1e-3, "{name}: {d} m vs {d_ref} m");
        assert!((t / t_ref - 1.0).abs() < 1e-3, "{name}: {t} s vs {t_ref} s");
    }
}
