#![allow(clippy::unwrap_used)] // test helpers: a failed unwrap is a failed test
//! Issue 10 item 3 in process: what the record and the scores say when the
//! controller goes silent, and what the controller says when it stops.

use abs_hil::bus::{CanBus, VirtualBus};
use abs_hil::can::codec::{self, Decoded, NodeState};
use abs_hil::config::Config;
use abs_hil::node::{self, ControllerNode, Outbox, PlantNode};
use abs_hil::report::Report;
use abs_hil::scenario::Scenario;
use abs_hil::time::{Tick, PERIOD_1KHZ};
use abs_hil::trace::{FrameCounts, Trace};
use abs_hil::wheel::Wheel;

/// A long snow stop: ABS works for many seconds if the controller lives.
fn long_snow() -> Scenario {
    let mut sc = Scenario::load("snow").unwrap();
    sc.initial_speed_mps = 60.0 / 3.6;
    sc.max_time_s = 40.0;
    sc
}

#[test]
fn abs_time_stops_counting_when_the_controller_goes_silent() {
    let cfg = Config::default();
    let sc = long_snow();
    let bus = VirtualBus::new(0);
    let (mut plant_port, mut ctrl_port) = (bus.port(), bus.port());
    let mut plant = PlantNode::new(&cfg, &sc, 1);
    let mut ctrl = ControllerNode::new(&cfg);
    let mut out = Outbox::default();
    let mut trace = Trace::with_capacity(PERIOD_1KHZ, 50_000);
    let mut killed_at_s = None;
    let mut k = 0;
    while !plant.truth().stopped && k < 40_000 {
        let now = Tick::at_1khz(k);
        match killed_at_s {
            None => {
                node::exchange(&mut plant, &mut ctrl, &mut plant_port, &mut ctrl_port, now, &mut out);
                // Kill it once ABS has held every wheel for a while.
                if plant.truth().time_s > 1.0 && ctrl.last.abs_active.iter().all(|a| *a) {
                    killed_at_s = Some(plant.truth().time_s);
                }
            }
            // The controller is gone: only the plant runs.
            Some(_) => {
                while let Ok(Some(rx)) = plant_port.try_recv() {
                    plant.on_frame(&rx, now);
                }
                plant.tick(now, &mut out);
            }
        }
        trace.record(&plant);
        bus.advance_ms();
        k += 1;
    }
    let killed_at_s = killed_at_s.expect("ABS became active on every wheel");
    let r = Report::from_trace(&sc, "smc", &cfg, &trace, FrameCounts::default(), 1, 0.0);
    assert!(r.score.stopped, "the pedal-backup safe state stops the vehicle");
    assert_eq!(r.duty_timeouts, 1);
    // ABS counted up to the kill (plus the 10 ms duty timeout), not over
    // the whole stop.
    let abs_limit = killed_at_s - r.score.brake_start_s + 0.011;
    let stop_end_s = r.score.brake_start_s + r.score.stop_time_s;
    assert!(stop_end_s > killed_at_s + 2.0, "the stop went on well after the kill: {stop_end_s} s");
    for w in Wheel::ALL {
        let t = r.score.abs_active_time_s[w];
        assert!(t <= abs_limit, "{w:?}: {t} s of ABS, controller killed {abs_limit} s into the stop");
        assert!(t > 0.5, "{w:?}: ABS was active before the kill ({t} s)");
    }
    // Nor does the record keep the dead controller's torque commands or
    // ABS mode bits.
    let last = trace.samples.last().unwrap();
    assert!(last.abs_active.iter().all(|a| !a));
    assert!(last.torque_cmd_nm.iter().all(|t| *t == 0.0), "{:?}", last.torque_cmd_nm);
    assert!(plant.telemetry.status.abs_mode.iter().all(|a| !a));
}

#[test]
fn the_safe_stop_status_frame_clears_the_abs_mode_bits() {
    let cfg = Config::default();
    let sc = long_snow();
    let bus = VirtualBus::new(0);
    let (mut plant_port, mut ctrl_port) = (bus.port(), bus.port());
    let mut plant = PlantNode::new(&cfg, &sc, 1);
    let mut ctrl = ControllerNode::new(&cfg);
    let mut out = Outbox::default();
    let mut k = 0;
    while !(plant.truth().time_s > 1.0 && ctrl.last.abs_active.iter().all(|a| *a)) {
        node::exchange(&mut plant, &mut ctrl, &mut plant_port, &mut ctrl_port, Tick::at_1khz(k), &mut out);
        bus.advance_ms();
        k += 1;
        assert!(k < 20_000, "ABS never active on every wheel");
    }
    ctrl.shutdown(&mut out);
    let mut status = None;
    for f in out.iter() {
        match codec::decode(f).unwrap() {
            Decoded::Status(s) => status = Some(s),
            Decoded::Duty(d) => {
                assert!(d.abs_active.iter().all(|a| !a) && d.duty.iter().all(|d| *d == 0.0), "{d:?}")
            }
            other => panic!("unexpected frame on shutdown: {other:?}"),
        }
        ctrl_port.send(f).unwrap();
    }
    let status = status.expect("a status frame on shutdown");
    assert_eq!(status.state, NodeState::SafeStop);
    assert!(status.abs_mode.iter().all(|a| !a), "SafeStop still says ABS: {:?}", status.abs_mode);
    // The plant records it so.
    bus.advance_ms();
    let now = Tick::at_1khz(k);
    while let Ok(Some(rx)) = plant_port.try_recv() {
        plant.on_frame(&rx, now);
    }
    plant.tick(now, &mut out);
    assert_eq!(plant.telemetry.status.state, NodeState::SafeStop);
    assert!(plant.telemetry.abs_active.iter().all(|a| !a) && plant.telemetry.status.abs_mode.iter().all(|a| !a));
}
