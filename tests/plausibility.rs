#![allow(clippy::unwrap_used)] // test helpers: a failed unwrap is a failed test
//! Issue 10 item 2 in process: frames that pass E2E but cannot be true,
//! second senders and unexpected senders are flagged and not trusted, and
//! no check fires on a legitimate stop.

use abs_hil::bus::{CanBus, Received, VirtualBus};
use abs_hil::can::codec::{self, Decoded, StatusMsg};
use abs_hil::can::{CanFrame, E2eSender};
use abs_hil::config::{Config, ControllerKind};
use abs_hil::matrix::SetName;
use abs_hil::node::{ControllerNode, Outbox, PlantNode};
use abs_hil::scenario::Scenario;
use abs_hil::time::Tick;
use abs_hil::wheel::Wheels;
use embedded_can::Frame as _;
use std::time::Duration;

/// Both nodes on a virtual bus, tick by tick, with `inject(tick)` frames
/// delivered to the controller (before the plant's) and `to_plant(tick)`
/// frames to the plant; calls `each` after every tick.
#[allow(clippy::too_many_arguments)]
fn drive(
    cfg: &Config,
    sc: &Scenario,
    ticks: u64,
    mut inject: impl FnMut(u64) -> Vec<CanFrame>,
    mut to_plant: impl FnMut(u64) -> Vec<CanFrame>,
    mut each: impl FnMut(u64, &PlantNode, &ControllerNode, &Outbox),
) -> (PlantNode, ControllerNode) {
    let links = cfg.bus.clone();
    let bus = VirtualBus::seeded(7);
    let mut pp = bus.port_with(links.sensor_link());
    let mut cp = bus.port_with(links.command_link());
    let mut plant = PlantNode::new(cfg, sc, 1);
    let mut ctrl = ControllerNode::new(cfg);
    let mut out = Outbox::default();
    for k in 0..ticks {
        let now = Tick::at_1khz(k);
        let stamp = Duration::from_millis(k);
        for frame in to_plant(k) {
            plant.on_frame(&Received { frame, timestamp: stamp }, now);
        }
        while let Ok(Some(rx)) = pp.try_recv() {
            plant.on_frame(&rx, now);
        }
        plant.tick(now, &mut out);
        for f in out.iter() {
            pp.send(f).unwrap();
        }
        for frame in inject(k) {
            ctrl.on_frame(&Received { frame, timestamp: stamp }, now);
        }
        while let Ok(Some(rx)) = cp.try_recv() {
            ctrl.on_frame(&rx, now);
        }
        ctrl.tick(now, &mut out);
        for f in out.iter() {
            cp.send(f).unwrap();
        }
        each(k, &plant, &ctrl, &out);
        if plant.truth().stopped {
            break;
        }
        bus.advance_ms();
    }
    (plant, ctrl)
}

fn status_of(out: &Outbox) -> Option<StatusMsg> {
    out.iter().find_map(|f| match codec::decode(f) {
        Ok(Decoded::Status(s)) => Some(s),
        _ => None,
    })
}

#[test]
fn no_check_fires_on_any_legitimate_stop_of_compare_set_all() {
    for kind in [ControllerKind::Smc, ControllerKind::None, ControllerKind::BangBang, ControllerKind::SmcAdaptive] {
        for case in SetName::All.cases() {
            let mut cfg = case.config(&Config::default());
            cfg.controller.abs.kind = kind;
            let ticks = (case.scenario.max_time_s * 1000.0) as u64;
            let (p, c) = drive(&cfg, &case.scenario, ticks, |_| vec![], |_| vec![], |_, _, _, _| {});
            let who = format!("{} {}", case.name, kind.name());
            assert_eq!((c.implausible, c.too_fast, c.counter_anomalies), ([0; 3], [0; 3], [0; 3]), "{who}");
            let s = p.stats;
            assert_eq!((s.implausible, s.too_fast, s.counter_anomalies, s.unexpected_sender), (0, 0, 0, 0), "{who}");
        }
    }
}

/// A random 8-byte payload whose CRC is right for WheelSpeeds (as one
/// random frame in 256 of a flood is) and whose counter follows `tx`.
fn forged_speeds(seed: &mut u64, tx: &mut E2eSender) -> CanFrame {
    let mut data = [0u8; 8];
    for b in &mut data {
        *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        *b = (*seed >> 56) as u8;
    }
    data[1] = (data[1] & 0xF0) | tx.next_counter();
    data[0] = abs_hil::can::e2e::crc(0x1100, &data);
    CanFrame::new(abs_hil::can::messages::WheelSpeeds::MESSAGE_ID, &data).unwrap()
}

