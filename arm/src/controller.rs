//! The arm controller without I/O: checks commands (tool poses through IK, or joints), runs the joint-space
//! trajectory generator toward the goal, and stops and holds when told to.

use bus::msg::tidybot_msgs::{ArmCommand, ArmState};
use motion::{Limits, MotionState, Otg};
use urdf::Pose;

use crate::driver::ArmFeedback;
use crate::ik::IkSolver;
use crate::joints::JointLimits;

/// Height of the shoulder (joint 2 axis) above the arm's base_link (docs/spec/robot.md section 5).
const SHOULDER_Z: f64 = 0.28481;

#[derive(Debug, Clone, PartialEq)]
pub struct ArmConfig {
    /// Control period (s): one step per driver report.
    pub dt: f64,
    /// Tool targets farther than this from the shoulder are out of reach (m): the 2F-85 TCP reaches 1.023.
    pub reach_m: f64,
    /// Tool targets below this height in base_link are refused (m): the floor is 0.335 below the mount.
    pub min_z_m: f64,
    /// A tool target farther than this from the current tool pose is refused (m).
    pub max_tool_step_m: f64,
    /// A joint target farther than this from the current joints is refused (rad).
    pub max_joint_step_rad: f64,
    pub command_timeout_s: f64,
    /// Lock-stepped with the simulator: a command takes effect at the first driver report stamped after it
    /// (`bus::lockstep::DeferredCommands`).
    pub lockstep: bool,
    /// Where the e-stop latch is also kept on disk (`--estop-file`), so it outlives a restart of every
    /// process at once.
    pub estop_file: Option<std::path::PathBuf>,
}

impl Default for ArmConfig {
    fn default() -> Self {
        Self {
            dt: 0.01,
            reach_m: 1.0,
            min_z_m: -0.30,
            max_tool_step_m: 0.5,
            max_joint_step_rad: 1.6,
            command_timeout_s: safety::COMMAND_TIMEOUT_S,
            lockstep: false,
            estop_file: None,
        }
    }
}

/// A refused command: a machine-readable code and a sentence. `Accepted` with a note is a command carried out
/// as far as it can be (an unreachable target approached as closely as possible, a joint target clamped).
#[derive(Debug, Clone, PartialEq)]
pub struct Note {
    pub code: &'static str,
    pub message: String,
}

fn note(code: &'static str, message: impl Into<String>) -> Note {
    Note {
        code,
        message: message.into(),
    }
}

/// The goal a checked command stands for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmGoal {
    pub joints: [f64; 7],
    pub gripper: f64,
}

pub struct ArmController {
    config: ArmConfig,
    limits: JointLimits,
    ik: IkSolver,
    otg: Otg<7>,
    goal: Option<ArmGoal>,
    gripper: f64,
    measured: Option<ArmFeedback>,
    mode: u8,
}

impl ArmController {
    pub fn new(config: ArmConfig) -> Self {
        let ik = IkSolver::gen3();
        let limits = ik.limits().clone();
        let otg_limits = Limits {
            velocity: limits.velocity,
            acceleration: limits.acceleration,
        };
        Self {
            otg: Otg::new(otg_limits, config.dt, crate::joints::HOME).independent_axes(),
            config,
            limits,
            ik,
            goal: None,
            gripper: 0.0,
            measured: None,
            mode: ArmState::MODE_IDLE,
        }
    }

    /// Forgets the goal and the trajectory: the next report is where the arm starts from (a new episode,
    /// whose scene may have moved the arm).
    pub fn reset(&mut self) {
        self.goal = None;
        self.measured = None;
        self.mode = ArmState::MODE_IDLE;
    }

    pub fn goal(&self) -> Option<ArmGoal> {
        self.goal
    }

    pub fn mode(&self) -> u8 {
        self.mode
    }

    pub fn measured(&self) -> Option<&ArmFeedback> {
        self.measured.as_ref()
    }

    /// The tool pose at the measured joints (base_link).
    pub fn measured_tool(&self) -> Option<Pose> {
        self.measured.map(|m| self.ik.fk(&m.joints))
    }

    pub fn observe(&mut self, feedback: &ArmFeedback) {
        if self.measured.is_none() {
            // Start where the arm is, gripper included.
            self.otg.reset(MotionState {
                position: feedback.joints,
                velocity: feedback.velocities,
                acceleration: [0.0; 7],
            });
            self.gripper = feedback.gripper;
        }
        self.measured = Some(*feedback);
    }

    /// The joints the next goal starts from: the current goal's (so consecutive targets chain smoothly), else
    /// the measured ones.
    fn reference_joints(&self) -> [f64; 7] {
        self.goal
            .map(|g| g.joints)
            .or(self.measured.map(|m| m.joints))
            .unwrap_or(self.otg.state().position)
    }

