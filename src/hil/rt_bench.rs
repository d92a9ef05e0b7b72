//! The in-process real-time bench (`abs-hil rt-bench`): the 1 kHz loop with
//! the real work and no CAN, for timing figures next to cyclictest on a host
//! without CAN.

use super::runner::drain;
use crate::bus::{CanBus, VirtualBus};
use crate::config::Config;
use crate::node::{self, ControllerNode, Outbox, PlantNode};
use crate::rt::{self, Flow, RtOptions};
use crate::scenario::Scenario;
use crate::stats::{NsHistogram, Percentiles};
use crate::time::Tick;
use rtrb::RingBuffer;
use serde::Serialize;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// What each tick of [`run_inprocess_rt`] does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum TickWork {
    /// Both nodes, every frame over the in-process bus: the real work.
    #[default]
    Full,
    /// Nothing but the loop machinery: the sleep, the lateness sample into
    /// its ring, the reader thread draining it. What this shows against
    /// cyclictest is the loop's own cost; what `full` adds is the work's
    /// (its cache and TLB footprint after each sleep among it).
    Empty,
    /// A busy wait as long as a full tick's median work ([`SPIN_NS`]),
    /// touching no memory: what `full` adds beyond it is the work's cache
    /// and TLB footprint, not its CPU time.
    Spin,
}

/// How long a [`TickWork::Spin`] tick busy-waits: about the median work
/// of a full tick on the development machine (docs/PERFORMANCE.md).
pub const SPIN_NS: u64 = 10_000;

/// Result of [`run_inprocess_rt`].
#[derive(Debug, Clone, Serialize)]
pub struct RtBenchResult {
    /// Tick rate.
    pub rate_hz: u32,
    /// What the ticks did.
    pub work: TickWork,
    /// The loop's settings: SCHED_FIFO priority, CPU, mlock, DMA latency.
    pub settings: String,
    /// Ticks run.
    pub cycles: u64,
    /// Deadlines missed.
    pub missed_deadlines: u64,
    /// Wake-up lateness.
    pub lateness: Percentiles,
    /// Work per tick (both nodes, frames over the virtual bus).
    pub tick_work: Percentiles,
    /// Stops completed.
    pub stops: u64,
    /// Setup warnings.
    pub warnings: Vec<String>,
}

impl crate::output::Render for RtBenchResult {
    fn text(&self) -> String {
        let p = |x: &Percentiles| {
            format!("p50 {:.1} us, p99 {:.1} us, p99.9 {:.1} us, max {:.1} us", x.p50_us, x.p99_us, x.p999_us, x.max_us)
        };
        let mut s = format!(
            "rt-bench: {} Hz, {} tick, {}, {} cycles, {} missed deadlines, {} stops\n  wake-up lateness  {}\n  tick work         {}\n",
            self.rate_hz,
            match self.work {
                TickWork::Full => "full",
                TickWork::Empty => "empty",
                TickWork::Spin => "spin",
            },
            self.settings,
            self.cycles,
            self.missed_deadlines,
            self.stops,
            p(&self.lateness),
            p(&self.tick_work)
        );
        for w in &self.warnings {
            s += &format!("  warning: {w}\n");
        }
        s
    }
}

