//! End-to-end protection in the style of AUTOSAR E2E Profile 1: a
//! CRC-8-SAE-J1850 over a 16-bit data ID and the payload, and a 4-bit alive
//! counter.
//!
//! Layout (every protected message in `dbc/abs_hil.dbc`): byte 0 is the CRC,
//! the low nibble of byte 1 the alive counter (0..=14, wrapping to 0). The CRC
//! covers the data ID's low byte, then its high byte, then bytes 1..DLC-1.
//! The data ID is never sent; it binds a CRC to its message, so a frame
//! copied onto the wrong identifier fails the check.

use super::plan::{ByteOrder, Layout};
use crc::{Crc, CRC_8_SAE_J1850};

/// The CRC-8-SAE-J1850 engine: polynomial 0x1D, init 0xFF, final XOR 0xFF.
pub const CRC8: Crc<u8> = Crc::<u8>::new(&CRC_8_SAE_J1850);

/// Largest alive-counter value; the counter wraps from 14 to 0 (15 is never sent).
pub const COUNTER_MAX: u8 = 14;

/// CRC of a protected payload: data ID (low, high) then `payload[1..]`.
pub fn crc(data_id: u16, payload: &[u8]) -> u8 {
    let mut digest = CRC8.digest();
    digest.update(&data_id.to_le_bytes());
    if payload.len() > 1 {
        digest.update(&payload[1..]);
    }
    digest.finalize()
}

/// CRC of a payload whose CRC sits in byte `crc_byte`: the data ID (low,
/// high), then every other byte in order. With `crc_byte` 0 it is [`crc`].
pub fn crc_except(data_id: u16, payload: &[u8], crc_byte: usize) -> u8 {
    let mut digest = CRC8.digest();
    digest.update(&data_id.to_le_bytes());
    let cut = crc_byte.min(payload.len());
    digest.update(&payload[..cut]);
    if cut < payload.len() {
        digest.update(&payload[cut + 1..]);
    }
    digest.finalize()
}

/// Transmit side: hands out the next alive counter.
#[derive(Debug, Clone, Default)]
pub struct E2eSender {
    next: u8,
}

impl E2eSender {
    /// The counter to put in the next frame, then advances.
    pub fn next_counter(&mut self) -> u8 {
        self.next_counter_to(COUNTER_MAX)
    }

    /// The next counter of a counter that wraps to 0 after `max`.
    pub fn next_counter_to(&mut self, max: u8) -> u8 {
        let c = self.next.min(max);
        self.next = if c >= max { 0 } else { c + 1 };
        c
    }
}

/// Outcome of checking one received frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum E2eCheck {
    /// CRC good, counter advanced by one (or first frame).
    Ok,
    /// CRC good, counter advanced by more than one but within the allowed
    /// gap: `lost` frames were missed. The frame is accepted.
    OkSomeLost {
        /// Frames missing between the previous accepted frame and this one.
        lost: u8,
    },
    /// CRC mismatch: dropped.
    WrongCrc {
        /// CRC computed over the frame.
        expected: u8,
        /// CRC the frame carried.
        received: u8,
    },
    /// Same counter as the previous frame: dropped (a stuck sender).
    Repeated,
    /// Counter jumped by more than the allowed gap: dropped, and the
    /// receiver resynchronises to it so that the next frame in sequence is
    /// accepted.
    WrongSequence {
        /// Counter after the last accepted frame would have been this.
        expected: u8,
        /// Counter received.
        received: u8,
    },
    /// Counter above the message's largest (14 for our frames): dropped.
    InvalidCounter(u8),
}

impl E2eCheck {
    /// Whether the frame may be used.
    pub fn accepted(self) -> bool {
        matches!(self, E2eCheck::Ok | E2eCheck::OkSomeLost { .. })
    }
}

/// Counts of E2E outcomes for one message.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct E2eStats {
    /// Frames accepted.
    pub accepted: u64,
    /// Frames missed, inferred from counter gaps.
    pub lost: u64,
    /// Frames dropped for a bad CRC.
    pub crc_errors: u64,
    /// Frames dropped for a repeated counter.
    pub repeated: u64,
    /// Frames dropped for a counter jump beyond the allowed gap.
    pub sequence_errors: u64,
    /// Frames whose check was undone ([`E2eReceiver::undo`]): they passed
    /// or failed the counter check but their values could not be true, or
    /// changed so fast that they wait for the next frame to confirm them
    /// (`plausibility::Verdict::Held`; the frame after one counts it lost).
    pub implausible: u64,
}