    /// Checks a command; the goal it stands for, plus a note when it is carried out only in part.
    pub fn check(&self, cmd: &ArmCommand) -> Result<(ArmGoal, Option<Note>), Note> {
        let p = &cmd.tool_pose.position;
        let q = &cmd.tool_pose.orientation;
        let numbers = [p.x, p.y, p.z, q.x, q.y, q.z, q.w, cmd.gripper];
        let finite = match cmd.mode {
            ArmCommand::MODE_TOOL_POSE => numbers.iter().all(|v| v.is_finite()),
            ArmCommand::MODE_JOINTS => {
                cmd.joints.iter().all(|v| v.is_finite()) && cmd.gripper.is_finite()
            }
            other => {
                return Err(note(
                    "bad_mode",
                    format!("unknown arm command mode {other}"),
                ))
            }
        };
        if !finite {
            return Err(note(
                "non_finite",
                "arm command with a NaN or infinite value",
            ));
        }
        let gripper = cmd.gripper.clamp(0.0, 1.0);
        let reference = self.reference_joints();
        if cmd.mode == ArmCommand::MODE_JOINTS {
            let clamped = self
                .limits
                .clamp(&self.limits.unwrap_near(&cmd.joints, &reference));
            let step = (0..7)
                .map(|i| (clamped[i] - reference[i]).abs())
                .fold(0.0, f64::max);
            if step > self.config.max_joint_step_rad {
                return Err(note(
                    "step_too_large",
                    format!(
                        "a joint target is {step:.2} rad away (at most {})",
                        self.config.max_joint_step_rad
                    ),
                ));
            }
            let was_clamped = clamped != self.limits.unwrap_near(&cmd.joints, &reference);
            let remark = was_clamped.then(|| {
                note(
                    "clamped_to_limits",
                    "joint target clamped to the joint limits",
                )
            });
            return Ok((
                ArmGoal {
                    joints: clamped,
                    gripper,
                },
                remark,
            ));
        }
        let norm = (q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w).sqrt();
        if (norm - 1.0).abs() > 0.01 {
            return Err(note(
                "bad_quaternion",
                format!("tool orientation has norm {norm:.3}, not 1"),
            ));
        }
        let target = Pose {
            position: [p.x, p.y, p.z],
            quaternion: [q.x / norm, q.y / norm, q.z / norm, q.w / norm],
        };
        let from_shoulder = (p.x * p.x + p.y * p.y + (p.z - SHOULDER_Z).powi(2)).sqrt();
        if from_shoulder > self.config.reach_m || p.z < self.config.min_z_m {
            return Err(note(
                "outside_workspace",
                format!(
                    "tool target ({:.2}, {:.2}, {:.2}) is {from_shoulder:.2} m from the shoulder (reach {} m, lowest z {} m)",
                    p.x, p.y, p.z, self.config.reach_m, self.config.min_z_m
                ),
            ));
        }
        let current = self.ik.fk(&reference);
        let step = current.distance_to(&target);
        if step > self.config.max_tool_step_m {
            return Err(note(
                "step_too_large",
                format!(
                    "tool target is {step:.2} m away (at most {} m)",
                    self.config.max_tool_step_m
                ),
            ));
        }
        let solution = self.ik.solve(&target, &reference);
        let remark = (!solution.converged).then(|| {
            note(
                "unreachable",
                format!(
                    "moving as close as possible: {:.1} mm and {:.2} deg off",
                    solution.position_error_m * 1e3,
                    solution.rotation_error_deg
                ),
            )
        });
        Ok((
            ArmGoal {
                joints: solution.joints,
                gripper,
            },
            remark,
        ))
    }

    /// The goal to track from the next step on; its gripper value too is applied only by a step that
    /// tracks it (a stopped arm keeps its gripper where it was: an e-stop freezes the hand as well).
    pub fn set_goal(&mut self, goal: ArmGoal) {
        self.goal = Some(goal);
    }

    /// One control period; `stop` is the mode to report while stopping (e-stop or holding), if the arm must
    /// stop. Returns joint position targets and the gripper target for the driver.
    pub fn step(&mut self, stop: Option<u8>) -> ([f64; 7], f64) {
        let result = match (stop, self.goal) {
            (Some(mode), _) => {
                self.goal = None;
                self.mode = mode;
                self.otg.step_to_velocity(&[0.0; 7])
            }
            (None, None) => {
                self.mode = ArmState::MODE_HOLDING;
                self.otg.step_to_velocity(&[0.0; 7])
            }
            (None, Some(goal)) => {
                self.mode = ArmState::MODE_TRACKING;
                self.gripper = goal.gripper;
                self.otg.step_to_position(&goal.joints)
            }
        };
        let joints = match result {
            Ok((state, _)) => state.position,
            // Cannot happen with checked, finite goals; hold where the arm is rather than guess.
            Err(_) => {
                let here = self
                    .measured
                    .map(|m| m.joints)
                    .unwrap_or(self.otg.state().position);
                self.otg.reset(MotionState::at_rest(here));
                here
            }
        };
        (joints, self.gripper)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn feedback(gripper: f64) -> ArmFeedback {
        ArmFeedback {
            stamp: bus::Time::ZERO,
            joints: crate::joints::HOME,
            velocities: [0.0; 7],
            gripper,
        }
    }

    #[test]
    fn a_stopped_arm_keeps_its_gripper_where_it_was() {
        let mut arm = ArmController::new(ArmConfig::default());
        arm.observe(&feedback(0.2));
        let closed = ArmGoal {
            joints: crate::joints::HOME,
            gripper: 1.0,
        };
        // A command accepted while the e-stop is engaged: the hand does not close.
        arm.set_goal(closed);
        let (_, gripper) = arm.step(Some(ArmState::MODE_ESTOP));
        assert_eq!(gripper, 0.2);
        // Tracking again (after a reset and a new goal), it does.
        arm.set_goal(closed);
        assert_eq!(arm.step(None).1, 1.0);
    }
}
