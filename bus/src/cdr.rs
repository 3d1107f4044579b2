//! CDR encoding as ROS 2 puts it on the wire: a 4-byte encapsulation header (XCDR1, plain CDR), then the body,
//! whose alignment counts from the first byte after the header. We write little endian; we read either.

use byteorder::{BigEndian, LittleEndian};
use serde::Serialize;

use crate::msg::Message;

/// Encapsulation identifier of plain CDR, little endian (`CDR_LE`), with zero options.
pub const CDR_LE_HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];
const CDR_BE_ID: [u8; 2] = [0x00, 0x00];
const CDR_LE_ID: [u8; 2] = [0x00, 0x01];

/// Trailing bytes a writer may add to round the payload up to 4 bytes (Fast DDS does).
const MAX_PADDING: usize = 3;

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    #[error("payload of {0} bytes is shorter than the 4-byte CDR encapsulation header")]
    TooShort(usize),
    #[error("encapsulation {0:02x?} is not plain CDR (expected 00 01 little endian or 00 00 big endian)")]
    UnsupportedEncapsulation([u8; 2]),
    #[error("malformed {type_name}: {reason}")]
    Malformed {
        type_name: &'static str,
        reason: String,
    },
    #[error("{type_name}: {extra} bytes left over after the message")]
    TrailingBytes {
        type_name: &'static str,
        extra: usize,
    },
    #[error("expected {expected}, the sample says {got}")]
    WrongType { expected: &'static str, got: String },
    #[error("invalid {type_name}: {reason}")]
    Invalid {
        type_name: &'static str,
        reason: String,
    },
}

#[derive(Debug, thiserror::Error)]
#[error("cannot encode {type_name}: {reason}")]
pub struct EncodeError {
    pub type_name: &'static str,
    pub reason: String,
}

/// Serialises `msg` as CDR little endian with the encapsulation header.
pub fn encode<M: Message>(msg: &M) -> Result<Vec<u8>, EncodeError> {
    encode_value(msg, M::TYPE_NAME)
}

/// [`encode`] for a value that is not a top-level message (a nested type, in tests and tools).
pub fn encode_value<T: Serialize>(
    value: &T,
    type_name: &'static str,
) -> Result<Vec<u8>, EncodeError> {
    let mut out = Vec::with_capacity(64);
    out.extend_from_slice(&CDR_LE_HEADER);
    cdr_encoding::to_writer::<T, LittleEndian, _>(&mut out, value).map_err(|e| EncodeError {
        type_name,
        reason: e.to_string(),
    })?;
    Ok(out)
}

/// Decodes a CDR payload into `M` and checks the message's own invariants. Any input gives a value or an error,
/// never a panic.
pub fn decode<M: Message>(payload: &[u8]) -> Result<M, DecodeError> {
    if payload.len() < 4 {
        return Err(DecodeError::TooShort(payload.len()));
    }
    let id = [payload[0], payload[1]];
    let body = &payload[4..];
    let decoded = match id {
        CDR_LE_ID => cdr_encoding::from_bytes::<M, LittleEndian>(body),
        CDR_BE_ID => cdr_encoding::from_bytes::<M, BigEndian>(body),
        other => return Err(DecodeError::UnsupportedEncapsulation(other)),
    };
    let (msg, used) = decoded.map_err(|e| DecodeError::Malformed {
        type_name: M::TYPE_NAME,
        reason: e.to_string(),
    })?;
    let extra = body.len() - used;
    if extra > MAX_PADDING || body[used..].iter().any(|&b| b != 0) {
        return Err(DecodeError::TrailingBytes {
            type_name: M::TYPE_NAME,
            extra,
        });
    }
    msg.validate().map_err(|reason| DecodeError::Invalid {
        type_name: M::TYPE_NAME,
        reason,
    })?;
    Ok(msg)
}
