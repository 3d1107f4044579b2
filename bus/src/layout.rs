//! The meaning of each element of the policy's observation state and action vectors (`docs/spec/policy.md`, docs/spec/stack.md
//! section 6): shared by the policy, the executor and the dataset, so all three name them the same way.

/// `observation.state`, 11-D.
pub const STATE_NAMES: [&str; 11] = [
    "base_x",
    "base_y",
    "base_theta",
    "arm_pos_x",
    "arm_pos_y",
    "arm_pos_z",
    "arm_quat_x",
    "arm_quat_y",
    "arm_quat_z",
    "arm_quat_w",
    "gripper",
];

/// `action`, 13-D: base pose (odom), arm position (base_link), the first two rows of the arm rotation matrix,
/// gripper.
pub const ACTION_NAMES: [&str; 13] = [
    "base_x",
    "base_y",
    "base_theta",
    "arm_pos_x",
    "arm_pos_y",
    "arm_pos_z",
    "arm_rot_r11",
    "arm_rot_r12",
    "arm_rot_r13",
    "arm_rot_r21",
    "arm_rot_r22",
    "arm_rot_r23",
    "gripper",
];

/// The policy period (s): one observation frame and one action row per period (`docs/spec/stack.md` section 3). The
/// one place it is written; the executor, the policy server, the replay and the evaluation all read it.
pub const POLICY_DT: f64 = 0.1;

/// The control period (s) of the robot's loops as the simulator runs them by default: commands applied, state
/// published and the judge looking every 10 ms (100 Hz, `docs/spec/stack.md` section 3). The simulator's
/// `--control-hz` defaults to it; a base loop like TidyBot++'s runs at 250 Hz instead.
pub const CONTROL_DT: f64 = 0.01;

pub const STATE_DIM: usize = STATE_NAMES.len();
pub const ACTION_DIM: usize = ACTION_NAMES.len();

/// `observation.state` from the daemons' states: base pose in odom, tool pose in base_link, gripper.
pub fn observation_state(
    base: &crate::msg::tidybot_msgs::BaseState,
    arm: &crate::msg::tidybot_msgs::ArmState,
) -> [f64; STATE_DIM] {
    let p = arm.tool_pose.position;
    let q = arm.tool_pose.orientation;
    [
        base.pose[0],
        base.pose[1],
        base.pose[2],
        p.x,
        p.y,
        p.z,
        q.x,
        q.y,
        q.z,
        q.w,
        arm.gripper,
    ]
}

/// The parts of a 13-D action: what the base and arm daemons take. The one place that knows the action's
/// element order and rotation form, for the executor, the simulator's stand-in daemons and the recorders.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActionTargets {
    /// Base pose in odom: x, y (m), theta (rad).
    pub base: [f64; 3],
    /// Tool position in the arm's base_link (m).
    pub tool_position: [f64; 3],
    /// Tool orientation in the arm's base_link, quaternion x, y, z, w.
    pub tool_quaternion: [f64; 4],
    /// 0 open .. 1 closed.
    pub gripper: f64,
}

impl ActionTargets {
    /// The action vector, the rotation as the first two rows of its matrix.
    pub fn to_action(&self) -> [f32; ACTION_DIM] {
        let r6 = crate::rotation::quaternion_to_rotation_6d(self.tool_quaternion);
        let (b, p) = (self.base, self.tool_position);
        [
            b[0],
            b[1],
            b[2],
            p[0],
            p[1],
            p[2],
            r6[0],
            r6[1],
            r6[2],
            r6[3],
            r6[4],
            r6[5],
            self.gripper,
        ]
        .map(|v| v as f32)
    }

    /// The daemons' commands for these targets: a base pose in odom and a tool pose in base_link, sent as
    /// controller `source` (the gripper clamped to 0..1).
    pub fn commands(
        &self,
        source: &str,
    ) -> (
        crate::msg::tidybot_msgs::BaseCommand,
        crate::msg::tidybot_msgs::ArmCommand,
    ) {
        use crate::msg::tidybot_msgs::{ArmCommand, BaseCommand};
        (
            BaseCommand {
                mode: BaseCommand::MODE_POSE,
                source: source.into(),
                target: self.base,
                ..Default::default()
            },
            ArmCommand {
                mode: ArmCommand::MODE_TOOL_POSE,
                source: source.into(),
                tool_pose: crate::msg::geometry_msgs::Pose::new(
                    self.tool_position,
                    self.tool_quaternion,
                ),
                gripper: self.gripper.clamp(0.0, 1.0),
                ..Default::default()
            },
        )
    }

    /// The targets an action vector stands for (the rotation rows are re-orthonormalised).
    pub fn from_action(action: &[f32; ACTION_DIM]) -> Self {
        let a = action.map(f64::from);
        Self {
            base: [a[0], a[1], a[2]],
            tool_position: [a[3], a[4], a[5]],
            tool_quaternion: crate::rotation::rotation_6d_to_quaternion(&[
                a[6], a[7], a[8], a[9], a[10], a[11],
            ]),
            gripper: a[12],
        }
    }
}

/// `(1 - weight) * from + weight * to` element by element, the base heading along the shorter way round
/// (the rotation rows are re-orthonormalised when the action becomes targets).
pub fn blend_actions(
    from: &[f32; ACTION_DIM],
    to: &[f32; ACTION_DIM],
    weight: f32,
) -> [f32; ACTION_DIM] {
    let mut out = [0.0; ACTION_DIM];
    for (i, o) in out.iter_mut().enumerate() {
        let delta = if i == BASE_THETA {
            let d = f64::from(to[i] - from[i]);
            (d + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) as f32
                - std::f32::consts::PI
        } else {
            to[i] - from[i]
        };
        *o = from[i] + weight * delta;
    }
    out
}

/// Index of the base heading in the action.
const BASE_THETA: usize = 2;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blending_goes_the_short_way_round_and_hits_both_ends() {
        let mut a = [0.0f32; ACTION_DIM];
        let mut b = [1.0f32; ACTION_DIM];
        a[BASE_THETA] = 3.0;
        b[BASE_THETA] = -3.0;
        let mid = blend_actions(&a, &b, 0.5);
        assert!((mid[0] - 0.5).abs() < 1e-6);
        // 3 -> -3 rad is 0.28 rad across +-pi, not 6 rad back through 0.
        assert!(mid[BASE_THETA].abs() > 3.1, "{}", mid[BASE_THETA]);
        assert_eq!(blend_actions(&a, &b, 0.0), a);
        let end = blend_actions(&a, &b, 1.0);
        assert!((end[BASE_THETA] - (3.0 + 0.283_185)).abs() < 1e-3);
    }

    #[test]
    fn an_action_round_trips_through_its_targets() {
        let half = std::f64::consts::FRAC_1_SQRT_2;
        let targets = ActionTargets {
            base: [0.5, -0.2, 1.0],
            tool_position: [0.4, 0.1, 0.3],
            tool_quaternion: [0.0, half, 0.0, half],
            gripper: 0.7,
        };
        let action = targets.to_action();
        // A quarter turn about y: the matrix's first row is (0, 0, 1).
        assert!((action[6] - 0.0).abs() < 1e-6 && (action[8] - 1.0).abs() < 1e-6);
        let back = ActionTargets::from_action(&action);
        for (a, b) in back
            .tool_quaternion
            .iter()
            .chain(&back.base)
            .zip(targets.tool_quaternion.iter().chain(&targets.base))
        {
            assert!((a - b).abs() < 1e-6, "{back:?} vs {targets:?}");
        }
        assert!((back.gripper - 0.7).abs() < 1e-6);
    }
}
