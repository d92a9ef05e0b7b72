//! The bus-log commands: `log` (listen-only capture), `replay`, `decode`
//! and `convert`, as one clap [`LogCommand`] that `main` flattens into its
//! commands. See docs/logging.md.

mod decode;
mod replay;

use crate::linux_can::SocketCanError;
use crate::linux_can_rx::ListenSocket;
use crate::log::Format;
use crate::logger::{self, capture, CaptureReport, Channels, LogFile, LoggerError, Reader, Rotation};
use crate::output::{self, OutputError};
use clap::Subcommand;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Duration;

pub use decode::{decode_frame, DecodeFilter};
pub use replay::{offset_ns, to_socket_frame, ReplayOptions, ReplayReport};

/// The bus-log commands.
#[derive(Debug, Subcommand)]
pub enum LogCommand {
    /// Record a CAN interface to a file, listen-only: it never transmits.
    /// Kernel receive timestamps, error frames included; a status line on
    /// stderr every second; SIGINT or SIGTERM ends it with a complete file.
    Log {
        /// CAN interface, e.g. vcan0 or can0.
        #[arg(long)]
        iface: String,
        /// Output file; the format follows the extension: .log (candump -L),
        /// .asc, .blf, .mf4, .csv (decoded signals).
        #[arg(long, value_name = "FILE")]
        out: PathBuf,
        /// Start a new file (NAME.1.EXT, NAME.2.EXT, …) once one holds this
        /// many MiB.
        #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..))]
        rotate_mb: Option<u64>,
        /// Start a new file once one is this many seconds old.
        #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..))]
        rotate_s: Option<u64>,
        /// Receive buffer to ask the kernel for, MiB (it doubles it; without
        /// CAP_NET_ADMIN net.core.rmem_max caps it).
        #[arg(long, default_value_t = 64, value_parser = clap::value_parser!(u64).range(1..=1024))]
        rcvbuf_mb: u64,
        /// Print the final counts as one JSON object on stdout.
        #[arg(long)]
        json: bool,
    },
    /// Send a log's frames onto an interface on the log's own timestamps
    /// (absolute deadlines, clock_nanosleep TIMER_ABSTIME).
    Replay {
        /// Log file (.log, .asc, .blf, .mf4).
        file: PathBuf,
        /// CAN interface to send on.
        #[arg(long)]
        iface: String,
        /// Time scale: 2 plays twice as fast, 0.5 half as fast.
        #[arg(long, default_value_t = 1.0, value_parser = parse_speed)]
        speed: f64,
        /// Play the log again and again until SIGINT or SIGTERM.
        #[arg(long = "loop")]
        repeat: bool,
        /// Only these identifiers (hex, comma-separated, e.g. 100,101,1ABCDEF0).
        #[arg(long, value_name = "IDS", value_delimiter = ',', value_parser = parse_id)]
        filter: Vec<u32>,
    },
    /// Print a log's signals decoded with the DBC: time, message, signal,
    /// value, unit; frames of unknown identifiers are shown raw.
    Decode {
        /// Log file (.log, .asc, .blf, .mf4).
        file: PathBuf,
        /// Only this message (DBC name, e.g. WheelSpeeds).
        #[arg(long)]
        message: Option<String>,
        /// Only this signal (DBC name, e.g. SpeedFl).
        #[arg(long)]
        signal: Option<String>,
    },
    /// Convert a log between formats (by extension; .csv only as output).
    Convert {
        /// Input log (.log, .asc, .blf, .mf4).
        input: PathBuf,
        /// Output log (.log, .asc, .blf, .mf4, .csv).
        output: PathBuf,
    },
}

fn parse_speed(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(x) if x.is_finite() && x > 0.0 => Ok(x),
        _ => Err(format!("{s:?} is not a positive, finite time scale")),
    }
}

fn parse_id(s: &str) -> Result<u32, String> {
    let t = s.trim().trim_start_matches("0x").trim_start_matches("0X");
    match u32::from_str_radix(t, 16) {
        Ok(id) if id <= 0x1FFF_FFFF => Ok(id),
        _ => Err(format!("{s:?} is not a hexadecimal CAN identifier")),
    }
}

