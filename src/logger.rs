//! The bus logger and the log files behind every command that reads or
//! writes one.
//!
//! - Files: [`Reader::open`] reads any readable format, [`LogFile`] writes
//!   any format (chosen by [`Format::from_path`]) and rotates it by size or
//!   age (`NAME.log`, `NAME.1.log`, `NAME.2.log`, …). Every error names the
//!   file.
//! - [`capture`]: the listen-only capture loop of `abs-hil log` over a
//!   [`ListenSocket`], with a status callback once a period.
//! - [`Tap`]: the same loop on its own (not real-time) thread beside the
//!   SocketCAN nodes, for `--log`: a separate listen-only socket on the same
//!   interface, so the 1 kHz path is untouched (the kernel delivers every
//!   node's frames to every other socket on the interface).

use crate::linux_can::SocketCanError;
use crate::linux_can_rx::ListenSocket;
use crate::log::{asc, blf, candump, csv, mf4, Format, FrameKind, LogError, LogFrame, LogWriter};
use crate::rt::{self, CpuScope};
use crate::stats::CpuCost;
use std::fs::File;
use std::io::{self, BufReader, BufWriter, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant, SystemTime};

/// Receive buffer the logger asks for by default (the kernel doubles it).
pub const DEFAULT_RCVBUF_BYTES: usize = 64 << 20;

/// Why a log could not be read, written or captured.
#[derive(Debug, thiserror::Error)]
pub enum LoggerError {
    /// A file name whose extension is no log format.
    #[error("{path}: unknown log format (use .log, .asc, .blf, .mf4 or .csv)", path = path.display())]
    UnknownFormat {
        /// The file.
        path: PathBuf,
    },
    /// A CSV file given as input (CSV holds decoded signals, not frames).
    #[error("{path}: CSV is an output format only (decoded signals, not frames)", path = path.display())]
    CsvInput {
        /// The file.
        path: PathBuf,
    },
    /// The input file could not be opened.
    #[error("{path}: {source}", path = path.display())]
    Open {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: io::Error,
    },
    /// The input file is malformed (a bad line, a truncated or foreign
    /// binary file) or could not be read.
    #[error("{path}: {source}", path = path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// What is wrong, with the line or byte offset.
        source: LogError,
    },
    /// An output file could not be created.
    #[error("cannot create {path}: {source}", path = path.display())]
    Create {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: io::Error,
    },
    /// An output file could not be written.
    #[error("cannot write {path}: {source}", path = path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// The error.
        source: LogError,
    },
    /// The interface could not be opened.
    #[error(transparent)]
    Socket(#[from] SocketCanError),
    /// Receiving failed (other than a timeout).
    #[error("receiving on {iface}: {source}")]
    Recv {
        /// The interface.
        iface: String,
        /// The OS error.
        source: io::Error,
    },
    /// The logger thread could not be started.
    #[error("cannot start the logger thread: {0}")]
    Thread(io::Error),
    /// The logger thread panicked.
    #[error("the logger thread panicked")]
    Panicked,
}

impl LoggerError {
    /// 2 for what the user gave (a bad or missing input file, an unknown
    /// format, no such interface), 1 for a failure while running.
    pub fn exit_code(&self) -> u8 {
        match self {
            Self::UnknownFormat { .. } | Self::CsvInput { .. } | Self::Open { .. } | Self::Read { .. } => 2,
            Self::Socket(SocketCanError::Open { .. }) => 2,
            _ => 1,
        }
    }
}

fn format_of(path: &Path) -> Result<Format, LoggerError> {
    Format::from_path(path).ok_or_else(|| LoggerError::UnknownFormat { path: path.into() })
}

/// A reader of any readable log format.
#[derive(Debug)]
pub enum Reader {
    /// `candump -L`.
    Candump(candump::CandumpReader<BufReader<File>>),
    /// Vector ASC.
    Asc(asc::AscReader<BufReader<File>>),
    /// Vector BLF.
    Blf(Box<blf::BlfReader<BufReader<File>>>),
    /// MDF 4.
    Mf4(Box<mf4::Mf4Reader<BufReader<File>>>),
}

