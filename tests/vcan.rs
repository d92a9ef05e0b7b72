#![allow(clippy::unwrap_used)] // test helpers: a failed unwrap is a failed test
//! Tests over real SocketCAN on `vcan0`.
//!
//! `scripts/test.sh` runs this binary through `scripts/vcan-run.sh`, which
//! brings vcan0 up natively or inside a QEMU guest (docs/vcan.md). Without
//! vcan0 every test fails: it is never skipped.
//!
//! Timing: the guest is software-emulated and its 1 kHz loops miss
//! deadlines (p99 wake-up lateness of a few ms), so the physical bounds here
//! are looser than the in-process ones where jitter justifies it, and no
//! test asserts a timing figure. Synchronisation is on what the processes
//! print, never on sleeps.

#[path = "common/counting_alloc.rs"]
mod counting_alloc;
#[path = "common/driven.rs"]
mod driven;

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::mpsc::{self, Receiver};
use std::time::{Duration, Instant};

const IFACE: &str = "vcan0";
const BIN: &str = env!("CARGO_BIN_EXE_abs-hil");
/// Longest wait for a line from a node (the guest is slow, not stuck).
const WAIT: Duration = Duration::from_secs(60);

fn require_vcan() {
    if let Err(e) = abs_hil::linux_can::SocketCanBus::open(IFACE, &[]) {
        panic!(
            "{IFACE} is not available ({e}). These tests need real SocketCAN: run them with \
             `scripts/test.sh` (or `scripts/vcan-run.sh`), which provides {IFACE} natively or in a QEMU guest."
        );
    }
}

/// A node process whose stderr is read line by line on a thread.
struct Node {
    child: Child,
    lines: Receiver<String>,
    seen: Vec<String>,
}

