//! The command line's shared argument groups, flattened into every command
//! that takes them, so that a flag means the same everywhere and is
//! declared once, and the one error type of the command line.

use crate::config::{Config, ConfigError};
use crate::control::ControllerKind;
use crate::hil::RunError;
use crate::league::LeagueError;
use crate::log::LogFrame;
use crate::logcmd::LogCmdError;
use crate::logger::{self, Channels, Tap};
use crate::output::Format;
use crate::output::OutputError;
use crate::plot::PlotError;
use crate::rt::RtOptions;
use crate::scenario::{Scenario, ScenarioError};
use clap::Args;
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

/// Longest `--wait-s` and `--seconds`, in seconds (an hour).
pub const MAX_FLAG_S: f64 = 3600.0;

/// Longest `--bus-latency-ms` of the in-process bus, in milliseconds.
pub const MAX_BUS_LATENCY_MS: u64 = 1000;

/// A number of seconds on the command line: finite and within `lo..=hi`
/// (`lo` itself excluded when `lo_open`).
fn seconds_within(s: &str, lo: f64, lo_open: bool, hi: f64) -> Result<f64, String> {
    let v: f64 = s.trim().parse().map_err(|_| format!("'{s}' is not a number of seconds"))?;
    let above_lo = if lo_open { v > lo } else { v >= lo };
    if v.is_finite() && above_lo && v <= hi {
        Ok(v)
    } else {
        let open = if lo_open { '(' } else { '[' };
        Err(format!("{s} s is out of range: must be a finite number within {open}{lo}, {hi}] s"))
    }
}

/// `--wait-s`: 0 (do not wait) up to [`MAX_FLAG_S`].
pub fn parse_wait(s: &str) -> Result<Duration, String> {
    // In range and finite, so the conversion cannot fail.
    seconds_within(s, 0.0, false, MAX_FLAG_S).map(Duration::from_secs_f64)
}

/// `--seconds` of `rt-bench`: above 0, up to [`MAX_FLAG_S`].
pub fn parse_run_seconds(s: &str) -> Result<f64, String> {
    seconds_within(s, 0.0, true, MAX_FLAG_S)
}

/// The stop to run.
#[derive(Debug, Clone, Args)]
pub struct ScenarioArgs {
    /// Built-in scenario name (see `abs-hil scenarios`) or a TOML file.
    #[arg(long, default_value = "wet-jennite")]
    pub scenario: String,
    /// Seed of the sensor noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

impl ScenarioArgs {
    /// Loads the scenario.
    pub fn load(&self) -> Result<Scenario, ScenarioError> {
        Scenario::load(&self.scenario)
    }
}

/// The configuration.
#[derive(Debug, Clone, Args)]
pub struct ConfigArgs {
    /// Vehicle, ECB and controller parameters (TOML; see `abs-hil config`).
    /// May be given several times: the files' tables are merged in order
    /// (a later file's value wins), e.g. a rig file and the `fit-ecb`
    /// fragment.
    #[arg(long, value_name = "FILE")]
    pub config: Vec<PathBuf>,
    /// A rig profile (TOML naming the rig's DBC and mapping its signals;
    /// docs/can.md, "Rig profiles"): both nodes speak the rig's message set
    /// instead of ours.
    #[arg(long, value_name = "FILE")]
    pub rig: Option<PathBuf>,
}

impl ConfigArgs {
    /// The files' configuration, or the defaults, with the rig profile.
    /// Each file is checked on its own first (so an error names its file
    /// and line), then their tables are merged in order and parsed once.
    /// The profile is compiled with the configured wheel radius (km/h and
    /// m/s wheel speeds convert through it).
    pub fn load(&self) -> Result<Config, Error> {
        let mut cfg = crate::calib::load_merged(&self.config)?;
        if let Some(path) = &self.rig {
            let rig = crate::rig::profile::load(path, cfg.vehicle.wheel_radius_m).map_err(Error::RigProfile)?;
            cfg.rig = crate::config::RigRef::leak(rig);
        }
        Ok(cfg)
    }
}

/// The ABS law.
#[derive(Debug, Clone, Copy, Args)]
pub struct ControllerArgs {
    /// ABS law.
    #[arg(long, value_enum, default_value_t = ControllerKind::Smc)]
    pub controller: ControllerKind,
}

impl ControllerArgs {
    /// The configuration with this law selected.
    pub fn apply(&self, mut cfg: Config) -> Config {
        cfg.controller.abs.kind = self.controller;
        cfg
    }
}

/// How the result is printed.
#[derive(Debug, Clone, Copy, Args)]
pub struct OutputArgs {
    /// Output format.
    #[arg(long, value_enum, default_value_t = Format::Text)]
    pub format: Format,
    /// Short for `--format json`: exactly one JSON object on stdout.
    #[arg(long, conflicts_with = "format")]
    pub json: bool,
}

impl OutputArgs {
    /// The format asked for.
    pub fn format(&self) -> Format {
        if self.json {
            Format::Json
        } else {
            self.format
        }
    }
}

/// Recording a run's bus traffic.
#[derive(Debug, Clone, Args)]
pub struct LogArgs {
    /// Record every frame of the run to FILE; the format follows the
    /// extension (.log candump -L, .asc, .blf, .mf4, .csv decoded signals).
    /// `sim` stamps frames with the simulated bus time; the SocketCAN
    /// commands record from a separate listen-only socket with the kernel's
    /// receive timestamps (docs/logging.md).
    #[arg(long, value_name = "FILE")]
    pub log: Option<PathBuf>,
}

/// The channel name of a simulation's frames in a candump log.
pub const SIM_CHANNEL: &str = "sim0";

impl LogArgs {
    /// The listen-only capture on `iface` beside the nodes; nothing without
    /// `--log`. The socket and file are open when this returns.
    pub fn tap(&self, iface: &str) -> Result<Tap, LogCmdError> {
        Ok(match &self.log {
            Some(path) => Tap::start(iface, path)?,
            None => Tap::none(),
        })
    }

