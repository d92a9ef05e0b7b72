#![allow(clippy::unwrap_used)] // test helpers: a failed unwrap is a failed test
//! Rig profiles and the packing plan: every signal of the example rig's DBC
//! round-trips, our plan packs our DBC exactly as dbc-codegen does, our own
//! DBC as a profile gives the built-in frames to the byte, and every class
//! of bad profile is refused with exit 2, naming the file and the key.

use abs_hil::can::plan::{Encoding, Plan};
use abs_hil::can::{messages as m, E2eSender};
use abs_hil::rig::{profile, Group, Rig, Values, SIGNALS};
use embedded_can::Frame;
use proptest::prelude::*;
use std::path::Path;
use std::process::Command;

const EXAMPLE: &str = "docs/examples/rig/brake_ecu.toml";
const EXAMPLE_DBC: &str = "docs/examples/rig/brake_ecu.dbc";
/// The example rig on CAN FD: frames of 16 and 64 bytes.
const FD_EXAMPLE: &str = "docs/examples/rig/brake_ecu_fd.toml";
const FD_EXAMPLE_DBC: &str = "docs/examples/rig/brake_ecu_fd.dbc";

fn example_plan() -> Plan {
    Plan::from_dbc(&std::fs::read_to_string(EXAMPLE_DBC).unwrap(), EXAMPLE_DBC).unwrap()
}

fn fd_plan() -> Plan {
    Plan::from_dbc(&std::fs::read_to_string(FD_EXAMPLE_DBC).unwrap(), FD_EXAMPLE_DBC).unwrap()
}

