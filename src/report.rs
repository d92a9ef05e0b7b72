//! The report of a run: the JSON object of `--json` and the text report.

use crate::config::Config;
use crate::metrics::{self, Score};
use crate::scenario::Scenario;
use crate::sim::SimRun;
use crate::stats::NodeRunStats;
use crate::trace::{FrameCounts, Trace};
use crate::wheel::Wheels;
use serde::Serialize;
use std::fmt::Write as _;

/// Everything `sim` (and `plant`) reports about a stop. Per-wheel arrays are
/// in the order FL, FR, RL, RR.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// Scenario name.
    pub scenario: String,
    /// Controller: "smc" or "none".
    pub controller: String,
    /// Seed of the sensor noise.
    pub seed: u64,
    /// Speed at the start.
    pub initial_speed_mps: f64,
    /// The scored stop: distances, times, adhesion, per-wheel slip and
    /// lock-up (its fields are keys of the JSON object).
    #[serde(flatten)]
    pub score: Score,
    /// Target slip of the controller.
    pub target_slip: f64,
    /// Frames sent by the nodes.
    pub frames_sent: u64,
    /// Frames received by the nodes.
    pub frames_received: u64,
    /// Frames rejected (E2E or decode).
    pub frames_rejected: u64,
    /// Wall-clock time of the run (not part of the physics).
    pub wall_time_s: f64,
    /// Simulated time over wall time.
    pub real_time_factor: f64,
    /// Times the plant's duty timeout put the ECB drivers in their safe state.
    pub duty_timeouts: u64,
    /// Real-time node statistics (SocketCAN runs only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub hil: Option<HilSummary>,
    /// With `[[fault]]` entries: what the controller flagged from the first
    /// fault on, each detection's name and count (docs/scenarios.md).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub detections: Vec<(&'static str, u64)>,
}

/// Statistics of the real-time nodes of a SocketCAN run.
#[derive(Debug, Clone, Serialize)]
pub struct HilSummary {
    /// The plant node.
    pub plant: NodeRunStats,
    /// The controller node, when it ran in the same process (`bench`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub controller: Option<NodeRunStats>,
}

impl Report {
    /// Scores a run and builds its report.
    pub fn from_run(run: &SimRun, seed: u64, wall_time_s: f64) -> Self {
        let r = Self::from_trace(
            &run.scenario,
            run.controller.name(),
            &run.config,
            &run.trace,
            run.frames,
            seed,
            wall_time_s,
        );
        r.with_detections(run)
    }

    /// The controller's detections of a run with faults (none without).
    fn with_detections(mut self, run: &SimRun) -> Self {
        if !run.scenario.faults.is_empty() {
            let fired = crate::fault::Detection::ALL.iter().zip(run.detections.count).filter(|(_, n)| *n > 0);
            self.detections = fired.map(|(d, n)| (d.name(), n)).collect();
        }
        self
    }

    /// [`Self::from_run`] with the ideal stop from `ideal` (see
    /// [`metrics::score`]).
    pub fn from_run_with(
        run: &SimRun,
        seed: u64,
        wall_time_s: f64,
        ideal: &dyn Fn(f64, f64) -> metrics::Bounds,
    ) -> Self {
        let name = run.controller.name();
        Self::scored(&run.scenario, name, &run.config, &run.trace, run.frames, seed, wall_time_s, ideal)
            .with_detections(run)
    }

    /// Scores a recorded trace (in-process or SocketCAN) and builds its report.
    pub fn from_trace(
        scenario: &Scenario,
        controller: &str,
        cfg: &Config,
        trace: &Trace,
        frames: FrameCounts,
        seed: u64,
        wall_time_s: f64,
    ) -> Self {
        let ideal = |v, x| metrics::bounds(cfg, &scenario.road, v, x);
        Self::scored(scenario, controller, cfg, trace, frames, seed, wall_time_s, &ideal)
    }