impl E2eStats {
    /// All frames dropped by the check.
    pub fn rejected(&self) -> u64 {
        self.crc_errors + self.repeated + self.sequence_errors
    }
}

/// Where a message's E2E fields sit: the CRC byte (none for a counter-only
/// profile), the alive counter's bits, and the counter's largest value.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct E2eLayout {
    /// Payload byte of the CRC; `None`: no CRC, the counter only.
    pub crc_byte: Option<usize>,
    /// The alive counter's bits.
    pub counter: Layout,
    /// Largest counter value; it wraps to 0 after it.
    pub counter_max: u8,
}

impl E2eLayout {
    /// Our own frames' layout: the CRC in byte 0, the counter in the low
    /// nibble of byte 1, 0..=14.
    pub fn builtin() -> Self {
        // 4 bits from bit 8 of an 8-byte payload always fit.
        let counter = Layout::new(8, 4, ByteOrder::Intel, false, 8).unwrap_or_else(|_| unreachable!());
        Self { crc_byte: Some(0), counter, counter_max: COUNTER_MAX }
    }
}

/// Receive side for one message: checks CRC and counter continuity.
#[derive(Debug, Clone)]
pub struct E2eReceiver {
    data_id: u16,
    max_delta: u8,
    layout: E2eLayout,
    last: Option<u8>,
    any_gap: bool,
    /// Counts so far.
    pub stats: E2eStats,
}

/// A receiver's counter state, to undo a check ([`E2eReceiver::undo`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct E2eSeq {
    last: Option<u8>,
    any_gap: bool,
}

impl E2eReceiver {
    /// The counter state now, before a check that may be undone.
    pub fn seq(&self) -> E2eSeq {
        E2eSeq { last: self.last, any_gap: self.any_gap }
    }

    /// Undoes the check that gave `outcome` from state `before`: a frame
    /// that passed the CRC but whose values cannot be true (a forged or
    /// random frame) must neither move the counter nor resynchronise it,
    /// or the genuine sender's next frame would fail the sequence check.
    /// Its count moves to `implausible`.
    pub fn undo(&mut self, before: E2eSeq, outcome: E2eCheck) {
        self.last = before.last;
        self.any_gap = before.any_gap;
        let s = &mut self.stats;
        match outcome {
            E2eCheck::Ok => s.accepted = s.accepted.saturating_sub(1),
            E2eCheck::OkSomeLost { lost } => {
                s.accepted = s.accepted.saturating_sub(1);
                s.lost = s.lost.saturating_sub(u64::from(lost));
            }
            E2eCheck::WrongCrc { .. } => s.crc_errors = s.crc_errors.saturating_sub(1),
            E2eCheck::Repeated => s.repeated = s.repeated.saturating_sub(1),
            E2eCheck::WrongSequence { .. } | E2eCheck::InvalidCounter(_) => {
                s.sequence_errors = s.sequence_errors.saturating_sub(1)
            }
        }
        s.implausible += 1;
    }

    /// A receiver that accepts counter gaps of up to `max_delta` (1 = no
    /// frame may be lost).
    pub fn new(data_id: u16, max_delta: u8) -> Self {
        Self::with_layout(data_id, max_delta, E2eLayout::builtin())
    }

    /// A receiver for a rig's layout (its CRC byte and counter bits).
    pub fn with_layout(data_id: u16, max_delta: u8, layout: E2eLayout) -> Self {
        Self { data_id, max_delta: max_delta.max(1), layout, last: None, any_gap: false, stats: E2eStats::default() }
    }

    /// After a timeout: the next frame is accepted whatever its counter gap,
    /// but never with the counter of the last accepted frame, so a sender
    /// stuck on one counter stays rejected however long it repeats.
    pub fn resync(&mut self) {
        self.any_gap = true;
    }

    /// Checks one payload (counter in the low nibble of byte 1).
    pub fn check(&mut self, payload: &[u8]) -> E2eCheck {
        let outcome = self.classify(payload);
        match outcome {
            E2eCheck::Ok => self.stats.accepted += 1,
            E2eCheck::OkSomeLost { lost } => {
                self.stats.accepted += 1;
                self.stats.lost += u64::from(lost);
            }
            E2eCheck::WrongCrc { .. } => self.stats.crc_errors += 1,
            E2eCheck::InvalidCounter(_) => self.stats.sequence_errors += 1,
            E2eCheck::Repeated => self.stats.repeated += 1,
            E2eCheck::WrongSequence { .. } => self.stats.sequence_errors += 1,
        }
        outcome
    }

