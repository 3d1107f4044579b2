//! `builtin_interfaces/Time`: a stamp on the robot's clock.

use serde::{Deserialize, Serialize};

/// Seconds and nanoseconds since the clock's epoch (UNIX epoch for the wall clock, 0 for a simulated clock).
/// Mirrors `builtin_interfaces/msg/Time`: `int32 sec`, `uint32 nanosec` (always < 1e9).
#[derive(
    Debug, Clone, Copy, Default, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize,
)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

const NANOS_PER_SEC: i64 = 1_000_000_000;

/// How far ahead of a receiver's clock an input may be stamped (s) and still be taken: one policy period
/// covers clock rounding between synchronised hosts. Every input is computed from or commanded at a moment
/// already past, so anything later is a fault (a host's clock stepped, a spoofed stamp) and is refused: taken
/// in, it would make every real input after it look old or out of order. Daemons, executor and policy server
/// all judge by it.
pub const MAX_AHEAD_S: f64 = 0.1;

impl Time {
    pub const ZERO: Time = Time { sec: 0, nanosec: 0 };

    /// From nanoseconds since the epoch. Values outside the i32 seconds range saturate (year 2038 is the
    /// format's limit, as in ROS 2).
    pub fn from_nanos(nanos: i64) -> Self {
        let sec = nanos.div_euclid(NANOS_PER_SEC);
        let nanosec = nanos.rem_euclid(NANOS_PER_SEC) as u32;
        match i32::try_from(sec) {
            Ok(sec) => Time { sec, nanosec },
            Err(_) if sec < 0 => Time {
                sec: i32::MIN,
                nanosec: 0,
            },
            Err(_) => Time {
                sec: i32::MAX,
                nanosec: 999_999_999,
            },
        }
    }

    pub fn as_nanos(&self) -> i64 {
        self.sec as i64 * NANOS_PER_SEC + self.nanosec as i64
    }

    pub fn from_secs_f64(secs: f64) -> Self {
        Self::from_nanos((secs * 1e9).round() as i64)
    }

    pub fn as_secs_f64(&self) -> f64 {
        self.sec as f64 + self.nanosec as f64 * 1e-9
    }

    /// `self - earlier` in seconds (negative when `earlier` is later).
    pub fn seconds_since(&self, earlier: Time) -> f64 {
        (self.as_nanos() - earlier.as_nanos()) as f64 * 1e-9
    }

    /// A stamp is valid when its nanoseconds are below one second (what ROS 2 requires).
    pub fn is_valid(&self) -> bool {
        self.nanosec < NANOS_PER_SEC as u32
    }
}

impl std::ops::Add<std::time::Duration> for Time {
    type Output = Time;
    fn add(self, d: std::time::Duration) -> Time {
        Time::from_nanos(self.as_nanos().saturating_add(d.as_nanos() as i64))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nanos_round_trip_including_negative_times() {
        for n in [
            0,
            1,
            999_999_999,
            1_000_000_000,
            -1,
            -1_500_000_000,
            1_765_000_000_123_456_789,
        ] {
            let t = Time::from_nanos(n);
            assert!(t.is_valid());
            assert_eq!(t.as_nanos(), n);
        }
        assert_eq!(
            Time::from_nanos(-1),
            Time {
                sec: -1,
                nanosec: 999_999_999
            }
        );
    }

    #[test]
    fn out_of_range_saturates() {
        assert_eq!(Time::from_nanos(i64::MAX).sec, i32::MAX);
        assert_eq!(Time::from_nanos(i64::MIN).sec, i32::MIN);
    }

    #[test]
    fn seconds_arithmetic() {
        let a = Time::from_secs_f64(10.25);
        let b = a + std::time::Duration::from_millis(100);
        assert!((b.seconds_since(a) - 0.1).abs() < 1e-12);
        assert!((a.as_secs_f64() - 10.25).abs() < 1e-12);
    }
}
