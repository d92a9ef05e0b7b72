//! Typed encode/decode of every frame in the message set.
//!
//! Bit placement comes from the dbc-codegen types in [`super::messages`];
//! scaling (round to nearest, saturate at the DBC range) from the generated
//! [`super::scaling`] table. Values are in SI units with the unit in the
//! name; duty is a ratio 0..1 here and a percentage on the bus.

use super::e2e::{self, E2eSender};
use super::messages as m;
use super::scaling as s;
use super::CanFrame;
use crate::wheel::Wheels;
use embedded_can::{Frame, Id};

/// A frame that could not be decoded.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CodecError {
    /// The identifier is not in the DBC.
    #[error("unknown CAN id 0x{id:03X}")]
    UnknownId {
        /// The identifier received.
        id: u32,
    },
    /// The identifier is known but the length is not the DBC's.
    #[error("CAN id 0x{id:03X}: {received} data bytes, DBC says {expected}")]
    WrongLength {
        /// The identifier received.
        id: u32,
        /// DLC in the DBC.
        expected: usize,
        /// DLC received.
        received: usize,
    },
}

/// Controller node state, as sent in `ControllerStatus.NodeState`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum NodeState {
    /// Waiting for fresh sensor frames; transmits nothing.
    #[default]
    Idle,
    /// Fresh frames from all four wheels seen; about to run.
    Armed,
    /// Controlling.
    Running,
    /// Stopped after a shutdown request; the final safe command was sent.
    SafeStop,
}

/// Fault flags of the controller, as sent in `ControllerStatus`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Faults {
    /// Per wheel: speed or current frames timed out or failed E2E.
    pub wheel: Wheels<bool>,
    /// Pedal frames timed out or failed E2E.
    pub pedal: bool,
    /// Accelerometer frames timed out (same frame as the pedal).
    pub accel: bool,
    /// No wheel speed at all.
    pub all_wheels: bool,
    /// Any E2E rejection in the last status period.
    pub e2e: bool,
    /// A sensor frame that passed E2E but cannot be true (plausibility) in
    /// the last status period.
    pub implausible: bool,
    /// A second sender on a sensor identifier (frames faster than the cycle,
    /// interleaving counters) in the last status period.
    pub second_sender: bool,
}

impl Faults {
    /// Whether any flag is set.
    pub fn any(&self) -> bool {
        self.wheel.iter().any(|b| *b)
            || self.pedal
            || self.accel
            || self.all_wheels
            || self.e2e
            || self.implausible
            || self.second_sender
    }
}

/// `WheelSpeeds`: wheel angular speeds.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct WheelSpeedsMsg {
    /// Wheel angular speed, FL FR RL RR.
    pub speed_radps: Wheels<f64>,
}

/// `EcbCurrents`: measured coil currents.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EcbCurrentsMsg {
    /// Coil current, FL FR RL RR.
    pub current_a: Wheels<f64>,
}

/// `ChassisSensors`: accelerometer and pedal.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ChassisMsg {
    /// Longitudinal acceleration (negative when braking).
    pub long_accel_mps2: f64,
    /// Pedal travel, 0 released to 1 full.
    pub pedal: f64,
}

/// `PwmDuty`: ECB duty commands and the ABS mode each was computed in.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DutyMsg {
    /// Duty ratio 0..1, FL FR RL RR.
    pub duty: Wheels<f64>,
    /// ABS mode per wheel.
    pub abs_active: Wheels<bool>,
}

/// `ControllerStatus`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StatusMsg {
    /// ABS mode per wheel.
    pub abs_mode: Wheels<bool>,
    /// Node state.
    pub state: NodeState,
    /// Fault flags.
    pub faults: Faults,
    /// Estimated vehicle speed.
    pub est_speed_mps: f64,
    /// Estimated slip per wheel.
    pub slip: Wheels<f64>,
}

