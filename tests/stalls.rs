#![allow(clippy::unwrap_used)] // test helpers: a failed unwrap is a failed test
//! A node that stalls while its peer runs on: what a descheduled thread, a
//! stopped process or a loaded rig PC does to the bench. The nodes run on
//! their own tick counts, as on the real-time runner (a late tick skips the
//! periods it slept through; the node sees its next tick, not the gap), so
//! a stalled controller's clock falls behind the plant's, and its sensor
//! frames wait in the socket and arrive together.
//!
//! The faults the controller latches for the run (a coil switched off, a
//! channel failed) must come from the rig, never from the timing: a stall
//! long enough for the plant's duty timeout puts the ECBs in their safe
//! state, and the coil currents the controller then reads are not the ones
//! its duty drives. That is no coil fault.

use abs_hil::bus::{CanBus, VirtualBus};
use abs_hil::config::Config;
use abs_hil::fault::Detection;
use abs_hil::node::{ControllerNode, Outbox, PlantNode};
use abs_hil::scenario::Scenario;
use abs_hil::time::{Tick, PERIOD_1KHZ};

/// What a stop with stalls gave.
struct Stop {
    stopped: bool,
    distance_m: f64,
    latched: Vec<&'static str>,
}

/// The latching detections: a coil switched off or a channel failed.
const LATCHING: [Detection; 5] =
    [Detection::EcbOpen, Detection::EcbShort, Detection::CurrentSensor, Detection::SpeedSensor, Detection::SpeedStuck];

/// Runs `scenario` to standstill (or its time limit) with `ctrl`, on fresh
/// ports and a fresh plant; the controller's clock goes on from
/// `ctrl_index`, and it neither reads nor ticks in the plant ticks
/// `stalled` says. The plant at the end.
fn drive(ctrl: &mut ControllerNode, ctrl_index: &mut u64, scenario: &str, stalled: impl Fn(u64) -> bool) -> PlantNode {
    let cfg = Config::default();
    let sc = Scenario::load(scenario).unwrap();
    let bus = VirtualBus::seeded(7);
    let (mut pp, mut cp) = (bus.port(), bus.port());
    let mut plant = PlantNode::new(&cfg, &sc, 7);
    let mut out = Outbox::default();
    for index in 0..(sc.max_time_s * 1000.0) as u64 {
        let now = Tick::at_1khz(index);
        while let Ok(Some(rx)) = pp.try_recv() {
            plant.on_frame(&rx, now);
        }
        plant.tick(now, &mut out);
        for f in out.iter() {
            pp.send(f).unwrap();
        }
        if !stalled(index) {
            let now = Tick::at_1khz(*ctrl_index);
            *ctrl_index += 1;
            while let Ok(Some(rx)) = cp.try_recv() {
                ctrl.on_frame(&rx, now);
            }
            ctrl.tick(now, &mut out);
            for f in out.iter() {
                cp.send(f).unwrap();
            }
        }
        if plant.truth().stopped {
            break;
        }
        bus.advance(PERIOD_1KHZ);
    }
    plant
}

/// Runs `scenario` with the controller stalled for `stall_ms` plant ticks at
/// each of `at_ms` (plant time).
fn stop(scenario: &str, at_ms: &[u64], stall_ms: u64) -> Stop {
    let mut ctrl = ControllerNode::new(&Config::default());
    let plant = drive(&mut ctrl, &mut 0, scenario, |i| at_ms.iter().any(|a| (*a..*a + stall_ms).contains(&i)));
    let latched = LATCHING.iter().filter(|d| ctrl.detections.count[**d as usize] > 0).map(|d| d.name()).collect();
    Stop { stopped: plant.truth().stopped, distance_m: plant.truth().distance_m, latched }
}

#[test]
fn controller_stalls_past_the_duty_timeout_latch_no_fault_and_the_stop_completes() {
    for scenario in ["dry-asphalt", "wet-jennite", "snow"] {
        let clean = stop(scenario, &[], 0);
        assert!(clean.stopped && clean.latched.is_empty(), "{scenario} without stalls: {:?}", clean.latched);
        // Stalls of 30 and 120 ms, mid-ABS: the plant's 10 ms duty timeout
        // fires and its safe state (pedal backup) drives the coils.
        for stall_ms in [30, 120] {
            let s = stop(scenario, &[700, 1500, 2300], stall_ms);
            assert!(s.latched.is_empty(), "{scenario}, {stall_ms} ms stalls: latched {:?}", s.latched);
            assert!(s.stopped, "{scenario}, {stall_ms} ms stalls: not stopped");
            // Each stall brakes on the safe state's backup duty for its
            // length: it costs at most the distance driven unbraked for as
            // long, never a lost brake.
            let v0_mps = Scenario::load(scenario).unwrap().initial_speed_mps;
            let bound_m = clean.distance_m + 3.0 * stall_ms as f64 / 1000.0 * v0_mps;
            assert!(
                s.distance_m < bound_m,
                "{scenario}, {stall_ms} ms stalls: {:.1} m against {:.1} m without (bound {bound_m:.1} m)",
                s.distance_m,
                clean.distance_m
            );
        }
    }
}

/// Runs `scenario` to standstill with `ctrl`; the distance.
fn stop_with(ctrl: &mut ControllerNode, ctrl_index: &mut u64, scenario: &str) -> f64 {
    let plant = drive(ctrl, ctrl_index, scenario, |_| false);
    assert!(plant.truth().stopped, "{scenario}: not stopped");
    plant.truth().distance_m
}

#[test]
fn a_controller_that_saw_one_stop_end_brakes_the_next_as_a_fresh_one() {
    let cfg = Config::default();
    let fresh = stop_with(&mut ControllerNode::new(&cfg), &mut 0, "wet-jennite");
    // One controller, stop after stop, as a bench or a suite over SocketCAN
    // runs them: the plant silent for a second and a half in between.
    let mut ctrl = ControllerNode::new(&cfg);
    let mut index = 0u64;
    stop_with(&mut ctrl, &mut index, "dry-asphalt");
    let mut out = Outbox::default();
    for _ in 0..1500 {
        ctrl.tick(Tick::at_1khz(index), &mut out);
        index += 1;
    }
    assert_eq!(ctrl.rearms, 1, "the silence ends the stop");
    let second = stop_with(&mut ctrl, &mut index, "wet-jennite");
    assert!((second / fresh - 1.0).abs() < 0.005, "second stop {second:.2} m, a fresh controller's {fresh:.2} m");
}
