//! The real-time loop runner shared by both nodes: a dedicated thread on
//! absolute deadlines (`clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)`),
//! optional SCHED_FIFO priority, CPU affinity and memory locking, each with
//! a warning and a fallback when not permitted.
//!
//! The tick itself is the caller's closure; the runner neither allocates nor
//! formats while looping. Wake-up lateness goes out sample by sample through
//! a wait-free SPSC ring ([`rtrb`]) for the non-real-time side to histogram;
//! missed deadlines are counted, never hidden: a tick that starts one or
//! more whole periods late counts each skipped period, and the schedule
//! keeps its phase instead of bursting to catch up. [`run_loop_phased`]
//! gives its tick the schedule's period index, skipped periods included,
//! so that a node can keep its time on the wall's (a plant emulator whose
//! world stood still through a stall would run slow against a real ECU).

use crate::stats::CpuTime;
use rtrb::Producer;
use std::sync::atomic::{AtomicBool, Ordering};

/// How the loop runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RtOptions {
    /// Tick rate.
    pub rate_hz: u32,
    /// SCHED_FIFO priority (1..99), if asked for.
    pub rt_priority: Option<i32>,
    /// Pin the thread to this CPU, if asked for.
    pub cpu: Option<usize>,
    /// mlockall(MCL_CURRENT | MCL_FUTURE) before looping, and pre-fault
    /// the thread's stack.
    pub lock_memory: bool,
    /// Hold a PM QoS request on `/dev/cpu_dma_latency` at this many
    /// microseconds while the loop runs (cyclictest does this, at 0, by
    /// default): the CPUs then stay out of idle states slower to leave.
    pub cpu_dma_latency_us: Option<u32>,
}

impl Default for RtOptions {
    fn default() -> Self {
        Self { rate_hz: 1000, rt_priority: None, cpu: None, lock_memory: false, cpu_dma_latency_us: None }
    }
}

impl RtOptions {
    /// Period in nanoseconds.
    pub fn period_ns(&self) -> u64 {
        1_000_000_000 / u64::from(self.rate_hz.max(1))
    }
}

/// Whether the loop goes on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Flow {
    /// Run the next tick.
    Continue,
    /// Stop after this tick.
    Stop,
}

/// Counts of a finished loop.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RtReport {
    /// Ticks run.
    pub cycles: u64,
    /// Deadlines missed (whole periods skipped).
    pub missed_deadlines: u64,
    /// Lateness samples that did not fit the ring (the reader fell behind).
    pub lateness_dropped: u64,
    /// What could not be set up (priority, affinity, memory lock).
    pub warnings: Vec<String>,
    /// CPU time the loop's thread used while looping.
    pub thread_cpu: CpuTime,
    /// How long it looped.
    pub wall: std::time::Duration,
}

/// Whose CPU time [`cpu_time`] reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CpuScope {
    /// The calling thread (`RUSAGE_THREAD`).
    Thread,
    /// The whole process, every thread (`RUSAGE_SELF`).
    Process,
}

/// The user and system CPU time used so far by the calling thread or the
/// process (zero if `getrusage` fails, which it does not for these scopes).
/// It neither allocates nor locks: it may run on the real-time thread.
pub fn cpu_time(scope: CpuScope) -> CpuTime {
    let who = match scope {
        CpuScope::Thread => libc::RUSAGE_THREAD,
        CpuScope::Process => libc::RUSAGE_SELF,
    };
    // SAFETY: an all-zero rusage is a valid value of this plain C struct.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: `u` is a valid, writable rusage; `who` is a valid scope.
    if unsafe { libc::getrusage(who, &mut u) } != 0 {
        return CpuTime::default();
    }
    let ns = |t: libc::timeval| t.tv_sec as u64 * 1_000_000_000 + t.tv_usec as u64 * 1_000;
    CpuTime { user_ns: ns(u.ru_utime), system_ns: ns(u.ru_stime) }
}

