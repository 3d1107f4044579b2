//! The policy server over a real Zenoh session pair on loopback: a "robot" peer publishes both cameras and
//! the base/arm state; the server publishes a chunk stamped with the observation it used, replans every
//! n_action_steps frames, answers `policy/info`, and reports malformed or stale inputs instead of using them.

mod common;

use std::time::{Duration, Instant};

use bus::msg::sensor_msgs::{encodings, Image};
use bus::msg::tidybot_msgs::{ActionChunk, ArmState, BaseState, Status};
use bus::scratch_pki::ScratchPki;
use bus::session::{free_loopback_port, SessionConfig};
use bus::time::Time;
use bus::{Camera, Clock, Delivery, Node, Qos};
use candle_core::{DType, Device};
use policy::checkpoint::NetworkKind;
use policy::config::PolicyConfig;
use policy::serve::{PolicyServer, ServeOptions};

struct Robot {
    node: Node,
    cameras: Vec<bus::Publisher<Image>>,
    base: bus::Publisher<BaseState>,
    arm: bus::Publisher<ArmState>,
}

impl Robot {
    fn new(session: &SessionConfig) -> Self {
        let node = Node::open("sim", session).unwrap();
        let keys = node.keys().clone();
        Self {
            cameras: Camera::ALL
                .iter()
                .map(|&c| node.publisher(&keys.camera_image(c), Qos::SENSOR).unwrap())
                .collect(),
            base: node.publisher(&keys.base_state(), Qos::SENSOR).unwrap(),
            arm: node.publisher(&keys.arm_state(), Qos::SENSOR).unwrap(),
            node,
        }
    }

    /// One observation at `t`; `size` pixels square.
    fn observe(&self, t: Time, size: u32, state_skew_s: f64) {
        self.observe_apart(t, 0.0, size, state_skew_s);
    }

    /// One observation at `t`, the second camera's image `camera_gap_s` later (cameras on their own clocks).
    fn observe_apart(&self, t: Time, camera_gap_s: f64, size: u32, state_skew_s: f64) {
        let later = |s: f64| Time::from_secs_f64(t.as_nanos() as f64 * 1e-9 + s);
        let mut base = BaseState::default();
        base.header.stamp = later(state_skew_s);
        base.pose = [0.1, 0.0, 0.0];
        let mut arm = ArmState::default();
        arm.header.stamp = base.header.stamp;
        arm.tool_pose.orientation.w = 1.0;
        self.base.publish_stamped(&base).unwrap();
        self.arm.publish_stamped(&arm).unwrap();
        for (p, gap) in self.cameras.iter().zip([0.0, camera_gap_s]) {
            let mut img = Image {
                height: size,
                width: size,
                encoding: encodings::RGB8.into(),
                step: size * 3,
                data: vec![100; (size * size * 3) as usize],
                ..Default::default()
            };
            img.header.stamp = later(gap);
            p.publish_stamped(&img).unwrap();
        }
    }
}

