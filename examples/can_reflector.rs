//! The bare echo that `scripts/latency-bench.sh` measures the controller
//! node against (issue 11 item 3): a blocking SocketCAN loop, built from the
//! socketcan crate alone, that answers every wheel-speed frame with a duty
//! frame (identifiers from `dbc/abs_hil.dbc`; constant zero payload: the
//! point is the I/O path, not the bytes).
//!
//! Latency per answered frame uses the controller's definition
//! (`hil::runner::run_tick`): the kernel's receive timestamp of the frame
//! (`SO_TIMESTAMPNS`, the same `read_frame_with_timestamp` call as
//! `linux_can.rs`) to the wall clock read right after the `write` of the
//! answer returns. Samples go into the same histogram type as the
//! controller's (`stats::NsHistogram`), so the percentiles are computed the
//! same way.
//!
//! ```text
//! cargo run --release --example can_reflector -- vcan0 [--seconds S] [--idle-ms MS]
//! ```
//!
//! It stops after `S` seconds (default 60), or once no frame has come for
//! `MS` milliseconds after the first one (default 1000: the driver stopped),
//! and prints one JSON object on stdout: the latency percentiles (µs), the
//! frame counts and the process's CPU time per second of the run.

use abs_hil::can::messages::{PwmDuty, WheelSpeeds};
use abs_hil::rt::{cpu_time, CpuScope};
use abs_hil::stats::{CpuCost, NsHistogram};
use embedded_can::{Frame as _, Id};
use socketcan::{CanFilter, CanSocket, Socket, SocketOptions};
use std::io;
use std::process::ExitCode;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

const USAGE: &str = "usage: can_reflector IFACE [--seconds S] [--idle-ms MS]\n\
  Answers every WheelSpeeds frame on IFACE with a PwmDuty frame; prints the\n\
  receive-timestamp-to-send latency as one JSON object (see the source's docs).";

struct Args {
    iface: String,
    seconds: f64,
    idle: Duration,
}

fn parse_args() -> Result<Args, String> {
    let mut it = std::env::args().skip(1);
    let (mut iface, mut seconds, mut idle_ms) = (None, 60.0, 1000u64);
    while let Some(a) = it.next() {
        let mut value = |name: &str| it.next().ok_or_else(|| format!("{name} needs a value"));
        match a.as_str() {
            "-h" | "--help" => return Err(String::new()),
            "--seconds" => {
                seconds = value("--seconds")?.parse().map_err(|e| format!("--seconds: {e}"))?;
                if !(seconds > 0.0 && seconds <= 3600.0) {
                    return Err("--seconds: above 0, at most 3600".into());
                }
            }
            "--idle-ms" => idle_ms = value("--idle-ms")?.parse().map_err(|e| format!("--idle-ms: {e}"))?,
            s if s.starts_with('-') => return Err(format!("unknown option {s}")),
            s if iface.is_none() => iface = Some(s.to_string()),
            s => return Err(format!("unexpected argument {s}")),
        }
    }
    let iface = iface.ok_or("no interface given")?;
    Ok(Args { iface, seconds, idle: Duration::from_millis(idle_ms) })
}

fn raw_id(id: Id) -> u32 {
    match id {
        Id::Standard(s) => u32::from(s.as_raw()),
        Id::Extended(e) => e.as_raw(),
    }
}

fn run(a: &Args) -> io::Result<String> {
    let sock = CanSocket::open(&a.iface)
        .map_err(|e| io::Error::new(e.kind(), format!("cannot open CAN interface '{}': {e}", a.iface)))?;
    // Only the frame we answer reaches this socket (as the controller's
    // filter passes only its inputs).
    sock.set_filters(&[CanFilter::new(raw_id(WheelSpeeds::MESSAGE_ID), 0x7FF)])?;
    sock.set_recv_timestamp(true)?;
    sock.set_read_timeout(Duration::from_millis(100))?;
    let answer = socketcan::CanFrame::new(PwmDuty::MESSAGE_ID, &[0u8; 8])
        .ok_or_else(|| io::Error::other("PwmDuty: not a valid classic frame"))?;

    let mut hist = NsHistogram::default();
    let (mut received, mut sent, mut send_errors) = (0u64, 0u64, 0u64);
    let started = Instant::now();
    let thread0 = cpu_time(CpuScope::Thread);
    let mut last_frame: Option<Instant> = None;
    let limit = Duration::from_secs_f64(a.seconds);
    while started.elapsed() < limit {
        match sock.read_frame_with_timestamp() {
            Ok((_, ts)) => {
                received += 1;
                last_frame = Some(Instant::now());
                if sock.write_frame(&answer).is_err() {
                    send_errors += 1;
                    continue;
                }
                sent += 1;
                // Same clocks as the controller's sample: SO_TIMESTAMPNS is
                // CLOCK_REALTIME, read again right after the write.
                let now = SystemTime::now().duration_since(UNIX_EPOCH).unwrap_or_default();
                let rx = ts.duration_since(UNIX_EPOCH).unwrap_or_default();
                hist.record(now.saturating_sub(rx).as_nanos().min(u128::from(u64::MAX)) as u64);
            }
            Err(e) if matches!(e.kind(), io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut) => {}
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
        if last_frame.is_some_and(|t| t.elapsed() >= a.idle) {
            break;
        }
    }
    let wall = started.elapsed();
    let cpu = CpuCost::of(cpu_time(CpuScope::Thread).since(thread0), cpu_time(CpuScope::Process), wall);
    let out = serde_json::json!({
        "program": "can_reflector (Rust, socketcan crate)",
        "iface": a.iface,
        "frames_received": received,
        "frames_sent": sent,
        "send_errors": send_errors,
        "latency": hist.percentiles(),
        "cpu": cpu,
    });
    Ok(out.to_string())
}

fn main() -> ExitCode {
    let args = match parse_args() {
        Ok(a) => a,
        Err(e) if e.is_empty() => {
            println!("{USAGE}");
            return ExitCode::SUCCESS;
        }
        Err(e) => {
            eprintln!("can_reflector: {e}\n{USAGE}");
            return ExitCode::from(2);
        }
    };
    match run(&args) {
        Ok(json) => {
            println!("{json}");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("can_reflector: {e}");
            ExitCode::FAILURE
        }
    }
}
