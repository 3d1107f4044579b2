//! The hardware boundary of the arm daemon: joint feedback in, joint position targets (and the gripper) out,
//! once per control period: the simulator's ([`SimArmDriver`]), or ros2_control's on a real Gen3
//! ([`crate::ros2_driver::Ros2ArmDriver`]).

use std::time::Duration;

use bus::msg::tidybot_msgs::{ArmCommand, ArmState};
use bus::msg::Header;
use bus::{BusError, Delivery, Node, Publisher, Qos, Subscriber, Time};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmFeedback {
    pub stamp: Time,
    pub joints: [f64; 7],
    pub velocities: [f64; 7],
    /// 0 open .. 1 closed.
    pub gripper: f64,
}

#[derive(Debug, thiserror::Error)]
pub enum DriverError {
    #[error(transparent)]
    Bus(#[from] BusError),
    #[error("arm driver report is not finite")]
    NotFinite,
    #[error("arm driver report: {0}")]
    Report(String),
}

pub trait ArmDriver {
    /// The next report, waiting at most `timeout`; `None` if the driver is silent.
    fn next_feedback(&mut self, timeout: Duration) -> Result<Option<ArmFeedback>, DriverError>;
    /// Joint position targets for the next period and the gripper target, answering the report at `stamp`.
    fn command(&mut self, joints: [f64; 7], gripper: f64, stamp: Time) -> Result<(), DriverError>;
}

/// The simulator's far side: `<robot>/hw/arm/state` in, `<robot>/hw/arm/cmd` out.
pub struct SimArmDriver {
    state: Subscriber<ArmState>,
    cmd: Publisher<ArmCommand>,
    source: String,
}

impl SimArmDriver {
    pub fn new(node: &Node) -> Result<Self, BusError> {
        let keys = node.keys();
        Ok(Self {
            state: node.subscriber(&keys.hw("arm", "state")?, Delivery::Fifo(16))?,
            cmd: node.publisher(&keys.hw("arm", "cmd")?, Qos::COMMAND)?,
            source: node.name().to_string(),
        })
    }
}

impl ArmDriver for SimArmDriver {
    fn next_feedback(&mut self, timeout: Duration) -> Result<Option<ArmFeedback>, DriverError> {
        let Some(r) = self.state.recv_timeout(timeout) else {
            return Ok(None);
        };
        let m = r.msg;
        if !(m.position.iter().chain(&m.velocity).all(|v| v.is_finite()) && m.gripper.is_finite()) {
            return Err(DriverError::NotFinite);
        }
        Ok(Some(ArmFeedback {
            stamp: m.header.stamp,
            joints: m.position,
            velocities: m.velocity,
            gripper: m.gripper,
        }))
    }

    fn command(&mut self, joints: [f64; 7], gripper: f64, stamp: Time) -> Result<(), DriverError> {
        let cmd = ArmCommand {
            header: Header::new(stamp, "base_link"),
            mode: ArmCommand::MODE_JOINTS,
            source: self.source.clone(),
            joints,
            gripper,
            ..Default::default()
        };
        self.cmd.publish_stamped(&cmd)?;
        Ok(())
    }
}
