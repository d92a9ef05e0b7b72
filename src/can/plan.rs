//! Packing plans: a DBC compiled once into the bit positions, scaling and
//! ranges of every signal, so that encoding and decoding a frame is a few
//! shifts and masks per signal, with no parsing and no allocation.
//!
//! The plan is what every frame of the bench goes through: our own DBC
//! (`dbc/abs_hil.dbc`, compiled at first use and checked by `build.rs`) and
//! a rig's DBC named by a rig profile ([`crate::rig`]), read at start with
//! can-dbc.
//!
//! Supported: Intel (little-endian) and Motorola (big-endian) byte order,
//! signed and unsigned integers of 1 to 64 bits, IEEE float and double
//! signals (`SIG_VALTYPE_`), factor and offset, the DBC range, standard and
//! extended identifiers, payloads of up to 64 bytes (CAN FD), and simple
//! multiplexing (one multiplexor switch per message). Extended multiplexing
//! (`SG_MUL_VAL_`) is refused with an error.

use super::Scaling;
use can_dbc::{Dbc, MessageId, MultiplexIndicator, NumericValue, SignalExtendedValueType, ValueType};

/// Largest payload of a frame, CAN FD.
pub const MAX_PAYLOAD: usize = super::frame::MAX_DATA;

pub use super::frame::FD_LENGTHS;

/// A DBC that cannot be compiled into a plan.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanError {
    /// can-dbc could not parse the text.
    #[error("{source_name}: not a DBC file: {message}")]
    Parse {
        /// File the DBC came from.
        source_name: String,
        /// The parser's message.
        message: String,
    },
    /// A signal the plan cannot represent.
    #[error("{source_name}:{line}: signal {message}.{signal}: {problem}")]
    Signal {
        /// File the DBC came from.
        source_name: String,
        /// 1-based line of the signal's `SG_` line (0 when not found).
        line: usize,
        /// Message name.
        message: String,
        /// Signal name.
        signal: String,
        /// What is wrong.
        problem: String,
    },
    /// A message the plan cannot represent.
    #[error("{source_name}:{line}: message {message}: {problem}")]
    Message {
        /// File the DBC came from.
        source_name: String,
        /// 1-based line of the message's `BO_` line (0 when not found).
        line: usize,
        /// Message name.
        message: String,
        /// What is wrong.
        problem: String,
    },
}

/// Bit order of a signal in the payload.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ByteOrder {
    /// Little-endian (`@1`): the start bit is the least significant bit.
    Intel,
    /// Big-endian (`@0`): the start bit is the most significant bit, in the
    /// DBC's sawtooth numbering.
    Motorola,
}

/// How the raw bits of a signal hold its value.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Encoding {
    /// A two's complement or unsigned integer (see [`Layout::signed`]).
    Integer,
    /// An IEEE 754 single (32 bits).
    Float32,
    /// An IEEE 754 double (64 bits).
    Float64,
}

/// Where a signal's bits sit: worked out once, so that reading it is a load
/// of a 16-byte window, a shift and a mask.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Layout {
    /// The DBC's start bit.
    pub start_bit: u16,
    /// Width in bits, 1 to 64.
    pub bits: u8,
    /// Byte order.
    pub order: ByteOrder,
    /// Two's complement.
    pub signed: bool,
    /// First byte of the window.
    byte: u8,
    /// Right shift of the window that brings the signal's least significant
    /// bit to bit 0.
    shift: u8,
    /// `bits` ones.
    mask: u64,
    /// Right shift in the whole payload read as one 64-bit word (little-
    /// endian for Intel, big-endian for Motorola), for payloads of up to 8
    /// bytes.
    shift64: u8,
}