/// A raw value of a signal inside its DBC range, from a random u64.
fn raw_in_range(sc: &abs_hil::can::Scaling, r: u64) -> i64 {
    let span = (sc.raw_max as i128 - sc.raw_min as i128 + 1) as u128;
    (sc.raw_min as i128 + (u128::from(r) % span) as i128) as i64
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    /// Every signal of every message of the example DBCs (Motorola and
    /// Intel, signed, a 29-bit identifier, a multiplexed message, a float,
    /// CAN FD payloads of 16 and 64 bytes) holds any in-range value through
    /// encode and decode, and writing one signal never disturbs another.
    #[test]
    fn every_example_signal_round_trips(seeds in proptest::collection::vec(any::<u64>(), 16), fill in any::<u8>()) {
        let (plan, fd) = (example_plan(), fd_plan());
        for msg in plan.messages.iter().chain(&fd.messages) {
            let muxes: Vec<Option<u64>> = match msg.multiplexor {
                None => vec![None],
                Some(_) => {
                    let mut v: Vec<u64> = msg.signals.iter().filter_map(|s| s.mux).collect();
                    v.dedup();
                    v.into_iter().map(Some).collect()
                }
            };
            for mux in muxes {
                let mut data = vec![fill; msg.size];
                let carried: Vec<usize> = (0..msg.signals.len())
                    .filter(|&i| msg.signals[i].mux.is_none() || msg.signals[i].mux == mux)
                    .filter(|&i| Some(i) != msg.multiplexor)
                    .collect();
                if let (Some(x), Some(v)) = (msg.multiplexor, mux) {
                    msg.signals[x].put_raw(&mut data, v);
                }
                let mut want = Vec::new();
                for (k, &i) in carried.iter().enumerate() {
                    let s = &msg.signals[i];
                    let value = match s.encoding {
                        Encoding::Integer => s.scaling.physical(raw_in_range(&s.scaling, seeds[k % seeds.len()])),
                        _ => (seeds[k % seeds.len()] % 2_000_001) as f64 / 1000.0 - 1000.0,
                    };
                    s.encode(&mut data, value);
                    want.push((i, value));
                }
                for (i, value) in want {
                    let s = &msg.signals[i];
                    let got = s.decode(&data);
                    let tol = if s.encoding == Encoding::Integer { s.scaling.factor.abs() * 1e-6 } else { value.abs() * 1e-6 };
                    prop_assert!((got - value).abs() <= tol, "{}.{}: wrote {value}, read {got}", msg.name, s.name);
                    prop_assert!(msg.carries(i, &data));
                }
            }
        }
    }

    /// Our packing plan places our own DBC's signals where the dbc-codegen
    /// types (the independent, generated implementation) read them, for
    /// random raw values of every signal.
    #[test]
    fn our_plan_packs_our_dbc_where_dbc_codegen_reads_it(raws in proptest::collection::vec(any::<u64>(), 24)) {
        let plan = Plan::from_dbc(include_str!("../dbc/abs_hil.dbc"), "abs_hil.dbc").unwrap();
        for msg in &plan.messages {
            let mut ours = vec![0u8; msg.size];
            for (k, s) in msg.signals.iter().enumerate() {
                let raw = raw_in_range(&s.scaling, raws[k % raws.len()]);
                s.put_raw(&mut ours, raw as u64);
            }
            let id = embedded_can::Id::Standard(embedded_can::StandardId::new(msg.id as u16).unwrap());
            // A dbc-codegen raw getter reads what the plan wrote, on a
            // multi-bit signal of every message (the signed one included).
            let raw = |name: &str| msg.signal(name).unwrap().1.layout.get(&ours);
            let (theirs, name) = match m::Messages::from_can_message(id, &ours).unwrap() {
                m::Messages::WheelSpeeds(f) => (i64::from(f.speed_rl_raw_val()), "SpeedRl"),
                m::Messages::EcbCurrents(f) => (i64::from(f.current_fl_raw_val()), "CurrentFl"),
                m::Messages::ChassisSensors(f) => (i64::from(f.long_accel_raw_val()), "LongAccel"),
                m::Messages::PwmDuty(f) => (i64::from(f.duty_fr_raw_val()), "DutyFr"),
                m::Messages::ControllerStatus(f) => (i64::from(f.slip_rr_raw_val()), "SlipRr"),
                m::Messages::ControllerTorque(f) => (i64::from(f.torque_cmd_fl_raw_val()), "TorqueCmdFl"),
                m::Messages::WheelTorques(f) => (i64::from(f.torque_rr_raw_val()), "TorqueRr"),
                m::Messages::VehicleTruth(f) => (i64::from(f.distance_raw_val()), "Distance"),
            };
            prop_assert_eq!(theirs, raw(name), "{}.{}", msg.name, name);
        }
    }

    /// Our own DBC read as a rig profile file encodes every group to the
    /// same bytes as the built-in profile, and decodes them to the same
    /// values.
    #[test]
    fn our_dbc_as_a_profile_is_the_builtin_to_the_byte(vals in proptest::collection::vec(-50.0f64..300.0, SIGNALS.len())) {
        let file = profile::load(Path::new("docs/examples/rig/abs_hil.toml"), 0.385).unwrap();
        let builtin = Rig::builtin();
        let mut v = Values::default();
        v.0.copy_from_slice(&vals);
        for g in Group::ALL {
            let (mut t1, mut t2) = (E2eSender::default(), E2eSender::default());
            for _ in 0..3 {
                let a = builtin.encode(g, &v, Some(&mut t1)).unwrap();
                let b = file.encode(g, &v, Some(&mut t2)).unwrap();
                prop_assert_eq!(a, b, "{:?}", g);
                prop_assert_eq!(builtin.decode(&a).unwrap(), file.decode(&b).unwrap());
            }
        }
    }
}

#[test]
fn the_example_profile_converts_units_and_protects_its_frames() {
    let rig = profile::load(Path::new(EXAMPLE), 0.385).unwrap();
    let mut v = Values::default();
    // 100 km/h on a 0.385 m wheel.
    let omega = 100.0 / 3.6 / 0.385;
    v.set_wheels(abs_hil::rig::Sig::WheelSpeedFl, [omega; 4]);
    let mut tx = E2eSender::default();
    let f = rig.encode(Group::WheelSpeeds, &v, Some(&mut tx)).unwrap();
    assert_eq!(f.raw_id(), 0x1A0);
    // WS_FL, big-endian, 0.05 km/h per bit: 2000 = 0x7D0 in the first 12 bits.
    assert_eq!((f.data()[0], f.data()[1] >> 4), (0x7D, 0x0));
    let mut back = Values::default();
    rig.decode_values(&f, &mut back).unwrap();
    assert!((back.get(abs_hil::rig::Sig::WheelSpeedRr) - omega).abs() < 0.05 / 3.6 / 0.385);
    // The CRC in the last byte covers the data ID and the other seven bytes.
    assert_eq!(f.data()[7], abs_hil::can::e2e::crc_except(0x01A0, f.data(), 7));
    // The duty command goes on a 29-bit identifier, its counter runs to 255.
    v.set_wheels(abs_hil::rig::Sig::DutyFl, [0.5; 4]);
    let d = rig.encode(Group::Duty, &v, Some(&mut tx)).unwrap();
    assert!(d.is_extended());
    assert_eq!(d.raw_id(), 0x18FF_1020);
    assert_eq!(d.data()[0], 100, "50 % at 0.5 % per bit");
    let (mi, _) = rig.plan.message("ECB_CMD").unwrap();
    assert_eq!(rig.e2e(mi).unwrap().counter_max, 255);
    // Optional groups the rig leaves out are not sent.
    assert!(rig.encode(Group::Truth, &v, None).is_none());
    assert_eq!(rig.cycle_ms(rig.plan.message("ECU_STATUS").unwrap().0), 50, "the profile's override");
    assert_eq!(rig.cycle_ms(rig.plan.message("WHL_SPD").unwrap().0), 10, "the DBC's GenMsgCycleTime");
}

