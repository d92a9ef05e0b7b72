//! The signals the two nodes exchange, by the name a rig profile maps them
//! under, with the quantity each carries and whether a rig must map it.

/// What a signal measures, which fixes the units it may be given in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Quantity {
    /// Wheel angular speed, rad/s inside.
    AngularSpeed,
    /// Coil current, A inside.
    Current,
    /// A ratio 0..1 inside (duty, pedal, slip).
    Fraction,
    /// Acceleration, m/s² inside.
    Acceleration,
    /// Vehicle speed, m/s inside.
    Speed,
    /// Torque, N m inside.
    Torque,
    /// Distance, m inside.
    Distance,
    /// Time, s inside.
    Time,
    /// A flag or a state number: the raw value, no unit.
    Count,
}

/// The frame of the built-in message set a signal belongs to. Each group is
/// one message of a rig as well (see [`super::rig::Rig`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Group {
    /// PWM duty and ABS flags (controller to plant).
    Duty,
    /// Wheel speeds (plant to controller).
    WheelSpeeds,
    /// ECB coil currents (plant to controller).
    EcbCurrents,
    /// Accelerometer and pedal (plant to controller).
    Chassis,
    /// Controller status (controller, for loggers and the plant's report).
    Status,
    /// Torque commands (controller, for loggers).
    TorqueCmd,
    /// Measured wheel torques (plant, instrumentation).
    WheelTorques,
    /// Vehicle truth (plant, instrumentation).
    Truth,
}

impl Group {
    /// Every group, in the order of the built-in DBC's message table.
    pub const ALL: [Group; 8] = [
        Group::Duty,
        Group::WheelSpeeds,
        Group::EcbCurrents,
        Group::Chassis,
        Group::Status,
        Group::TorqueCmd,
        Group::WheelTorques,
        Group::Truth,
    ];

    /// Its signals: a range of [`SIGNALS`] (they are consecutive).
    pub const fn signals(self) -> std::ops::Range<usize> {
        let mut i = 0;
        let mut first = usize::MAX;
        let mut n = 0;
        while i < SIGNALS.len() {
            if SIGNALS[i].group as u8 == self as u8 {
                if first == usize::MAX {
                    first = i;
                }
                n += 1;
            }
            i += 1;
        }
        first..first + n
    }

    /// Whether the plant node sends it (otherwise the controller does).
    pub fn from_plant(self) -> bool {
        matches!(self, Group::WheelSpeeds | Group::EcbCurrents | Group::Chassis | Group::WheelTorques | Group::Truth)
    }
}

/// One signal the nodes exchange.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SigInfo {
    /// Its key in a profile's `[signals]` table.
    pub key: &'static str,
    /// The frame it belongs to.
    pub group: Group,
    /// What it measures.
    pub quantity: Quantity,
    /// A rig must map it (control signals); optional ones that are left out
    /// are not sent, and not scored where the score needs them.
    pub required: bool,
    /// Message and signal of the built-in DBC.
    pub builtin: (&'static str, &'static str),
}

macro_rules! sigs {
    ($( $variant:ident = $key:literal, $group:ident, $q:ident, $req:literal, $msg:literal . $sig:literal; )*) => {
        /// Every signal the nodes exchange, as an index into [`SIGNALS`].
        #[derive(Debug, Clone, Copy, PartialEq, Eq)]
        #[allow(missing_docs)]
        pub enum Sig { $( $variant, )* }

        /// Every signal, in [`Sig`] order.
        pub const SIGNALS: &[SigInfo] = &[
            $( SigInfo { key: $key, group: Group::$group, quantity: Quantity::$q, required: $req, builtin: ($msg, $sig) }, )*
        ];
    };
}

