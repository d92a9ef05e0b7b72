//! The in-process simulation: plant node and controller node on a
//! [`VirtualBus`], exchanging the same encoded, E2E-protected frames a real
//! bus carries, faster than real time.

use crate::bus::{CanBus, VirtualBus, VirtualPort};
use crate::config::{Config, ControllerKind};
use crate::fault::{Detections, Injected};
use crate::log::LogFrame;
use crate::node::{self, ControllerNode, Outbox, PlantNode};
use crate::scenario::Scenario;
use crate::time::{Tick, PERIOD_1KHZ};
use crate::trace::{FrameCounts, Trace};

/// Result of a simulation.
#[derive(Debug, Clone)]
pub struct SimRun {
    /// The scenario.
    pub scenario: Scenario,
    /// The controller.
    pub controller: ControllerKind,
    /// The configuration used.
    pub config: Config,
    /// The record.
    pub trace: Trace,
    /// Frame counts.
    pub frames: FrameCounts,
    /// What the controller flagged (from the first fault's start on).
    pub detections: Detections,
    /// What each `[[fault]]` of the scenario did.
    pub injected: Vec<Injected>,
}

/// Options of [`run`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SimOptions {
    /// Seed of the sensor noise.
    pub seed: u64,
    /// Fixed bus latency in whole milliseconds; when not 0 it replaces the
    /// configuration's `[bus] latency_ms` (the `--bus-latency-ms` flag).
    pub bus_latency_ms: u64,
}

/// Runs a scenario to standstill (or its time limit) on the in-process bus.
pub fn run(cfg: &Config, scenario: &Scenario, opts: SimOptions) -> SimRun {
    run_logged(cfg, scenario, opts, false).0
}

/// [`run`], and when `record` every frame either node sent, stamped with
/// the bus time it reached the other node (the simulated time: the send
/// tick plus the link's latency and jitter), in order of that time. A third
/// port on the virtual bus sees every frame; it is drained into the `Vec`
/// once a tick, so nothing formats inside the loop. Without `record` the
/// `Vec` is empty and the bus has no third port; the run is the same
/// either way (the port sends nothing and draws no jitter).
pub fn run_logged(cfg: &Config, scenario: &Scenario, opts: SimOptions, record: bool) -> (SimRun, Vec<LogFrame>) {
    // `--bus-latency-ms` is the configuration's `[bus] latency_ms`: both
    // nodes see it there (the controller's coil monitor allows for it).
    let mut with_latency;
    let cfg = if opts.bus_latency_ms > 0 {
        with_latency = cfg.clone();
        with_latency.bus.latency_ms = opts.bus_latency_ms as f64;
        &with_latency
    } else {
        cfg
    };
    let links = &cfg.bus;
    // The jitter draws have their own stream, apart from the sensor noise.
    let bus = VirtualBus::seeded(opts.seed ^ 0x6a09_e667_f3bc_c908);
    let mut plant_port = bus.port_with(links.sensor_link());
    let mut ctrl_port = bus.port_with(links.command_link());
    let mut tap = record.then(|| bus.port());
    let mut plant = PlantNode::new(cfg, scenario, opts.seed);
    let mut ctrl = ControllerNode::new(cfg);
    let first_fault_s = scenario.faults.iter().map(|f| f.start_s).fold(f64::INFINITY, f64::min);
    ctrl.detections.from = std::time::Duration::from_secs_f64(first_fault_s.min(3600.0));
    let ticks = Trace::ticks_for(scenario.max_time_s, PERIOD_1KHZ);
    let mut trace = Trace::with_capacity(PERIOD_1KHZ, ticks as usize + 1);
    let mut frames = Vec::new();
    let mut out = Outbox::default();
    for index in 0..ticks {
        node::exchange(&mut plant, &mut ctrl, &mut plant_port, &mut ctrl_port, Tick::at_1khz(index), &mut out);
        trace.record(&plant);
        drain(tap.as_mut(), &mut frames);
        if plant.truth().stopped {
            break;
        }
        bus.advance(PERIOD_1KHZ);
    }
    if tap.is_some() {
        // Frames still on their way arrive after the last tick.
        let (s, c) = (links.sensor_link(), links.command_link());
        bus.advance((s.latency + s.jitter).max(c.latency + c.jitter));
        drain(tap.as_mut(), &mut frames);
        // The port's queue is in send order; a log is in order of arrival.
        frames.sort_by_key(|f| f.timestamp);
    }
    let run = SimRun {
        scenario: scenario.clone(),
        controller: cfg.controller.abs.kind,
        config: cfg.clone(),
        trace,
        frames: FrameCounts::of(&plant.stats, &ctrl.stats),
        detections: ctrl.detections,
        injected: plant.faults.injected(),
    };
    (run, frames)
}

/// Moves what reached the recording port into `frames`.
fn drain(tap: Option<&mut VirtualPort>, frames: &mut Vec<LogFrame>) {
    let Some(tap) = tap else { return };
    while let Ok(Some(rx)) = tap.try_recv() {
        frames.push(LogFrame::from_can(rx.timestamp, &rx.frame));
    }
}