impl Node {
    fn start(args: &[&str]) -> Node {
        let mut child = Command::new(BIN)
            .args(args)
            .env("RUST_LOG", "info")
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("start abs-hil");
        let err = child.stderr.take().unwrap();
        let (tx, lines) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(err).lines().map_while(Result::ok) {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        Node { child, lines, seen: Vec::new() }
    }

    /// Waits until a stderr line satisfies `pred`; returns it.
    fn wait_for(&mut self, what: &str, pred: impl Fn(&str) -> bool) -> String {
        let end = Instant::now() + WAIT;
        loop {
            let left = end.saturating_duration_since(Instant::now());
            match self.lines.recv_timeout(left) {
                Ok(l) => {
                    self.seen.push(l.clone());
                    if pred(&l) {
                        return l;
                    }
                }
                Err(_) => panic!("no '{what}' from the node within {WAIT:?}; its stderr:\n{}", self.seen.join("\n")),
            }
        }
    }

    fn signal(&self, sig: &str) {
        let ok = Command::new("kill").args([sig, &self.child.id().to_string()]).status().unwrap().success();
        assert!(ok, "kill {sig} failed");
    }

    /// Waits for exit; returns stdout, exit status and all of stderr.
    fn finish(mut self) -> (Output, String) {
        let out = self.child.wait_with_output().unwrap();
        while let Ok(l) = self.lines.recv_timeout(Duration::from_secs(5)) {
            self.seen.push(l);
        }
        (out, self.seen.join("\n"))
    }
}

fn json(out: &Output) -> serde_json::Value {
    let text = String::from_utf8_lossy(&out.stdout);
    serde_json::from_str(text.trim()).unwrap_or_else(|e| panic!("not one JSON object ({e}): {text}"))
}

fn wheels(v: &serde_json::Value, key: &str) -> Vec<f64> {
    v[key].as_array().unwrap_or_else(|| panic!("{key} missing")).iter().map(|x| x.as_f64().unwrap()).collect()
}

/// The in-process test's physical assertions for a wet-jennite stop with
/// smc, loosened for jitter: ratio 1.15 instead of 1.10 (the acceptance
/// bound of the SocketCAN issue), ABS-mode mean front slip 0.2 +/- 0.07.
fn assert_good_wet_jennite_stop(r: &serde_json::Value, who: &str) {
    assert_eq!(r["stopped"], true, "{who}: did not stop: {r}");
    for (w, t) in wheels(r, "lock_time_s").iter().enumerate() {
        assert!(*t <= 0.1, "{who}: wheel {w} locked {t} s");
    }
    let ratio = r["stopping_distance_ratio"].as_f64().unwrap();
    assert!(ratio <= 1.15, "{who}: stopping distance ratio {ratio}");
    for w in 0..2 {
        let mean = r["mean_abs_slip"][w].as_f64().unwrap_or_else(|| panic!("{who}: front ABS never active"));
        assert!((mean - 0.2).abs() <= 0.07, "{who}: front mean slip in ABS {mean}");
    }
}

#[test]
fn bench_completes_a_wet_jennite_stop_over_vcan() {
    require_vcan();
    let out =
        Command::new(BIN).args(["bench", "--iface", IFACE, "--scenario", "wet-jennite", "--json"]).output().unwrap();
    assert!(out.status.success(), "bench failed: {}", String::from_utf8_lossy(&out.stderr));
    let r = json(&out);
    assert_good_wet_jennite_stop(&r, "bench");
    let c = &r["hil"]["controller"];
    assert!(c["cycles"].as_u64().unwrap() > 5000, "{c}");
    assert!(c["sensor_to_duty_latency"]["count"].as_u64().unwrap() > 1000, "latency measured: {c}");
    assert!(r["frames_received"].as_u64().unwrap() > 20_000, "frames crossed the bus: {r}");
}

/// The example rig of docs/examples/rig/: its own IDs (one 29-bit), byte
/// order, units, cycle times and E2E.
const RIG: &str = "docs/examples/rig/brake_ecu.toml";
const RIG_DBC: &str = "docs/examples/rig/brake_ecu.dbc";
/// Its CAN FD generation: FD frames of 16 and 64 bytes, with and without
/// the bit-rate switch, beside classic ones.
const RIG_FD: &str = "docs/examples/rig/brake_ecu_fd.toml";
const RIG_FD_DBC: &str = "docs/examples/rig/brake_ecu_fd.dbc";

/// Runs `bench --rig` over vcan0 under candump: it must stop without a
/// lock, within 2 % of the ratio `sim --rig` gives in process, put nothing
/// on the bus that the rig's DBC does not have, and each message as the DBC
/// frames it (classic, or CAN FD with its bit-rate switch). Returns the
/// identifiers seen with their (FD, BRS) flags.
///
/// One stop in the emulated guest is one sample of its scheduling: it
/// misses 5-35 % of a node's deadlines, and a stall delays frames as bus
/// latency would. The example rig's controller (wheel speeds every 10 ms,
/// currents every 5 ms) was sensitive to that until a false current-sensor
/// latch was fixed: in process, 3 ms of latency each way locked a rear
/// wheel 0.11 s (docs/vcan.md); 2 ms still costs it 0.5 % of distance.
/// So the verdict is the majority of three stops: two that
/// pass end the test, two that fail fail it. A stop in which the plant ran
/// its duty-timeout safe state (pedal backup, which may lock a wheel on wet
/// Jennite) measures the guest, not the controller: it counts only if it
/// passes, and at most five stops are run. Every stop's capture is checked
/// against the DBC.
fn bench_on_rig(rig: &str, dbc: &str) -> std::collections::BTreeMap<(u32, bool), (bool, bool)> {
    require_vcan();
    let file = shm("rig-candump.log");
    let plan = abs_hil::can::plan::Plan::from_dbc(&std::fs::read_to_string(dbc).unwrap(), dbc).unwrap();
    let sim = Command::new(BIN).args(["sim", "--rig", rig, "--scenario", "wet-jennite", "--json"]).output().unwrap();
    assert!(sim.status.success(), "{}", String::from_utf8_lossy(&sim.stderr));
    let sim_ratio = json(&sim)["stopping_distance_ratio"].as_f64().unwrap();
    let mut seen = std::collections::BTreeMap::new();
    let (mut passed, mut failed, mut log) = (0, 0, Vec::new());
    for attempt in 1..=5 {
        if passed >= 2 || failed >= 2 {
            break;
        }
        let mut out = None;
        with_candump(&file, || {
            let args = ["bench", "--rig", rig, "--iface", IFACE, "--scenario", "wet-jennite", "--json"];
            out = Some(Command::new(BIN).args(args).output().unwrap());
        });
        let out = out.unwrap();
        assert!(out.status.success(), "bench --rig {rig} failed: {}", String::from_utf8_lossy(&out.stderr));
        let r = json(&out);
        assert_eq!(r["stopped"], true, "{r}");
        // Every frame on the bus is one of the DBC's messages (the marker
        // frame with_candump sends aside), framed as the DBC says.
        let text = std::fs::read_to_string(&file).unwrap();
        for line in text.lines() {
            let Ok(Some(l)) = abs_hil::log::candump::parse_line(line.as_bytes()) else { continue };
            let f = l.frame;
            if is_marker(&f) {
                continue;
            }
            let m = plan.messages.iter().find(|m| (m.id, m.extended) == (f.id, f.extended));
            let m = m.unwrap_or_else(|| panic!("0x{:X} on the bus is not in {dbc}: {line}", f.id));
            assert_eq!((f.fd, f.brs, f.len()), (m.fd, m.brs, m.size), "{} framed unlike {dbc}: {line}", m.name);
            seen.insert((f.id, f.extended), (f.fd, f.brs));
        }
        let ratio = r["stopping_distance_ratio"].as_f64().unwrap();
        let lock = wheels(&r, "lock_time_s").into_iter().fold(0.0, f64::max);
        let ok = lock <= 0.1 && (ratio / sim_ratio - 1.0).abs() <= 0.02;
        // What the nodes saw of the guest's scheduling, for a failure to be read.
        let (c, p) = (&r["hil"]["controller"], &r["hil"]["plant"]);
        let report = format!(
            "run {attempt}: ratio {ratio:.4} (in process {sim_ratio:.4}), longest lock {lock:.3} s, {}; controller: {} \
             cycles, missed deadlines {} ({} run late), sensor timeouts {}, held {}, implausible {}; plant: {} \
             cycles, missed deadlines {} ({} run late), duty timeouts {}",
            if ok { "pass" } else { "fail" },
            c["cycles"],
            c["missed_deadlines"],
            c["caught_up"],
            c["sensor_timeouts"],
            c["held"],
            c["implausible"],
            p["cycles"],
            p["missed_deadlines"],
            p["caught_up"],
            p["duty_timeouts"]
        );
        println!("bench --rig {rig}, {report}");
        log.push(report);
        if ok {
            passed += 1;
        } else if p["duty_timeouts"].as_u64() == Some(0) {
            failed += 1;
        }
    }
    let _ = std::fs::remove_file(&file);
    assert!(
        passed >= 2,
        "{rig} over vcan: {passed} of {} stops within 2 % of the in-process ratio without a lock over 0.1 s:\n{}",
        log.len(),
        log.join("\n")
    );
    seen
}

#[test]
fn bench_on_the_example_rig_profile_stops_as_in_process_and_speaks_only_its_dbc() {
    let seen = bench_on_rig(RIG, RIG_DBC);
    for needed in [(0x18FF_1020, true), (0x1A0, false), (0x1A2, false), (0x2C0, false)] {
        assert!(seen.contains_key(&needed), "no 0x{:X} in the capture: {seen:?}", needed.0);
    }
}

#[test]
fn bench_on_a_can_fd_rig_stops_as_in_process_with_fd_frames_on_the_bus() {
    let seen = bench_on_rig(RIG_FD, RIG_FD_DBC);
    // Both nodes' FD frames: wheel speeds (16 bytes, BRS) and currents (16,
    // no BRS) from the plant, the 64-byte duty command from the controller;
    // the classic chassis frame beside them.
    let want = [((0x1B0, false), (true, true)), ((0x1B2, false), (true, false)), ((0x18FF_1040, true), (true, true))];
    for (id, flags) in want {
        assert_eq!(seen.get(&id), Some(&flags), "0x{:X} in the capture: {seen:?}", id.0);
    }
    assert_eq!(seen.get(&(0x2C0, false)), Some(&(false, false)), "{seen:?}");
}

#[test]
fn a_can_fd_rig_on_a_classic_interface_is_refused_with_exit_2() {
    require_vcan();
    // A second vcan interface left at the classic MTU of 16.
    let iface = "vcanc0";
    let _ = Command::new("ip").args(["link", "del", iface]).stderr(Stdio::null()).status();
    let made = Command::new("ip").args(["link", "add", "dev", iface, "type", "vcan"]).status().unwrap();
    assert!(made.success(), "cannot create {iface}");
    assert!(Command::new("ip").args(["link", "set", iface, "mtu", "16", "up"]).status().unwrap().success());
    let out = Command::new(BIN).args(["controller", "--rig", RIG_FD, "--iface", iface]).output().unwrap();
    let _ = Command::new("ip").args(["link", "del", iface]).status();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains(iface) && err.contains("MTU 16") && err.contains("mtu 72"), "{err}");
}