#[test]
fn the_fd_example_packs_past_byte_8_and_protects_64_byte_frames() {
    use abs_hil::can::e2e::{crc_except, E2eCheck, E2eReceiver};
    use abs_hil::rig::Sig;
    let rig = profile::load(Path::new(FD_EXAMPLE), 0.385).unwrap();
    assert!(rig.uses_fd());
    let omega = 100.0 / 3.6 / 0.385;
    let mut v = Values::default();
    v.set_wheels(Sig::WheelSpeedFl, [omega, omega * 0.5, omega * 0.25, 0.0]);
    v.set_wheels(Sig::EcbCurrentFl, [12.345, 0.0, 1.0, 40.0]);
    v.set_wheels(Sig::DutyFl, [0.5, 0.25, 1.0, 0.0]);
    let mut tx = E2eSender::default();
    let mut rx_tx = E2eSender::default();
    let ws = rig.encode(Group::WheelSpeeds, &v, Some(&mut tx)).unwrap();
    // 16 bytes, CAN FD with the bit-rate switch; WS_FL Intel at 0.01 km/h.
    assert_eq!((ws.raw_id(), ws.data().len(), ws.is_fd(), ws.is_brs()), (0x1B0, 16, true, true));
    assert_eq!(u16::from_le_bytes([ws.data()[0], ws.data()[1]]), 10_000);
    // The CRC in byte 15 covers the data ID and the 15 other bytes; the
    // counter sits in byte 13.
    assert_eq!(ws.data()[15], crc_except(0x01B0, ws.data(), 15));
    let (mi, _) = rig.plan.message("WHL_SPD_FD").unwrap();
    let (data_id, layout) = rig.e2e_layout(mi).unwrap();
    let mut rx = E2eReceiver::with_layout(data_id, 1, layout);
    assert_eq!(rx.check(ws.data()), E2eCheck::Ok);
    let next = rig.encode(Group::WheelSpeeds, &v, Some(&mut tx)).unwrap();
    assert_eq!((rig.counter_of(&ws), rig.counter_of(&next)), (Some(0), Some(1)));
    assert_eq!(rx.check(next.data()), E2eCheck::Ok, "the next counter");
    let mut bad = next.data().to_vec();
    bad[10] ^= 0x40;
    assert!(matches!(rx.check(&bad), E2eCheck::WrongCrc { .. }), "a flipped bit past byte 8");
    // A stuck sender's copy keeps its FD framing and a valid CRC.
    let stuck = rig.with_counter(&next, 7).unwrap();
    assert_eq!((stuck.is_fd(), stuck.is_brs(), rig.counter_of(&stuck)), (true, true, Some(7)));
    assert_eq!(stuck.data()[15], crc_except(0x01B0, stuck.data(), 15));
    // Currents: FD without the bit-rate switch, big-endian mA.
    let cur = rig.encode(Group::EcbCurrents, &v, Some(&mut rx_tx)).unwrap();
    assert_eq!((cur.data().len(), cur.is_fd(), cur.is_brs()), (16, true, false));
    assert_eq!(u16::from_be_bytes([cur.data()[0], cur.data()[1]]), 12_345);
    // Duty: a 64-byte frame on a 29-bit identifier, CRC in the last byte.
    let duty = rig.encode(Group::Duty, &v, Some(&mut tx)).unwrap();
    assert_eq!((duty.raw_id(), duty.is_extended(), duty.data().len()), (0x18FF_1040, true, 64));
    assert_eq!(u16::from_le_bytes([duty.data()[2], duty.data()[3]]), 2_500, "25 % at 0.01 % per bit");
    assert_eq!(duty.data()[63], crc_except(0x0BEF, duty.data(), 63));
    for (f, sig, want) in
        [(&ws, Sig::WheelSpeedFr, omega * 0.5), (&cur, Sig::EcbCurrentRr, 40.0), (&duty, Sig::DutyRl, 1.0)]
    {
        let mut back = Values::default();
        rig.decode_values(f, &mut back).unwrap();
        assert!((back.get(sig) - want).abs() < 2e-3 * want.max(1.0), "{sig:?}: {} for {want}", back.get(sig));
    }
    // A classic frame of the right identifier but 8 bytes is refused.
    let short = abs_hil::can::CanFrame::from_parts(ws.id(), &ws.data()[..8]).unwrap();
    assert!(rig.decode_values(&short, &mut Values::default()).is_err());
}

