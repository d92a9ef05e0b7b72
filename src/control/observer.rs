//! The friction observer: each wheel's friction coefficient from its own
//! torque balance, and the piecewise-linear tire of eq. (6) used when it
//! has no valid measurement.

/// Friction of the piecewise-linear model, eq. (6).
pub fn piecewise_mu(alpha: f64, slip: f64, target_slip: f64) -> f64 {
    alpha * slip.clamp(0.0, target_slip)
}

/// How the friction estimate follows its observation this step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Track {
    /// Rises slowly ([`MU_TAU_S`]) and falls fast ([`MU_TAU_FALL_S`]): in
    /// ABS mode near the target slip, so that the estimate adapts to the
    /// surface instead of joining the slip loop's fast dynamics.
    Slow,
    /// Follows both ways fast ([`MU_TAU_FALL_S`]): outside ABS mode, and far
    /// below the target slip, where the tire is in its linear range and the
    /// observation is the friction the wheel carries. The estimate at ABS
    /// entry is then the road's, not a lagging one.
    Fast,
    /// Kept (a wheel released for a speed probe).
    Hold,
    /// Falls at once to the delay-matched observation
    /// ([`FrictionObserver::matched_mu`]) whenever that is lower, rises as
    /// in [`Track::Slow`]: a wheel running into lock, its slip far past the
    /// boundary layer. There the SAT term is saturated and worth only
    /// `eta Iw V / R` (about 180 N m at 35 km/h), so the equivalent torque
    /// `R mu Fz` is all that can release the wheel, and an estimate that
    /// still remembers the surface before a drop holds the brake on.
    Release,
    /// Rises at once to the delay-matched observation when that is more
    /// than [`APPLY_RISE`] above the estimate, otherwise as in
    /// [`Track::Fast`]: a wheel far below its target slip, where the SAT
    /// term is saturated the other way and the brake can only be applied
    /// as fast as the estimate climbs (a low-to-high jump).
    Apply,
}

/// How far the delay-matched observation must be above the estimate before
/// [`Track::Apply`] takes it at once: well above the observation's noise
/// (a few hundredths) and the overshoot of a spin-up, which the delay
/// matching removes. 0.1 fixed the same claims of the league; 0.3 missed
/// the ice-to-dry asphalt jump of `smc-adaptive`.
pub const APPLY_RISE: f64 = 0.2;

/// Estimates a wheel's friction coefficient from its torque balance,
/// mu = (Tb + Iw dw/dt) / (Fz R), with Tb from the actuator's torque map at
/// the measured current and dw/dt from a filtered derivative.
#[derive(Debug, Clone, Default)]
pub struct FrictionObserver {
    omega_f: Option<f64>,
    omega_dot_f: f64,
    /// The last estimate, filtered with [`MU_TAU_S`].
    pub mu: f64,
    /// The last observation before the estimate's filter.
    pub observed: f64,
    /// The brake torque and the slip through the same two first-order
    /// filters as the wheel acceleration (see [`Self::matched_slip`]).
    lagged: [Lag2; 3],
    /// The friction of the torque balance with every term equally delayed.
    pub matched_mu: f64,
    /// [`Self::matched_mu`] with the brake torque also delayed as the
    /// wheel-speed reading is (see [`Self::with_tone_wheel`]): the friction
    /// of the slope's pairs.
    pub slope_mu: f64,
    /// Pitch of the wheel's tone wheel, rad (0: no such delay).
    pitch_rad: f64,
    /// The brake torque of the last [`TORQUE_HISTORY`] steps, the newest at
    /// `head` (`None` before the first).
    torque_hist: Option<[f64; TORQUE_HISTORY]>,
    head: usize,
}

/// Steps of brake torque kept for the delay of the wheel-speed reading:
/// 16 ms at 1 kHz, the edge period of a 48-tooth wheel at 8 rad/s (2 m/s,
/// where ABS ends).
pub const TORQUE_HISTORY: usize = 16;

/// Two cascaded first-order filters of time constant [`OBSERVER_TAU_S`]:
/// the delay the wheel acceleration has (filtered speed, then filtered
/// derivative).
#[derive(Debug, Clone, Copy, Default)]
struct Lag2 {
    x: Option<[f64; 2]>,
}

impl Lag2 {
    fn step(&mut self, u: f64, k: f64) -> f64 {
        let [a, b] = self.x.get_or_insert([u, u]);
        *a += k * (u - *a);
        *b += k * (*a - *b);
        *b
    }
}

