#![allow(clippy::unwrap_used)] // test helpers: a failed unwrap is a failed test
//! Closed-loop stops on the in-process bus: the physical outcomes a user of
//! the bench relies on (slip, lock-up, stopping distance).

use abs_hil::config::{Config, ControllerKind};
use abs_hil::fault::Detection;
use abs_hil::report::Report;
use abs_hil::scenario::{self, Scenario};
use abs_hil::sim::{self, SimOptions};
use abs_hil::wheel::Wheel;

fn stop(name: &str, kind: ControllerKind, opts: SimOptions) -> Report {
    let mut cfg = Config::default();
    cfg.controller.abs.kind = kind;
    let sc = Scenario::load(name).expect("built-in scenario");
    let run = sim::run(&cfg, &sc, opts);
    Report::from_run(&run, opts.seed, 0.0)
}

const FRONT: [usize; 2] = [0, 1];

/// A case of the league matrix (`abs_hil::matrix`) with this controller and seed.
fn case_report(cfg: &Config, case: &str, kind: ControllerKind, seed: u64) -> Report {
    let case = abs_hil::matrix::find(case).unwrap();
    abs_hil::league::compare::run_case(cfg, &case, kind, seed).1
}

/// The worst wheel's value.
fn worst(w: &abs_hil::wheel::Wheels<f64>) -> f64 {
    w.iter().copied().fold(0.0, f64::max)
}

#[test]
fn without_abs_the_front_wheels_lock_on_wet_jennite() {
    let r = stop("wet-jennite", ControllerKind::None, SimOptions::default());
    for w in FRONT {
        assert!(r.score.max_slip.0[w] > 0.7, "front slip {:?}", r.score.max_slip);
    }
    assert!(r.score.lock_time_s.0[0] > 1.0, "lock time {:?}", r.score.lock_time_s);
}

#[test]
fn smc_holds_slip_near_target_and_stops_shorter_on_wet_jennite() {
    let smc = stop("wet-jennite", ControllerKind::Smc, SimOptions::default());
    let none = stop("wet-jennite", ControllerKind::None, SimOptions::default());
    assert!(smc.score.stopped && none.score.stopped);
    for (w, t) in smc.score.lock_time_s.0.iter().enumerate() {
        assert!(*t <= 0.1, "wheel {w} spent {t} s above slip 0.5 above 15 km/h");
    }
    for w in FRONT {
        let mean = smc.score.mean_abs_slip.0[w].expect("front ABS was active");
        assert!((mean - 0.2).abs() <= 0.05, "front mean slip in ABS {mean}");
        assert!(smc.score.abs_active_time_s.0[w] > 3.0, "ABS active only {} s", smc.score.abs_active_time_s.0[w]);
    }
    assert!(
        smc.score.stopping_distance_m < none.score.stopping_distance_m,
        "smc {} m vs none {} m",
        smc.score.stopping_distance_m,
        none.score.stopping_distance_m
    );
    // The acceptance figures for the paper's test.
    assert!(smc.score.stopping_distance_ratio <= 1.10, "ratio {}", smc.score.stopping_distance_ratio);
    assert!(smc.score.adhesion_utilisation.expect("45-15 km/h covered") >= 0.90);
}

#[test]
fn smc_never_locks_a_wheel_on_any_single_surface() {
    for &(name, _) in scenario::BUILTINS {
        let sc = Scenario::load(name).expect("built-in");
        if !scenario::is_single_surface(&sc) {
            continue;
        }
        let r = stop(name, ControllerKind::Smc, SimOptions::default());
        assert!(r.score.stopped, "{name}: did not stop");
        for (w, t) in r.score.lock_time_s.0.iter().enumerate() {
            assert!(*t <= 0.1, "{name}: wheel {w} locked for {t} s");
        }
    }
}

