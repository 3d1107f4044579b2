//! `std_msgs`.

use serde::{Deserialize, Serialize};

use crate::time::Time;

/// `std_msgs/msg/Header`: the robot-clock stamp and the coordinate frame of the data.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    pub stamp: Time,
    pub frame_id: String,
}

impl Header {
    pub fn new(stamp: Time, frame_id: impl Into<String>) -> Self {
        Self {
            stamp,
            frame_id: frame_id.into(),
        }
    }
}