/// Filter time constant of the observer's wheel speed and its derivative.
const OBSERVER_TAU_S: f64 = 0.008;
/// Time constant of a rising friction estimate: slower than the slip loop,
/// so that alpha adapts to the surface instead of joining the fast dynamics.
pub const MU_TAU_S: f64 = 0.1;
/// Time constant of a falling friction estimate: a drop in friction (a wet
/// patch) is believed quickly, a rise slowly ("fast release, slow apply").
pub const MU_TAU_FALL_S: f64 = 0.025;

impl FrictionObserver {
    /// An observer for a wheel whose speed is read from a tone wheel of
    /// `teeth` teeth by period measurement (0: a speed without that delay).
    /// Such a reading is the mean speed over the last edge interval, which
    /// ended anywhere in the last one: on average one edge period,
    /// pitch / omega, old, where the current's reading is of this tick. The
    /// slope pairs the brake torque of that moment with it ([`Self::slope_mu`]).
    pub fn with_tone_wheel(teeth: f64) -> Self {
        let pitch_rad = if teeth > 0.0 { std::f64::consts::TAU / teeth } else { 0.0 };
        Self { pitch_rad, ..Self::default() }
    }

    /// The time between two edges of the wheel's tone wheel at
    /// `omega_radps`, s (0 without a tone wheel).
    pub fn edge_interval_s(&self, omega_radps: f64) -> f64 {
        self.pitch_rad / omega_radps.abs().max(1e-3)
    }

    /// `torque_nm` of this step, as old as the wheel-speed reading of
    /// `omega_radps` is (linear between the steps of the history).
    fn speed_matched_torque(&mut self, torque_nm: f64, omega_radps: f64, dt_s: f64) -> f64 {
        let last = (TORQUE_HISTORY - 1) as f64;
        let steps = (self.edge_interval_s(omega_radps) / dt_s.max(1e-6)).clamp(0.0, last);
        let hist = self.torque_hist.get_or_insert([torque_nm; TORQUE_HISTORY]);
        self.head = (self.head + 1) % TORQUE_HISTORY;
        hist[self.head] = torque_nm;
        let back = steps.floor() as usize;
        let at = |n: usize| hist[(self.head + TORQUE_HISTORY - n.min(TORQUE_HISTORY - 1)) % TORQUE_HISTORY];
        at(back) + (steps - back as f64) * (at(back + 1) - at(back))
    }

    /// `slip` through the same delay as [`Self::matched_mu`]'s terms: pairs
    /// of (matched slip, matched friction) have no lag between them, so a
    /// slope fitted through them is not bent by the slip loop's motion.
    pub fn matched_slip(&mut self, slip: f64, dt_s: f64) -> f64 {
        let k = dt_s / (OBSERVER_TAU_S + dt_s);
        self.lagged[1].step(slip, k)
    }

    /// Filtered wheel angular acceleration.
    pub fn omega_dot_radps2(&self) -> f64 {
        self.omega_dot_f
    }

    /// One step; returns the friction estimate. With [`Track::Hold`] the
    /// wheel speed is still filtered but the estimate is kept (a wheel
    /// released for a speed probe says nothing about the road).
    #[allow(clippy::too_many_arguments)] // one scalar per term of the torque balance
    pub fn step(
        &mut self,
        omega_radps: f64,
        brake_torque_nm: f64,
        inertia_kgm2: f64,
        normal_load_n: f64,
        radius_m: f64,
        track: Track,
        dt_s: f64,
    ) -> f64 {
        let k = dt_s / (OBSERVER_TAU_S + dt_s);
        let prev = self.omega_f.unwrap_or(omega_radps);
        let now = prev + k * (omega_radps - prev);
        self.omega_f = Some(now);
        let raw_dot = (now - prev) / dt_s;
        self.omega_dot_f += k * (raw_dot - self.omega_dot_f);
        let load_arm = normal_load_n.max(1.0) * radius_m;
        let tb_lagged = self.lagged[0].step(brake_torque_nm, k);
        self.matched_mu = ((tb_lagged + inertia_kgm2 * self.omega_dot_f) / load_arm).clamp(0.0, 2.0);
        let tb_speed = self.speed_matched_torque(brake_torque_nm, omega_radps, dt_s);
        let tb_slope = self.lagged[2].step(tb_speed, k);
        self.slope_mu = ((tb_slope + inertia_kgm2 * self.omega_dot_f) / load_arm).clamp(0.0, 2.0);
        if track == Track::Hold {
            return self.mu;
        }
        let mu = (brake_torque_nm + inertia_kgm2 * self.omega_dot_f) / (normal_load_n.max(1.0) * radius_m);
        let mu = mu.clamp(0.0, 2.0);
        self.observed = mu;
        if track == Track::Release && self.matched_mu < self.mu {
            // The matched observation, not `mu`: that one pairs the present
            // brake torque with a wheel acceleration 16 ms old, and while
            // the coil current falls it reads the friction near zero.
            self.mu = self.matched_mu;
            return self.mu;
        }
        if track == Track::Apply && self.matched_mu > self.mu + APPLY_RISE {
            // The matched observation, for the reason of the release
            // track: the raw one pairs the present torque with an older
            // wheel acceleration, and a wheel spinning up reads high.
            self.mu = self.matched_mu;
            return self.mu;
        }
        let tau = if mu < self.mu || matches!(track, Track::Fast | Track::Apply) { MU_TAU_FALL_S } else { MU_TAU_S };
        self.mu += dt_s / (tau + dt_s) * (mu - self.mu);
        self.mu
    }
}

