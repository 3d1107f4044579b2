//! Whether a camera is delivering: frames counted, gaps longer than a few periods counted as drops, and a
//! source that gives nothing for `stall_after` reported as stalled (and restarted), then as recovered when
//! frames come again.

use std::time::{Duration, Instant};

/// What changed with one observation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Change {
    None,
    Stalled,
    Recovered,
}

#[derive(Debug)]
pub struct Watch {
    period: Duration,
    stall_after: Duration,
    last_frame: Option<Instant>,
    started: Instant,
    stalled: bool,
    pub frames: u64,
    /// Frames missing between two that came (a gap of more than 1.5 periods counts its missing periods).
    pub dropped: u64,
    pub stalls: u64,
}

impl Watch {
    pub fn new(fps: u32, stall_after: Duration, now: Instant) -> Self {
        Self {
            period: Duration::from_secs_f64(1.0 / fps.max(1) as f64),
            stall_after,
            last_frame: None,
            started: now,
            stalled: false,
            frames: 0,
            dropped: 0,
            stalls: 0,
        }
    }

    /// A frame came at `now`.
    pub fn frame(&mut self, now: Instant) -> Change {
        if let Some(last) = self.last_frame {
            let gap = now.saturating_duration_since(last).as_secs_f64() / self.period.as_secs_f64();
            if gap > 1.5 && !self.stalled {
                self.dropped += gap.round() as u64 - 1;
            }
        }
        self.frames += 1;
        self.last_frame = Some(now);
        if std::mem::take(&mut self.stalled) {
            Change::Recovered
        } else {
            Change::None
        }
    }

    /// No frame came up to `now` (or the source failed): stalled once nothing came for `stall_after`.
    pub fn quiet(&mut self, now: Instant) -> Change {
        let since = self.last_frame.unwrap_or(self.started);
        if !self.stalled && now.saturating_duration_since(since) >= self.stall_after {
            self.stalled = true;
            self.stalls += 1;
            return Change::Stalled;
        }
        Change::None
    }

    pub fn stalled(&self) -> bool {
        self.stalled
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaps_are_drops_silence_is_a_stall_and_frames_end_it() {
        let t0 = Instant::now();
        let ms = |n| t0 + Duration::from_millis(n);
        let mut w = Watch::new(10, Duration::from_millis(500), t0);
        assert_eq!(w.frame(ms(0)), Change::None);
        assert_eq!(w.frame(ms(100)), Change::None);
        assert_eq!(w.frame(ms(400)), Change::None, "two frames missing");
        assert_eq!(w.dropped, 2);
        assert_eq!(w.quiet(ms(800)), Change::None);
        assert_eq!(w.quiet(ms(900)), Change::Stalled);
        assert_eq!(w.quiet(ms(1500)), Change::None, "reported once");
        assert_eq!(w.frame(ms(2000)), Change::Recovered);
        assert_eq!(w.dropped, 2, "a stall is not counted as drops");
        assert_eq!((w.frames, w.stalls), (4, 1));
    }

    #[test]
    fn a_source_that_never_starts_is_stalled_too() {
        let t0 = Instant::now();
        let mut w = Watch::new(10, Duration::from_millis(500), t0);
        assert_eq!(w.quiet(t0 + Duration::from_millis(600)), Change::Stalled);
    }
}