impl Reader {
    /// Opens `path` in the format of its extension; a BLF or MF4 file whose
    /// header is not one is an error here.
    pub fn open(path: &Path) -> Result<Self, LoggerError> {
        let format = format_of(path)?;
        if format == Format::Csv {
            return Err(LoggerError::CsvInput { path: path.into() });
        }
        let file = File::open(path).map_err(|source| LoggerError::Open { path: path.into(), source })?;
        let input = BufReader::with_capacity(64 * 1024, file);
        let bad = |source| LoggerError::Read { path: path.into(), source };
        Ok(match format {
            Format::Candump => Self::Candump(candump::CandumpReader::new(input)),
            Format::Asc => Self::Asc(asc::AscReader::new(input)),
            Format::Blf => Self::Blf(Box::new(blf::BlfReader::new(input).map_err(bad)?)),
            Format::Mf4 | Format::Csv => Self::Mf4(Box::new(mf4::Mf4Reader::new(input).map_err(bad)?)),
        })
    }

    /// The interface names of a candump log seen so far (channel `i` is the
    /// `i`-th); `None` for the formats that number channels.
    pub fn interfaces(&self) -> Option<&[String]> {
        match self {
            Self::Candump(r) => Some(r.interfaces()),
            _ => None,
        }
    }
}

impl Iterator for Reader {
    type Item = Result<LogFrame, LogError>;

    fn next(&mut self) -> Option<Self::Item> {
        match self {
            Self::Candump(r) => r.next(),
            Self::Asc(r) => r.next(),
            Self::Blf(r) => r.next(),
            Self::Mf4(r) => r.next(),
        }
    }
}

/// Every frame of `path`, read to the end; stops at the first error.
pub fn read_all(path: &Path) -> Result<Vec<LogFrame>, LoggerError> {
    let reader = Reader::open(path)?;
    reader.collect::<Result<Vec<_>, _>>().map_err(|source| LoggerError::Read { path: path.into(), source })
}

/// A file that counts the bytes it holds (the largest position written).
#[derive(Debug)]
struct Counted {
    file: File,
    pos: u64,
    size: Arc<AtomicU64>,
}

impl Write for Counted {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let n = self.file.write(buf)?;
        self.pos += n as u64;
        self.size.fetch_max(self.pos, Ordering::Relaxed);
        Ok(n)
    }
    fn flush(&mut self) -> io::Result<()> {
        self.file.flush()
    }
}

impl Seek for Counted {
    fn seek(&mut self, to: SeekFrom) -> io::Result<u64> {
        self.pos = self.file.seek(to)?;
        Ok(self.pos)
    }
}

/// Names of the channels of a written log: what a candump `.log` calls
/// channel `i` (the other formats number channels).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Channels(pub Vec<String>);

impl Channels {
    /// One channel with this name.
    pub fn one(name: &str) -> Self {
        Self(vec![name.into()])
    }

    /// `can0`, `can1`, … for `n` channels (at least one).
    pub fn numbered(n: usize) -> Self {
        Self((0..n.max(1)).map(|i| format!("can{i}")).collect())
    }
}

fn writer_for(
    path: &Path,
    channels: &Channels,
    size: Arc<AtomicU64>,
) -> Result<Box<dyn LogWriter + Send>, LoggerError> {
    let format = format_of(path)?;
    let file = File::create(path).map_err(|source| LoggerError::Create { path: path.into(), source })?;
    let out = Counted { file, pos: 0, size };
    let text = || BufWriter::with_capacity(64 * 1024, out);
    let w: Result<Box<dyn LogWriter + Send>, LogError> = match format {
        Format::Candump => candump::CandumpWriter::new(text(), channels.0.clone()).map(|w| Box::new(w) as _),
        Format::Asc => asc::AscWriter::new(text(), SystemTime::now()).map(|w| Box::new(w) as _),
        Format::Csv => csv::CsvWriter::new(text(), crate::can::scaling::MESSAGES).map(|w| Box::new(w) as _),
        Format::Blf => blf::BlfWriter::new(text()).map(|w| Box::new(w) as _),
        Format::Mf4 => mf4::Mf4Writer::new(text()).map(|w| Box::new(w) as _),
    };
    w.map_err(|source| LoggerError::Write { path: path.into(), source })
}

