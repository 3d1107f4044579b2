//! The hardware boundary of the base daemon. A driver reports odometry (pose and velocity, in its own frame)
//! at the control rate and takes body-frame velocity commands. The simulator's driver is the only backend so
//! far; a caster-base driver implements the same trait without touching the control code.

use std::time::Duration;

use bus::msg::tidybot_msgs::{BaseCommand, BaseState};
use bus::msg::Header;
use bus::{BusError, Delivery, Node, Publisher, Qos, Subscriber, Time};

/// One driver report.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BaseFeedback {
    pub stamp: Time,
    /// x, y (m), theta (rad) in the driver's odometry frame.
    pub pose: [f64; 3],
    /// vx, vy (m/s) in that frame, omega (rad/s).
    pub velocity: [f64; 3],
}

#[derive(Debug, thiserror::Error)]
pub enum DriverError {
    #[error(transparent)]
    Bus(#[from] BusError),
    #[error("driver report is not finite")]
    NotFinite,
}

pub trait BaseDriver {
    /// The next report, waiting at most `timeout`; `None` if the driver is silent.
    fn next_feedback(&mut self, timeout: Duration) -> Result<Option<BaseFeedback>, DriverError>;
    /// Body-frame velocity (forward, left, counter-clockwise) answering the report stamped `stamp`.
    fn command_velocity(&mut self, twist: [f64; 3], stamp: Time) -> Result<(), DriverError>;
}

/// The simulator's far side: `<robot>/hw/base/state` in, `<robot>/hw/base/cmd` out.
pub struct SimBaseDriver {
    state: Subscriber<BaseState>,
    cmd: Publisher<BaseCommand>,
    source: String,
}

impl SimBaseDriver {
    pub fn new(node: &Node) -> Result<Self, BusError> {
        let keys = node.keys();
        Ok(Self {
            state: node.subscriber(&keys.hw("base", "state")?, Delivery::Fifo(16))?,
            cmd: node.publisher(&keys.hw("base", "cmd")?, Qos::COMMAND)?,
            source: node.name().to_string(),
        })
    }
}

impl BaseDriver for SimBaseDriver {
    fn next_feedback(&mut self, timeout: Duration) -> Result<Option<BaseFeedback>, DriverError> {
        let Some(r) = self.state.recv_timeout(timeout) else {
            return Ok(None);
        };
        let m = r.msg;
        if !(m.pose.iter().chain(&m.velocity).all(|v| v.is_finite())) {
            return Err(DriverError::NotFinite);
        }
        Ok(Some(BaseFeedback {
            stamp: m.header.stamp,
            pose: m.pose,
            velocity: m.velocity,
        }))
    }

    fn command_velocity(&mut self, twist: [f64; 3], stamp: Time) -> Result<(), DriverError> {
        let cmd = BaseCommand {
            header: Header::new(stamp, "mobile_base_link"),
            mode: BaseCommand::MODE_VELOCITY,
            source: self.source.clone(),
            target: twist,
        };
        self.cmd.publish_stamped(&cmd)?;
        Ok(())
    }
}
