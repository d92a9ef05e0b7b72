//! Decoded physical signals as CSV (`.csv`), for pandas, a spreadsheet or
//! a plot: the DBC applied to every frame.
//!
//! ```text
//! time_s,PwmDuty.Crc,PwmDuty.AliveCounter,...,PwmDuty.DutyFl [%],...,WheelSpeeds.SpeedFl [rad/s],...
//! 0.001000,,,...,,...,12.525,...
//! ```
//!
//! - Columns: `time_s` (seconds, 6 decimals, the frame's timestamp), then
//!   one per signal of every message of the table, in table order, named
//!   `Message.Signal [unit]` (`Message.Signal` when the unit is empty).
//!   The header is written once, when the writer is made.
//! - Rows: one per frame of a known message, as `cantools` decodes a log
//!   frame by frame: that message's signals are filled and every other
//!   column is left empty. Nothing is repeated or interpolated, so each
//!   value is a real sample at its time; `pandas.read_csv(...).ffill()`
//!   gives the sample-and-hold view, `df[col].dropna()` one signal's
//!   samples.
//! - Frames of unknown identifiers, extended identifiers, remote and error
//!   frames are skipped (the other formats keep them). A signal that does
//!   not fit a short payload is left empty. The channel is not written.
//! - Values: physical = raw × factor + offset, raw read in Intel byte order
//!   ([`extract_intel`]), printed with as many decimals as the factor and
//!   offset have (0.025 → 3), so a value is exact to its resolution.
//!
//! Rows are formatted one at a time into one reused buffer: memory does not
//! grow with the log.

use std::io::Write;

use super::io::{format_secs, LineSink};
use super::{FrameKind, LogError, LogFrame};
use crate::can::{MessageSpec, Scaling, SignalSpec};

/// The raw value of a little-endian (Intel, `@1`) signal of `bits` bits
/// from DBC `start_bit` (its least significant bit), sign-extended when
/// `signed`; `None` when it does not fit `data` or `bits` is not 1..=64.
pub fn extract_intel(data: &[u8], start_bit: u64, bits: u32, signed: bool) -> Option<i64> {
    if !(1..=64).contains(&bits) || start_bit.checked_add(u64::from(bits))? > data.len() as u64 * 8 {
        return None;
    }
    let mut raw = 0u64;
    for i in 0..u64::from(bits) {
        let b = start_bit + i;
        let bit = (data[(b / 8) as usize] >> (b % 8)) & 1;
        raw |= u64::from(bit) << i;
    }
    if signed && bits < 64 && raw >> (bits - 1) & 1 == 1 {
        raw |= u64::MAX << bits;
    }
    Some(raw as i64)
}

/// Decimals that print every value `raw * factor + offset` exactly (0..=9).
pub fn decimals(s: &Scaling) -> usize {
    (0..=9)
        .find(|&d| {
            let p = 10f64.powi(d as i32);
            let whole = |x: f64| ((x * p) - (x * p).round()).abs() < 1e-6;
            whole(s.factor) && whole(s.offset)
        })
        .unwrap_or(9)
}

/// `Message.Signal [unit]`, or `Message.Signal` without a unit.
fn column_name(m: &MessageSpec, s: &SignalSpec) -> String {
    if s.unit.is_empty() {
        format!("{}.{}", m.name, s.name)
    } else {
        format!("{}.{} [{}]", m.name, s.name, s.unit)
    }
}

/// Quotes a CSV field when it needs it (RFC 4180).
fn field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// Writes decoded signals as CSV rows; see the [module](self) docs.
#[derive(Debug)]
pub struct CsvWriter<W> {
    sink: LineSink<W>,
    messages: &'static [MessageSpec],
    /// Per message: first column (0 = first signal column) and decimals of
    /// each signal.
    layout: Vec<(usize, Vec<usize>)>,
    columns: usize,
}

impl<W: Write> CsvWriter<W> {
    /// A writer for the messages of `messages` (normally
    /// [`crate::can::scaling::MESSAGES`]); writes the header now.
    pub fn new(mut inner: W, messages: &'static [MessageSpec]) -> Result<Self, LogError> {
        let mut header = String::from("time_s");
        let mut layout = Vec::with_capacity(messages.len());
        let mut columns = 0;
        for m in messages {
            layout.push((columns, m.signals.iter().map(|s| decimals(&s.scaling)).collect()));
            columns += m.signals.len();
            for s in m.signals {
                header.push(',');
                header.push_str(&field(&column_name(m, s)));
            }
        }
        header.push('\n');
        inner.write_all(header.as_bytes())?;
        Ok(Self { sink: LineSink::new(inner), messages, layout, columns })
    }

    /// The column names after `time_s`, in order (as in the header).
    pub fn signal_columns(&self) -> impl Iterator<Item = String> + '_ {
        self.messages.iter().flat_map(|m| m.signals.iter().map(move |s| column_name(m, s)))
    }

    /// The inner writer.
    pub fn get_ref(&self) -> &W {
        self.sink.get_ref()
    }

    /// The inner writer (call [`LogWriter::finish`](super::LogWriter::finish) first).
    pub fn into_inner(self) -> W {
        self.sink.into_inner()
    }
}