impl Layout {
    /// The layout of a signal in a payload of `size` bytes, or why it does
    /// not fit.
    pub fn new(start_bit: u16, bits: u8, order: ByteOrder, signed: bool, size: usize) -> Result<Self, String> {
        if bits == 0 || bits > 64 {
            return Err(format!("{bits} bits: a signal has 1 to 64"));
        }
        let total = size * 8;
        let (first, last) = match order {
            // Intel: bits start_bit .. start_bit + bits - 1, LSB first.
            ByteOrder::Intel => (usize::from(start_bit), usize::from(start_bit) + usize::from(bits) - 1),
            // Motorola: the MSB at start_bit; in big-endian linear numbering
            // (bit 0 = MSB of byte 0) it is at this index, and the signal runs
            // on towards higher linear indices.
            ByteOrder::Motorola => {
                let lin = usize::from(start_bit / 8) * 8 + (7 - usize::from(start_bit % 8));
                (lin, lin + usize::from(bits) - 1)
            }
        };
        if last >= total {
            return Err(format!(
                "start bit {start_bit}, {bits} bits ({}) run past the {size}-byte payload",
                if order == ByteOrder::Intel { "Intel" } else { "Motorola" }
            ));
        }
        let byte = first / 8;
        let shift = match order {
            ByteOrder::Intel => first % 8,
            ByteOrder::Motorola => 128 - (first % 8) - usize::from(bits),
        };
        let mask = if bits == 64 { u64::MAX } else { (1u64 << bits) - 1 };
        let shift64 = match order {
            ByteOrder::Intel => first,
            ByteOrder::Motorola => 64usize.saturating_sub(first + usize::from(bits)),
        };
        // `byte` < 64, `shift` < 128 and `shift64` < 512: all fit a u16, and
        // the first two a u8; `shift64` is only used for payloads of up to
        // 8 bytes, where it is below 64.
        Ok(Self {
            start_bit,
            bits,
            order,
            signed,
            byte: byte as u8,
            shift: shift as u8,
            mask,
            shift64: shift64.min(63) as u8,
        })
    }

    /// The raw bits from a payload of up to 8 bytes read once as a word:
    /// `le` little-endian, `be` big-endian (zero-padded to 8 bytes).
    #[inline]
    pub fn get_bits64(&self, le: u64, be: u64) -> u64 {
        let w = if self.order == ByteOrder::Intel { le } else { be };
        (w >> self.shift64) & self.mask
    }

    /// Adds the raw bits to the words of a payload of up to 8 bytes (the
    /// signal's bits must still be zero).
    #[inline]
    pub fn or_bits64(&self, le: &mut u64, be: &mut u64, raw: u64) {
        let v = (raw & self.mask) << self.shift64;
        if self.order == ByteOrder::Intel {
            *le |= v;
        } else {
            *be |= v;
        }
    }

    /// Sign-extends raw bits.
    #[inline]
    pub fn extend(&self, bits: u64) -> i64 {
        if self.signed && self.bits < 64 {
            let up = 64 - u32::from(self.bits);
            ((bits << up) as i64) >> up
        } else {
            bits as i64
        }
    }

    fn window(&self, data: &[u8]) -> [u8; 16] {
        let mut w = [0u8; 16];
        let from = usize::from(self.byte).min(data.len());
        let to = (from + 16).min(data.len());
        w[..to - from].copy_from_slice(&data[from..to]);
        w
    }

    fn word(&self, w: [u8; 16]) -> u128 {
        match self.order {
            ByteOrder::Intel => u128::from_le_bytes(w),
            ByteOrder::Motorola => u128::from_be_bytes(w),
        }
    }

    /// The raw bits (zero-extended).
    pub fn get_bits(&self, data: &[u8]) -> u64 {
        ((self.word(self.window(data)) >> self.shift) as u64) & self.mask
    }

    /// The raw value, sign-extended for signed signals.
    pub fn get(&self, data: &[u8]) -> i64 {
        self.extend(self.get_bits(data))
    }

    /// Writes the low `bits` bits of `raw`, leaving every other bit alone.
    pub fn put_bits(&self, data: &mut [u8], raw: u64) {
        let mut word = self.word(self.window(data));
        let mask = u128::from(self.mask) << self.shift;
        word = (word & !mask) | ((u128::from(raw & self.mask) << self.shift) & mask);
        let bytes = match self.order {
            ByteOrder::Intel => word.to_le_bytes(),
            ByteOrder::Motorola => word.to_be_bytes(),
        };
        let from = usize::from(self.byte).min(data.len());
        let to = (from + 16).min(data.len());
        data[from..to].copy_from_slice(&bytes[..to - from]);
    }
}

