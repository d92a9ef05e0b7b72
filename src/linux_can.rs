//! SocketCAN backend of [`CanBus`] (Linux only at run time; it compiles
//! anywhere the socketcan crate does, and only opening a socket fails on a
//! kernel without CAN).
//!
//! - non-blocking raw socket with CAN FD enabled (`CAN_RAW_FD_FRAMES`: it
//!   carries classic and FD frames alike), per-node receive filters, kernel
//!   receive timestamps (`SO_TIMESTAMP`); [`require_fd`] checks that an
//!   interface can carry FD frames at all;
//! - error frames decoded (by class) and counted, never passed to the node;
//! - `ENOBUFS`/`EAGAIN` on write (txqueuelen full): retried a bounded number
//!   of times without sleeping, then the frame is dropped and counted;
//! - an interface that goes down (or away) is survived: the socket is closed
//!   and reopened as soon as the kernel reports a link event (rtnetlink,
//!   [`crate::linux_can_link`]), or else after a short backoff (10 ms
//!   doubling to [`BACKOFF_MAX`], 50 ms), and the events are counted for
//!   the caller to report. Nothing here allocates or formats after `open`:
//!   the receive filter is kept as `setsockopt` bytes, and a failed reopen
//!   is an OS error code (tests/alloc.rs and tests/vcan.rs count it).

use crate::bus::{CanBus, Received};
use crate::can::CanFrame;
use crate::linux_can_link::LinkEvents;
use crate::stats::SocketStats;
use socketcan::{CanAddr, CanAnyFrame, CanDataFrame, CanFdFrame, CanFdSocket, EmbeddedFrame, Socket, SocketOptions};
use std::io;
use std::os::fd::AsRawFd;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// Why a socket could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum SocketCanError {
    /// `socket(AF_CAN)` or bind failed.
    #[error("cannot open CAN interface '{iface}': {source}{hint}")]
    Open {
        /// The interface.
        iface: String,
        /// The OS error.
        source: io::Error,
        /// A hint for the common causes.
        hint: &'static str,
    },
    /// Setting a socket option failed.
    #[error("CAN interface '{iface}': cannot set {what}: {source}")]
    Option {
        /// The interface.
        iface: String,
        /// Which option.
        what: &'static str,
        /// The OS error.
        source: io::Error,
    },
    /// The link is down; the frame was dropped (counted).
    #[error("CAN link is down; frame dropped")]
    Down,
    /// The rig's DBC has CAN FD frames, and the interface carries classic
    /// frames only.
    #[error(
        "CAN interface '{iface}' carries classic frames only (MTU {mtu}), and the rig profile has CAN FD frames: \
         it needs MTU 72 (vcan: `ip link set {iface} mtu 72`, which scripts/vcan.sh does; a real controller: \
         `ip link set {iface} type can bitrate B dbitrate D fd on`)"
    )]
    NoFd {
        /// The interface.
        iface: String,
        /// Its MTU (16 for classic CAN).
        mtu: u32,
    },
}

/// Writes retried this many times after ENOBUFS before the frame is dropped.
pub const TX_RETRIES: u32 = 3;
const BACKOFF_MIN: Duration = Duration::from_millis(10);
/// Longest wait between two reopen attempts while the link stays down: the
/// bound on recovery where no link event arrives (no netlink, or an event
/// lost). A reopen attempt is a handful of system calls, so polling at
/// 20 Hz costs nothing worth saving.
pub const BACKOFF_MAX: Duration = Duration::from_millis(50);

/// A SocketCAN endpoint.
#[derive(Debug)]
pub struct SocketCanBus {
    iface: String,
    /// The receive filter, ready for `setsockopt` ([`filter_bytes`]).
    filter: Vec<u8>,
    sock: Option<CanFdSocket>,
    /// Reopen attempts so far (each one a `socket`, `bind` and options).
    attempts: u64,
    backoff_min: Duration,
    /// The open socket has carried a frame (so losing it is a link-down
    /// event, not another failed reopen while the link stays down).
    worked: bool,
    backoff: Duration,
    retry_at: Option<Instant>,
    /// The kernel's link events, which end a backoff at once.
    links: Option<LinkEvents>,
    /// Counts.
    pub stats: SocketStats,
}

