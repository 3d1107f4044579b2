//! Errors of bus operations.

use crate::cdr::EncodeError;
use crate::keys::KeyError;
use crate::session::SessionError;

#[derive(Debug, thiserror::Error)]
pub enum BusError {
    #[error(transparent)]
    Session(#[from] SessionError),
    #[error(transparent)]
    Key(#[from] KeyError),
    #[error(transparent)]
    Encode(#[from] EncodeError),
    #[error("zenoh {operation} on `{key}`: {reason}")]
    Zenoh {
        operation: &'static str,
        key: String,
        reason: String,
    },
    #[error("no reply from `{key}` within {timeout_ms} ms")]
    NoReply { key: String, timeout_ms: u128 },
    #[error("`{key}` refused the request: {reason}")]
    Refused { key: String, reason: String },
    #[error("the reply from `{key}` does not decode: {reason}")]
    BadReply { key: String, reason: String },
}

impl BusError {
    pub(crate) fn zenoh(operation: &'static str, key: &str, err: impl std::fmt::Display) -> Self {
        BusError::Zenoh {
            operation,
            key: key.to_string(),
            reason: err.to_string(),
        }
    }
}
