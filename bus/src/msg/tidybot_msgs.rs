//! `tidybot_msgs`: the project's own messages (definitions in `bus/msg/tidybot_msgs/msg/`).

use serde::{Deserialize, Serialize};

use super::diagnostic_msgs::KeyValue;
use super::geometry_msgs::Pose;
use super::{impl_message, Header};

/// Base state at the control rate: pose, velocity and what the controller is doing.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct BaseState {
    pub header: Header,
    /// x [m], y [m], theta [rad] in `odom`.
    pub pose: [f64; 3],
    /// vx, vy [m/s] in `odom`, omega [rad/s].
    pub velocity: [f64; 3],
    /// The pose target being tracked (equal to `pose` when holding).
    pub target: [f64; 3],
    /// Seconds since the last accepted command.
    pub command_age_s: f64,
    pub mode: u8,
}

impl BaseState {
    pub const MODE_IDLE: u8 = 0;
    pub const MODE_POSE: u8 = 1;
    pub const MODE_VELOCITY: u8 = 2;
    pub const MODE_BRAKING: u8 = 3;
    pub const MODE_ESTOP: u8 = 4;
}
impl_message!(BaseState, "tidybot_msgs/msg/BaseState");

/// A command to the base daemon from the controller that holds control.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct BaseCommand {
    pub header: Header,
    pub mode: u8,
    /// Who sends it (`teleop`, `policy`, `expert`, `replay`); commands from anyone but the controller in
    /// charge are ignored and counted.
    pub source: String,
    /// MODE_POSE: x [m], y [m], theta [rad] in `odom`. MODE_VELOCITY: vx, vy [m/s], omega [rad/s] in the base
    /// frame.
    pub target: [f64; 3],
}

impl BaseCommand {
    pub const MODE_POSE: u8 = 0;
    pub const MODE_VELOCITY: u8 = 1;
}
impl_message!(BaseCommand, "tidybot_msgs/msg/BaseCommand");

/// Arm state at the control rate.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ArmState {
    pub header: Header,
    /// joint_1 .. joint_7 [rad].
    pub position: [f64; 7],
    /// [rad/s].
    pub velocity: [f64; 7],
    /// 2F-85 `tool_frame` in the arm's `base_link`.
    pub tool_pose: Pose,
    /// 0 open .. 1 closed.
    pub gripper: f64,
    pub command_age_s: f64,
    pub mode: u8,
}

impl ArmState {
    pub const MODE_IDLE: u8 = 0;
    pub const MODE_TRACKING: u8 = 1;
    pub const MODE_HOLDING: u8 = 2;
    pub const MODE_ESTOP: u8 = 3;
}
impl_message!(ArmState, "tidybot_msgs/msg/ArmState");

/// A command to the arm daemon.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ArmCommand {
    pub header: Header,
    pub mode: u8,
    pub source: String,
    /// MODE_TOOL_POSE: `tool_frame` target in the arm's `base_link`.
    pub tool_pose: Pose,
    /// MODE_JOINTS: joint targets [rad].
    pub joints: [f64; 7],
    /// 0 open .. 1 closed.
    pub gripper: f64,
}

impl ArmCommand {
    pub const MODE_TOOL_POSE: u8 = 0;
    pub const MODE_JOINTS: u8 = 1;
}
impl_message!(ArmCommand, "tidybot_msgs/msg/ArmCommand");

/// One chunk of actions from the policy. Action k is due at
/// `header.stamp + (k - (n_obs_steps - 1)) * dt` on the robot clock (docs/spec/stack.md section 4).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ActionChunk {
    /// `stamp`: the newest observation the policy used.
    pub header: Header,
    pub n_obs_steps: u32,
    pub dt: f64,
    /// Rows (16).
    pub horizon: u32,
    /// Columns (13, layout in [`crate::layout::ACTION_NAMES`]).
    pub action_dim: u32,
    /// Row-major `horizon x action_dim`, unnormalised.
    pub actions: Vec<f32>,
    pub inference_latency_s: f64,
    pub model_id: String,
}

impl ActionChunk {
    /// Action `k` (a row).
    pub fn action(&self, k: usize) -> Option<&[f32]> {
        let d = self.action_dim as usize;
        self.actions.get(k * d..(k + 1) * d)
    }
}

fn validate_chunk(c: &ActionChunk) -> Result<(), String> {
    let expected = c.horizon as u64 * c.action_dim as u64;
    if c.actions.len() as u64 != expected {
        return Err(format!(
            "{} action values for horizon {} x action_dim {}",
            c.actions.len(),
            c.horizon,
            c.action_dim
        ));
    }
    if c.n_obs_steps == 0 {
        return Err("n_obs_steps must be at least 1".into());
    }
    Ok(())
}
impl_message!(ActionChunk, "tidybot_msgs/msg/ActionChunk", validate_chunk);

/// Episode control: start, end, reset, hand-over of control.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct EpisodeEvent {
    pub header: Header,
    pub kind: u8,
    pub episode_index: u32,
    pub task: String,
    pub seed: u64,
    /// The controller in charge after this event (`teleop`, `policy`, `expert`, `replay`, `none`).
    pub controller: String,
    /// For END: whether the task succeeded.
    pub success: bool,
    pub detail: String,
}

impl EpisodeEvent {
    pub const START: u8 = 0;
    pub const END: u8 = 1;
    pub const RESET: u8 = 2;
    pub const HANDOVER: u8 = 3;
}
impl_message!(EpisodeEvent, "tidybot_msgs/msg/EpisodeEvent");

/// Emergency stop, latched by every daemon until an explicit reset (`engaged = false`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct EStop {
    pub header: Header,
    pub engaged: bool,
    pub source: String,
    pub reason: String,
}
impl_message!(EStop, "tidybot_msgs/msg/EStop");

/// A node's report: why a command was rejected, a watchdog firing, counters.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Status {
    pub header: Header,
    pub level: u8,
    pub node: String,
    /// Machine-readable reason, e.g. `nan_target`, `watchdog`, `not_controller`.
    pub code: String,
    pub message: String,
    pub values: Vec<KeyValue>,
}

impl Status {
    pub const OK: u8 = 0;
    pub const WARN: u8 = 1;
    pub const ERROR: u8 = 2;
}
impl_message!(Status, "tidybot_msgs/msg/Status");

/// Request of `<robot>/sim/reset`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct SimReset {
    pub header: Header,
    /// `cube_to_bin` or `lift_cube`.
    pub task: String,
    pub seed: u64,
}
impl_message!(SimReset, "tidybot_msgs/msg/SimReset");

/// The simulator's judgement of the current episode (reply of `sim/reset` and `sim/judge`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct SimEpisode {
    pub header: Header,
    pub task: String,
    pub seed: u64,
    pub success: bool,
    pub timed_out: bool,
    pub elapsed_s: f64,
    /// -1 when the task is not done (yet).
    pub success_time_s: f64,
    pub base_distance_m: f64,
    pub max_cube_lift_m: f64,
    pub grasps: u32,
    pub releases: u32,
    pub cube_position: [f64; 3],
}
impl_message!(SimEpisode, "tidybot_msgs/msg/SimEpisode");

/// One tick of the simulated clock.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct SimTick {
    pub header: Header,
    pub tick: u64,
    pub dt: f64,
    pub lockstep: bool,
    pub episode: u32,
}
impl_message!(SimTick, "tidybot_msgs/msg/SimTick");

/// A lock-stepped node's answer to a tick (`SimAck.msg`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct SimAck {
    pub header: Header,
    pub node: String,
    pub tick: u64,
}
impl_message!(SimAck, "tidybot_msgs/msg/SimAck");
