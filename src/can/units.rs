//! Units a rig's DBC may give a signal in, and their factor to the internal
//! unit of its quantity.

use super::signals::Quantity;

/// Standard gravity, m/s².
const G_MPS2: f64 = 9.80665;

/// The internal unit of a quantity, as written in messages.
pub fn internal_unit(q: Quantity) -> &'static str {
    match q {
        Quantity::AngularSpeed => "rad/s",
        Quantity::Current => "A",
        Quantity::Fraction => "fraction (0..1)",
        Quantity::Acceleration => "m/s^2",
        Quantity::Speed => "m/s",
        Quantity::Torque => "N*m",
        Quantity::Distance => "m",
        Quantity::Time => "s",
        Quantity::Count => "no unit",
    }
}

/// The units accepted for a quantity (for messages).
pub fn accepted(q: Quantity) -> &'static str {
    match q {
        Quantity::AngularSpeed => "rad/s, rpm, deg/s, km/h, m/s, mph (the last three through the wheel radius)",
        Quantity::Current => "A, mA",
        Quantity::Fraction => "\"\", 1, fraction, %",
        Quantity::Acceleration => "m/s^2, g",
        Quantity::Speed => "m/s, km/h, mph",
        Quantity::Torque => "N*m, Nm, N m, kN*m",
        Quantity::Distance => "m, km, mm",
        Quantity::Time => "s, ms",
        Quantity::Count => "\"\" (a flag or a state number)",
    }
}

/// The factor `k` with internal value = DBC value * k, for a signal of
/// quantity `q` given in `unit`; `wheel_radius_m` converts a wheel's
/// surface speed to its angular speed. An unknown or incompatible unit is
/// an error naming the units that would do.
pub fn factor(q: Quantity, unit: &str, wheel_radius_m: f64) -> Result<f64, String> {
    let u = unit.trim();
    let k = match (q, u) {
        (Quantity::AngularSpeed, "rad/s") => Some(1.0),
        (Quantity::AngularSpeed, "rpm" | "1/min" | "U/min") => Some(std::f64::consts::TAU / 60.0),
        (Quantity::AngularSpeed, "deg/s") => Some(std::f64::consts::PI / 180.0),
        (Quantity::AngularSpeed, "km/h" | "kph") => Some(1.0 / (3.6 * wheel_radius_m)),
        (Quantity::AngularSpeed, "m/s") => Some(1.0 / wheel_radius_m),
        (Quantity::AngularSpeed, "mph") => Some(0.44704 / wheel_radius_m),
        (Quantity::Current, "A") => Some(1.0),
        (Quantity::Current, "mA") => Some(1e-3),
        (Quantity::Fraction, "" | "1" | "-" | "fraction") => Some(1.0),
        (Quantity::Fraction, "%") => Some(0.01),
        (Quantity::Acceleration, "m/s^2" | "m/s2" | "m/s\u{b2}" | "m/s/s") => Some(1.0),
        (Quantity::Acceleration, "g") => Some(G_MPS2),
        (Quantity::Speed, "m/s") => Some(1.0),
        (Quantity::Speed, "km/h" | "kph") => Some(1.0 / 3.6),
        (Quantity::Speed, "mph") => Some(0.44704),
        (Quantity::Torque, "N*m" | "Nm" | "N m" | "N.m" | "N\u{b7}m") => Some(1.0),
        (Quantity::Torque, "kN*m" | "kNm") => Some(1e3),
        (Quantity::Distance, "m") => Some(1.0),
        (Quantity::Distance, "km") => Some(1e3),
        (Quantity::Distance, "mm") => Some(1e-3),
        (Quantity::Time, "s") => Some(1.0),
        (Quantity::Time, "ms") => Some(1e-3),
        (Quantity::Count, "" | "-") => Some(1.0),
        _ => None,
    };
    k.filter(|k| k.is_finite() && *k > 0.0)
        .ok_or_else(|| format!("unit \"{u}\" is not one this signal can be in (it takes {})", accepted(q)))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn conversions_are_the_physical_ones() {
        // 36 km/h on a 0.5 m wheel: 10 m/s, 20 rad/s.
        assert!((36.0 * factor(Quantity::AngularSpeed, "km/h", 0.5).unwrap() - 20.0).abs() < 1e-12);
        assert!((60.0 * factor(Quantity::AngularSpeed, "rpm", 0.5).unwrap() - std::f64::consts::TAU).abs() < 1e-12);
        assert_eq!(factor(Quantity::Current, "mA", 0.5).unwrap(), 1e-3);
        assert_eq!(factor(Quantity::Fraction, "%", 0.5).unwrap(), 0.01);
        assert!((factor(Quantity::Acceleration, "g", 0.5).unwrap() - 9.80665).abs() < 1e-12);
    }

    #[test]
    fn incompatible_units_are_refused_with_the_alternatives() {
        let e = factor(Quantity::Current, "km/h", 0.5).unwrap_err();
        assert!(e.contains("\"km/h\"") && e.contains("mA"), "{e}");
        assert!(factor(Quantity::Fraction, "furlong", 0.5).is_err());
        assert!(factor(Quantity::Count, "%", 0.5).is_err());
    }
}
