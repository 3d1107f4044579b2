use std::time::Instant;

use bus::Time;

/// Where the watchdog reads the time.
#[derive(Debug, Clone, Copy)]
enum WatchClock {
    /// This process's own monotonic clock: no stamp of another machine's, stepped back or stamped in the
    /// future, can turn the watchdog off (the default on the wall clock).
    Local(Instant),
    /// The driver's report stamps, never allowed to go back (lock-stepped on simulated time, where the
    /// period is simulated and a loaded machine must not fire it).
    Stamps { newest: Time },
}

/// Time since the last accepted command. Once it fires, a single late command does not move the robot
/// again: motion resumes on a fresh stream (two accepted commands within one period) or a new episode.
#[derive(Debug, Clone)]
pub struct Watchdog {
    timeout_s: f64,
    clock: WatchClock,
    last: Option<f64>,
    fired: bool,
    /// After firing: when the first command of a new stream came.
    rearming: Option<f64>,
}

impl Watchdog {
    /// On this process's monotonic clock.
    pub fn new(timeout_s: f64) -> Self {
        Self::on(timeout_s, WatchClock::Local(Instant::now()))
    }

    /// On the driver's stamps (lock-stepped runs), never going back.
    pub fn on_stamps(timeout_s: f64) -> Self {
        Self::on(timeout_s, WatchClock::Stamps { newest: Time::ZERO })
    }

    fn on(timeout_s: f64, clock: WatchClock) -> Self {
        Self {
            timeout_s,
            clock,
            last: None,
            fired: false,
            rearming: None,
        }
    }

    /// Seconds on the watchdog's clock; `stamp` is the driver's time of this control step.
    fn now_s(&mut self, stamp: Time) -> f64 {
        match &mut self.clock {
            WatchClock::Local(origin) => origin.elapsed().as_secs_f64(),
            WatchClock::Stamps { newest } => {
                *newest = (*newest).max(stamp);
                newest.as_secs_f64()
            }
        }
    }

    pub fn feed(&mut self, stamp: Time) {
        let now = self.now_s(stamp);
        if self.fired {
            match self.rearming {
                Some(first) if now - first <= self.timeout_s => {
                    self.fired = false;
                    self.rearming = None;
                }
                _ => self.rearming = Some(now),
            }
        }
        self.last = Some(now);
    }

    /// Forgets the last command and a firing (a new episode: a new command is needed to move again).
    pub fn clear(&mut self) {
        self.last = None;
        self.fired = false;
        self.rearming = None;
    }

    /// Seconds since the last accepted command (infinite before the first).
    pub fn age_s(&mut self, stamp: Time) -> f64 {
        let now = self.now_s(stamp);
        self.last.map_or(f64::INFINITY, |t| now - t)
    }

    /// Whether the robot must stop for want of commands: the period passed without one, or it did and no
    /// fresh stream has come since.
    pub fn expired(&mut self, stamp: Time) -> bool {
        if self.age_s(stamp) > self.timeout_s {
            self.fired = true;
            self.rearming = None;
        }
        self.fired
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(s: f64) -> Time {
        Time::from_secs_f64(s)
    }

    #[test]
    fn expires_after_the_timeout_and_not_before() {
        let mut w = Watchdog::on_stamps(0.25);
        assert!(w.expired(Time::ZERO));
        w.clear();
        w.feed(at(1.0));
        assert!(!w.expired(at(1.2)));
        assert!(w.expired(at(1.3)));
        w.clear();
        assert!(w.age_s(at(1.0)).is_infinite());
    }

    #[test]
    fn a_clock_stepped_back_cannot_turn_it_off() {
        let mut w = Watchdog::on_stamps(0.25);
        w.feed(at(3600.0));
        // The driver's clock steps back an hour: the watchdog's time stands still rather than going back,
        // and goes on once the stamps pass it again.
        assert!(!w.expired(at(0.0)));
        assert!(w.expired(at(3600.3)));
        // On the local clock the stamps do not matter at all.
        let mut local = Watchdog::new(0.05);
        local.feed(at(3600.0));
        std::thread::sleep(std::time::Duration::from_millis(80));
        assert!(
            local.expired(at(0.0)),
            "a backward stamp kept the local watchdog alive"
        );
    }

    #[test]
    fn after_firing_one_late_command_does_not_resume_but_a_fresh_stream_does() {
        let mut w = Watchdog::on_stamps(0.25);
        w.feed(at(0.0));
        assert!(w.expired(at(0.5)));
        w.feed(at(1.0));
        assert!(w.expired(at(1.05)), "one command re-armed it");
        w.feed(at(1.1));
        assert!(!w.expired(at(1.15)), "a fresh stream did not re-arm it");
        // Two commands a period apart are no stream.
        assert!(w.expired(at(2.0)));
        w.feed(at(2.1));
        w.feed(at(2.5));
        assert!(w.expired(at(2.55)));
        // A new episode clears it.
        w.clear();
        w.feed(at(3.0));
        assert!(!w.expired(at(3.05)));
    }
}
