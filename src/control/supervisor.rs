//! Supervisory controller: pedal to desired deceleration to wheel torques,
//! split in proportion to the dynamic normal loads (ideal brake
//! distribution). The loads are those of the deceleration the vehicle
//! actually has (measured), not the one asked for: when the front ECBs
//! cannot reach their share, as on dry asphalt, the rear is not starved by a
//! load transfer that does not happen.

use crate::vehicle::VehicleParams;
use crate::wheel::Wheels;
use serde::{Deserialize, Serialize};

/// Supervisory controller: pedal to deceleration to wheel torques.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SupervisorParams {
    /// Deceleration asked for at full pedal.
    pub max_decel_mps2: f64,
    /// Pedal travel below which no braking is asked for.
    pub pedal_deadband: f64,
}

impl Default for SupervisorParams {
    fn default() -> Self {
        Self { max_decel_mps2: 16.0, pedal_deadband: 0.02 }
    }
}

/// Desired deceleration (>= 0) for a pedal reading.
pub fn desired_decel_mps2(p: &SupervisorParams, pedal: f64) -> f64 {
    let travel = ((pedal - p.pedal_deadband) / (1.0 - p.pedal_deadband)).clamp(0.0, 1.0);
    travel * p.max_decel_mps2
}

/// Driver's torque command per wheel, at measured longitudinal
/// acceleration `accel_mps2` (negative when braking).
pub fn driver_torques_nm(p: &SupervisorParams, v: &VehicleParams, pedal: f64, accel_mps2: f64) -> Wheels<f64> {
    let decel = desired_decel_mps2(p, pedal);
    let loads = v.normal_loads_n(accel_mps2.min(0.0));
    let total: f64 = loads.iter().sum();
    let force = v.mass_kg * decel;
    loads.map(|fz| force * fz / total * v.wheel_radius_m)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn torques_sum_to_the_asked_deceleration_and_favour_the_front() {
        let p = SupervisorParams::default();
        let v = VehicleParams::default();
        let t = driver_torques_nm(&p, &v, 0.51, -4.0);
        let decel = desired_decel_mps2(&p, 0.51);
        let force: f64 = t.iter().sum::<f64>() / v.wheel_radius_m;
        assert!((force - v.mass_kg * decel).abs() < 1e-6);
        assert!(t.0[0] > t.0[2]);
        // Less actual deceleration leaves more of the demand on the rear.
        assert!(driver_torques_nm(&p, &v, 0.51, -2.0).0[2] > t.0[2]);
        assert_eq!(driver_torques_nm(&p, &v, 0.0, 0.0), Wheels::splat(0.0));
    }
}
