#![allow(clippy::unwrap_used)] // test helpers: a failed unwrap is a failed test
//! The real-time tick allocates nothing (issue 11, item 2).
//!
//! A counting global allocator counts what this test's thread allocates
//! while it runs both nodes through `hil::runner::run_tick`, the body of
//! the real-time threads' loop (drain the bus into the node, tick, send the
//! outbox, push the latency sample and snapshot to the monitor's rings),
//! without the sleep. The socket backend's own path is here too where it
//! can run without CAN (a link that stays down, retried on every tick); over
//! vcan, tests/vcan.rs runs the same count on real sockets.

#[path = "common/counting_alloc.rs"]
mod counting_alloc;
#[path = "common/driven.rs"]
mod driven;

use abs_hil::bus::VirtualBus;
use abs_hil::linux_can::SocketCanBus;
use abs_hil::time::PERIOD_1KHZ;
use counting_alloc::{allocations, Counting};
use driven::{nodes, run, Driven, TICKS, WARM_UP};
use std::time::Duration;

#[global_allocator]
static ALLOC: Counting = Counting;

#[test]
fn both_nodes_tick_10000_times_on_the_virtual_bus_without_allocating() {
    let (plant, ctrl) = nodes();
    let bus = VirtualBus::new(0);
    let mut plant = Driven::new(plant, bus.port());
    let mut ctrl = Driven::new(ctrl, bus.port());
    let advance = |_| bus.advance(PERIOD_1KHZ);
    run(&mut plant, &mut ctrl, 0..WARM_UP, advance);
    // The monitor drains its rings every 250 ms; they hold 16 s, so the
    // counted ticks never find them full.
    assert!(plant.drain() + ctrl.drain() > 0);
    let (n, ()) = allocations(|| run(&mut plant, &mut ctrl, WARM_UP..WARM_UP + TICKS, advance));
    assert_eq!(n, 0, "{n} allocations in {TICKS} ticks of both nodes");
    assert!(ctrl.drain() > 0, "no latency samples or snapshots");
    // The ticks did the work: a whole stop, every tick recorded.
    let trace_len = plant.node.trace.samples.len();
    assert!(plant.node.node.truth().stopped, "the stop did not end in {} ticks", WARM_UP + TICKS);
    assert_eq!(trace_len as u64, WARM_UP + TICKS);
    assert!(bus.stats().delivered >= 4 * TICKS, "{:?}", bus.stats());
}

/// A socket endpoint whose link is down, retried on every send and receive.
fn down_socket(iface: &str, ids: &[u32]) -> SocketCanBus {
    let mut bus = SocketCanBus::down(iface, ids);
    bus.set_backoff(Duration::ZERO);
    bus
}

#[test]
fn a_socket_link_that_stays_down_is_retried_without_allocating() {
    // No such interface (on a kernel without CAN, no CAN at all): every
    // reopen fails, as it does while a link is down. The plant sends its
    // sensor frames every tick, so both its sends and its receive retry.
    let (plant, ctrl) = nodes();
    let mut plant = Driven::new(plant, down_socket("nosuchcan7", &[0x180]));
    let mut ctrl = Driven::new(ctrl, down_socket("nosuchcan8", &[0x100, 0x101, 0x102]));
    run(&mut plant, &mut ctrl, 0..WARM_UP, |_| {});
    let before = plant.bus.reopen_attempts() + ctrl.bus.reopen_attempts();
    let (n, ()) = allocations(|| run(&mut plant, &mut ctrl, WARM_UP..WARM_UP + TICKS, |_| {}));
    assert_eq!(n, 0, "{n} allocations in {TICKS} ticks of two down links");
    let attempts = plant.bus.reopen_attempts() + ctrl.bus.reopen_attempts() - before;
    assert!(attempts >= 2 * TICKS, "only {attempts} reopen attempts");
    let (p, c) = (plant.bus.stats, ctrl.bus.stats);
    assert!(!p.up && !c.up && p.tx == 0 && p.tx_dropped >= 3 * TICKS, "{p:?} {c:?}");
}

#[test]
fn the_controllers_wait_for_its_inputs_allocates_nothing() {
    // The controller's tick blocks on its socket for the sensor frames
    // (`rt::wait_readable_until`, ppoll). A datagram waiting on a local
    // socket makes every wait return at once, so the count covers the
    // call itself 10,000 times without sleeping.
    use std::os::fd::AsRawFd;
    let (a, b) = std::os::unix::net::UnixDatagram::pair().unwrap();
    a.send(&[1]).unwrap();
    let fd = b.as_raw_fd();
    assert!(abs_hil::rt::wait_readable_until(fd, u64::MAX));
    let (n, woke) = allocations(|| (0..TICKS).filter(|_| abs_hil::rt::wait_readable_until(fd, u64::MAX)).count());
    assert_eq!(n, 0, "{n} allocations in {TICKS} waits");
    assert_eq!(woke as u64, TICKS, "a wait with a datagram waiting did not return readable");
}
