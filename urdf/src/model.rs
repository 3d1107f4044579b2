//! Parsing the URDF and cutting it into the sub-models the stack needs.

use std::collections::HashSet;
use std::str::FromStr;

/// The seven arm joints in chain order.
pub const ARM_JOINTS: [&str; 7] = [
    "joint_1", "joint_2", "joint_3", "joint_4", "joint_5", "joint_6", "joint_7",
];

/// The planar base joints (x, y prismatic; theta continuous), from `odom` to `mobile_base_link`.
pub const BASE_JOINTS: [&str; 3] = ["base_x_joint", "base_y_joint", "base_theta_joint"];

/// Link names with a fixed meaning in the model.
pub mod links {
    pub const ODOM: &str = "odom";
    pub const MOBILE_BASE: &str = "mobile_base_link";
    pub const ARM_BASE: &str = "base_link";
    pub const END_EFFECTOR: &str = "end_effector_link";
    pub const TOOL: &str = "tool_frame";
    pub const BASE_CAMERA: &str = "base_camera_link";
    pub const WRIST_CAMERA: &str = "wrist_camera_link";
}

#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    #[error("cannot parse the URDF: {0}")]
    Parse(String),
    #[error("link `{0}` is not in the model")]
    MissingLink(String),
    #[error("link `{0}` is not below link `{1}` in the model")]
    NotBelow(String, String),
    #[error("unknown arm frame `{0}` (expected `end_effector_link` or `tool_frame`)")]
    UnknownFrame(String),
}

/// The frame at the end of the arm chain.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ArmFrame {
    /// The Gen3 flange.
    EndEffector,
    /// The 2F-85 TCP, 0.120 m out of the flange (what the Kortex API and our commands use).
    #[default]
    Tool,
}

impl ArmFrame {
    pub fn link_name(self) -> &'static str {
        match self {
            ArmFrame::EndEffector => links::END_EFFECTOR,
            ArmFrame::Tool => links::TOOL,
        }
    }
}

impl FromStr for ArmFrame {
    type Err = ModelError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            links::END_EFFECTOR => Ok(ArmFrame::EndEffector),
            links::TOOL => Ok(ArmFrame::Tool),
            other => Err(ModelError::UnknownFrame(other.to_string())),
        }
    }
}

/// The parsed robot description.
#[derive(Debug, Clone)]
pub struct RobotModel {
    robot: urdf_rs::Robot,
}

impl RobotModel {
    /// The model shipped with the stack.
    pub fn tidybot() -> Self {
        // The embedded URDF is part of the build and covered by tests, so failing here is a build defect.
        Self::from_urdf_str(crate::TIDYBOT_URDF).expect("the embedded URDF parses")
    }

    pub fn from_urdf_str(text: &str) -> Result<Self, ModelError> {
        let robot =
            urdf_rs::read_from_string(text).map_err(|e| ModelError::Parse(e.to_string()))?;
        Ok(Self { robot })
    }

    pub fn urdf(&self) -> &urdf_rs::Robot {
        &self.robot
    }

    /// The whole robot as one `k` chain rooted at `odom` (base joints, arm joints, fixed frames).
    pub fn full_chain(&self) -> k::Chain<f64> {
        k::Chain::from(&self.robot)
    }

    /// The part of the model at and below `root_link`: every link reachable from it and the joints between them.
    pub fn subtree(&self, root_link: &str) -> Result<urdf_rs::Robot, ModelError> {
        if !self.robot.links.iter().any(|l| l.name == root_link) {
            return Err(ModelError::MissingLink(root_link.to_string()));
        }
        let mut keep: HashSet<&str> = HashSet::from([root_link]);
        // Joints are not necessarily listed parent-first, so grow the set until it stops changing.
        loop {
            let before = keep.len();
            for j in &self.robot.joints {
                if keep.contains(j.parent.link.as_str()) {
                    keep.insert(j.child.link.as_str());
                }
            }
            if keep.len() == before {
                break;
            }
        }
        Ok(urdf_rs::Robot {
            name: format!("{}_{}", self.robot.name, root_link),
            links: self
                .robot
                .links
                .iter()
                .filter(|l| keep.contains(l.name.as_str()))
                .cloned()
                .collect(),
            joints: self
                .robot
                .joints
                .iter()
                .filter(|j| keep.contains(j.parent.link.as_str()))
                .cloned()
                .collect(),
            materials: self.robot.materials.clone(),
        })
    }

    /// The serial chain from the arm's `base_link` to `frame`, poses expressed in `base_link`.
    pub fn arm_chain(&self, frame: ArmFrame) -> Result<k::SerialChain<f64>, ModelError> {
        let arm = k::Chain::<f64>::from(&self.subtree(links::ARM_BASE)?);
        let end = arm
            .find_link(frame.link_name())
            .ok_or_else(|| ModelError::MissingLink(frame.link_name().to_string()))?
            .clone();
        let serial = k::SerialChain::from_end(&end);
        if serial.dof() != ARM_JOINTS.len() {
            return Err(ModelError::NotBelow(
                frame.link_name().to_string(),
                links::ARM_BASE.to_string(),
            ));
        }
        Ok(serial)
    }
}