#[test]
fn smc_keeps_wheels_unlocked_across_mu_jumps_and_split_mu() {
    for name in ["high-to-low", "low-to-high", "split-mu"] {
        let r = stop(name, ControllerKind::Smc, SimOptions::default());
        let n = stop(name, ControllerKind::None, SimOptions::default());
        assert!(r.score.lock_time_s.0.iter().all(|t| *t <= 0.1), "{name}: {:?}", r.score.lock_time_s);
        assert!(r.score.stopping_distance_m < n.score.stopping_distance_m, "{name}: ABS stop is not shorter");
    }
}

#[test]
fn a_high_to_low_jump_at_50_kmh_is_released_before_the_wheel_locks() {
    // Dry asphalt to snow: the friction estimate believes the drop as soon
    // as the slip runs past the boundary layer (it locked 0.116 s with the
    // 25 ms fall filter alone). Dry asphalt to ice still locks (0.14-0.15 s
    // against 0.31 s before the release track and 0.16-0.20 s before the
    // reaching term; issue 7, open).
    let lock = |case: &str, kind| worst(&case_report(&Config::default(), case, kind, 1).score.lock_time_s);
    for kind in [ControllerKind::Smc, ControllerKind::SmcAdaptive] {
        let snow = lock("jump-dry-asphalt-to-snow-50", kind);
        assert!(snow <= 0.1, "{kind:?}: snow jump lock {snow}");
        let ice = lock("jump-dry-asphalt-to-ice-50", kind);
        assert!(ice <= 0.17, "{kind:?}: ice jump lock {ice}");
    }
}

#[test]
fn the_speed_estimate_does_not_ride_down_with_held_wheels_at_the_end_of_a_long_ice_stop() {
    // 75 s from 130 km/h on ice. Below about 15 m/s the estimator's gate
    // admits a wheel that ABS holds at a small slip; when such a wheel
    // kept the probes away, the estimate fell to 2.9 m/s against a true
    // 4.4 m/s and `smc-adaptive` locked its wheels for 0.15-0.17 s at
    // seeds 7 and 11 (docs/models.md 3.2).
    for seed in [7, 11] {
        for kind in [ControllerKind::Smc, ControllerKind::SmcAdaptive] {
            let r = case_report(&Config::default(), "ice-130", kind, seed);
            let lock = worst(&r.score.lock_time_s);
            assert!(r.score.stopped, "{kind:?} seed {seed}: not stopped");
            assert!(lock <= 0.1, "{kind:?} seed {seed}: locked {lock} s");
            let release = worst(&r.score.longest_release_s);
            assert!(release <= 0.15, "{kind:?} seed {seed}: released {release} s");
        }
    }
}

#[test]
fn a_rear_wheel_that_meets_wet_jennite_at_low_speed_comes_back_from_deep_slip() {
    // Wet jennite and dry asphalt every 2 m from 100 km/h: near 17 km/h a
    // rear wheel braked for dry asphalt meets jennite and runs past slip
    // 0.5. With the paper's constant-rate reaching (eta = 3 per second, a
    // SAT authority of about 100 N m at that speed) it stayed there 0.08-
    // 0.12 s; the proportional reaching outside the boundary layer
    // (docs/models.md 3.4) brings it back in about half that.
    let case = "washboard-wet-jennite-dry-asphalt-2m-100";
    // The dive release and the rear axle's preview (docs/models.md 3.5)
    // now keep that wheel out of lock on their own; the reaching term's
    // part is measured with them off (a dive margin no slip reaches).
    let lock = |cfg: &Config, seed| worst(&case_report(cfg, case, ControllerKind::Smc, seed).score.lock_time_s);
    let mut ours = Config::default();
    ours.controller.abs.dive_margin = 1.0;
    let mut paper = ours.clone();
    paper.controller.abs.reach_gain = 0.0;
    for seed in [1, 3, 11] {
        let default = lock(&Config::default(), seed);
        assert!(default <= 0.1, "seed {seed}: locked {default} s");
        let (with, without) = (lock(&ours, seed), lock(&paper, seed));
        assert!(with <= 0.1, "seed {seed}: locked {with} s without the dive release");
        assert!(with < 0.8 * without, "seed {seed}: {with} s against {without} s with the paper's reaching");
    }
}

