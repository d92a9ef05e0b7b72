//! The bus logger's SocketCAN socket: receive only. Every frame on the
//! interface (classic, FD, remote and error frames) with the kernel's
//! receive timestamp (`SO_TIMESTAMPNS`) and the socket's receive-queue drop
//! counter (`SO_RXQ_OVFL`, a control message on `recvmsg`), on a socket
//! whose receive buffer is raised (`SO_RCVBUFFORCE`, else `SO_RCVBUF`).
//!
//! [`ListenSocket`] has no send method: a logger built on it cannot put a
//! frame on the bus. The control messages are parsed from their bytes in
//! safe code ([`parse_control`]); the one `unsafe` block is the `recvmsg`
//! call.

use crate::linux_can::{open_error, SocketCanError};
use crate::log::LogFrame;
use socketcan::{CanFdSocket, Socket, SocketOptions};
use std::io;
use std::os::fd::AsRawFd;
use std::time::Duration;

const CAN_EFF_FLAG: u32 = 0x8000_0000;
const CAN_RTR_FLAG: u32 = 0x4000_0000;
const CAN_ERR_FLAG: u32 = 0x2000_0000;
const CAN_EFF_MASK: u32 = 0x1FFF_FFFF;
const CAN_SFF_MASK: u32 = 0x7FF;
/// `sizeof(struct can_frame)`.
const CAN_MTU: usize = 16;
/// `sizeof(struct canfd_frame)`.
const CANFD_MTU: usize = 72;
const CANFD_BRS: u8 = 0x01;
const CANFD_ESI: u8 = 0x02;
/// How long one blocking receive waits before it returns `None`.
pub const RECV_TIMEOUT: Duration = Duration::from_millis(100);

/// Room for the timestamp and drop-count control messages (and more).
#[repr(C, align(8))]
struct Control([u8; 256]);

/// What the control messages of one `recvmsg` said.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ControlData {
    /// `SCM_TIMESTAMPNS`: the kernel's receive time, since the Unix epoch.
    pub timestamp: Option<Duration>,
    /// `SO_RXQ_OVFL`: frames this socket has dropped so far (the kernel
    /// sends it only once it is non-zero).
    pub drops: Option<u32>,
}

fn align(len: usize) -> usize {
    let a = std::mem::size_of::<usize>();
    len.div_ceil(a) * a
}

fn ne_u32(b: &[u8]) -> Option<u32> {
    Some(u32::from_ne_bytes(b.get(..4)?.try_into().ok()?))
}

fn ne_i64(b: &[u8]) -> Option<i64> {
    Some(i64::from_ne_bytes(b.get(..8)?.try_into().ok()?))
}

/// Parses the control messages `recvmsg` wrote (Linux `cmsghdr`s: length,
/// level, type, then the data at the aligned header size) without
/// pointers; unknown or short messages are skipped.
pub fn parse_control(ctrl: &[u8]) -> ControlData {
    let word = std::mem::size_of::<usize>();
    let header = align(word + 8);
    let mut out = ControlData::default();
    let mut at = 0;
    while at + header <= ctrl.len() {
        let len_bytes = &ctrl[at..at + word];
        let len = if word == 8 {
            u64::from_ne_bytes(len_bytes.try_into().unwrap_or([0; 8])) as usize
        } else {
            ne_u32(len_bytes).unwrap_or(0) as usize
        };
        // `len` is as the buffer says: compared with what is left, so that
        // a length near usize::MAX cannot wrap `at + len` past the check.
        if len < header || len > ctrl.len() - at {
            break;
        }
        let level = ne_u32(&ctrl[at + word..]).unwrap_or(0) as i32;
        let kind = ne_u32(&ctrl[at + word + 4..]).unwrap_or(0) as i32;
        let data = &ctrl[at + header..at + len];
        match (level, kind) {
            (libc::SOL_SOCKET, libc::SO_TIMESTAMPNS) => {
                if let (Some(s), Some(ns)) = (ne_i64(data), data.get(8..).and_then(ne_i64)) {
                    let secs = u64::try_from(s).unwrap_or(0);
                    let nanos = u32::try_from(ns).unwrap_or(0).min(999_999_999);
                    out.timestamp = Some(Duration::new(secs, nanos));
                }
            }
            (libc::SOL_SOCKET, libc::SO_RXQ_OVFL) => out.drops = ne_u32(data).or(out.drops),
            _ => {}
        }
        at += align(len);
    }
    out
}

