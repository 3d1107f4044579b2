//! The arm through ros2_control, as Kinova's `ros2_kortex` runs a Gen3 and its Robotiq 2F-85: joint states
//! from `joint_state_broadcaster` in, one-point trajectories to two `joint_trajectory_controller`s out (the
//! seven arm joints, and the gripper's finger joint), each period. It needs `--ros2` (rmw_zenoh's format),
//! with ros2_kortex launched in the namespace `/<robot>/hw/arm`, so its topics are the `hw/` topics the
//! router's access control grants a driver and the arm daemon (README, "Running on a real robot").

use std::time::Duration;

use bus::msg::sensor_msgs::JointState;
use bus::msg::trajectory_msgs::{self, JointTrajectory, JointTrajectoryPoint};
use bus::msg::Header;
use bus::{BusError, Delivery, Node, Publisher, Subscriber, Time};

use crate::driver::{ArmDriver, ArmFeedback, DriverError};

/// ros2_kortex's names for the Gen3's joints.
pub const ARM_JOINTS: [&str; 7] = [
    "joint_1", "joint_2", "joint_3", "joint_4", "joint_5", "joint_6", "joint_7",
];

/// Where the driver finds ros2_control's topics and how it reads the gripper.
#[derive(Debug, Clone, PartialEq)]
pub struct Ros2ArmTopics {
    /// The arm's `joint_trajectory_controller` (its topic is `<name>/joint_trajectory`).
    pub arm_controller: String,
    /// The gripper's `joint_trajectory_controller` on `gripper_joint`.
    pub gripper_controller: String,
    /// The 2F-85's finger joint in ros2_kortex's description.
    pub gripper_joint: String,
    /// The finger joint at a closed gripper (rad; 0 is open).
    pub gripper_closed_rad: f64,
    /// How long each point is given (the daemon's control period).
    pub period_s: f64,
}

impl Default for Ros2ArmTopics {
    fn default() -> Self {
        Self {
            arm_controller: "joint_trajectory_controller".into(),
            gripper_controller: "gripper_trajectory_controller".into(),
            gripper_joint: "finger_joint".into(),
            gripper_closed_rad: 0.8,
            period_s: 0.01,
        }
    }
}

pub struct Ros2ArmDriver {
    states: Subscriber<JointState>,
    arm: Publisher<JointTrajectory>,
    gripper: Publisher<JointTrajectory>,
    topics: Ros2ArmTopics,
    /// The joint names of every arm trajectory ([`ARM_JOINTS`]), made once.
    arm_names: Vec<String>,
    /// The previous report, to differentiate positions where the broadcaster sends no velocities.
    previous: Option<ArmFeedback>,
    /// The gripper target last sent (sent again only when it changes).
    gripper_sent: Option<f64>,
}

/// Why a joint state cannot be read as the arm's.
fn missing(name: &str) -> DriverError {
    DriverError::Report(format!("joint_states has no `{name}`"))
}

impl Ros2ArmDriver {
    pub fn new(node: &Node, topics: Ros2ArmTopics) -> Result<Self, BusError> {
        let keys = node.keys();
        let trajectory =
            |controller: &str| keys.hw("arm", &format!("{controller}/joint_trajectory"));
        Ok(Self {
            states: node.subscriber(&keys.hw("arm", "joint_states")?, Delivery::Fifo(16))?,
            arm: node.publisher(&trajectory(&topics.arm_controller)?, bus::Qos::COMMAND)?,
            gripper: node.publisher(&trajectory(&topics.gripper_controller)?, bus::Qos::COMMAND)?,
            topics,
            arm_names: ARM_JOINTS.iter().map(|n| n.to_string()).collect(),
            previous: None,
            gripper_sent: None,
        })
    }

    fn feedback(&self, m: &JointState) -> Result<ArmFeedback, DriverError> {
        let index = |name: &str| {
            m.name
                .iter()
                .position(|n| n == name)
                .ok_or_else(|| missing(name))
        };
        let mut joints = [0.0; 7];
        let mut velocities = [0.0; 7];
        let with_velocity = m.velocity.len() == m.name.len();
        for (j, name) in ARM_JOINTS.iter().enumerate() {
            let i = index(name)?;
            joints[j] = *m.position.get(i).ok_or_else(|| missing(name))?;
            if with_velocity {
                velocities[j] = m.velocity[i];
            }
        }
        let finger = index(&self.topics.gripper_joint)?;
        let finger = *m
            .position
            .get(finger)
            .ok_or_else(|| missing(&self.topics.gripper_joint))?;
        let stamp = m.header.stamp;
        if !with_velocity {
            if let Some(p) = self.previous.filter(|p| stamp > p.stamp) {
                let dt = stamp.as_secs_f64() - p.stamp.as_secs_f64();
                for j in 0..7 {
                    velocities[j] = (joints[j] - p.joints[j]) / dt;
                }
            }
        }
        let feedback = ArmFeedback {
            stamp,
            joints,
            velocities,
            gripper: (finger / self.topics.gripper_closed_rad).clamp(0.0, 1.0),
        };
        let finite = joints.iter().chain(&velocities).all(|v| v.is_finite()) && finger.is_finite();
        finite.then_some(feedback).ok_or(DriverError::NotFinite)
    }

    /// One point, due one period from now (a zero stamp: the controller starts it on receipt).
    fn trajectory(&self, names: Vec<String>, positions: Vec<f64>) -> JointTrajectory {
        JointTrajectory {
            header: Header::new(Time::from_nanos(0), ""),
            joint_names: names,
            points: vec![JointTrajectoryPoint {
                positions,
                time_from_start: trajectory_msgs::Duration::from_secs_f64(self.topics.period_s),
                ..Default::default()
            }],
        }
    }
}

impl ArmDriver for Ros2ArmDriver {
    fn next_feedback(&mut self, timeout: Duration) -> Result<Option<ArmFeedback>, DriverError> {
        let Some(r) = self.states.recv_timeout(timeout) else {
            return Ok(None);
        };
        let feedback = self.feedback(&r.msg)?;
        self.previous = Some(feedback);
        Ok(Some(feedback))
    }

    fn command(&mut self, joints: [f64; 7], gripper: f64, _stamp: Time) -> Result<(), DriverError> {
        self.arm
            .publish_stamped(&self.trajectory(self.arm_names.clone(), joints.to_vec()))?;
        if self
            .gripper_sent
            .is_none_or(|sent| (sent - gripper).abs() > 1e-3)
        {
            let finger = gripper.clamp(0.0, 1.0) * self.topics.gripper_closed_rad;
            let names = vec![self.topics.gripper_joint.clone()];
            self.gripper
                .publish_stamped(&self.trajectory(names, vec![finger]))?;
            self.gripper_sent = Some(gripper);
        }
        Ok(())
    }
}
