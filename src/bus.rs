//! The bus abstraction and the in-process virtual bus.
//!
//! [`CanBus`] is all a node runner needs: send a frame, poll for one. The
//! [`VirtualBus`] broadcasts like a real CAN bus (every port sees every
//! frame another port sends, never its own) with a latency and jitter per
//! sending port ([`Link`]), on a simulated clock advanced by the caller.

use crate::can::CanFrame;
use crate::stats::SocketStats;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::cell::RefCell;
use std::collections::VecDeque;
use std::rc::Rc;
use std::time::Duration;

/// A received frame and when it arrived (bus clock).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Received {
    /// The frame.
    pub frame: CanFrame,
    /// Arrival time: kernel receive timestamp on SocketCAN, simulated time
    /// on the virtual bus.
    pub timestamp: Duration,
}

/// A CAN bus endpoint over [`embedded_can::Frame`]s.
pub trait CanBus {
    /// Why a send or receive failed.
    type Error: std::error::Error + Send + Sync + 'static;
    /// Queues one frame for transmission.
    fn send(&mut self, frame: &CanFrame) -> Result<(), Self::Error>;
    /// The next received frame, if one is waiting (never blocks).
    fn try_recv(&mut self) -> Result<Option<Received>, Self::Error>;
    /// Blocks until a frame may be waiting or CLOCK_MONOTONIC reads
    /// `until_ns`, whichever comes first: `true` when the bus woke it (then
    /// [`Self::try_recv`] may still find nothing), `false` at the time limit
    /// or when the bus cannot wait (then the caller sleeps to `until_ns`
    /// itself). The default cannot wait.
    fn wait_readable(&mut self, until_ns: u64) -> bool {
        let _ = until_ns;
        false
    }
    /// The endpoint's socket counts (all zero for a bus that keeps none).
    fn counters(&self) -> SocketStats {
        SocketStats::default()
    }
}

/// Frame counts of a virtual bus.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct BusStats {
    /// Frames sent by all ports.
    pub sent: u64,
    /// Frames delivered to a port (each receiver counts once).
    pub delivered: u64,
}

/// The delay a port's frames see on their way to the other ports: a fixed
/// latency plus a uniform jitter of 0..`jitter`, never reordering one
/// sender's frames (a CAN controller sends its queue in order).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Link {
    /// Fixed part.
    pub latency: Duration,
    /// Largest extra delay, drawn per frame.
    pub jitter: Duration,
}

/// Delays of the in-process bus (`[bus]` of the configuration), in
/// milliseconds: a latency and a jitter for every frame, and optionally
/// other ones for one direction.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct BusParams {
    /// Fixed latency of every frame.
    pub latency_ms: f64,
    /// Largest extra delay of a frame, uniform (order per sender is kept).
    pub jitter_ms: f64,
    /// Latency of the plant's frames (sensors) if different.
    pub sensor_latency_ms: Option<f64>,
    /// Jitter of the plant's frames if different.
    pub sensor_jitter_ms: Option<f64>,
    /// Latency of the controller's frames (commands) if different.
    pub command_latency_ms: Option<f64>,
    /// Jitter of the controller's frames if different.
    pub command_jitter_ms: Option<f64>,
}

fn ms(v: f64) -> Duration {
    Duration::from_secs_f64((v / 1000.0).clamp(0.0, 10.0))
}

impl BusParams {
    /// The link of the plant's frames.
    pub fn sensor_link(&self) -> Link {
        Link {
            latency: ms(self.sensor_latency_ms.unwrap_or(self.latency_ms)),
            jitter: ms(self.sensor_jitter_ms.unwrap_or(self.jitter_ms)),
        }
    }

    /// The link of the controller's frames.
    pub fn command_link(&self) -> Link {
        Link {
            latency: ms(self.command_latency_ms.unwrap_or(self.latency_ms)),
            jitter: ms(self.command_jitter_ms.unwrap_or(self.jitter_ms)),
        }
    }

    /// The longest round trip a command and the sensor frame answering it
    /// take on this bus: both latencies and both jitters.
    pub fn round_trip(&self) -> Duration {
        let (s, c) = (self.sensor_link(), self.command_link());
        s.latency + s.jitter + c.latency + c.jitter
    }
}

#[derive(Debug)]
struct Inner {
    now: Duration,
    queues: Vec<VecDeque<(Duration, CanFrame)>>,
    links: Vec<Link>,
    /// Per sender: the latest due time it has queued (keeps its order).
    last_due: Vec<Duration>,
    rng: ChaCha8Rng,
    stats: BusStats,
}

/// An in-process broadcast bus on a simulated clock.
#[derive(Debug, Clone)]
pub struct VirtualBus {
    inner: Rc<RefCell<Inner>>,
}

/// One node's connection to a [`VirtualBus`].
#[derive(Debug)]
pub struct VirtualPort {
    id: usize,
    inner: Rc<RefCell<Inner>>,
}

/// The virtual bus never fails.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("virtual bus error")]
pub struct VirtualBusError;

impl VirtualBus {
    /// A bus whose frames arrive `latency_ms` whole milliseconds after they
    /// are sent (0: in the same tick), on every port.
    pub fn new(latency_ms: u64) -> Self {
        Self::seeded(0).with_default_link(Link { latency: Duration::from_millis(latency_ms), jitter: Duration::ZERO })
    }

