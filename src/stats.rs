//! The statistics of a real-time run as plain data: percentiles of
//! nanosecond histograms, socket counts and one node's run summary. No I/O:
//! the SocketCAN backend and the node runner fill them, the report reads and
//! prints them.

use hdrhistogram::Histogram;
use serde::Serialize;

/// Error-frame classes, in the bit order of `linux/can/error.h`.
pub const ERROR_CLASSES: [&str; 9] = [
    "tx-timeout",
    "lost-arbitration",
    "controller",
    "protocol",
    "transceiver",
    "no-ack",
    "bus-off",
    "bus-error",
    "restarted",
];

/// Counts of one socket.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SocketStats {
    /// Frames written.
    pub tx: u64,
    /// Data frames read.
    pub rx: u64,
    /// Writes retried after ENOBUFS/EAGAIN.
    pub tx_retries: u64,
    /// Frames dropped after the retries, or while the link was down.
    pub tx_dropped: u64,
    /// Error frames received.
    pub error_frames: u64,
    /// Error frames per class ([`ERROR_CLASSES`]).
    pub error_classes: [u64; 9],
    /// Times the link was found down (or the interface gone).
    pub link_down_events: u64,
    /// Successful reopens after a link-down.
    pub reopens: u64,
    /// Whether the socket is open now.
    pub up: bool,
}

/// CPU time used (user and system), as `getrusage` reports it.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct CpuTime {
    /// In user mode, ns.
    pub user_ns: u64,
    /// In the kernel, ns.
    pub system_ns: u64,
}

impl CpuTime {
    /// The time used since `earlier`.
    pub fn since(&self, earlier: CpuTime) -> CpuTime {
        CpuTime {
            user_ns: self.user_ns.saturating_sub(earlier.user_ns),
            system_ns: self.system_ns.saturating_sub(earlier.system_ns),
        }
    }
}

/// What a run cost the machine: user and system CPU seconds per second of
/// the run, of the node's own thread (the real-time loop or the capture)
/// and of its whole process (every thread, since the process started).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct CpuCost {
    /// The run's wall time, s.
    pub wall_s: f64,
    /// The thread's user time per second of run.
    pub thread_user_s_per_s: f64,
    /// The thread's system time per second of run.
    pub thread_system_s_per_s: f64,
    /// The process's user time per second of run.
    pub process_user_s_per_s: f64,
    /// The process's system time per second of run.
    pub process_system_s_per_s: f64,
}

impl CpuCost {
    /// The cost of a run of `wall` in which the thread used `thread` and
    /// the process `process`.
    pub fn of(thread: CpuTime, process: CpuTime, wall: std::time::Duration) -> Self {
        let w = wall.as_secs_f64();
        let per_s = |ns: u64| if w > 0.0 { ns as f64 * 1e-9 / w } else { 0.0 };
        CpuCost {
            wall_s: w,
            thread_user_s_per_s: per_s(thread.user_ns),
            thread_system_s_per_s: per_s(thread.system_ns),
            process_user_s_per_s: per_s(process.user_ns),
            process_system_s_per_s: per_s(process.system_ns),
        }
    }

    /// The summary line's figures, in milliseconds of CPU per second.
    pub fn to_text(&self) -> String {
        format!(
            "thread {:.1} ms/s user + {:.1} ms/s system, process {:.1} + {:.1} ms/s (over {:.2} s)",
            self.thread_user_s_per_s * 1e3,
            self.thread_system_s_per_s * 1e3,
            self.process_user_s_per_s * 1e3,
            self.process_system_s_per_s * 1e3,
            self.wall_s
        )
    }
}

/// Percentiles of a distribution, microseconds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Percentiles {
    /// Samples.
    pub count: u64,
    /// Median.
    pub p50_us: f64,
    /// 90th percentile.
    pub p90_us: f64,
    /// 99th percentile.
    pub p99_us: f64,
    /// 99.9th percentile.
    pub p999_us: f64,
    /// Largest.
    pub max_us: f64,
}

/// A histogram of nanosecond samples.
#[derive(Debug, Clone)]
pub struct NsHistogram(Histogram<u64>);

impl Default for NsHistogram {
    fn default() -> Self {
        // 1 ns .. 10 s at 3 significant digits; these bounds are valid, so
        // creation cannot fail.
        Self(Histogram::new_with_bounds(1, 10_000_000_000, 3).unwrap_or_else(|_| unreachable!("valid bounds")))
    }
}

impl NsHistogram {
    /// Records one sample in nanoseconds (0 counts as 1 ns, the lowest bound).
    pub fn record(&mut self, ns: u64) {
        self.0.saturating_record(ns.max(1));
    }

    /// The percentiles so far.
    pub fn percentiles(&self) -> Percentiles {
        let us = |q: f64| self.0.value_at_quantile(q) as f64 / 1000.0;
        Percentiles {
            count: self.0.len(),
            p50_us: us(0.5),
            p90_us: us(0.9),
            p99_us: us(0.99),
            p999_us: us(0.999),
            max_us: self.0.max() as f64 / 1000.0,
        }
    }
}

