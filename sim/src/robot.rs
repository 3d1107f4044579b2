//! The robot as the hardware presents it: a holonomic base taking body-frame velocity commands, seven joints
//! tracking position targets, a gripper position 0 (open) .. 1 (closed). Every limit is enforced here, whatever
//! the command, so nothing upstream can drive the simulated robot outside what the real one can do.

use arm::joints::JointLimits;
use serde::{Deserialize, Serialize};

/// Base limits (stack.md section 3): x, y in m/s and m/s^2; theta in rad/s and rad/s^2.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BaseLimits {
    pub velocity: [f64; 3],
    pub acceleration: [f64; 3],
}

impl Default for BaseLimits {
    fn default() -> Self {
        Self {
            velocity: [0.5, 0.5, 1.57],
            acceleration: [0.5, 0.5, 1.57],
        }
    }
}

/// All limits of the simulated robot.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotLimits {
    pub base: BaseLimits,
    pub joints: JointLimits,
    /// Gripper speed in command units per second (the 2F-85 closes fully in about 0.7 s).
    pub gripper_speed: f64,
}

impl Default for RobotLimits {
    fn default() -> Self {
        Self {
            base: BaseLimits::default(),
            joints: JointLimits::gen3(),
            gripper_speed: 1.5,
        }
    }
}

/// What the drivers send each control tick.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LowLevelCommand {
    /// Base velocity in the base's own frame: forward, left (m/s), counter-clockwise (rad/s).
    pub base_velocity: [f64; 3],
    /// Joint position targets (radians).
    pub joint_targets: [f64; 7],
    /// Gripper target 0 (open) .. 1 (closed).
    pub gripper: f64,
}

impl LowLevelCommand {
    /// Stand still where `state` is.
    pub fn hold(state: &RobotState) -> Self {
        Self {
            base_velocity: [0.0; 3],
            joint_targets: state.joints,
            gripper: state.gripper_target,
        }
    }

    /// A command with a non-finite number is not applied at all (the robot holds instead).
    pub fn is_finite(&self) -> bool {
        self.base_velocity.iter().all(|v| v.is_finite())
            && self.joint_targets.iter().all(|v| v.is_finite())
            && self.gripper.is_finite()
    }
}

/// The robot's measured state.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RobotState {
    /// Base pose in the odometry frame: x, y (m), theta (rad, unwrapped).
    pub base_pose: [f64; 3],
    /// Base velocity in the base frame: forward, left, yaw rate.
    pub base_velocity: [f64; 3],
    pub joints: [f64; 7],
    pub joint_velocities: [f64; 7],
    /// Gripper position 0 (open) .. 1 (closed).
    pub gripper: f64,
    /// Where the gripper is going (the last commanded value).
    pub gripper_target: f64,
    /// A grasped object stops the fingers at this closure.
    pub gripper_stop: Option<f64>,
}

impl RobotState {
    pub fn at_home() -> Self {
        Self {
            base_pose: [0.0; 3],
            base_velocity: [0.0; 3],
            joints: arm::joints::HOME,
            joint_velocities: [0.0; 7],
            gripper: 0.0,
            gripper_target: 0.0,
            gripper_stop: None,
        }
    }

    /// Advances the robot by `dt` under `command`, within every limit. A non-finite command is ignored.
    pub fn step(&mut self, command: &LowLevelCommand, limits: &RobotLimits, dt: f64) {
        let command = if command.is_finite() {
            *command
        } else {
            LowLevelCommand {
                base_velocity: [0.0; 3],
                joint_targets: self.joints,
                gripper: self.gripper_target,
            }
        };
        self.step_base(&command.base_velocity, &limits.base, dt);
        self.step_joints(&command.joint_targets, &limits.joints, dt);
        self.step_gripper(command.gripper, limits.gripper_speed, dt);
    }

    fn step_base(&mut self, wanted: &[f64; 3], limits: &BaseLimits, dt: f64) {
        for (axis, v) in self.base_velocity.iter_mut().enumerate() {
            let target = wanted[axis].clamp(-limits.velocity[axis], limits.velocity[axis]);
            let dv = limits.acceleration[axis] * dt;
            *v += (target - *v).clamp(-dv, dv);
        }
        let [vx, vy, wz] = self.base_velocity;
        // Integrate at the middle of the turn so a constant twist draws the right arc to second order.
        let theta_mid = self.base_pose[2] + 0.5 * wz * dt;
        let (s, c) = theta_mid.sin_cos();
        self.base_pose[0] += (c * vx - s * vy) * dt;
        self.base_pose[1] += (s * vx + c * vy) * dt;
        self.base_pose[2] += wz * dt;
    }

    /// Each joint runs toward its target (see [`track_position`]); revolute joints stop at their limits.
    fn step_joints(&mut self, targets: &[f64; 7], limits: &JointLimits, dt: f64) {
        let targets = limits.clamp(targets);
        for (i, target) in targets.iter().enumerate() {
            let (q, v) = track_position(
                self.joints[i],
                self.joint_velocities[i],
                *target,
                limits.velocity[i],
                limits.acceleration[i],
                dt,
            );
            (self.joints[i], self.joint_velocities[i]) = match limits.position[i] {
                Some((lo, hi)) if q <= lo || q >= hi => (q.clamp(lo, hi), 0.0),
                _ => (q, v),
            };
        }
    }

    fn step_gripper(&mut self, target: f64, speed: f64, dt: f64) {
        self.gripper_target = target.clamp(0.0, 1.0);
        let limit = self.gripper_stop.unwrap_or(1.0);
        let goal = self.gripper_target.min(limit);
        let step = speed * dt;
        self.gripper = (self.gripper + (goal - self.gripper).clamp(-step, step)).clamp(0.0, 1.0);
    }
}

/// One step of a position-tracking axis: toward `target` at most at `v_max`, accelerating and braking within
/// `a_max` so it arrives without overshoot. Returns the new position and velocity.
fn track_position(q: f64, v: f64, target: f64, v_max: f64, a_max: f64, dt: f64) -> (f64, f64) {
    let error = target - q;
    // The fastest speed from which the axis can still stop at the target.
    let braking = (2.0 * a_max * error.abs()).sqrt();
    let wanted = error.signum() * v_max.min(braking).min(error.abs() / dt);
    let dv = a_max * dt;
    let v = (v + (wanted - v).clamp(-dv, dv)).clamp(-v_max, v_max);
    (q + v * dt, v)
}

/// Gap between the 2F-85 pads (metres) at a gripper position: 0.085 m open, closed at 1.
pub fn finger_gap(gripper: f64) -> f64 {
    0.085 * (1.0 - gripper.clamp(0.0, 1.0))
}

/// The gripper position at which the pads are `gap` apart.
pub fn gripper_for_gap(gap: f64) -> f64 {
    (1.0 - gap / 0.085).clamp(0.0, 1.0)
}
