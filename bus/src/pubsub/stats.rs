//! What a subscriber counts: received samples, decode failures, sequence gaps, local drops.

use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

/// A point-in-time copy of a subscriber's counters.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct StatsSnapshot {
    /// Samples decoded and queued.
    pub received: u64,
    /// Payloads that failed to decode (or had the wrong type); dropped.
    pub decode_errors: u64,
    /// Samples missing from a publisher's sequence.
    pub lost: u64,
    /// Samples that arrived with a sequence number at or below one already seen (duplicates, reordering).
    pub reordered: u64,
    /// Samples without our stream metadata (foreign publishers), which cannot be gap-checked.
    pub unsequenced: u64,
    /// Decoded samples dropped because the reader fell behind (see [`crate::Delivery`]).
    pub dropped: u64,
    /// Samples whose attachment is not rmw_zenoh's layout (a foreign or broken publisher): decoded and
    /// counted, not gap-checked.
    #[serde(default)]
    pub bad_attachments: u64,
}

#[derive(Default)]
pub(crate) struct StreamStats {
    received: AtomicU64,
    decode_errors: AtomicU64,
    lost: AtomicU64,
    reordered: AtomicU64,
    unsequenced: AtomicU64,
    dropped: AtomicU64,
    bad_attachments: AtomicU64,
    last_seq: Mutex<Sequences>,
}

/// How many publishers' sequences a subscriber follows at once. The publisher id is whatever a sample's
/// attachment says, so a peer allowed to publish on the key could otherwise grow the table without end by
/// sending each sample under a new id; past this many, the publisher heard from longest ago is forgotten
/// (its next sample starts a new baseline).
pub(crate) const MAX_PUBLISHERS: usize = 256;

/// Per publisher id: the last sequence number and when (in samples received) it was last heard from.
#[derive(Default)]
struct Sequences {
    last: HashMap<[u8; 16], (u64, u64)>,
    heard: u64,
}

fn bump(counter: &AtomicU64, n: u64) {
    counter.fetch_add(n, Ordering::Relaxed);
}

impl StreamStats {
    pub fn received(&self) {
        bump(&self.received, 1)
    }
    pub fn decode_error(&self) {
        bump(&self.decode_errors, 1)
    }
    pub fn dropped(&self) {
        bump(&self.dropped, 1)
    }
    pub fn unsequenced(&self) {
        bump(&self.unsequenced, 1)
    }
    pub fn bad_attachment(&self) {
        bump(&self.bad_attachments, 1)
    }

    /// Records sequence number `seq` from publisher `source`. The first sample seen from a publisher sets its
    /// baseline (a late joiner has lost nothing).
    pub fn sequence(&self, source: [u8; 16], seq: u64) {
        let mut sequences = self.last_seq.lock().unwrap_or_else(|p| p.into_inner());
        sequences.heard += 1;
        let heard = sequences.heard;
        match sequences.last.get(&source).copied() {
            None => {
                if sequences.last.len() >= MAX_PUBLISHERS {
                    // A linear scan, only when a new id arrives at a full table: bounded work per sample.
                    let oldest = sequences
                        .last
                        .iter()
                        .min_by_key(|(_, (_, at))| *at)
                        .map(|(id, _)| *id);
                    if let Some(oldest) = oldest {
                        sequences.last.remove(&oldest);
                    }
                }
                sequences.last.insert(source, (seq, heard));
            }
            Some((prev, _)) if seq > prev => {
                bump(&self.lost, seq - prev - 1);
                sequences.last.insert(source, (seq, heard));
            }
            Some((prev, _)) => {
                bump(&self.reordered, 1);
                sequences.last.insert(source, (prev, heard));
            }
        }
    }

    #[cfg(test)]
    fn publishers_followed(&self) -> usize {
        self.last_seq.lock().unwrap().last.len()
    }

    pub fn snapshot(&self) -> StatsSnapshot {
        let get = |c: &AtomicU64| c.load(Ordering::Relaxed);
        StatsSnapshot {
            received: get(&self.received),
            decode_errors: get(&self.decode_errors),
            lost: get(&self.lost),
            reordered: get(&self.reordered),
            unsequenced: get(&self.unsequenced),
            dropped: get(&self.dropped),
            bad_attachments: get(&self.bad_attachments),
        }
    }
}

/// Logs the first failure of a burst and then at most once per interval, with the number suppressed in
/// between, so a flood of bad payloads cannot flood the log.
pub(crate) struct BurstLog {
    interval: Duration,
    state: Mutex<(Option<Instant>, u64)>,
}

impl BurstLog {
    pub fn new(interval: Duration) -> Self {
        Self {
            interval,
            state: Mutex::new((None, 0)),
        }
    }

    /// Returns `Some(suppressed)` when this failure should be logged.
    pub fn should_log(&self) -> Option<u64> {
        let mut state = self.state.lock().unwrap_or_else(|p| p.into_inner());
        let (last, suppressed) = &mut *state;
        let now = Instant::now();
        match last {
            Some(t) if now.duration_since(*t) < self.interval => {
                *suppressed += 1;
                None
            }
            _ => {
                *last = Some(now);
                Some(std::mem::take(suppressed))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaps_and_reorders_are_counted_per_source() {
        let s = StreamStats::default();
        for seq in [5, 6, 9, 8, 10] {
            s.sequence([1; 16], seq);
        }
        s.sequence([2; 16], 100);
        s.sequence([2; 16], 101);
        let snap = s.snapshot();
        assert_eq!(snap.lost, 2, "7 and 8 were missing when 9 arrived");
        assert_eq!(snap.reordered, 1, "8 came after 9");
    }

    #[test]
    fn a_stream_of_new_publisher_ids_cannot_grow_the_table_or_lose_a_steady_publisher() {
        let s = StreamStats::default();
        let steady = [0xaa; 16];
        for i in 0..10_000u64 {
            let mut forged = [0u8; 16];
            forged[..8].copy_from_slice(&i.to_le_bytes());
            s.sequence(forged, 1);
            // The steady publisher skips one number in a thousand: those gaps must still be counted.
            s.sequence(steady, i + i / 1000);
        }
        assert_eq!(s.publishers_followed(), MAX_PUBLISHERS);
        assert_eq!(
            s.snapshot().lost,
            9,
            "the steady publisher's gaps, nobody else's"
        );
    }

    #[test]
    fn burst_log_suppresses_within_the_interval() {
        let log = BurstLog::new(Duration::from_secs(3600));
        assert_eq!(log.should_log(), Some(0));
        assert_eq!(log.should_log(), None);
        assert_eq!(log.should_log(), None);
        let quick = BurstLog::new(Duration::ZERO);
        assert_eq!(quick.should_log(), Some(0));
        assert_eq!(quick.should_log(), Some(0));
    }
}
