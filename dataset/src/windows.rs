//! Training windows (docs/spec/policy.md section 6.4, Diffusion Policy's `SequenceSampler`): a window of `horizon`
//! consecutive frames, of which the first `n_obs` observations are used, with `n_obs - 1` frames of padding
//! before an episode and `n_action - 1` after it; padding repeats the first or last frame.

/// The window shape.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WindowSpec {
    pub horizon: usize,
    pub n_obs: usize,
    pub n_action: usize,
}

impl Default for WindowSpec {
    /// The paper's: horizon 16, 2 observations, 8 actions executed.
    fn default() -> Self {
        Self {
            horizon: 16,
            n_obs: 2,
            n_action: 8,
        }
    }
}

impl WindowSpec {
    /// First frame (possibly negative: padding) of every window of an episode of `len` frames.
    pub fn starts(&self, len: usize) -> std::ops::RangeInclusive<i64> {
        let pad_before = self.n_obs as i64 - 1;
        let pad_after = self.n_action as i64 - 1;
        let last = len as i64 - self.horizon as i64 + pad_after;
        // An empty range when the episode is too short, as in Diffusion Policy.
        -pad_before..=last
    }

    /// The frame indices of the window starting at `start`, clamped into the episode.
    pub fn frames(&self, start: i64, len: usize) -> Vec<usize> {
        (0..self.horizon as i64)
            .map(|k| (start + k).clamp(0, len as i64 - 1) as usize)
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn windows_pad_at_both_ends_like_the_sequence_sampler() {
        let spec = WindowSpec::default();
        let starts = spec.starts(20);
        assert_eq!((*starts.start(), *starts.end()), (-1, 11));
        // 20 - 16 + 1 + 1 + 7 windows.
        assert_eq!(starts.clone().count(), 13);
        let first = spec.frames(-1, 20);
        assert_eq!(&first[..3], &[0, 0, 1]);
        let last = spec.frames(11, 20);
        assert_eq!(&last[13..], &[19, 19, 19]);
        assert_eq!(last[8], 19);
    }

    #[test]
    fn episodes_too_short_for_a_window_give_none_as_in_diffusion_policy() {
        let spec = WindowSpec::default();
        // The shortest episode with a window: horizon - (n_action - 1) - (n_obs - 1) = 8 frames.
        assert_eq!(spec.starts(7).count(), 0);
        assert_eq!(spec.starts(8).count(), 1);
        assert!(spec.frames(-1, 8).iter().all(|&f| f < 8));
    }
}