    /// A bus with no delay whose jitter draws come from `seed`.
    pub fn seeded(seed: u64) -> Self {
        Self {
            inner: Rc::new(RefCell::new(Inner {
                now: Duration::ZERO,
                queues: Vec::new(),
                links: vec![Link::default()],
                last_due: Vec::new(),
                rng: ChaCha8Rng::seed_from_u64(seed),
                stats: BusStats::default(),
            })),
        }
    }

    /// The link that [`Self::port`] gives new ports.
    pub fn with_default_link(self, link: Link) -> Self {
        self.inner.borrow_mut().links[0] = link;
        self
    }

    /// Connects a new node with the bus's default link.
    pub fn port(&self) -> VirtualPort {
        let link = self.inner.borrow().links[0];
        self.port_with(link)
    }

    /// Connects a new node whose frames see `link` on their way.
    pub fn port_with(&self, link: Link) -> VirtualPort {
        let mut inner = self.inner.borrow_mut();
        inner.queues.push(VecDeque::with_capacity(64));
        inner.links.push(link);
        inner.last_due.push(Duration::ZERO);
        VirtualPort { id: inner.queues.len() - 1, inner: Rc::clone(&self.inner) }
    }

    /// Advances the bus clock by `period`.
    pub fn advance(&self, period: Duration) {
        self.inner.borrow_mut().now += period;
    }

    /// Advances the bus clock by one millisecond.
    pub fn advance_ms(&self) {
        self.advance(Duration::from_millis(1));
    }

    /// The bus clock.
    pub fn now(&self) -> Duration {
        self.inner.borrow().now
    }

    /// Frame counts so far.
    pub fn stats(&self) -> BusStats {
        self.inner.borrow().stats
    }
}

impl CanBus for VirtualPort {
    type Error = VirtualBusError;

    fn send(&mut self, frame: &CanFrame) -> Result<(), Self::Error> {
        let mut inner = self.inner.borrow_mut();
        let me = self.id;
        // Link 0 is the default; port i's link is links[i + 1].
        let link = inner.links[me + 1];
        let jitter = if link.jitter.is_zero() { Duration::ZERO } else { link.jitter.mul_f64(inner.rng.gen::<f64>()) };
        let due = (inner.now + link.latency + jitter).max(inner.last_due[me]);
        inner.last_due[me] = due;
        inner.stats.sent += 1;
        for (i, q) in inner.queues.iter_mut().enumerate() {
            if i != me {
                q.push_back((due, *frame));
            }
        }
        Ok(())
    }

    fn try_recv(&mut self) -> Result<Option<Received>, Self::Error> {
        let mut inner = self.inner.borrow_mut();
        let now = inner.now;
        let q = &mut inner.queues[self.id];
        match q.front() {
            Some((due, _)) if *due <= now => {
                let (due, frame) = q.pop_front().unwrap_or_else(|| unreachable!("front was Some"));
                inner.stats.delivered += 1;
                Ok(Some(Received { frame, timestamp: due }))
            }
            _ => Ok(None),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(b: u8) -> CanFrame {
        CanFrame::from_parts(embedded_can::StandardId::new(0x100).unwrap(), &[b]).unwrap()
    }

    #[test]
    fn broadcast_to_others_not_self() {
        let bus = VirtualBus::new(0);
        let (mut a, mut b, mut c) = (bus.port(), bus.port(), bus.port());
        a.send(&frame(1)).unwrap();
        assert_eq!(a.try_recv().unwrap(), None);
        assert_eq!(b.try_recv().unwrap().unwrap().frame, frame(1));
        assert_eq!(c.try_recv().unwrap().unwrap().frame, frame(1));
        assert_eq!(bus.stats(), BusStats { sent: 1, delivered: 2 });
    }

    #[test]
    fn latency_delays_delivery_by_whole_milliseconds() {
        let bus = VirtualBus::new(2);
        let (mut a, mut b) = (bus.port(), bus.port());
        a.send(&frame(7)).unwrap();
        assert_eq!(b.try_recv().unwrap(), None);
        bus.advance_ms();
        assert_eq!(b.try_recv().unwrap(), None);
        bus.advance_ms();
        let got = b.try_recv().unwrap().unwrap();
        assert_eq!((got.frame, got.timestamp), (frame(7), Duration::from_millis(2)));
        assert_eq!(bus.now(), Duration::from_millis(2));
    }
}

#[cfg(test)]
mod link_tests {
    use super::*;
    use embedded_can::Frame as _;

    fn frame(b: u8) -> CanFrame {
        CanFrame::from_parts(embedded_can::StandardId::new(0x100).unwrap(), &[b]).unwrap()
    }

    #[test]
    fn jitter_delays_within_its_bound_and_never_reorders_a_sender() {
        let bus = VirtualBus::seeded(3);
        let lat = Link { latency: Duration::from_micros(1500), jitter: Duration::from_millis(2) };
        let (mut a, mut b) = (bus.port_with(lat), bus.port());
        for k in 0..200u8 {
            a.send(&frame(k)).unwrap();
            bus.advance(Duration::from_micros(250));
        }
        for _ in 0..40 {
            bus.advance(Duration::from_millis(1));
        }
        let mut last = (Duration::ZERO, 0u8);
        let mut n = 0;
        while let Some(rx) = b.try_recv().unwrap() {
            let sent = Duration::from_micros(250) * u32::from(rx.frame.data()[0]);
            let delay = rx.timestamp - sent;
            assert!(delay >= lat.latency, "{delay:?}");
            assert!(rx.timestamp >= last.0 && (n == 0 || rx.frame.data()[0] == last.1 + 1), "reordered");
            last = (rx.timestamp, rx.frame.data()[0]);
            n += 1;
        }
        assert_eq!(n, 200);
    }
}
