//! Rear-axle preview: a front wheel that dives toward lock has met a
//! surface that the rear wheel behind it meets one wheelbase later.
//!
//! A rear wheel that meets ice at the torque dry asphalt held cannot be
//! saved by its own law: its coil takes some 25 ms to let the torque go,
//! and in that time the wheel loses half its speed (docs/models.md 3.5).
//! What the front wheel on the same side found there is known a wheelbase
//! ahead: when the front dives, the rear's command is capped, from a
//! coil's release time before it arrives until shortly after, at the
//! torque the front's friction estimate says the new surface holds. Pure:
//! distances come from the speed estimate, no clock.

use crate::wheel::Wheel;

/// How long before the rear wheel reaches the front's dive point its cap
/// begins: the coil's release (about 1.5 of its 20 ms L/R time constants
/// for the torque, which goes with the square of the current, to fall to
/// a tenth). Every millisecond earlier is braking lost on the old surface.
pub const LEAD_S: f64 = 0.03;

/// How long after the rear reaches the dive point its cap ends; its own
/// law then takes over, with the low friction its observer saw under the
/// capped torque.
pub const HOLD_S: f64 = 0.02;

/// The cap over the front's friction estimate: room for the rear's share
/// of the load transfer and the estimate's noise.
pub const CAP_MARGIN: f64 = 1.5;

/// A front wheel's dive, waiting for its rear wheel.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Dive {
    /// Distance travelled at the dive.
    at_m: f64,
    /// The front wheel's friction estimate now.
    front_mu: f64,
}

/// The preview of both sides.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct AxlePreview {
    distance_m: f64,
    speed_mps: f64,
    dives: [Option<Dive>; 2],
}

/// Left 0, right 1.
fn side(w: Wheel) -> usize {
    match w {
        Wheel::FL | Wheel::RL => 0,
        Wheel::FR | Wheel::RR => 1,
    }
}

impl AxlePreview {
    /// One step: the vehicle moves on at the estimated speed.
    pub fn advance(&mut self, speed_mps: f64, dt_s: f64) {
        self.speed_mps = speed_mps.max(0.0);
        self.distance_m += self.speed_mps * dt_s;
    }

    /// Front wheel `w` with friction estimate `mu`: `dived` when it runs
    /// toward lock this step. A dive starts a preview for its rear wheel
    /// unless one is already waiting (the first dive is where the surface
    /// changed); while one waits, its cap follows the front's estimate (a
    /// minimum would keep the undershoot of the estimate's release, 0 on
    /// ice, for the whole window).
    pub fn front(&mut self, w: Wheel, dived: bool, mu: f64) {
        let d = &mut self.dives[side(w)];
        match d {
            Some(dive) => dive.front_mu = mu,
            None if dived => *d = Some(Dive { at_m: self.distance_m, front_mu: mu }),
            None => {}
        }
    }

    /// The cap on rear wheel `w`'s command, in units of its load times its
    /// radius (a friction share), if it is inside a preview's window; a
    /// preview whose window has passed ends here.
    pub fn rear_cap_mu(&mut self, w: Wheel, wheelbase_m: f64) -> Option<f64> {
        let d = &mut self.dives[side(w)];
        let dive = (*d)?;
        let arrive_m = dive.at_m + wheelbase_m;
        if self.distance_m > arrive_m + self.speed_mps * HOLD_S {
            *d = None;
            return None;
        }
        (self.distance_m >= arrive_m - self.speed_mps * LEAD_S).then_some(CAP_MARGIN * dive.front_mu)
    }

    /// Forgets every preview (ABS off, the pedal released).
    pub fn clear(&mut self) {
        self.dives = [None; 2];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_front_dive_caps_its_own_sides_rear_a_wheelbase_later_and_only_then() {
        // A front-left dive at 10 m/s with a 4 m wheelbase; the front's
        // estimate falls from 0.8 to 0.05 over 40 ms.
        let mut p = AxlePreview::default();
        let (v, dt, wheelbase) = (10.0, 1e-3, 4.0);
        p.front(Wheel::FL, true, 0.8);
        let mut capped = Vec::new();
        for k in 0..1000 {
            p.advance(v, dt);
            p.front(Wheel::FL, false, if k < 40 { 0.8 - 0.0187 * k as f64 } else { 0.05 });
            if let Some(c) = p.rear_cap_mu(Wheel::RL, wheelbase) {
                capped.push((k, c));
            }
            assert_eq!(p.rear_cap_mu(Wheel::RR, wheelbase), None, "the other side is not capped");
        }
        // From a coil's release before the rear reaches the dive point
        // until shortly after: (4.0 - 10 LEAD_S) m to (4.0 + 10 HOLD_S) m.
        let (from, to) = ((wheelbase - v * LEAD_S) / (v * dt), (wheelbase + v * HOLD_S) / (v * dt));
        let (first, last) = (capped[0].0 as f64, capped[capped.len() - 1].0 as f64);
        assert!((first - from).abs() <= 1.5 && (last - to).abs() <= 1.5, "{first}..{last} for {from}..{to}");
        // At what the front's estimate says of the new surface by then.
        assert!(capped.iter().all(|(_, c)| (*c - CAP_MARGIN * 0.05).abs() < 1e-9), "{capped:?}");
        // Gone once passed, and the pedal's release forgets a waiting one.
        assert_eq!(p.rear_cap_mu(Wheel::RL, wheelbase), None);
        p.front(Wheel::FR, true, 0.3);
        p.clear();
        for _ in 0..1000 {
            p.advance(v, dt);
            assert_eq!(p.rear_cap_mu(Wheel::RR, wheelbase), None);
        }
    }
}
