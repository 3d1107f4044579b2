//! Pairing a frame with its state and action: the recent stamped messages of a stream, the frame's images
//! checked, and the command that answered the frame as an action vector.

use std::collections::VecDeque;

use anyhow::Result;
use bus::layout::{ActionTargets, ACTION_DIM, STATE_DIM};
use bus::lockstep::Stamped;
use bus::msg::sensor_msgs::Image;
use bus::msg::tidybot_msgs::{ArmCommand, BaseCommand};
use bus::time::Time;
use bus::{Delivery, Node, Subscriber};

use dataset::RgbImage;

/// Stamped messages kept to pair with frames (several seconds of the fastest stream).
const HISTORY: usize = 512;

/// The recent messages of one stream, oldest first, to find the one that belongs to a frame.
pub(super) struct History<M: bus::Message + Stamped> {
    subscriber: Subscriber<M>,
    kept: VecDeque<M>,
}

impl<M: bus::Message + Stamped> History<M> {
    pub(super) fn new(node: &Node, key: &str) -> Result<Self> {
        Ok(Self {
            subscriber: node.subscriber(key, Delivery::Fifo(HISTORY))?,
            kept: VecDeque::new(),
        })
    }

    pub(super) fn take_in(&mut self) {
        for r in self.subscriber.drain() {
            self.kept.push_back(r.msg);
        }
        while self.kept.len() > HISTORY {
            self.kept.pop_front();
        }
    }

    /// The newest stamped at or before `t`.
    pub(super) fn at_or_before(&self, t: Time) -> Option<&M> {
        self.kept.iter().rev().find(|m| m.stamp() <= t)
    }

    /// The first stamped after `t`, else the newest at or before it.
    pub(super) fn answer_to(&self, t: Time) -> Option<&M> {
        self.kept
            .iter()
            .find(|m| m.stamp() > t)
            .or_else(|| self.at_or_before(t))
    }

    pub(super) fn newest_stamp(&self) -> Option<Time> {
        self.kept.back().map(|m| m.stamp())
    }
}

/// An 8-bit RGB image from the bus, or why it is not one.
pub(super) fn rgb_of(image: &Image) -> Result<RgbImage, String> {
    let expected = image.width as usize * image.height as usize * 3;
    if image.encoding != "rgb8" || image.data.len() != expected {
        return Err(format!(
            "a {}x{} `{}` image of {} bytes is not rgb8",
            image.width,
            image.height,
            image.encoding,
            image.data.len()
        ));
    }
    Ok(RgbImage {
        width: image.width,
        height: image.height,
        rgb: image.data.clone(),
    })
}

/// The action that answered a frame: the commanded targets where a command says them, and where it does
/// not (no command yet, a velocity or joint command) the robot's own pose, which is what "stay" means.
pub(super) fn answering_action(
    state: &[f64; STATE_DIM],
    base: Option<&BaseCommand>,
    arm: Option<&ArmCommand>,
) -> [f32; ACTION_DIM] {
    let mut targets = ActionTargets {
        base: [state[0], state[1], state[2]],
        tool_position: [state[3], state[4], state[5]],
        tool_quaternion: [state[6], state[7], state[8], state[9]],
        gripper: state[10],
    };
    if let Some(b) = base.filter(|b| b.mode == BaseCommand::MODE_POSE) {
        targets.base = b.target;
    }
    if let Some(a) = arm {
        if a.mode == ArmCommand::MODE_TOOL_POSE {
            let (p, q) = (&a.tool_pose.position, &a.tool_pose.orientation);
            targets.tool_position = [p.x, p.y, p.z];
            targets.tool_quaternion = [q.x, q.y, q.z, q.w];
        }
        targets.gripper = a.gripper;
    }
    targets.to_action()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_frame_without_commands_holds_the_robot_where_it_is() {
        let state = [0.1, 0.2, 0.3, 0.4, 0.0, 0.5, 0.0, 0.0, 0.0, 1.0, 0.25];
        let action = answering_action(&state, None, None);
        assert_eq!(&action[..6], &[0.1, 0.2, 0.3, 0.4, 0.0, 0.5]);
        // The identity rotation's first two rows.
        assert_eq!(&action[6..12], &[1.0, 0.0, 0.0, 0.0, 1.0, 0.0]);
        assert_eq!(action[12], 0.25);
        let base = BaseCommand {
            mode: BaseCommand::MODE_VELOCITY,
            target: [9.0; 3],
            ..Default::default()
        };
        let arm = ArmCommand {
            mode: ArmCommand::MODE_JOINTS,
            gripper: 1.0,
            ..Default::default()
        };
        let action = answering_action(&state, Some(&base), Some(&arm));
        assert_eq!(
            &action[..6],
            &[0.1, 0.2, 0.3, 0.4, 0.0, 0.5],
            "velocity and joint commands name no pose"
        );
        assert_eq!(action[12], 1.0);
    }

    #[test]
    fn an_image_that_is_not_rgb8_is_refused_with_the_reason() {
        let image = Image {
            width: 2,
            height: 2,
            encoding: "rgb8".into(),
            data: vec![0; 11],
            ..Default::default()
        };
        assert!(rgb_of(&image).unwrap_err().contains("11 bytes"));
    }
}
