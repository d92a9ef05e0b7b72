#![allow(clippy::unwrap_used)] // test helpers: a failed unwrap is a failed test
//! Fuzz targets as property tests (issue 10 item 5; docs/reliability.md):
//! everything that takes bytes from the bus. Frame decode, the E2E check,
//! both nodes' `on_frame`, and the kernel's receive records
//! (`linux_can_rx`). Generators are structure-aware (valid frames with
//! mutations, valid-CRC frames with arbitrary signal bits, genuine plant
//! traffic with hostile frames between) as well as random bytes. Each case
//! is bounded in size, never in time. The same targets run under libFuzzer
//! in `fuzz/` (scripts/fuzz.sh).

use abs_hil::bus::Received;
use abs_hil::can::codec::{self, ChassisMsg, CodecError, Decoded, DutyMsg, EcbCurrentsMsg, NodeState, WheelSpeedsMsg};
use abs_hil::can::{e2e, scaling as s, CanFrame, E2eReceiver, E2eSender};
use abs_hil::config::Config;
use abs_hil::linux_can_rx::{frame_from_bytes, parse_control};
use abs_hil::node::{ControllerNode, Outbox, PlantNode};
use abs_hil::scenario::Scenario;
use abs_hil::time::Tick;
use abs_hil::wheel::Wheels;
use embedded_can::{ExtendedId, Frame as _, Id, StandardId};
use proptest::prelude::*;
use std::time::Duration;

/// The protected identifiers and their E2E data IDs.
const PROTECTED: [(u16, u16); 4] = [(0x080, 4224), (0x100, 4352), (0x101, 4353), (0x102, 4354)];

fn id_strategy() -> impl Strategy<Value = Id> {
    prop_oneof![
        // The DBC's own identifiers, most of the time.
        prop::sample::select(s::MESSAGES.iter().map(|m| m.id as u16).collect::<Vec<_>>())
            .prop_map(|id| Id::Standard(StandardId::new(id).unwrap())),
        (0u16..=0x7FF).prop_map(|id| Id::Standard(StandardId::new(id).unwrap())),
        (0u32..=0x1FFF_FFFF).prop_map(|id| Id::Extended(ExtendedId::new(id).unwrap())),
    ]
}

fn raw(id: Id) -> u32 {
    match id {
        Id::Standard(s) => u32::from(s.as_raw()),
        Id::Extended(e) => e.as_raw(),
    }
}

/// A payload with a valid CRC and counter for protected `id`, whatever the
/// signal bits: what a second sender that knows the E2E profile sends.
fn valid_crc(id: u16, data_id: u16, counter: u8, mut bytes: [u8; 8]) -> CanFrame {
    let dlc = usize::from(abs_hil::can::message(u32::from(id)).unwrap().dlc);
    bytes[1] = (bytes[1] & 0xF0) | (counter % 15);
    bytes[0] = e2e::crc(data_id, &bytes[..dlc]);
    CanFrame::from_parts(StandardId::new(id).unwrap(), &bytes[..dlc]).unwrap()
}

/// Hostile frames: random bytes on any identifier, wrong lengths on the
/// DBC's identifiers, and valid-CRC frames with arbitrary signal bits.
fn hostile_frame() -> impl Strategy<Value = CanFrame> {
    prop_oneof![
        (id_strategy(), prop::collection::vec(any::<u8>(), 0..=8))
            .prop_map(|(id, d)| CanFrame::from_parts(id, &d).unwrap()),
        (prop::sample::select(&PROTECTED[..]), any::<u8>(), any::<[u8; 8]>())
            .prop_map(|((id, data_id), c, b)| valid_crc(id, data_id, c, b)),
        (prop::sample::select(&PROTECTED[..]), any::<u8>(), any::<[u8; 8]>(), 0usize..=8).prop_map(
            |((id, data_id), c, b, len)| {
                let f = valid_crc(id, data_id, c, b);
                CanFrame::from_parts(
                    StandardId::new(id).unwrap(),
                    &f.data().iter().copied().chain([0; 8]).take(len).collect::<Vec<_>>(),
                )
                .unwrap()
            }
        ),
    ]
}

