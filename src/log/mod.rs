//! Bus logs: one record type ([`LogFrame`]) and pure readers and writers of
//! the formats calibration tools use. Nothing here opens a socket: writers
//! take any `std::io::Write` (or `Write + Seek`), readers any
//! `std::io::Read`, so that the logger, `sim --log`, `replay`, `convert` and
//! the tests share one implementation.
//!
//! Text formats (readers over any `std::io::BufRead`, lines capped at
//! [`MAX_LINE_BYTES`]):
//! - [`candump`]: `candump -L` (`.log`), byte for byte as can-utils.
//! - [`asc`]: Vector ASC (`.asc`), as python-can and CANalyzer.
//! - [`csv`]: decoded physical signals of the DBC (`.csv`, write only).
//!
//! Every writer implements [`LogWriter`] and every reader is an
//! `Iterator<Item = Result<LogFrame, LogError>>`; [`io`] says how errors
//! and the end of a reader behave. [`Format::from_path`] picks the format
//! from a file name.

use std::path::Path;
use std::time::Duration;

pub mod asc;
pub mod blf;
pub mod candump;
pub mod csv;
pub mod io;
pub mod mf4;

pub use io::{LogError, LogWriter, MAX_LINE_BYTES};

/// A bus-log file format, as chosen from a file name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Format {
    /// `candump -L` text (`.log`), [`candump`].
    Candump,
    /// Vector ASCII (`.asc`), [`asc`].
    Asc,
    /// Decoded physical signals (`.csv`, write only), [`csv`].
    Csv,
    /// Vector binary logging format (`.blf`).
    Blf,
    /// ASAM MDF 4 (`.mf4`, `.mdf`).
    Mf4,
}

impl Format {
    /// The format of a file by its extension (any case); `None` for an
    /// unknown or missing one.
    pub fn from_path(path: &Path) -> Option<Self> {
        let ext = path.extension()?.to_str()?.to_ascii_lowercase();
        Some(match ext.as_str() {
            "log" => Self::Candump,
            "asc" => Self::Asc,
            "csv" => Self::Csv,
            "blf" => Self::Blf,
            "mf4" | "mdf" => Self::Mf4,
            _ => return None,
        })
    }

    /// The usual extension, without the dot.
    pub fn extension(self) -> &'static str {
        match self {
            Self::Candump => "log",
            Self::Asc => "asc",
            Self::Csv => "csv",
            Self::Blf => "blf",
            Self::Mf4 => "mf4",
        }
    }
}

/// What kind of frame a record is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum FrameKind {
    /// A data frame (classic or FD).
    #[default]
    Data,
    /// A remote-transmission request (classic only); `len` is the requested DLC.
    Remote,
    /// An error frame: `id` holds the error class bits of `linux/can/error.h`
    /// (`can_id & CAN_ERR_MASK`) and `data` the 8 error detail bytes.
    Error,
}

/// Largest payload of a frame (CAN FD).
pub const MAX_DATA: usize = crate::can::frame::MAX_DATA;

/// One logged frame.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct LogFrame {
    /// Receive time: since the Unix epoch for a bus capture (the kernel's
    /// receive timestamp), since the start of the run for a simulation.
    pub timestamp: Duration,
    /// Channel index (0 = the first interface seen); writers name it as
    /// they were configured (candump: the interface name; ASC/BLF: channel
    /// number index + 1).
    pub channel: u8,
    /// Raw identifier: 11 bits, or 29 when `extended`; for error frames the
    /// error class bits.
    pub id: u32,
    /// 29-bit identifier.
    pub extended: bool,
    /// Data, remote or error frame.
    pub kind: FrameKind,
    /// A CAN FD frame (payload up to 64 bytes).
    pub fd: bool,
    /// CAN FD bit-rate switch.
    pub brs: bool,
    /// CAN FD error-state indicator.
    pub esi: bool,
    len: u8,
    data: [u8; MAX_DATA],
}

impl Default for LogFrame {
    fn default() -> Self {
        Self {
            timestamp: Duration::ZERO,
            channel: 0,
            id: 0,
            extended: false,
            kind: FrameKind::Data,
            fd: false,
            brs: false,
            esi: false,
            len: 0,
            data: [0; MAX_DATA],
        }
    }
}

impl std::fmt::Debug for LogFrame {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "({:.6}) ch{} {:X}", self.timestamp.as_secs_f64(), self.channel, self.id)?;
        match self.kind {
            FrameKind::Data => {
                f.write_str(if self.fd { "##" } else { "#" })?;
                for b in self.data() {
                    write!(f, "{b:02X}")?;
                }
                Ok(())
            }
            FrameKind::Remote => write!(f, "#R{}", self.len),
            FrameKind::Error => write!(f, " error {:?}", self.data()),
        }
    }
}

/// Why a frame could not be built.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    /// Payload longer than the frame type allows.
    #[error("{len} data bytes: at most {max} for this frame type")]
    TooLong {
        /// Bytes given.
        len: usize,
        /// The limit (8 classic, 64 FD).
        max: usize,
    },
    /// An FD length that is not one of 0..8, 12, 16, 20, 24, 32, 48, 64.
    #[error("{len} data bytes is not a CAN FD length")]
    NotFdLength {
        /// Bytes given.
        len: usize,
    },
    /// Identifier wider than 11 (standard) or 29 (extended) bits.
    #[error("identifier 0x{id:X} does not fit {bits} bits")]
    IdTooWide {
        /// The identifier.
        id: u32,
        /// 11 or 29.
        bits: u32,
    },
}

