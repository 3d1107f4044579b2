//! Per-sample stream metadata carried in the Zenoh attachment, so the payload stays exactly the ROS 2
//! message (rmw_zenoh carries its sequence number and source the same way).
//!
//! Layout, 24 bytes little endian: `u64 seq`, `u64 source_id`, `i64 sent_ns` (the publisher's clock).

use crate::time::Time;

pub const META_LEN: usize = 24;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StreamMeta {
    /// Per-publisher counter starting at 0; gaps mean lost samples.
    pub seq: u64,
    /// Identifies the publisher (random per publisher), so several publishers on one key are counted apart.
    pub source_id: u64,
    /// When the publisher sent it, on its clock.
    pub sent: Time,
}

impl StreamMeta {
    pub fn to_bytes(&self) -> [u8; META_LEN] {
        let mut out = [0u8; META_LEN];
        out[0..8].copy_from_slice(&self.seq.to_le_bytes());
        out[8..16].copy_from_slice(&self.source_id.to_le_bytes());
        out[16..24].copy_from_slice(&self.sent.as_nanos().to_le_bytes());
        out
    }

    /// `None` for anything that is not exactly our layout (e.g. a sample from a foreign publisher).
    pub fn from_bytes(bytes: &[u8]) -> Option<Self> {
        let bytes: &[u8; META_LEN] = bytes.try_into().ok()?;
        let word = |i: usize| {
            let mut w = [0u8; 8];
            w.copy_from_slice(&bytes[i..i + 8]);
            w
        };
        Some(Self {
            seq: u64::from_le_bytes(word(0)),
            source_id: u64::from_le_bytes(word(8)),
            sent: Time::from_nanos(i64::from_le_bytes(word(16))),
        })
    }
}

/// A publisher id that differs between publishers and processes (std's per-process random hasher keys plus a
/// counter); identity only, nothing depends on its value.
pub fn new_source_id() -> u64 {
    use std::hash::{BuildHasher, Hasher};
    use std::sync::atomic::{AtomicU64, Ordering};
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let mut h = std::collections::hash_map::RandomState::new().build_hasher();
    h.write_u32(std::process::id());
    h.write_u64(COUNTER.fetch_add(1, Ordering::Relaxed));
    h.finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_rejects_other_lengths() {
        let m = StreamMeta {
            seq: 42,
            source_id: 0xdead_beef,
            sent: Time::from_nanos(-5),
        };
        assert_eq!(StreamMeta::from_bytes(&m.to_bytes()), Some(m));
        assert_eq!(StreamMeta::from_bytes(&[0u8; 23]), None);
        assert_eq!(StreamMeta::from_bytes(&[0u8; 25]), None);
    }

    #[test]
    fn source_ids_differ() {
        assert_ne!(new_source_id(), new_source_id());
    }
}
