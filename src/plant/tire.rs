//! Tire-road friction: the Burckhardt model, mu(s) = c1 (1 - exp(-c2 s)) - c3 s.

use serde::{Deserialize, Serialize};

/// Burckhardt coefficients of one surface.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Burckhardt {
    /// c1.
    pub c1: f64,
    /// c2.
    pub c2: f64,
    /// c3.
    pub c3: f64,
}

/// A built-in surface.
#[derive(Debug, Clone, Copy)]
pub struct Surface {
    /// Name used in scenarios.
    pub name: &'static str,
    /// Coefficients.
    pub tire: Burckhardt,
    /// Where the numbers come from.
    pub source: &'static str,
}

/// Built-in surfaces. All but wet jennite are Burckhardt (1993) as tabulated
/// by Kiencke & Nielsen; wet jennite is fitted in docs/models.md.
pub const SURFACES: &[Surface] = &[
    Surface { name: "dry-asphalt", tire: Burckhardt { c1: 1.2801, c2: 23.99, c3: 0.52 }, source: "Burckhardt" },
    Surface { name: "wet-asphalt", tire: Burckhardt { c1: 0.857, c2: 33.822, c3: 0.347 }, source: "Burckhardt" },
    Surface { name: "dry-concrete", tire: Burckhardt { c1: 1.1973, c2: 25.168, c3: 0.5373 }, source: "Burckhardt" },
    Surface { name: "dry-cobblestone", tire: Burckhardt { c1: 1.3713, c2: 6.4565, c3: 0.6691 }, source: "Burckhardt" },
    Surface { name: "wet-cobblestone", tire: Burckhardt { c1: 0.4004, c2: 33.708, c3: 0.1204 }, source: "Burckhardt" },
    Surface { name: "snow", tire: Burckhardt { c1: 0.1946, c2: 94.129, c3: 0.0646 }, source: "Burckhardt" },
    Surface { name: "ice", tire: Burckhardt { c1: 0.05, c2: 306.39, c3: 0.0 }, source: "Burckhardt" },
    Surface {
        name: "wet-jennite",
        tire: Burckhardt { c1: 0.5500, c2: 20.05, c3: 0.2000 },
        source: "fit: peak 0.50 at slip 0.20 (Anwar & Zheng 2007), 0.35 locked",
    },
];

/// A built-in surface by name.
pub fn surface(name: &str) -> Option<&'static Surface> {
    SURFACES.iter().find(|s| s.name == name)
}

impl Burckhardt {
    /// Friction coefficient at slip `slip` (braking positive). Odd in slip,
    /// so a driven wheel (negative slip) gets a forward force. Slip is
    /// limited to -1..1.
    pub fn mu(&self, slip: f64) -> f64 {
        let s = slip.clamp(-1.0, 1.0);
        let a = s.abs();
        let m = self.c1 * (1.0 - (-self.c2 * a).exp()) - self.c3 * a;
        m.max(0.0).copysign(s)
    }

    /// [`Self::mu`] and its slope dmu/d|s| at `slip`, from one `exp`. The
    /// slope is 0 where the friction is held at 0 or the slip is clipped.
    pub fn mu_and_slope(&self, slip: f64) -> (f64, f64) {
        let s = slip.clamp(-1.0, 1.0);
        let a = s.abs();
        let e = (-self.c2 * a).exp();
        let m = self.c1 * (1.0 - e) - self.c3 * a;
        let slope = if m > 0.0 && slip.abs() < 1.0 { self.c1 * self.c2 * e - self.c3 } else { 0.0 };
        (m.max(0.0).copysign(s), slope)
    }

    /// Slip of peak friction, ln(c1 c2 / c3) / c2, within 0..1 (1 when the
    /// curve keeps rising, c3 = 0).
    pub fn peak_slip(&self) -> f64 {
        if self.c3 <= 0.0 {
            return 1.0;
        }
        ((self.c1 * self.c2 / self.c3).ln() / self.c2).clamp(0.0, 1.0)
    }

    /// Peak friction coefficient.
    pub fn peak_mu(&self) -> f64 {
        self.mu(self.peak_slip())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn peaks_per_surface_match_reference() {
        // (name, peak slip, peak mu), from s* = ln(c1 c2 / c3) / c2.
        let expect = [
            ("dry-asphalt", 0.170, 1.170),
            ("wet-asphalt", 0.131, 0.801),
            ("dry-concrete", 0.160, 1.090),
            ("dry-cobblestone", 0.400, 1.001),
            ("wet-cobblestone", 0.140, 0.380),
            ("snow", 0.060, 0.190),
            ("ice", 1.0, 0.050),
            ("wet-jennite", 0.200, 0.500),
        ];
        for (name, slip, mu) in expect {
            let t = surface(name).unwrap().tire;
            assert!((t.peak_slip() - slip).abs() < 0.002, "{name}: peak slip {}", t.peak_slip());
            assert!((t.peak_mu() - mu).abs() < 0.002, "{name}: peak mu {}", t.peak_mu());
            // It is a maximum.
            assert!(t.mu(slip * 0.8) < t.peak_mu() + 1e-12 && t.mu((slip * 1.2).min(1.0)) <= t.peak_mu() + 1e-12);
        }
    }

    #[test]
    fn wet_jennite_fit_holds() {
        let t = surface("wet-jennite").unwrap().tire;
        assert!((t.mu(0.2) - 0.5).abs() < 0.001);
        assert!((t.mu(1.0) - 0.35).abs() < 0.002);
    }

    #[test]
    fn slope_is_the_derivative_and_friction_the_same_bits() {
        for surf in SURFACES {
            let t = surf.tire;
            for k in 0..=200 {
                let s = -1.0 + f64::from(k) * 0.01 + 0.003;
                let (mu, slope) = t.mu_and_slope(s);
                assert_eq!(mu.to_bits(), t.mu(s).to_bits(), "{} at {s}", surf.name);
                if s.abs() < 0.995 && t.mu(s).abs() > 1e-6 {
                    let h = 1e-6;
                    let numeric = (t.mu(s.abs() + h) - t.mu(s.abs() - h)) / (2.0 * h);
                    assert!(
                        (slope - numeric).abs() < 1e-4 * (1.0 + numeric.abs()),
                        "{} at {s}: {slope} vs {numeric}",
                        surf.name
                    );
                }
            }
        }
    }

    #[test]
    fn friction_is_odd_and_zero_at_zero_slip() {
        let t = surface("dry-asphalt").unwrap().tire;
        assert_eq!(t.mu(0.0), 0.0);
        assert!((t.mu(-0.1) + t.mu(0.1)).abs() < 1e-12);
        assert_eq!(t.mu(3.0), t.mu(1.0));
    }
}
