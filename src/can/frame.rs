//! A plain classic CAN frame that implements [`embedded_can::Frame`].

use embedded_can::{Frame, Id};

/// A classic CAN data frame (up to 8 bytes). `Copy`, no allocation: the
/// unit every bus backend moves.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct CanFrame {
    id: Id,
    len: u8,
    data: [u8; 8],
}

impl CanFrame {
    /// A data frame; `None` when `data` is longer than 8 bytes.
    pub fn from_parts(id: impl Into<Id>, data: &[u8]) -> Option<Self> {
        if data.len() > 8 {
            return None;
        }
        let mut buf = [0u8; 8];
        buf[..data.len()].copy_from_slice(data);
        Some(Self { id: id.into(), len: data.len() as u8, data: buf })
    }

    /// The 11-bit identifier as a number, or the 29-bit one.
    pub fn raw_id(&self) -> u32 {
        raw_id(self.id)
    }
}

/// An identifier as a number: the 11-bit one, or the 29-bit one.
pub fn raw_id(id: Id) -> u32 {
    match id {
        Id::Standard(s) => u32::from(s.as_raw()),
        Id::Extended(e) => e.as_raw(),
    }
}

impl core::fmt::Debug for CanFrame {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "{:03X}#", self.raw_id())?;
        for b in self.data() {
            write!(f, "{b:02X}")?;
        }
        Ok(())
    }
}

impl Frame for CanFrame {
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

    fn dlc(&self) -> usize {
        usize::from(self.len)
    }

    fn data(&self) -> &[u8] {
        &self.data[..usize::from(self.len)]
    }
}