/// The local slope dmu/dslip of a wheel's friction curve, by least squares
/// over the last [`SLOPE_TAU_S`] of (slip, observed friction) pairs with
/// exponential forgetting. A wheel with a positive slope is stable (braking
/// harder gives more force); at or past the peak the slope is zero or
/// negative and more brake only spins the wheel down.
#[derive(Debug, Clone, Default)]
pub struct SlopeEstimator {
    mean_slip: f64,
    mean_mu: f64,
    var_slip: f64,
    cov: f64,
    started: bool,
}

/// Memory of the slope estimate.
pub const SLOPE_TAU_S: f64 = 0.03;
/// Slip variance below which the slope is unknown (not enough excitation:
/// the slip has hardly moved over the window).
const SLOPE_MIN_VAR: f64 = 1e-5;

impl SlopeEstimator {
    /// Adds one (slip, observed friction) pair.
    pub fn update(&mut self, slip: f64, mu: f64, dt_s: f64) {
        if !self.started {
            (self.mean_slip, self.mean_mu, self.started) = (slip, mu, true);
            return;
        }
        let k = dt_s / (SLOPE_TAU_S + dt_s);
        let (ds, dm) = (slip - self.mean_slip, mu - self.mean_mu);
        self.mean_slip += k * ds;
        self.mean_mu += k * dm;
        self.var_slip = (1.0 - k) * (self.var_slip + k * ds * ds);
        self.cov = (1.0 - k) * (self.cov + k * ds * dm);
    }

    /// dmu/dslip, or `None` while the slip has not moved enough to tell.
    pub fn slope(&self) -> Option<f64> {
        (self.var_slip > SLOPE_MIN_VAR).then(|| self.cov / self.var_slip)
    }

