//! The robot in a recording: the URDF's link tree as entities under `world/robot/` (one entity per link,
//! nested as the links are, so the viewer composes the transforms itself), each link drawn with the boxes the
//! simulator's cameras draw it with, the URDF text once, and at every step the moving joints' transforms,
//! the fingers and the arm's joint positions.
//!
//! Transforms go on the entity-path hierarchy (each link's pose in its parent link) rather than on named
//! frames: every rerun viewer from 0.36 on resolves it, and fixed links are logged once, statically, on
//! entities no temporal transform ever touches (a static transform would hide a temporal one on the same
//! entity).

use std::collections::BTreeSet;

use anyhow::Result;
use sim::body::{finger_boxes, LinkBox, RobotBody, GRIPPER_BASE_LINK};
use urdf::{PosedRobot, RobotModel, ARM_JOINTS};

use super::timed::At;

/// Where every link's entity lives: `world/robot/odom/base_x_link/...`.
pub const ROBOT_ROOT: &str = "world/robot";
/// The URDF text, as the robot description the recording was made with.
pub const ROBOT_DESCRIPTION: &str = "robot/urdf";
/// The arm's joint positions (radians), one scalar per joint.
pub const JOINTS_ROOT: &str = "robot/joints";

/// Where the whole robot is at one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotConfiguration {
    /// Base pose in odom: x, y (m), theta (rad).
    pub base_pose: [f64; 3],
    /// Joints 1-7 (rad).
    pub arm: [f64; 7],
    /// 0 open .. 1 closed.
    pub gripper: f64,
}

impl From<&sim::robot::RobotState> for RobotConfiguration {
    fn from(robot: &sim::robot::RobotState) -> Self {
        Self {
            base_pose: robot.base_pose,
            arm: robot.joints,
            gripper: robot.gripper,
        }
    }
}

impl RobotConfiguration {
    /// From the daemons' reports, as the recorder hears them on the bus.
    pub fn from_states(
        base: &bus::msg::tidybot_msgs::BaseState,
        arm: &bus::msg::tidybot_msgs::ArmState,
    ) -> Self {
        Self {
            base_pose: base.pose,
            arm: arm.position,
            gripper: arm.gripper,
        }
    }
}

pub struct RobotDrawing {
    posed: PosedRobot,
    /// Entity path of each link, in the order of `PosedRobot::links`.
    paths: Vec<String>,
    fixed_boxes: Vec<LinkBox>,
}

impl RobotDrawing {
    pub fn new() -> Self {
        let model = RobotModel::tidybot();
        let posed = PosedRobot::new(&model);
        let mut paths: Vec<String> = Vec::new();
        for link in posed.links() {
            let path = match link.parent {
                Some(p) => format!("{}/{}", paths[p], link.name),
                None => format!("{ROBOT_ROOT}/{}", link.name),
            };
            paths.push(path);
        }
        Self {
            fixed_boxes: RobotBody::new(&model).fixed_boxes().to_vec(),
            posed,
            paths,
        }
    }

    fn path_of(&self, link: &str) -> &str {
        let i = self
            .posed
            .links()
            .iter()
            .position(|l| l.name == link)
            .unwrap_or_else(|| panic!("the URDF has link {link}"));
        &self.paths[i]
    }

    /// Each link's entity path, whether its joint moves, and its pose in its parent link with the base at
    /// `base_pose` and the arm at `arm`.
    fn posed_links(&self, base_pose: &[f64; 3], arm: &[f64; 7]) -> Vec<(bool, &str, urdf::Pose)> {
        self.posed.set(base_pose, arm);
        self.posed
            .links()
            .iter()
            .zip(&self.paths)
            .zip(self.posed.local_poses())
            .map(|((link, path), pose)| (link.moves, path.as_str(), pose))
            .collect()
    }

    /// What never changes: the URDF text, the fixed joints' transforms and each link's boxes.
    pub fn log_static(&self, rec: &rerun::RecordingStream) -> Result<()> {
        rec.log_static(
            ROBOT_DESCRIPTION,
            &rerun::TextDocument::new(urdf::TIDYBOT_URDF),
        )?;
        // Any configuration gives the fixed joints' poses.
        for (moves, path, pose) in self.posed_links(&[0.0; 3], &[0.0; 7]) {
            if !moves {
                rec.log_static(path, &transform(&pose))?;
            }
        }
        let links: BTreeSet<&str> = self.fixed_boxes.iter().map(|b| b.link.as_str()).collect();
        for link in links {
            let boxes: Vec<&LinkBox> = self.fixed_boxes.iter().filter(|b| b.link == link).collect();
            rec.log_static(format!("{}/body", self.path_of(link)), &solid_boxes(&boxes))?;
        }
        Ok(())
    }

    /// One step: the moving joints' transforms, the fingers and the joint positions, logged at `now`.
    pub fn log_step(&self, now: &At, robot: &RobotConfiguration) {
        for (moves, path, pose) in self.posed_links(&robot.base_pose, &robot.arm) {
            if moves {
                now.log(path, &transform(&pose));
            }
        }
        let fingers = finger_boxes(robot.gripper);
        now.log(
            format!("{}/fingers", self.path_of(GRIPPER_BASE_LINK)),
            &solid_boxes(&fingers.iter().collect::<Vec<_>>()),
        );
        for (name, q) in ARM_JOINTS.iter().zip(robot.arm) {
            now.log(format!("{JOINTS_ROOT}/{name}"), &rerun::Scalars::single(q));
        }
    }
}

impl Default for RobotDrawing {
    fn default() -> Self {
        Self::new()
    }
}

/// A link's pose in its parent as the transform of its entity.
fn transform(pose: &urdf::Pose) -> rerun::Transform3D {
    let [x, y, z] = pose.position.map(|v| v as f32);
    let q = pose.quaternion.map(|v| v as f32);
    rerun::Transform3D::from_translation_rotation([x, y, z], rerun::Quaternion::from_xyzw(q))
}

fn solid_boxes(boxes: &[&LinkBox]) -> rerun::Boxes3D {
    let centres = boxes.iter().map(|b| b.local.translation.to_array());
    let halves = boxes.iter().map(|b| b.half.to_array());
    rerun::Boxes3D::from_centers_and_half_sizes(centres, halves)
        .with_quaternions(
            boxes
                .iter()
                .map(|b| rerun::Quaternion::from_xyzw(b.local.rotation.to_array())),
        )
        .with_colors(boxes.iter().map(|b| {
            let [r, g, b] = b
                .colour
                .to_array()
                .map(|c| (c.clamp(0.0, 1.0) * 255.0 + 0.5) as u8);
            rerun::Color::from_rgb(r, g, b)
        }))
        .with_fill_mode(rerun::FillMode::Solid)
}