#[test]
fn a_suite_runs_its_cases_over_vcan_against_the_controller_on_the_bus() {
    require_vcan();
    // The controller process stands in for a rig's ECU; the suite runs the
    // plant, one case after the other. What this test checks is the suite
    // over the bus (both cases run, verdicts and JUnit naming the external
    // controller), so its criteria allow for the guest's stalls: a 0.1 s
    // lock bound failed here once (0.106 s on wet jennite) with the host's
    // two cores busy. The closed loop's own 0.1 s bound over vcan is
    // bench_completes_a_wet_jennite_stop_over_vcan's and bench_on_rig's.
    // The 40 km/h dry-asphalt stop is the one most sensitive to the
    // guest's delays: about 1 s of ABS, where a stretch of late frames
    // weighs on the whole stop. In process, `sim --bus-latency-ms` of 0 /
    // 4 / 8 / 10 / 15 ms each way gives 1.039 / 1.059 / 1.174 / 1.195 /
    // 1.230 of the ideal (2026-12-22), and this test failed once in CI at
    // 1.22 against a bound of 1.15 (the slip loop limit-cycles on the rear
    // axle at such delays; docs/scenarios.md, "Latched for the run, so
    // never from timing", has the wet-jennite figures). Its bound is 1.30,
    // above what 15 ms each way costs; the 0.3 s lock bound still catches
    // a wheel left locked.
    let dir = tempfile::tempdir().unwrap();
    let (suite, xml) = (dir.path().join("s.toml"), dir.path().join("s.xml"));
    std::fs::write(
        &suite,
        "name = \"over vcan\"\n[defaults]\ncriteria = { max_lock_s = 0.3, max_ratio = 1.15 }\n\
         [[case]]\nscenario = \"wet-jennite\"\n[[case]]\nscenario = \"dry-asphalt\"\nspeed_kph = 40\n\
         criteria = { max_ratio = 1.30 }\n",
    )
    .unwrap();
    let mut ctrl = Node::start(&["controller", "--iface", IFACE, "--json"]);
    ctrl.wait_for("controller started", |l| l.contains("controller started"));
    let out = Command::new(BIN)
        .args(["suite", suite.to_str().unwrap(), "--iface", IFACE, "--junit", xml.to_str().unwrap()])
        .output()
        .unwrap();
    ctrl.signal("-TERM");
    let (_, cerr) = ctrl.finish();
    assert!(!cerr.contains("panicked"), "{cerr}");
    let stdout = String::from_utf8_lossy(&out.stdout);
    eprintln!("suite over vcan:\n{stdout}");
    // What the controller logged besides its start: latched channels,
    // timeouts, re-arms (a verdict alone does not say why a stop was long).
    let said: Vec<&str> = cerr.lines().filter(|l| !l.contains("controller started")).take(40).collect();
    eprintln!("the controller said:\n{}", said.join("\n"));
    assert_eq!(out.status.code(), Some(0), "{stdout}{}", String::from_utf8_lossy(&out.stderr));
    let x = std::fs::read_to_string(&xml).unwrap();
    assert!(x.contains("tests=\"2\" failures=\"0\""), "{x}");
    assert!(stdout.contains("2 passed, 0 failed"), "{stdout}");
    // The verdicts name the controller on the bus, not a law of ours.
    assert!(x.contains("external (vcan0)"), "{x}");
}

#[test]
fn plant_and_controller_processes_complete_a_stop() {
    require_vcan();
    let mut ctrl = Node::start(&["controller", "--iface", IFACE, "--json"]);
    ctrl.wait_for("controller started", |l| l.contains("controller started"));
    let plant =
        Node::start(&["plant", "--iface", IFACE, "--scenario", "wet-jennite", "--json", "--controller-label", "smc"]);
    let (pout, perr) = plant.finish();
    assert!(pout.status.success(), "plant failed:\n{perr}");
    assert!(!perr.contains("panicked"), "{perr}");
    let r = json(&pout);
    assert_good_wet_jennite_stop(&r, "plant+controller");
    assert_eq!(r["controller"], "smc");

    ctrl.signal("-TERM");
    let (cout, cerr) = ctrl.finish();
    assert!(cout.status.success(), "controller exit: {cerr}");
    let s = json(&cout);
    assert!(s["cycles"].as_u64().unwrap() > 5000, "{s}");
    for key in ["missed_deadlines", "lateness", "sensor_to_duty_latency", "rejected_e2e", "sensor_timeouts"] {
        assert!(s.get(key).is_some(), "controller summary lacks {key}: {s}");
    }
    assert!(s["lateness"]["p99_us"].as_f64().is_some() && s["sensor_to_duty_latency"]["p50_us"].as_f64().is_some());
}

/// Runs `candump -L vcan0` into `file` around `f`: log lines only.
fn with_candump(file: &Path, f: impl FnOnce()) {
    with_candump_flags(file, &[], f)
}

/// [`with_candump`] with more of candump's flags: `-d` adds its own report
/// of the frames it dropped, `DROPCOUNT: ... (total drops N)` lines between
/// the log lines (a 16 MiB socket buffer helps, but an emulated guest still
/// schedules candump late).
fn with_candump_flags(file: &Path, flags: &[&str], f: impl FnOnce()) {
    let log = std::fs::File::create(file).unwrap();
    let mut dump = Command::new("candump")
        .args(flags)
        .args(["-L", IFACE])
        .stdout(log)
        .stderr(Stdio::null())
        .spawn()
        .expect("candump (can-utils)");
    // candump prints nothing until a frame arrives: prove it is listening
    // by sending a marker frame and seeing it in the file.
    let end = Instant::now() + WAIT;
    loop {
        assert!(Command::new("cansend").args([IFACE, "7FF#01"]).status().unwrap().success());
        if std::fs::read_to_string(file).unwrap().contains("7FF#01") {
            break;
        }
        assert!(Instant::now() < end, "candump never listened");
        std::thread::yield_now();
    }
    f();
    let _ = Command::new("kill").args(["-INT", &dump.id().to_string()]).status();
    dump.wait().unwrap();
}