/// Statistics of one node's run, for the summary.
#[derive(Debug, Clone, Default, Serialize)]
pub struct NodeRunStats {
    /// Interface.
    pub iface: String,
    /// Tick rate.
    pub rate_hz: u32,
    /// Ticks run.
    pub cycles: u64,
    /// Deadlines missed.
    pub missed_deadlines: u64,
    /// Of the missed periods, those the node ran late on its next tick so
    /// that its time kept the wall's: the plant's physics, the
    /// controller's step (`node::MAX_CATCH_UP_PERIODS` at most per stall).
    pub caught_up: u64,
    /// Wake-up lateness.
    pub lateness: Percentiles,
    /// Newest sensor frame (kernel receive timestamp) to duty frame sent
    /// (controller only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sensor_to_duty_latency: Option<Percentiles>,
    /// Frames received by the node.
    pub frames_received: u64,
    /// Frames sent by the node.
    pub frames_sent: u64,
    /// Frames rejected by E2E checks.
    pub rejected_e2e: u64,
    /// Frames that did not decode.
    pub decode_errors: u64,
    /// Socket counts: writes retried after ENOBUFS.
    pub tx_retries: u64,
    /// Frames dropped on write.
    pub tx_dropped: u64,
    /// Error frames received.
    pub error_frames: u64,
    /// Error frames by class (`linux/can/error.h`), the non-zero ones.
    pub error_classes: Vec<(&'static str, u64)>,
    /// Link-down events.
    pub link_down_events: u64,
    /// Reopens after link-down.
    pub reopens: u64,
    /// Controller: times each input timed out (speeds, currents, chassis).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sensor_timeouts: Option<[u64; 3]>,
    /// Controller: ticks with any fault flag.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub degraded_ticks: Option<u64>,
    /// Controller: ticks that ran with every 1 ms input of their period in
    /// (on their arrival, with the input trigger), of `cycles`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ticks_with_inputs: Option<u64>,
    /// Plant in `bench`: frames on its receive identifiers that reached its
    /// socket after its loop had ended (the controller's ticks until it saw
    /// the stop, and its final safe frames), drained once the controller's
    /// thread had finished. Counted, not processed: with `frames_received`
    /// they account for every frame the controller sent.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub frames_after_stop: Option<u64>,
    /// Controller: frames dropped as implausible, per input (speeds,
    /// currents, chassis); plant: duty frames out of range.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub implausible: Option<[u64; 3]>,
    /// Controller: frames held for the next one to confirm, per input (a
    /// change faster than a wheel turns; src/plausibility.rs).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub held: Option<[u64; 3]>,
    /// Frames beyond their identifier's cycle rate (a second sender), per
    /// input (controller) or of the duty (plant, first entry).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub too_fast: Option<[u64; 3]>,
    /// Valid-CRC frames with a repeated or out-of-sequence counter, per input.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub counter_anomalies: Option<[u64; 3]>,
    /// Plant: `ControllerStatus`/`ControllerTorque` frames the controller
    /// cannot have sent (not recorded).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub unexpected_sender: Option<u64>,
    /// Plant: duty timeouts (safe state entered).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub duty_timeouts: Option<u64>,
    /// CPU cost of the run.
    pub cpu: CpuCost,
    /// Setup warnings (priority, affinity, memory lock).
    pub warnings: Vec<String>,
}

impl NodeRunStats {
    /// Text lines of the summary.
    pub fn to_text(&self, name: &str) -> String {
        let p = |x: &Percentiles| {
            format!(
                "p50 {:.0} us, p99 {:.0} us, p99.9 {:.0} us, max {:.0} us ({} samples)",
                x.p50_us, x.p99_us, x.p999_us, x.max_us, x.count
            )
        };
        let mut s = format!(
            "{name} on {} at {} Hz: {} cycles, {} missed deadlines ({} run late)\n  wake-up lateness      {}\n",
            self.iface,
            self.rate_hz,
            self.cycles,
            self.missed_deadlines,
            self.caught_up,
            p(&self.lateness)
        );
        if let Some(l) = &self.sensor_to_duty_latency {
            s += &format!("  sensor->duty latency  {}\n", p(l));
        }
        if let Some(n) = self.ticks_with_inputs {
            let pct = 100.0 * n as f64 / self.cycles.max(1) as f64;
            s += &format!("  inputs in time        {n} ticks ({pct:.1} %) ran with their period's sensor frames in\n");
        }
        s += &format!(
            "  frames                {} received, {} sent, {} rejected by E2E, {} undecodable\n  socket                {} ENOBUFS retries, {} dropped, {} error frames, {} link-down, {} reopens\n",
            self.frames_received, self.frames_sent, self.rejected_e2e, self.decode_errors, self.tx_retries, self.tx_dropped, self.error_frames, self.link_down_events, self.reopens
        );
        if !self.error_classes.is_empty() {
            let classes: Vec<String> = self.error_classes.iter().map(|(c, n)| format!("{c} {n}")).collect();
            s += &format!("  error frames by class {}\n", classes.join(", "));
        }
        if let Some(n) = self.frames_after_stop {
            s += &format!("  after the stop        {n} frames drained, not processed\n");
        }
        if let (Some(t), Some(d)) = (self.sensor_timeouts, self.degraded_ticks) {
            s += &format!(
                "  faults                sensor timeouts speeds/currents/chassis {}/{}/{}, {} degraded ticks\n",
                t[0], t[1], t[2], d
            );
        }
        if let (Some(i), Some(f), Some(c)) = (self.implausible, self.too_fast, self.counter_anomalies) {
            s += &format!(
                "  plausibility          implausible {}/{}/{}, too fast {}/{}/{}, counter anomalies {}/{}/{}\n",
                i[0], i[1], i[2], f[0], f[1], f[2], c[0], c[1], c[2]
            );
        }
        if let Some(h) = self.held {
            s += &format!("  plausibility          held for confirmation {}/{}/{}\n", h[0], h[1], h[2]);
        }
        if let Some(u) = self.unexpected_sender {
            s += &format!("  plausibility          {u} logging frames from an unexpected sender\n");
        }
        if let Some(d) = self.duty_timeouts {
            s += &format!("  faults                {d} duty timeouts\n");
        }
        s += &format!("  cpu                   {}\n", self.cpu.to_text());
        for w in &self.warnings {
            s += &format!("  warning: {w}\n");
        }
        s
    }
}