/// One signal of a compiled message.
#[derive(Debug, Clone, PartialEq)]
pub struct SignalPlan {
    /// DBC name.
    pub name: String,
    /// Bit placement.
    pub layout: Layout,
    /// Integer or float.
    pub encoding: Encoding,
    /// Factor, offset and range.
    pub scaling: Scaling,
    /// Unit string of the DBC.
    pub unit: String,
    /// For a multiplexed signal, the multiplexor value it is sent under.
    pub mux: Option<u64>,
    /// 1-based line of the `SG_` line in the DBC (0 when unknown).
    pub line: usize,
}

impl SignalPlan {
    /// The physical value in the payload.
    pub fn decode(&self, data: &[u8]) -> f64 {
        self.physical(self.layout.get_bits(data))
    }

    /// The physical value of the signal's raw bits.
    #[inline]
    pub fn physical(&self, bits: u64) -> f64 {
        let s = &self.scaling;
        match self.encoding {
            Encoding::Integer => s.physical(self.layout.extend(bits)),
            Encoding::Float32 => f64::from(f32::from_bits(bits as u32)) * s.factor + s.offset,
            Encoding::Float64 => f64::from_bits(bits) * s.factor + s.offset,
        }
    }

    /// Writes `value`: rounded to the nearest raw step and saturated to the
    /// DBC range (NaN gives the minimum).
    pub fn encode(&self, data: &mut [u8], value: f64) {
        self.layout.put_bits(data, self.raw_bits(value));
    }

    /// The raw bits of `value`, rounded to the nearest raw step and
    /// saturated to the DBC range (NaN gives the minimum).
    #[inline]
    pub fn raw_bits(&self, value: f64) -> u64 {
        let s = &self.scaling;
        match self.encoding {
            Encoding::Integer => s.raw(value) as u64,
            Encoding::Float32 | Encoding::Float64 => {
                let v = if value.is_nan() { s.min } else { value.clamp(s.min, s.max) };
                let raw = (v - s.offset) / s.factor;
                if self.encoding == Encoding::Float32 {
                    u64::from((raw as f32).to_bits())
                } else {
                    raw.to_bits()
                }
            }
        }
    }

    /// Writes a raw integer value as it is (counters, CRCs, switches).
    pub fn put_raw(&self, data: &mut [u8], raw: u64) {
        self.layout.put_bits(data, raw);
    }

    /// The raw integer bits (counters, CRCs, switches).
    pub fn get_raw(&self, data: &[u8]) -> u64 {
        self.layout.get_bits(data)
    }
}

/// One compiled message.
#[derive(Debug, Clone, PartialEq)]
pub struct MessagePlan {
    /// DBC name.
    pub name: String,
    /// Identifier (11 or 29 bits, without a flag bit).
    pub id: u32,
    /// 29-bit identifier.
    pub extended: bool,
    /// Payload length in bytes.
    pub size: usize,
    /// A CAN FD frame (`VFrameFormat` says so, or the payload is above 8 bytes).
    pub fd: bool,
    /// A CAN FD frame sent with the bit-rate switch: unless the DBC's
    /// `CANFD_BRS` attribute is 0 for it (Vector's default is 1).
    pub brs: bool,
    /// `GenMsgCycleTime` in milliseconds, when the DBC gives one above zero.
    pub cycle_ms: Option<u32>,
    /// Sending node, when named.
    pub transmitter: Option<String>,
    /// Every signal, in DBC order.
    pub signals: Vec<SignalPlan>,
    /// Index of the multiplexor switch in `signals`.
    pub multiplexor: Option<usize>,
    /// 1-based line of the `BO_` line in the DBC (0 when unknown).
    pub line: usize,
}

impl MessagePlan {
    /// The signal of this name and its index.
    pub fn signal(&self, name: &str) -> Option<(usize, &SignalPlan)> {
        self.signals.iter().enumerate().find(|(_, s)| s.name == name)
    }

