//! Errors of bus operations.

use crate::cdr::EncodeError;
use crate::keys::KeyError;
use std::path::PathBuf;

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
    #[error("ROS 2 mode: {0}")]
    Ros2(String),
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

#[derive(Debug, thiserror::Error)]
pub enum SessionError {
    #[error("zenoh config file {path}: {reason}")]
    ConfigFile { path: PathBuf, reason: String },
    #[error("zenoh config `{key}`: {reason}")]
    ConfigValue { key: &'static str, reason: String },
    #[error("endpoint `{0}` must look like `tcp/127.0.0.1:7447`")]
    BadEndpoint(String),
    #[error("cannot open the zenoh session: {0}")]
    Open(String),
    #[error("TLS identity: {0}")]
    Identity(#[from] crate::pki::PkiError),
    #[error("a TLS session needs an identity to authenticate as (--identity NAME)")]
    NoIdentity,
    #[error(
        "--insecure (plain TCP, no authentication) is for loopback only, and `{0}` is not on this \
         machine: give every node an identity instead (`stack pki issue NAME --role ROLE` on the robot, \
         then --pki DIR here)"
    )]
    InsecureOffLoopback(String),
    #[error(
        "no PKI in {0}, and this session reaches another machine: copy ca.pem and nodes/NAME/ from the \
         robot (`stack pki issue NAME --role ROLE` there) and pass --pki DIR"
    )]
    NoPki(PathBuf),
    #[error("no default PKI directory: neither TIDYBOT_HOME, XDG_DATA_HOME nor HOME is set (use --pki DIR)")]
    NoPkiDir,
    #[error(transparent)]
    Key(#[from] crate::keys::KeyError),
    #[error(
        "--ros2: `{0}` is not a ROS 2 name (letters, digits and `_`, not starting with a digit): the robot \
         and node names become the ROS 2 namespace and node name"
    )]
    NotRosName(String),
}
