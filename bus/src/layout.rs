//! The meaning of each element of the policy's observation state and action vectors (`policy.md`, stack.md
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
