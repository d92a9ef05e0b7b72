//! The in-process simulation: plant node and controller node on a
//! [`VirtualBus`], exchanging the same encoded, E2E-protected frames a real
//! bus carries, faster than real time.

use crate::bus::{CanBus, VirtualBus, VirtualPort};
use crate::config::{Config, ControllerKind};
use crate::node::{ControllerNode, Outbox, PlantNode, RxStats};
use crate::plant::Truth;
use crate::scenario::Scenario;
use crate::wheel::Wheels;

/// Control period of the bench: 1 kHz.
pub const PERIOD_S: f64 = 1e-3;

/// One recorded millisecond.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Plant truth at the end of the tick.
    pub truth: Truth,
    /// Pedal applied.
    pub pedal: f64,
    /// Duty applied to the ECBs.
    pub duty: Wheels<f64>,
    /// ABS mode flags from the duty frame.
    pub abs_active: Wheels<bool>,
    /// Torque commands from the controller's `ControllerTorque` frame.
    pub torque_cmd_nm: Wheels<f64>,
    /// Estimated vehicle speed from `ControllerStatus`.
    pub est_speed_mps: f64,
    /// Duty timeout safe state applied.
    pub duty_timed_out: bool,
}

/// A run's record, one sample per tick.
#[derive(Debug, Clone, Default)]
pub struct Trace {
    /// The samples.
    pub samples: Vec<Sample>,
}

impl Trace {
    /// A trace with room for `ticks` samples (no reallocation in the loop).
    pub fn with_capacity(ticks: usize) -> Self {
        Self { samples: Vec::with_capacity(ticks) }
    }

    /// Records the plant node's view of this tick.
    pub fn record(&mut self, plant: &PlantNode) {
        let tel = &plant.telemetry;
        self.samples.push(Sample {
            truth: *plant.truth(),
            pedal: plant.pedal(),
            duty: tel.duty,
            abs_active: tel.abs_active,
            torque_cmd_nm: tel.torque_cmd_nm,
            est_speed_mps: tel.status.est_speed_mps,
            duty_timed_out: tel.duty_timed_out,
        });
    }
}

/// Frame counts of a run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FrameCounts {
    /// Sent by both nodes.
    pub sent: u64,
    /// Received by both nodes.
    pub received: u64,
    /// Rejected (E2E or decode) by both nodes.
    pub rejected: u64,
}

impl FrameCounts {
    /// Sums the two nodes' counts.
    pub fn of(a: &RxStats, b: &RxStats) -> Self {
        Self { sent: a.sent + b.sent, received: a.received + b.received, rejected: a.rejected() + b.rejected() }
    }
}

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
}

/// Options of [`run`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SimOptions {
    /// Seed of the sensor noise.
    pub seed: u64,
    /// Fixed bus latency in whole milliseconds.
    pub bus_latency_ms: u64,
}

/// One tick of both nodes on a virtual bus at tick `now`: the plant reads
/// what arrived and publishes its sensors, then the controller reads them and
/// publishes its commands (applied by the plant next tick).
pub fn step_pair(
    plant: &mut PlantNode,
    ctrl: &mut ControllerNode,
    plant_port: &mut VirtualPort,
    ctrl_port: &mut VirtualPort,
    now: u64,
    out: &mut Outbox,
) {
    // The virtual bus cannot fail; `Ok(None)` ends each drain.
    while let Ok(Some(rx)) = plant_port.try_recv() {
        plant.on_frame(&rx.frame, now);
    }
    plant.tick(now, PERIOD_S, out);
    for f in out.iter() {
        let _ = plant_port.send(f);
    }
    while let Ok(Some(rx)) = ctrl_port.try_recv() {
        ctrl.on_frame(&rx.frame, now, rx.timestamp);
    }
    ctrl.tick(now, PERIOD_S, out);
    for f in out.iter() {
        let _ = ctrl_port.send(f);
    }
}

/// Runs a scenario to standstill (or its time limit) on the in-process bus.
pub fn run(cfg: &Config, scenario: &Scenario, opts: SimOptions) -> SimRun {
    let bus = VirtualBus::new(opts.bus_latency_ms);
    let mut plant_port = bus.port();
    let mut ctrl_port = bus.port();
    let mut plant = PlantNode::new(cfg, scenario, opts.seed);
    let mut ctrl = ControllerNode::new(cfg);
    let ticks = (scenario.max_time_s / PERIOD_S).ceil() as u64;
    let mut trace = Trace::with_capacity(ticks as usize + 1);
    let mut out = Outbox::default();
    for now in 0..ticks {
        step_pair(&mut plant, &mut ctrl, &mut plant_port, &mut ctrl_port, now, &mut out);
        trace.record(&plant);
        if plant.truth().stopped {
            break;
        }
        bus.advance_ms();
    }
    SimRun {
        scenario: scenario.clone(),
        controller: cfg.controller.abs.kind,
        config: cfg.clone(),
        trace,
        frames: FrameCounts::of(&plant.stats, &ctrl.stats),
    }
}