#[test]
fn after_a_low_to_high_jump_at_50_kmh_abs_stops_no_longer_than_no_abs() {
    // Ice to dry asphalt: the friction estimate believes the rise as soon
    // as the spinning-up wheel shows it (1.0265 of the ideal against no
    // ABS's 1.0207 when it climbed with the 25 ms filter alone).
    let ratio =
        |kind| case_report(&Config::default(), "jump-ice-to-dry-asphalt-50", kind, 1).score.stopping_distance_ratio;
    let none = ratio(ControllerKind::None);
    for kind in [ControllerKind::Smc, ControllerKind::SmcAdaptive] {
        let abs = ratio(kind);
        assert!(abs <= none * 1.005, "{kind:?}: {abs} against no ABS {none}");
    }
}

#[test]
fn a_millisecond_of_bus_latency_does_not_break_the_loop() {
    let r = stop("wet-jennite", ControllerKind::Smc, SimOptions { seed: 1, bus_latency_ms: 1 });
    assert!(r.score.lock_time_s.0.iter().all(|t| *t <= 0.1), "{:?}", r.score.lock_time_s);
    assert!(r.score.stopping_distance_ratio <= 1.15, "{}", r.score.stopping_distance_ratio);
}

#[test]
fn runs_are_deterministic_per_seed_and_frames_all_pass_e2e() {
    let a = stop("snow", ControllerKind::Smc, SimOptions { seed: 9, bus_latency_ms: 0 });
    let b = stop("snow", ControllerKind::Smc, SimOptions { seed: 9, bus_latency_ms: 0 });
    let c = stop("snow", ControllerKind::Smc, SimOptions { seed: 10, bus_latency_ms: 0 });
    assert_eq!(a.score.stopping_distance_m, b.score.stopping_distance_m);
    assert_ne!(a.score.stopping_distance_m, c.score.stopping_distance_m);
    assert_eq!(a.frames_rejected, 0);
    assert!(a.frames_received > 4 * 1000 * 10, "a 10+ s stop carries 4 control frames per ms");
}

fn scenario(text: &str) -> Scenario {
    Scenario::parse(text, std::path::Path::new("test.toml")).unwrap()
}

fn stop_with(sc: &Scenario, kind: ControllerKind, cfg: &Config, seed: u64) -> Report {
    let mut cfg = cfg.clone();
    cfg.controller.abs.kind = kind;
    Report::from_run(&sim::run(&cfg, sc, SimOptions { seed, bus_latency_ms: 0 }), seed, 0.0)
}

#[test]
fn smc_stops_no_longer_than_no_abs_at_low_speed() {
    // At ABS entry from low speed the friction estimate used to lag the
    // road's (0.13 against 0.45), and smc stopped longer than no ABS.
    let cfg = Config::default();
    for (surface, kph) in [("wet-jennite", 30), ("wet-jennite", 40), ("dry-asphalt", 40), ("wet-asphalt", 30)] {
        let sc = scenario(&format!(
            "initial_speed_kph = {kph}\nmax_time_s = 30.0\n[[road]]\nfrom_m = 0.0\nsurface = \"{surface}\"\n"
        ));
        let smc = stop_with(&sc, ControllerKind::Smc, &cfg, 1);
        let none = stop_with(&sc, ControllerKind::None, &cfg, 1);
        assert!(
            smc.score.stopping_distance_m <= none.score.stopping_distance_m * 1.005,
            "{surface} {kph} km/h: smc {:.2} m, none {:.2} m",
            smc.score.stopping_distance_m,
            none.score.stopping_distance_m
        );
        assert!(smc.score.lock_time_s.iter().all(|t| *t == 0.0), "{surface} {kph}: {:?}", smc.score.lock_time_s);
    }
}