fn wait_for<T>(mut poll: impl FnMut() -> Option<T>, what: &str) -> T {
    let deadline = Instant::now() + Duration::from_secs(15);
    loop {
        if let Some(v) = poll() {
            return v;
        }
        assert!(Instant::now() < deadline, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// A policy server of a random student of `config` on a fresh loopback port, and a robot connected to it
/// over mutual TLS from a scratch PKI (held by the caller as long as they run).
fn serving(config: &PolicyConfig) -> (ScratchPki, PolicyServer, Robot) {
    let ckpt = common::random_checkpoint(config, NetworkKind::ConsistencyStudent);
    let pki = ScratchPki::new(&[]).unwrap();
    let port = free_loopback_port().unwrap();
    let server_node =
        Node::open("policy", &pki.session(SessionConfig::listening_on(port))).unwrap();
    let server = PolicyServer::new(
        server_node,
        &ckpt,
        ServeOptions::default(),
        DType::F32,
        &Device::Cpu,
    )
    .unwrap();
    let robot = Robot::new(&pki.session(SessionConfig::connecting_to(port)));
    (pki, server, robot)
}

#[test]
fn the_server_publishes_stamped_chunks_answers_info_and_reports_bad_inputs() {
    let mut config = PolicyConfig::preset("tiny").unwrap();
    config.n_action_steps = 2;
    let (_pki, mut server, robot) = serving(&config);
    let keys = robot.node.keys().clone();
    let chunks = robot
        .node
        .subscriber::<ActionChunk>(&keys.policy_chunk(), Delivery::Fifo(16))
        .unwrap();
    let status = robot
        .node
        .subscriber::<Status>(&keys.status("policy").unwrap(), Delivery::Fifo(64))
        .unwrap();

    // The first complete frame gives a chunk stamped with it.
    let t = |k: u32| Time::from_secs_f64(50.0 + 0.1 * k as f64);
    let first = wait_for(
        || {
            robot.observe(t(0), 84, 0.0);
            std::thread::sleep(Duration::from_millis(20));
            server.poll().unwrap();
            chunks.try_recv()
        },
        "the first chunk",
    )
    .msg;
    assert_eq!(first.header.stamp, t(0));
    assert_eq!(
        (first.horizon, first.action_dim, first.n_obs_steps),
        (16, 13, 2)
    );
    assert!(first.actions.iter().all(|v| v.is_finite()));
    assert!(first.inference_latency_s > 0.0);
    assert_eq!(first.model_id, server.model_id());

    // Frames 1 and 2 arrive; the chunk after n_action_steps = 2 frames is stamped with frame 2.
    for k in 1..=2 {
        wait_for(
            || {
                robot.observe(t(k), 84, 0.0);
                std::thread::sleep(Duration::from_millis(20));
                server.poll().unwrap();
                (server.frames_encoded() == 1 + k as u64).then_some(())
            },
            "the next frame",
        );
    }
    let second = wait_for(|| chunks.try_recv(), "the second chunk").msg;
    assert_eq!(second.header.stamp, t(2));
    assert_eq!(server.chunks_published(), 2);

    // policy/info names the model.
    let info = std::thread::scope(|s| {
        let call = s.spawn(|| {
            robot.node.call::<Status, Status>(
                &keys.policy_info(),
                &Status::default(),
                Duration::from_secs(5),
            )
        });
        while !call.is_finished() {
            server.poll().unwrap();
            std::thread::sleep(Duration::from_millis(5));
        }
        call.join().unwrap().unwrap()
    });
    let model = info.values.iter().find(|v| v.key == "model_id").unwrap();
    assert_eq!(model.value, server.model_id());

    // Images of the wrong size and states far from the cameras are reported, never encoded.
    let encoded = server.frames_encoded();
    let bad = wait_for(
        || {
            robot.observe(t(3), 32, 0.0);
            std::thread::sleep(Duration::from_millis(20));
            server.poll().unwrap();
            status
                .drain()
                .into_iter()
                .find(|s| s.msg.code == "bad_image")
        },
        "the bad image report",
    );
    assert!(bad.msg.message.contains("32x32"), "{:?}", bad.msg);
    wait_for(
        || {
            robot.observe(t(4), 84, 0.5);
            std::thread::sleep(Duration::from_millis(20));
            server.poll().unwrap();
            status
                .drain()
                .into_iter()
                .find(|s| s.msg.code == "stale_state")
        },
        "the stale state report",
    );
    assert_eq!(server.frames_encoded(), encoded);

    // A frame stamped an hour ahead is refused, and the real frames after it go on being encoded.
    let ahead = Time::from_nanos(bus::WallClock.now().as_nanos() + 3_600_000_000_000);
    wait_for(
        || {
            robot.observe(ahead, 84, 0.0);
            std::thread::sleep(Duration::from_millis(20));
            server.poll().unwrap();
            status
                .drain()
                .into_iter()
                .find(|s| s.msg.code == "future_stamp")
        },
        "the future stamp report",
    );
    assert_eq!(server.frames_encoded(), encoded);
    wait_for(
        || {
            robot.observe(t(5), 84, 0.0);
            std::thread::sleep(Duration::from_millis(20));
            server.poll().unwrap();
            (server.frames_encoded() == encoded + 1).then_some(())
        },
        "a real frame after the future one",
    );

    // Independent cameras: images 30 ms apart are one frame; images 0.3 s apart are reported and not used.
    let encoded = server.frames_encoded();
    wait_for(
        || {
            robot.observe_apart(t(6), 0.03, 84, 0.0);
            std::thread::sleep(Duration::from_millis(20));
            server.poll().unwrap();
            (server.frames_encoded() == encoded + 1).then_some(())
        },
        "a frame of images 30 ms apart",
    );
    let skew = wait_for(
        || {
            robot.observe_apart(t(8), 0.3, 84, 0.0);
            std::thread::sleep(Duration::from_millis(20));
            server.poll().unwrap();
            status
                .drain()
                .into_iter()
                .find(|s| s.msg.code == "camera_skew")
        },
        "the camera skew report",
    );
    assert!(skew.msg.message.contains("0.300 s apart"), "{:?}", skew.msg);
    assert_eq!(server.frames_encoded(), encoded + 1);
}

/// Training-time real-time chunking on the wall clock: a prefix-conditioned network is given the rows of
/// its running chunk due at the instants of the new chunk's first rows (the observed past row, then the
/// periods the measured latency says play meanwhile), and the new chunk begins with exactly those rows,
/// so the executor's switch, at whichever of them it lands, does not jump.
#[test]
fn a_prefix_conditioned_server_continues_its_running_chunk_on_the_wall_clock() {
    let mut config = PolicyConfig::preset("tiny").unwrap();
    config.n_action_steps = 4;
    config.prefix_rows = 3;
    let (_pki, mut server, robot) = serving(&config);
    assert!(
        server.describe().ends_with("up to 3 given rows"),
        "{}",
        server.describe()
    );
    let chunks = robot
        .node
        .subscriber::<ActionChunk>(&robot.node.keys().policy_chunk(), Delivery::Fifo(16))
        .unwrap();
    // Frames stamped on this clock as they are taken, one every policy period.
    let mut received = Vec::new();
    for _ in 0..14 {
        let frame_at = Instant::now();
        robot.observe(bus::WallClock.now(), 84, 0.0);
        while frame_at.elapsed() < Duration::from_millis(100) {
            server.poll().unwrap();
            received.extend(chunks.drain().into_iter().map(|c| c.msg));
            std::thread::sleep(Duration::from_millis(2));
        }
    }
    assert!(received.len() >= 3, "{} chunks", received.len());
    let rows = |c: &ActionChunk| -> Vec<Vec<f32>> {
        c.actions
            .chunks(c.action_dim as usize)
            .map(<[f32]>::to_vec)
            .collect()
    };
    for pair in received.windows(2) {
        let (running, next) = (rows(&pair[0]), rows(&pair[1]));
        let offset =
            (pair[1].header.stamp.seconds_since(pair[0].header.stamp) / 0.1).round() as usize;
        let same = |a: &[f32], b: &[f32]| {
            a.iter()
                .zip(b)
                .all(|(a, b)| (a - b).abs() < 1e-4 * (1.0 + a.abs()))
        };
        let given = next
            .iter()
            .zip(&running[offset..])
            .take_while(|(n, r)| same(n, r))
            .count();
        // The observed past row and at least one period of latency; never more than the network takes.
        assert!(
            (2..=3).contains(&given),
            "{given} rows continued at offset {offset}"
        );
    }
}