/// The record of one `struct can_frame` (`CAN_MTU` bytes) or `struct
/// canfd_frame` (`CANFD_MTU` bytes) as the kernel delivers it; `None` for
/// any other length or an inconsistent frame.
pub fn frame_from_bytes(bytes: &[u8], timestamp: Duration) -> Option<LogFrame> {
    let can_id = ne_u32(bytes)?;
    let len = usize::from(*bytes.get(4)?);
    let extended = can_id & CAN_EFF_FLAG != 0;
    let id = can_id & if extended { CAN_EFF_MASK } else { CAN_SFF_MASK };
    let data = bytes.get(8..)?;
    match bytes.len() {
        CAN_MTU if can_id & CAN_ERR_FLAG != 0 => {
            let detail: [u8; 8] = data.get(..8)?.try_into().ok()?;
            Some(LogFrame::error_frame(timestamp, can_id & CAN_EFF_MASK, detail))
        }
        CAN_MTU if can_id & CAN_RTR_FLAG != 0 => LogFrame::remote_frame(timestamp, id, extended, len.min(8) as u8).ok(),
        CAN_MTU => LogFrame::data_frame(timestamp, id, extended, data.get(..len.min(8))?).ok(),
        CANFD_MTU => {
            let flags = bytes[5];
            let (brs, esi) = (flags & CANFD_BRS != 0, flags & CANFD_ESI != 0);
            LogFrame::fd_frame(timestamp, id, extended, data.get(..len)?, brs, esi).ok()
        }
        _ => None,
    }
}

/// A receive-only raw CAN socket on one interface; see the [module](self) docs.
#[derive(Debug)]
pub struct ListenSocket {
    sock: CanFdSocket,
    iface: String,
    drops: u32,
    rcvbuf_bytes: usize,
    malformed: u64,
}

fn option(iface: &str, what: &'static str, r: io::Result<()>) -> Result<(), SocketCanError> {
    r.map_err(|source| SocketCanError::Option { iface: iface.into(), what, source })
}

impl ListenSocket {
    /// Opens `iface` for every frame, error frames included, asking for a
    /// receive buffer of `rcvbuf_bytes` (the kernel doubles it for its
    /// bookkeeping; without `CAP_NET_ADMIN` it is capped at
    /// `net.core.rmem_max`, see [`ListenSocket::rcvbuf_bytes`]).
    pub fn open(iface: &str, rcvbuf_bytes: usize) -> Result<Self, SocketCanError> {
        let sock = CanFdSocket::open(iface).map_err(|e| open_error(iface, e))?;
        option(iface, "receive filter", sock.set_filter_accept_all())?;
        option(iface, "error filter", sock.set_error_filter_accept_all())?;
        option(iface, "receive timestamps", sock.set_recv_timestamp(true))?;
        option(iface, "drop counter", sock.set_socket_option_int(libc::SOL_SOCKET, libc::SO_RXQ_OVFL, 1))?;
        option(iface, "receive timeout", sock.set_read_timeout(RECV_TIMEOUT))?;
        let want = i32::try_from(rcvbuf_bytes).unwrap_or(i32::MAX / 2);
        if sock.set_socket_option_int(libc::SOL_SOCKET, libc::SO_RCVBUFFORCE, want).is_err() {
            option(iface, "receive buffer", sock.set_socket_option_int(libc::SOL_SOCKET, libc::SO_RCVBUF, want))?;
        }
        let got = sock.get_socket_option_int(libc::SOL_SOCKET, libc::SO_RCVBUF).unwrap_or(0);
        let rcvbuf_bytes = usize::try_from(got).unwrap_or(0);
        Ok(Self { sock, iface: iface.into(), drops: 0, rcvbuf_bytes, malformed: 0 })
    }

    /// The interface.
    pub fn iface(&self) -> &str {
        &self.iface
    }

    /// The receive buffer the kernel granted (`SO_RCVBUF`, its doubled value).
    pub fn rcvbuf_bytes(&self) -> usize {
        self.rcvbuf_bytes
    }

    /// Frames the kernel dropped because this socket's receive queue was
    /// full: the largest `SO_RXQ_OVFL` count seen, or the socket's own
    /// count (`SO_MEMINFO`) if that is larger (drops after the last frame).
    pub fn dropped(&self) -> u64 {
        let mut info = [0u8; 4 * 9];
        let meminfo = match self.sock.get_socket_option_bytes(libc::SOL_SOCKET, libc::SO_MEMINFO, &mut info) {
            Ok(n) if n >= 4 * 9 => ne_u32(&info[4 * libc::SK_MEMINFO_DROPS as usize..]).unwrap_or(0),
            _ => 0,
        };
        u64::from(self.drops.max(meminfo))
    }

    /// Records of a length or layout the kernel should never deliver, skipped.
    pub fn malformed(&self) -> u64 {
        self.malformed
    }