#[test]
fn the_fd_example_stops_in_process_as_well_as_the_classic_one() {
    let (classic, fd) = (config_on(EXAMPLE), config_on(FD_EXAMPLE));
    for name in ["wet-jennite", "snow", "split-mu", "high-to-low"] {
        let sc = Scenario::load(name).unwrap();
        let (builtin, _) = report(&Config::default(), &sc, 3);
        let (r, frames) = report(&fd, &sc, 3);
        let (c, _) = report(&classic, &sc, 3);
        let s = &r.score;
        assert!(s.stopped, "{name}: not stopped");
        let lock = s.lock_time_s.0.iter().copied().fold(0.0, f64::max);
        assert!(lock <= 0.1, "{name}: a wheel locked {lock} s on the FD rig");
        // 1 ms wheel speeds at 0.01 km/h, 5 ms currents, 10 ms pedal.
        let ratio = s.stopping_distance_ratio;
        let (ours, cl) = (builtin.score.stopping_distance_ratio, c.score.stopping_distance_ratio);
        assert!(ratio < ours * 1.03 && ratio < cl * 1.03, "{name}: FD {ratio}, built in {ours}, classic rig {cl}");
        // The FD messages go as FD frames, the classic one as classic.
        let fd_of = |id: u32| frames.iter().filter(|f| f.id == id).all(|f| f.fd);
        assert!(fd_of(0x1B0) && fd_of(0x1B2) && fd_of(0x18FF_1040), "{name}");
        assert!(frames.iter().filter(|f| f.id == 0x2C0).all(|f| !f.fd), "{name}");
        assert!(frames.iter().any(|f| f.len() == 64), "{name}: no 64-byte duty frame");
    }
}

#[test]
fn rig_check_counts_can_fd_frames_at_both_bit_rates() {
    use abs_hil::rig::cmd::worst_case_fd_bits;
    // Standard identifier: 17 arbitration bits + 4 stuff + 13 of tail; 16
    // data bytes: 133 + 33 stuff + 27 (CRC-17 field); 64: 517 + 129 + 32.
    assert_eq!(worst_case_fd_bits(16, false), (34, 193));
    assert_eq!(worst_case_fd_bits(64, true), (57, 678));
    let out = Command::new(env!("CARGO_BIN_EXE_abs-hil")).args(["rig", "check", FD_EXAMPLE]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("| 0x1B0 | WHL_SPD_FD | 16 | 1 | plant | WheelSpeeds |"), "{text}");
    assert!(text.contains("| 34 + 193 (FD, BRS) |") && text.contains("| 34 + 193 (FD) |"), "{text}");
    // Per ms at 1 Mbit/s nominal, 5 Mbit/s data: duty 57 + 678/5, speeds
    // 34 + 193/5, currents (no BRS) 227 / 5, chassis 95 / 10, status 75 / 50.
    let us_per_ms = 57.0 + 135.6 + 34.0 + 38.6 + 45.4 + 9.5 + 1.5;
    let want = format!("worst-case bus load at 1000 kbit/s, CAN FD data phase 5000 kbit/s: {:.1} %", us_per_ms / 10.0);
    assert!(text.contains(&want), "{want}\n{text}");
}