    /// Whether signal `i` is present in `data`: always for a plain signal,
    /// for a multiplexed one when the switch holds its value.
    pub fn carries(&self, i: usize, data: &[u8]) -> bool {
        match (self.signals.get(i).and_then(|s| s.mux), self.multiplexor) {
            (Some(v), Some(m)) => self.signals[m].get_raw(data) == v,
            (Some(_), None) => false,
            (None, _) => true,
        }
    }
}

/// A whole DBC, compiled.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// File (or name) the DBC came from, for messages.
    pub source_name: String,
    /// Every message, in DBC order.
    pub messages: Vec<MessagePlan>,
}

fn num(v: &NumericValue) -> f64 {
    match v {
        NumericValue::Uint(u) => *u as f64,
        NumericValue::Int(i) => *i as f64,
        NumericValue::Double(d) => *d,
    }
}

/// 1-based line of the first line of `text` that starts with `prefix` after
/// `from_line` (0-based), or 0.
fn line_of(text: &str, from_line: usize, pred: impl Fn(&str) -> bool) -> usize {
    text.lines().enumerate().skip(from_line).find(|(_, l)| pred(l.trim_start())).map_or(0, |(i, _)| i + 1)
}

fn attribute_int(dbc: &Dbc, id: MessageId, name: &str) -> Option<i64> {
    match dbc.message_attribute(id, name) {
        Some(can_dbc::AttributeValue::Uint(v)) => i64::try_from(*v).ok(),
        Some(can_dbc::AttributeValue::Int(v)) => Some(*v),
        Some(can_dbc::AttributeValue::Double(v)) if v.is_finite() => Some(*v as i64),
        _ => None,
    }
}

impl Plan {
    /// Compiles DBC text; `source_name` names it in errors.
    pub fn from_dbc(text: &str, source_name: &str) -> Result<Self, PlanError> {
        let dbc = Dbc::try_from(text)
            .map_err(|e| PlanError::Parse { source_name: source_name.to_string(), message: format!("{e}") })?;
        let mut messages = Vec::with_capacity(dbc.messages.len());
        for m in &dbc.messages {
            messages.push(compile_message(&dbc, m, text, source_name)?);
        }
        for (i, a) in messages.iter().enumerate() {
            if let Some(b) = messages[..i].iter().find(|b| b.id == a.id && b.extended == a.extended) {
                return Err(PlanError::Message {
                    source_name: source_name.to_string(),
                    line: a.line,
                    message: a.name.clone(),
                    problem: format!("identifier 0x{:X} is also message {}", a.id, b.name),
                });
            }
        }
        Ok(Self { source_name: source_name.to_string(), messages })
    }

    /// The message of this name and its index.
    pub fn message(&self, name: &str) -> Option<(usize, &MessagePlan)> {
        self.messages.iter().enumerate().find(|(_, m)| m.name == name)
    }

    /// Index of the message with this identifier.
    pub fn index_of(&self, id: u32, extended: bool) -> Option<usize> {
        self.messages.iter().position(|m| m.id == id && m.extended == extended)
    }
}

