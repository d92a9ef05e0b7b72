//! Link events from the kernel (rtnetlink, `RTMGRP_LINK`), so that a
//! SocketCAN endpoint whose link went down reopens as soon as any interface
//! changes state, instead of waiting out its backoff.
//!
//! A non-blocking `NETLINK_ROUTE` socket subscribed to the link group: the
//! kernel queues an `RTM_NEWLINK` message on it when `ip link set up` (or a
//! driver) changes an interface's flags, before the command returns. The
//! endpoint only needs to know that *something* changed (it then tries to
//! reopen, which is cheap and tells it whether its own link is back), so
//! the messages are read into a stack buffer and not parsed. Nothing here
//! allocates after [`LinkEvents::open`].

use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};

/// A subscription to the kernel's link events.
#[derive(Debug)]
pub struct LinkEvents {
    fd: OwnedFd,
}

impl LinkEvents {
    /// Subscribes; `None` where netlink is unavailable (the endpoint then
    /// relies on its backoff alone).
    pub fn open() -> Option<Self> {
        // SAFETY: plain socket(2) call with constant arguments; the result
        // is checked before use.
        let raw = unsafe {
            libc::socket(
                libc::AF_NETLINK,
                libc::SOCK_RAW | libc::SOCK_NONBLOCK | libc::SOCK_CLOEXEC,
                libc::NETLINK_ROUTE,
            )
        };
        if raw < 0 {
            return None;
        }
        // SAFETY: `raw` is a socket we just created and own; OwnedFd closes
        // it exactly once.
        let fd = unsafe { OwnedFd::from_raw_fd(raw) };
        // SAFETY: sockaddr_nl is plain old data; all-zero is a valid value.
        let mut addr: libc::sockaddr_nl = unsafe { std::mem::zeroed() };
        addr.nl_family = libc::AF_NETLINK as libc::sa_family_t;
        addr.nl_groups = libc::RTMGRP_LINK as u32;
        // SAFETY: `addr` is a valid sockaddr_nl that outlives the call, and
        // the length passed is its size.
        let rc = unsafe {
            libc::bind(
                fd.as_raw_fd(),
                (&addr as *const libc::sockaddr_nl).cast::<libc::sockaddr>(),
                std::mem::size_of::<libc::sockaddr_nl>() as libc::socklen_t,
            )
        };
        (rc == 0).then_some(Self { fd })
    }

    /// Whether any link event arrived since the last call (drains them all;
    /// a full socket buffer, `ENOBUFS`, also counts as "something changed").
    pub fn changed(&mut self) -> bool {
        let mut buf = [0u8; 4096];
        let mut any = false;
        // Bounded: the socket buffer holds a finite number of messages, and
        // a burst beyond 64 reads is left for the next call.
        for _ in 0..64 {
            // SAFETY: `buf` is a valid writable buffer of the length passed,
            // and `fd` is an open socket.
            let n = unsafe { libc::recv(self.fd.as_raw_fd(), buf.as_mut_ptr().cast(), buf.len(), libc::MSG_DONTWAIT) };
            if n > 0 {
                any = true;
                continue;
            }
            if n < 0 && std::io::Error::last_os_error().raw_os_error() == Some(libc::ENOBUFS) {
                any = true;
                continue;
            }
            break;
        }
        any
    }
}
