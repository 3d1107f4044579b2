//! The attachment rmw_zenoh puts on every sample (`AttachmentData::serialize_to_zbytes` in
//! `attachment_helpers.cpp`): zenoh-ext's serialisation of `int64 sequence_number`, `int64
//! source_timestamp` and `std::array<uint8_t, 16> source_gid`. zenoh-ext writes integers little endian and
//! an array as a sequence, its length first as a LEB128 varint (one byte, 16), so 33 bytes in all.

/// `RMW_GID_STORAGE_SIZE`.
pub const GID_LEN: usize = 16;
/// 8 + 8 + 1 + 16.
pub const ATTACHMENT_LEN: usize = 8 + 8 + 1 + GID_LEN;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Attachment {
    /// Per publisher, counting up; gaps are lost samples.
    pub sequence_number: i64,
    /// When it was sent, in nanoseconds on the publisher's clock (rmw_zenoh: the system clock).
    pub source_timestamp: i64,
    /// The publisher's GID (rmw_zenoh: the hash of its liveliness token, [`crate::ros2::graph::gid_of`]).
    pub source_gid: [u8; GID_LEN],
}

impl Attachment {
    pub fn to_bytes(&self) -> [u8; ATTACHMENT_LEN] {
        let mut out = [0u8; ATTACHMENT_LEN];
        out[0..8].copy_from_slice(&self.sequence_number.to_le_bytes());
        out[8..16].copy_from_slice(&self.source_timestamp.to_le_bytes());
        out[16] = GID_LEN as u8;
        out[17..].copy_from_slice(&self.source_gid);
        out
    }

    /// `None` for anything but exactly this layout (a foreign or malformed attachment).
    pub fn from_bytes(bytes: &[u8]) -> Option<Self> {
        let bytes: &[u8; ATTACHMENT_LEN] = bytes.try_into().ok()?;
        if bytes[16] as usize != GID_LEN {
            return None;
        }
        let word = |i: usize| {
            let mut w = [0u8; 8];
            w.copy_from_slice(&bytes[i..i + 8]);
            i64::from_le_bytes(w)
        };
        let mut source_gid = [0u8; GID_LEN];
        source_gid.copy_from_slice(&bytes[17..]);
        Some(Self {
            sequence_number: word(0),
            source_timestamp: word(8),
            source_gid,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_layout_is_zenoh_ext_s() {
        let a = Attachment {
            sequence_number: 1,
            source_timestamp: 0x0102_0304_0506_0708,
            source_gid: std::array::from_fn(|i| i as u8 + 0xa0),
        };
        let bytes = a.to_bytes();
        let mut expected = vec![1, 0, 0, 0, 0, 0, 0, 0, 8, 7, 6, 5, 4, 3, 2, 1, 16];
        expected.extend(0xa0..0xb0u8);
        assert_eq!(bytes.to_vec(), expected);
        assert_eq!(Attachment::from_bytes(&bytes), Some(a));
    }

    #[test]
    fn other_layouts_are_refused() {
        let bytes = Attachment {
            sequence_number: 3,
            source_timestamp: 4,
            source_gid: [9; GID_LEN],
        }
        .to_bytes();
        assert_eq!(Attachment::from_bytes(&bytes[..32]), None);
        let mut longer = bytes.to_vec();
        longer.push(0);
        assert_eq!(Attachment::from_bytes(&longer), None);
        let mut wrong_length = bytes;
        wrong_length[16] = 15;
        assert_eq!(Attachment::from_bytes(&wrong_length), None);
    }
}