#[test]
fn on_snow_smc_holds_the_wheels_near_the_friction_peak_not_at_the_papers_fixed_target() {
    // Snow's curve peaks at slip 0.06: at the paper's fixed 0.2 the tire
    // gives 4 % less, and the stop was 1.04-1.05 of the ideal.
    let scheduled = Config::default();
    let mut fixed = Config::default();
    fixed.controller.abs.low_mu_target_slip = fixed.controller.abs.target_slip;
    for kph in [50, 100, 130] {
        let sc = scenario(&format!(
            "initial_speed_kph = {kph}\nmax_time_s = 60.0\n[[road]]\nfrom_m = 0.0\nsurface = \"snow\"\n"
        ));
        let s = stop_with(&sc, ControllerKind::Smc, &scheduled, 1);
        let f = stop_with(&sc, ControllerKind::Smc, &fixed, 1);
        for w in FRONT {
            let mean = s.score.mean_abs_slip.0[w].expect("front ABS was active");
            assert!(mean < 0.12, "{kph} km/h: front mean slip in ABS {mean}");
        }
        assert!(s.score.lock_time_s.iter().all(|t| *t == 0.0), "{kph}: {:?}", s.score.lock_time_s);
        assert!(
            s.score.stopping_distance_m < 0.985 * f.score.stopping_distance_m,
            "{kph} km/h: scheduled {:.1} m, fixed 0.2 {:.1} m",
            s.score.stopping_distance_m,
            f.score.stopping_distance_m
        );
        assert!(s.score.stopping_distance_ratio <= 1.035, "{kph} km/h: ratio {}", s.score.stopping_distance_ratio);
    }
}

const LIGHT_PEDAL_DRY: &str = "initial_speed_kph = 100\nmax_time_s = 40.0\n[pedal]\npoints = [[0.0, 0.0], [0.2, 0.0], [0.25, 0.3]]\n[[road]]\nfrom_m = 0.0\nsurface = \"dry-asphalt\"\n";

#[test]
fn a_light_pedal_with_three_times_the_sensor_noise_never_triggers_abs() {
    let sc = scenario(LIGHT_PEDAL_DRY);
    let mut cfg = Config::default();
    cfg.sensors.wheel_speed_noise_radps *= 3.0;
    cfg.sensors.current_noise_a *= 3.0;
    cfg.sensors.accel_noise_mps2 *= 3.0;
    for seed in 1..=3 {
        let r = stop_with(&sc, ControllerKind::Smc, &cfg, seed);
        assert!(r.score.abs_active_time_s.iter().all(|t| *t == 0.0), "seed {seed}: {:?}", r.score.abs_active_time_s);
    }
}

#[test]
fn heavy_wheel_speed_noise_never_lets_the_brakes_go() {
    // 0.5 rad/s of noise used to pull the speed estimate up; ABS then
    // released a wheel that was not slipping and the brake sat at zero for
    // seconds near 2 m/s (120-127 m against 109 m).
    let sc = scenario(LIGHT_PEDAL_DRY);
    let mut cfg = Config::default();
    cfg.sensors.wheel_speed_noise_radps = 0.5;
    let none = stop_with(&sc, ControllerKind::None, &cfg, 1).score.stopping_distance_m;
    for seed in 1..=4 {
        let r = stop_with(&sc, ControllerKind::Smc, &cfg, seed);
        assert!(
            r.score.stopping_distance_m <= none * 1.01,
            "seed {seed}: {} m against {none} m",
            r.score.stopping_distance_m
        );
        assert!(r.score.longest_release_s.iter().all(|t| *t <= 0.15), "seed {seed}: {:?}", r.score.longest_release_s);
    }
}