/// `ControllerTorque`: brake torque commands after ABS.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TorqueCmdMsg {
    /// Torque command per wheel.
    pub torque_nm: Wheels<f64>,
}

/// `WheelTorques`: measured wheel brake torque (instrumentation).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct WheelTorquesMsg {
    /// Brake torque per wheel.
    pub torque_nm: Wheels<f64>,
}

/// `VehicleTruth`: true motion (instrumentation only).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TruthMsg {
    /// True vehicle speed.
    pub speed_mps: f64,
    /// Distance travelled since the start of the run.
    pub distance_m: f64,
    /// Plant time since the start of the run.
    pub time_s: f64,
}

/// A decoded frame. E2E-protected ones carry their raw payload's check
/// result separately (see [`super::E2eReceiver`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Decoded {
    /// `WheelSpeeds`.
    WheelSpeeds(WheelSpeedsMsg),
    /// `EcbCurrents`.
    EcbCurrents(EcbCurrentsMsg),
    /// `ChassisSensors`.
    Chassis(ChassisMsg),
    /// `PwmDuty`.
    Duty(DutyMsg),
    /// `ControllerStatus`.
    Status(StatusMsg),
    /// `ControllerTorque`.
    TorqueCmd(TorqueCmdMsg),
    /// `WheelTorques`.
    WheelTorques(WheelTorquesMsg),
    /// `VehicleTruth`.
    Truth(TruthMsg),
}

fn frame_of(id: Id, data: &[u8]) -> CanFrame {
    // Every generated message is at most 8 bytes (classic CAN DBC), so this
    // cannot fail; the fallback keeps the function total.
    CanFrame::new(id, data).unwrap_or_else(|| CanFrame::from_parts(id, &[]).unwrap_or_else(|| unreachable!()))
}

/// A zeroed message of a generated type.
macro_rules! blank {
    ($ty:ident) => {
        match m::$ty::try_from(&[0u8; m::$ty::MESSAGE_SIZE][..]) {
            Ok(f) => f,
            // The buffer has exactly the message's size, the only thing
            // `try_from` checks.
            Err(_) => unreachable!("zeroed buffer has MESSAGE_SIZE bytes"),
        }
    };
}

/// Writes the E2E CRC into byte 0 (`Crc`) of a message whose counter is set.
macro_rules! protect {
    ($f:ident, $ty:ident) => {
        let crc = e2e::crc(super::spec_of(m::$ty::MESSAGE_ID).e2e_data_id.unwrap_or(0), $f.raw());
        $f.set_crc_raw_val(crc);
    };
}

macro_rules! raw_u {
    ($scale:expr, $v:expr) => {
        // `Scaling::raw` saturates to the signal's range, which fits its
        // raw type by construction of the DBC, so the cast never truncates.
        $scale.raw($v) as _
    };
}

/// Encodes `WheelSpeeds` with the next alive counter and its CRC.
pub fn encode_wheel_speeds(msg: &WheelSpeedsMsg, tx: &mut E2eSender) -> CanFrame {
    let mut f = blank!(WheelSpeeds);
    f.set_alive_counter_raw_val(tx.next_counter());
    let [fl, fr, rl, rr] = msg.speed_radps.0;
    f.set_speed_fl_raw_val(raw_u!(s::WHEEL_SPEEDS_SPEED_FL, fl));
    f.set_speed_fr_raw_val(raw_u!(s::WHEEL_SPEEDS_SPEED_FR, fr));
    f.set_speed_rl_raw_val(raw_u!(s::WHEEL_SPEEDS_SPEED_RL, rl));
    f.set_speed_rr_raw_val(raw_u!(s::WHEEL_SPEEDS_SPEED_RR, rr));
    protect!(f, WheelSpeeds);
    frame_of(m::WheelSpeeds::MESSAGE_ID, f.raw())
}