#[test]
fn random_speed_frames_with_valid_crcs_are_dropped_as_implausible_and_flagged() {
    let cfg = Config::default();
    let sc = Scenario::load("wet-jennite").unwrap();
    let clean = drive(&cfg, &sc, 20_000, |_| vec![], |_| vec![], |_, _, _, _| {}).0.truth().distance_m;
    let (mut seed, mut tx) = (1u64, E2eSender::default());
    let mut flagged = 0;
    let mut max_est = 0.0_f64;
    let (p, c) = drive(
        &cfg,
        &sc,
        20_000,
        // From 0.5 s, every tick: one forged frame with a valid CRC and a
        // counter of its own, interleaving with the plant's.
        |k| if k >= 500 { vec![forged_speeds(&mut seed, &mut tx)] } else { vec![] },
        |_| vec![],
        |_, p, c, out| {
            if let Some(s) = status_of(out) {
                flagged += usize::from(s.faults.implausible && s.faults.second_sender);
            }
            if p.truth().speed_mps > 1.0 {
                max_est = max_est.max(c.last.est_speed_mps - p.truth().speed_mps);
            }
        },
    );
    let d = p.truth().distance_m;
    println!("forged frames: {d:.2} m against {clean:.2} m; {:?} implausible, {:?} too fast, {flagged} status frames flagged", c.implausible, c.too_fast);
    assert!(p.truth().stopped);
    assert!((d / clean - 1.0).abs() < 0.05, "{d} m against {clean} m");
    assert!(max_est < 2.0, "the speed estimate ran {max_est} m/s above the truth");
    assert!(c.implausible[0] > 1000 && c.too_fast[0] > 1000, "{:?} {:?}", c.implausible, c.too_fast);
    assert!(flagged > 100, "FaultImplausible and FaultSecondSender in the status frames: {flagged}");
}

/// Valid-CRC WheelSpeeds frames of every counter value, all four wheels
/// at `speed_radps`: whatever the plant's counter is, one of them claims
/// any gap.
fn forged_every_counter(speed_radps: f64) -> Vec<CanFrame> {
    forged_every_counter_per_wheel([speed_radps; 4])
}

/// As [`forged_every_counter`], each wheel at its own speed.
fn forged_every_counter_per_wheel(speed_radps: [f64; 4]) -> Vec<CanFrame> {
    (0..15u8)
        .map(|c| {
            let mut w: u64 = u64::from(c) << 8;
            for (k, v) in speed_radps.iter().enumerate() {
                w |= ((v / 0.025).round() as u64) << (12 + 13 * k);
            }
            let mut data = w.to_le_bytes();
            data[0] = abs_hil::can::e2e::crc(0x1100, &data);
            CanFrame::new(abs_hil::can::messages::WheelSpeeds::MESSAGE_ID, &data).unwrap()
        })
        .collect()
}

/// The wet-jennite stop with the plant's sensor frames `delay_ms` late
/// from 1.0 s for 50 ms (a sender stalled, not lost).
fn wet_jennite_with_sensors_late_ms(delay_ms: u32) -> Scenario {
    let mut sc = Scenario::load("wet-jennite").unwrap();
    let toml = format!(
        "initial_speed_kph = 100\n[[road]]\nfrom_m = 0.0\nsurface = \"wet-jennite\"\n\
         [[fault]]\nstart_s = 1.0\nduration_s = 0.05\nkind = \"delay\"\ndelay_ms = {delay_ms}\n"
    );
    sc.faults = Scenario::parse(&toml, std::path::Path::new("late.toml")).unwrap().faults;
    sc
}

#[test]
fn a_late_sender_back_in_sequence_ends_the_resync_so_a_forged_counter_gap_is_refused() {
    // The plant's sensor frames held 8 ms from 1.0 s (a late sender, not a
    // lost one): the inputs time out, the E2E receivers resync, and the
    // frames come back in sequence. 100 ms later a second sender's frames,
    // 100 rad/s above the true wheel speeds, with every counter value: the
    // ones that claim four or more lost frames would pass a plausibility
    // window widened by that claim if the resync had stayed open. Over
    // vcan one such frame took the speed estimate 9 m/s high for 1.5 s.
    let sc = wet_jennite_with_sensors_late_ms(8);
    let (max_est, p, c) = forged_burst(&sc, 1149, 1150, |w| forged_every_counter_per_wheel(w.map(|w| w + 100.0)));
    assert!(p.truth().stopped);
    assert!(c.sensor_timeouts[0] >= 1, "the delay must time the speeds out: {:?}", c.sensor_timeouts);
    assert!(max_est < 2.0, "a forged frame took the speed estimate {max_est} m/s above the truth");
    assert!(c.implausible[0] >= 1, "{:?}", c.implausible);
}

