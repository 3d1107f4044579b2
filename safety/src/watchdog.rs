use bus::Time;

/// Time since the last accepted command, on the node's clock.
#[derive(Debug, Clone)]
pub struct Watchdog {
    timeout_s: f64,
    last: Option<Time>,
}

impl Watchdog {
    pub fn new(timeout_s: f64) -> Self {
        Self {
            timeout_s,
            last: None,
        }
    }

    pub fn feed(&mut self, now: Time) {
        self.last = Some(now);
    }

    /// Forgets the last command (after a hold, a new command is needed to move again).
    pub fn clear(&mut self) {
        self.last = None;
    }

    /// Seconds since the last accepted command (infinite before the first).
    pub fn age_s(&self, now: Time) -> f64 {
        self.last.map_or(f64::INFINITY, |t| now.seconds_since(t))
    }

    pub fn expired(&self, now: Time) -> bool {
        self.age_s(now) > self.timeout_s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn expires_after_the_timeout_and_not_before() {
        let mut w = Watchdog::new(0.25);
        assert!(w.expired(Time::ZERO));
        w.feed(Time::from_secs_f64(1.0));
        assert!(!w.expired(Time::from_secs_f64(1.2)));
        assert!(w.expired(Time::from_secs_f64(1.3)));
        w.clear();
        assert!(w.age_s(Time::from_secs_f64(1.0)).is_infinite());
    }
}