fn compile_message(dbc: &Dbc, m: &can_dbc::Message, text: &str, source_name: &str) -> Result<MessagePlan, PlanError> {
    let (id, extended) = match m.id {
        MessageId::Standard(s) => (u32::from(s), false),
        MessageId::Extended(e) => (e, true),
    };
    let line = line_of(text, 0, |l| {
        l.strip_prefix("BO_ ")
            .is_some_and(|r| r.split_whitespace().nth(1).map(|n| n.trim_end_matches(':')) == Some(&m.name))
    });
    let fail = |problem: String| PlanError::Message {
        source_name: source_name.to_string(),
        line,
        message: m.name.clone(),
        problem,
    };
    let size = usize::try_from(m.size).unwrap_or(usize::MAX);
    if !FD_LENGTHS.contains(&size) {
        return Err(fail(format!("{} data bytes: a frame has 0 to 8 (CAN FD: 12, 16, 20, 24, 32, 48 or 64)", m.size)));
    }
    if (!extended && id > 0x7FF) || id > 0x1FFF_FFFF {
        return Err(fail(format!("identifier 0x{id:X} does not fit its format")));
    }
    let fd = size > 8
        || matches!(dbc.message_attribute(m.id, "VFrameFormat"),
            Some(can_dbc::AttributeValue::String(s)) if s.contains("FD"))
        || attribute_int(dbc, m.id, "VFrameFormat").is_some_and(|v| v >= 14);
    let brs = fd && attribute_int(dbc, m.id, "CANFD_BRS") != Some(0);
    let cycle_ms = attribute_int(dbc, m.id, "GenMsgCycleTime").and_then(|v| u32::try_from(v).ok()).filter(|v| *v > 0);
    let mut signals = Vec::with_capacity(m.signals.len());
    let mut multiplexor = None;
    for s in &m.signals {
        let sig_line = line_of(text, line.saturating_sub(1), |l| {
            l.strip_prefix("SG_ ").is_some_and(|r| r.split_whitespace().next() == Some(s.name.as_str()))
        });
        let sfail = |problem: String| PlanError::Signal {
            source_name: source_name.to_string(),
            line: sig_line,
            message: m.name.clone(),
            signal: s.name.clone(),
            problem,
        };
        let mux = match s.multiplexer_indicator {
            MultiplexIndicator::Plain => None,
            MultiplexIndicator::Multiplexor => {
                if multiplexor.is_some() {
                    return Err(sfail("a second multiplexor switch in one message".into()));
                }
                multiplexor = Some(signals.len());
                None
            }
            MultiplexIndicator::MultiplexedSignal(v) => Some(v),
            MultiplexIndicator::MultiplexorAndMultiplexedSignal(_) => {
                return Err(sfail("extended multiplexing (a multiplexed multiplexor) is not supported".into()));
            }
        };
        let plan = compile_signal(dbc, m.id, s, size).map_err(sfail)?;
        signals.push(SignalPlan { mux, line: sig_line, ..plan });
    }
    if signals.iter().any(|s| s.mux.is_some()) && multiplexor.is_none() {
        return Err(fail("multiplexed signals without a multiplexor switch".into()));
    }
    Ok(MessagePlan {
        name: m.name.clone(),
        id,
        extended,
        size,
        fd,
        brs,
        cycle_ms,
        transmitter: m.transmitter.clone(),
        signals,
        multiplexor,
        line,
    })
}

/// One signal's plan (without its multiplexing and line), or what is wrong.
fn compile_signal(dbc: &Dbc, id: MessageId, s: &can_dbc::Signal, size: usize) -> Result<SignalPlan, String> {
    let order = match s.byte_order {
        can_dbc::ByteOrder::LittleEndian => ByteOrder::Intel,
        can_dbc::ByteOrder::BigEndian => ByteOrder::Motorola,
    };
    let encoding = match dbc.extended_value_type_for_signal(id, &s.name) {
        Some(SignalExtendedValueType::IEEEfloat32Bit) => Encoding::Float32,
        Some(SignalExtendedValueType::IEEEdouble64bit) => Encoding::Float64,
        _ => Encoding::Integer,
    };
    let bits = u8::try_from(s.size).map_err(|_| format!("{} bits: a signal has 1 to 64", s.size))?;
    let want = match encoding {
        Encoding::Integer => None,
        Encoding::Float32 => Some(32),
        Encoding::Float64 => Some(64),
    };
    if want.is_some_and(|w| w != bits) {
        return Err(format!("a float signal of {bits} bits"));
    }
    let start_bit = u16::try_from(s.start_bit).map_err(|_| format!("start bit {}", s.start_bit))?;
    let signed = s.value_type == ValueType::Signed;
    let layout = Layout::new(start_bit, bits, order, signed, size)?;
    let (min, max) = (num(&s.min), num(&s.max));
    if !(s.factor.is_finite() && s.factor != 0.0 && s.offset.is_finite()) {
        return Err(format!("factor {} and offset {}: both finite, the factor not zero", s.factor, s.offset));
    }
    if !(min.is_finite() && max.is_finite()) {
        return Err(format!("range [{min}|{max}] is not finite"));
    }
    let scaling = full_range_if_unset(Scaling::new(s.factor, s.offset, min, max, u32::from(bits), signed));
    Ok(SignalPlan { name: s.name.clone(), layout, encoding, scaling, unit: s.unit.clone(), mux: None, line: 0 })
}