#[test]
fn candump_capture_decodes_with_the_dbc() {
    use abs_hil::can::{codec, scaling, CanFrame, E2eReceiver};
    require_vcan();
    // A local tmpfs if there is one: in the QEMU guest the host's /tmp is a
    // 9p share, too slow for candump to keep up with the bus.
    let dir = if Path::new("/dev/shm").is_dir() { PathBuf::from("/dev/shm") } else { std::env::temp_dir() };
    let file = dir.join(format!("abs-hil-candump-{}.log", std::process::id()));
    let mut report = serde_json::Value::Null;
    with_candump_flags(&file, &["-d"], || {
        let out = Command::new(BIN)
            .args(["bench", "--iface", IFACE, "--scenario", "wet-jennite", "--json"])
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        report = serde_json::from_slice(&out.stdout).expect("bench --json prints one JSON object");
    });
    // Frames a node's socket refused after its retries (the guest's send
    // buffer full in a stall) never reached the bus: they took a counter
    // value with them, and the node counts them.
    let node_dropped = |node: &str| report["hil"][node]["tx_dropped"].as_u64().unwrap_or(0);
    let sender_drops = node_dropped("plant") + node_dropped("controller");

    // candump's drop reports ("DROPCOUNT: dropped N CAN frame(s) on 'vcan0'
    // socket (total drops M)") interleave with the log lines.
    let text = std::fs::read_to_string(&file).unwrap();
    let candump_drops: u64 = text
        .lines()
        .filter_map(|l| l.split("total drops ").nth(1))
        .filter_map(|t| t.trim_end_matches(')').trim().parse::<u64>().ok())
        .max()
        .unwrap_or(0);
    eprintln!("candump capture: candump dropped {candump_drops} frames, the nodes' sockets {sender_drops}");
    let log: String = text.lines().filter(|l| l.starts_with('(')).map(|l| format!("{l}\n")).collect();
    // Parse the capture with socketcan's candump reader (no I/O of ours).
    let mut reader = socketcan::dump::Reader::from_reader(log.as_bytes());
    let mut per_id: std::collections::BTreeMap<u32, Vec<CanFrame>> = Default::default();
    while let Some(rec) = reader.next_record().expect("candump -L lines parse") {
        let socketcan::CanAnyFrame::Normal(f) = rec.frame else { continue };
        use embedded_can::Frame;
        let frame = CanFrame::from_parts(f.id(), f.data()).unwrap();
        per_id.entry(frame.raw_id()).or_default().push(frame);
    }
    let _ = std::fs::remove_file(&file);
    for m in scaling::MESSAGES {
        let frames = per_id.get(&m.id).unwrap_or_else(|| panic!("no {} (0x{:03X}) in the capture", m.name, m.id));
        for f in frames {
            codec::decode(f).unwrap_or_else(|e| panic!("{}: {e}", m.name));
        }
        if let Some(data_id) = codec::e2e_data_id(m.id) {
            // Every CRC valid, no counter ever repeated, and no gap wider
            // than the receivers' own E2E rule (the configured counter gap)
            // that frames candump says it dropped do not explain.
            let gap = abs_hil::config::Config::default().controller.faults.max_counter_gap;
            let mut rx = E2eReceiver::new(data_id, gap);
            for f in frames {
                use embedded_can::Frame;
                rx.check(f.data());
            }
            let st = rx.stats;
            assert_eq!((st.crc_errors, st.repeated), (0, 0), "{}: {st:?}", m.name);
            // A jump beyond the gap means at least `gap` frames went missing.
            let missing = st.lost + st.sequence_errors * u64::from(gap);
            assert!(
                missing <= candump_drops + sender_drops,
                "{}: {st:?}: {missing} frames missing, candump dropped {candump_drops}, the nodes' sockets {sender_drops}",
                m.name,
            );
            assert!(st.accepted > 1000, "{}: only {} frames", m.name, st.accepted);
        }
    }
}

#[test]
fn a_cansend_frame_with_a_bad_crc_is_rejected_and_counted() {
    require_vcan();
    let mut ctrl = Node::start(&["controller", "--iface", IFACE, "--json"]);
    ctrl.wait_for("controller started", |l| l.contains("controller started"));
    // WheelSpeeds (0x100) with CRC byte 0x00: wrong for any payload here
    // (the right CRC of 00 01 00.. under data ID 0x1100 is not 0x00).
    let bad = "100#0001000000000000";
    let payload = [0x00u8, 0x01, 0, 0, 0, 0, 0, 0];
    assert_ne!(abs_hil::can::e2e::crc(0x1100, &payload), 0x00, "the test frame must really be bad");
    for _ in 0..5 {
        assert!(Command::new("cansend").args([IFACE, bad]).status().unwrap().success());
    }
    // A valid frame after them proves the node was reading all along.
    let mut good = payload;
    good[0] = abs_hil::can::e2e::crc(0x1100, &payload);
    let good_hex: String = good.iter().map(|b| format!("{b:02X}")).collect();
    assert!(Command::new("cansend").args([IFACE, &format!("100#{good_hex}")]).status().unwrap().success());
    // The node has read them once its status line counts them.
    ctrl.wait_for("rejected 5", |l| l.contains("rejected 5"));
    ctrl.signal("-INT");
    let (out, err) = ctrl.finish();
    assert!(out.status.success(), "{err}");
    let s = json(&out);
    assert_eq!(s["rejected_e2e"], 5, "{s}");
    assert!(s["frames_received"].as_u64().unwrap() >= 6);
}

/// Starts a controller (with `extra` arguments), then a plant on `scenario`
/// once the controller listens; returns when the controller is Running.
fn start_controller_then_plant(extra: &[&str], scenario: &Path) -> (Node, Node) {
    let mut args = vec!["controller", "--iface", IFACE];
    args.extend_from_slice(extra);
    let mut ctrl = Node::start(&args);
    ctrl.wait_for("controller started", |l| l.contains("controller started"));
    let plant = Node::start(&["plant", "--iface", IFACE, "--scenario", scenario.to_str().unwrap(), "--json"]);
    ctrl.wait_for("Running", |l| l.contains("Running"));
    (ctrl, plant)
}

/// A long, gentle stop: the faults strike mid-stop whatever the guest's speed.
fn long_stop() -> PathBuf {
    let p = std::env::temp_dir().join(format!("abs-hil-long-{}.toml", std::process::id()));
    std::fs::write(
        &p,
        "name = \"long-snow\"\ninitial_speed_kph = 60.0\nmax_time_s = 40.0\n[pedal]\npoints = [[0.0, 0.0], [0.2, 0.0], [0.25, 1.0]]\n[[road]]\nfrom_m = 0.0\nsurface = \"snow\"\n",
    )
    .unwrap();
    p
}

#[test]
fn killing_the_plant_puts_the_controller_in_degraded_mode() {
    require_vcan();
    let sc = long_stop();
    let (mut ctrl, plant) = start_controller_then_plant(&["--json"], &sc);
    // Mid-stop: ABS is working on the wheels.
    ctrl.wait_for("ABS active", |l| l.contains("abs [true"));
    plant.signal("-KILL");
    let _ = plant.finish();
    let warn = ctrl.wait_for("sensor timeout", |l| l.contains("sensor timeout"));
    assert!(warn.contains("degraded"), "{warn}");
    // The guest's jitter alone causes brief timeouts; a dead plant keeps the
    // controller degraded for a second, until it takes the stop as over and
    // re-arms (node::REARM_AFTER): Idle, sending nothing, until fresh frames.
    let idle = ctrl.wait_for("re-armed", |l| l.contains("the stop is over"));
    assert!(idle.contains("Idle"), "{idle}");
    ctrl.wait_for("idle status line", |l| l.contains("controller tick") && l.contains("state Idle"));
    ctrl.signal("-TERM");
    let (out, err) = ctrl.finish();
    assert!(out.status.success() && !err.contains("panicked"), "{err}");
    let s = json(&out);
    assert!(s["sensor_timeouts"][0].as_u64().unwrap() >= 1, "{s}");
    // At least half a second degraded: far more than jitter spells (a few
    // ticks each).
    assert!(s["degraded_ticks"].as_u64().unwrap() >= 500, "{s}");
    let _ = std::fs::remove_file(sc);
}