/// Runs `abs-hil rig check` on a profile written next to a copy of the
/// example DBC; returns the exit code and stderr.
fn check(profile_text: &str) -> (i32, String) {
    let dir = tempfile::tempdir().unwrap();
    std::fs::copy(EXAMPLE_DBC, dir.path().join("brake_ecu.dbc")).unwrap();
    let p = dir.path().join("bad.toml");
    std::fs::write(&p, profile_text).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_abs-hil")).args(["rig", "check"]).arg(&p).output().unwrap();
    (out.status.code().unwrap_or(-1), String::from_utf8_lossy(&out.stderr).into_owned())
}

fn example_with(from: &str, to: &str) -> String {
    let text = std::fs::read_to_string(EXAMPLE).unwrap();
    assert!(text.contains(from), "{from}");
    text.replacen(from, to, 1)
}

#[test]
fn every_class_of_bad_profile_exits_2_naming_the_file_and_key() {
    let cases: Vec<(String, &str, &str)> = vec![
        (
            example_with("\"WHL_SPD\", signal = \"WS_FL\"", "\"WHEELS\", signal = \"WS_FL\""),
            "signals.wheel_speed_fl",
            "not in",
        ),
        (example_with("signal = \"WS_FR\"", "signal = \"WS_FX\""), "signals.wheel_speed_fr", "no signal \"WS_FX\""),
        (
            example_with("signal = \"I_RR\"", "signal = \"I_RL\""),
            "signals.ecb_current_rr",
            "already mapped to ecb_current_rl",
        ),
        (example_with("brake_pedal = {", "# brake_pedal = {"), "signals.brake_pedal", "required"),
        (
            example_with("unit = \"mA\" }\necb_current_fr", "unit = \"km/h\" }\necb_current_fr"),
            "signals.ecb_current_fl",
            "unit \"km/h\"",
        ),
        (example_with("long_accel = {", "lateral_accel = {"), "signals.lateral_accel", "not a signal"),
        (example_with("profile = \"counter\"", "profile = \"crc16\""), "e2e.CHASSIS.profile", "one of none"),
        (example_with("crc = \"CMD_CRC\"", "crc = \"CMD_ALIVE\""), "e2e.ECB_CMD.crc", "the counter too"),
        (example_with("crc = \"WS_CRC\"", "crc = \"WS_FL\""), "e2e.WHL_SPD", "also mapped"),
        (example_with("ECU_STATUS = 50", "ECU_STATUS = 0"), "cycle_ms.ECU_STATUS", "outside 1 to 10000"),
        (example_with("data_id = 0x0BEE", "data_id = 70000"), "e2e.ECB_CMD.data_id", "outside 0 to 65535"),
        (example_with("dbc = \"brake_ecu.dbc\"", "dbc = \"missing.dbc\""), "dbc", "missing.dbc"),
        (example_with("bitrate_bps = 500000", "bitrate_bps = 1"), "bitrate_bps", "outside"),
        (
            example_with("bitrate_bps = 500000", "bitrate_bps = 500000\ndata_bitrate_bps = 250000"),
            "data_bitrate_bps",
            "below the nominal",
        ),
        // The wheel speeds split over two messages.
        (
            example_with(
                "{ message = \"WHL_SPD\", signal = \"WS_RR\"",
                "{ message = \"ECU_DIAG\", signal = \"SUPPLY_V\"",
            ),
            "signals.wheel_speed_rr",
            "must all be in one message",
        ),
    ];
    for (text, key, problem) in cases {
        let (code, err) = check(&text);
        assert_eq!(code, 2, "{key}: {err}");
        assert!(err.contains("bad.toml") || err.contains("missing.dbc"), "{key}: names the file: {err}");
        assert!(err.contains(key), "{key}: names the key: {err}");
        assert!(err.contains(problem), "{key}: says {problem:?}: {err}");
        assert!(!err.contains("panicked"), "{err}");
    }
}

#[test]
fn a_bad_dbc_is_an_error_with_its_line() {
    let dbc = std::fs::read_to_string(EXAMPLE_DBC).unwrap().replace("WS_RR : 35|12@0+", "WS_RR : 60|12@0+");
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("brake_ecu.dbc"), dbc).unwrap();
    let p = dir.path().join("p.toml");
    std::fs::copy(EXAMPLE, &p).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_abs-hil")).args(["rig", "check"]).arg(&p).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("brake_ecu.dbc:20: signal WHL_SPD.WS_RR"), "{err}");
}