/// A DBC range of `[0|0]` means "not given": the whole raw range applies.
fn full_range_if_unset(s: Scaling) -> Scaling {
    if s.min == 0.0 && s.max == 0.0 {
        let (lo, hi) = s.bit_range();
        let (a, b) = (s.physical(lo), s.physical(hi));
        Scaling::new(s.factor, s.offset, a.min(b), a.max(b), s.bits, s.signed)
    } else {
        s
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn motorola_signals_sit_where_the_dbc_sawtooth_puts_them() {
        // A 12-bit big-endian signal with its MSB at bit 7 (byte 0's top):
        // bytes 0 and the high nibble of byte 1.
        let l = Layout::new(7, 12, ByteOrder::Motorola, false, 8).unwrap();
        let mut d = [0u8; 8];
        l.put_bits(&mut d, 0xABC);
        assert_eq!(d, [0xAB, 0xC0, 0, 0, 0, 0, 0, 0]);
        assert_eq!(l.get_bits(&d), 0xABC);
        // MSB at bit 3 of byte 1 (start bit 11), 8 bits: low nibble of
        // byte 1 then the high nibble of byte 2.
        let l = Layout::new(11, 8, ByteOrder::Motorola, false, 8).unwrap();
        let mut d = [0xFFu8; 8];
        l.put_bits(&mut d, 0x5A);
        assert_eq!(d, [0xFF, 0xF5, 0xAF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF]);
        // Past the end: MSB at bit 0 of byte 7 with 2 bits.
        assert!(Layout::new(56, 2, ByteOrder::Motorola, false, 8).is_err());
    }

    #[test]
    fn intel_signals_and_sign_extension() {
        let l = Layout::new(12, 13, ByteOrder::Intel, true, 8).unwrap();
        let mut d = [0u8; 8];
        l.put_bits(&mut d, (-5i64) as u64);
        assert_eq!(l.get(&d), -5);
        assert_eq!(d[1] & 0x0F, 0, "the low nibble of byte 1 is not the signal's");
        let l = Layout::new(0, 64, ByteOrder::Intel, false, 8).unwrap();
        l.put_bits(&mut d, u64::MAX - 1);
        assert_eq!(l.get_bits(&d), u64::MAX - 1);
        // A signal in the last bytes of a 64-byte FD payload.
        let l = Layout::new(500, 12, ByteOrder::Intel, false, 64).unwrap();
        let mut d = [0u8; 64];
        l.put_bits(&mut d, 0xFFF);
        assert_eq!(l.get_bits(&d), 0xFFF);
        assert_eq!(d.iter().map(|b| b.count_ones()).sum::<u32>(), 12);
        assert!(Layout::new(505, 8, ByteOrder::Intel, false, 64).is_err());
    }

    #[test]
    fn bad_dbcs_name_the_file_line_and_signal() {
        let text = "VERSION \"\"\n\nNS_ :\n\nBS_:\n\nBU_: A\n\nBO_ 256 M: 8 A\n SG_ S : 60|8@1+ (1,0) [0|255] \"\" A\n";
        let e = Plan::from_dbc(text, "rig.dbc").unwrap_err();
        assert!(matches!(&e, PlanError::Signal { line: 10, signal, .. } if signal == "S"), "{e}");
        assert!(e.to_string().starts_with("rig.dbc:10: signal M.S:"), "{e}");
        let e = Plan::from_dbc("BO_ nonsense", "x.dbc").unwrap_err();
        assert!(matches!(e, PlanError::Parse { .. }), "{e}");
        let dup = "VERSION \"\"\n\nNS_ :\n\nBS_:\n\nBU_: A\n\nBO_ 256 M: 8 A\n\nBO_ 256 N: 8 A\n";
        assert!(Plan::from_dbc(dup, "d.dbc").unwrap_err().to_string().contains("also message M"));
    }
}
