//! Benchmarks of the pure core (criterion): one 4-wheel controller step,
//! one plant millisecond with its (4) substeps, encode + decode of one cycle's
//! frames (and through a rig profile, built-in and the example rig's), one
//! 1 kHz tick of both nodes on each profile, a whole wet-jennite stop, and the ideal stop the scoring compares
//! against. Figures in docs/PERFORMANCE.md.

use abs_hil::can::codec::{self, ChassisMsg, DutyMsg, EcbCurrentsMsg, WheelSpeedsMsg};
use abs_hil::can::E2eSender;
use abs_hil::config::Config;
use abs_hil::control::{Controller, ControllerInputs};
use abs_hil::metrics;
use abs_hil::plant::{road::Road, tire, Plant, PlantInputs};
use abs_hil::scenario::Scenario;
use abs_hil::sim::{self, SimOptions};
use abs_hil::wheel::Wheels;
use criterion::{black_box, criterion_group, criterion_main, Criterion};

fn controller_step(c: &mut Criterion) {
    let cfg = Config::default();
    let mut ctrl = Controller::new(&cfg.controller);
    let mut inp = ControllerInputs {
        wheel_speed_radps: Wheels([58.0, 58.2, 57.5, 57.7]),
        current_a: Wheels::splat(20.0),
        long_accel_mps2: -4.9,
        pedal: 1.0,
        speed_ok: Wheels::splat(true),
        current_ok: Wheels::splat(true),
        chassis_ok: true,
        speed_held: false,
    };
    // Warm the estimator and modes into ABS.
    for _ in 0..500 {
        ctrl.step(&inp, 1e-3);
    }
    let mut k = 0u32;
    c.bench_function("controller_step_4_wheels", |b| {
        b.iter(|| {
            k = k.wrapping_add(1);
            inp.wheel_speed_radps.0[0] = 58.0 + f64::from(k % 7) * 0.01;
            black_box(ctrl.step(black_box(&inp), 1e-3))
        })
    });
}

fn plant_millisecond(c: &mut Criterion) {
    let cfg = Config::default();
    let t = tire::surface("wet-jennite").map(|s| s.tire).unwrap_or(tire::SURFACES[0].tire);
    let fresh =
        || Plant::new(&cfg.vehicle, &cfg.ecb, &cfg.sensors, &cfg.plant, Road::uniform("wet-jennite", t), 27.0, 1);
    let mut plant = fresh();
    let inp = PlantInputs { duty: Wheels::splat(0.5), pedal: 1.0 };
    c.bench_function("plant_1ms_4_substeps", |b| {
        b.iter(|| {
            if plant.truth().stopped {
                plant = fresh();
            }
            black_box(plant.step(black_box(&inp), 1e-3))
        })
    });
}

fn codec_cycle(c: &mut Criterion) {
    let (mut a, mut b2, mut c2, mut d) =
        (E2eSender::default(), E2eSender::default(), E2eSender::default(), E2eSender::default());
    let speeds = WheelSpeedsMsg { speed_radps: Wheels([58.0, 58.1, 57.0, 57.2]) };
    let currents = EcbCurrentsMsg { current_a: Wheels([20.0, 20.5, 13.0, 13.1]) };
    let chassis = ChassisMsg { long_accel_mps2: -4.9, pedal: 1.0 };
    let duty = DutyMsg { duty: Wheels([0.7, 0.7, 0.5, 0.5]), abs_active: Wheels::splat(true) };
    c.bench_function("encode_decode_one_cycle_4_frames", |bch| {
        bch.iter(|| {
            let frames = [
                codec::encode_wheel_speeds(black_box(&speeds), &mut a),
                codec::encode_ecb_currents(black_box(&currents), &mut b2),
                codec::encode_chassis(black_box(&chassis), &mut c2),
                codec::encode_duty(black_box(&duty), &mut d),
            ];
            for f in &frames {
                black_box(codec::decode(f).ok());
            }
        })
    });
}