    /// Scores `trace` with the ideal stop from `ideal` and builds the report.
    #[allow(clippy::too_many_arguments)]
    fn scored(
        scenario: &Scenario,
        controller: &str,
        cfg: &Config,
        trace: &Trace,
        frames: FrameCounts,
        seed: u64,
        wall_time_s: f64,
        ideal: &dyn Fn(f64, f64) -> metrics::Bounds,
    ) -> Self {
        let target = cfg.controller.abs.lowest_target_slip();
        let brake = scenario.pedal.first_application_s().unwrap_or(0.0);
        let s = metrics::score(cfg, &scenario.road, trace, brake, target, ideal);
        let samples = &trace.samples;
        let sim_time = samples.last().map_or(0.0, |s| s.truth.time_s);
        let duty_timeouts = samples.windows(2).filter(|w| w[1].duty_timed_out && !w[0].duty_timed_out).count() as u64;
        let mut r = Self::new(
            &scenario.name,
            controller,
            seed,
            scenario.initial_speed_mps,
            &s,
            target,
            frames,
            sim_time,
            wall_time_s,
        );
        r.duty_timeouts = duty_timeouts;
        r
    }

    /// Builds a report from a score.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        scenario: &str,
        controller: &str,
        seed: u64,
        initial_speed_mps: f64,
        s: &Score,
        target_slip: f64,
        frames: FrameCounts,
        sim_time_s: f64,
        wall_time_s: f64,
    ) -> Self {
        Self {
            scenario: scenario.into(),
            controller: controller.into(),
            seed,
            initial_speed_mps,
            score: s.clone(),
            target_slip,
            frames_sent: frames.sent,
            frames_received: frames.received,
            frames_rejected: frames.rejected,
            wall_time_s,
            real_time_factor: if wall_time_s > 0.0 { sim_time_s / wall_time_s } else { f64::INFINITY },
            duty_timeouts: 0,
            hil: None,
            detections: Vec::new(),
        }
    }

    /// The JSON object, one line.
    pub fn to_json(&self) -> String {
        // A struct of numbers, strings and options always serialises.
        serde_json::to_string(self).unwrap_or_else(|e| format!("{{\"error\":\"{e}\"}}"))
    }

    /// The readable report.
    pub fn to_text(&self) -> String {
        let mut o = String::new();
        let opt = |v: Option<f64>| v.map_or("n/a".to_string(), |v| format!("{v:.3}"));
        let w4 = |v: &Wheels<f64>, p: usize| v.iter().map(|x| format!("{x:>7.p$}")).collect::<String>();
        let w4o = |v: &Wheels<Option<f64>>| {
            v.iter().map(|x| x.map_or("    n/a".into(), |x| format!("{x:>7.3}"))).collect::<String>()
        };
        let _ =
            writeln!(o, "abs-hil: scenario {} | controller {} | seed {}", self.scenario, self.controller, self.seed);
        let _ = writeln!(o, "  initial speed          {:8.1} km/h", self.initial_speed_mps * 3.6);
        let _ = writeln!(
            o,
            "  stop                   {:8.2} s, {:.2} m{}",
            self.score.stop_time_s,
            self.score.stopping_distance_m,
            if self.score.stopped { "" } else { "  (NOT STOPPED within the scenario's time)" }
        );
        let _ = writeln!(
            o,
            "  ideal stop             {:8.2} m  (best slip for tire and ECB on every wheel)",
            self.score.ideal_stopping_distance_m
        );
        let rise_m = self.score.coil_rise_stopping_distance_m;
        let _ = writeln!(
            o,
            "  coil-rise bound        {:8.2} m  ({:.3} of the ideal: the coils' fastest rise from the pedal)",
            rise_m,
            rise_m / self.score.ideal_stopping_distance_m.max(1e-9)
        );
        let _ = writeln!(
            o,
            "  distance ratio         {:8.3}  ({:.3} of the coil-rise bound)",
            self.score.stopping_distance_ratio,
            self.score.stopping_distance_m / rise_m.max(1e-9)
        );
        let _ = writeln!(
            o,
            "  adhesion utilisation   {:>8}  (z_AL {} g / best k_M {} g, R13-H pass >= 0.75)",
            opt(self.score.adhesion_utilisation),
            opt(self.score.z_al),
            opt(self.score.k_m)
        );
        let _ = writeln!(o, "  per wheel                   FL     FR     RL     RR");
        let _ = writeln!(o, "  max slip (>15 km/h)     {}", w4(&self.score.max_slip, 3));
        let _ = writeln!(o, "  lock time s (>0.5)      {}", w4(&self.score.lock_time_s, 3));
        let _ = writeln!(o, "  ABS active s            {}", w4(&self.score.abs_active_time_s, 3));
        let _ = writeln!(o, "  mean slip in ABS        {}", w4o(&self.score.mean_abs_slip));
        let _ =
            writeln!(o, "  slip RMS error in ABS   {}  (target {})", w4o(&self.score.slip_rms_error), self.target_slip);
        let _ = writeln!(o, "  longest release s       {}  (no torque, no slip)", w4(&self.score.longest_release_s, 3));
        let _ = writeln!(o, "  duty chatter /s         {}", w4(&self.score.duty_chatter_per_s, 1));
        let _ = writeln!(
            o,
            "  frames                 {} sent, {} received, {} rejected",
            self.frames_sent, self.frames_received, self.frames_rejected
        );
        if self.duty_timeouts > 0 {
            let _ = writeln!(o, "  duty timeouts          {:8}  (ECB drivers in their safe state)", self.duty_timeouts);
        }
        let _ = writeln!(
            o,
            "  wall time              {:8.3} s  (real-time factor {:.1}x, {:.1} runs/s)",
            self.wall_time_s,
            self.real_time_factor,
            1.0 / self.wall_time_s.max(1e-9)
        );
        if let Some(h) = &self.hil {
            o.push_str(&h.plant.to_text("plant"));
            if let Some(c) = &h.controller {
                o.push_str(&c.to_text("controller"));
            }
        }
        o
    }
}