pub use crate::can::frame::FD_LENGTHS;

impl LogFrame {
    fn check_id(id: u32, extended: bool) -> Result<(), FrameError> {
        let bits = if extended { 29 } else { 11 };
        if id >> bits != 0 {
            return Err(FrameError::IdTooWide { id, bits });
        }
        Ok(())
    }

    /// A classic data frame (at most 8 bytes).
    pub fn data_frame(timestamp: Duration, id: u32, extended: bool, data: &[u8]) -> Result<Self, FrameError> {
        Self::check_id(id, extended)?;
        if data.len() > 8 {
            return Err(FrameError::TooLong { len: data.len(), max: 8 });
        }
        let mut f = Self { timestamp, id, extended, len: data.len() as u8, ..Self::default() };
        f.data[..data.len()].copy_from_slice(data);
        Ok(f)
    }

    /// A CAN FD data frame (a valid FD length, at most 64 bytes).
    pub fn fd_frame(
        timestamp: Duration,
        id: u32,
        extended: bool,
        data: &[u8],
        brs: bool,
        esi: bool,
    ) -> Result<Self, FrameError> {
        Self::check_id(id, extended)?;
        if data.len() > MAX_DATA {
            return Err(FrameError::TooLong { len: data.len(), max: MAX_DATA });
        }
        if !FD_LENGTHS.contains(&data.len()) {
            return Err(FrameError::NotFdLength { len: data.len() });
        }
        let mut f = Self { timestamp, id, extended, fd: true, brs, esi, len: data.len() as u8, ..Self::default() };
        f.data[..data.len()].copy_from_slice(data);
        Ok(f)
    }

    /// A remote frame requesting `dlc` bytes (0..=8).
    pub fn remote_frame(timestamp: Duration, id: u32, extended: bool, dlc: u8) -> Result<Self, FrameError> {
        Self::check_id(id, extended)?;
        if dlc > 8 {
            return Err(FrameError::TooLong { len: usize::from(dlc), max: 8 });
        }
        Ok(Self { timestamp, id, extended, kind: FrameKind::Remote, len: dlc, ..Self::default() })
    }

    /// An error frame: class bits and the 8 detail bytes.
    pub fn error_frame(timestamp: Duration, class_bits: u32, detail: [u8; 8]) -> Self {
        let mut f = Self { timestamp, id: class_bits & 0x1FFF_FFFF, kind: FrameKind::Error, len: 8, ..Self::default() };
        f.data[..8].copy_from_slice(&detail);
        f
    }

    /// From a frame of the bench, classic or CAN FD.
    pub fn from_can(timestamp: Duration, frame: &crate::can::CanFrame) -> Self {
        use embedded_can::Frame as _;
        let data = frame.data();
        let mut f = Self {
            timestamp,
            id: frame.raw_id(),
            extended: frame.is_extended(),
            fd: frame.is_fd(),
            brs: frame.is_brs(),
            len: data.len() as u8,
            ..Self::default()
        };
        f.data[..data.len()].copy_from_slice(data);
        f
    }

    /// The same record on another channel.
    pub fn with_channel(mut self, channel: u8) -> Self {
        self.channel = channel;
        self
    }

    /// The payload (empty for remote frames).
    pub fn data(&self) -> &[u8] {
        match self.kind {
            FrameKind::Remote => &[],
            _ => &self.data[..usize::from(self.len)],
        }
    }

    /// Data length in bytes; for a remote frame the requested DLC.
    pub fn len(&self) -> usize {
        usize::from(self.len)
    }

    /// Whether the payload is empty.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constructors_check_lengths_and_identifier_widths() {
        let t = Duration::from_millis(5);
        assert_eq!(LogFrame::data_frame(t, 0x100, false, &[1, 2, 3]).unwrap().data(), &[1, 2, 3]);
        assert_eq!(LogFrame::data_frame(t, 0x100, false, &[0; 9]), Err(FrameError::TooLong { len: 9, max: 8 }));
        assert_eq!(LogFrame::data_frame(t, 0x800, false, &[]), Err(FrameError::IdTooWide { id: 0x800, bits: 11 }));
        assert!(LogFrame::data_frame(t, 0x1FFF_FFFF, true, &[]).is_ok());
        assert_eq!(LogFrame::fd_frame(t, 1, false, &[0; 9], true, false), Err(FrameError::NotFdLength { len: 9 }));
        assert_eq!(LogFrame::fd_frame(t, 1, false, &[7; 64], true, false).unwrap().len(), 64);
        let r = LogFrame::remote_frame(t, 0x7FF, false, 4).unwrap();
        assert_eq!((r.len(), r.data()), (4, &[][..]));
    }

    #[test]
    fn formats_follow_the_extension() {
        for (name, f) in
            [("a.log", Format::Candump), ("b.ASC", Format::Asc), ("c.csv", Format::Csv), ("d.mdf", Format::Mf4)]
        {
            assert_eq!(Format::from_path(Path::new(name)), Some(f), "{name}");
        }
        assert_eq!(Format::from_path(Path::new("noext")), None);
        assert_eq!(Format::from_path(Path::new("x.txt")), None);
        assert_eq!(Format::Blf.extension(), "blf");
    }
}