    /// Stops the capture and completes its file; logs its counts.
    pub fn finish(&self, tap: Tap) -> Result<(), LogCmdError> {
        if let (Some(r), Some(path)) = (tap.finish()?, &self.log) {
            tracing::info!(frames = r.frames, dropped = r.dropped, "bus log written to {}", path.display());
        }
        Ok(())
    }

    /// Writes a simulation's frames (nothing without `--log`).
    pub fn write(&self, frames: &[LogFrame]) -> Result<(), LogCmdError> {
        if let Some(path) = &self.log {
            logger::write_all(path, Channels::one(SIM_CHANNEL), frames)?;
        }
        Ok(())
    }

    /// Whether frames are to be recorded.
    pub fn wanted(&self) -> bool {
        self.log.is_some()
    }
}

/// The controller's tick phase.
#[derive(Debug, Clone, Copy, Args)]
pub struct PhaseArgs {
    /// Keep the tick's starting phase instead of locking it to just after
    /// the sensor frames' arrival (the sensor-to-duty latency then
    /// includes a wait of up to one period).
    #[arg(long)]
    pub free_running: bool,
}

impl PhaseArgs {
    /// The phase asked for.
    pub fn phase(&self) -> crate::hil::TickPhase {
        if self.free_running {
            crate::hil::TickPhase::FreeRunning
        } else {
            crate::hil::TickPhase::SensorLocked
        }
    }
}

/// What `rt-bench` runs.
#[derive(Debug, Clone, Copy, Args)]
pub struct RtBenchArgs {
    /// How long to run, in seconds (above 0, at most 3600).
    #[arg(long, default_value_t = 10.0, value_parser = parse_run_seconds)]
    pub seconds: f64,
    /// What each tick does: `full` (both nodes and their frames), `empty`
    /// (only the loop machinery, to compare with cyclictest) or `spin` (a
    /// busy wait as long as a full tick, touching no memory).
    #[arg(long, value_enum, default_value_t = crate::hil::rt_bench::TickWork::Full)]
    pub work: crate::hil::rt_bench::TickWork,
}

/// Real-time loop settings of the SocketCAN nodes.
#[derive(Debug, Clone, Copy, Args)]
pub struct RtArgs {
    /// Tick rate of the real-time loop.
    #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(u32).range(1..=10_000))]
    pub rate_hz: u32,
    /// Run the loop SCHED_FIFO at this priority (1..99; needs privileges,
    /// else a warning and SCHED_OTHER).
    #[arg(long, value_parser = clap::value_parser!(i32).range(1..=99))]
    pub rt_priority: Option<i32>,
    /// Pin the loop thread to this CPU (bench: the plant takes the next one).
    #[arg(long)]
    pub cpu: Option<usize>,
    /// Lock all memory (mlockall) and pre-fault the loop's stack before
    /// looping.
    #[arg(long)]
    pub mlock: bool,
    /// Hold the CPUs' wake-up latency at most this many microseconds while
    /// looping (a PM QoS request on /dev/cpu_dma_latency, 0..=100000; needs
    /// root). cyclictest asks for 0 by default; without it an idle CPU may
    /// sit in a deep state and wake the loop late (docs/PERFORMANCE.md).
    #[arg(long, value_parser = clap::value_parser!(u32).range(0..=100_000))]
    pub cpu_dma_latency_us: Option<u32>,
}

impl RtArgs {
    /// How a node runs on `iface` with these loop options.
    pub fn node(&self, iface: &str) -> crate::hil::NodeOptions {
        crate::hil::NodeOptions { iface: iface.into(), rt: self.options() }
    }