/// The same cycle's four frames through a rig profile's packing plan: the
/// built-in profile and the example rig (docs/examples/rig/brake_ecu.toml:
/// Motorola, km/h, mA, g, a 29-bit id, a CRC in the last byte).
fn rig_cycle(c: &mut Criterion) {
    use abs_hil::rig::{profile, Group, Rig, Sig, Values};
    let example = match profile::load(std::path::Path::new("docs/examples/rig/brake_ecu.toml"), 0.385) {
        Ok(r) => r,
        Err(e) => panic!("the example profile compiles: {e}"),
    };
    let mut v = Values::default();
    v.set_wheels(Sig::WheelSpeedFl, [58.0, 58.1, 57.0, 57.2]);
    v.set_wheels(Sig::EcbCurrentFl, [20.0, 20.5, 13.0, 13.1]);
    v.set(Sig::LongAccel, -4.9);
    v.set(Sig::BrakePedal, 1.0);
    v.set_wheels(Sig::DutyFl, [0.7, 0.7, 0.5, 0.5]);
    let groups = [Group::WheelSpeeds, Group::EcbCurrents, Group::Chassis, Group::Duty];
    for (name, rig) in [("rig_cycle_4_frames_builtin", Rig::builtin()), ("rig_cycle_4_frames_example", &example)] {
        let mut tx = [E2eSender::default(), E2eSender::default(), E2eSender::default(), E2eSender::default()];
        c.bench_function(name, |bch| {
            bch.iter(|| {
                let mut out = Values::default();
                for (g, t) in groups.iter().zip(tx.iter_mut()) {
                    if let Some(f) = rig.encode(*g, black_box(&v), Some(t)) {
                        black_box(rig.decode_values(&f, &mut out).ok());
                    }
                }
                black_box(out)
            })
        });
    }
}

/// One 1 kHz tick of both nodes, frames through the in-process bus, mid-stop
/// on wet jennite (ABS working): with our frames and with the example rig's
/// profile (10 ms wheel speeds, 5 ms currents, 20 ms pedal; Motorola, km/h,
/// mA, g, a 29-bit duty identifier).
fn node_tick(c: &mut Criterion) {
    use abs_hil::bus::VirtualBus;
    use abs_hil::config::RigRef;
    use abs_hil::node::{self, ControllerNode, Outbox, PlantNode};
    use abs_hil::time::{Tick, PERIOD_1KHZ};
    let sc = Scenario::load("wet-jennite").expect("built-in");
    let mut example = Config::default();
    let path = std::path::Path::new("docs/examples/rig/brake_ecu.toml");
    example.rig = match abs_hil::rig::profile::load(path, example.vehicle.wheel_radius_m) {
        Ok(r) => RigRef::leak(r),
        Err(e) => panic!("the example profile compiles: {e}"),
    };
    for (name, cfg) in [("node_tick_both_nodes_builtin", Config::default()), ("node_tick_both_nodes_example", example)]
    {
        let bus = VirtualBus::seeded(1);
        let (mut pp, mut cp) = (bus.port(), bus.port());
        let fresh = || (PlantNode::new(&cfg, &sc, 1), ControllerNode::new(&cfg));
        let (mut plant, mut ctrl) = fresh();
        let mut out = Outbox::default();
        let mut index = 0u64;
        let mut tick = |plant: &mut PlantNode, ctrl: &mut ControllerNode| {
            node::exchange(plant, ctrl, &mut pp, &mut cp, Tick::at_1khz(index), &mut out);
            bus.advance(PERIOD_1KHZ);
            index += 1;
        };
        // Into the stop, ABS working.
        for _ in 0..1000 {
            tick(&mut plant, &mut ctrl);
        }
        c.bench_function(name, |b| {
            b.iter(|| {
                if plant.truth().stopped {
                    (plant, ctrl) = fresh();
                }
                tick(&mut plant, &mut ctrl);
                black_box(ctrl.last.duty)
            })
        });
    }
}

fn whole_stop(c: &mut Criterion) {
    let cfg = Config::default();
    let sc = Scenario::load("wet-jennite").expect("built-in");
    let mut g = c.benchmark_group("whole_stop");
    g.sample_size(20);
    g.bench_function("wet_jennite_100kph_smc", |b| b.iter(|| black_box(sim::run(&cfg, &sc, SimOptions::default()))));
    g.finish();
}

fn ideal_stop(c: &mut Criterion) {
    let cfg = Config::default();
    let mut g = c.benchmark_group("ideal_stop");
    g.sample_size(20);
    for name in ["wet-jennite", "dry-asphalt", "high-to-low", "snow"] {
        let sc = Scenario::load(name).expect("built-in");
        g.bench_function(name, |b| {
            b.iter(|| black_box(metrics::ideal_stop(&cfg, &sc.road, black_box(sc.initial_speed_mps), 5.5)))
        });
        // Both bounds a report scores against: the ideal and the coil-rise bound.
        g.bench_function(format!("{name}_with_coil_rise"), |b| {
            b.iter(|| black_box(metrics::bounds(&cfg, &sc.road, black_box(sc.initial_speed_mps), 5.5)))
        });
    }
    g.finish();
}

criterion_group!(
    benches,
    controller_step,
    plant_millisecond,
    codec_cycle,
    rig_cycle,
    node_tick,
    whole_stop,
    ideal_stop
);
criterion_main!(benches);
