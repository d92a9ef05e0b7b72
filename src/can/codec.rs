//! Typed encode/decode of every frame in the message set.
//!
//! Every frame goes through the built-in profile ([`Rig::builtin`]): the
//! packing plan compiled from `dbc/abs_hil.dbc` ([`super::plan`]), which
//! rounds to the nearest raw step and saturates at the DBC range. Values are in SI units with the unit in the
//! name; duty is a ratio 0..1 here and a percentage on the bus.

use super::e2e::E2eSender;
use super::rig::{Group, Rig};
use super::CanFrame;
use crate::wheel::Wheels;
use embedded_can::Id;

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

/// The encoders and decoder over one profile: the built-in one
/// ([`Codec::builtin`]) or a rig's. An encoder returns `None` when the
/// profile does not map the message (an optional one a rig does not carry):
/// it is then not sent.
#[derive(Debug, Clone, Copy)]
pub struct Codec<'r> {
    /// The profile.
    pub rig: &'r Rig,
}

impl Codec<'static> {
    /// The built-in profile's codec.
    pub fn builtin() -> Self {
        Self { rig: Rig::builtin() }
    }
}

fn bit(b: bool) -> f64 {
    if b {
        1.0
    } else {
        0.0
    }
}

/// The status frame's values, in the order of its signals in
/// `crate::rig::SIGNALS`.
fn status_values(msg: &StatusMsg) -> [f64; 20] {
    let [m0, m1, m2, m3] = msg.abs_mode.0.map(bit);
    let state = match msg.state {
        NodeState::Idle => 0.0,
        NodeState::Armed => 1.0,
        NodeState::Running => 2.0,
        NodeState::SafeStop => 3.0,
    };
    let fa = &msg.faults;
    let [w0, w1, w2, w3] = fa.wheel.0.map(bit);
    let [s0, s1, s2, s3] = msg.slip.0;
    [
        m0,
        m1,
        m2,
        m3,
        state,
        bit(fa.implausible),
        bit(fa.second_sender),
        w0,
        w1,
        w2,
        w3,
        bit(fa.pedal),
        bit(fa.accel),
        bit(fa.all_wheels),
        bit(fa.e2e),
        msg.est_speed_mps,
        s0,
        s1,
        s2,
        s3,
    ]
}

impl Codec<'_> {
    /// `WheelSpeeds` with the next alive counter and its CRC (where the
    /// profile protects it).
    pub fn wheel_speeds(&self, msg: &WheelSpeedsMsg, tx: &mut E2eSender) -> Option<CanFrame> {
        self.rig.encode_group(Group::WheelSpeeds, &msg.speed_radps.0, Some(tx))
    }

    /// `EcbCurrents`, protected as the profile says.
    pub fn ecb_currents(&self, msg: &EcbCurrentsMsg, tx: &mut E2eSender) -> Option<CanFrame> {
        self.rig.encode_group(Group::EcbCurrents, &msg.current_a.0, Some(tx))
    }

    /// `ChassisSensors`, protected as the profile says.
    pub fn chassis(&self, msg: &ChassisMsg, tx: &mut E2eSender) -> Option<CanFrame> {
        self.rig.encode_group(Group::Chassis, &[msg.long_accel_mps2, msg.pedal], Some(tx))
    }

    /// `PwmDuty`, protected as the profile says.
    pub fn duty(&self, msg: &DutyMsg, tx: &mut E2eSender) -> Option<CanFrame> {
        let [d0, d1, d2, d3] = msg.duty.0;
        let [a0, a1, a2, a3] = msg.abs_active.0.map(bit);
        self.rig.encode_group(Group::Duty, &[d0, d1, d2, d3, a0, a1, a2, a3], Some(tx))
    }

    /// `ControllerStatus`.
    pub fn status(&self, msg: &StatusMsg) -> Option<CanFrame> {
        self.rig.encode_group(Group::Status, &status_values(msg), None)
    }

    /// `ControllerTorque`.
    pub fn torque_cmd(&self, msg: &TorqueCmdMsg) -> Option<CanFrame> {
        self.rig.encode_group(Group::TorqueCmd, &msg.torque_nm.0, None)
    }

    /// `WheelTorques`.
    pub fn wheel_torques(&self, msg: &WheelTorquesMsg) -> Option<CanFrame> {
        self.rig.encode_group(Group::WheelTorques, &msg.torque_nm.0, None)
    }

    /// `VehicleTruth`.
    pub fn truth(&self, msg: &TruthMsg) -> Option<CanFrame> {
        self.rig.encode_group(Group::Truth, &[msg.speed_mps, msg.distance_m, msg.time_s], None)
    }

    /// Decodes any frame of the profile (no E2E check).
    pub fn decode(&self, frame: &CanFrame) -> Result<Decoded, CodecError> {
        self.rig.decode(frame)
    }
}

/// A built-in frame. Every group of the built-in profile is mapped
/// (`Rig::builtin` compiles only when they are), so the frame is always
/// there; the empty fallback keeps the function total.
fn total(f: Option<CanFrame>) -> CanFrame {
    f.unwrap_or_else(|| {
        CanFrame::from_parts(Id::Standard(embedded_can::StandardId::ZERO), &[]).unwrap_or_else(|| unreachable!())
    })
}

/// Encodes `WheelSpeeds` (built-in profile) with the next alive counter and its CRC.
pub fn encode_wheel_speeds(msg: &WheelSpeedsMsg, tx: &mut E2eSender) -> CanFrame {
    total(Codec::builtin().wheel_speeds(msg, tx))
}

/// Encodes `EcbCurrents` (built-in profile) with the next alive counter and its CRC.
pub fn encode_ecb_currents(msg: &EcbCurrentsMsg, tx: &mut E2eSender) -> CanFrame {
    total(Codec::builtin().ecb_currents(msg, tx))
}

/// Encodes `ChassisSensors` (built-in profile) with the next alive counter and its CRC.
pub fn encode_chassis(msg: &ChassisMsg, tx: &mut E2eSender) -> CanFrame {
    total(Codec::builtin().chassis(msg, tx))
}

/// Encodes `PwmDuty` (built-in profile) with the next alive counter and its CRC.
pub fn encode_duty(msg: &DutyMsg, tx: &mut E2eSender) -> CanFrame {
    total(Codec::builtin().duty(msg, tx))
}

/// Encodes `ControllerStatus` (built-in profile).
pub fn encode_status(msg: &StatusMsg) -> CanFrame {
    total(Codec::builtin().status(msg))
}

/// Encodes `ControllerTorque` (built-in profile).
pub fn encode_torque_cmd(msg: &TorqueCmdMsg) -> CanFrame {
    total(Codec::builtin().torque_cmd(msg))
}

/// Encodes `WheelTorques` (built-in profile).
pub fn encode_wheel_torques(msg: &WheelTorquesMsg) -> CanFrame {
    total(Codec::builtin().wheel_torques(msg))
}

/// Encodes `VehicleTruth` (built-in profile).
pub fn encode_truth(msg: &TruthMsg) -> CanFrame {
    total(Codec::builtin().truth(msg))
}

/// The E2E data ID of a protected identifier (the DBC's `E2EDataID`),
/// `None` for unprotected ones.
pub fn e2e_data_id(id: u32) -> Option<u16> {
    super::message(id).and_then(|m| m.e2e_data_id)
}

/// Decodes any frame of the message set (no E2E check: see
/// [`super::E2eReceiver`]).
pub fn decode(frame: &CanFrame) -> Result<Decoded, CodecError> {
    Codec::builtin().decode(frame)
}
