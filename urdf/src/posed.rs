//! The whole robot posed at one configuration (base pose and arm joints): every link's pose in odom, and in
//! its parent link, which is what a viewer's transform tree (one transform per link) is made of.

use std::collections::VecDeque;

use crate::kinematics::Pose;
use crate::model::{RobotModel, ARM_JOINTS, BASE_JOINTS};

/// One link of the robot's tree.
#[derive(Debug, Clone, PartialEq)]
pub struct TreeLink {
    pub name: String,
    /// Index of the parent link in [`PosedRobot::links`] (None for the root, `odom`).
    pub parent: Option<usize>,
    /// Whether the joint from the parent moves (a base or arm joint); a fixed joint's pose never changes.
    pub moves: bool,
}

/// A `k` chain of the whole robot with the base and arm joints addressed by name.
pub struct PosedRobot {
    chain: k::Chain<f64>,
    /// Position in the chain's joint vector of base x, y, theta, then joints 1-7.
    slots: [usize; 10],
    links: Vec<TreeLink>,
}

impl PosedRobot {
    pub fn new(model: &RobotModel) -> Self {
        let chain = model.full_chain();
        let names: Vec<String> = chain.iter_joints().map(|j| j.name.clone()).collect();
        let slot = |name: &str| {
            names
                .iter()
                .position(|n| n == name)
                .unwrap_or_else(|| panic!("the URDF has joint {name}"))
        };
        let slots = std::array::from_fn(|i| {
            if i < 3 {
                slot(BASE_JOINTS[i])
            } else {
                slot(ARM_JOINTS[i - 3])
            }
        });
        Self {
            chain,
            slots,
            links: tree_order(model.urdf()),
        }
    }

    /// Every link, parents before children.
    pub fn links(&self) -> &[TreeLink] {
        &self.links
    }

    /// Poses the robot: base pose in odom (x, y, theta) and the seven arm joints.
    pub fn set(&self, base_pose: &[f64; 3], arm: &[f64; 7]) {
        let mut q = vec![0.0; self.chain.dof()];
        for (i, &slot) in self.slots.iter().enumerate() {
            q[slot] = if i < 3 { base_pose[i] } else { arm[i - 3] };
        }
        self.chain.set_joint_positions_unchecked(&q);
        self.chain.update_transforms();
    }

    /// Where `link` is in odom at the last [`PosedRobot::set`] (None: no such link).
    pub fn world(&self, link: &str) -> Option<k::nalgebra::Isometry3<f64>> {
        self.chain.find_link(link)?.world_transform()
    }

    /// Each link's pose in its parent link at the last [`PosedRobot::set`], in the order of
    /// [`PosedRobot::links`] (the root's: where it is in odom, the identity).
    pub fn local_poses(&self) -> Vec<Pose> {
        let world: Vec<_> = self
            .links
            .iter()
            .map(|l| self.world(&l.name).expect("tree links are chain links"))
            .collect();
        self.links
            .iter()
            .enumerate()
            .map(|(i, link)| {
                let local = match link.parent {
                    Some(p) => world[p].inverse() * world[i],
                    None => world[i],
                };
                Pose::from_isometry(&local)
            })
            .collect()
    }
}

/// The URDF's links breadth first from the root (the link no joint has as its child).
fn tree_order(robot: &urdf_rs::Robot) -> Vec<TreeLink> {
    let is_child = |name: &str| robot.joints.iter().any(|j| j.child.link == name);
    let root = robot
        .links
        .iter()
        .find(|l| !is_child(&l.name))
        .expect("a URDF has a root link");
    let mut links = vec![TreeLink {
        name: root.name.clone(),
        parent: None,
        moves: false,
    }];
    let mut queue = VecDeque::from([0]);
    while let Some(parent) = queue.pop_front() {
        let name = links[parent].name.clone();
        for joint in robot.joints.iter().filter(|j| j.parent.link == name) {
            links.push(TreeLink {
                name: joint.child.link.clone(),
                parent: Some(parent),
                moves: !matches!(joint.joint_type, urdf_rs::JointType::Fixed),
            });
            queue.push_back(links.len() - 1);
        }
    }
    links
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{links, ArmFrame, ArmKinematics};

    #[test]
    fn every_link_is_in_the_tree_once_after_its_parent() {
        let model = RobotModel::tidybot();
        let robot = PosedRobot::new(&model);
        let tree = robot.links();
        assert_eq!(tree.len(), model.urdf().links.len());
        assert_eq!(tree[0].name, links::ODOM);
        for (i, link) in tree.iter().enumerate().skip(1) {
            assert!(link.parent.unwrap() < i, "{} before its parent", link.name);
        }
        let moving: Vec<&str> = tree
            .iter()
            .filter(|l| l.moves)
            .map(|l| l.name.as_str())
            .collect();
        assert_eq!(moving.len(), 10, "{moving:?}");
    }

    #[test]
    fn the_local_poses_compose_to_the_arm_fk() {
        let model = RobotModel::tidybot();
        let robot = PosedRobot::new(&model);
        let q = [0.3, -0.5, 1.1, 1.9, -0.4, 0.8, -1.2];
        robot.set(&[0.7, -0.2, 2.5], &q);
        let local = robot.local_poses();
        let tree = robot.links();
        // Compose from base_link down to the tool, as a viewer walks the tree.
        let index = |name: &str| tree.iter().position(|l| l.name == name).unwrap();
        let (base, mut at) = (index(links::ARM_BASE), index(links::TOOL));
        let mut composed = k::nalgebra::Isometry3::identity();
        while at != base {
            composed = local[at].to_isometry() * composed;
            at = tree[at].parent.unwrap();
        }
        let fk = ArmKinematics::new(&model, ArmFrame::Tool).unwrap().fk(&q);
        let expected = fk.to_isometry();
        assert!((composed.translation.vector - expected.translation.vector).norm() < 1e-12);
        assert!(composed.rotation.angle_to(&expected.rotation) < 1e-12);
    }
}