    /// The loop options.
    pub fn options(&self) -> RtOptions {
        RtOptions {
            rate_hz: self.rate_hz,
            rt_priority: self.rt_priority,
            cpu: self.cpu,
            lock_memory: self.mlock,
            cpu_dma_latency_us: self.cpu_dma_latency_us,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn second_flags_are_finite_and_in_range() {
        assert_eq!(parse_wait("0"), Ok(Duration::ZERO));
        assert_eq!(parse_wait("2.5"), Ok(Duration::from_millis(2500)));
        for bad in ["inf", "1e30", "nan", "-1", "3600.5", "ten", ""] {
            assert!(parse_wait(bad).is_err(), "{bad}");
        }
        assert!(parse_run_seconds("0").is_err());
        assert_eq!(parse_run_seconds("3600"), Ok(3600.0));
    }
}

/// Everything that ends the program, each layer's error as it is; its exit
/// code is the layer's own (2 bad input, 1 run-time failure).
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A configuration file.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// A scenario.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// A real-time run.
    #[error(transparent)]
    Run(#[from] RunError),
    /// Writing figures.
    #[error(transparent)]
    Plot(#[from] PlotError),
    /// Writing the result.
    #[error(transparent)]
    Output(#[from] OutputError),
    /// A league command (`compare`, `sweep`, `results`).
    #[error(transparent)]
    League(#[from] LeagueError),
    /// A bus-log command or `--log`.
    #[error(transparent)]
    Log(#[from] LogCmdError),
    /// A calibration command (`fit-ecb`).
    #[error(transparent)]
    Calib(#[from] crate::calib::CalibError),
    /// A rig-profile command.
    #[error(transparent)]
    Rig(#[from] crate::rig::cmd::RigCmdError),
    /// A rig profile given with `--rig`.
    #[error(transparent)]
    RigProfile(crate::can::rig::RigError),
    /// A scenario suite: a bad suite, or failed cases.
    #[error(transparent)]
    Suite(#[from] crate::suite::SuiteError),
    /// Starting the tokio runtime.
    #[error("tokio runtime: {0}")]
    Runtime(std::io::Error),
}

impl Error {
    /// The exit code: each layer's own (2 bad input, 1 run-time failure).
    pub fn exit_code(&self) -> u8 {
        match self {
            Self::Config(e) => e.exit_code(),
            Self::Scenario(e) => e.exit_code(),
            Self::Run(e) => e.exit_code(),
            Self::Plot(e) => e.exit_code(),
            Self::Output(e) => e.exit_code(),
            Self::League(e) => e.exit_code(),
            Self::Log(e) => e.exit_code(),
            Self::Calib(e) => e.exit_code(),
            Self::Rig(e) => e.exit_code(),
            Self::RigProfile(e) => e.exit_code(),
            Self::Suite(e) => e.exit_code(),
            Self::Runtime(_) => 1,
        }
    }
}

impl Error {
    /// Ends the program on this error: one line on stderr and the exit
    /// code. A closed or full stderr does not turn the error into a panic
    /// (as `eprintln!` would).
    pub fn report(&self) -> ExitCode {
        let _ = writeln!(std::io::stderr(), "abs-hil: error: {self}");
        ExitCode::from(self.exit_code())
    }
}

/// Ends the program on a command-line parse result that is not a command:
/// a usage error on stderr (exit 2), or `--help` / `--version` on stdout,
/// where a closed or full stdout is an output error (exit 1) like any
/// other command's.
pub fn report_usage(e: &clap::Error) -> ExitCode {
    let printed = e.print().and_then(|()| std::io::stdout().flush());
    match printed {
        Err(io) if !e.use_stderr() => Error::Output(io.into()).report(),
        _ => ExitCode::from(u8::try_from(e.exit_code()).unwrap_or(2)),
    }
}