/// CLOCK_MONOTONIC in nanoseconds.
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Blocks until `fd` is readable (or reports an error or a hang-up) or
/// CLOCK_MONOTONIC reads `until_ns`, whichever comes first (`ppoll`):
/// `true` when the descriptor woke it or a signal did (the caller looks
/// and waits again), `false` at the time limit, when it has passed, or if
/// `ppoll` fails (which it cannot with these arguments: then the caller
/// sleeps instead of spinning). Nothing is allocated.
pub fn wait_readable_until(fd: std::os::fd::RawFd, until_ns: u64) -> bool {
    let left_ns = until_ns.saturating_sub(monotonic_ns());
    if left_ns == 0 {
        return false;
    }
    let timeout = libc::timespec {
        tv_sec: (left_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (left_ns % 1_000_000_000) as libc::c_long,
    };
    let mut pfd = libc::pollfd { fd, events: libc::POLLIN, revents: 0 };
    // SAFETY: one valid, writable pollfd; a valid relative timeout; a null
    // signal mask keeps the thread's own.
    let rc = unsafe { libc::ppoll(&mut pfd, 1, &timeout, std::ptr::null()) };
    rc > 0 || (rc < 0 && std::io::Error::last_os_error().kind() == std::io::ErrorKind::Interrupted)
}

/// Sleeps until CLOCK_MONOTONIC reads `deadline_ns` (at once if it has
/// passed): an absolute deadline, so no error accumulates over a schedule.
pub fn sleep_until_ns(deadline_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: `ts` is a valid timespec; a null remainder is allowed with TIMER_ABSTIME.
        let rc =
            unsafe { libc::clock_nanosleep(libc::CLOCK_MONOTONIC, libc::TIMER_ABSTIME, &ts, std::ptr::null_mut()) };
        // Restart after a signal: the deadline is absolute, so this is exact.
        if rc != libc::EINTR {
            return;
        }
    }
}

/// What [`setup_thread`] set up: its warnings, and the PM QoS request it
/// holds (released when this is dropped, so keep it for the loop's life).
#[derive(Debug, Default)]
pub struct ThreadSetup {
    /// What could not be set up; the loop runs without it.
    pub warnings: Vec<String>,
    /// The open `/dev/cpu_dma_latency`: the request lasts while it is open.
    _dma_latency: Option<std::fs::File>,
}

/// Applies affinity, priority, memory locking and the CPU wake-up latency
/// request to the calling thread. Each that fails leaves a warning (the
/// loop then runs without it). With `cpu`, every other thread of the
/// process that is not itself pinned to one CPU is moved off that CPU, so
/// that the monitor, the tokio runtime and the readers never preempt the
/// loop there; threads they start later inherit that placement.
pub fn setup_thread(opts: &RtOptions) -> ThreadSetup {
    let mut setup = ThreadSetup::default();
    let warnings = &mut setup.warnings;
    // Timer slack of 1 ns (the default is 50 us for SCHED_OTHER threads),
    // as cyclictest does: wake-ups are not batched late.
    // SAFETY: PR_SET_TIMERSLACK takes one integer argument; it only affects this thread.
    if unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong) } != 0 {
        warnings.push(format!("timer slack: prctl failed ({})", std::io::Error::last_os_error()));
    }
    if let Some(cpu) = opts.cpu.filter(|c| *c >= libc::CPU_SETSIZE as usize) {
        warnings
            .push(format!("--cpu {cpu}: beyond the {} CPUs a cpu_set_t holds; running on any CPU", libc::CPU_SETSIZE));
    } else if let Some(cpu) = opts.cpu {
        // SAFETY: cpu_set_t is plain data and `cpu` < CPU_SETSIZE (checked above),
        // so CPU_SET stays inside it.
        let rc = unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_SET(cpu, &mut set);
            libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set)
        };
        if rc != 0 {
            warnings.push(format!(
                "--cpu {cpu}: sched_setaffinity failed ({}); running on any CPU",
                std::io::Error::last_os_error()
            ));
        } else if let Err(w) = keep_other_threads_off(cpu) {
            warnings.push(w);
        }
    }
    if let Some(prio) = opts.rt_priority {
        let param = libc::sched_param { sched_priority: prio };
        // SAFETY: `param` is a valid sched_param; pid 0 is the calling thread.
        let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
        if rc != 0 {
            warnings.push(format!(
                "--rt-priority {prio}: SCHED_FIFO not permitted ({}); running SCHED_OTHER. \
                 Needs root, CAP_SYS_NICE or an rtprio limit (see docs/hil.md)",
                std::io::Error::last_os_error()
            ));
        }
    }
    if opts.lock_memory {
        // SAFETY: mlockall takes flags only.
        let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
        if rc != 0 {
            warnings.push(format!(
                "--mlock: mlockall failed ({}); pages may fault in the loop (raise RLIMIT_MEMLOCK)",
                std::io::Error::last_os_error()
            ));
        }
        prefault_stack();
    }
    if let Some(us) = opts.cpu_dma_latency_us {
        match hold_cpu_dma_latency(us) {
            Ok(file) => setup._dma_latency = Some(file),
            Err(e) => setup.warnings.push(format!(
                "--cpu-dma-latency-us {us}: /dev/cpu_dma_latency not writable ({e}); CPUs may sleep in deep idle states"
            )),
        }
    }
    setup
}

