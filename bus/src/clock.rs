//! Clocks that stamp messages. Every stamp on the bus is on the robot's clock: the wall clock on hardware, a
//! simulated clock when the simulator runs faster than real time.

use std::sync::atomic::{AtomicI64, Ordering};
use std::sync::Arc;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use crate::time::Time;

pub trait Clock: Send + Sync + 'static {
    fn now(&self) -> Time;
}

/// The system's real-time clock (UNIX epoch).
#[derive(Debug, Clone, Copy, Default)]
pub struct WallClock;

impl Clock for WallClock {
    fn now(&self) -> Time {
        let since_epoch = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .unwrap_or(Duration::ZERO);
        Time::from_nanos(since_epoch.as_nanos() as i64)
    }
}

/// A clock that moves only when told to: the time source of a lock-stepped simulation, and of tests.
#[derive(Debug, Clone, Default)]
pub struct ManualClock {
    nanos: Arc<AtomicI64>,
}

impl ManualClock {
    pub fn starting_at(t: Time) -> Self {
        let clock = Self::default();
        clock.set(t);
        clock
    }

    pub fn set(&self, t: Time) {
        self.nanos.store(t.as_nanos(), Ordering::Release);
    }

    pub fn advance(&self, d: Duration) {
        self.nanos.fetch_add(d.as_nanos() as i64, Ordering::AcqRel);
    }
}

impl Clock for ManualClock {
    fn now(&self) -> Time {
        Time::from_nanos(self.nanos.load(Ordering::Acquire))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wall_clock_is_after_2026_and_monotone_enough() {
        let a = WallClock.now();
        let b = WallClock.now();
        assert!(a.sec > 1_767_000_000 - 400 * 86_400);
        assert!(b >= a);
    }

    #[test]
    fn manual_clock_moves_only_when_told() {
        let c = ManualClock::starting_at(Time::from_secs_f64(5.0));
        assert_eq!(c.now(), Time::from_secs_f64(5.0));
        let shared = c.clone();
        shared.advance(Duration::from_millis(100));
        assert_eq!(c.now(), Time::from_secs_f64(5.1));
    }
}