fn finite_in(x: f64, lo: f64, hi: f64) -> bool {
    x.is_finite() && (lo..=hi).contains(&x)
}

/// Decoded signal values are finite and, for the controller's commands, in
/// their DBC range.
fn assert_decoded_sane(d: &Decoded) {
    let all_finite = |w: &Wheels<f64>| w.0.iter().all(|x| x.is_finite());
    match d {
        Decoded::WheelSpeeds(m) => assert!(all_finite(&m.speed_radps)),
        Decoded::EcbCurrents(m) => assert!(all_finite(&m.current_a)),
        Decoded::Chassis(m) => assert!(m.long_accel_mps2.is_finite() && m.pedal.is_finite()),
        // 10 bits of 0.1 %: up to 102.3 %, which the plant drops.
        Decoded::Duty(m) => assert!(m.duty.0.iter().all(|&x| finite_in(x, 0.0, 1.023 + 1e-6))),
        Decoded::Status(m) => assert!(m.est_speed_mps.is_finite() && all_finite(&m.slip)),
        Decoded::TorqueCmd(m) => assert!(all_finite(&m.torque_nm)),
        Decoded::WheelTorques(m) => assert!(all_finite(&m.torque_nm)),
        Decoded::Truth(m) => assert!(m.speed_mps.is_finite() && m.distance_m.is_finite() && m.time_s.is_finite()),
    }
}

/// `|a - b|` within half a step of `sc` (plus the f32 the generated code
/// decodes into).
fn within_half_step(sc: abs_hil::can::Scaling, v: f64, back: f64) -> bool {
    (back - v).abs() <= sc.factor / 2.0 + 1e-6 * v.abs().max(1.0)
}

fn in_range(sc: abs_hil::can::Scaling) -> impl Strategy<Value = f64> {
    sc.physical(sc.raw_min)..=sc.physical(sc.raw_max)
}

fn wheels4(sc: abs_hil::can::Scaling) -> impl Strategy<Value = [f64; 4]> {
    [in_range(sc), in_range(sc), in_range(sc), in_range(sc)]
}

/// Genuine plant traffic for `ticks` ticks (the controller's input), as a
/// running plant sends it.
fn plant_traffic(ticks: u64) -> Vec<Vec<CanFrame>> {
    let cfg = Config::default();
    let sc = Scenario::load("wet-jennite").unwrap();
    let mut plant = PlantNode::new(&cfg, &sc, 1);
    let mut out = Outbox::default();
    (0..ticks)
        .map(|k| {
            plant.tick(Tick::at_1khz(k), &mut out);
            out.iter().copied().collect()
        })
        .collect()
}

/// One hostile frame (or none) per tick among genuine traffic, or a
/// genuine frame with a few bytes changed.
#[derive(Debug, Clone)]
enum Edit {
    Insert(CanFrame),
    Mutate { frame: usize, at: usize, xor: u8 },
    Drop(usize),
}

fn edit() -> impl Strategy<Value = Edit> {
    prop_oneof![
        hostile_frame().prop_map(Edit::Insert),
        (0usize..8, 0usize..8, 1u8..=255).prop_map(|(frame, at, xor)| Edit::Mutate { frame, at, xor }),
        (0usize..8).prop_map(Edit::Drop),
    ]
}

fn apply(edit: &Edit, genuine: &[CanFrame]) -> Vec<CanFrame> {
    let mut frames = genuine.to_vec();
    match *edit {
        Edit::Insert(f) => frames.push(f),
        Edit::Mutate { frame, at, xor } if !frames.is_empty() => {
            let i = frame % frames.len();
            let mut d = frames[i].data().to_vec();
            if !d.is_empty() {
                let j = at % d.len();
                d[j] ^= xor;
            }
            frames[i] = CanFrame::from_parts(frames[i].id(), &d).unwrap();
        }
        Edit::Drop(frame) if !frames.is_empty() => {
            let i = frame % frames.len();
            frames.remove(i);
        }
        _ => {}
    }
    frames
}