/// How much of the stack [`prefault_stack`] touches.
const STACK_PREFAULT_BYTES: usize = 256 * 1024;

/// Writes the next [`STACK_PREFAULT_BYTES`] of the stack once, so that
/// (with mlockall) the loop's deeper calls never page-fault.
#[inline(never)]
fn prefault_stack() {
    let mut page = [0u8; STACK_PREFAULT_BYTES];
    // black_box: the writes are not optimised away.
    std::hint::black_box(&mut page);
}

/// Opens `/dev/cpu_dma_latency` and writes the request (a native-endian
/// i32 of microseconds); the kernel keeps it while the file stays open.
fn hold_cpu_dma_latency(us: u32) -> std::io::Result<std::fs::File> {
    use std::io::Write;
    let mut f = std::fs::OpenOptions::new().write(true).open("/dev/cpu_dma_latency")?;
    let value = i32::try_from(us).unwrap_or(i32::MAX);
    f.write_all(&value.to_ne_bytes())?;
    Ok(f)
}

/// Moves every other thread of the process that may run on more than one
/// CPU off `cpu` (the real-time threads, pinned to one CPU each, stay).
fn keep_other_threads_off(cpu: usize) -> Result<(), String> {
    let size = std::mem::size_of::<libc::cpu_set_t>();
    // SAFETY: cpu_set_t is plain data; sched_getaffinity fills it.
    let mut all: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    // The CPUs the process may use: those of its main thread (tid = pid),
    // which the real-time threads are spawned from and which a `taskset`
    // of the whole process restricts.
    // SAFETY: `all` is a valid, writable cpu_set_t of `size` bytes; getpid has no preconditions.
    if unsafe { libc::sched_getaffinity(libc::getpid(), size, &mut all) } != 0 {
        return Err(format!("--cpu {cpu}: sched_getaffinity failed ({})", std::io::Error::last_os_error()));
    }
    let mut others = all;
    // SAFETY: `cpu` < CPU_SETSIZE (the caller checked it).
    unsafe { libc::CPU_CLR(cpu, &mut others) };
    // SAFETY: CPU_COUNT reads the plain-data set.
    if unsafe { libc::CPU_COUNT(&others) } == 0 {
        return Err(format!("--cpu {cpu}: no other CPU for the other threads; they share CPU {cpu}"));
    }
    // SAFETY: gettid has no preconditions.
    let me = unsafe { libc::gettid() };
    let tasks = std::fs::read_dir("/proc/self/task").map_err(|e| format!("--cpu {cpu}: /proc/self/task: {e}"))?;
    for tid in tasks.filter_map(|t| t.ok()?.file_name().to_str()?.parse::<libc::pid_t>().ok()) {
        if tid == me {
            continue;
        }
        // SAFETY: as above; a thread that has exited makes the call fail, which is fine.
        let mut mask: libc::cpu_set_t = unsafe { std::mem::zeroed() };
        // SAFETY: `mask` is valid and writable.
        if unsafe { libc::sched_getaffinity(tid, size, &mut mask) } != 0 || unsafe { libc::CPU_COUNT(&mask) } <= 1 {
            continue;
        }
        // SAFETY: `others` is a valid cpu_set_t; a failure leaves that thread where it was.
        unsafe { libc::sched_setaffinity(tid, size, &others) };
    }
    Ok(())
}

/// Runs `tick(n)` every period on absolute deadlines until it returns
/// [`Flow::Stop`] or `stop` is set; `n` counts the ticks run (0, 1, 2, ...
/// whatever was skipped). Each tick's wake-up lateness in nanoseconds
/// (saturated to u32) is pushed to `lateness`.
pub fn run_loop(
    opts: &RtOptions,
    stop: &AtomicBool,
    lateness: &mut Producer<u32>,
    mut tick: impl FnMut(u64) -> Flow,
) -> RtReport {
    let mut n = 0;
    run_loop_phased(opts, stop, lateness, |_, _| {
        let flow = tick(n);
        n += 1;
        Step { flow, shift_ns: 0 }
    })
}

/// What one tick of [`run_loop_phased`] tells the loop.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Step {
    /// Whether the loop goes on.
    pub flow: Flow,
    /// Moves every later deadline by this much (positive: later), at most
    /// half a period either way per tick: a phase change of the schedule,
    /// not a change of its period.
    pub shift_ns: i64,
}