/// When a log file is closed and the next one started.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Rotation {
    /// Once the file holds this many bytes.
    pub max_bytes: Option<u64>,
    /// Once the file is this old.
    pub max_age: Option<Duration>,
}

/// The `index`-th file of a rotated log: `NAME.EXT`, then `NAME.1.EXT`, ….
pub fn rotated_path(base: &Path, index: u32) -> PathBuf {
    if index == 0 {
        return base.into();
    }
    let stem = base.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let name = match base.extension() {
        Some(ext) => format!("{stem}.{index}.{}", ext.to_string_lossy()),
        None => format!("{stem}.{index}"),
    };
    base.with_file_name(name)
}

/// A log being written, in the format of its name, rotated by [`Rotation`].
pub struct LogFile {
    base: PathBuf,
    channels: Channels,
    rotation: Rotation,
    writer: Box<dyn LogWriter + Send>,
    size: Arc<AtomicU64>,
    opened: Instant,
    files: Vec<PathBuf>,
}

impl std::fmt::Debug for LogFile {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LogFile").field("files", &self.files).field("rotation", &self.rotation).finish()
    }
}

impl LogFile {
    /// Creates `path` (its extension picks the format); a candump log names
    /// its channels by `channels`.
    pub fn create(path: &Path, channels: Channels, rotation: Rotation) -> Result<Self, LoggerError> {
        let size = Arc::new(AtomicU64::new(0));
        let writer = writer_for(path, &channels, size.clone())?;
        let (base, opened, files) = (path.into(), Instant::now(), vec![path.into()]);
        Ok(Self { base, channels, rotation, writer, size, opened, files })
    }

    /// The file being written.
    pub fn path(&self) -> &Path {
        self.files.last().map_or(self.base.as_path(), PathBuf::as_path)
    }

    /// Appends a frame; starts the next file first when this one is full.
    pub fn write(&mut self, frame: &LogFrame) -> Result<(), LoggerError> {
        if self.rotation.max_bytes.is_some_and(|max| self.size.load(Ordering::Relaxed) >= max) {
            self.rotate()?;
        }
        self.writer.write(frame).map_err(|source| LoggerError::Write { path: self.path().into(), source })
    }

    /// Starts the next file when this one is older than the rotation age.
    pub fn rotate_if_old(&mut self, now: Instant) -> Result<(), LoggerError> {
        if self.rotation.max_age.is_some_and(|age| now.duration_since(self.opened) >= age) {
            self.rotate()?;
        }
        Ok(())
    }

    fn finish_current(&mut self) -> Result<(), LoggerError> {
        self.writer.finish().map_err(|source| LoggerError::Write { path: self.path().into(), source })
    }

    fn rotate(&mut self) -> Result<(), LoggerError> {
        self.finish_current()?;
        let next = rotated_path(&self.base, self.files.len() as u32);
        self.size = Arc::new(AtomicU64::new(0));
        self.writer = writer_for(&next, &self.channels, self.size.clone())?;
        self.files.push(next);
        self.opened = Instant::now();
        Ok(())
    }

    /// Completes the file (trailer, header statistics, flush); returns every
    /// file written, in order.
    pub fn finish(mut self) -> Result<Vec<PathBuf>, LoggerError> {
        self.finish_current()?;
        Ok(std::mem::take(&mut self.files))
    }
}

/// Writes `frames` to `path` in the format of its name (one file).
pub fn write_all(path: &Path, channels: Channels, frames: &[LogFrame]) -> Result<Vec<PathBuf>, LoggerError> {
    let mut file = LogFile::create(path, channels, Rotation::default())?;
    for f in frames {
        file.write(f)?;
    }
    file.finish()
}

/// Counts of a capture.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct CaptureReport {
    /// Frames written (error frames included).
    pub frames: u64,
    /// Of which error frames.
    pub error_frames: u64,
    /// Frames the kernel dropped from the socket's full receive queue.
    pub dropped: u64,
    /// Records of an unexpected size, skipped.
    pub malformed: u64,
    /// The receive buffer granted, bytes.
    pub rcvbuf_bytes: usize,
    /// The files written, in order.
    pub files: Vec<PathBuf>,
    /// CPU cost of the capture (its thread, and the process).
    pub cpu: CpuCost,
}