impl<W: Write> super::LogWriter for CsvWriter<W> {
    /// Writes the frame's row, or nothing for a frame the table does not know.
    fn write(&mut self, frame: &LogFrame) -> Result<(), LogError> {
        use std::fmt::Write as _;
        let line = self.sink.start()?;
        if frame.kind != FrameKind::Data || frame.extended {
            return Ok(());
        }
        let Some(index) = self.messages.iter().position(|m| m.id == frame.id) else {
            return Ok(());
        };
        let (message, (first, decimals)) = (&self.messages[index], &self.layout[index]);
        line.push_str(&format_secs(frame.timestamp, 6));
        for _ in 0..*first {
            line.push(',');
        }
        for (s, &d) in message.signals.iter().zip(decimals) {
            line.push(',');
            let c = &s.scaling;
            if let Some(raw) = extract_intel(frame.data(), s.start_bit, c.bits, c.signed) {
                // Writing to a String cannot fail.
                let _ = write!(line, "{:.*}", d, c.physical(raw));
            }
        }
        for _ in first + message.signals.len()..self.columns {
            line.push(',');
        }
        line.push('\n');
        self.sink.emit()
    }

    fn finish(&mut self) -> Result<(), LogError> {
        self.sink.finish()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::can::scaling::MESSAGES;
    use crate::log::LogWriter as _;
    use std::time::Duration;

    #[test]
    fn intel_signals_are_extracted_and_sign_extended() {
        let d = [0x34, 0x12, 0xFF, 0x80];
        assert_eq!(extract_intel(&d, 0, 16, false), Some(0x1234));
        assert_eq!(extract_intel(&d, 4, 8, false), Some(0x23));
        assert_eq!(extract_intel(&d, 16, 16, true), Some(0x80FFu16 as i16 as i64));
        assert_eq!(extract_intel(&d, 31, 1, true), Some(-1));
        assert_eq!(extract_intel(&d, 12, 13, false), Some(0x0FF1));
        assert_eq!(extract_intel(&[0xFF; 8], 0, 64, true), Some(-1));
        assert_eq!(extract_intel(&d, 25, 8, false), None);
        assert_eq!(extract_intel(&d, 0, 0, false), None);
        assert_eq!(extract_intel(&d, u64::MAX, 8, false), None);
    }

    #[test]
    fn agrees_with_the_generated_codec() {
        use embedded_can::Frame as _;
        let speeds = [12.5, 0.3, 204.775, 0.0];
        let msg = crate::can::codec::WheelSpeedsMsg { speed_radps: crate::wheel::Wheels(speeds) };
        let frame = crate::can::codec::encode_wheel_speeds(&msg, &mut crate::can::E2eSender::default());
        let spec = MESSAGES.iter().find(|m| m.id == 0x100).unwrap();
        for (s, want) in spec.signals[2..].iter().zip(speeds) {
            let c = &s.scaling;
            let got = c.physical(extract_intel(frame.data(), s.start_bit, c.bits, c.signed).unwrap());
            assert!((got - want).abs() <= c.factor / 2.0, "{}: {got} vs {want}", s.name);
        }
    }

    #[test]
    fn header_once_then_one_sparse_row_per_known_frame() {
        let mut w = CsvWriter::new(Vec::new(), MESSAGES).unwrap();
        let cols: Vec<String> = w.signal_columns().collect();
        let n = cols.len();
        assert_eq!(n, MESSAGES.iter().map(|m| m.signals.len()).sum::<usize>());
        assert!(cols.contains(&"WheelSpeeds.SpeedFl [rad/s]".to_string()) && cols.contains(&"PwmDuty.Crc".to_string()));
        // SpeedFl 12..25 = 501 (12.525 rad/s): bits 12..25 of the payload.
        let raw: u64 = 501 << 12 | 0x0A << 8 | 0x5C;
        let f = LogFrame::data_frame(Duration::from_micros(1_000_001), 0x100, false, &raw.to_le_bytes()).unwrap();
        w.write(&f).unwrap();
        w.write(&LogFrame::data_frame(Duration::ZERO, 0x7FF, false, &[1]).unwrap()).unwrap();
        w.write(&LogFrame::data_frame(Duration::ZERO, 0x100, true, &[1]).unwrap()).unwrap();
        w.write(&LogFrame::error_frame(Duration::ZERO, 4, [0; 8])).unwrap();
        w.write(&LogFrame::data_frame(Duration::from_secs(2), 0x100, false, &[7]).unwrap()).unwrap();
        w.finish().unwrap();
        let text = String::from_utf8(w.into_inner()).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 3, "{text}");
        assert_eq!(lines[0], format!("time_s,{}", cols.join(",")));
        let first = cols.iter().position(|c| c == "WheelSpeeds.Crc").unwrap();
        let row: Vec<&str> = lines[1].split(',').collect();
        assert_eq!(row.len(), n + 1);
        assert_eq!(&row[..1], ["1.000001"]);
        assert_eq!(&row[first + 1..first + 7], ["92", "10", "12.525", "0.000", "0.000", "0.000"]);
        assert!(row.iter().enumerate().all(|(i, c)| (i == 0 || (first + 1..first + 7).contains(&i)) != c.is_empty()));
        let short: Vec<&str> = lines[2].split(',').collect();
        assert_eq!(&short[first + 1..first + 4], ["7", "", ""], "signals past a short payload stay empty");
    }

    #[test]
    fn decimals_follow_the_resolution() {
        let s = |factor, offset| Scaling::new(factor, offset, 0.0, 1.0, 8, false);
        assert_eq!([decimals(&s(1.0, 0.0)), decimals(&s(0.025, 0.0)), decimals(&s(0.1, -40.0))], [0, 3, 1]);
        assert_eq!(decimals(&s(0.5, 0.25)), 2);
        assert_eq!(field("a,b"), "\"a,b\"");
        assert_eq!(field("m/s^2"), "m/s^2");
    }
}
