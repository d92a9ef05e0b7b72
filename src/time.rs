//! The one time base of the bench: a [`Tick`] is the index of a control
//! period and the period's length. Nodes, traces and message cycles all read
//! time from it, so a 300 Hz loop's 3.33 ms tick is 3.33 ms everywhere and
//! never a rounded number of milliseconds.

use std::time::Duration;

/// The control period of the bench: 1 kHz, the DBC cycle time of the
/// control frames.
pub const PERIOD_1KHZ: Duration = Duration::from_millis(1);

/// One control period: its index since the node started, and its length.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Tick {
    /// Periods since the start (0 is the first).
    pub index: u64,
    /// Length of one period.
    pub period: Duration,
}

impl Tick {
    /// Tick `index` of a loop with period `period`.
    pub const fn new(index: u64, period: Duration) -> Self {
        Self { index, period }
    }

    /// Tick `index` at 1 kHz.
    pub const fn at_1khz(index: u64) -> Self {
        Self::new(index, PERIOD_1KHZ)
    }

    /// The period of a loop at `rate_hz` (at least 1 Hz), to the nanosecond.
    pub fn period_of_rate(rate_hz: u32) -> Duration {
        Duration::from_nanos(1_000_000_000 / u64::from(rate_hz.max(1)))
    }

    /// Start of this tick since the start of the loop.
    pub fn time(&self) -> Duration {
        Duration::from_nanos(self.period_ns().saturating_mul(self.index))
    }

    fn period_ns(&self) -> u64 {
        u64::try_from(self.period.as_nanos()).unwrap_or(u64::MAX)
    }

    /// Length of the period in seconds, for integration.
    pub fn dt_s(&self) -> f64 {
        self.period.as_secs_f64()
    }

    /// Whether a message of cycle time `cycle` is due in this tick: a
    /// multiple of the cycle falls within the tick, `[time, time + period)`
    /// (so the first tick is always due, and with a cycle no longer than the
    /// period, every tick is).
    pub fn is_due(&self, cycle: Duration) -> bool {
        self.came_due_since(self.index, cycle)
    }

    /// Whether a message of cycle time `cycle` came due in ticks `first`
    /// to this one (both included): a multiple of the cycle falls within
    /// `[time of first, time + period)`. What a node that skipped ticks
    /// (a stall of its thread) still owes the bus; [`Tick::is_due`] is the
    /// case of `first` this tick.
    pub fn came_due_since(&self, first: u64, cycle: Duration) -> bool {
        let p = self.period_ns();
        let c = u64::try_from(cycle.as_nanos()).unwrap_or(u64::MAX);
        if c <= p {
            return true;
        }
        let from = p.saturating_mul(first.min(self.index));
        from.div_ceil(c).saturating_mul(c) < p.saturating_mul(self.index).saturating_add(p)
    }

    /// Time from `earlier` (a tick time) to this tick, zero if it is later.
    pub fn since(&self, earlier: Duration) -> Duration {
        self.time().saturating_sub(earlier)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_ten_ms_message_is_due_every_tenth_tick_at_1khz() {
        let due: Vec<u64> = (0..35).filter(|k| Tick::at_1khz(*k).is_due(Duration::from_millis(10))).collect();
        assert_eq!(due, vec![0, 10, 20, 30]);
        assert!((0..5).all(|k| Tick::at_1khz(k).is_due(Duration::from_millis(1))));
    }

    #[test]
    fn a_ten_ms_message_whose_tick_was_skipped_is_due_at_the_next_tick_run() {
        let ten = Duration::from_millis(10);
        // Ticks 19 and 20 skipped: 21 owes the frame of 20.
        assert!(Tick::at_1khz(21).came_due_since(19, ten));
        assert!(!Tick::at_1khz(21).came_due_since(21, ten));
        assert!(!Tick::at_1khz(19).came_due_since(11, ten));
        // With no tick skipped it is is_due.
        for k in 0..35 {
            let t = Tick::at_1khz(k);
            assert_eq!(t.came_due_since(k, ten), t.is_due(ten), "tick {k}");
        }
    }

    #[test]
    fn a_300_hz_tick_is_not_rounded_to_whole_milliseconds() {
        let p = Tick::period_of_rate(300);
        assert_eq!(p, Duration::from_nanos(3_333_333));
        let t = Tick::new(300, p);
        assert_eq!(t.time(), Duration::from_nanos(999_999_900));
        // 10 ms falls in every third tick (the tick of 9.9999990 ms holds it).
        let due: Vec<u64> = (0..10).filter(|k| Tick::new(*k, p).is_due(Duration::from_millis(10))).collect();
        assert_eq!(due, vec![0, 3, 6, 9]);
        assert!((t.dt_s() - 1.0 / 300.0).abs() < 1e-9);
    }
}
