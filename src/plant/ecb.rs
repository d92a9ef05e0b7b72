//! The eddy-current brake: coil, driver and torque characteristic (Kloss
//! form in wheel speed, square law with saturation in current).

use serde::{Deserialize, Serialize};

/// Eddy-current brake: coil, driver and torque characteristic.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EcbParams {
    /// Driver supply voltage (the paper's 36 V system).
    pub supply_voltage_v: f64,
    /// Coil resistance.
    pub coil_resistance_ohm: f64,
    /// Coil inductance.
    pub coil_inductance_h: f64,
    /// Torque at full current (supply / resistance) and the critical speed.
    pub peak_torque_nm: f64,
    /// Wheel speed of the torque peak (Kloss form).
    pub critical_speed_radps: f64,
    /// Magnetic saturation: torque ~ (1+k) x^2 / (1 + k x^2), x = i / i_full.
    pub saturation: f64,
}

impl Default for EcbParams {
    fn default() -> Self {
        Self {
            supply_voltage_v: 36.0,
            coil_resistance_ohm: 1.2,
            coil_inductance_h: 0.024,
            peak_torque_nm: 3000.0,
            critical_speed_radps: 30.0,
            saturation: 0.3,
        }
    }
}

impl EcbParams {
    /// Steady-state current at 100 % duty.
    pub fn full_current_a(&self) -> f64 {
        self.supply_voltage_v / self.coil_resistance_ohm
    }

    /// Brake torque (>= 0, opposing rotation) at wheel speed `omega_radps`
    /// and coil current `current_a`. Zero at standstill; Kloss form in speed,
    /// square law with saturation in current.
    pub fn torque_nm(&self, omega_radps: f64, current_a: f64) -> f64 {
        self.torque_at_full_nm(omega_radps, current_a, self.full_current_a())
    }

    /// [`Self::torque_nm`] with [`Self::full_current_a`] worked out by the
    /// caller (the plant does once per step, not on every wheel and substep).
    #[inline]
    pub fn torque_at_full_nm(&self, omega_radps: f64, current_a: f64, full_current_a: f64) -> f64 {
        let w = omega_radps.abs() / self.critical_speed_radps;
        let speed_factor = 2.0 * w / (1.0 + w * w);
        let x = (current_a / full_current_a).max(0.0);
        let x2 = x * x;
        let current_factor = (1.0 + self.saturation) * x2 / (1.0 + self.saturation * x2);
        self.peak_torque_nm * speed_factor * current_factor
    }

    /// Torque at full current: the most this ECB can give at `omega_radps`.
    pub fn max_torque_nm(&self, omega_radps: f64) -> f64 {
        self.torque_nm(omega_radps, self.full_current_a())
    }

    /// The coil's time constant L / R.
    pub fn coil_time_constant_s(&self) -> f64 {
        self.coil_inductance_h / self.coil_resistance_ohm
    }

    /// The most of its full-current torque this ECB can give `t_s` after its
    /// coil, carrying no current, is first driven: at 100 % duty the current
    /// is `i_full (1 - exp(-t R / L))` (L di/dt = V - R i), and no driver
    /// makes it rise faster; the torque's share at that current is the same
    /// at every wheel speed (the Kloss form multiplies the current's
    /// factor). 0 at `t_s <= 0`, rising to 1.
    pub fn fastest_torque_share(&self, t_s: f64) -> f64 {
        if t_s <= 0.0 {
            return 0.0;
        }
        let x = -(-t_s / self.coil_time_constant_s()).exp_m1();
        let x2 = x * x;
        (1.0 + self.saturation) * x2 / (1.0 + self.saturation * x2)
    }
}
