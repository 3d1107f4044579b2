//! Per-sample stream metadata carried in the Zenoh attachment, so the payload stays exactly the ROS 2
//! message: rmw_zenoh's attachment ([`crate::ros2::attachment`]), whatever the session's key format, so a
//! ROS 2 subscriber reads our sequence numbers and we count a ROS 2 publisher's gaps.

use crate::ros2::attachment::{Attachment, ATTACHMENT_LEN, GID_LEN};
use crate::time::Time;

pub const META_LEN: usize = ATTACHMENT_LEN;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StreamMeta {
    /// Per-publisher counter starting at 0; gaps mean lost samples.
    pub seq: u64,
    /// Identifies the publisher (its GID: in ROS 2 mode the hash of its graph token, else random), so several
    /// publishers on one key are counted apart.
    pub source: [u8; GID_LEN],
    /// When the publisher sent it, on its clock.
    pub sent: Time,
}

impl StreamMeta {
    pub fn to_bytes(&self) -> [u8; META_LEN] {
        Attachment {
            sequence_number: self.seq as i64,
            source_timestamp: self.sent.as_nanos(),
            source_gid: self.source,
        }
        .to_bytes()
    }

    /// `None` for anything that is not exactly rmw_zenoh's layout, or a negative sequence number.
    pub fn from_bytes(bytes: &[u8]) -> Option<Self> {
        let a = Attachment::from_bytes(bytes)?;
        Some(Self {
            seq: u64::try_from(a.sequence_number).ok()?,
            source: a.source_gid,
            sent: Time::from_nanos(a.source_timestamp),
        })
    }
}

/// A publisher id that differs between publishers and processes (std's per-process random hasher keys plus a
/// counter); identity only, nothing depends on its value.
pub fn new_source_id() -> [u8; GID_LEN] {
    use std::hash::{BuildHasher, Hasher};
    use std::sync::atomic::{AtomicU64, Ordering};
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let mut id = [0u8; GID_LEN];
    for half in id.chunks_mut(8) {
        let mut h = std::collections::hash_map::RandomState::new().build_hasher();
        h.write_u32(std::process::id());
        h.write_u64(COUNTER.fetch_add(1, Ordering::Relaxed));
        half.copy_from_slice(&h.finish().to_le_bytes());
    }
    id
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_rejects_other_lengths() {
        let m = StreamMeta {
            seq: 42,
            source: [7; GID_LEN],
            sent: Time::from_nanos(-5),
        };
        assert_eq!(StreamMeta::from_bytes(&m.to_bytes()), Some(m));
        assert_eq!(StreamMeta::from_bytes(&[0u8; 24]), None);
        assert_eq!(StreamMeta::from_bytes(&[0u8; META_LEN + 1]), None);
    }

    #[test]
    fn source_ids_differ() {
        assert_ne!(new_source_id(), new_source_id());
    }
}