    /// The next frame: waits up to [`RECV_TIMEOUT`] when `wait`, else
    /// returns at once; `None` when there was none (or a signal came).
    pub fn recv(&mut self, wait: bool) -> io::Result<Option<LogFrame>> {
        let mut frame = [0u8; CANFD_MTU];
        let mut ctrl = Control([0; 256]);
        let mut iov = libc::iovec { iov_base: frame.as_mut_ptr().cast(), iov_len: frame.len() };
        // SAFETY: msghdr is plain data, for which all zeroes is a valid
        // (empty) value; the fields the kernel reads are set below to
        // buffers that live until recvmsg returns, with their true lengths.
        let (n, ctrl_len) = unsafe {
            let mut msg: libc::msghdr = std::mem::zeroed();
            msg.msg_iov = &mut iov;
            msg.msg_iovlen = 1;
            msg.msg_control = ctrl.0.as_mut_ptr().cast();
            msg.msg_controllen = ctrl.0.len() as _;
            let flags = if wait { 0 } else { libc::MSG_DONTWAIT };
            let n = libc::recvmsg(self.sock.as_raw_fd(), &mut msg, flags);
            (n, msg.msg_controllen as usize)
        };
        if n < 0 {
            let e = io::Error::last_os_error();
            return match e.kind() {
                io::ErrorKind::WouldBlock | io::ErrorKind::Interrupted => Ok(None),
                _ => Err(e),
            };
        }
        let c = parse_control(&ctrl.0[..ctrl_len.min(ctrl.0.len())]);
        if let Some(d) = c.drops {
            self.drops = self.drops.max(d);
        }
        let timestamp = c.timestamp.unwrap_or_else(crate::linux_can::wall_clock);
        let len = usize::try_from(n).unwrap_or(0).min(frame.len());
        match frame_from_bytes(&frame[..len], timestamp) {
            Some(f) => Ok(Some(f)),
            None => {
                self.malformed += 1;
                Ok(None)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::log::FrameKind;

    fn cmsg(level: i32, kind: i32, data: &[u8]) -> Vec<u8> {
        let header = align(std::mem::size_of::<usize>() + 8);
        let len = header + data.len();
        let mut v = Vec::new();
        v.extend_from_slice(&len.to_ne_bytes());
        v.extend_from_slice(&level.to_ne_bytes());
        v.extend_from_slice(&kind.to_ne_bytes());
        v.resize(header, 0);
        v.extend_from_slice(data);
        v.resize(align(len), 0);
        v
    }

    #[test]
    fn control_messages_give_the_timestamp_and_the_drop_count() {
        let mut ts = Vec::new();
        ts.extend_from_slice(&1_700_000_000i64.to_ne_bytes());
        ts.extend_from_slice(&123_456_789i64.to_ne_bytes());
        let mut buf = cmsg(libc::SOL_SOCKET, libc::SO_TIMESTAMPNS, &ts);
        buf.extend(cmsg(libc::SOL_SOCKET, libc::SO_RXQ_OVFL, &7u32.to_ne_bytes()));
        buf.extend(cmsg(libc::SOL_CAN_RAW, 99, &[1, 2, 3]));
        let c = parse_control(&buf);
        assert_eq!(c.timestamp, Some(Duration::new(1_700_000_000, 123_456_789)));
        assert_eq!(c.drops, Some(7));
        // Cut anywhere: never a panic; the messages before the cut survive.
        let first = cmsg(libc::SOL_SOCKET, libc::SO_TIMESTAMPNS, &ts).len();
        for cut in 0..buf.len() {
            let c = parse_control(&buf[..cut]);
            assert_eq!(c.timestamp.is_some(), cut >= first, "{cut}");
        }
        assert_eq!(parse_control(&[0xFF; 40]), ControlData::default());
    }

    #[test]
    fn kernel_frames_become_log_records() {
        let t = Duration::from_millis(3);
        let mut classic = [0u8; CAN_MTU];
        classic[..4].copy_from_slice(&0x123u32.to_ne_bytes());
        classic[4] = 3;
        classic[8..11].copy_from_slice(&[1, 2, 3]);
        let f = frame_from_bytes(&classic, t).unwrap();
        assert_eq!((f.id, f.extended, f.kind, f.data()), (0x123, false, FrameKind::Data, &[1u8, 2, 3][..]));

        classic[..4].copy_from_slice(&(0x1ABC_DEF0 | CAN_EFF_FLAG | CAN_RTR_FLAG).to_ne_bytes());
        let f = frame_from_bytes(&classic, t).unwrap();
        assert_eq!((f.id, f.extended, f.kind, f.len()), (0x1ABC_DEF0, true, FrameKind::Remote, 3));

        classic[..4].copy_from_slice(&(CAN_ERR_FLAG | 0x04).to_ne_bytes());
        let f = frame_from_bytes(&classic, t).unwrap();
        assert_eq!((f.id, f.kind, f.len()), (0x04, FrameKind::Error, 8));

        let mut fd = [0u8; CANFD_MTU];
        fd[..4].copy_from_slice(&0x100u32.to_ne_bytes());
        fd[4] = 12;
        fd[5] = CANFD_BRS;
        let f = frame_from_bytes(&fd, t).unwrap();
        assert_eq!((f.fd, f.brs, f.esi, f.len()), (true, true, false, 12));
        fd[4] = 9; // not an FD length
        assert!(frame_from_bytes(&fd, t).is_none());
        assert!(frame_from_bytes(&fd[..20], t).is_none());
        assert!(frame_from_bytes(&[], t).is_none());
    }

    #[test]
    fn opening_a_missing_interface_is_an_error_naming_it() {
        let e = ListenSocket::open("nosuchcan7", 1 << 20).unwrap_err();
        assert!(e.to_string().contains("nosuchcan7"), "{e}");
    }
}
