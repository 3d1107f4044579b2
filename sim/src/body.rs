//! The robot's body in the world: link poses from the URDF (`k` full chain: base joints, then the arm), the
//! frames the simulator needs (tool, cameras) and the boxes the cameras draw it with.

use std::collections::HashMap;

use urdf::{links, PosedRobot, RobotModel};

use crate::math::{pose_from_na, Pose, Quat, Vec3};
use crate::render::{palette, SolidBox};
use crate::robot::{finger_gap, RobotState};

/// A box fixed to a link: the shapes the cameras draw the robot with, which a viewer can draw it with too.
#[derive(Debug, Clone)]
pub struct LinkBox {
    pub link: String,
    /// The box's centre and orientation in the link's frame.
    pub local: Pose,
    pub half: Vec3,
    /// Linear RGB in 0..1.
    pub colour: Vec3,
}

/// The gripper base link the fingers hang from.
pub const GRIPPER_BASE_LINK: &str = "gripper_base_link";

/// The two finger boxes at gripper position `gripper` (0 open .. 1 closed), in the gripper base link's frame.
pub fn finger_boxes(gripper: f64) -> [LinkBox; 2] {
    let half_gap = 0.5 * finger_gap(gripper) as f32;
    [-1.0f32, 1.0].map(|side| LinkBox {
        link: GRIPPER_BASE_LINK.to_string(),
        // Fingers close along the gripper base's x axis; inner faces are the pads.
        // Knuckle (z 0.055) to fingertip (z 0.15).
        local: Pose::from_translation(Vec3::new(side * (half_gap + 0.008), 0.0, 0.1025)),
        half: Vec3::new(0.008, 0.011, 0.0475),
        colour: palette::FINGERS,
    })
}

/// World poses of the frames the simulator uses, for one robot state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Frames {
    /// The arm's base_link (the frame arm targets are given in).
    pub arm_base: Pose,
    pub tool: Pose,
    pub gripper_base: Pose,
    pub base_camera: Pose,
    pub wrist_camera: Pose,
}

pub struct RobotBody {
    posed: PosedRobot,
    boxes: Vec<LinkBox>,
}

/// The arm's links, base to flange, each drawn as a box along the segment to the next joint.
const ARM_LINKS: [(&str, f32); 8] = [
    ("base_link", 0.050),
    ("shoulder_link", 0.050),
    ("half_arm_1_link", 0.045),
    ("half_arm_2_link", 0.045),
    ("forearm_link", 0.042),
    ("spherical_wrist_1_link", 0.038),
    ("spherical_wrist_2_link", 0.038),
    ("bracelet_link", 0.040),
];

impl RobotBody {
    pub fn new(model: &RobotModel) -> Self {
        Self {
            posed: PosedRobot::new(model),
            boxes: Self::link_boxes(model),
        }
    }

    /// Base and arm boxes; the fingers move with the gripper and are added per state.
    fn link_boxes(model: &RobotModel) -> Vec<LinkBox> {
        let fixed = |link: &str, centre: [f32; 3], half: [f32; 3], colour: Vec3| LinkBox {
            link: link.to_string(),
            local: Pose::from_translation(Vec3::from(centre)),
            half: Vec3::from(half),
            colour,
        };
        let mut boxes = vec![
            fixed(
                links::MOBILE_BASE,
                [0.0, 0.0, 0.203],
                [0.23, 0.23, 0.115],
                palette::BASE_BODY,
            ),
            fixed(
                links::MOBILE_BASE,
                [0.0, 0.0, 0.0545],
                [0.2405, 0.2405, 0.0275],
                palette::BUMPER,
            ),
            fixed(
                links::MOBILE_BASE,
                [0.0, 0.0, 0.33],
                [0.075, 0.175, 0.005],
                palette::BUMPER,
            ),
            // The 2F-85 body up to the knuckles, narrow across the fingers' plane so the wrist camera sees past it.
            fixed(
                GRIPPER_BASE_LINK,
                [0.0, 0.0, 0.0365],
                [0.042, 0.025, 0.0235],
                palette::GRIPPER_PALM,
            ),
        ];
        // Each arm link spans from its origin to its child joint's origin (URDF numbers, so the drawing follows
        // the model if it changes).
        let joints = &model.urdf().joints;
        for (link, radius) in ARM_LINKS {
            let Some(joint) = joints.iter().find(|j| {
                j.parent.link == link
                    && !j.child.link.contains("camera")
                    && j.child.link != GRIPPER_BASE_LINK
            }) else {
                continue;
            };
            let [x, y, z] = joint.origin.xyz.0;
            let segment = Vec3::new(x as f32, y as f32, z as f32);
            let length = segment.length();
            let rotation = Quat::from_rotation_arc(Vec3::Z, segment / length);
            boxes.push(LinkBox {
                link: link.to_string(),
                local: Pose::from_parts(segment * 0.5 - segment / length * 0.25 * radius, rotation),
                // Overlap the next link a little at the joint so the arm reads as one piece.
                half: Vec3::new(radius, radius, 0.5 * length + 0.25 * radius),
                colour: palette::ARM,
            });
        }
        boxes
    }

    fn set_state(&self, state: &RobotState) {
        self.posed.set(&state.base_pose, &state.joints);
    }

    fn link_pose(&self, link: &str) -> Pose {
        let world = self
            .posed
            .world(link)
            .unwrap_or_else(|| panic!("the URDF has link {link}"));
        pose_from_na(&world)
    }

    pub fn frames(&self, state: &RobotState) -> Frames {
        self.set_state(state);
        Frames {
            arm_base: self.link_pose(links::ARM_BASE),
            tool: self.link_pose(links::TOOL),
            gripper_base: self.link_pose(GRIPPER_BASE_LINK),
            base_camera: self.link_pose(links::BASE_CAMERA),
            wrist_camera: self.link_pose(links::WRIST_CAMERA),
        }
    }

    /// The boxes fixed to links (all but the fingers, see [`finger_boxes`]).
    pub fn fixed_boxes(&self) -> &[LinkBox] {
        &self.boxes
    }

    /// The robot's boxes in the world for `state`, fingers included.
    pub fn solids(&self, state: &RobotState) -> Vec<SolidBox> {
        self.set_state(state);
        let mut poses: HashMap<&str, Pose> = HashMap::new();
        let mut solids: Vec<SolidBox> = self
            .boxes
            .iter()
            .map(|b| {
                let link_pose = *poses
                    .entry(b.link.as_str())
                    .or_insert_with(|| self.link_pose(&b.link));
                SolidBox {
                    pose: link_pose * b.local,
                    half: b.half,
                    colour: b.colour,
                    casts_shadow: b.link == GRIPPER_BASE_LINK,
                }
            })
            .collect();
        let gripper = self.link_pose(GRIPPER_BASE_LINK);
        solids.extend(finger_boxes(state.gripper).map(|finger| SolidBox {
            pose: gripper * finger.local,
            half: finger.half,
            colour: finger.colour,
            casts_shadow: false,
        }));
        solids
    }
}
