//! The robot as the hardware presents it: a holonomic base taking body-frame velocity commands, seven joints
//! tracking position targets, a gripper position 0 (open) .. 1 (closed). Every limit is enforced here, whatever
//! the command, so nothing upstream can drive the simulated robot outside what the real one can do.

use arm::joints::JointLimits;
use serde::{Deserialize, Serialize};

/// Base limits (docs/spec/stack.md section 3): x, y in m/s and m/s^2; theta in rad/s and rad/s^2.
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
    /// Joint position targets (radians) for the end of the tick.
    pub joint_targets: [f64; 7],
    /// How fast the joint targets move (rad/s): a streamed trajectory's velocity (the arm daemon's trajectory
    /// generator), which the joint servos follow without lag, as a real servo loop does. Zero for a target to
    /// stop at (the in-process stand-in's, which jumps every policy step).
    #[serde(default)]
    pub joint_velocities: [f64; 7],
    /// Gripper target 0 (open) .. 1 (closed).
    pub gripper: f64,
}

impl LowLevelCommand {
    /// Stand still where `state` is.
    pub fn hold(state: &RobotState) -> Self {
        Self {
            base_velocity: [0.0; 3],
            joint_targets: state.joints,
            joint_velocities: [0.0; 7],
            gripper: state.gripper_target,
        }
    }

    /// A command with a non-finite number is not applied at all (the robot holds instead).
    pub fn is_finite(&self) -> bool {
        self.base_velocity.iter().all(|v| v.is_finite())
            && self.joint_targets.iter().all(|v| v.is_finite())
            && self.joint_velocities.iter().all(|v| v.is_finite())
            && self.gripper.is_finite()
    }