/// The error of a failed `socket`/`bind` on `iface`, with a hint for the
/// common causes (no CAN in the kernel, no such interface, no permission).
pub fn open_error(iface: &str, source: io::Error) -> SocketCanError {
    let hint = match source.raw_os_error() {
        Some(libc::EAFNOSUPPORT) => " (this kernel has no CAN support: use scripts/vcan-run.sh, see docs/vcan.md)",
        Some(libc::ENODEV) => {
            " (no such interface: create it, e.g. scripts/vcan.sh or `ip link set can0 up type can bitrate 1000000`; \
             on a kernel without CAN, run under scripts/vcan-run.sh, see docs/vcan.md)"
        }
        Some(libc::EPERM) | Some(libc::EACCES) => " (permission denied)",
        _ => "",
    };
    SocketCanError::Open { iface: iface.into(), source, hint }
}

/// The receive filter as `setsockopt(CAN_RAW_FILTER)` takes it: each
/// `struct can_filter` (identifier, mask) in native byte order. Built once at
/// open, so that a reopen sets it without allocating (the socketcan crate's
/// `set_filters` collects a `Vec` on every call). No identifiers: one filter
/// that accepts every frame.
fn filter_bytes(ids: &[u32]) -> Vec<u8> {
    // A 29-bit identifier carries CAN_EFF_FLAG (`node::EXTENDED_FLAG`) and
    // is matched in full, flag included.
    let mask = |id: u32| if id & libc::CAN_EFF_FLAG != 0 { libc::CAN_EFF_FLAG | libc::CAN_EFF_MASK } else { 0x7FF };
    let pairs: Vec<(u32, u32)> =
        if ids.is_empty() { vec![(0, 0)] } else { ids.iter().map(|id| (*id, mask(*id))).collect() };
    pairs.iter().flat_map(|(id, mask)| id.to_ne_bytes().into_iter().chain(mask.to_ne_bytes())).collect()
}

/// Opens and sets up a socket on `iface`: the interface index is looked up
/// by name each time (an interface that went away may come back with
/// another index), on the stack, so neither this nor any of its errors
/// allocates (each is an OS error code). A failed option says which
/// (`Some`); a failed `socket` or `bind`, `None`.
fn open_socket(iface: &str, filter: &[u8]) -> Result<CanFdSocket, (Option<&'static str>, io::Error)> {
    let sock = CanAddr::from_iface(iface).and_then(|a| CanFdSocket::open_addr(&a)).map_err(|e| (None, e))?;
    let opt = |what, r: io::Result<()>| r.map_err(|e| (Some(what), e));
    opt("non-blocking mode", sock.set_nonblocking(true))?;
    opt("receive filter", sock.set_socket_option_bytes(libc::SOL_CAN_RAW, libc::CAN_RAW_FILTER, filter))?;
    opt("error filter", sock.set_error_filter_accept_all())?;
    opt("receive timestamps", sock.set_recv_timestamp(true))?;
    // Best effort, and no error: without CAP_NET_ADMIN the kernel caps
    // SO_RCVBUF at net.core.rmem_max, and the default buffer still works;
    // it only holds less of a stall.
    let want = NODE_RCVBUF_BYTES;
    if sock.set_socket_option_int(libc::SOL_SOCKET, libc::SO_RCVBUFFORCE, want).is_err() {
        let _ = sock.set_socket_option_int(libc::SOL_SOCKET, libc::SO_RCVBUF, want);
    }
    Ok(sock)
}

/// The receive buffer a node's socket asks for: 4 MiB, which the kernel
/// doubles for its bookkeeping and fills at about 1 KiB per frame, so about
/// 8,000 frames, 2.5 s of what a node receives at 1 kHz (3 frames a tick).
/// The default (208 KiB, about 70 ms of it) overflowed when the QEMU guest
/// of the CI soak stalled one node's thread for longer, and the oldest
/// frames were lost (docs/reliability.md).
pub const NODE_RCVBUF_BYTES: i32 = 4 << 20;

fn link_gone(e: &io::Error) -> bool {
    matches!(e.raw_os_error(), Some(libc::ENETDOWN) | Some(libc::ENODEV) | Some(libc::ENXIO) | Some(libc::EBADF))
}

impl SocketCanBus {
    /// Opens `iface`, receiving only the standard identifiers in `ids`
    /// (all frames if empty) plus error frames.
    pub fn open(iface: &str, ids: &[u32]) -> Result<Self, SocketCanError> {
        let mut bus = Self::down(iface, ids);
        let sock = open_socket(iface, &bus.filter).map_err(|(what, source)| match what {
            None => open_error(iface, source),
            Some(what) => SocketCanError::Option { iface: iface.into(), what, source },
        })?;
        bus.sock = Some(sock);
        bus.worked = true;
        bus.retry_at = None;
        bus.stats.up = true;
        Ok(bus)
    }