#[test]
fn rig_check_prints_the_frame_table_and_bus_load() {
    let out = Command::new(env!("CARGO_BIN_EXE_abs-hil")).args(["rig", "check", EXAMPLE]).output().unwrap();
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("| 0x18FF1020 | ECB_CMD | 8 | 1 | controller | Duty |"), "{text}");
    assert!(text.contains("| 0x1A0 | WHL_SPD | 8 | 10 | plant | WheelSpeeds |"), "{text}");
    // 160 bits per ms + 135/10 + 115/5 + 95/20 + 75/50 per ms at 500 kbit/s.
    let load = (160.0 + 13.5 + 23.0 + 4.75 + 1.5) / 500.0 * 100.0;
    assert!(text.contains(&format!("worst-case bus load at 500 kbit/s: {load:.1} %")), "{text}");
}

#[test]
fn the_template_of_the_example_dbc_is_a_valid_profile() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::copy(EXAMPLE_DBC, dir.path().join("brake_ecu.dbc")).unwrap();
    let out = dir.path().join("t.toml");
    let bin = env!("CARGO_BIN_EXE_abs-hil");
    let st = Command::new(bin)
        .args(["rig", "template"])
        .arg(dir.path().join("brake_ecu.dbc"))
        .arg("--out")
        .arg(&out)
        .status()
        .unwrap();
    assert!(st.success());
    let text = std::fs::read_to_string(&out).unwrap();
    for key in SIGNALS.iter().filter(|s| s.required).map(|s| s.key) {
        assert!(text.lines().any(|l| l.starts_with(&format!("{key} = "))), "{key} matched:\n{text}");
    }
    let chk = Command::new(bin).args(["rig", "check"]).arg(&out).output().unwrap();
    assert!(chk.status.success(), "{}", String::from_utf8_lossy(&chk.stderr));
    // It never overwrites.
    let again = Command::new(bin).args(["rig", "template", EXAMPLE_DBC, "--out"]).arg(&out).output().unwrap();
    assert_ne!(again.status.code(), Some(0));
}

#[test]
fn docs_can_md_lists_the_signals_a_profile_maps() {
    let doc = std::fs::read_to_string("docs/can.md").unwrap();
    assert!(doc.contains(profile::keys_markdown().trim()), "docs/can.md is stale: paste `abs-hil rig signals` into it");
}

/// Writes encoding vectors of the example DBCs (classic and CAN FD) for
/// `tests/interop/rig_cantools.py` (run by tests/interop/run_rig.sh), which
/// checks them against cantools byte for byte: for each message (and each
/// multiplexor value), random in-range raw values of every signal, their
/// physical values and our bytes. Without `ABS_HIL_INTEROP_DIR` it does
/// nothing.
#[test]
fn interop_write_rig_vectors() {
    let Some(dir) = std::env::var_os("ABS_HIL_INTEROP_DIR").map(std::path::PathBuf::from) else { return };
    std::fs::create_dir_all(&dir).unwrap();
    for (plan, stem) in [(example_plan(), "brake_ecu"), (fd_plan(), "brake_ecu_fd")] {
        let out = rig_vectors(&plan);
        assert!(out.len() >= 1000, "{stem}: {} vectors", out.len());
        std::fs::write(dir.join(format!("{stem}_vectors.json")), serde_json::to_string(&out).unwrap()).unwrap();
    }
}