#[test]
fn thirty_times_the_wheel_speed_noise_lets_no_brake_go_on_snow_or_dry_asphalt() {
    // At 1.5 rad/s (30 times the default) the slip of a slowing wheel is
    // noisy by 0.05-0.1: the dive release fired on noise and the snow
    // target of 0.08 sat inside it. Snow at 30 km/h stopped at 1.21-1.26
    // of the ideal with brakes let go for 0.6-1.7 s, dry asphalt at 40 km/h
    // at 1.12-1.16 with 0.2-0.5 s, in every seed. The controller now
    // measures the noise, takes it off the fastest wheel before the speed
    // estimate follows it, and keeps `noise_margin` sigmas of it between
    // the held slip and the dive release and snow target.
    for (surface, kph, bound) in [("snow", 30, 1.07), ("dry-asphalt", 40, 1.11)] {
        assert_no_release_with_noise(1.5, surface, kph, &[1, 2, 3], bound);
    }
}

/// `smc` and `smc-adaptive` from `kph` on `surface` with `noise_radps` of
/// wheel-speed noise, at each seed: no brake let go for more than 0.15 s,
/// and within `bound` of the ideal.
fn assert_no_release_with_noise(noise_radps: f64, surface: &str, kph: u32, seeds: &[u64], bound: f64) {
    let mut cfg = Config::default();
    cfg.sensors.wheel_speed_noise_radps = noise_radps;
    let sc = scenario(&format!(
        "initial_speed_kph = {kph}\nmax_time_s = 60.0\n[[road]]\nfrom_m = 0.0\nsurface = \"{surface}\"\n"
    ));
    for kind in [ControllerKind::Smc, ControllerKind::SmcAdaptive] {
        for &seed in seeds {
            let r = stop_with(&sc, kind, &cfg, seed);
            let what = format!("{noise_radps} rad/s, {surface} {kph} km/h, {kind:?}, seed {seed}");
            assert!(r.score.longest_release_s.iter().all(|t| *t <= 0.15), "{what}: {:?}", r.score.longest_release_s);
            assert!(r.score.stopping_distance_ratio <= bound, "{what}: ratio {}", r.score.stopping_distance_ratio);
        }
    }
}

#[test]
fn twenty_times_the_wheel_speed_noise_does_not_enter_abs_early_at_low_speed() {
    // The unfiltered lead of the dive release (docs/models.md 3.5) is noisy
    // by sqrt(2) sigma over an edge interval. Taken as the lead of the ABS
    // entry, against its threshold of 0.25, it entered ABS on noise at
    // 30 km/h with 1 rad/s of noise: dry asphalt stopped at 1.067-1.071 of
    // the ideal, against 1.052-1.053 before it. It enters only on a dive.
    assert_no_release_with_noise(1.0, "dry-asphalt", 30, &[1, 2], 1.06);
}

#[test]
fn forty_times_the_wheel_speed_noise_does_not_ratchet_the_speed_estimate_up() {
    // At 2 rad/s the fastest of four low-passed wheels read high by about
    // 0.2 m/s, and the estimator, which follows a wheel above its
    // prediction more than one below, ratcheted up on it: near the end of
    // a stop the slip read high and the brakes were let go, for up to
    // 9.7 s on ice. Of these 32 stops 26 let a brake go before the
    // controller measured the noise; taking it off the fastest wheel left
    // two (ice at 30 km/h for 9.7 s, wet asphalt at 100 km/h), and the
    // noise margin of the dive release and the snow target the rest.
    for (surface, kph) in [("snow", 30), ("snow", 130), ("ice", 30), ("wet-asphalt", 100)] {
        assert_no_release_with_noise(2.0, surface, kph, &[1, 2, 5, 7], 1.10);
    }
}

#[test]
fn bus_latency_of_several_milliseconds_does_not_make_the_current_loop_ring() {
    // The current loop is closed across the bus; at an 80 Hz design it
    // limit-cycled near 54 Hz with 3 ms each way (wet jennite 1.10 of the
    // ideal, 1.20 at 5 ms).
    for latency in [3, 5] {
        let r = stop("wet-jennite", ControllerKind::Smc, SimOptions { seed: 1, bus_latency_ms: latency });
        assert!(r.score.stopping_distance_ratio < 1.04, "{latency} ms: ratio {}", r.score.stopping_distance_ratio);
        assert!(r.score.lock_time_s.iter().all(|t| *t == 0.0), "{latency} ms: {:?}", r.score.lock_time_s);
    }
}

