//! Example messages of every type, with non-default values in every field so a field that is dropped,
//! reordered or misaligned shows up.
#![allow(dead_code)]
// Joint values as a robot reports them (3.14 is not meant to be pi).
#![allow(clippy::approx_constant)]

use bus::msg::diagnostic_msgs::KeyValue;
use bus::msg::geometry_msgs::{Pose, PoseStamped};
use bus::msg::sensor_msgs::{Image, JointState};
use bus::msg::tidybot_msgs::*;
use bus::msg::Header;
use bus::Time;

pub fn header(frame: &str) -> Header {
    Header::new(
        Time {
            sec: 1_765_500_000,
            nanosec: 123_456_789,
        },
        frame,
    )
}

/// An 84x84 RGB image with a gradient, so byte order errors are visible.
pub fn image() -> Image {
    let (w, h) = (84u32, 84u32);
    let data = (0..w * h * 3).map(|i| (i * 7 % 251) as u8).collect();
    Image::rgb8(header("wrist_camera_link"), w, h, data)
}

pub fn joint_state() -> JointState {
    JointState {
        header: header("base_link"),
        name: (1..=7).map(|i| format!("joint_{i}")).collect(),
        position: vec![0.0, 0.26, 3.14, -2.27, 0.0, 0.96, 1.57],
        velocity: vec![0.1, -0.2, 0.3, -0.4, 0.5, -0.6, 0.7],
        effort: vec![],
    }
}

pub fn pose_stamped() -> PoseStamped {
    PoseStamped {
        header: header("base_link"),
        pose: Pose::new([0.5, -0.1, 0.3], [0.5, 0.5, 0.5, 0.5]),
    }
}

pub fn base_state() -> BaseState {
    BaseState {
        header: header("odom"),
        pose: [1.0, -2.0, 0.5],
        velocity: [0.1, 0.2, -0.3],
        target: [1.5, -2.5, 0.0],
        command_age_s: 0.012,
        mode: BaseState::MODE_POSE,
    }
}

pub fn base_command() -> BaseCommand {
    BaseCommand {
        header: header("odom"),
        mode: BaseCommand::MODE_VELOCITY,
        source: "teleop".into(),
        target: [0.25, -0.1, 0.5],
    }
}

pub fn arm_state() -> ArmState {
    ArmState {
        header: header("base_link"),
        position: [0.0, 0.26, 3.14, -2.27, 0.0, 0.96, 1.57],
        velocity: [0.01, 0.02, 0.03, 0.04, 0.05, 0.06, 0.07],
        tool_pose: Pose::new([0.576, 0.002, 0.434], [0.5, 0.5, 0.5, 0.5]),
        gripper: 0.25,
        command_age_s: 0.05,
        mode: ArmState::MODE_TRACKING,
    }
}

pub fn arm_command() -> ArmCommand {
    ArmCommand {
        header: header("base_link"),
        mode: ArmCommand::MODE_TOOL_POSE,
        source: "policy".into(),
        tool_pose: Pose::new([0.45, 0.05, 0.2], [0.0, 1.0, 0.0, 0.0]),
        joints: [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7],
        gripper: 1.0,
    }
}

pub fn action_chunk() -> ActionChunk {
    ActionChunk {
        header: header("odom"),
        n_obs_steps: 2,
        dt: 0.1,
        horizon: 16,
        action_dim: 13,
        actions: (0..16 * 13).map(|i| i as f32 * 0.01 - 1.0).collect(),
        inference_latency_s: 0.0042,
        model_id: "cp-lite-test".into(),
    }
}

pub fn episode_event() -> EpisodeEvent {
    EpisodeEvent {
        header: header(""),
        kind: EpisodeEvent::END,
        episode_index: 7,
        task: "cube_to_bin".into(),
        seed: 1_000_000_007,
        controller: "policy".into(),
        success: true,
        detail: "cube in bin".into(),
    }
}

pub fn estop() -> EStop {
    EStop {
        header: header(""),
        engaged: true,
        source: "operator".into(),
        reason: "button".into(),
    }
}

pub fn status() -> Status {
    Status {
        header: header(""),
        level: Status::WARN,
        node: "arm".into(),
        code: "nan_target".into(),
        message: "rejected an arm command with a NaN position".into(),
        values: vec![
            KeyValue::new("rejected", 3),
            KeyValue::new("source", "policy"),
        ],
    }
}

pub fn sim_reset() -> SimReset {
    SimReset {
        header: header("sim"),
        task: "cube_to_bin".into(),
        seed: u64::MAX - 3,
    }
}

pub fn sim_episode() -> SimEpisode {
    SimEpisode {
        header: header("odom"),
        task: "lift_cube".into(),
        seed: 42,
        success: true,
        timed_out: false,
        elapsed_s: 4.8,
        success_time_s: 4.75,
        base_distance_m: 0.08,
        max_cube_lift_m: 0.101,
        grasps: 1,
        releases: 0,
        cube_position: [0.6, -0.01, 0.126],
    }
}

pub fn sim_tick() -> SimTick {
    SimTick {
        header: header("sim"),
        tick: 1234,
        dt: 0.01,
        lockstep: true,
        episode: 3,
    }
}

pub fn sim_ack() -> SimAck {
    SimAck {
        header: header("sim"),
        node: "executor".into(),
        tick: 1234,
    }
}

/// Applies `$f` to one example of every top-level message type: `$f!(TypeName, value)`.
#[macro_export]
macro_rules! for_each_example {
    ($f:ident) => {
        $f!(Image, common::image());
        $f!(JointState, common::joint_state());
        $f!(PoseStamped, common::pose_stamped());
        $f!(BaseState, common::base_state());
        $f!(BaseCommand, common::base_command());
        $f!(ArmState, common::arm_state());
        $f!(ArmCommand, common::arm_command());
        $f!(ActionChunk, common::action_chunk());
        $f!(EpisodeEvent, common::episode_event());
        $f!(EStop, common::estop());
        $f!(Status, common::status());
        $f!(SimReset, common::sim_reset());
        $f!(SimEpisode, common::sim_episode());
        $f!(SimTick, common::sim_tick());
        $f!(SimAck, common::sim_ack());
    };
}

/// Two nodes on real Zenoh sessions over loopback: `a` listens on a free port, `b` connects to it. Plain
/// TCP (`--insecure`): these tests are about the bus's own mechanics; `tests/tls.rs` about its security.
pub fn node_pair(name_a: &str, name_b: &str) -> (bus::Node, bus::Node) {
    let port = bus::session::free_loopback_port().unwrap();
    let a = bus::Node::open(name_a, &bus::SessionConfig::listening_on(port).insecure()).unwrap();
    let b = bus::Node::open(name_b, &bus::SessionConfig::connecting_to(port).insecure()).unwrap();
    (a, b)
}

/// Blocks until `watcher` sees `node`'s liveliness token. A node declares its token after its subscribers, and
/// Zenoh delivers declarations in order, so once the token is seen the subscribers are routable.
pub fn wait_until_alive(watcher: &bus::Node, node: &str) {
    let watch = watcher.watch_alive().unwrap();
    assert!(
        watch.wait_for(node, true, std::time::Duration::from_secs(10)),
        "{node} never appeared"
    );
}
