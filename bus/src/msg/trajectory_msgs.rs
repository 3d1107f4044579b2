//! `trajectory_msgs` (and `builtin_interfaces/Duration`, which only they use): what ros2_control's
//! `joint_trajectory_controller` reads.

use serde::{Deserialize, Serialize};

use super::{impl_message, Header};

/// `builtin_interfaces/msg/Duration`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Duration {
    pub sec: i32,
    pub nanosec: u32,
}

impl Duration {
    /// `secs` (at least 0) as seconds and nanoseconds.
    pub fn from_secs_f64(secs: f64) -> Self {
        let nanos = (secs.max(0.0) * 1e9).round() as i64;
        Self {
            sec: (nanos / 1_000_000_000) as i32,
            nanosec: (nanos % 1_000_000_000) as u32,
        }
    }
}

/// `trajectory_msgs/msg/JointTrajectoryPoint`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct JointTrajectoryPoint {
    pub positions: Vec<f64>,
    pub velocities: Vec<f64>,
    pub accelerations: Vec<f64>,
    pub effort: Vec<f64>,
    pub time_from_start: Duration,
}

/// `trajectory_msgs/msg/JointTrajectory`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct JointTrajectory {
    pub header: Header,
    pub joint_names: Vec<String>,
    pub points: Vec<JointTrajectoryPoint>,
}

impl_message!(
    JointTrajectory,
    "trajectory_msgs/msg/JointTrajectory",
    |t: &JointTrajectory| {
        let joints = t.joint_names.len();
        for (i, p) in t.points.iter().enumerate() {
            for (what, len) in [
                ("positions", p.positions.len()),
                ("velocities", p.velocities.len()),
                ("accelerations", p.accelerations.len()),
                ("effort", p.effort.len()),
            ] {
                if len != 0 && len != joints {
                    return Err(format!(
                        "point {i} has {len} {what} for {joints} joint names"
                    ));
                }
            }
        }
        Ok(())
    }
);