/// The status of a running capture.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CaptureStatus {
    /// Frames so far.
    pub frames: u64,
    /// Frames per second over the last period.
    pub rate_per_s: f64,
    /// Drops so far.
    pub dropped: u64,
}

/// How long a capture goes on reading what is queued once it is stopped.
const DRAIN_LIMIT: Duration = Duration::from_secs(2);

/// Records every frame of `sock` into `file` until `stop` is set, then
/// reads what is still queued and finishes the file. Calls `status` every
/// `status_every` (if given).
pub fn capture(
    sock: &mut ListenSocket,
    mut file: LogFile,
    stop: &AtomicBool,
    status_every: Option<Duration>,
    mut status: impl FnMut(&CaptureStatus),
) -> Result<CaptureReport, LoggerError> {
    let (cpu0, started) = (rt::cpu_time(CpuScope::Thread), Instant::now());
    let mut report = CaptureReport { rcvbuf_bytes: sock.rcvbuf_bytes(), ..CaptureReport::default() };
    let mut next_status = Instant::now() + status_every.unwrap_or(Duration::MAX / 4);
    let (mut last_frames, mut last_at) = (0, Instant::now());
    let mut drain_until = None;
    loop {
        let stopping = drain_until.is_some();
        let got = sock.recv(!stopping).map_err(|source| LoggerError::Recv { iface: sock.iface().into(), source })?;
        if let Some(f) = &got {
            file.write(f)?;
            report.frames += 1;
            report.error_frames += u64::from(f.kind == FrameKind::Error);
        }
        // Look at the clock only every 64 frames or when the bus is idle.
        if got.is_none() || report.frames.is_multiple_of(64) {
            let now = Instant::now();
            file.rotate_if_old(now)?;
            if now >= next_status {
                let rate = (report.frames - last_frames) as f64 / now.duration_since(last_at).as_secs_f64();
                status(&CaptureStatus { frames: report.frames, rate_per_s: rate, dropped: sock.dropped() });
                (last_frames, last_at) = (report.frames, now);
                next_status = now + status_every.unwrap_or(Duration::MAX / 4);
            }
            match drain_until {
                None if stop.load(Ordering::Acquire) => drain_until = Some(now + DRAIN_LIMIT),
                Some(end) if got.is_none() || now >= end => break,
                _ => {}
            }
        }
    }
    report.dropped = sock.dropped();
    report.malformed = sock.malformed();
    report.files = file.finish()?;
    let thread = rt::cpu_time(CpuScope::Thread).since(cpu0);
    report.cpu = CpuCost::of(thread, rt::cpu_time(CpuScope::Process), started.elapsed());
    Ok(report)
}

type TapThread = JoinHandle<Result<CaptureReport, LoggerError>>;

/// A capture on its own thread beside the nodes (`--log`); see the
/// [module](self) docs. Dropping it stops and finishes it too.
#[derive(Debug, Default)]
pub struct Tap {
    running: Option<(Arc<AtomicBool>, TapThread)>,
}

impl Tap {
    /// No capture.
    pub fn none() -> Self {
        Self::default()
    }

    /// Opens a listen-only socket on `iface` and the file `path` now (so
    /// errors come before the run and no frame of the run is missed), then
    /// records on a new thread.
    pub fn start(iface: &str, path: &Path) -> Result<Self, LoggerError> {
        let mut sock = ListenSocket::open(iface, DEFAULT_RCVBUF_BYTES)?;
        let file = LogFile::create(path, Channels::one(iface), Rotation::default())?;
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let thread = std::thread::Builder::new()
            .name("abs-logger".into())
            .spawn(move || capture(&mut sock, file, &flag, None, |_| {}))
            .map_err(LoggerError::Thread)?;
        Ok(Self { running: Some((stop, thread)) })
    }