/// Encodes `EcbCurrents` with the next alive counter and its CRC.
pub fn encode_ecb_currents(msg: &EcbCurrentsMsg, tx: &mut E2eSender) -> CanFrame {
    let mut f = blank!(EcbCurrents);
    f.set_alive_counter_raw_val(tx.next_counter());
    let [fl, fr, rl, rr] = msg.current_a.0;
    f.set_current_fl_raw_val(raw_u!(s::ECB_CURRENTS_CURRENT_FL, fl));
    f.set_current_fr_raw_val(raw_u!(s::ECB_CURRENTS_CURRENT_FR, fr));
    f.set_current_rl_raw_val(raw_u!(s::ECB_CURRENTS_CURRENT_RL, rl));
    f.set_current_rr_raw_val(raw_u!(s::ECB_CURRENTS_CURRENT_RR, rr));
    protect!(f, EcbCurrents);
    frame_of(m::EcbCurrents::MESSAGE_ID, f.raw())
}

/// Encodes `ChassisSensors` with the next alive counter and its CRC.
pub fn encode_chassis(msg: &ChassisMsg, tx: &mut E2eSender) -> CanFrame {
    let mut f = blank!(ChassisSensors);
    f.set_alive_counter_raw_val(tx.next_counter());
    f.set_long_accel_raw_val(raw_u!(s::CHASSIS_SENSORS_LONG_ACCEL, msg.long_accel_mps2));
    f.set_brake_pedal_raw_val(raw_u!(s::CHASSIS_SENSORS_BRAKE_PEDAL, msg.pedal));
    protect!(f, ChassisSensors);
    frame_of(m::ChassisSensors::MESSAGE_ID, f.raw())
}

/// Encodes `PwmDuty` with the next alive counter and its CRC.
pub fn encode_duty(msg: &DutyMsg, tx: &mut E2eSender) -> CanFrame {
    let mut f = blank!(PwmDuty);
    f.set_alive_counter_raw_val(tx.next_counter());
    let [fl, fr, rl, rr] = msg.duty.0;
    f.set_duty_fl_raw_val(raw_u!(s::PWM_DUTY_DUTY_FL, fl * 100.0));
    f.set_duty_fr_raw_val(raw_u!(s::PWM_DUTY_DUTY_FR, fr * 100.0));
    f.set_duty_rl_raw_val(raw_u!(s::PWM_DUTY_DUTY_RL, rl * 100.0));
    f.set_duty_rr_raw_val(raw_u!(s::PWM_DUTY_DUTY_RR, rr * 100.0));
    let [afl, afr, arl, arr] = msg.abs_active.0;
    f.set_abs_active_fl_raw_val(u8::from(afl));
    f.set_abs_active_fr_raw_val(u8::from(afr));
    f.set_abs_active_rl_raw_val(u8::from(arl));
    f.set_abs_active_rr_raw_val(u8::from(arr));
    protect!(f, PwmDuty);
    frame_of(m::PwmDuty::MESSAGE_ID, f.raw())
}