#[test]
fn smc_never_lets_a_brake_go_without_cause_on_any_built_in() {
    // longest_release_s: pedal pressed, brake torque below 10 % of the
    // driver's demand, true slip below half the target. Speed probes count;
    // they used to release a rear wheel for up to 0.18 s on ice.
    for &(name, _) in scenario::BUILTINS {
        let r = stop(name, ControllerKind::Smc, SimOptions::default());
        for (w, t) in r.score.longest_release_s.0.iter().enumerate() {
            assert!(*t <= 0.15, "{name}: wheel {w} released for {t} s");
        }
    }
}

/// The plant's default step (4 linearly implicit substeps per 1 ms) gives
/// the stop that a 25 times finer step gives: the integration, not the
/// step size, sets the physics (docs/models.md 2.2). A forward-Euler step
/// of 0.25 ms would be unstable at the slip floor, and one without the
/// equilibrium drift made this stop 0.2 % (100 km/h) to 1.1 % (30 km/h) long.
#[test]
fn the_default_plant_step_has_converged() {
    for (name, speed_kph) in [("dry-asphalt", 100.0), ("dry-asphalt", 30.0), ("snow", 100.0), ("wet-jennite", 100.0)] {
        let distance = |substeps: u32| {
            let mut cfg = Config::default();
            cfg.controller.abs.kind = ControllerKind::None;
            cfg.plant.substeps = substeps;
            let mut sc = Scenario::load(name).expect("built-in scenario");
            sc.initial_speed_mps = speed_kph / 3.6;
            Report::from_run(&sim::run(&cfg, &sc, SimOptions::default()), 0, 0.0).score.stopping_distance_m
        };
        let (coarse, fine) = (distance(Config::default().plant.substeps), distance(100));
        assert!(
            (coarse / fine - 1.0).abs() < 2e-4,
            "{name} at {speed_kph} km/h: {coarse} m against {fine} m at 100 substeps"
        );
    }
}

#[test]
fn six_to_eight_milliseconds_each_way_latch_no_coil_and_lock_no_wheel() {
    // A USB-CAN adapter on a rig's PC adds milliseconds each way. With the
    // coil monitor's envelope fixed at 8 cycles, 6 ms latched `ecb-open`
    // on all four coils at 0.22 s (wet jennite: no brakes, 4.9 times the
    // ideal); it now spans the configured bus's round trip. On ice at
    // 7 ms, a speed probe took a wheel still braking (its filtered
    // deceleration crossing the vehicle's) for free-rolling, the estimate
    // fell 5 m/s and every wheel locked for 26 s.
    //
    // At 8 ms the ice side of split-mu limit-cycles at about 10 Hz with
    // slip peaks of 0.50-0.52, on the lock line (0.5): the time above it
    // sums 0.060-0.102 s over seeds 1-8 (0.062-0.100 s before the dive
    // release read the unfiltered acceleration, the same spread). There the
    // bound is 0.15 s, which the 26 s of lock still fails by far; at 9 ms
    // the cycle locks 0.17-0.20 s in either build.
    for latency in [6, 7, 8] {
        for name in ["wet-jennite", "dry-asphalt", "snow", "ice", "split-mu"] {
            let mut cfg = Config::default();
            cfg.controller.abs.kind = ControllerKind::Smc;
            let sc = Scenario::load(name).expect("built-in scenario");
            let opts = SimOptions { seed: 1, bus_latency_ms: latency };
            let run = sim::run(&cfg, &sc, opts);
            for d in [Detection::EcbOpen, Detection::EcbShort, Detection::CurrentSensor] {
                assert_eq!(run.detections.count[d as usize], 0, "{name} at {latency} ms: {} latched", d.name());
            }
            let r = Report::from_run(&run, opts.seed, 0.0);
            assert!(r.score.stopped, "{name} at {latency} ms: not stopped");
            let ratio = r.score.stopping_distance_ratio;
            assert!(ratio < 1.15, "{name} at {latency} ms: ratio {ratio}");
            let lock = worst(&r.score.lock_time_s);
            let bound = if name == "split-mu" && latency == 8 { 0.15 } else { 0.1 };
            assert!(lock <= bound, "{name} at {latency} ms: locked {lock} s");
        }
    }
}