    /// Stops the capture once it has read what is queued, and finishes the
    /// file; its counts, or `None` without a capture.
    pub fn finish(mut self) -> Result<Option<CaptureReport>, LoggerError> {
        self.stop()
    }

    fn stop(&mut self) -> Result<Option<CaptureReport>, LoggerError> {
        let Some((stop, thread)) = self.running.take() else { return Ok(None) };
        stop.store(true, Ordering::Release);
        let report = thread.join().map_err(|_| LoggerError::Panicked)??;
        Ok(Some(report))
    }
}

impl Drop for Tap {
    fn drop(&mut self) {
        // An error here has no one to go to; finish() reports it.
        let _ = self.stop();
    }
}

/// The channel names for writing frames read from `reader` (a candump
/// log's own names, else `can0`…) with `max_channel` the highest seen.
pub fn channels_of(reader: &Reader, max_channel: u8) -> Channels {
    match reader.interfaces() {
        Some(names) if !names.is_empty() => Channels(names.to_vec()),
        _ => Channels::numbered(usize::from(max_channel) + 1),
    }
}

/// What `format` is called in messages.
pub fn describe(format: Format) -> &'static str {
    match format {
        Format::Candump => "candump -L",
        Format::Asc => "Vector ASC",
        Format::Csv => "CSV of decoded signals",
        Format::Blf => "Vector BLF",
        Format::Mf4 => "ASAM MDF 4",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rotated_names_number_before_the_extension() {
        let p = Path::new("/x/run.log");
        assert_eq!(rotated_path(p, 0), PathBuf::from("/x/run.log"));
        assert_eq!(rotated_path(p, 2), PathBuf::from("/x/run.2.log"));
        assert_eq!(rotated_path(Path::new("bare"), 1), PathBuf::from("bare.1"));
    }

    #[test]
    fn a_log_file_rotates_by_size_and_every_part_reads_back() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("r.log");
        let rotation = Rotation { max_bytes: Some(70 * 1024), max_age: None };
        let mut file = LogFile::create(&path, Channels::one("vcan0"), rotation).unwrap();
        let frames: Vec<LogFrame> = (0..5000u64)
            .map(|i| LogFrame::data_frame(Duration::from_micros(i), 0x100, false, &i.to_le_bytes()).unwrap())
            .collect();
        for f in &frames {
            file.write(f).unwrap();
        }
        let files = file.finish().unwrap();
        assert!(files.len() >= 2, "{files:?}");
        assert_eq!(files[1], dir.path().join("r.1.log"));
        let back: Vec<LogFrame> = files.iter().flat_map(|f| read_all(f).unwrap()).collect();
        assert_eq!(back, frames);
    }

    #[test]
    fn a_log_file_rotates_by_age_and_each_part_is_complete() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.blf");
        let rotation = Rotation { max_bytes: None, max_age: Some(Duration::ZERO) };
        let mut file = LogFile::create(&path, Channels::one("vcan0"), rotation).unwrap();
        let f = |i: u64| LogFrame::data_frame(Duration::from_millis(i), 0x101, false, &[i as u8]).unwrap();
        file.write(&f(1)).unwrap();
        file.rotate_if_old(Instant::now()).unwrap();
        file.write(&f(2)).unwrap();
        let files = file.finish().unwrap();
        assert_eq!(files, [path.clone(), dir.path().join("t.1.blf")]);
        assert_eq!([read_all(&files[0]).unwrap(), read_all(&files[1]).unwrap()], [vec![f(1)], vec![f(2)]]);
    }

    #[test]
    fn unknown_and_csv_inputs_are_errors_naming_the_file() {
        let e = Reader::open(Path::new("x.txt")).unwrap_err();
        assert!(e.to_string().starts_with("x.txt: unknown log format"), "{e}");
        assert_eq!(e.exit_code(), 2);
        let e = Reader::open(Path::new("x.csv")).unwrap_err();
        assert!(e.to_string().contains("output format only"), "{e}");
        let e = Reader::open(Path::new("/nonexistent/x.blf")).unwrap_err();
        assert!(e.to_string().starts_with("/nonexistent/x.blf: "), "{e}");
        assert_eq!(e.exit_code(), 2);
    }
}