/// Encodes `ControllerStatus`.
pub fn encode_status(msg: &StatusMsg) -> CanFrame {
    let mut f = blank!(ControllerStatus);
    let [afl, afr, arl, arr] = msg.abs_mode.0;
    f.set_abs_mode_fl_raw_val(u8::from(afl));
    f.set_abs_mode_fr_raw_val(u8::from(afr));
    f.set_abs_mode_rl_raw_val(u8::from(arl));
    f.set_abs_mode_rr_raw_val(u8::from(arr));
    f.set_node_state_raw_val(match msg.state {
        NodeState::Idle => 0,
        NodeState::Armed => 1,
        NodeState::Running => 2,
        NodeState::SafeStop => 3,
    });
    let fa = &msg.faults;
    let [wfl, wfr, wrl, wrr] = fa.wheel.0;
    f.set_fault_wheel_fl_raw_val(u8::from(wfl));
    f.set_fault_wheel_fr_raw_val(u8::from(wfr));
    f.set_fault_wheel_rl_raw_val(u8::from(wrl));
    f.set_fault_wheel_rr_raw_val(u8::from(wrr));
    f.set_fault_pedal_raw_val(u8::from(fa.pedal));
    f.set_fault_accel_raw_val(u8::from(fa.accel));
    f.set_fault_all_wheels_raw_val(u8::from(fa.all_wheels));
    f.set_fault_e2e_raw_val(u8::from(fa.e2e));
    f.set_fault_implausible_raw_val(u8::from(fa.implausible));
    f.set_fault_second_sender_raw_val(u8::from(fa.second_sender));
    f.set_est_speed_raw_val(raw_u!(s::CONTROLLER_STATUS_EST_SPEED, msg.est_speed_mps));
    let [sfl, sfr, srl, srr] = msg.slip.0;
    f.set_slip_fl_raw_val(raw_u!(s::CONTROLLER_STATUS_SLIP_FL, sfl));
    f.set_slip_fr_raw_val(raw_u!(s::CONTROLLER_STATUS_SLIP_FR, sfr));
    f.set_slip_rl_raw_val(raw_u!(s::CONTROLLER_STATUS_SLIP_RL, srl));
    f.set_slip_rr_raw_val(raw_u!(s::CONTROLLER_STATUS_SLIP_RR, srr));
    frame_of(m::ControllerStatus::MESSAGE_ID, f.raw())
}

/// Encodes `ControllerTorque`.
pub fn encode_torque_cmd(msg: &TorqueCmdMsg) -> CanFrame {
    let mut f = blank!(ControllerTorque);
    let [fl, fr, rl, rr] = msg.torque_nm.0;
    f.set_torque_cmd_fl_raw_val(raw_u!(s::CONTROLLER_TORQUE_TORQUE_CMD_FL, fl));
    f.set_torque_cmd_fr_raw_val(raw_u!(s::CONTROLLER_TORQUE_TORQUE_CMD_FR, fr));
    f.set_torque_cmd_rl_raw_val(raw_u!(s::CONTROLLER_TORQUE_TORQUE_CMD_RL, rl));
    f.set_torque_cmd_rr_raw_val(raw_u!(s::CONTROLLER_TORQUE_TORQUE_CMD_RR, rr));
    frame_of(m::ControllerTorque::MESSAGE_ID, f.raw())
}

/// Encodes `WheelTorques`.
pub fn encode_wheel_torques(msg: &WheelTorquesMsg) -> CanFrame {
    let mut f = blank!(WheelTorques);
    let [fl, fr, rl, rr] = msg.torque_nm.0;
    f.set_torque_fl_raw_val(raw_u!(s::WHEEL_TORQUES_TORQUE_FL, fl));
    f.set_torque_fr_raw_val(raw_u!(s::WHEEL_TORQUES_TORQUE_FR, fr));
    f.set_torque_rl_raw_val(raw_u!(s::WHEEL_TORQUES_TORQUE_RL, rl));
    f.set_torque_rr_raw_val(raw_u!(s::WHEEL_TORQUES_TORQUE_RR, rr));
    frame_of(m::WheelTorques::MESSAGE_ID, f.raw())
}

/// Encodes `VehicleTruth`.
pub fn encode_truth(msg: &TruthMsg) -> CanFrame {
    let mut f = blank!(VehicleTruth);
    f.set_speed_true_raw_val(raw_u!(s::VEHICLE_TRUTH_SPEED_TRUE, msg.speed_mps));
    f.set_distance_raw_val(raw_u!(s::VEHICLE_TRUTH_DISTANCE, msg.distance_m));
    f.set_sim_time_raw_val(raw_u!(s::VEHICLE_TRUTH_SIM_TIME, msg.time_s));
    frame_of(m::VehicleTruth::MESSAGE_ID, f.raw())
}