sigs! {
    WheelSpeedFl = "wheel_speed_fl", WheelSpeeds, AngularSpeed, true, "WheelSpeeds"."SpeedFl";
    WheelSpeedFr = "wheel_speed_fr", WheelSpeeds, AngularSpeed, true, "WheelSpeeds"."SpeedFr";
    WheelSpeedRl = "wheel_speed_rl", WheelSpeeds, AngularSpeed, true, "WheelSpeeds"."SpeedRl";
    WheelSpeedRr = "wheel_speed_rr", WheelSpeeds, AngularSpeed, true, "WheelSpeeds"."SpeedRr";
    EcbCurrentFl = "ecb_current_fl", EcbCurrents, Current, true, "EcbCurrents"."CurrentFl";
    EcbCurrentFr = "ecb_current_fr", EcbCurrents, Current, true, "EcbCurrents"."CurrentFr";
    EcbCurrentRl = "ecb_current_rl", EcbCurrents, Current, true, "EcbCurrents"."CurrentRl";
    EcbCurrentRr = "ecb_current_rr", EcbCurrents, Current, true, "EcbCurrents"."CurrentRr";
    LongAccel = "long_accel", Chassis, Acceleration, true, "ChassisSensors"."LongAccel";
    BrakePedal = "brake_pedal", Chassis, Fraction, true, "ChassisSensors"."BrakePedal";
    DutyFl = "duty_fl", Duty, Fraction, true, "PwmDuty"."DutyFl";
    DutyFr = "duty_fr", Duty, Fraction, true, "PwmDuty"."DutyFr";
    DutyRl = "duty_rl", Duty, Fraction, true, "PwmDuty"."DutyRl";
    DutyRr = "duty_rr", Duty, Fraction, true, "PwmDuty"."DutyRr";
    AbsActiveFl = "abs_active_fl", Duty, Count, false, "PwmDuty"."AbsActiveFl";
    AbsActiveFr = "abs_active_fr", Duty, Count, false, "PwmDuty"."AbsActiveFr";
    AbsActiveRl = "abs_active_rl", Duty, Count, false, "PwmDuty"."AbsActiveRl";
    AbsActiveRr = "abs_active_rr", Duty, Count, false, "PwmDuty"."AbsActiveRr";
    AbsModeFl = "abs_mode_fl", Status, Count, false, "ControllerStatus"."AbsModeFl";
    AbsModeFr = "abs_mode_fr", Status, Count, false, "ControllerStatus"."AbsModeFr";
    AbsModeRl = "abs_mode_rl", Status, Count, false, "ControllerStatus"."AbsModeRl";
    AbsModeRr = "abs_mode_rr", Status, Count, false, "ControllerStatus"."AbsModeRr";
    NodeState = "node_state", Status, Count, false, "ControllerStatus"."NodeState";
    FaultImplausible = "fault_implausible", Status, Count, false, "ControllerStatus"."FaultImplausible";
    FaultSecondSender = "fault_second_sender", Status, Count, false, "ControllerStatus"."FaultSecondSender";
    FaultWheelFl = "fault_wheel_fl", Status, Count, false, "ControllerStatus"."FaultWheelFl";
    FaultWheelFr = "fault_wheel_fr", Status, Count, false, "ControllerStatus"."FaultWheelFr";
    FaultWheelRl = "fault_wheel_rl", Status, Count, false, "ControllerStatus"."FaultWheelRl";
    FaultWheelRr = "fault_wheel_rr", Status, Count, false, "ControllerStatus"."FaultWheelRr";
    FaultPedal = "fault_pedal", Status, Count, false, "ControllerStatus"."FaultPedal";
    FaultAccel = "fault_accel", Status, Count, false, "ControllerStatus"."FaultAccel";
    FaultAllWheels = "fault_all_wheels", Status, Count, false, "ControllerStatus"."FaultAllWheels";
    FaultE2e = "fault_e2e", Status, Count, false, "ControllerStatus"."FaultE2e";
    EstSpeed = "est_speed", Status, Speed, false, "ControllerStatus"."EstSpeed";
    SlipFl = "slip_fl", Status, Fraction, false, "ControllerStatus"."SlipFl";
    SlipFr = "slip_fr", Status, Fraction, false, "ControllerStatus"."SlipFr";
    SlipRl = "slip_rl", Status, Fraction, false, "ControllerStatus"."SlipRl";
    SlipRr = "slip_rr", Status, Fraction, false, "ControllerStatus"."SlipRr";
    TorqueCmdFl = "torque_cmd_fl", TorqueCmd, Torque, false, "ControllerTorque"."TorqueCmdFl";
    TorqueCmdFr = "torque_cmd_fr", TorqueCmd, Torque, false, "ControllerTorque"."TorqueCmdFr";
    TorqueCmdRl = "torque_cmd_rl", TorqueCmd, Torque, false, "ControllerTorque"."TorqueCmdRl";
    TorqueCmdRr = "torque_cmd_rr", TorqueCmd, Torque, false, "ControllerTorque"."TorqueCmdRr";
    WheelTorqueFl = "wheel_torque_fl", WheelTorques, Torque, false, "WheelTorques"."TorqueFl";
    WheelTorqueFr = "wheel_torque_fr", WheelTorques, Torque, false, "WheelTorques"."TorqueFr";
    WheelTorqueRl = "wheel_torque_rl", WheelTorques, Torque, false, "WheelTorques"."TorqueRl";
    WheelTorqueRr = "wheel_torque_rr", WheelTorques, Torque, false, "WheelTorques"."TorqueRr";
    TruthSpeed = "truth_speed", Truth, Speed, false, "VehicleTruth"."SpeedTrue";
    TruthDistance = "truth_distance", Truth, Distance, false, "VehicleTruth"."Distance";
    TruthTime = "truth_time", Truth, Time, false, "VehicleTruth"."SimTime";
}

