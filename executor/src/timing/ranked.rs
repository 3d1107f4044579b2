//! Exact nearest-rank percentiles over a sliding window, at a cost that does not grow with the window.
//!
//! The executor reports its timing every period. Sorting the whole window for it (100 000 rows after a few
//! hours) made each period cost more as the window filled: in a soak the executor's CPU per episode rose from
//! 138 to 361 ms in 18 minutes, and, lock-stepped, the whole stack slowed with it. Here samples are quantised
//! to a fixed unit (as fine as the status prints them) and counted per value in order, so adding or
//! forgetting one is O(log distinct values) and the percentiles are one walk over the distinct values (a
//! handful when lock-stepped, where times are whole ticks).

use std::collections::{BTreeMap, VecDeque};

use bus::percentiles::Percentiles;

use super::preallocated;

/// `value` in whole `unit`s (rounded; what no clock gives, NaN or beyond i64, saturates).
pub fn quantize(value: f64, unit: f64) -> i64 {
    (value / unit).round() as i64
}

/// A multiset of quantised samples: counts per value, in order.
#[derive(Debug, Clone, Default)]
pub struct Tally {
    counts: BTreeMap<i64, u32>,
    len: usize,
}

impl Tally {
    pub fn insert(&mut self, value: i64) {
        *self.counts.entry(value).or_default() += 1;
        self.len += 1;
    }

    /// Forgets one sample of `value`; one that is not there changes nothing.
    pub fn remove(&mut self, value: i64) {
        let Some(count) = self.counts.get_mut(&value) else {
            debug_assert!(false, "{value} removed but never inserted");
            return;
        };
        *count -= 1;
        if *count == 0 {
            self.counts.remove(&value);
        }
        self.len -= 1;
    }

    #[cfg(test)]
    pub fn len(&self) -> usize {
        self.len
    }

    #[cfg(test)]
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    pub fn max(&self) -> Option<i64> {
        self.counts.last_key_value().map(|(v, _)| *v)
    }

    /// Nearest-rank percentiles (as `Percentiles::of` ranks them), scaled by `unit`.
    pub fn percentiles(&self, unit: f64) -> Option<Percentiles> {
        let n = self.len;
        let max = self.max()?;
        // The 1-based ranks of p50, p90 and p99, in increasing order.
        let ranks = [50.0, 90.0, 99.0].map(|p| Percentiles::nearest_rank(p, n));
        let mut found = [max; 3];
        let mut next = 0;
        let mut below = 0usize;
        for (&value, &count) in &self.counts {
            below += count as usize;
            while next < ranks.len() && ranks[next] <= below {
                found[next] = value;
                next += 1;
            }
            if next == ranks.len() {
                break;
            }
        }
        let scaled = |v: i64| v as f64 * unit;
        Some(Percentiles {
            n,
            p50: scaled(found[0]),
            p90: scaled(found[1]),
            p99: scaled(found[2]),
            max: scaled(max),
        })
    }
}

/// The last `capacity` samples of a series, quantised, in arrival order and tallied.
#[derive(Debug, Clone)]
pub struct RankedWindow {
    order: VecDeque<i64>,
    capacity: usize,
    tally: Tally,
}

impl RankedWindow {
    /// The arrival order gets its whole capacity now: a full window holds no more memory for it than an
    /// empty one.
    pub fn new(capacity: usize) -> Self {
        assert!(capacity > 0, "a window holds at least one sample");
        Self {
            order: preallocated(capacity),
            capacity,
            tally: Tally::default(),
        }
    }

    pub fn push(&mut self, value: i64) {
        if self.order.len() == self.capacity {
            if let Some(oldest) = self.order.pop_front() {
                self.tally.remove(oldest);
            }
        }
        self.order.push_back(value);
        self.tally.insert(value);
    }

    pub fn tally(&self) -> &Tally {
        &self.tally
    }

    #[cfg(test)]
    pub fn capacity(&self) -> usize {
        self.order.capacity()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// The window's percentiles are those of sorting its last `capacity` samples.
        #[test]
        fn percentiles_are_those_of_sorting_the_window(
            samples in proptest::collection::vec(-50i64..50, 1..300),
            capacity in 1usize..64,
        ) {
            let mut window = RankedWindow::new(capacity);
            for (k, &s) in samples.iter().enumerate() {
                window.push(s);
                let from = (k + 1).saturating_sub(capacity);
                let kept: Vec<f64> = samples[from..=k].iter().map(|&v| v as f64 * 0.5).collect();
                prop_assert_eq!(window.tally().percentiles(0.5), Percentiles::of(&kept));
            }
        }
    }

    #[test]
    fn removing_the_last_of_a_value_forgets_it() {
        let mut tally = Tally::default();
        for v in [3, 7, 7] {
            tally.insert(v);
        }
        tally.remove(7);
        assert_eq!(tally.max(), Some(7));
        tally.remove(7);
        assert_eq!((tally.max(), tally.len()), (Some(3), 1));
        tally.remove(3);
        assert!(tally.is_empty() && tally.percentiles(1.0).is_none());
        assert_eq!(quantize(0.029_999_9, 1e-6), 30_000);
        assert_eq!(quantize(f64::NAN, 1e-6), 0);
    }
}