fn rig_vectors(plan: &Plan) -> Vec<serde_json::Value> {
    let mut state = 0x2545_F491_4F6C_DD1Du64;
    let mut next = || {
        // xorshift64*: reproducible vectors without a dependency.
        state ^= state >> 12;
        state ^= state << 25;
        state ^= state >> 27;
        state.wrapping_mul(0x2545_F491_4F6C_DD1D)
    };
    let mut out = Vec::new();
    for _ in 0..200 {
        for msg in &plan.messages {
            let muxes: Vec<Option<u64>> = match msg.multiplexor {
                None => vec![None],
                Some(_) => msg.signals.iter().filter_map(|s| s.mux).map(Some).collect(),
            };
            for mux in muxes {
                let mut data = vec![0u8; msg.size];
                let mut values = serde_json::Map::new();
                for s in &msg.signals {
                    if s.mux.is_some() && s.mux != mux {
                        continue;
                    }
                    let v = if Some(s.name.as_str()) == msg.multiplexor.map(|x| msg.signals[x].name.as_str()) {
                        mux.unwrap_or(0) as f64
                    } else if s.encoding == Encoding::Integer {
                        s.scaling.physical(raw_in_range(&s.scaling, next()))
                    } else {
                        // A float that f32 holds exactly.
                        ((next() % 100_000) as f64 - 50_000.0) / 64.0
                    };
                    s.encode(&mut data, v);
                    values.insert(s.name.clone(), serde_json::json!(v));
                }
                let hex: String = data.iter().map(|b| format!("{b:02x}")).collect();
                out.push(serde_json::json!({ "message": msg.name, "values": values, "data": hex }));
            }
        }
    }
    out
}

// ---- The nodes on a rig profile (in process) ----

use abs_hil::config::{Config, RigRef};
use abs_hil::report::Report;
use abs_hil::scenario::Scenario;
use abs_hil::sim::{self, SimOptions};

fn config_on(profile_path: &str) -> Config {
    let mut cfg = Config::default();
    cfg.rig = RigRef::leak(profile::load(Path::new(profile_path), cfg.vehicle.wheel_radius_m).unwrap());
    cfg
}

fn report(cfg: &Config, scenario: &Scenario, seed: u64) -> (Report, Vec<abs_hil::log::LogFrame>) {
    let (run, frames) = sim::run_logged(cfg, scenario, SimOptions { seed, bus_latency_ms: 0 }, true);
    (Report::from_run(&run, seed, 0.0), frames)
}

#[test]
fn rigs_with_5_ms_current_frames_hold_their_stop_under_bus_latency() {
    // Both example rigs send coil currents every 5 ms. Their current
    // channels' plausibility once allowed one millisecond's step between
    // two frames, and latched a false sensor fault on a rear coil that ABS
    // worked hard: with 3-4 ms of latency each way, that wheel locked
    // 0.11-0.20 s (docs/vcan.md). The built-in profile moves 0.1-0.5 %
    // over the same latencies.
    let sc = Scenario::load("wet-jennite").unwrap();
    for rig in [EXAMPLE, FD_EXAMPLE] {
        let cfg = config_on(rig);
        let ratio_at = |latency| {
            let run = sim::run(&cfg, &sc, SimOptions { seed: 1, bus_latency_ms: latency });
            let s = Report::from_run(&run, 1, 0.0).score;
            assert!(s.stopped, "{rig} at {latency} ms: not stopped");
            let lock = s.lock_time_s.0.iter().copied().fold(0.0, f64::max);
            assert!(lock <= 0.1, "{rig} at {latency} ms each way: a wheel locked {lock} s");
            s.stopping_distance_ratio
        };
        let nominal = ratio_at(0);
        for latency in [2, 3, 4] {
            let r = ratio_at(latency);
            assert!(r < nominal * 1.03, "{rig} at {latency} ms each way: ratio {r}, {nominal} without latency");
        }
    }
}

#[test]
fn our_dbc_as_a_profile_gives_the_builtin_results_in_process() {
    let ours = config_on("docs/examples/rig/abs_hil.toml");
    assert!(!ours.rig.is_builtin(), "a profile compiled from the file, not the built-in one");
    // Surfaces, a mu jump and split-mu, a fault entry and bus latency: the
    // same bytes on the bus, so the same stop to the last sample.
    let mut faulted = Scenario::load("wet-asphalt").unwrap();
    faulted.faults = Scenario::parse(
        "initial_speed_kph = 80\n[[road]]\nfrom_m = 0.0\nsurface = \"wet-asphalt\"\n[[fault]]\nstart_s = 1.0\nduration_s = 0.5\nkind = \"stuck-counter\"\n",
        Path::new("f.toml"),
    )
    .unwrap()
    .faults;
    let cases = ["dry-asphalt", "snow", "split-mu", "high-to-low"].map(|s| Scenario::load(s).unwrap());
    for (sc, latency) in cases.iter().map(|s| (s, 0)).chain([(&faulted, 0), (&cases[0], 3)]) {
        let opts = SimOptions { seed: 5, bus_latency_ms: latency };
        let (a, fa) = sim::run_logged(&Config::default(), sc, opts, true);
        let (b, fb) = sim::run_logged(&ours, sc, opts, true);
        assert_eq!(a.trace.samples, b.trace.samples, "{}: the stops differ", sc.name);
        assert_eq!(a.detections, b.detections, "{}", sc.name);
        assert_eq!(fa, fb, "{}: the frames on the bus differ", sc.name);
    }
}

