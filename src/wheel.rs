//! Per-wheel arrays in the fixed order FL, FR, RL, RR.

use serde::{Deserialize, Serialize};
use std::ops::{Index, IndexMut};

/// One of the four wheels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Wheel {
    /// Front left.
    FL = 0,
    /// Front right.
    FR = 1,
    /// Rear left.
    RL = 2,
    /// Rear right.
    RR = 3,
}

impl Wheel {
    /// All four, in array order.
    pub const ALL: [Wheel; 4] = [Wheel::FL, Wheel::FR, Wheel::RL, Wheel::RR];

    /// Short name, as in reports.
    pub fn name(self) -> &'static str {
        ["FL", "FR", "RL", "RR"][self as usize]
    }

    /// Front axle.
    pub fn is_front(self) -> bool {
        matches!(self, Wheel::FL | Wheel::FR)
    }

    /// Left side.
    pub fn is_left(self) -> bool {
        matches!(self, Wheel::FL | Wheel::RL)
    }
}

/// A value per wheel, FL FR RL RR.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(transparent)]
pub struct Wheels<T>(pub [T; 4]);

impl<T: Copy> Wheels<T> {
    /// The same value on every wheel.
    pub fn splat(v: T) -> Self {
        Wheels([v; 4])
    }

    /// Front value on FL/FR, rear value on RL/RR.
    pub fn axles(front: T, rear: T) -> Self {
        Wheels([front, front, rear, rear])
    }

    /// Applies `f` to each wheel.
    pub fn map<U>(self, f: impl FnMut(T) -> U) -> Wheels<U> {
        Wheels(self.0.map(f))
    }

    /// Iterates in FL FR RL RR order.
    pub fn iter(&self) -> std::slice::Iter<'_, T> {
        self.0.iter()
    }
}

impl<T> Index<Wheel> for Wheels<T> {
    type Output = T;
    fn index(&self, w: Wheel) -> &T {
        &self.0[w as usize]
    }
}

impl<T> IndexMut<Wheel> for Wheels<T> {
    fn index_mut(&mut self, w: Wheel) -> &mut T {
        &mut self.0[w as usize]
    }
}
