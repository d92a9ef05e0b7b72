//! A road of segments by distance, each for both sides or one side only.

use super::tire::Burckhardt;
use serde::{Deserialize, Serialize};

/// Which side of the vehicle a segment covers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Side {
    /// Both wheel tracks.
    #[default]
    Both,
    /// Left track only (FL, RL).
    Left,
    /// Right track only (FR, RR).
    Right,
}

/// A road surface from `from_m` on (until a later segment of the same side).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Segment {
    /// Start, in metres along the road (the front axle starts at 0).
    pub from_m: f64,
    /// Tire coefficients on this segment.
    pub tire: Burckhardt,
    /// Name of the surface, for reports.
    pub surface: String,
    /// Which track.
    pub side: Side,
}

/// The road: per track, segments sorted by start.
#[derive(Debug, Clone, PartialEq)]
pub struct Road {
    left: Vec<Track>,
    right: Vec<Track>,
    segments: Vec<Segment>,
}

/// One segment of one track: its start, its tire, and the tire's peak
/// friction (a log and an exp, worked out once here rather than on every
/// plant step).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Track {
    from_m: f64,
    tire: Burckhardt,
    peak_mu: f64,
}

impl Track {
    fn new(from_m: f64, tire: Burckhardt) -> Self {
        Self { from_m, tire, peak_mu: tire.peak_mu() }
    }
}

/// A road that does not cover a track from its start.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "the road does not cover the {side} track at 0 m: the first segment of every track must start at or before 0 m"
)]
pub struct RoadError {
    /// "left" or "right".
    pub side: &'static str,
}

impl Road {
    /// Builds a road; every track must be covered from 0 m (or before).
    pub fn new(segments: Vec<Segment>) -> Result<Self, RoadError> {
        let track = |left: bool| {
            let mut v: Vec<Track> = segments
                .iter()
                .filter(|s| s.side == Side::Both || (s.side == Side::Left) == left)
                .map(|s| Track::new(s.from_m, s.tire))
                .collect();
            // Stable: of two segments at the same start, the later one wins.
            v.sort_by(|a, b| a.from_m.total_cmp(&b.from_m));
            v
        };
        let (left, right) = (track(true), track(false));
        if left.first().is_none_or(|s| s.from_m > 0.0) {
            return Err(RoadError { side: "left" });
        }
        if right.first().is_none_or(|s| s.from_m > 0.0) {
            return Err(RoadError { side: "right" });
        }
        Ok(Self { left, right, segments })
    }

    /// One surface everywhere.
    pub fn uniform(surface: &str, tire: Burckhardt) -> Self {
        Self {
            left: vec![Track::new(0.0, tire)],
            right: vec![Track::new(0.0, tire)],
            segments: vec![Segment { from_m: 0.0, tire, surface: surface.into(), side: Side::Both }],
        }
    }

    /// Tire coefficients at `position_m` on the left or right track. Before
    /// the first segment, the first segment applies.
    pub fn tire_at(&self, position_m: f64, left: bool) -> Burckhardt {
        self.track_at(position_m, left).tire
    }

    /// [`Self::tire_at`] and that tire's peak friction
    /// ([`Burckhardt::peak_mu`], to the bit).
    pub fn tire_and_peak_at(&self, position_m: f64, left: bool) -> (Burckhardt, f64) {
        let t = self.track_at(position_m, left);
        (t.tire, t.peak_mu)
    }

    fn track_at(&self, position_m: f64, left: bool) -> &Track {
        let track = if left { &self.left } else { &self.right };
        // Few segments: a linear scan from the end is cheapest, no allocation.
        // `new` and `uniform` give every track a first segment.
        track.iter().rev().find(|s| s.from_m <= position_m).unwrap_or(&track[0])
    }

    /// The segments as given.
    pub fn segments(&self) -> &[Segment] {
        &self.segments
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::tire::surface;

    fn seg(from_m: f64, name: &str, side: Side) -> Segment {
        Segment { from_m, tire: surface(name).unwrap().tire, surface: name.into(), side }
    }

    #[test]
    fn split_and_jump_lookup() {
        let road = Road::new(vec![
            seg(0.0, "dry-asphalt", Side::Both),
            seg(40.0, "ice", Side::Left),
            seg(60.0, "snow", Side::Both),
        ])
        .unwrap();
        let dry = surface("dry-asphalt").unwrap().tire;
        assert_eq!(road.tire_at(-3.0, true), dry);
        assert_eq!(road.tire_at(39.9, true), dry);
        assert_eq!(road.tire_at(40.0, true), surface("ice").unwrap().tire);
        assert_eq!(road.tire_at(45.0, false), dry);
        assert_eq!(road.tire_at(61.0, false), surface("snow").unwrap().tire);
        for (at, left) in [(-3.0, true), (40.0, true), (45.0, false), (61.0, false)] {
            let (tire, peak) = road.tire_and_peak_at(at, left);
            assert_eq!(tire, road.tire_at(at, left));
            assert_eq!(peak.to_bits(), tire.peak_mu().to_bits());
        }
    }

    #[test]
    fn uncovered_track_is_an_error() {
        let err = Road::new(vec![seg(0.0, "snow", Side::Left)]).unwrap_err();
        assert_eq!(err.side, "right");
    }
}