/// Number of signals.
pub const N_SIGNALS: usize = SIGNALS.len();

impl Sig {
    /// Its description.
    pub fn info(self) -> &'static SigInfo {
        &SIGNALS[self as usize]
    }

    /// The signal a key names.
    pub fn by_key(key: &str) -> Option<usize> {
        SIGNALS.iter().position(|s| s.key == key)
    }
}

/// One value per signal, in internal units, indexed by [`Sig`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Values(pub [f64; N_SIGNALS]);

impl Default for Values {
    fn default() -> Self {
        Self([0.0; N_SIGNALS])
    }
}

impl Values {
    /// The value of one signal.
    pub fn get(&self, s: Sig) -> f64 {
        self.0[s as usize]
    }

    /// Sets one signal.
    pub fn set(&mut self, s: Sig, v: f64) {
        self.0[s as usize] = v;
    }

    /// Four consecutive signals from `first` (FL FR RL RR).
    pub fn wheels(&self, first: Sig) -> [f64; 4] {
        let i = first as usize;
        [self.0[i], self.0[i + 1], self.0[i + 2], self.0[i + 3]]
    }

    /// Sets four consecutive signals from `first` (FL FR RL RR).
    pub fn set_wheels(&mut self, first: Sig, v: [f64; 4]) {
        let i = first as usize;
        self.0[i..i + 4].copy_from_slice(&v);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wheel_signals_are_consecutive_in_fl_fr_rl_rr_order() {
        for first in
            [Sig::WheelSpeedFl, Sig::EcbCurrentFl, Sig::DutyFl, Sig::AbsActiveFl, Sig::AbsModeFl, Sig::FaultWheelFl]
                .into_iter()
                .chain([Sig::SlipFl, Sig::TorqueCmdFl, Sig::WheelTorqueFl])
        {
            let i = first as usize;
            for (k, suffix) in ["_fl", "_fr", "_rl", "_rr"].iter().enumerate() {
                assert!(SIGNALS[i + k].key.ends_with(suffix), "{}", SIGNALS[i + k].key);
                assert_eq!(SIGNALS[i + k].group, SIGNALS[i].group);
            }
        }
        for g in Group::ALL {
            assert_eq!(Group::ALL[g as usize], g, "ALL is in declaration order");
            let r = g.signals();
            assert!(SIGNALS.iter().enumerate().all(|(i, s)| (s.group == g) == r.contains(&i)), "{g:?}");
        }
        let mut keys: Vec<_> = SIGNALS.iter().map(|s| s.key).collect();
        keys.sort_unstable();
        keys.dedup();
        assert_eq!(keys.len(), N_SIGNALS, "keys are unique");
    }
}