/// The E2E data ID of a protected identifier (the DBC's `E2EDataID`),
/// `None` for unprotected ones.
pub fn e2e_data_id(id: u32) -> Option<u16> {
    super::message(id).and_then(|m| m.e2e_data_id)
}

fn wheels(v: [f32; 4]) -> Wheels<f64> {
    Wheels(v.map(f64::from))
}

/// Decodes any frame of the message set (no E2E check: see
/// [`super::E2eReceiver`]).
pub fn decode(frame: &CanFrame) -> Result<Decoded, CodecError> {
    let id = frame.raw_id();
    let msg = m::Messages::from_can_message(frame.id(), frame.data()).map_err(|e| match e {
        m::CanError::InvalidPayloadSize => CodecError::WrongLength {
            id,
            expected: crate::can::scaling::MESSAGES.iter().find(|s| s.id == id).map_or(0, |s| usize::from(s.dlc)),
            received: frame.dlc(),
        },
        _ => CodecError::UnknownId { id },
    })?;
    Ok(match msg {
        m::Messages::WheelSpeeds(f) => Decoded::WheelSpeeds(WheelSpeedsMsg {
            speed_radps: wheels([f.speed_fl(), f.speed_fr(), f.speed_rl(), f.speed_rr()]),
        }),
        m::Messages::EcbCurrents(f) => Decoded::EcbCurrents(EcbCurrentsMsg {
            current_a: wheels([f.current_fl(), f.current_fr(), f.current_rl(), f.current_rr()]),
        }),
        m::Messages::ChassisSensors(f) => Decoded::Chassis(ChassisMsg {
            long_accel_mps2: f64::from(f.long_accel()),
            pedal: f64::from(f.brake_pedal()),
        }),
        m::Messages::PwmDuty(f) => Decoded::Duty(DutyMsg {
            duty: Wheels([f.duty_fl(), f.duty_fr(), f.duty_rl(), f.duty_rr()].map(|d| f64::from(d) / 100.0)),
            abs_active: Wheels([f.abs_active_fl(), f.abs_active_fr(), f.abs_active_rl(), f.abs_active_rr()]),
        }),
        m::Messages::ControllerStatus(f) => Decoded::Status(StatusMsg {
            abs_mode: Wheels([f.abs_mode_fl(), f.abs_mode_fr(), f.abs_mode_rl(), f.abs_mode_rr()]),
            state: match f.node_state_raw_val() {
                0 => NodeState::Idle,
                1 => NodeState::Armed,
                2 => NodeState::Running,
                _ => NodeState::SafeStop,
            },
            faults: Faults {
                wheel: Wheels([f.fault_wheel_fl(), f.fault_wheel_fr(), f.fault_wheel_rl(), f.fault_wheel_rr()]),
                pedal: f.fault_pedal(),
                accel: f.fault_accel(),
                all_wheels: f.fault_all_wheels(),
                e2e: f.fault_e2e(),
                implausible: f.fault_implausible(),
                second_sender: f.fault_second_sender(),
            },
            est_speed_mps: f64::from(f.est_speed()),
            slip: wheels([f.slip_fl(), f.slip_fr(), f.slip_rl(), f.slip_rr()]),
        }),
        m::Messages::ControllerTorque(f) => Decoded::TorqueCmd(TorqueCmdMsg {
            torque_nm: wheels([f.torque_cmd_fl(), f.torque_cmd_fr(), f.torque_cmd_rl(), f.torque_cmd_rr()]),
        }),
        m::Messages::WheelTorques(f) => Decoded::WheelTorques(WheelTorquesMsg {
            torque_nm: wheels([f.torque_fl(), f.torque_fr(), f.torque_rl(), f.torque_rr()]),
        }),
        m::Messages::VehicleTruth(f) => Decoded::Truth(TruthMsg {
            speed_mps: f64::from(f.speed_true()),
            distance_m: f64::from(f.distance()),
            time_s: f64::from(f.sim_time()),
        }),
    })
}
