//! The commanded tool path's jerk over a sliding window of rows: the mean at chunk switches, the mean
//! within chunks and the peak at switches, each kept up to date as rows come and go, so that a status
//! (every period) reads them at once and the memory is the window's from the start. A row is at a switch
//! when a chunk's first row is within `SWITCH_ROWS` of it; a switch that comes later can still move the
//! last `SWITCH_ROWS` rows to "at a switch", so those are settled only once newer rows pass them.

use std::collections::VecDeque;

use super::preallocated;

/// A row this close (rows) to a chunk's first row is at a switch.
pub const SWITCH_ROWS: usize = 2;

/// A sum and a count of quantised samples: exact, however long it runs.
#[derive(Debug, Clone, Copy, Default)]
struct Sum {
    total: i128,
    n: usize,
}

impl Sum {
    fn add(&mut self, v: i64) {
        self.total += i128::from(v);
        self.n += 1;
    }

    fn remove(&mut self, v: i64) {
        self.total -= i128::from(v);
        self.n -= 1;
    }

    fn mean(&self) -> Option<f64> {
        (self.n > 0).then(|| self.total as f64 / self.n as f64)
    }
}

#[derive(Debug, Clone)]
pub struct JerkWindow {
    /// Per row, oldest first: its jerk (quantised) and its distance (rows) to the nearest switch so far.
    rows: VecDeque<(i64, usize)>,
    capacity: usize,
    /// The sequence number of `rows`' front (rows ever pushed before it).
    front_seq: u64,
    at_switches: Sum,
    within_chunks: Sum,
    /// The settled rows at switches that may still be the peak: (sequence number, jerk), jerks
    /// decreasing from the front (a row followed by a larger one can no longer be the window's peak).
    peaks: VecDeque<(u64, i64)>,
}

fn at_switch(rows_from_switch: usize) -> bool {
    rows_from_switch <= SWITCH_ROWS
}

impl JerkWindow {
    /// `rows` and `peaks` get their whole capacity now: a full window holds no more memory than an empty one.
    pub fn new(capacity: usize) -> Self {
        assert!(
            capacity > SWITCH_ROWS,
            "the window holds more than the unsettled rows"
        );
        Self {
            rows: preallocated(capacity),
            capacity,
            front_seq: 0,
            at_switches: Sum::default(),
            within_chunks: Sum::default(),
            peaks: preallocated(capacity),
        }
    }

    fn sum_of(&mut self, rows_from_switch: usize) -> &mut Sum {
        match at_switch(rows_from_switch) {
            true => &mut self.at_switches,
            false => &mut self.within_chunks,
        }
    }

    /// A chunk's first row is about to be played: the rows just before it are at its switch.
    pub fn switch(&mut self) {
        for (back, entry) in self.rows.iter_mut().rev().take(SWITCH_ROWS).enumerate() {
            let rows_from_switch = entry.1.min(back + 1);
            if !at_switch(entry.1) && at_switch(rows_from_switch) {
                self.within_chunks.remove(entry.0);
                self.at_switches.add(entry.0);
            }
            entry.1 = rows_from_switch;
        }
    }

    /// One more row: its jerk and its distance to the last switch.
    pub fn push(&mut self, jerk: i64, rows_from_switch: usize) {
        if self.rows.len() == self.capacity {
            if let Some((oldest, rows)) = self.rows.pop_front() {
                self.sum_of(rows).remove(oldest);
                if self.peaks.front().is_some_and(|p| p.0 == self.front_seq) {
                    self.peaks.pop_front();
                }
                self.front_seq += 1;
            }
        }
        self.rows.push_back((jerk, rows_from_switch));
        self.sum_of(rows_from_switch).add(jerk);
        // The row SWITCH_ROWS behind the newest is settled now.
        if let Some(k) = self.rows.len().checked_sub(SWITCH_ROWS + 1) {
            let (settled, rows) = self.rows[k];
            if at_switch(rows) {
                while self.peaks.back().is_some_and(|p| p.1 <= settled) {
                    self.peaks.pop_back();
                }
                self.peaks.push_back((self.front_seq + k as u64, settled));
            }
        }
    }

    /// (mean at switches, mean within chunks, peak at switches), in the jerks' unit; None until there are
    /// rows of both kinds.
    pub fn summary(&self) -> Option<(f64, f64, i64)> {
        let unsettled = self.rows.iter().rev().take(SWITCH_ROWS);
        let peak = unsettled
            .filter(|r| at_switch(r.1))
            .map(|r| r.0)
            .chain(self.peaks.front().map(|p| p.1))
            .max()?;
        Some((self.at_switches.mean()?, self.within_chunks.mean()?, peak))
    }

    pub fn len(&self) -> usize {
        self.rows.len()
    }

    #[cfg(test)]
    pub fn capacity(&self) -> (usize, usize) {
        (self.rows.capacity(), self.peaks.capacity())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// The summary from a pass over the last `capacity` rows, classified as they were played.
    fn by_a_pass(rows: &[(i64, usize)]) -> Option<(f64, f64, i64)> {
        let at: Vec<i64> = rows
            .iter()
            .filter(|r| at_switch(r.1))
            .map(|r| r.0)
            .collect();
        let within: Vec<i64> = rows
            .iter()
            .filter(|r| !at_switch(r.1))
            .map(|r| r.0)
            .collect();
        let mean = |v: &[i64]| v.iter().sum::<i64>() as f64 / v.len() as f64;
        (!at.is_empty() && !within.is_empty())
            .then(|| (mean(&at), mean(&within), *at.iter().max().unwrap()))
    }

    proptest! {
        /// Played rows with switches anywhere: the kept summary is always that of a pass over the window.
        #[test]
        fn the_summary_is_that_of_a_pass_over_the_window(
            played in proptest::collection::vec((0i64..1000, proptest::bool::weighted(0.3)), 1..400),
            capacity in 3usize..40,
        ) {
            let mut window = JerkWindow::new(capacity);
            let allocated = window.capacity();
            let mut all: Vec<(i64, usize)> = Vec::new();
            let mut since_switch = usize::MAX;
            for &(jerk, switch) in &played {
                if switch {
                    window.switch();
                    for (back, row) in all.iter_mut().rev().take(SWITCH_ROWS).enumerate() {
                        row.1 = row.1.min(back + 1);
                    }
                    since_switch = 0;
                }
                window.push(jerk, since_switch);
                all.push((jerk, since_switch));
                since_switch = since_switch.saturating_add(1);
                let from = all.len().saturating_sub(capacity);
                prop_assert_eq!(window.summary(), by_a_pass(&all[from..]));
                prop_assert_eq!(window.len(), all.len() - from);
            }
            prop_assert_eq!(window.capacity(), allocated);
        }
    }

    #[test]
    fn a_full_window_allocates_nothing_more() {
        let mut window = JerkWindow::new(16);
        let before = window.capacity();
        for k in 0..1000 {
            if k % 5 == 0 {
                window.switch();
            }
            // Rising jerks keep every settled row at a switch a candidate peak until it leaves.
            window.push(k, (k % 5) as usize);
        }
        assert_eq!(window.capacity(), before);
        assert_eq!(window.len(), 16);
    }
}
