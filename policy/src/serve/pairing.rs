//! Which camera images make one observation frame. Real cameras run on their own crystals: their images
//! never share a stamp, and at a camera rate above the policy's a frame must not come from every image
//! either, or the `n_obs_steps` history would span less time than the policy was trained on. So:
//! - the images of one frame lie within `tolerance_s` of each other (half a policy period by default), and
//!   the frame is stamped with the newest of them;
//! - frames follow the policy's period: the next is due a period after the last was due, and the first
//!   combination no more than a quarter period before that is taken, so 30 Hz cameras give 10 Hz frames
//!   whatever their phases (a frame more than a period late starts the grid again from itself);
//! - while the images are further apart than the tolerance, the late camera's next image is waited for, up to
//!   `max_wait_s` after the newest; then the combination is refused once (`camera_skew`), not on every poll.

use std::time::Duration;

use bus::time::Time;

/// What the newest images of every camera amount to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Pairing {
    /// A new frame, stamped with its newest image.
    Frame(Time),
    /// Nothing new yet, or the late camera's image is still coming.
    Waiting,
    /// The images stayed further apart than the tolerance: `spread_s` between the oldest and the newest.
    Skewed { spread_s: f64 },
}

#[derive(Debug, Clone)]
pub struct FramePairing {
    tolerance_s: f64,
    period: Duration,
    /// How early a frame may be for its due time (s).
    slack_s: f64,
    max_wait_s: f64,
    /// When the next frame is due.
    next_due: Option<Time>,
    /// Newest stamp of the last combination refused, so it is refused once.
    last_refused: Option<Time>,
}

/// How early a frame may be for its due time, in policy periods: enough for a camera's jitter and for
/// the phase of a 30 Hz camera against the policy's grid, little enough that frames stay a period apart on
/// average.
const SLACK_PERIODS: f64 = 0.25;

impl FramePairing {
    /// Pairing for a policy period of `dt`, images of one frame within `tolerance_s`, waiting at most
    /// `max_wait_s` for a late camera.
    pub fn new(dt: f64, tolerance_s: f64, max_wait_s: f64) -> Self {
        Self {
            tolerance_s,
            period: Duration::from_secs_f64(dt),
            slack_s: SLACK_PERIODS * dt,
            max_wait_s,
            next_due: None,
            last_refused: None,
        }
    }

    /// Judges the cameras' newest stamps at `now`; a `Frame` is taken as made (the next must be later).
    pub fn pair(&mut self, stamps: &[Time], now: Time) -> Pairing {
        let (Some(&newest), Some(&oldest)) = (stamps.iter().max(), stamps.iter().min()) else {
            return Pairing::Waiting;
        };
        if self
            .next_due
            .is_some_and(|due| newest.seconds_since(due) < -self.slack_s)
        {
            return Pairing::Waiting;
        }
        let spread_s = newest.seconds_since(oldest);
        if spread_s <= self.tolerance_s {
            self.next_due = Some(match self.next_due {
                Some(due) if newest.seconds_since(due + self.period) < -self.slack_s => {
                    due + self.period
                }
                _ => newest + self.period,
            });
            return Pairing::Frame(newest);
        }
        if now.seconds_since(newest) < self.max_wait_s || self.last_refused == Some(newest) {
            return Pairing::Waiting;
        }
        self.last_refused = Some(newest);
        Pairing::Skewed { spread_s }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 0.1;

    fn at(seconds: f64) -> Time {
        Time::from_nanos((seconds * 1e9).round() as i64)
    }

    fn pairing() -> FramePairing {
        FramePairing::new(DT, 0.5 * DT, DT)
    }

    #[test]
    fn images_of_independent_cameras_make_one_frame_stamped_with_the_newest() {
        let mut p = pairing();
        assert_eq!(
            p.pair(&[at(1.0), at(1.04)], at(1.05)),
            Pairing::Frame(at(1.04))
        );
    }

    #[test]
    fn a_camera_one_period_behind_is_waited_for_then_paired() {
        // The simulator publishes its two cameras one after the other, at one stamp.
        let mut p = pairing();
        assert_eq!(
            p.pair(&[at(1.0), at(1.0)], at(1.0)),
            Pairing::Frame(at(1.0))
        );
        assert_eq!(p.pair(&[at(1.1), at(1.0)], at(1.1)), Pairing::Waiting);
        assert_eq!(
            p.pair(&[at(1.1), at(1.1)], at(1.1)),
            Pairing::Frame(at(1.1))
        );
    }

    #[test]
    fn thirty_hertz_cameras_give_frames_a_policy_period_apart() {
        let mut p = pairing();
        let mut frames = Vec::new();
        for i in 0..31 {
            let a = 1.0 + i as f64 / 30.0;
            let b = a + 0.013;
            for (stamps, now) in [([at(a), at(b - 1.0 / 30.0)], a), ([at(a), at(b)], b)] {
                if let Pairing::Frame(t) = p.pair(&stamps, at(now)) {
                    frames.push(t);
                }
            }
        }
        let gaps: Vec<f64> = frames
            .windows(2)
            .map(|w| w[1].seconds_since(w[0]))
            .collect();
        assert_eq!(frames.len(), 11, "{frames:?}");
        assert!(
            gaps.iter().all(|g| (g - DT).abs() <= SLACK_PERIODS * DT),
            "{gaps:?}"
        );
    }

    #[test]
    fn a_late_frame_starts_the_grid_again() {
        let mut p = pairing();
        assert_eq!(p.pair(&[at(1.0)], at(1.0)), Pairing::Frame(at(1.0)));
        // A camera that stalled for half a second.
        assert_eq!(p.pair(&[at(1.5)], at(1.5)), Pairing::Frame(at(1.5)));
        assert_eq!(p.pair(&[at(1.55)], at(1.55)), Pairing::Waiting);
        assert_eq!(p.pair(&[at(1.6)], at(1.6)), Pairing::Frame(at(1.6)));
    }

    #[test]
    fn images_that_stay_apart_are_refused_once_after_the_wait() {
        let mut p = pairing();
        let stamps = [at(1.0), at(1.3)];
        assert_eq!(p.pair(&stamps, at(1.35)), Pairing::Waiting);
        let refused = p.pair(&stamps, at(1.41));
        assert!(
            matches!(refused, Pairing::Skewed { spread_s } if (spread_s - 0.3).abs() < 1e-9),
            "{refused:?}"
        );
        assert_eq!(p.pair(&stamps, at(1.5)), Pairing::Waiting);
        // The late camera catches up: a frame.
        assert_eq!(
            p.pair(&[at(1.31), at(1.3)], at(1.5)),
            Pairing::Frame(at(1.31))
        );
    }

    #[test]
    fn no_camera_means_no_frame() {
        assert_eq!(pairing().pair(&[], at(1.0)), Pairing::Waiting);
    }
}