impl crate::output::Render for Report {
    fn text(&self) -> String {
        self.to_text()
    }
}

/// The markdown table of docs/RESULTS.md: one row per report.
pub fn results_table(reports: &[Report]) -> String {
    let mut o = String::new();
    let f3 = |v: Option<f64>| v.map_or("n/a".to_string(), |v| format!("{v:.3}"));
    let w = |v: &Wheels<f64>| v.iter().map(|x| format!("{x:.2}")).collect::<Vec<_>>().join(" / ");
    let _ = writeln!(
        o,
        "| scenario | controller | stopped | stop (s) | distance (m) | ideal (m) | ratio | adhesion util. | max slip FL/FR/RL/RR | lock s FL/FR/RL/RR | ABS s FL/FR/RL/RR | longest release s FL/FR/RL/RR |"
    );
    let _ = writeln!(o, "|---|---|---|---|---|---|---|---|---|---|---|---|");
    for r in reports {
        let _ = writeln!(
            o,
            "| {} | {} | {} | {:.2} | {:.1} | {:.1} | {:.3} | {} | {} | {} | {} | {} |",
            r.scenario,
            r.controller,
            if r.score.stopped { "yes" } else { "no" },
            r.score.stop_time_s,
            r.score.stopping_distance_m,
            r.score.ideal_stopping_distance_m,
            r.score.stopping_distance_ratio,
            f3(r.score.adhesion_utilisation),
            w(&r.score.max_slip),
            w(&r.score.lock_time_s),
            w(&r.score.abs_active_time_s),
            w(&r.score.longest_release_s)
        );
    }
    o
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use crate::scenario::Scenario;
    use crate::sim::{self, SimOptions};

    #[test]
    fn text_report_carries_the_real_time_statistics_of_a_socketcan_run() {
        let cfg = Config::default();
        let sc = Scenario::load("wet-jennite").unwrap();
        let mut r = Report::from_run(&sim::run(&cfg, &sc, SimOptions::default()), 1, 0.1);
        assert!(!r.to_text().contains("missed deadlines"), "sim has no real-time section");
        let node = |missed| NodeRunStats { iface: "vcan0".into(), missed_deadlines: missed, ..NodeRunStats::default() };
        r.hil = Some(HilSummary { plant: node(3), controller: Some(node(4)) });
        r.duty_timeouts = 2;
        let text = r.to_text();
        assert!(text.contains("plant on vcan0") && text.contains("3 missed deadlines"), "{text}");
        assert!(text.contains("controller on vcan0") && text.contains("4 missed deadlines"), "{text}");
        assert!(text.contains("duty timeouts"), "{text}");
        // The JSON keeps every scored key at the top level.
        let v: serde_json::Value = serde_json::from_str(&r.to_json()).unwrap();
        assert!(v["stopping_distance_ratio"].is_number() && v["hil"]["controller"]["missed_deadlines"] == 4);
    }
}