/// The real-time loop with real work and no CAN: both nodes on a
/// [`crate::bus::VirtualBus`] inside one real-time thread, one tick per
/// period, the scenario restarted at each standstill. For timing figures on
/// a host without CAN (the QEMU guest's are not valid), next to cyclictest.
/// With [`TickWork::Empty`] the ticks do nothing, which separates the
/// loop machinery's cost from the work's.
pub fn run_inprocess_rt(
    cfg: &Config,
    scenario: &Scenario,
    opts: RtOptions,
    seconds: f64,
    work: TickWork,
) -> std::io::Result<RtBenchResult> {
    let cfg = cfg.clone();
    let scenario = scenario.clone();
    let ticks = (seconds * f64::from(opts.rate_hz)).ceil() as u64;
    let (mut late_tx, mut late_rx) = RingBuffer::<u32>::new(4096);
    let (mut work_tx, mut work_rx) = RingBuffer::<u32>::new(4096);
    let done = Arc::new(AtomicBool::new(false));
    let done_t = done.clone();
    let handle = std::thread::Builder::new().name("abs-rt-bench".into()).spawn(move || {
        // Held for the loop's life: it keeps the CPU wake-up latency request.
        let mut setup = rt::setup_thread(&opts);
        let warnings = std::mem::take(&mut setup.warnings);
        let mut bench = Stops::new(&cfg, &scenario, Tick::period_of_rate(opts.rate_hz));
        let never = AtomicBool::new(false);
        let r = rt::run_loop(&opts, &never, &mut late_tx, |k| {
            let work_ns = match work {
                TickWork::Full => bench.tick(k),
                TickWork::Empty => None,
                TickWork::Spin => {
                    let start = rt::monotonic_ns();
                    while rt::monotonic_ns() - start < SPIN_NS {
                        std::hint::spin_loop();
                    }
                    Some(rt::monotonic_ns() - start)
                }
            };
            if let Some(ns) = work_ns {
                let _ = work_tx.push(ns.min(u64::from(u32::MAX)) as u32);
            }
            if k + 1 >= ticks {
                Flow::Stop
            } else {
                Flow::Continue
            }
        });
        let stops = bench.stops;
        done_t.store(true, Ordering::Release);
        (r, stops, warnings)
    })?;
    let (mut late, mut work_ns) = (NsHistogram::default(), NsHistogram::default());
    while !done.load(Ordering::Acquire) {
        // Not the real-time thread: a plain sleep paces the reader.
        std::thread::sleep(Duration::from_millis(100));
        drain(&mut late, &mut late_rx);
        drain(&mut work_ns, &mut work_rx);
    }
    let (r, stops, warnings) = handle.join().map_err(|_| std::io::Error::other("real-time thread panicked"))?;
    drain(&mut late, &mut late_rx);
    drain(&mut work_ns, &mut work_rx);
    Ok(RtBenchResult {
        rate_hz: opts.rate_hz,
        work,
        settings: settings_text(&opts),
        cycles: r.cycles,
        missed_deadlines: r.missed_deadlines,
        lateness: late.percentiles(),
        tick_work: work_ns.percentiles(),
        stops,
        warnings,
    })
}

/// The full tick's work: both nodes on a virtual bus, one stop after the
/// other.
struct Stops<'a> {
    cfg: &'a Config,
    scenario: &'a Scenario,
    period: Duration,
    bus: VirtualBus,
    ports: (crate::bus::VirtualPort, crate::bus::VirtualPort),
    plant: PlantNode,
    ctrl: ControllerNode,
    out: Outbox,
    stops: u64,
    first_tick: u64,
}

impl<'a> Stops<'a> {
    fn new(cfg: &'a Config, scenario: &'a Scenario, period: Duration) -> Self {
        let bus = VirtualBus::new(0);
        let ports = (bus.port(), bus.port());
        Self {
            cfg,
            scenario,
            period,
            bus,
            ports,
            plant: PlantNode::new(cfg, scenario, 1),
            ctrl: ControllerNode::new(cfg),
            out: Outbox::default(),
            stops: 0,
            first_tick: 0,
        }
    }

    /// Loop tick `k`: one exchange of both nodes; the time it took, or
    /// `None` for the tick that ends a stop (rebuilding the nodes
    /// allocates, so it is done outside the measured work and counted).
    fn tick(&mut self, k: u64) -> Option<u64> {
        let start = rt::monotonic_ns();
        let (pp, cp) = &mut self.ports;
        let now = Tick::new(k - self.first_tick, self.period);
        node::exchange(&mut self.plant, &mut self.ctrl, pp, cp, now, &mut self.out);
        self.bus.advance(self.period);
        if !self.plant.truth().stopped {
            return Some(rt::monotonic_ns() - start);
        }
        self.stops += 1;
        self.plant = PlantNode::new(self.cfg, self.scenario, 1 + self.stops);
        self.ctrl = ControllerNode::new(self.cfg);
        while let Ok(Some(_)) = cp.try_recv() {}
        while let Ok(Some(_)) = pp.try_recv() {}
        self.first_tick = k + 1;
        None
    }
}

/// The loop's settings in words, for the report.
fn settings_text(o: &RtOptions) -> String {
    let mut s = match o.rt_priority {
        Some(p) => format!("SCHED_FIFO {p}"),
        None => "SCHED_OTHER".to_string(),
    };
    if let Some(c) = o.cpu {
        s += &format!(", CPU {c}");
    }
    if o.lock_memory {
        s += ", mlock";
    }
    if let Some(us) = o.cpu_dma_latency_us {
        s += &format!(", cpu_dma_latency {us} us");
    }
    s
}