    /// An endpoint on `iface` (receiving as [`Self::open`]) whose link is
    /// down from the start: it opens the socket on a later send or receive,
    /// once the backoff has passed and the interface can be opened.
    pub fn down(iface: &str, ids: &[u32]) -> Self {
        Self {
            iface: iface.into(),
            filter: filter_bytes(ids),
            sock: None,
            attempts: 0,
            backoff_min: BACKOFF_MIN,
            worked: false,
            backoff: BACKOFF_MIN,
            retry_at: Some(Instant::now() + BACKOFF_MIN),
            links: LinkEvents::open(),
            stats: SocketStats::default(),
        }
    }

    /// Sets the first wait before a reopen (it doubles, up to
    /// [`BACKOFF_MAX`], while the link stays down). Zero retries on every send and receive.
    pub fn set_backoff(&mut self, first: Duration) {
        self.backoff_min = first.min(BACKOFF_MAX);
        self.backoff = self.backoff_min;
        if first.is_zero() {
            self.retry_at = None;
        }
    }

    /// How many times the socket was reopened, or tried to be, after a
    /// link-down.
    pub fn reopen_attempts(&self) -> u64 {
        self.attempts
    }

    /// The interface name.
    pub fn iface(&self) -> &str {
        &self.iface
    }

    fn mark_down(&mut self) {
        // Back off further while the link stays down.
        if !self.worked {
            self.backoff = (self.backoff * 2).min(BACKOFF_MAX);
        }
        if self.sock.take().is_some() && self.worked {
            self.stats.link_down_events += 1;
        }
        self.worked = false;
        self.stats.up = false;
        self.retry_at = Some(Instant::now() + self.backoff);
    }

    /// Reopens a closed socket once its backoff has passed, or at once when
    /// the kernel reported a link event since the last attempt.
    fn revive(&mut self) {
        if self.sock.is_some() {
            return;
        }
        let event = self.links.as_mut().is_some_and(LinkEvents::changed);
        if !event && self.retry_at.is_some_and(|t| Instant::now() < t) {
            return;
        }
        self.attempts += 1;
        match open_socket(&self.iface, &self.filter) {
            Ok(s) => {
                // Counted as a reopen once it carries a frame (see `worked`).
                self.sock = Some(s);
                self.stats.up = true;
                self.retry_at = None;
            }
            Err(_) => {
                self.backoff = (self.backoff * 2).min(BACKOFF_MAX);
                self.retry_at = Some(Instant::now() + self.backoff);
            }
        }
    }

    /// The socket carried a frame: a reopen after a link-down has succeeded.
    fn note_worked(&mut self) {
        if !self.worked {
            self.worked = true;
            self.backoff = self.backoff_min;
            if self.stats.link_down_events > self.stats.reopens {
                self.stats.reopens += 1;
            }
        }
    }

    fn count_error(&mut self, bits: u32) {
        self.stats.error_frames += 1;
        for (i, c) in self.stats.error_classes.iter_mut().enumerate() {
            if bits & (1 << i) != 0 {
                *c += 1;
            }
        }
    }
}

fn to_socketcan(frame: &CanFrame) -> Option<CanAnyFrame> {
    if frame.is_fd() {
        let mut fd = CanFdFrame::new(frame.id(), frame.data())?;
        fd.set_brs(frame.is_brs());
        Some(CanAnyFrame::Fd(fd))
    } else {
        CanDataFrame::new(frame.id(), frame.data()).map(CanAnyFrame::Normal)
    }
}

/// The MTU of `iface` from sysfs, when it can be read: 16 for an interface
/// of classic CAN, 72 for one that carries CAN FD.
pub fn mtu(iface: &str) -> Option<u32> {
    // An interface name has no '/' (the kernel refuses one): this stays
    // inside /sys/class/net.
    if iface.contains('/') || iface.is_empty() {
        return None;
    }
    std::fs::read_to_string(format!("/sys/class/net/{iface}/mtu")).ok()?.trim().parse().ok()
}

/// `Ok` when `iface` can carry CAN FD frames (MTU 72), or when its MTU
/// cannot be read (then the first FD write fails and is counted);
/// [`SocketCanError::NoFd`] when it carries classic frames only.
pub fn require_fd(iface: &str) -> Result<(), SocketCanError> {
    match mtu(iface) {
        Some(m) if m < CANFD_MTU => Err(SocketCanError::NoFd { iface: iface.into(), mtu: m }),
        _ => Ok(()),
    }
}

