#![allow(clippy::unwrap_used)] // test helpers: a failed unwrap is a failed test
//! Issue 10 item 3 in process: what the record and the scores say when the
//! controller goes silent, and what the controller says when it stops.

use abs_hil::bus::{CanBus, VirtualBus, VirtualPort};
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

/// Both nodes of a [`long_snow`] stop on a virtual bus.
struct Rig {
    bus: VirtualBus,
    plant_port: VirtualPort,
    ctrl_port: VirtualPort,
    plant: PlantNode,
    ctrl: ControllerNode,
    out: Outbox,
}

impl Rig {
    fn new(cfg: &Config, sc: &Scenario) -> Self {
        let bus = VirtualBus::new(0);
        let (plant_port, ctrl_port) = (bus.port(), bus.port());
        let (plant, ctrl) = (PlantNode::new(cfg, sc, 1), ControllerNode::new(cfg));
        Self { bus, plant_port, ctrl_port, plant, ctrl, out: Outbox::default() }
    }

    /// Tick `now` of both nodes.
    fn exchange(&mut self, now: Tick) {
        node::exchange(&mut self.plant, &mut self.ctrl, &mut self.plant_port, &mut self.ctrl_port, now, &mut self.out);
    }

    /// Tick `now` of the plant alone, on what reached it.
    fn plant_tick(&mut self, now: Tick) {
        while let Ok(Some(rx)) = self.plant_port.try_recv() {
            self.plant.on_frame(&rx, now);
        }
        self.plant.tick(now, &mut self.out);
    }

    /// ABS has held every wheel for a while.
    fn abs_settled(&self) -> bool {
        self.plant.truth().time_s > 1.0 && self.ctrl.last.abs_active.iter().all(|a| *a)
    }
}

#[test]
fn abs_time_stops_counting_when_the_controller_goes_silent() {
    let cfg = Config::default();
    let sc = long_snow();
    let mut rig = Rig::new(&cfg, &sc);
    let mut trace = Trace::with_capacity(PERIOD_1KHZ, 50_000);
    let mut killed_at_s = None;
    let mut k = 0;
    while !rig.plant.truth().stopped && k < 40_000 {
        let now = Tick::at_1khz(k);
        match killed_at_s {
            None => {
                rig.exchange(now);
                // Kill it once ABS has held every wheel for a while.
                if rig.abs_settled() {
                    killed_at_s = Some(rig.plant.truth().time_s);
                }
            }
            // The controller is gone: only the plant runs.
            Some(_) => rig.plant_tick(now),
        }
        trace.record(&rig.plant);
        rig.bus.advance_ms();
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
    assert!(rig.plant.telemetry.status.abs_mode.iter().all(|a| !a));
}

#[test]
fn the_safe_stop_status_frame_clears_the_abs_mode_bits() {
    let cfg = Config::default();
    let sc = long_snow();
    let mut rig = Rig::new(&cfg, &sc);
    let mut k = 0;
    while !rig.abs_settled() {
        rig.exchange(Tick::at_1khz(k));
        rig.bus.advance_ms();
        k += 1;
        assert!(k < 20_000, "ABS never active on every wheel");
    }
    rig.ctrl.shutdown(&mut rig.out);
    let mut status = None;
    for f in rig.out.iter() {
        match codec::decode(f).unwrap() {
            Decoded::Status(s) => status = Some(s),
            Decoded::Duty(d) => {
                assert!(d.abs_active.iter().all(|a| !a) && d.duty.iter().all(|d| *d == 0.0), "{d:?}")
            }
            other => panic!("unexpected frame on shutdown: {other:?}"),
        }
        rig.ctrl_port.send(f).unwrap();
    }
    let status = status.expect("a status frame on shutdown");
    assert_eq!(status.state, NodeState::SafeStop);
    assert!(status.abs_mode.iter().all(|a| !a), "SafeStop still says ABS: {:?}", status.abs_mode);
    // The plant records it so.
    rig.bus.advance_ms();
    rig.plant_tick(Tick::at_1khz(k));
    let t = &rig.plant.telemetry;
    assert_eq!(t.status.state, NodeState::SafeStop);
    assert!(t.abs_active.iter().all(|a| !a) && t.status.abs_mode.iter().all(|a| !a));
}