#[test]
fn killing_the_controller_puts_the_plant_in_its_safe_state() {
    require_vcan();
    let sc = long_stop();
    let (mut ctrl, mut plant) = start_controller_then_plant(&[], &sc);
    plant.wait_for("plant running", |l| l.contains("plant running"));
    ctrl.wait_for("ABS active", |l| l.contains("abs [true"));
    ctrl.signal("-KILL");
    let _ = ctrl.finish();
    let (out, err) = plant.finish();
    assert!(out.status.success() && !err.contains("panicked"), "{err}");
    let r = json(&out);
    let timeouts = r["duty_timeouts"].as_u64().unwrap();
    assert!(timeouts >= 1, "{r}");
    // A plant time later than the kill: the first status line ("plant t
    // 3.21 s ... duty timeouts N", once a second) that shows the final count
    // of duty timeouts. The last timeout is the kill's (no duty frame came
    // back after it; a jitter spell before the kill may have counted one
    // too), so that line was printed after the kill. Reading the first
    // status line after the kill instead races with the pipe: a line
    // printed just before it may still be on its way.
    let after_kill_s: f64 = err
        .lines()
        .filter_map(|l| l.split("plant t ").nth(1))
        .find(|l| l.contains(&format!("duty timeouts {timeouts} ")))
        .and_then(|l| l.split(' ').next()?.parse().ok())
        .unwrap_or_else(|| panic!("no status line with {timeouts} duty timeouts: {err}"));
    // The pedal-backup safe state still brings the vehicle to rest.
    assert_eq!(r["stopped"], true, "{r}");
    // ABS time is what the controller did before it died, not the dead
    // controller's last flags carried to the end of the stop.
    let brake = r["brake_start_s"].as_f64().unwrap();
    let stop_end = brake + r["stop_time_s"].as_f64().unwrap();
    assert!(stop_end > after_kill_s + 2.0, "the stop went on after the kill: {r}");
    for (w, t) in wheels(&r, "abs_active_time_s").iter().enumerate() {
        assert!(
            *t <= after_kill_s - brake,
            "wheel {w}: {t} s of ABS, the controller died before {after_kill_s} s: {r}"
        );
    }
    println!(
        "controller killed before t = {after_kill_s} s; stop ended at {stop_end:.2} s; ABS s {:?}",
        wheels(&r, "abs_active_time_s")
    );
    let _ = std::fs::remove_file(sc);
}

#[test]
fn the_controller_survives_the_interface_going_down_and_up() {
    require_vcan();
    let sc = long_stop();
    let (mut ctrl, plant) = start_controller_then_plant(&["--json"], &sc);
    let ip = |state: &str| assert!(Command::new("ip").args(["link", "set", IFACE, state]).status().unwrap().success());
    let _up = LinkUpOnDrop;
    ip("down");
    ctrl.wait_for("link down", |l| l.contains("CAN link down"));
    ip("up");
    // Back to normal: the socket reopens and fresh sensor frames flow again
    // on every input (the two lines may come in either order). Not "every
    // fault clear": a guest stall at the flap may latch a coil fault for
    // the run, which the flap does not undo.
    let (reopened, back) = ("CAN link reopened", "sensors back");
    let first = ctrl.wait_for("reopen or recovery", |l| l.contains(reopened) || l.contains(back));
    let other = if first.contains(reopened) { back } else { reopened };
    ctrl.wait_for(other, |l| l.contains(other));
    let (pout, perr) = plant.finish();
    assert!(!perr.contains("panicked"), "{perr}");
    assert!(pout.status.success(), "{perr}");
    ctrl.signal("-TERM");
    let (out, err) = ctrl.finish();
    assert!(out.status.success() && !err.contains("panicked"), "{err}");
    let s = json(&out);
    assert!(s["link_down_events"].as_u64().unwrap() >= 1 && s["reopens"].as_u64().unwrap() >= 1, "{s}");
    let _ = std::fs::remove_file(sc);
}

// ---- Bus logging: `abs-hil log`, `replay`, `--log` (docs/logging.md) ----

use abs_hil::log::{FrameKind, LogFrame};
use abs_hil::logger::{read_all, write_all, Channels};

/// A local tmpfs for log files: in the QEMU guest the host's /tmp is a 9p
/// share, too slow for a logger (or candump) at full bus load.
fn shm(name: &str) -> PathBuf {
    let dir = if Path::new("/dev/shm").is_dir() { PathBuf::from("/dev/shm") } else { std::env::temp_dir() };
    dir.join(format!("abs-hil-{}-{name}", std::process::id()))
}

/// What a round trip must keep: identifier, kind, flags and payload.
fn key(f: &LogFrame) -> (u32, bool, FrameKind, bool, usize, Vec<u8>) {
    (f.id, f.extended, f.kind, f.fd, f.len(), f.data().to_vec())
}

/// The marker frame `with_candump` sends to see candump listening.
fn is_marker(f: &LogFrame) -> bool {
    f.id == 0x7FF && !f.extended && f.data() == [1]
}

/// `abs-hil log` on vcan0 into `out`, started and listening.
fn start_logger(out: &Path) -> Node {
    let mut log = Node::start(&["log", "--iface", IFACE, "--out", out.to_str().unwrap(), "--json"]);
    let l = log.wait_for("logger listening", |l| l.contains("listening on"));
    assert!(l.contains("listen-only"), "{l}");
    log
}

/// The frame count of a logger status line ("log: N frames, ...").
fn status_frames(line: &str) -> Option<u64> {
    line.split("log: ").nth(1)?.split(' ').next()?.parse().ok()
}

impl Node {
    /// Waits until a status line of `abs-hil log` counts at least `n`
    /// frames, or `deadline` passes; the count last seen.
    fn wait_for_frames(&mut self, n: u64, deadline: Duration) -> u64 {
        let end = Instant::now() + deadline;
        let mut seen = 0;
        while seen < n {
            let left = end.saturating_duration_since(Instant::now());
            let Ok(l) = self.lines.recv_timeout(left) else { break };
            seen = status_frames(&l).unwrap_or(seen).max(seen);
            self.seen.push(l);
        }
        seen
    }

    /// SIGINT, then the logger's final counts (its JSON on stdout).
    fn stop_logger(self) -> serde_json::Value {
        self.signal("-INT");
        let (out, err) = self.finish();
        assert!(out.status.success() && !err.contains("panicked"), "abs-hil log: {err}");
        let summary = json(&out);
        // Its CPU cost (issue 11): user and system time per second of the
        // capture, of its thread and of the process.
        for k in ["thread_user_s_per_s", "thread_system_s_per_s", "process_user_s_per_s", "process_system_s_per_s"] {
            assert!(summary["cpu"][k].as_f64().is_some_and(|v| v >= 0.0), "no cpu.{k}: {summary}");
        }
        summary
    }
}