/// `sizeof(struct canfd_frame)`: the MTU of a CAN FD interface.
pub const CANFD_MTU: u32 = 72;

impl CanBus for SocketCanBus {
    type Error = SocketCanError;

    fn counters(&self) -> SocketStats {
        self.stats
    }

    fn send(&mut self, frame: &CanFrame) -> Result<(), Self::Error> {
        self.revive();
        let Some(out) = to_socketcan(frame) else { return Ok(()) };
        let mut tries = 0;
        loop {
            let Some(sock) = self.sock.as_ref() else {
                self.stats.tx_dropped += 1;
                return Err(SocketCanError::Down);
            };
            match sock.write_frame(&out) {
                Ok(()) => {
                    self.stats.tx += 1;
                    self.note_worked();
                    return Ok(());
                }
                Err(e) if e.raw_os_error() == Some(libc::ENOBUFS) || e.kind() == io::ErrorKind::WouldBlock => {
                    if tries >= TX_RETRIES {
                        self.stats.tx_dropped += 1;
                        return Ok(());
                    }
                    tries += 1;
                    self.stats.tx_retries += 1;
                    std::hint::spin_loop();
                }
                Err(e) if link_gone(&e) => {
                    self.mark_down();
                    self.stats.tx_dropped += 1;
                    return Err(SocketCanError::Down);
                }
                Err(_) => {
                    self.stats.tx_dropped += 1;
                    return Ok(());
                }
            }
        }
    }

    fn wait_readable(&mut self, until_ns: u64) -> bool {
        self.sock.as_ref().is_some_and(|sock| crate::rt::wait_readable_until(sock.as_raw_fd(), until_ns))
    }

    fn try_recv(&mut self) -> Result<Option<Received>, Self::Error> {
        self.revive();
        loop {
            let Some(sock) = self.sock.as_ref() else { return Ok(None) };
            match sock.read_frame_with_timestamp() {
                Ok((any @ (CanAnyFrame::Normal(_) | CanAnyFrame::Fd(_)), ts)) => {
                    self.stats.rx += 1;
                    self.note_worked();
                    let frame = match &any {
                        CanAnyFrame::Fd(f) => CanFrame::fd(f.id(), f.data(), f.is_brs()),
                        _ => CanFrame::from_parts(any.id(), any.data()),
                    };
                    let Some(frame) = frame else { continue };
                    let timestamp = ts.duration_since(UNIX_EPOCH).unwrap_or_default();
                    return Ok(Some(Received { frame, timestamp }));
                }
                Ok((CanAnyFrame::Error(e), _)) => self.count_error(e.error_bits()),
                Ok((CanAnyFrame::Remote(_), _)) => {}
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => return Ok(None),
                Err(e) if link_gone(&e) => {
                    self.mark_down();
                    return Ok(None);
                }
                // A frame the kernel delivered without a timestamp, or a
                // transient error: skip it; the node's freshness check sees
                // any lasting loss.
                Err(_) => return Ok(None),
            }
        }
    }
}

/// Wall-clock time as a duration since the Unix epoch, the clock of
/// `SO_TIMESTAMP` receive timestamps.
pub fn wall_clock() -> Duration {
    SystemTime::now().duration_since(UNIX_EPOCH).unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn opening_without_can_support_is_a_clear_error_not_a_panic() {
        // On a kernel without CAN this is EAFNOSUPPORT; with CAN but no such
        // interface, ENODEV. Either way an error that names the interface.
        let err = SocketCanBus::open("nosuchcan9", &[0x100]).unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains("nosuchcan9"), "{msg}");
    }

    #[test]
    fn error_classes_are_counted_by_bit() {
        let mut bus = SocketCanBus::down("x", &[]);
        bus.retry_at = Some(Instant::now() + Duration::from_secs(3600));
        bus.count_error(0x0040 | 0x0020); // bus-off + no-ack
        bus.count_error(0x0004); // controller
        assert_eq!(bus.stats.error_frames, 2);
        assert_eq!(bus.stats.error_classes[6], 1);
        assert_eq!(bus.stats.error_classes[5], 1);
        assert_eq!(bus.stats.error_classes[2], 1);
        // Down link: sends are dropped and counted, never block or panic.
        let f = CanFrame::from_parts(embedded_can::StandardId::new(0x80).unwrap(), &[0; 8]).unwrap();
        assert!(bus.send(&f).is_err());
        assert_eq!(bus.stats.tx_dropped, 1);
        assert_eq!(bus.try_recv().unwrap(), None);
    }
}
