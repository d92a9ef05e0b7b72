#![allow(clippy::unwrap_used)] // test helpers: a failed unwrap is a failed test
//! Every signal of the DBC survives encode/decode at its minimum, maximum
//! and one resolution step, and the decoded scaling matches the DBC table.

use abs_hil::can::codec::{self, *};
use abs_hil::can::scaling::{self, MESSAGES};
use abs_hil::can::{CanFrame, E2eReceiver, E2eSender};
use abs_hil::wheel::Wheels;
use embedded_can::Frame;

fn close(a: f64, b: f64, step: f64) -> bool {
    (a - b).abs() <= step * 0.5 + 1e-6 * b.abs().max(1.0)
}

/// Three values per signal: min, max, min plus one raw step.
fn values(s: abs_hil::can::Scaling) -> [f64; 3] {
    [s.min, s.max, s.min + s.factor]
}

fn roundtrip(frame: CanFrame) -> Decoded {
    let d = codec::decode(&frame).expect("decodes");
    if let Some(id) = codec::e2e_data_id(frame.raw_id()) {
        assert!(E2eReceiver::new(id, 1).check(frame.data()).accepted(), "E2E of {frame:?}");
    }
    d
}

#[test]
fn wheel_speeds_currents_duty_and_chassis_round_trip() {
    for k in 0..3 {
        let sp = values(scaling::WHEEL_SPEEDS_SPEED_FL)[k];
        let Decoded::WheelSpeeds(d) = roundtrip(encode_wheel_speeds(
            &WheelSpeedsMsg { speed_radps: Wheels::splat(sp) },
            &mut E2eSender::default(),
        )) else {
            panic!()
        };
        assert!(d.speed_radps.iter().all(|v| close(*v, sp, 0.025)), "{sp}: {d:?}");

        let i = values(scaling::ECB_CURRENTS_CURRENT_RR)[k];
        let Decoded::EcbCurrents(d) =
            roundtrip(encode_ecb_currents(&EcbCurrentsMsg { current_a: Wheels::splat(i) }, &mut E2eSender::default()))
        else {
            panic!()
        };
        assert!(d.current_a.iter().all(|v| close(*v, i, 0.005)), "{i}: {d:?}");

        let duty_pct = values(scaling::PWM_DUTY_DUTY_FL)[k];
        let abs = Wheels([k == 0, k == 1, k == 2, true]);
        let Decoded::Duty(d) = roundtrip(encode_duty(
            &DutyMsg { duty: Wheels::splat(duty_pct / 100.0), abs_active: abs },
            &mut E2eSender::default(),
        )) else {
            panic!()
        };
        assert!(d.duty.iter().all(|v| close(*v * 100.0, duty_pct, 0.1)), "{duty_pct}: {d:?}");
        assert_eq!(d.abs_active, abs);

        let acc = values(scaling::CHASSIS_SENSORS_LONG_ACCEL)[k];
        let ped = values(scaling::CHASSIS_SENSORS_BRAKE_PEDAL)[k];
        let Decoded::Chassis(d) =
            roundtrip(encode_chassis(&ChassisMsg { long_accel_mps2: acc, pedal: ped }, &mut E2eSender::default()))
        else {
            panic!()
        };
        assert!(close(d.long_accel_mps2, acc, 0.001) && close(d.pedal, ped, 0.001), "{d:?}");
    }
}

