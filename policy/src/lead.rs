//! How early the next chunk must be asked for on the wall clock (asynchronous inference): the robot plays
//! the current chunk while the next is computed, so the next observation is taken `lead` periods before the
//! current chunk's executed rows run out, `lead` covering the measured observation-to-robot latency.
//!
//! The server sees two parts of that latency on its own clock: the frame's trip in (camera stamp -> the
//! frame complete here) and its own work (-> chunk published). The chunk's trip out to the robot is taken
//! to equal the trip in (a symmetric link). The estimate is the largest of the recent chunks, so one
//! quick chunk does not shorten the lead that a slow one needed.

use std::collections::VecDeque;

/// Chunks the estimate looks back over.
const RECENT: usize = 8;

/// A frame's trip in longer than this says its stamps are not on this machine's clock (a replayed or
/// simulated stream, an unsynchronised robot): nothing to learn a latency from.
const IMPLAUSIBLE_TRIP_S: f64 = 5.0;

#[derive(Debug, Default, Clone)]
pub struct ChunkLead {
    recent_s: VecDeque<f64>,
}

impl ChunkLead {
    /// Notes one chunk: `inbound_s` from the camera stamp to the frame being complete here, `work_s` from
    /// there to the chunk's publication.
    pub fn note(&mut self, inbound_s: f64, work_s: f64) {
        if !(inbound_s.is_finite() && work_s.is_finite()) || inbound_s > IMPLAUSIBLE_TRIP_S {
            return;
        }
        if self.recent_s.len() == RECENT {
            self.recent_s.pop_front();
        }
        self.recent_s
            .push_back(2.0 * inbound_s.max(0.0) + work_s.max(0.0));
    }

    /// The estimated observation-to-robot latency (s); 0 before any chunk.
    pub fn latency_s(&self) -> f64 {
        self.recent_s.iter().copied().fold(0.0, f64::max)
    }

    /// Periods of `dt` the next observation is taken before the executed rows run out: the latency rounded
    /// up, at least one once anything was measured (a chunk never arrives in zero time).
    pub fn periods(&self, dt: f64) -> usize {
        let latency = self.latency_s();
        if self.recent_s.is_empty() {
            return 0;
        }
        ((latency / dt).ceil() as usize).max(1)
    }

    /// Observation periods between two chunks for `n_action_steps` executed rows: the rows minus the lead,
    /// at least one.
    pub fn periods_between_chunks(&self, n_action_steps: usize, dt: f64) -> usize {
        n_action_steps.saturating_sub(self.periods(dt)).max(1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_lead_covers_the_slowest_recent_chunk_and_keeps_one_row() {
        let mut lead = ChunkLead::default();
        assert_eq!(lead.periods_between_chunks(14, 0.1), 14);
        lead.note(0.004, 0.010);
        assert_eq!(lead.periods(0.1), 1);
        assert_eq!(lead.periods_between_chunks(14, 0.1), 13);
        // A chunk that took three periods (a slowed server, a long link): four periods of lead.
        lead.note(0.005, 0.300);
        assert_eq!(lead.periods(0.1), 4);
        assert_eq!(lead.periods_between_chunks(14, 0.1), 10);
        // More lead than rows: a chunk every period.
        lead.note(0.5, 1.0);
        assert_eq!(lead.periods_between_chunks(14, 0.1), 1);
        // Forgotten after RECENT quicker chunks.
        for _ in 0..RECENT {
            lead.note(0.004, 0.010);
        }
        assert_eq!(lead.periods(0.1), 1);
    }

    #[test]
    fn non_finite_and_implausible_measurements_are_ignored() {
        let mut lead = ChunkLead::default();
        lead.note(f64::NAN, 0.01);
        lead.note(0.01, f64::INFINITY);
        // Stamps from another clock: a trip in of years.
        lead.note(1.8e9, 0.01);
        assert_eq!(lead.periods(0.1), 0);
    }
}