    fn classify(&mut self, payload: &[u8]) -> E2eCheck {
        let l = self.layout;
        // A CRC and a counter take two bytes at least; a counter alone one.
        let shortest = if l.crc_byte.is_some() { 2 } else { 1 };
        if payload.len() < shortest || l.crc_byte.is_some_and(|b| b >= payload.len()) {
            return E2eCheck::WrongCrc { expected: 0, received: payload.first().copied().unwrap_or(0) };
        }
        if let Some(b) = l.crc_byte {
            let expected = crc_except(self.data_id, payload, b);
            if expected != payload[b] {
                return E2eCheck::WrongCrc { expected, received: payload[b] };
            }
        }
        // A counter is at most 8 bits wide (`Rig::compile` checks it).
        let counter = if payload.len() > 8 {
            // A CAN FD payload: through the counter's 16-byte window.
            l.counter.get_bits(payload) as u8
        } else {
            let mut padded = [0u8; 8];
            padded[..payload.len()].copy_from_slice(payload);
            let le = u64::from_le_bytes(padded);
            l.counter.get_bits64(le, le.swap_bytes()) as u8
        };
        if counter > l.counter_max {
            return E2eCheck::InvalidCounter(counter);
        }
        let Some(last) = self.last else {
            self.last = Some(counter);
            return E2eCheck::Ok;
        };
        let modulus = u16::from(l.counter_max) + 1;
        let delta = ((u16::from(counter) + modulus - u16::from(last)) % modulus) as u8;
        let next = ((u16::from(last) + 1) % modulus) as u8;
        match delta {
            0 => E2eCheck::Repeated,
            1 => {
                // In sequence: the sender is back where it was, so the
                // resync is over (left open, it would let the next frame of
                // a second sender in with any counter, and widen the
                // plausibility window by the frames that counter claims
                // lost: a forged frame got through so over vcan).
                self.last = Some(counter);
                self.any_gap = false;
                E2eCheck::Ok
            }
            d if self.any_gap => {
                self.last = Some(counter);
                self.any_gap = false;
                if d == 1 {
                    E2eCheck::Ok
                } else {
                    E2eCheck::OkSomeLost { lost: d - 1 }
                }
            }
            d if d <= self.max_delta => {
                self.last = Some(counter);
                E2eCheck::OkSomeLost { lost: d - 1 }
            }
            _ => {
                self.last = Some(counter);
                E2eCheck::WrongSequence { expected: next, received: counter }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc8_sae_j1850_matches_published_check_values() {
        // Catalogue check value of CRC-8/SAE-J1850 over "123456789".
        assert_eq!(CRC8.checksum(b"123456789"), 0x4B);
        // AUTOSAR SWS CRC Library, CRC8 (SAE J1850) examples.
        assert_eq!(CRC8.checksum(&[0x00, 0x00, 0x00, 0x00]), 0x59);
        assert_eq!(CRC8.checksum(&[0xF2, 0x01, 0x83]), 0x37);
        assert_eq!(CRC8.checksum(&[0x0F, 0xAA, 0x00, 0x55]), 0x79);
        assert_eq!(CRC8.checksum(&[0x00, 0xFF, 0x55, 0x11]), 0xB8);
        assert_eq!(CRC8.checksum(&[0x33, 0x22, 0x55, 0xAA, 0xBB, 0xCC, 0xDD, 0xEE, 0xFF]), 0xCB);
        assert_eq!(CRC8.checksum(&[0x92, 0x6B, 0x55]), 0x8C);
        assert_eq!(CRC8.checksum(&[0xFF, 0xFF, 0xFF, 0xFF]), 0x74);
    }

    fn protected(data_id: u16, counter: u8) -> [u8; 4] {
        let mut p = [0u8, counter, 0x12, 0x34];
        p[0] = crc(data_id, &p);
        p
    }

    #[test]
    fn counter_wraps_from_fourteen_to_zero() {
        let mut tx = E2eSender::default();
        let seq: Vec<u8> = (0..17).map(|_| tx.next_counter()).collect();
        assert_eq!(&seq[13..], &[13, 14, 0, 1]);
    }

    #[test]
    fn receiver_accepts_sequence_and_rejects_faults() {
        let mut rx = E2eReceiver::new(0x1100, 3);
        assert_eq!(rx.check(&protected(0x1100, 14)), E2eCheck::Ok);
        assert_eq!(rx.check(&protected(0x1100, 0)), E2eCheck::Ok);
        assert_eq!(rx.check(&protected(0x1100, 0)), E2eCheck::Repeated);
        assert_eq!(rx.check(&protected(0x1100, 2)), E2eCheck::OkSomeLost { lost: 1 });
        let mut bad = protected(0x1100, 3);
        bad[3] ^= 0x01;
        assert!(matches!(rx.check(&bad), E2eCheck::WrongCrc { .. }));
        // Same bytes under another data ID fail the CRC.
        assert!(matches!(rx.check(&protected(0x1101, 3)), E2eCheck::WrongCrc { .. }));
        assert_eq!(rx.check(&protected(0x1100, 9)), E2eCheck::WrongSequence { expected: 3, received: 9 });
        assert_eq!(rx.check(&protected(0x1100, 10)), E2eCheck::Ok);
        assert_eq!(
            rx.stats,
            E2eStats { accepted: 4, lost: 1, crc_errors: 2, repeated: 1, sequence_errors: 1, implausible: 0 }
        );
        assert_eq!(rx.stats.rejected(), 4);
    }

    #[test]
    fn a_rig_layout_checks_its_own_crc_byte_and_counter_bits() {
        // CRC in the last of 8 bytes, an 8-bit Motorola counter in byte 2.
        let counter = Layout::new(23, 8, ByteOrder::Motorola, false, 8).unwrap();
        let l = E2eLayout { crc_byte: Some(7), counter, counter_max: 255 };
        let frame = |c: u8| {
            let mut p = [0x11, 0x22, c, 0, 0, 0, 0, 0];
            p[7] = crc_except(0x1A0, &p, 7);
            p
        };
        let mut rx = E2eReceiver::with_layout(0x1A0, 2, l);
        assert_eq!(rx.check(&frame(254)), E2eCheck::Ok);
        assert_eq!(rx.check(&frame(255)), E2eCheck::Ok);
        assert_eq!(rx.check(&frame(0)), E2eCheck::Ok, "wraps after 255");
        assert_eq!(rx.check(&frame(0)), E2eCheck::Repeated);
        let mut bad = frame(1);
        bad[0] ^= 1;
        assert!(matches!(rx.check(&bad), E2eCheck::WrongCrc { .. }));
        // A counter alone, no CRC: a one-byte payload is enough.
        let nibble = Layout::new(0, 4, ByteOrder::Intel, false, 1).unwrap();
        let mut rx = E2eReceiver::with_layout(0, 1, E2eLayout { crc_byte: None, counter: nibble, counter_max: 15 });
        assert_eq!(rx.check(&[15]), E2eCheck::Ok);
        assert_eq!(rx.check(&[0]), E2eCheck::Ok);
        assert_eq!(rx.check(&[2]), E2eCheck::WrongSequence { expected: 1, received: 2 });
    }

    #[test]
    fn resync_accepts_any_gap_once_but_never_a_stuck_counter() {
        let mut rx = E2eReceiver::new(0x1100, 2);
        assert!(rx.check(&protected(0x1100, 5)).accepted());
        rx.resync();
        // A stuck sender: the same counter again and again stays rejected.
        for _ in 0..10 {
            assert_eq!(rx.check(&protected(0x1100, 5)), E2eCheck::Repeated);
        }
        rx.resync();
        assert_eq!(rx.check(&protected(0x1100, 5)), E2eCheck::Repeated);
        // A live sender back after a long gap is accepted at once.
        assert_eq!(rx.check(&protected(0x1100, 12)), E2eCheck::OkSomeLost { lost: 6 });
        // Then the normal gap limit applies again.
        assert!(matches!(rx.check(&protected(0x1100, 1)), E2eCheck::WrongSequence { .. }));
    }

    #[test]
    fn a_frame_in_sequence_ends_the_resync() {
        // The sender was only late: its next counter follows the last one.
        // A second sender's frame after that gets the normal gap limit, not
        // the resync's "any gap".
        let mut rx = E2eReceiver::new(0x1100, 3);
        assert!(rx.check(&protected(0x1100, 5)).accepted());
        rx.resync();
        assert_eq!(rx.check(&protected(0x1100, 6)), E2eCheck::Ok);
        assert_eq!(rx.check(&protected(0x1100, 7)), E2eCheck::Ok);
        assert_eq!(rx.check(&protected(0x1100, 3)), E2eCheck::WrongSequence { expected: 8, received: 3 });
    }
}