/// Why a bus-log command failed.
#[derive(Debug, thiserror::Error)]
pub enum LogCmdError {
    /// Reading or writing a log, or capturing.
    #[error(transparent)]
    Logger(#[from] LoggerError),
    /// The replay interface could not be opened or configured.
    #[error(transparent)]
    Socket(#[from] SocketCanError),
    /// `--message` names no message of the DBC.
    #[error("no message {name:?} in the DBC; messages: {known}")]
    UnknownMessage {
        /// The name given.
        name: String,
        /// The DBC's message names.
        known: String,
    },
    /// `--signal` names no signal (of the message, if one was given).
    #[error("no signal {name:?} in {scope}; signals: {known}")]
    UnknownSignal {
        /// The name given.
        name: String,
        /// The message searched, or "the DBC".
        scope: String,
        /// The signal names there.
        known: String,
    },
    /// `convert` given the same file as input and output.
    #[error("{path}: input and output are the same file", path = path.display())]
    SameFile {
        /// The file.
        path: PathBuf,
    },
    /// Sending on the interface failed.
    #[error("sending on {iface}: {source}")]
    Send {
        /// The interface.
        iface: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// Writing to standard output.
    #[error(transparent)]
    Output(#[from] OutputError),
    /// The tokio runtime that serves the signals.
    #[error("tokio runtime: {0}")]
    Runtime(std::io::Error),
    /// The worker thread panicked.
    #[error("the {0} thread panicked")]
    Panicked(&'static str),
}

impl LogCmdError {
    /// 2 for what the user gave (a bad file, name or interface), 1 for a
    /// failure while running.
    pub fn exit_code(&self) -> u8 {
        match self {
            Self::Logger(e) => e.exit_code(),
            Self::Socket(SocketCanError::Open { .. }) => 2,
            Self::UnknownMessage { .. } | Self::UnknownSignal { .. } | Self::SameFile { .. } => 2,
            Self::Output(e) => e.exit_code(),
            Self::Socket(_) | Self::Send { .. } | Self::Runtime(_) | Self::Panicked(_) => 1,
        }
    }
}

/// A line on stderr; a closed stderr is not worth failing for.
fn note(msg: &str) {
    let _ = writeln!(std::io::stderr().lock(), "abs-hil {msg}");
}

/// Runs `f` on a blocking thread with a flag that SIGINT or SIGTERM sets.
fn until_signal<T: Send + 'static>(
    what: &'static str,
    f: impl FnOnce(Arc<AtomicBool>) -> T + Send + 'static,
) -> Result<T, LogCmdError> {
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().map_err(LogCmdError::Runtime)?;
    rt.block_on(async {
        let stop = crate::hil::stop_on_signals();
        tokio::task::spawn_blocking(move || f(stop)).await.map_err(|_| LogCmdError::Panicked(what))
    })
}

impl crate::output::Render for CaptureReport {
    fn text(&self) -> String {
        let files: Vec<String> = self.files.iter().map(|f| f.display().to_string()).collect();
        format!(
            "frames          {}\nerror frames    {}\ndropped         {}\nreceive buffer  {} KiB\nfiles           {}\ncpu             {}\n",
            self.frames,
            self.error_frames,
            self.dropped,
            self.rcvbuf_bytes / 1024,
            files.join(" "),
            self.cpu.to_text()
        )
    }
}

struct CaptureArgs {
    iface: String,
    out: PathBuf,
    rotation: Rotation,
    rcvbuf_bytes: usize,
    json: bool,
}

fn run_log(a: CaptureArgs) -> Result<(), LogCmdError> {
    let mut sock = ListenSocket::open(&a.iface, a.rcvbuf_bytes)?;
    let file = LogFile::create(&a.out, Channels::one(&a.iface), a.rotation)?;
    let format = Format::from_path(&a.out).map_or("", logger::describe);
    note(&format!(
        "log: listening on {} (listen-only: this socket never transmits), receive buffer {} KiB, writing {} ({format})",
        a.iface,
        sock.rcvbuf_bytes() / 1024,
        a.out.display()
    ));
    let report = until_signal("logger", move |stop| {
        capture(&mut sock, file, &stop, Some(Duration::from_secs(1)), |s| {
            note(&format!("log: {} frames, {:.0} frames/s, {} dropped", s.frames, s.rate_per_s, s.dropped));
        })
    })??;
    note(&format!(
        "log: stopped: {} frames ({} error frames), {} dropped by the kernel, in {} file(s)",
        report.frames,
        report.error_frames,
        report.dropped,
        report.files.len()
    ));
    let format = if a.json { output::Format::Json } else { output::Format::Text };
    Ok(output::print(&format.render(&report))?)
}

/// Reads `input` once to check it and find its channels, then writes it
/// to `output`; the frame count.
pub fn convert(input: &Path, output: &Path) -> Result<u64, LogCmdError> {
    if let (Ok(a), Ok(b)) = (std::fs::canonicalize(input), std::fs::canonicalize(output)) {
        if a == b {
            return Err(LogCmdError::SameFile { path: input.into() });
        }
    }
    let bad = |source| LoggerError::Read { path: input.into(), source };
    let mut reader = Reader::open(input)?;
    let (mut frames, mut max_channel) = (0u64, 0u8);
    for f in reader.by_ref() {
        max_channel = max_channel.max(f.map_err(bad)?.channel);
        frames += 1;
    }
    let mut out = LogFile::create(output, logger::channels_of(&reader, max_channel), Rotation::default())?;
    for f in Reader::open(input)? {
        out.write(&f.map_err(bad)?)?;
    }
    out.finish()?;
    Ok(frames)
}

impl LogCommand {
    /// Runs the command.
    pub fn run(self) -> Result<(), LogCmdError> {
        match self {
            Self::Log { iface, out, rotate_mb, rotate_s, rcvbuf_mb, json } => {
                let rotation =
                    Rotation { max_bytes: rotate_mb.map(|mb| mb << 20), max_age: rotate_s.map(Duration::from_secs) };
                let rcvbuf_bytes = usize::try_from(rcvbuf_mb << 20).unwrap_or(usize::MAX);
                run_log(CaptureArgs { iface, out, rotation, rcvbuf_bytes, json })
            }
            Self::Replay { file, iface, speed, repeat, filter } => {
                let opts = ReplayOptions { speed, repeat, filter };
                let r = until_signal("replay", move |stop| replay::replay(&file, &iface, &opts, &stop))??;
                note(&format!("replay: {r}"));
                Ok(())
            }
            Self::Decode { file, message, signal } => {
                let filter = DecodeFilter::new(message.as_deref(), signal.as_deref())?;
                decode::print(&file, &filter)
            }
            Self::Convert { input, output } => {
                let n = convert(&input, &output)?;
                note(&format!("convert: {n} frames, {} -> {}", input.display(), output.display()));
                Ok(())
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arguments_are_checked() {
        assert_eq!(parse_id("1ABCDEF0"), Ok(0x1ABC_DEF0));
        assert_eq!(parse_id("0x100"), Ok(0x100));
        assert!(parse_id("20000000").is_err() && parse_id("xyz").is_err());
        assert_eq!(parse_speed("2.5"), Ok(2.5));
        for bad in ["0", "-1", "inf", "NaN", "fast"] {
            assert!(parse_speed(bad).is_err(), "{bad}");
        }
    }
}