/// [`run_loop`] whose tick gets the schedule's period index (periods since
/// the start, the skipped ones included: after a stall of three periods
/// it jumps by four) and its deadline (CLOCK_MONOTONIC ns), and may move
/// the phase of the schedule ([`Step::shift_ns`]), e.g. to wake just after
/// the input frames arrive (`hil::runner::PhaseLock`).
pub fn run_loop_phased(
    opts: &RtOptions,
    stop: &AtomicBool,
    lateness: &mut Producer<u32>,
    mut tick: impl FnMut(u64, u64) -> Step,
) -> RtReport {
    let period = opts.period_ns();
    let half = i64::try_from(period / 2).unwrap_or(i64::MAX);
    let mut report = RtReport::default();
    let (cpu0, t0) = (cpu_time(CpuScope::Thread), monotonic_ns());
    let mut deadline = t0 + period;
    let mut index = 0u64;
    loop {
        sleep_until_ns(deadline);
        let late = monotonic_ns().saturating_sub(deadline);
        if lateness.push(late.min(u64::from(u32::MAX)) as u32).is_err() {
            report.lateness_dropped += 1;
        }
        if late >= period {
            // Skip the periods we slept through, keeping the phase.
            let skipped = late / period;
            report.missed_deadlines += skipped;
            deadline += skipped * period;
            index += skipped;
        }
        let step = tick(index, deadline);
        report.cycles += 1;
        index += 1;
        deadline = (deadline + period).saturating_add_signed(step.shift_ns.clamp(-half, half));
        if step.flow == Flow::Stop || stop.load(Ordering::Relaxed) {
            report.thread_cpu = cpu_time(CpuScope::Thread).since(cpu0);
            report.wall = std::time::Duration::from_nanos(monotonic_ns() - t0);
            return report;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn loop_runs_the_asked_number_of_ticks_and_reports_every_wakeup() {
        let stop = AtomicBool::new(false);
        let (mut tx, mut rx) = rtrb::RingBuffer::new(1024);
        let opts = RtOptions { rate_hz: 2000, ..RtOptions::default() };
        let mut seen = Vec::new();
        let report = run_loop(&opts, &stop, &mut tx, |i| {
            seen.push(i);
            if i == 49 {
                Flow::Stop
            } else {
                Flow::Continue
            }
        });
        assert_eq!(report.cycles, 50);
        assert_eq!(seen, (0..50).collect::<Vec<_>>());
        // One lateness sample per tick, whatever the scheduler did.
        let mut n = 0;
        while rx.pop().is_ok() {
            n += 1;
        }
        assert_eq!(n, 50);
        assert_eq!(report.lateness_dropped, 0);
    }

    #[test]
    fn a_wait_on_a_descriptor_ends_on_its_data_or_at_the_time_limit() {
        use std::os::fd::AsRawFd;
        let (a, b) = std::os::unix::net::UnixDatagram::pair().unwrap();
        // Nothing to read: the limit ends it (already passed, or 2 ms on).
        assert!(!wait_readable_until(b.as_raw_fd(), 0));
        let until = monotonic_ns() + 2_000_000;
        assert!(!wait_readable_until(b.as_raw_fd(), until));
        assert!(monotonic_ns() >= until);
        // A datagram waiting: readable, whatever the limit.
        a.send(&[1]).unwrap();
        assert!(wait_readable_until(b.as_raw_fd(), u64::MAX));
    }

    #[test]
    fn the_phased_index_counts_the_periods_a_long_tick_overran() {
        let stop = AtomicBool::new(false);
        let (mut tx, _rx) = rtrb::RingBuffer::new(64);
        let opts = RtOptions { rate_hz: 1000, ..RtOptions::default() };
        let mut seen = Vec::new();
        let report = run_loop_phased(&opts, &stop, &mut tx, |k, d| {
            seen.push(k);
            if seen.len() == 3 {
                // A tick that overruns its deadline by 2.5 periods.
                while monotonic_ns() < d + 3_500_000 {
                    std::hint::spin_loop();
                }
            }
            Step { flow: if seen.len() == 6 { Flow::Stop } else { Flow::Continue }, shift_ns: 0 }
        });
        assert!(seen[3] >= seen[2] + 3, "the overrun's periods are in the index: {seen:?}");
        assert!(seen.windows(2).all(|w| w[1] > w[0]), "{seen:?}");
        // The index is the schedule's: ticks run plus periods skipped.
        assert_eq!(seen[5] + 1, report.cycles + report.missed_deadlines, "{seen:?} {report:?}");
    }

    #[test]
    fn a_shift_moves_the_later_deadlines_by_at_most_half_a_period() {
        let stop = AtomicBool::new(false);
        let (mut tx, _rx) = rtrb::RingBuffer::new(64);
        let opts = RtOptions { rate_hz: 1000, ..RtOptions::default() };
        let mut deadlines = Vec::new();
        run_loop_phased(&opts, &stop, &mut tx, |_, d| {
            // The tick's count, not the schedule's index: a stall of this
            // machine must not skip the shifts.
            let k = deadlines.len();
            deadlines.push(d);
            let shift_ns = if k == 1 {
                300_000
            } else if k == 3 {
                -2_000_000
            } else {
                0
            };
            Step { flow: if k == 5 { Flow::Stop } else { Flow::Continue }, shift_ns }
        });
        let gaps: Vec<i64> = deadlines.windows(2).map(|w| w[1] as i64 - w[0] as i64).collect();
        // No tick is a whole period late here unless this machine stalls;
        // then the gaps hold whole skipped periods, so check modulo.
        let p = 1_000_000i64;
        let expect = [p, p + 300_000, p, p - 500_000, p];
        for (g, e) in gaps.iter().zip(expect) {
            assert_eq!(g.rem_euclid(p), e.rem_euclid(p), "{gaps:?}");
        }
    }

    #[test]
    fn stop_flag_ends_the_loop() {
        let stop = AtomicBool::new(true);
        let (mut tx, _rx) = rtrb::RingBuffer::new(4);
        let r = run_loop(&RtOptions::default(), &stop, &mut tx, |_| Flow::Continue);
        assert_eq!(r.cycles, 1);
    }

    fn affinity_of(tid: libc::pid_t) -> Vec<usize> {
        // SAFETY: plain data, filled by the call.
        let mut mask: libc::cpu_set_t = unsafe { std::mem::zeroed() };
        // SAFETY: `mask` is valid and writable.
        assert_eq!(unsafe { libc::sched_getaffinity(tid, std::mem::size_of::<libc::cpu_set_t>(), &mut mask) }, 0);
        // SAFETY: CPU_ISSET reads the set; i < CPU_SETSIZE.
        (0..libc::CPU_SETSIZE as usize).filter(|&i| unsafe { libc::CPU_ISSET(i, &mask) }).collect()
    }

    #[test]
    fn pinning_the_loop_moves_the_other_threads_off_its_cpu() {
        // SAFETY: gettid has no preconditions.
        let main_tid = unsafe { libc::gettid() };
        let before = affinity_of(main_tid);
        if before.len() < 2 {
            // One CPU: nothing to move the others to; the setup says so.
            let w =
                std::thread::spawn(move || setup_thread(&RtOptions { cpu: Some(before[0]), ..RtOptions::default() }))
                    .join()
                    .unwrap()
                    .warnings;
            assert!(w.iter().any(|w| w.contains("no other CPU")), "{w:?}");
            return;
        }
        let cpu = before[0];
        let warnings =
            std::thread::spawn(move || setup_thread(&RtOptions { cpu: Some(cpu), ..RtOptions::default() }).warnings)
                .join()
                .unwrap();
        assert!(warnings.is_empty(), "{warnings:?}");
        let after = affinity_of(main_tid);
        // Put every thread of the test process back where it was.
        // SAFETY: plain data; the set holds CPUs this process had.
        let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
        for &c in &before {
            // SAFETY: c < CPU_SETSIZE (it came from a cpu_set_t).
            unsafe { libc::CPU_SET(c, &mut set) };
        }
        for task in std::fs::read_dir("/proc/self/task").unwrap().flatten() {
            if let Ok(tid) = task.file_name().to_string_lossy().parse::<libc::pid_t>() {
                // SAFETY: valid set; a thread that has exited makes it fail harmlessly.
                unsafe { libc::sched_setaffinity(tid, std::mem::size_of::<libc::cpu_set_t>(), &set) };
            }
        }
        assert!(!after.contains(&cpu) && !after.is_empty(), "the monitor thread may still run on CPU {cpu}: {after:?}");
    }

    #[test]
    fn unpermitted_settings_warn_instead_of_failing() {
        // A CPU this machine does not have: the syscall refuses it.
        let w = setup_thread(&RtOptions { cpu: Some(1000), ..RtOptions::default() }).warnings;
        assert_eq!(w.len(), 1, "{w:?}");
        assert!(w[0].contains("--cpu 1000"));
        // Beyond a cpu_set_t: refused before the call (CPU_SET would panic).
        let w = setup_thread(&RtOptions { cpu: Some(4095), ..RtOptions::default() }).warnings;
        assert!(w.len() == 1 && w[0].contains("--cpu 4095"), "{w:?}");
    }
}