/// The controller's outputs: every duty finite and in 0..=1, in its last
/// step and in the duty frame it sends; the rest of its outputs finite.
fn assert_controller_sane(ctrl: &ControllerNode, out: &Outbox) {
    let l = &ctrl.last;
    assert!(l.duty.0.iter().all(|&d| finite_in(d, 0.0, 1.0)), "duty {:?}", l.duty);
    assert!(l.torque_cmd_nm.0.iter().chain(&l.current_ref_a.0).all(|x| x.is_finite()), "{l:?}");
    assert!(l.est_speed_mps.is_finite() && l.slip.0.iter().all(|x| x.is_finite()), "{l:?}");
    for f in out.iter() {
        let d = codec::decode(f).unwrap();
        assert_decoded_sane(&d);
        if let Decoded::Duty(m) = d {
            assert!(m.duty.0.iter().all(|&x| finite_in(x, 0.0, 1.0)), "duty frame {m:?}");
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    /// Any identifier, any payload up to 64 bytes (a CAN FD frame's
    /// length): a classic frame holds at most 8, and decoding gives the
    /// message or the typed error that names the identifier, never a panic.
    #[test]
    fn decode_of_any_frame_is_a_message_or_a_typed_error(id in id_strategy(), data in prop::collection::vec(any::<u8>(), 0..=64)) {
        let Some(frame) = CanFrame::from_parts(id, &data) else {
            prop_assert!(data.len() > 8);
            return Ok(());
        };
        prop_assert!(data.len() <= 8);
        let spec = match id { Id::Standard(_) => abs_hil::can::message(raw(id)), Id::Extended(_) => None };
        match (codec::decode(&frame), spec) {
            (Ok(d), Some(m)) => {
                prop_assert_eq!(usize::from(m.dlc), data.len());
                assert_decoded_sane(&d);
            }
            (Err(CodecError::WrongLength { id: got, expected, received }), Some(m)) => {
                prop_assert_eq!((got, expected, received), (m.id, usize::from(m.dlc), data.len()));
                prop_assert_ne!(expected, received);
            }
            (Err(CodecError::UnknownId { id: got }), None) => prop_assert_eq!(got, raw(id)),
            (r, m) => prop_assert!(false, "{frame:?}: {r:?} for spec {m:?}"),
        }
    }

    /// encode → decode returns every in-range value within half a step.
    #[test]
    fn encode_decode_round_trips_within_half_a_step(
        speeds in wheels4(s::WHEEL_SPEEDS_SPEED_FL),
        currents in wheels4(s::ECB_CURRENTS_CURRENT_FL),
        accel in in_range(s::CHASSIS_SENSORS_LONG_ACCEL),
        pedal in in_range(s::CHASSIS_SENSORS_BRAKE_PEDAL),
        duty in [0.0..=1.0f64, 0.0..=1.0f64, 0.0..=1.0f64, 0.0..=1.0f64],
        abs in any::<[bool; 4]>(),
        skip in 0u8..15,
    ) {
        let mut tx = E2eSender::default();
        for _ in 0..skip {
            tx.next_counter();
        }
        let f = codec::encode_wheel_speeds(&WheelSpeedsMsg { speed_radps: Wheels(speeds) }, &mut tx);
        let Ok(Decoded::WheelSpeeds(m)) = codec::decode(&f) else { panic!("{f:?}") };
        for (v, b) in speeds.iter().zip(m.speed_radps.0) {
            prop_assert!(within_half_step(s::WHEEL_SPEEDS_SPEED_FL, *v, b), "{v} -> {b}");
        }
        let f = codec::encode_ecb_currents(&EcbCurrentsMsg { current_a: Wheels(currents) }, &mut tx);
        let Ok(Decoded::EcbCurrents(m)) = codec::decode(&f) else { panic!("{f:?}") };
        for (v, b) in currents.iter().zip(m.current_a.0) {
            prop_assert!(within_half_step(s::ECB_CURRENTS_CURRENT_FL, *v, b), "{v} -> {b}");
        }
        let f = codec::encode_chassis(&ChassisMsg { long_accel_mps2: accel, pedal }, &mut tx);
        let Ok(Decoded::Chassis(m)) = codec::decode(&f) else { panic!("{f:?}") };
        prop_assert!(within_half_step(s::CHASSIS_SENSORS_LONG_ACCEL, accel, m.long_accel_mps2));
        prop_assert!(within_half_step(s::CHASSIS_SENSORS_BRAKE_PEDAL, pedal, m.pedal));
        let f = codec::encode_duty(&DutyMsg { duty: Wheels(duty), abs_active: Wheels(abs) }, &mut tx);
        let Ok(Decoded::Duty(m)) = codec::decode(&f) else { panic!("{f:?}") };
        for (v, b) in duty.iter().zip(m.duty.0) {
            // The signal is in % (0.1 % steps); the message in 0..1.
            prop_assert!(within_half_step(s::PWM_DUTY_DUTY_FL, v * 100.0, b * 100.0), "{v} -> {b}");
        }
        prop_assert_eq!(m.abs_active.0, abs);
    }

    /// Any single-bit flip of a protected frame fails the E2E check, and
    /// leaves the receiver as it was: the genuine frame is still accepted.
    /// A protected payload on another protected identifier fails too.
    #[test]
    fn e2e_rejects_every_single_bit_flip_and_every_wrong_identifier(
        which in 0usize..4, counter in 0u8..15, bytes in any::<[u8; 8]>(), bit in 0usize..64,
    ) {
        let (id, data_id) = PROTECTED[which];
        let prev = valid_crc(id, data_id, (counter + 14) % 15, bytes);
        let good = valid_crc(id, data_id, counter, bytes);
        let mut rx = E2eReceiver::new(data_id, 3);
        prop_assert!(rx.check(prev.data()).accepted());
        let mut bad = good.data().to_vec();
        let bit = bit % (8 * bad.len());
        bad[bit / 8] ^= 1 << (bit % 8);
        let r = rx.check(&bad);
        prop_assert!(!r.accepted(), "bit {bit} flipped of {good:?}: {r:?}");
        prop_assert!(rx.check(good.data()).accepted());
        for (_, other) in PROTECTED.iter().filter(|(i, _)| *i != id) {
            let mut rx = E2eReceiver::new(*other, 3);
            prop_assert!(!rx.check(good.data()).accepted(), "{good:?} accepted as data ID {other}");
        }
    }

    /// The E2E check of any bytes returns a verdict, never a panic, and
    /// accepts only payloads whose CRC is right.
    #[test]
    fn e2e_check_of_any_bytes_accepts_only_a_right_crc(data_id in any::<u16>(), payloads in prop::collection::vec(prop::collection::vec(any::<u8>(), 0..=64), 1..20)) {
        let mut rx = E2eReceiver::new(data_id, 3);
        for p in &payloads {
            if rx.check(p).accepted() {
                prop_assert!(p.len() >= 2 && p[0] == e2e::crc(data_id, p) && p[1] & 0x0F <= e2e::COUNTER_MAX);
            }
        }
    }

    /// The kernel's receive records: any control-message bytes and any
    /// frame bytes give a record or nothing, never a panic.
    #[test]
    fn kernel_receive_records_of_any_bytes_never_panic(ctrl in prop::collection::vec(any::<u8>(), 0..256), frame in prop::collection::vec(any::<u8>(), 0..=80)) {
        let _ = parse_control(&ctrl);
        if let Some(f) = frame_from_bytes(&frame, Duration::ZERO) {
            prop_assert!(f.len() <= 64);
        }
    }

    /// Well-formed control-message headers (length, level, type) with
    /// lengths at the edges: 0, inside the header, exact, past the end,
    /// near the top of `usize`.
    #[test]
    fn kernel_control_messages_with_edge_lengths_never_panic(msgs in prop::collection::vec(cmsg(), 1..5)) {
        let bytes: Vec<u8> = msgs.concat();
        let _ = parse_control(&bytes);
    }
}

/// One `cmsghdr` (64-bit layout: `usize` length, `i32` level, `i32` type)
/// and its data.
fn cmsg() -> impl Strategy<Value = Vec<u8>> {
    let len = prop_oneof![
        Just(0usize),
        Just(8),
        Just(16),
        Just(20),
        Just(24),
        Just(32),
        Just(usize::MAX),
        Just(usize::MAX - 7),
        Just(usize::MAX - 15),
        any::<usize>(),
    ];
    let kind = prop_oneof![Just((1i32, 35i32)), Just((1, 40)), Just((1, 29)), any::<(i32, i32)>()];
    (len, kind, prop::collection::vec(any::<u8>(), 0..24)).prop_map(|(len, (level, kind), data)| {
        let mut b = len.to_ne_bytes().to_vec();
        b.extend_from_slice(&level.to_ne_bytes());
        b.extend_from_slice(&kind.to_ne_bytes());
        b.extend_from_slice(&data);
        b
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    /// The controller fed genuine plant traffic with hostile frames
    /// inserted, genuine ones mutated or dropped, tick after tick: no panic,
    /// and every duty it commands is finite and within 0..=1.
    #[test]
    fn controller_on_frame_never_panics_and_its_duty_stays_in_0_to_1(edits in prop::collection::vec(prop::option::weighted(0.3, edit()), 400)) {
        let traffic = plant_traffic(edits.len() as u64);
        let mut ctrl = ControllerNode::new(&Config::default());
        let mut out = Outbox::default();
        for (k, (genuine, e)) in traffic.iter().zip(&edits).enumerate() {
            let now = Tick::at_1khz(k as u64);
            let frames = e.as_ref().map_or_else(|| genuine.clone(), |e| apply(e, genuine));
            for frame in frames {
                ctrl.on_frame(&Received { frame, timestamp: now.time() }, now);
            }
            ctrl.tick(now, &mut out);
            assert_controller_sane(&ctrl, &out);
        }
        // The hostile frames reached a running controller, not an idle one.
        prop_assert_eq!(ctrl.state(), NodeState::Running);
    }

    /// The controller fed nothing but hostile frames.
    #[test]
    fn controller_on_hostile_frames_alone_stays_in_0_to_1(frames in prop::collection::vec(prop::collection::vec(hostile_frame(), 0..6), 200)) {
        let mut ctrl = ControllerNode::new(&Config::default());
        let mut out = Outbox::default();
        for (k, tick_frames) in frames.into_iter().enumerate() {
            let now = Tick::at_1khz(k as u64);
            for frame in tick_frames {
                ctrl.on_frame(&Received { frame, timestamp: now.time() }, now);
            }
            ctrl.tick(now, &mut out);
            assert_controller_sane(&ctrl, &out);
        }
    }

    /// The plant fed hostile frames (duties with valid CRCs and any bits,
    /// forged status and torque frames, random bytes): no panic, the duty it
    /// applies stays within 0..=1, its physics finite, and what it sends
    /// decodes.
    #[test]
    fn plant_on_frame_never_panics_and_applies_only_duties_in_0_to_1(frames in prop::collection::vec(prop::collection::vec(hostile_frame(), 0..6), 300)) {
        let cfg = Config::default();
        let sc = Scenario::load("wet-jennite").unwrap();
        let mut plant = PlantNode::new(&cfg, &sc, 1);
        let mut out = Outbox::default();
        for (k, tick_frames) in frames.into_iter().enumerate() {
            let now = Tick::at_1khz(k as u64);
            for frame in tick_frames {
                plant.on_frame(&Received { frame, timestamp: now.time() }, now);
            }
            plant.tick(now, &mut out);
            prop_assert!(plant.telemetry.duty.0.iter().all(|&d| finite_in(d, 0.0, 1.0)), "{:?}", plant.telemetry.duty);
            let t = plant.truth();
            prop_assert!(finite_in(t.speed_mps, 0.0, 100.0) && t.distance_m.is_finite(), "{t:?}");
            for f in out.iter() {
                assert_decoded_sane(&codec::decode(f).unwrap());
            }
        }
    }
}