#[test]
fn the_example_profile_stops_well_in_process_and_speaks_only_its_dbc() {
    let cfg = config_on(EXAMPLE);
    let plan = example_plan();
    let ids: Vec<(u32, bool)> = plan.messages.iter().map(|m| (m.id, m.extended)).collect();
    for name in ["wet-jennite", "dry-asphalt", "snow", "split-mu"] {
        let sc = Scenario::load(name).unwrap();
        let (builtin, _) = report(&Config::default(), &sc, 2);
        let (r, frames) = report(&cfg, &sc, 2);
        let s = &r.score;
        assert!(s.stopped, "{name}: not stopped");
        let lock = s.lock_time_s.0.iter().copied().fold(0.0, f64::max);
        assert!(lock <= 0.1, "{name}: a wheel locked {lock} s on the example rig");
        // 10 ms wheel speeds, 5 ms currents, 20 ms pedal: a few per cent.
        let (ratio, ours) = (s.stopping_distance_ratio, builtin.score.stopping_distance_ratio);
        assert!(ratio < ours * 1.05, "{name}: ratio {ratio} on the example rig, {ours} built in");
        for f in &frames {
            assert!(ids.contains(&(f.id, f.extended)), "{name}: frame 0x{:X} is not in the example DBC", f.id);
        }
        // Every sensor message at its own cycle: 10 ms wheel speeds, so
        // about one frame of them per 10 ms of the stop.
        let speeds = frames.iter().filter(|f| f.id == 0x1A0).count() as f64;
        let expected = s.stop_time_s * 100.0;
        assert!((speeds - expected).abs() < 0.05 * expected + 5.0, "{name}: {speeds} WHL_SPD frames for {expected}");
    }
}

#[test]
fn slower_wheel_speeds_cost_little_at_10_ms_and_docs_results_md_holds_the_table() {
    use abs_hil::league::cycles;
    let rows = cycles::rows(&Config::default(), 1).unwrap();
    assert_eq!(rows.len(), abs_hil::matrix::SENSOR_CYCLE_CASES.len() * cycles::CYCLES_MS.len());
    for r in &rows {
        let one = rows.iter().find(|x| x.case == r.case && x.cycle_ms == 1).unwrap();
        assert!(r.stopped, "{} at {} ms: not stopped", r.case, r.cycle_ms);
        if r.cycle_ms <= 10 {
            // Held between frames, timeouts and plausibility scaled: no
            // lock, and within 1 % of the 1 ms stop.
            assert!(r.lock_s <= 0.1, "{} at {} ms: lock {} s", r.case, r.cycle_ms, r.lock_s);
            assert!(
                r.distance_m < one.distance_m * 1.01,
                "{} at {} ms: {} m vs {} m",
                r.case,
                r.cycle_ms,
                r.distance_m,
                one.distance_m
            );
        }
    }
    // The 1 ms rows are the built-in profile's stops.
    let sc = abs_hil::matrix::find("wet-jennite-100").unwrap();
    let (builtin, _) = report(&Config::default(), &sc.scenario, 1);
    let one = rows.iter().find(|x| x.case == "wet-jennite-100" && x.cycle_ms == 1).unwrap();
    assert_eq!(one.distance_m, builtin.score.stopping_distance_m);
    let doc = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/docs/RESULTS.md")).unwrap();
    let (begin, end) = abs_hil::league::table::markers(cycles::COMMAND);
    let i = doc.find(&begin).expect("docs/RESULTS.md has no sensor-cycles block") + begin.len();
    let j = doc[i..].find(&end).unwrap() + i;
    assert_eq!(
        &doc[i..j],
        cycles::markdown(&rows),
        "docs/RESULTS.md's sensor-cycles table is stale: regenerate it with \
         `cargo run --release -- compare --set sensor-cycles --update-doc docs/RESULTS.md`"
    );
}