#[test]
fn logging_frames_round_trip() {
    for k in 0..3 {
        let speed = values(scaling::CONTROLLER_STATUS_EST_SPEED)[k];
        let slip = values(scaling::CONTROLLER_STATUS_SLIP_FL)[k];
        let faults = Faults {
            wheel: Wheels([true, false, k == 1, false]),
            pedal: k == 0,
            accel: k == 2,
            all_wheels: true,
            e2e: k == 1,
            implausible: k == 2,
            second_sender: k != 1,
        };
        let st = StatusMsg {
            abs_mode: Wheels([k == 0, true, false, k == 2]),
            state: NodeState::Running,
            faults,
            est_speed_mps: speed,
            slip: Wheels::splat(slip),
        };
        let Decoded::Status(d) = roundtrip(encode_status(&st)) else { panic!() };
        assert_eq!((d.abs_mode, d.state, d.faults), (st.abs_mode, st.state, st.faults));
        assert!(close(d.est_speed_mps, speed, 0.01) && d.slip.iter().all(|s| close(*s, slip, 0.005)), "{d:?}");

        let t = values(scaling::CONTROLLER_TORQUE_TORQUE_CMD_FL)[k];
        let Decoded::TorqueCmd(d) = roundtrip(encode_torque_cmd(&TorqueCmdMsg { torque_nm: Wheels::splat(t) })) else {
            panic!()
        };
        assert!(d.torque_nm.iter().all(|v| close(*v, t, 0.1)));
        let Decoded::WheelTorques(d) =
            roundtrip(encode_wheel_torques(&WheelTorquesMsg { torque_nm: Wheels::splat(t) }))
        else {
            panic!()
        };
        assert!(d.torque_nm.iter().all(|v| close(*v, t, 0.1)));

        let (v, x, ts) = (
            values(scaling::VEHICLE_TRUTH_SPEED_TRUE)[k],
            values(scaling::VEHICLE_TRUTH_DISTANCE)[k],
            values(scaling::VEHICLE_TRUTH_SIM_TIME)[k],
        );
        let Decoded::Truth(d) = roundtrip(encode_truth(&TruthMsg { speed_mps: v, distance_m: x, time_s: ts })) else {
            panic!()
        };
        assert!(close(d.speed_mps, v, 0.01) && close(d.distance_m, x, 0.001) && close(d.time_s, ts, 0.001), "{d:?}");
    }
    for state in [NodeState::Idle, NodeState::Armed, NodeState::Running, NodeState::SafeStop] {
        let Decoded::Status(d) = roundtrip(encode_status(&StatusMsg { state, ..Default::default() })) else { panic!() };
        assert_eq!(d.state, state);
    }
}

#[test]
fn values_outside_the_dbc_range_saturate_instead_of_wrapping() {
    let f = encode_wheel_speeds(
        &WheelSpeedsMsg { speed_radps: Wheels([-3.0, 1e6, f64::NAN, 10.0]) },
        &mut E2eSender::default(),
    );
    let Decoded::WheelSpeeds(d) = roundtrip(f) else { panic!() };
    assert_eq!(d.speed_radps.0[0], 0.0);
    assert!(close(d.speed_radps.0[1], 204.775, 0.025));
    assert_eq!(d.speed_radps.0[2], 0.0);
    assert!(close(d.speed_radps.0[3], 10.0, 0.025));
}

#[test]
fn frames_have_the_dbc_length_and_wrong_lengths_are_errors() {
    for m in MESSAGES {
        let id = embedded_can::StandardId::new(m.id as u16).unwrap();
        let short = CanFrame::from_parts(id, &[0u8; 1]).unwrap();
        assert!(
            matches!(codec::decode(&short), Err(CodecError::WrongLength { expected, .. }) if expected == usize::from(m.dlc)),
            "{}",
            m.name
        );
    }
    let unknown = CanFrame::from_parts(embedded_can::StandardId::new(0x7FF).unwrap(), &[0u8; 8]).unwrap();
    assert_eq!(codec::decode(&unknown), Err(CodecError::UnknownId { id: 0x7FF }));
}

#[test]
fn docs_can_md_holds_the_generated_table() {
    let doc = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/docs/can.md")).expect("docs/can.md");
    assert!(
        doc.contains(abs_hil::can::spec_markdown().trim()),
        "docs/can.md is stale: paste `abs-hil can-spec` into it"
    );
}
