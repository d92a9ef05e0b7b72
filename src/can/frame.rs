//! A plain CAN frame, classic or CAN FD, that implements
//! [`embedded_can::Frame`].

use embedded_can::{Frame, Id};

/// Largest payload of a frame: 64 bytes (CAN FD; classic CAN carries 8).
pub const MAX_DATA: usize = 64;

/// The payload lengths a CAN FD frame can have (ISO 11898-1:2015); the
/// first nine are also classic CAN's.
pub const FD_LENGTHS: [usize; 16] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64];

/// A data frame: classic (up to 8 bytes) or CAN FD (one of [`FD_LENGTHS`],
/// up to 64). `Copy`, no allocation: the unit every bus backend moves.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct CanFrame {
    id: Id,
    len: u8,
    /// A CAN FD frame (FDF set).
    fd: bool,
    /// CAN FD bit-rate switch: the data phase at the data bit rate.
    brs: bool,
    data: [u8; MAX_DATA],
}

impl CanFrame {
    /// A classic data frame; `None` when `data` is longer than 8 bytes.
    pub fn from_parts(id: impl Into<Id>, data: &[u8]) -> Option<Self> {
        if data.len() > 8 {
            return None;
        }
        Self::build(id.into(), data, false, false)
    }

    /// A CAN FD data frame, with the bit-rate switch when `brs`; `None` when
    /// the length of `data` is not one of [`FD_LENGTHS`].
    pub fn fd(id: impl Into<Id>, data: &[u8], brs: bool) -> Option<Self> {
        if !FD_LENGTHS.contains(&data.len()) {
            return None;
        }
        Self::build(id.into(), data, true, brs)
    }

    fn build(id: Id, data: &[u8], fd: bool, brs: bool) -> Option<Self> {
        let mut buf = [0u8; MAX_DATA];
        buf.get_mut(..data.len())?.copy_from_slice(data);
        // At most 64 bytes (checked by the callers), so the length fits a u8.
        Some(Self { id, len: data.len() as u8, fd, brs, data: buf })
    }

    /// The 11-bit identifier as a number, or the 29-bit one.
    pub fn raw_id(&self) -> u32 {
        raw_id(self.id)
    }

    /// A CAN FD frame.
    pub fn is_fd(&self) -> bool {
        self.fd
    }

    /// A CAN FD frame with the bit-rate switch (always false for classic).
    pub fn is_brs(&self) -> bool {
        self.brs
    }
}

/// An identifier as a number: the 11-bit one, or the 29-bit one.
pub fn raw_id(id: Id) -> u32 {
    match id {
        Id::Standard(s) => u32::from(s.as_raw()),
        Id::Extended(e) => e.as_raw(),
    }
}

/// candump's notation: `123#11223344`, and `123##511223344` for CAN FD
/// (`##`, then the flags nibble: FDF 4, BRS 1).
impl core::fmt::Debug for CanFrame {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self.id {
            Id::Standard(_) => write!(f, "{:03X}#", self.raw_id())?,
            Id::Extended(_) => write!(f, "{:08X}#", self.raw_id())?,
        }
        if self.fd {
            write!(f, "#{:X}", 4 | u8::from(self.brs))?;
        }
        for b in self.data() {
            write!(f, "{b:02X}")?;
        }
        Ok(())
    }
}

impl Frame for CanFrame {
    /// A classic frame ([`CanFrame::from_parts`]); CAN FD frames come from
    /// [`CanFrame::fd`].
    fn new(id: impl Into<Id>, data: &[u8]) -> Option<Self> {
        Self::from_parts(id, data)
    }

    /// Remote frames are not used by this message set.
    fn new_remote(_id: impl Into<Id>, _dlc: usize) -> Option<Self> {
        None
    }

    fn is_extended(&self) -> bool {
        matches!(self.id, Id::Extended(_))
    }

    fn is_remote_frame(&self) -> bool {
        false
    }

    fn id(&self) -> Id {
        self.id
    }

    /// The payload length in bytes (for CAN FD not the 4-bit code: 12 to
    /// 64 bytes have codes 9 to 15).
    fn dlc(&self) -> usize {
        usize::from(self.len)
    }

    fn data(&self) -> &[u8] {
        &self.data[..usize::from(self.len)]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use embedded_can::{ExtendedId, StandardId};

    #[test]
    fn classic_and_fd_frames_keep_their_length_and_kind() {
        let id = StandardId::new(0x123).unwrap();
        assert!(CanFrame::from_parts(id, &[0; 9]).is_none(), "classic frames carry 8 bytes at most");
        let c = CanFrame::from_parts(id, &[1, 2]).unwrap();
        assert!(!c.is_fd() && !c.is_brs());
        assert_eq!(format!("{c:?}"), "123#0102");
        let fd = CanFrame::fd(id, &[0xAB; 12], true).unwrap();
        assert!(fd.is_fd() && fd.is_brs());
        assert_eq!((fd.dlc(), fd.data()), (12, &[0xAB; 12][..]));
        assert_eq!(format!("{fd:?}"), format!("123##5{}", "AB".repeat(12)));
        // 9 to 11 bytes, and anything above 64, are no FD length.
        assert!(CanFrame::fd(id, &[0; 9], false).is_none());
        assert!(CanFrame::fd(id, &[0; 65], false).is_none());
        let big = CanFrame::fd(ExtendedId::new(0x1ABC_DEF0).unwrap(), &[7; 64], false).unwrap();
        assert_eq!((big.raw_id(), big.data().len(), big.is_extended()), (0x1ABC_DEF0, 64, true));
        // An 8-byte FD frame is not the classic one of the same bytes.
        assert_ne!(CanFrame::fd(id, &[1, 2], false).unwrap(), c);
    }
}