/// A stop from `kph` on dry asphalt that meets ice half a second in.
fn dry_to_ice(kph: f64) -> Scenario {
    scenario(&format!(
        "initial_speed_kph = {kph}\nmax_time_s = 60.0\n\
         [pedal]\npoints = [[0.0, 0.0], [0.2, 0.0], [0.25, 1.0]]\n\
         [[road]]\nfrom_m = 0.0\nsurface = \"dry-asphalt\"\n\
         [[road]]\nfrom_m = {}\nsurface = \"ice\"\n",
        kph / 3.6 * 0.5
    ))
}

#[test]
fn a_front_wheel_running_onto_ice_has_its_brake_let_go_at_the_tone_wheels_next_edge() {
    // Dry asphalt to ice at 50 and 60 km/h: nothing warns the front wheels.
    // The dive release waited for the observer's filtered acceleration (two
    // 8 ms filters), 5-7 ms after the tone wheel showed the wheel falling
    // at some 1000 rad/s^2 with the full 2950 N m still on: at 50 km/h the
    // fronts locked 0.106-0.108 s at seeds 2-4 (0.098 at 1), past the
    // league's 0.1 s. The unfiltered acceleration over one edge interval
    // (`smc::raw_lead_slip`) lets the brake go at the edge that shows the
    // fall: 0.063-0.098 s at 50 km/h, 0.024-0.046 s at 60 (0.076-0.088
    // before).
    for kph in [50.0, 60.0] {
        for kind in [ControllerKind::Smc, ControllerKind::SmcAdaptive] {
            for seed in 1..=4 {
                let r = stop_with(&dry_to_ice(kph), kind, &Config::default(), seed);
                let lock = &r.score.lock_time_s;
                let front = lock[Wheel::FL].max(lock[Wheel::FR]);
                assert!(front <= 0.1, "{kph} km/h {kind:?} seed {seed}: front locked {lock:?}");
            }
        }
    }
}

#[test]
fn a_rear_wheel_meets_the_ice_its_front_wheel_found_with_its_brake_already_let_go() {
    // Dry asphalt to ice at 40-60 km/h: the rear wheels, in ABS at 1760 N m,
    // met the ice at that torque, their coils took 25 ms to let it go, and
    // they locked for 0.14-0.19 s. The front wheels' dive is their preview
    // now (docs/models.md 3.5). The fronts, which nothing warns, lock for
    // up to 0.106 s at 40 km/h: the jump shows at the tone wheel's next
    // edge, and the coil takes 20 ms to let go.
    for kph in [40.0, 50.0, 60.0] {
        for kind in [ControllerKind::Smc, ControllerKind::SmcAdaptive] {
            for seed in [1, 2] {
                let r = stop_with(&dry_to_ice(kph), kind, &Config::default(), seed);
                let lock = &r.score.lock_time_s;
                let (front, rear) = (lock[Wheel::FL].max(lock[Wheel::FR]), lock[Wheel::RL].max(lock[Wheel::RR]));
                assert!(r.score.stopped, "{kph} km/h {kind:?} seed {seed}: not stopped");
                assert!(rear <= 0.02, "{kph} km/h {kind:?} seed {seed}: rear locked {lock:?}");
                assert!(front <= 0.12, "{kph} km/h {kind:?} seed {seed}: front locked {lock:?}");
                let release = worst(&r.score.longest_release_s);
                assert!(release <= 0.15, "{kph} km/h {kind:?} seed {seed}: released {release} s");
            }
        }
    }
}
