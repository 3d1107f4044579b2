//! The in-process stand-in for the base and arm daemons: teleop-level targets (base pose in odom, tool pose in
//! the arm's base_link, gripper) turned into the low-level commands the hardware takes. The expert and tests
//! drive the simulator through it; over the bus the daemons of the `base` and `arm` crates do this job.

use arm::IkSolver;
use bus::layout::ActionTargets;
use urdf::Pose;

use crate::robot::{BaseLimits, LowLevelCommand, RobotState};
use crate::world::CONTROL_DT;

/// What a teleoperator (or the policy, one action at a time) asks for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TeleopCommand {
    /// Base target pose in the odometry frame: x, y (m), theta (rad).
    pub base_target: [f64; 3],
    /// Tool-frame target in the arm's base_link.
    pub arm_target: Pose,
    /// 0 open .. 1 closed.
    pub gripper: f64,
}

impl TeleopCommand {
    /// The 13-D action vector (`bus::layout::ACTION_NAMES`).
    pub fn to_action(&self) -> [f32; 13] {
        ActionTargets {
            base: self.base_target,
            tool_position: self.arm_target.position,
            tool_quaternion: self.arm_target.quaternion,
            gripper: self.gripper,
        }
        .to_action()
    }

    /// The command an action vector stands for (the rotation rows are re-orthonormalised).
    pub fn from_action(a: &[f32; 13]) -> Self {
        let t = ActionTargets::from_action(a);
        Self {
            base_target: t.base,
            arm_target: Pose {
                position: t.tool_position,
                quaternion: t.tool_quaternion,
            },
            gripper: t.gripper,
        }
    }
}

pub struct InProcessStack {
    ik: IkSolver,
    /// The simulated base's limits, as the pose law takes them.
    base_limits: motion::Limits<3>,
    /// The last IK answer and its target, reused while the target does not move.
    last: Option<(Pose, [f64; 7])>,
}

impl Default for InProcessStack {
    fn default() -> Self {
        Self::new()
    }
}

impl InProcessStack {
    pub fn new() -> Self {
        Self {
            ik: IkSolver::gen3(),
            base_limits: {
                let l = BaseLimits::default();
                motion::Limits {
                    velocity: l.velocity,
                    acceleration: l.acceleration,
                }
            },
            last: None,
        }
    }

    pub fn ik(&self) -> &IkSolver {
        &self.ik
    }

    /// The command that holds the robot where it is.
    pub fn holding(&self, state: &RobotState) -> TeleopCommand {
        TeleopCommand {
            base_target: state.base_pose,
            arm_target: self.ik.fk(&state.joints),
            gripper: state.gripper,
        }
    }

    /// The low-level command for this control tick.
    pub fn command(&mut self, state: &RobotState, target: &TeleopCommand) -> LowLevelCommand {
        LowLevelCommand {
            base_velocity: self.base_velocity(state, &target.base_target),
            joint_targets: self.joint_targets(state, &target.arm_target),
            // Targets that jump once per policy step and then stand: the servos' braking curve does the rest.
            joint_velocities: [0.0; 7],
            gripper: target.gripper.clamp(0.0, 1.0),
        }
    }

    /// The base daemon's pose law (`motion::approach_twist`), from the true pose.
    fn base_velocity(&self, state: &RobotState, target: &[f64; 3]) -> [f64; 3] {
        motion::approach_twist(&state.base_pose, target, &self.base_limits)
    }

    fn joint_targets(&mut self, state: &RobotState, target: &Pose) -> [f64; 7] {
        if let Some((last_target, joints)) = &self.last {
            if last_target == target {
                return *joints;
            }
        }
        let seed = self.last.map(|(_, q)| q).unwrap_or(state.joints);
        let solution = self.ik.solve(target, &seed);
        self.last = Some((*target, solution.joints));
        solution.joints
    }
}

/// Control ticks per teleop/policy step (10 Hz commands over a 100 Hz control loop).
pub const TICKS_PER_STEP: usize = (0.1 / CONTROL_DT + 0.5) as usize;