#[test]
fn a_counter_claims_no_more_lost_frames_than_the_time_since_the_last_accepted_one() {
    // In the middle of a stop, 1 ms after a genuine frame: a second
    // sender's frames 60 rad/s above the true wheel speeds, with every
    // counter value. 60 is out of reach unless lost frames are claimed:
    // with a window of 20 rad/s per cycle, the counters that claim 3 to 14
    // of them widened it to 80-300 rad/s. In the guest, under a random
    // flood on 0x100 and host load, one such frame took the speed estimate
    // up and the stop 19.5 % longer. The claim now counts only as far as
    // the time since the last accepted frame allows (two cycles here), and
    // a claimed cycle adds 3 rad/s, not 20, so every one is implausible.
    let sc = Scenario::load("wet-jennite").unwrap();
    let (max_est, p, c) = forged_burst(&sc, 1499, 1500, |w| forged_every_counter_per_wheel(w.map(|w| w + 60.0)));
    assert!(p.truth().stopped);
    assert!(max_est < 2.0, "a forged frame took the speed estimate {max_est} m/s above the truth");
    assert!(c.implausible[0] >= 14, "every forged counter but the next is implausible: {:?}", c.implausible);
}

/// A stop of `sc` with `forged(omega)` delivered to the controller in tick
/// `at`, `omega` being the wheels' true speeds in tick `seen_at`; the
/// largest amount by which the speed estimate ran above the truth, and
/// both nodes at the end.
fn forged_burst(
    sc: &Scenario,
    seen_at: u64,
    at: u64,
    forged: impl Fn([f64; 4]) -> Vec<CanFrame>,
) -> (f64, PlantNode, ControllerNode) {
    let omega = std::cell::Cell::new([0.0; 4]);
    let mut max_est = 0.0_f64;
    let (p, c) = drive(
        &Config::default(),
        sc,
        20_000,
        |k| if k == at { forged(omega.get()) } else { vec![] },
        |_| vec![],
        |k, p, c, _| {
            if k == seen_at {
                omega.set(p.truth().omega_radps.0);
            }
            if p.truth().speed_mps > 1.0 {
                max_est = max_est.max(c.last.est_speed_mps - p.truth().speed_mps);
            }
        },
    );
    (max_est, p, c)
}

/// A wet-jennite stop whose sensor frames run 4 ms late from 1.0 s (a
/// sender stalled for less than the 5 ms timeout), with `forged` delivered
/// at 1.003 s, the last tick of the gap, for the wheels' speeds of the
/// last frame before it (sent in tick 999).
fn gap_then(forged: impl Fn([f64; 4]) -> Vec<CanFrame>) -> (f64, ControllerNode) {
    let (max_est, p, c) = forged_burst(&wet_jennite_with_sensors_late_ms(4), 998, 1003, forged);
    assert!(p.truth().stopped);
    (max_est, c)
}

#[test]
fn after_a_gap_short_of_the_timeout_a_forged_frame_is_neither_taken_nor_let_move_the_estimate() {
    // The gap is real: 4 ms since the last frame, so a counter claiming 3
    // lost frames is believed. Frames 50 rad/s above the wheels (15 m/s at
    // the tire) with every counter: beyond 20 + 3 x 3 rad/s, implausible
    // (a window of 20 rad/s per cycle, 80-100 here, took them: in the
    // guest that lifted the speed estimate and lengthened a flooded stop
    // by 22 %).
    let (max_est, c) = gap_then(|w| forged_every_counter_per_wheel(w.map(|w| w + 50.0)));
    assert!(max_est < 1.0, "a forged frame took the speed estimate {max_est} m/s above the truth");
    assert_eq!(c.sensor_timeouts, [0; 3], "the genuine frames were never refused for long");
    assert!(c.implausible[0] >= 14, "{:?}", c.implausible);
    // 25 rad/s above (7.5 m/s): within the window, but a change that fast
    // waits for the next frame, and the genuine one does not confirm it.
    let (max_est, c) = gap_then(|w| forged_every_counter_per_wheel(w.map(|w| w + 25.0)));
    assert!(max_est < 1.0, "a held forged frame took the speed estimate {max_est} m/s above the truth");
    assert!(c.held[0] >= 1, "the forged frames within the window were held: {:?}", c.held);
    assert_eq!(c.sensor_timeouts, [0; 3], "the genuine frames were never refused for long");
    assert_eq!(c.counter_anomalies[0], 0, "the genuine frames stayed in sequence: {:?}", c.counter_anomalies);
}

