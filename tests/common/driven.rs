//! Both bench nodes driven tick by tick through `hil::runner::run_tick`
//! (the controller, with its input trigger, through `run_triggered_tick`),
//! the body of the real-time threads' loop, without its sleep: for the
//! allocation tests (tests/alloc.rs in process, tests/vcan.rs on sockets).

use abs_hil::bus::CanBus;
use abs_hil::config::Config;
use abs_hil::hil::nodes::{ControllerRt, PlantRt};
use abs_hil::hil::runner::{self, RtNode};
use abs_hil::node::{ControllerNode, Outbox, PlantNode};
use abs_hil::time::{Tick, PERIOD_1KHZ};

/// Ticks run before counting (first-use set-up is not the tick's).
pub const WARM_UP: u64 = 500;
/// Ticks counted.
pub const TICKS: u64 = 10_000;

/// Both bench nodes as the real-time runner holds them, on a scenario long
/// enough that every counted tick records into the trace.
pub fn nodes() -> (PlantRt, ControllerRt) {
    let cfg = Config::default();
    let mut scenario = abs_hil::scenario::builtin("wet-jennite").unwrap();
    scenario.max_time_s = 20.0;
    let plant = PlantRt::new(PlantNode::new(&cfg, &scenario, 1), scenario.max_time_s, PERIOD_1KHZ, None);
    (plant, ControllerRt::new(ControllerNode::new(&cfg)))
}

/// One node with its outbox and its rings, driven tick by tick.
pub struct Driven<N: RtNode, B> {
    /// The node.
    pub node: N,
    /// Its bus.
    pub bus: B,
    out: Outbox,
    tx: runner::Senders<N::Snapshot>,
    rings: runner::Rings<N::Snapshot>,
}

impl<N: RtNode, B: CanBus> Driven<N, B> {
    /// `node` on `bus`, with fresh rings.
    pub fn new(node: N, bus: B) -> Self {
        let (_lateness, tx, rings) = runner::rings();
        Self { node, bus, out: Outbox::default(), tx, rings }
    }

    /// Runs tick `k` as the real-time thread would: a node with an input
    /// trigger through `run_triggered_tick` (its deadline already passed,
    /// so it takes what waits and never blocks), any other through
    /// `run_tick`.
    pub fn tick(&mut self, k: u64) {
        let now = Tick::at_1khz(k);
        if self.node.trigger_window().is_some() {
            runner::run_triggered_tick(&mut self.node, &mut self.bus, &mut self.out, &mut self.tx, now, 0);
        } else {
            runner::run_tick(&mut self.node, &mut self.bus, &mut self.out, &mut self.tx, now, false);
        }
    }

    /// Empties the rings as the monitor would (outside the counted ticks).
    pub fn drain(&mut self) -> usize {
        let mut n = 0;
        while self.rings.latency.pop().is_ok() {
            n += 1;
        }
        while self.rings.snapshots.pop().is_ok() {
            n += 1;
        }
        n
    }
}

/// Ticks `ticks` of both nodes, plant first (as `node::exchange` does),
/// calling `between` after each.
pub fn run<P: CanBus, C: CanBus>(
    plant: &mut Driven<PlantRt, P>,
    ctrl: &mut Driven<ControllerRt, C>,
    ticks: std::ops::Range<u64>,
    mut between: impl FnMut(u64),
) {
    for k in ticks {
        plant.tick(k);
        ctrl.tick(k);
        between(k);
    }
}