/// A log of our own to replay: 1000 frames 1 ms apart, standard and
/// extended identifiers, every length, remote frames.
fn replay_source(path: &Path) -> Vec<LogFrame> {
    let t0 = Duration::from_secs(1_700_000_000);
    let frames: Vec<LogFrame> = (0..1000u32)
        .map(|i| {
            let t = t0 + Duration::from_millis(u64::from(i));
            let data: Vec<u8> = (0..(i % 9) as u8).map(|b| b.wrapping_mul(31).wrapping_add(i as u8)).collect();
            match i % 10 {
                7 => LogFrame::remote_frame(t, 0x300 + i % 16, false, (i % 9) as u8).unwrap(),
                3 | 8 => LogFrame::data_frame(t, 0x1800_0000 | i, true, &data).unwrap(),
                _ => LogFrame::data_frame(t, 0x100 + i % 0x600, false, &data).unwrap(),
            }
        })
        .filter(|f| !is_marker(f))
        .collect();
    write_all(path, Channels::one(IFACE), &frames).unwrap();
    frames
}

/// Largest difference between the gaps of two recordings of the same frames, µs.
fn max_gap_error_us(a: &[LogFrame], b: &[LogFrame]) -> f64 {
    let gaps = |v: &[LogFrame]| -> Vec<f64> {
        v.windows(2).map(|w| w[1].timestamp.as_secs_f64() - w[0].timestamp.as_secs_f64()).collect()
    };
    gaps(a).iter().zip(gaps(b)).map(|(x, y)| (x - y).abs() * 1e6).fold(0.0, f64::max)
}

#[test]
fn canplayer_into_abs_hil_log_and_abs_hil_replay_into_candump_round_trip() {
    require_vcan();
    let src = shm("replay-src.log");
    let original = replay_source(&src);
    let want: Vec<_> = original.iter().map(key).collect();

    // canplayer plays our .log; abs-hil log records it.
    let rec = shm("replay-rec.log");
    let mut logger = start_logger(&rec);
    let st = Command::new("canplayer").args(["-I", src.to_str().unwrap()]).status().expect("canplayer (can-utils)");
    assert!(st.success(), "canplayer failed");
    let n = logger.wait_for_frames(want.len() as u64, WAIT);
    let r = logger.stop_logger();
    let got = read_all(&rec).unwrap();
    assert_eq!(got.iter().map(key).collect::<Vec<_>>(), want, "canplayer -> abs-hil log: {n} frames seen; {r}");
    assert_eq!(r["dropped"], 0, "{r}");
    assert!(got.iter().all(|f| f.timestamp > Duration::from_secs(1_600_000_000)), "kernel (Unix) timestamps");
    println!(
        "canplayer -> abs-hil log: {} frames equal; gaps off by at most {:.0} us",
        got.len(),
        max_gap_error_us(&got, &original)
    );

    // abs-hil replay plays it; candump -L records it.
    let dump = shm("replay-candump.log");
    let mut replay_err = String::new();
    with_candump(&dump, || {
        let out = Command::new(BIN).args(["replay", src.to_str().unwrap(), "--iface", IFACE]).output().unwrap();
        replay_err = String::from_utf8_lossy(&out.stderr).into_owned();
        assert!(out.status.success(), "replay: {replay_err}");
        // candump writes a line per frame: wait for all of them.
        let end = Instant::now() + WAIT;
        while read_all(&dump).unwrap().iter().filter(|f| !is_marker(f)).count() < want.len() && Instant::now() < end {
            std::thread::yield_now();
        }
    });
    let got: Vec<LogFrame> = read_all(&dump).unwrap().into_iter().filter(|f| !is_marker(f)).collect();
    assert_eq!(got.iter().map(key).collect::<Vec<_>>(), want, "abs-hil replay -> candump; replay said {replay_err}");
    assert!(replay_err.contains(&format!("{} frames sent", want.len())), "{replay_err}");
    println!(
        "abs-hil replay -> candump -L: {} frames equal; gaps off by at most {:.0} us; {}",
        got.len(),
        max_gap_error_us(&got, &original),
        replay_err.trim()
    );
    for f in [src, rec, dump] {
        let _ = std::fs::remove_file(f);
    }
}

/// The frames of a candump -L capture and its last DROPCOUNT total.
fn candump_capture(path: &Path) -> (Vec<LogFrame>, u64) {
    let text = std::fs::read_to_string(path).unwrap();
    let drops = text
        .lines()
        .filter_map(|l| l.split("total drops ").nth(1))
        .filter_map(|t| t.trim_end_matches(')').trim().parse::<u64>().ok())
        .max()
        .unwrap_or(0);
    (read_all(path).unwrap(), drops)
}

#[test]
fn abs_hil_log_records_a_full_load_flood_without_a_drop() {
    require_vcan();
    const N: usize = 100_000;
    let ours = shm("flood.log");
    let theirs = shm("flood-candump.log");
    let mut logger = start_logger(&ours);
    let mut cangen_ok = false;
    with_candump(&theirs, || {
        // Fixed identifier, 8 bytes, incrementing payload: every frame distinct.
        let st = Command::new("cangen")
            .args([IFACE, "-g", "0", "-n", &N.to_string(), "-I", "123", "-L", "8", "-D", "i", "-p", "1000"])
            .status()
            .expect("cangen (can-utils)");
        cangen_ok = st.success();
        // Give candump (the yardstick) the time to write what it has read:
        // until its file has all frames, or has not grown for 2 s.
        let end = Instant::now() + WAIT;
        let (mut size, mut grew) = (0, Instant::now());
        while Instant::now() < end && grew.elapsed() < Duration::from_secs(2) {
            let now = std::fs::metadata(&theirs).map(|m| m.len()).unwrap_or(0);
            if now != size {
                (size, grew) = (now, Instant::now());
                if read_all(&theirs).is_ok_and(|v| v.len() > N) {
                    break;
                }
            }
            std::thread::yield_now();
        }
    });
    let seen = logger.wait_for_frames(N as u64, Duration::from_secs(120));
    let r = logger.stop_logger();
    let got: Vec<LogFrame> = read_all(&ours).unwrap().into_iter().filter(|f| f.id == 0x123).collect();
    let distinct: std::collections::BTreeSet<Vec<u8>> = got.iter().map(|f| f.data().to_vec()).collect();
    let (cd, cd_drops) = candump_capture(&theirs);
    let cd_count = cd.iter().filter(|f| f.id == 0x123).count();
    println!(
        "flood of {N} frames (cangen -g 0, exit ok: {cangen_ok}): abs-hil log recorded {} ({} distinct), \
         reported {} dropped, receive buffer {} KiB; candump -L recorded {cd_count}, its DROPCOUNT total {cd_drops}",
        got.len(),
        distinct.len(),
        r["dropped"],
        r["rcvbuf_bytes"].as_u64().unwrap_or(0) / 1024
    );
    assert!(cangen_ok, "cangen did not send all {N} frames");
    assert_eq!(r["dropped"], 0, "the logger reports drops: {r}");
    assert_eq!((got.len(), distinct.len()), (N, N), "every frame, once (last status: {seen}): {r}");
    for f in [ours, theirs] {
        let _ = std::fs::remove_file(f);
    }
}

