//! Sliding mode with sign() instead of SAT (Lee & Park 1999): eq. (13) with
//! the switching term eta (Iw_i / R) Vx sign(kappa_th - kappa_i), inside
//! the same ABS-mode detection as `smc`. Without a boundary layer the
//! correction jumps by its full size whenever the slip crosses the target:
//! the law chatters, which is what Anwar & Zheng's SAT removes.

use super::smc::{eq13_torque_nm, sign, Friction, Smc};
use super::{AbsParams, WheelState};

/// Eq. (13) with sign(S): the same friction terms and eta as `smc`.
pub fn smc_sign_torque(p: &AbsParams, i: &WheelState) -> f64 {
    let f = Friction { mu: i.mu, total_force_n: i.total_tire_force_n };
    eq13_torque_nm(i, f, p.eta, sign(p.target_slip - i.slip))
}

/// The `smc-sign` law: [`smc_sign_torque`] inside the ABS-mode detection.
pub fn law() -> Smc {
    Smc::with(smc_sign_torque)
}

#[cfg(test)]
mod tests {
    use super::super::smc::smc_torque;
    use super::*;
    use crate::control::laws::{test_wheel, SlipLaw};

    #[test]
    fn sign_switches_by_the_full_correction_where_sat_is_proportional() {
        // The paper's SAT law on the present slip (no lead), with the
        // paper's constant-rate reaching and no dive release, as smc-sign.
        let p = AbsParams { slip_lead_s: 0.0, reach_gain: 0.0, dive_margin: 1.0, ..AbsParams::default() };
        let full = p.eta * 2.8 / 0.385 * 20.0;
        // Just below and just above the target: SAT barely moves, sign jumps.
        let below = test_wheel(p.target_slip - 0.001);
        let above = test_wheel(p.target_slip + 0.001);
        let jump_sign = smc_sign_torque(&p, &below) - smc_sign_torque(&p, &above);
        let jump_sat = smc_torque(&p, &below) - smc_torque(&p, &above);
        assert!((jump_sign - 2.0 * full).abs() < 5.0, "sign jump {jump_sign} vs {}", 2.0 * full);
        assert!(jump_sat < 0.05 * full, "SAT jump {jump_sat}");
        // Outside the boundary layer the two agree.
        let deep = test_wheel(0.6);
        assert!((smc_sign_torque(&p, &deep) - smc_torque(&p, &deep)).abs() < 1e-9);
        // On the surface the switching term vanishes.
        let on = test_wheel(p.target_slip);
        assert!((smc_sign_torque(&p, &on) - smc_torque(&p, &on)).abs() < 1e-9);
    }

    #[test]
    fn in_abs_mode_it_never_brakes_harder_than_the_driver() {
        let p = AbsParams::default();
        let mut law = law();
        let mut w = test_wheel(0.3);
        let nm = law.step(&p, &w, 1e-3);
        assert!(law.active());
        assert!(nm > 0.0 && nm < 3000.0);
        // Below target the sign term asks for more than a light pedal gives.
        w.slip = 0.15;
        w.driver_nm = 800.0;
        assert_eq!(law.step(&p, &w, 1e-3), 800.0);
    }
}