    /// Forgets everything (brakes released).
    pub fn reset(&mut self) {
        *self = Self::default();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn piecewise_friction_saturates_at_the_threshold() {
        assert_eq!(piecewise_mu(2.5, 0.1, 0.2), 0.25);
        assert_eq!(piecewise_mu(2.5, 0.6, 0.2), 0.5);
        assert_eq!(piecewise_mu(2.5, -0.1, 0.2), 0.0);
    }

    #[test]
    fn the_slopes_torque_is_as_old_as_a_tone_wheel_speed_reading() {
        // 48 teeth at 45 rad/s: an edge every 2.909 ms, the reading that
        // old on average. A torque ramp of 1 N m per step comes out 2.909
        // steps behind; at 4 rad/s the delay is capped at the history.
        let mut o = FrictionObserver::with_tone_wheel(48.0);
        let mut out = 0.0;
        for k in 0..40 {
            out = o.speed_matched_torque(f64::from(k), 45.0, 1e-3);
        }
        assert!((39.0 - out - std::f64::consts::TAU / 48.0 / 45.0 / 1e-3).abs() < 1e-9, "{out}");
        for k in 40..80 {
            out = o.speed_matched_torque(f64::from(k), 4.0, 1e-3);
        }
        assert!((79.0 - out - (TORQUE_HISTORY - 1) as f64).abs() < 1e-9, "{out}");
        // No tone wheel: no delay.
        let mut o = FrictionObserver::with_tone_wheel(0.0);
        for k in 0..5 {
            out = o.speed_matched_torque(f64::from(k), 45.0, 1e-3);
        }
        assert_eq!(out, 4.0);
    }

    #[test]
    fn observer_recovers_friction_from_torque_balance() {
        let mut o = FrictionObserver::default();
        // Wheel decelerating at 10 rad/s^2 with 1000 Nm brake torque.
        let (inertia, fz, r) = (2.8, 7000.0, 0.385);
        let mut w = 60.0;
        for _ in 0..200 {
            w -= 10.0 * 1e-3;
            o.step(w, 1000.0, inertia, fz, r, Track::Slow, 1e-3);
        }
        for _ in 0..1000 {
            w -= 10.0 * 1e-3;
            o.step(w, 1000.0, inertia, fz, r, Track::Slow, 1e-3);
        }
        let expect = (1000.0 - inertia * 10.0) / (fz * r);
        assert!((o.mu - expect).abs() < 1e-3, "{} vs {expect}", o.mu);
    }

    #[test]
    fn a_wheel_running_into_lock_believes_a_drop_at_once() {
        // 1500 N m on a tire that now carries 0.05 x 4800 N: the wheel
        // decelerates at about 560 rad/s^2. After 15 ms the slow track still
        // remembers most of the old friction; the release track has the
        // torque balance's (delay-matched) reading.
        let (inertia, fz, r) = (2.5, 4800.0, 0.385);
        let run = |track| {
            let mut o = FrictionObserver::default();
            let mut w = 25.0;
            for _ in 0..300 {
                w -= 10.0 * 1e-3;
                o.step(w, 0.85 * fz * r, inertia, fz, r, Track::Fast, 1e-3);
            }
            let before = o.mu;
            for _ in 0..15 {
                w -= (1500.0 - 0.05 * fz * r) / inertia * 1e-3;
                o.step(w, 1500.0, inertia, fz, r, track, 1e-3);
            }
            (before, o.mu, o.matched_mu)
        };
        let (before, slow, _) = run(Track::Slow);
        let (_, release, matched) = run(Track::Release);
        assert!(before > 0.8, "{before}");
        assert!(slow > 0.6, "the slow track lags: {slow}");
        assert_eq!(release, matched);
        assert!(release < slow - 0.2, "{release} vs {slow}");
    }

    #[test]
    fn a_wheel_far_below_its_target_believes_a_large_rise_at_once() {
        // Braked at 200 N m on ice, then the tire carries 0.8 of the load:
        // the wheel spins up. The apply track takes the delay-matched
        // friction once it is 0.2 above the estimate; the fast one lags.
        let (inertia, fz, r) = (2.8, 7000.0, 0.385);
        let run = |track| {
            let mut o = FrictionObserver::default();
            let mut w = 30.0;
            for _ in 0..300 {
                w -= (200.0 - 0.05 * fz * r) / inertia * 1e-3;
                o.step(w, 200.0, inertia, fz, r, Track::Fast, 1e-3);
            }
            for _ in 0..20 {
                w += (0.8 * fz * r - 200.0) / inertia * 1e-3;
                o.step(w, 200.0, inertia, fz, r, track, 1e-3);
            }
            (o.mu, o.matched_mu)
        };
        let (fast, _) = run(Track::Fast);
        let (apply, matched) = run(Track::Apply);
        assert!(matched - apply <= APPLY_RISE, "{apply} vs {matched}");
        assert!(apply > fast + 0.1, "{apply} vs {fast}");
        // A small difference is left to the filter.
        let mut o = FrictionObserver::default();
        for k in 0..300 {
            o.step(30.0 - f64::from(k) * 0.01, 500.0, inertia, fz, r, Track::Apply, 1e-3);
        }
        assert!((o.mu - o.matched_mu).abs() < APPLY_RISE);
    }

    #[test]
    fn slope_is_positive_on_the_rising_flank_and_negative_past_the_peak() {
        let tire = crate::plant::tire::surface("wet-jennite").unwrap().tire;
        let slope_over = |from: f64, to: f64| {
            let mut e = SlopeEstimator::default();
            for k in 0..=60 {
                let s = from + (to - from) * f64::from(k) / 60.0;
                e.update(s, tire.mu(s), 1e-3);
            }
            e.slope().unwrap()
        };
        assert!(slope_over(0.02, 0.12) > 1.0, "rising flank");
        assert!(slope_over(0.25, 0.45) < 0.0, "past the peak at 0.2");
        // A slip that does not move says nothing.
        let mut e = SlopeEstimator::default();
        for _ in 0..100 {
            e.update(0.1, 0.4, 1e-3);
        }
        assert_eq!(e.slope(), None);
    }
}