#[test]
fn bench_with_log_writes_a_blf_of_the_whole_bus() {
    require_vcan();
    let blf = shm("bench.blf");
    let out = Command::new(BIN)
        .args(["bench", "--iface", IFACE, "--scenario", "wet-jennite", "--json", "--log", blf.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(out.status.success(), "bench --log: {}", String::from_utf8_lossy(&out.stderr));
    assert_good_wet_jennite_stop(&json(&out), "bench --log");
    let frames = read_all(&blf).unwrap();
    let mut per_id: std::collections::BTreeMap<u32, usize> = Default::default();
    for f in &frames {
        *per_id.entry(f.id).or_default() += 1;
    }
    println!("bench --log {}: {} frames, per id {per_id:X?}", blf.display(), frames.len());
    for m in abs_hil::can::scaling::MESSAGES.iter().filter(|m| m.cycle_time_ms == 1) {
        let n = per_id.get(&m.id).copied().unwrap_or(0);
        assert!(n > 1000, "{} (0x{:03X}): {n} frames", m.name, m.id);
    }
    // Kernel receive timestamps: Unix times. The two node threads send from
    // two CPUs, whose receive paths stamp and queue independently, so the
    // order of stamps may differ slightly from the order of arrival.
    assert!(frames.iter().all(|f| f.timestamp > Duration::from_secs(1_600_000_000)), "Unix timestamps");
    let back_us = frames
        .windows(2)
        .map(|w| w[0].timestamp.saturating_sub(w[1].timestamp).as_secs_f64() * 1e6)
        .fold(0.0, f64::max);
    println!("bench --log: largest step back in time between consecutive frames {back_us:.0} us");
    let _ = std::fs::remove_file(blf);
}

// ---- The real-time tick allocates nothing on sockets (issue 11) ----

use abs_hil::hil::nodes::{ControllerRt, PlantRt};
use abs_hil::hil::open_for;
use abs_hil::linux_can::SocketCanBus;
use counting_alloc::{allocations, Counting};
use driven::{nodes, run, Driven, TICKS, WARM_UP};

#[global_allocator]
static ALLOC: Counting = Counting;

fn set_link(state: &str) {
    assert!(Command::new("ip").args(["link", "set", IFACE, state]).status().unwrap().success());
}

/// Sets the link up again when a test that took it down ends, passed or
/// failed: a test that panics with vcan0 down must not fail every test
/// after it.
struct LinkUpOnDrop;

impl Drop for LinkUpOnDrop {
    fn drop(&mut self) {
        let _ = Command::new("ip").args(["link", "set", IFACE, "up"]).status();
    }
}

type OnVcan<N> = Driven<N, SocketCanBus>;

/// Both nodes on their own sockets on vcan0, as their processes open them;
/// with `reopen_at_once`, a lost link is retried on every send and receive.
fn on_vcan(reopen_at_once: bool) -> (OnVcan<PlantRt>, OnVcan<ControllerRt>) {
    require_vcan();
    let (plant, ctrl) = nodes();
    let open = |node| {
        let mut bus = open_for(IFACE, abs_hil::can::rig::Rig::builtin(), node).unwrap();
        if reopen_at_once {
            bus.set_backoff(Duration::ZERO);
        }
        bus
    };
    (Driven::new(plant, open(abs_hil::can::PLANT)), Driven::new(ctrl, open(abs_hil::can::CONTROLLER)))
}

#[test]
fn both_nodes_tick_10000_times_over_vcan_without_allocating() {
    let (mut plant, mut ctrl) = on_vcan(false);
    run(&mut plant, &mut ctrl, 0..WARM_UP, |_| {});
    plant.drain();
    ctrl.drain();
    let (n, ()) = allocations(|| run(&mut plant, &mut ctrl, WARM_UP..WARM_UP + TICKS, |_| {}));
    assert_eq!(n, 0, "{n} allocations in {TICKS} ticks of both nodes on {IFACE}");
    // The frames went through the kernel both ways.
    let (p, c) = (plant.bus.stats, ctrl.bus.stats);
    assert!(p.tx >= 3 * TICKS && c.tx >= TICKS && p.rx > 0 && c.rx > 0, "{p:?} {c:?}");
    assert_eq!(ctrl.node.node.state(), abs_hil::can::codec::NodeState::Running);
}

#[test]
fn link_recovery_over_vcan_allocates_nothing() {
    // Reopen on every tick: each attempt opens, binds and sets up a socket
    // on the down interface (that succeeds), then finds the link down.
    let (mut plant, mut ctrl) = on_vcan(true);
    run(&mut plant, &mut ctrl, 0..WARM_UP, |_| {});
    let _up = LinkUpOnDrop;
    set_link("down");
    let ticks = |from: u64| from..from + TICKS / 2;
    let (down, ()) = allocations(|| run(&mut plant, &mut ctrl, ticks(WARM_UP), |_| {}));
    let attempts = plant.bus.reopen_attempts();
    set_link("up");
    let (up, ()) = allocations(|| run(&mut plant, &mut ctrl, ticks(WARM_UP + TICKS / 2), |_| {}));
    assert_eq!((down, up), (0, 0), "allocations while down, and after the link came back");
    let (p, c) = (plant.bus.stats, ctrl.bus.stats);
    assert!(attempts >= TICKS / 2, "only {attempts} reopen attempts while down");
    assert!(p.up && c.up && p.link_down_events >= 1 && p.reopens >= 1, "{p:?}");
    assert!(c.link_down_events >= 1 && c.reopens >= 1, "{c:?}");
}

#[test]
fn after_a_link_flap_frames_flow_again_within_50_ticks() {
    // The default backoff, as the node processes run. Recovery is measured
    // in ticks of the loop (docs/hil.md, "Link recovery"): these ticks run
    // unpaced, far faster than 1 ms each, so only the link event can end
    // the wait this soon; the backoff, in wall time, bounds the rest.
    assert!(abs_hil::linux_can::BACKOFF_MAX <= Duration::from_millis(50));
    let (mut plant, mut ctrl) = on_vcan(false);
    run(&mut plant, &mut ctrl, 0..WARM_UP, |_| {});
    assert!(!ctrl.node.node.faults.any(), "{:?}", ctrl.node.node.faults);
    let _up = LinkUpOnDrop;
    set_link("down");
    // Down long enough for both nodes to have seen it, and for the backoff
    // to have grown: a few failed reopens each.
    let mut k = WARM_UP;
    while plant.bus.reopen_attempts() < 4 || ctrl.bus.reopen_attempts() < 4 || plant.bus.stats.up || ctrl.bus.stats.up {
        run(&mut plant, &mut ctrl, k..k + 1, |_| {});
        k += 1;
        assert!(k < WARM_UP + 10_000_000, "the nodes never saw the link down");
    }
    // Sensors stale while the link is down: degraded, or, once no input
    // has come for a second of ticks (these run unpaced, far faster than
    // 1 ms each), re-armed and waiting in Idle (node::REARM_AFTER).
    let idle = ctrl.node.node.state() == abs_hil::can::codec::NodeState::Idle;
    assert!(ctrl.node.node.faults.any() || (idle && ctrl.node.node.rearms > 0), "sensors stale while the link is down");
    let (p_rx, c_rx) = (plant.bus.stats.rx, ctrl.bus.stats.rx);
    set_link("up");
    let up_at = k;
    while plant.bus.stats.rx == p_rx || ctrl.bus.stats.rx == c_rx || ctrl.node.node.faults.any() {
        run(&mut plant, &mut ctrl, k..k + 1, |_| {});
        k += 1;
        assert!(
            k - up_at <= 50,
            "no recovery within 50 ticks of the link coming back: {:?} {:?}",
            plant.bus.stats,
            ctrl.bus.stats
        );
    }
    println!("link flap: frames both ways and faults clear {} ticks after `ip link set up`", k - up_at);
    let (p, c) = (plant.bus.stats, ctrl.bus.stats);
    assert!(p.link_down_events >= 1 && p.reopens >= 1 && c.link_down_events >= 1 && c.reopens >= 1, "{p:?} {c:?}");
}

// ---- Frames that pass E2E but cannot be true (issue 10 item 2) ----

/// A `bench` wet-jennite stop over vcan; with `flood_gap_ms`, `cangen`
/// sends random 8-byte frames on 0x100 (WheelSpeeds) the whole time.
fn bench_stop(flood_gap_ms: Option<&str>) -> serde_json::Value {
    let mut flood = flood_gap_ms.map(|gap| {
        // At the lowest CPU priority: in the emulated guest (2 vCPUs on a
        // shared host) a cangen waking 1000 times a second otherwise takes
        // CPU time from the node threads, and the stop then measures CPU
        // contention (missed deadlines, sensor timeouts), not the frames.
        Command::new("nice")
            .args(["-n", "19", "cangen", IFACE, "-I", "100", "-L", "8", "-D", "r", "-g", gap])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("cangen (can-utils)")
    });
    let out =
        Command::new(BIN).args(["bench", "--iface", IFACE, "--scenario", "wet-jennite", "--json"]).output().unwrap();
    if let Some(f) = flood.as_mut() {
        let _ = f.kill();
        let _ = f.wait();
    }
    assert!(out.status.success(), "bench failed: {}", String::from_utf8_lossy(&out.stderr));
    json(&out)
}

/// One flooded stop: the report, with what the controller saw printed.
fn flooded_stop(gap: &str, clean: &serde_json::Value) -> serde_json::Value {
    let r = bench_stop(Some(gap));
    let d0 = clean["stopping_distance_m"].as_f64().unwrap();
    let d = r["stopping_distance_m"].as_f64().unwrap();
    let c = &r["hil"]["controller"];
    println!(
        "flood cangen -g {gap} on 0x100: {d:.2} m against {d0:.2} m without ({:+.2} %); lock s {:?}; \
         controller: rejected by E2E {}, implausible {}, held {}, too fast {}, counter anomalies {}, \
         sensor timeouts {}, degraded ticks {}, missed deadlines {} (clean run: {})",
        (d / d0 - 1.0) * 100.0,
        wheels(&r, "lock_time_s"),
        c["rejected_e2e"],
        c["implausible"],
        c["held"],
        c["too_fast"],
        c["counter_anomalies"],
        c["sensor_timeouts"],
        c["degraded_ticks"],
        c["missed_deadlines"],
        clean["hil"]["controller"]["missed_deadlines"],
    );
    r
}

#[test]
fn a_random_flood_on_wheel_speeds_is_rejected_flagged_and_the_stop_completes() {
    require_vcan();
    let clean = bench_stop(None);
    // A second sender at half the sensors' rate (the rate of the attack
    // issue 10 measured).
    let r = flooded_stop("2", &clean);
    assert_eq!(r["stopped"], true, "{r}");
    let c = &r["hil"]["controller"];
    // The flood reached the controller, and was seen for what it is.
    assert!(c["rejected_e2e"].as_u64().unwrap() > 100, "{c}");
    assert!(c["too_fast"][0].as_u64().unwrap() > 0, "a second sender on 0x100: {c}");
}

/// Issue 10's acceptance for the flood: `cangen -g 1` and `-g 2` on 0x100
/// (1000 and 500 random frames a second) change the stop by less than 5 %
/// and lock no wheel. Until three fixes it failed in the guest (+19-133 %,
/// locks of seconds): a run's first frame was taken unchecked (a forged one
/// seeded the speed estimate); a late sender back in sequence left the
/// E2E resync open (a forged counter could then claim any gap and widen
/// the plausibility window); and a sender a few ms late (no timeout) left
/// a window of 20 rad/s per ms that a forged frame passed (+22 %, once in
/// a few runs). tests/plausibility.rs has all three in process.
#[test]
fn a_random_flood_on_wheel_speeds_changes_the_stop_by_less_than_5_percent_and_locks_no_wheel() {
    require_vcan();
    let clean = bench_stop(None);
    let d0 = clean["stopping_distance_m"].as_f64().unwrap();
    for gap in ["1", "2"] {
        let r = flooded_stop(gap, &clean);
        let d = r["stopping_distance_m"].as_f64().unwrap();
        assert_eq!(r["stopped"], true, "{r}");
        assert!((d / d0 - 1.0).abs() < 0.05, "flood -g {gap}: {d} m against {d0} m");
        for (w, t) in wheels(&r, "lock_time_s").iter().enumerate() {
            assert!(*t <= 0.1, "flood -g {gap}: wheel {w} locked {t} s");
        }
    }
}

/// A node's socket holds a stall of a second and more: 2,000 frames sent
/// while nobody reads (a node's thread stalled by the guest, as in the CI
/// soak's pause stops) are all there when it reads again. The kernel's
/// default receive buffer (208 KiB) keeps about 270 of them and drops the
/// rest.
#[test]
fn a_node_socket_keeps_every_frame_of_a_long_stall() {
    use abs_hil::bus::CanBus;
    use abs_hil::can::CanFrame;
    use abs_hil::linux_can::SocketCanBus;
    use embedded_can::{Frame, StandardId};
    require_vcan();
    const ID: u16 = 0x5A5;
    const N: u32 = 2000;
    let mut reader = SocketCanBus::open(IFACE, &[u32::from(ID)]).unwrap();
    let mut writer = SocketCanBus::open(IFACE, &[0x7FF]).unwrap();
    let id = StandardId::new(ID).unwrap();
    for k in 0..N {
        writer.send(&CanFrame::from_parts(id, &k.to_le_bytes()).unwrap()).unwrap();
    }
    let mut next = 0_u32;
    while let Some(rx) = reader.try_recv().unwrap() {
        let data = rx.frame.data();
        assert_eq!(
            u32::from_le_bytes(data[..4].try_into().unwrap()),
            next,
            "frames out of order or lost before {next}"
        );
        next += 1;
    }
    assert_eq!(next, N, "the socket kept {next} of {N} frames sent while it was not read");
}