    /// The command as it stood `seconds` before the end of its tick: moving joint targets are that far back
    /// along their velocity (what the servos aim at in a physics step inside the tick).
    pub fn earlier_by(&self, seconds: f64) -> Self {
        let mut command = *self;
        for (target, v) in command.joint_targets.iter_mut().zip(&self.joint_velocities) {
            *target -= v * seconds;
        }
        command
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

    /// The base velocity in the odometry frame (what the base's driver reports): vx, vy (m/s), omega (rad/s).
    pub fn base_velocity_in_odom(&self) -> [f64; 3] {
        let (s, c) = self.base_pose[2].sin_cos();
        let [vx, vy, wz] = self.base_velocity;
        [c * vx - s * vy, s * vx + c * vy, wz]
    }

    /// Advances the robot by `dt` under `command`, within every limit. A non-finite command is ignored.
    pub fn step(&mut self, command: &LowLevelCommand, limits: &RobotLimits, dt: f64) {
        let command = if command.is_finite() {
            *command
        } else {
            LowLevelCommand {
                base_velocity: [0.0; 3],
                joint_targets: self.joints,
                joint_velocities: [0.0; 7],
                gripper: self.gripper_target,
            }
        };
        self.step_base(&command.base_velocity, &limits.base, dt);
        self.step_joints(
            &command.joint_targets,
            &command.joint_velocities,
            &limits.joints,
            dt,
        );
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
    fn step_joints(
        &mut self,
        targets: &[f64; 7],
        target_velocities: &[f64; 7],
        limits: &JointLimits,
        dt: f64,
    ) {
        let targets = limits.clamp(targets);
        for (i, target) in targets.iter().enumerate() {
            let (q, v) = track_position(
                self.joints[i],
                self.joint_velocities[i],
                *target,
                target_velocities[i],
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

/// The velocity of a stream of joint targets, one per control tick (the arm daemon's trajectory), from two
/// consecutive ones `gap_s` apart: their difference over the gap. Zero where they are not consecutive (more
/// than two ticks apart, out of order): a lone target is one to stop at.
pub fn stream_velocity(
    previous: &[f64; 7],
    next: &[f64; 7],
    gap_s: f64,
    control_dt: f64,
) -> [f64; 7] {
    if !(gap_s > 0.0 && gap_s <= 2.0 * control_dt + 1e-9) {
        return [0.0; 7];
    }
    std::array::from_fn(|i| (next[i] - previous[i]) / gap_s)
}

/// How much acceleration a joint servo following a streamed trajectory has, in units of the joint's
/// acceleration limit: the stream's own (its generator, the arm daemon's, keeps it within the limit) plus as
/// much again to close a tracking error. With only the stream's, an error the servo picks up while the stream
/// accelerates at the limit (the first tick of every move) could never be closed: it grew to 2 cm at the tool
/// over a demonstration. The limit is TidyBot++'s trajectory limit, which the motors exceed.
pub const STREAM_TRACKING_HEADROOM: f64 = 2.0;

/// One step of a position-tracking axis: toward `target` (where it should be at the end of the step, moving at
/// `target_velocity`) at most at `v_max`, braking within `a_max` so it arrives (a few milliradians past at
/// most: the braking curve is sampled once per step). A target standing still (the in-process stand-in's,
/// which jumps once per policy step) is approached on the braking curve, accelerating within `a_max`. A
/// moving one (the daemon's trajectory) is followed with its velocity fed forward, so a feasible trajectory is
/// tracked to within a few millimetres at the tool instead of trailing it by the braking distance v^2 / 2a
/// (3 cm at the arm's lifting speed); see [`STREAM_TRACKING_HEADROOM`].
/// Returns the new position and velocity.
fn track_position(
    q: f64,
    v: f64,
    target: f64,
    target_velocity: f64,
    v_max: f64,
    a_max: f64,
    dt: f64,
) -> (f64, f64) {
    // What moving with the target for this step would leave to close.
    let error = target - q - target_velocity * dt;
    // The fastest relative speed from which the axis can still come to rest on the target.
    let braking = (2.0 * a_max * error.abs()).sqrt();
    let wanted =
        (target_velocity + error.signum() * braking.min(error.abs() / dt)).clamp(-v_max, v_max);
    let dv = if target_velocity == 0.0 {
        a_max * dt
    } else {
        STREAM_TRACKING_HEADROOM * a_max * dt
    };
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

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 0.01;

    #[test]
    fn a_stream_velocity_needs_consecutive_targets() {
        let (a, b) = ([0.0; 7], [0.01; 7]);
        assert!((stream_velocity(&a, &b, DT, DT)[3] - 1.0).abs() < 1e-12);
        assert_eq!(stream_velocity(&a, &b, 0.0, DT), [0.0; 7]);
        assert_eq!(stream_velocity(&a, &b, -DT, DT), [0.0; 7]);
        assert_eq!(stream_velocity(&a, &b, 3.0 * DT, DT), [0.0; 7]);
    }

    /// A trajectory accelerating at the limit from rest, one target per tick: the servo fed its velocity keeps
    /// on it; the same targets without the velocity trail by the braking distance.
    #[test]
    fn a_streamed_trajectory_is_followed_and_a_bare_one_trailed() {
        let (v_max, a_max) = (1.4, 4.2);
        let stream = |t: f64| 0.5 * a_max * t * t;
        let run = |feed_forward: bool| {
            let (mut q, mut v) = (0.0, 0.0);
            let mut worst: f64 = 0.0;
            for k in 1..=30 {
                let (t0, t1) = ((k - 1) as f64 * DT, k as f64 * DT);
                let velocity = (stream(t1) - stream(t0)) / DT;
                let ff = if feed_forward { velocity } else { 0.0 };
                (q, v) = track_position(q, v, stream(t1), ff, v_max, a_max, DT);
                worst = worst.max((q - stream(t1)).abs());
            }
            worst
        };
        let (followed, trailed) = (run(true), run(false));
        assert!(followed < 2e-4, "fed forward: {followed} rad behind");
        assert!(trailed > 10.0 * followed, "bare: {trailed} rad behind");
    }

    /// The in-process stand-in's targets: one jump, then standing. Reached and held, at the physics step.
    #[test]
    fn a_standing_target_is_reached_and_held() {
        let h = crate::physics::PHYSICS_DT;
        let (mut q, mut v) = (0.0, 0.0);
        let mut peak: f64 = 0.0;
        for _ in 0..(2.0 / h) as usize {
            (q, v) = track_position(q, v, 0.3, 0.0, 1.4, 4.2, h);
            peak = peak.max(q);
        }
        assert!((q - 0.3).abs() < 1e-9 && v.abs() < 1e-9, "q {q} v {v}");
        // The braking curve is sampled once per step: a few milliradians past, then back.
        assert!(peak < 0.3 + 5e-3, "overshot to {peak}");
    }
}