#[test]
fn a_forged_first_frame_does_not_seed_the_speed_estimate() {
    // A flood that was running before the nodes started: the controller's
    // very first wheel-speed frame is a second sender's, with a valid CRC.
    // Over vcan that frame was taken as the reference and the estimate
    // started at 71 m/s instead of 28 (and learned a bias on the way down
    // that lengthened the stop by 9 %). A reference is now acquired from
    // two agreeing frames, at the start as after a timeout.
    let cfg = Config::default();
    let sc = Scenario::load("wet-jennite").unwrap();
    let clean = drive(&cfg, &sc, 20_000, |_| vec![], |_| vec![], |_, _, _, _| {}).0.truth().distance_m;
    let mut max_est = 0.0_f64;
    let (p, c) = drive(
        &cfg,
        &sc,
        20_000,
        |k| if k == 0 { forged_every_counter(185.0).into_iter().take(1).collect() } else { vec![] },
        |_| vec![],
        |_, p, c, _| {
            if c.state() != abs_hil::can::codec::NodeState::Idle && p.truth().speed_mps > 1.0 {
                max_est = max_est.max(c.last.est_speed_mps - p.truth().speed_mps);
            }
        },
    );
    let d = p.truth().distance_m;
    assert!(max_est < 2.0, "the forged first frame took the estimate {max_est} m/s above the truth");
    assert!((d / clean - 1.0).abs() < 0.01, "{d} m against {clean} m");
    assert_eq!(c.sensor_timeouts, [0; 3], "the genuine frames were never refused for long");
}

#[test]
fn status_and_torque_frames_from_a_third_node_are_flagged_not_recorded() {
    let cfg = Config::default();
    let sc = Scenario::load("wet-jennite").unwrap();
    // A third node claims "Idle, no ABS, 500 N m" every 10 ms, 5 ms out of
    // phase with the controller.
    let fake_status = codec::encode_status(&StatusMsg { est_speed_mps: 99.0, ..StatusMsg::default() });
    let fake_torque = codec::encode_torque_cmd(&codec::TorqueCmdMsg { torque_nm: Wheels::splat(500.0) });
    let mut recorded_fake = 0;
    let (p, _) = drive(
        &cfg,
        &sc,
        20_000,
        |_| vec![],
        |k| if k > 300 && k % 10 == 5 { vec![fake_status, fake_torque] } else { vec![] },
        |_, p, _, _| {
            let t = &p.telemetry;
            recorded_fake +=
                usize::from(t.status.est_speed_mps == 99.0 || t.torque_cmd_nm[abs_hil::wheel::Wheel::FL] == 500.0);
        },
    );
    assert!(p.truth().stopped);
    assert_eq!(recorded_fake, 0, "the third node's values reached the record");
    assert!(p.stats.unexpected_sender > 1000, "{:?}", p.stats);
}

#[test]
fn a_duty_above_100_percent_is_dropped_by_the_plant() {
    let cfg = Config::default();
    let sc = Scenario::load("wet-jennite").unwrap();
    // Valid CRC and counter, duty 102.3 % (raw 1023) on every wheel.
    let mut tx = E2eSender::default();
    let mut data = [0u8; 8];
    let bad = |tx: &mut E2eSender, data: &mut [u8; 8]| {
        *data = [0, 0, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF];
        data[1] = tx.next_counter();
        data[0] = abs_hil::can::e2e::crc(0x1080, &data[..]);
        CanFrame::new(abs_hil::can::messages::PwmDuty::MESSAGE_ID, &data[..]).unwrap()
    };
    let mut worst_duty = 0.0_f64;
    let (p, _) = drive(
        &cfg,
        &sc,
        3_000,
        |_| vec![],
        |k| if (1000..1100).contains(&k) { vec![bad(&mut tx, &mut data)] } else { vec![] },
        |_, p, _, _| worst_duty = p.telemetry.duty.iter().fold(worst_duty, |a, d| a.max(*d)),
    );
    assert!(worst_duty <= 1.0, "{worst_duty}");
    assert!(p.stats.implausible >= 100, "{:?}", p.stats);
}
