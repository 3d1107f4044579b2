//! The executor node over a real Zenoh session pair on loopback: a chunk published by a "policy" peer comes
//! out as base and arm commands, one row per period in order, the rotation back as a quaternion; a malformed
//! chunk is refused and reported on the status topic while the good one stays in charge. On the wall clock
//! (`Executor::run`) it plays only the chunks of the episode the policy is in charge of, each row on its due
//! instant.

use std::time::{Duration, Instant};

use bus::msg::tidybot_msgs::{ActionChunk, ArmCommand, BaseCommand, EpisodeEvent, Status};
use bus::rotation::{quaternion_to_rotation_6d, rotation_6d_to_quaternion};
use bus::scratch_pki::ScratchPki;
use bus::session::{free_loopback_port, SessionConfig};
use bus::time::Time;
use bus::{Delivery, Node, Qos};
use executor::node::{Executor, ExecutorConfig};

const DT: f64 = 0.1;

/// Row k: base x = k, tool z = 0.3 + k / 100, a tool rotation about z by k / 10 rad, gripper k / 16.
fn chunk(stamp: Time) -> ActionChunk {
    let actions = (0..16)
        .flat_map(|k| {
            let half = k as f64 / 20.0;
            let r6 = quaternion_to_rotation_6d([0.0, 0.0, half.sin(), half.cos()]);
            let mut row = [0f32; 13];
            row[0] = k as f32;
            row[5] = 0.3 + k as f32 / 100.0;
            for i in 0..6 {
                row[6 + i] = r6[i] as f32;
            }
            row[12] = k as f32 / 16.0;
            row
        })
        .collect();
    let mut c = ActionChunk {
        n_obs_steps: 2,
        dt: DT,
        horizon: 16,
        action_dim: 13,
        actions,
        inference_latency_s: 0.01,
        model_id: "test".into(),
        ..Default::default()
    };
    c.header.stamp = stamp;
    c
}

fn wait_for<T>(mut poll: impl FnMut() -> Option<T>, what: &str) -> T {
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        if let Some(v) = poll() {
            return v;
        }
        assert!(Instant::now() < deadline, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(5));
    }
}

#[test]
fn chunks_become_base_and_arm_commands_in_order() {
    let pki = ScratchPki::new(&[]).unwrap();
    let port = free_loopback_port().unwrap();
    let exec_node =
        Node::open("executor", &pki.session(SessionConfig::listening_on(port))).unwrap();
    let policy = Node::open("policy", &pki.session(SessionConfig::connecting_to(port))).unwrap();
    let keys = policy.keys().clone();
    let base = policy
        .subscriber::<BaseCommand>(&keys.base_cmd_any(), Delivery::Fifo(64))
        .unwrap();
    let arm = policy
        .subscriber::<ArmCommand>(&keys.arm_cmd_any(), Delivery::Fifo(64))
        .unwrap();
    let status = policy
        .subscriber::<Status>(&keys.status("executor").unwrap(), Delivery::Fifo(64))
        .unwrap();
    let chunks = policy
        .publisher::<ActionChunk>(&keys.policy_chunk(), Qos::COMMAND)
        .unwrap();
    let mut exec = Executor::new(exec_node, ExecutorConfig::default()).unwrap();

    let t0 = Time::from_secs_f64(100.0);
    // Publish until the executor's subscription has it (the sessions connect asynchronously).
    wait_for(
        || {
            chunks.publish_stamped(&chunk(t0)).unwrap();
            std::thread::sleep(Duration::from_millis(20));
            exec.tick(t0).unwrap();
            (exec.counters().chunks_accepted > 0).then_some(())
        },
        "the chunk to reach the executor",
    );
    // Copies published while the sessions connected arrive late and are refused as out of order.
    std::thread::sleep(Duration::from_millis(100));
    exec.tick(t0).unwrap();
    let refused_before = exec.counters().chunks_refused;
    // Row 1 was played at t0; the next periods play rows 2.. in order.
    for k in 1..8 {
        exec.tick(Time::from_secs_f64(100.0 + k as f64 * DT))
            .unwrap();
    }
    let c = exec.counters();
    assert_eq!(c.actions_played, 8);
    let base_rows: Vec<BaseCommand> = (0..8)
        .map(|_| wait_for(|| base.try_recv(), "base commands").msg)
        .collect();
    let arm_rows: Vec<ArmCommand> = (0..8)
        .map(|_| wait_for(|| arm.try_recv(), "arm commands").msg)
        .collect();
    for (i, (b, a)) in base_rows.iter().zip(&arm_rows).enumerate() {
        let k = i + 1;
        assert_eq!(b.source, "policy");
        assert_eq!(b.mode, BaseCommand::MODE_POSE);
        assert_eq!(b.target[0], k as f64);
        assert_eq!(a.mode, ArmCommand::MODE_TOOL_POSE);
        assert!((a.tool_pose.position.z - (0.3 + k as f64 / 100.0)).abs() < 1e-6);
        assert!((a.gripper - k as f64 / 16.0).abs() < 1e-6);
        let q = a.tool_pose.orientation;
        let half = k as f64 / 20.0;
        let expected = rotation_6d_to_quaternion(&quaternion_to_rotation_6d([
            0.0,
            0.0,
            half.sin(),
            half.cos(),
        ]));
        let dot = q.x * expected[0] + q.y * expected[1] + q.z * expected[2] + q.w * expected[3];
        assert!(
            (dot.abs() - 1.0).abs() < 1e-6,
            "row {k}: {q:?} vs {expected:?}"
        );
    }

    // A chunk with a NaN is refused and reported; the good chunk keeps playing.
    let mut bad = chunk(Time::from_secs_f64(100.75));
    bad.actions[20] = f32::NAN;
    chunks.publish_stamped(&bad).unwrap();
    let refused = wait_for(
        || {
            std::thread::sleep(Duration::from_millis(20));
            exec.tick(Time::from_secs_f64(100.8)).unwrap();
            status
                .drain()
                .into_iter()
                .find(|s| s.msg.code == "chunk_refused" && s.msg.message.contains("non-finite"))
        },
        "the refusal on the status topic",
    );
    assert_eq!(refused.msg.level, Status::WARN);
    assert_eq!(exec.counters().chunks_refused, refused_before + 1);
    let next = wait_for(|| base.try_recv(), "the next row").msg;
    assert_eq!(next.target[0], 9.0, "row 9 is due at t0 + 0.8 s");
}

#[test]
fn on_the_wall_clock_only_the_policy_s_episode_is_played_each_row_on_its_due_instant() {
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::Arc;
    let pki = ScratchPki::new(&[]).unwrap();
    let port = free_loopback_port().unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    let executor_session = pki.session(SessionConfig::listening_on(port));
    let executor = std::thread::spawn(move || {
        let node = Node::open("executor", &executor_session).unwrap();
        let mut exec = Executor::new(node, ExecutorConfig::default()).unwrap();
        exec.run(&flag).unwrap();
    });
    let operator = Node::open("policy", &pki.session(SessionConfig::connecting_to(port))).unwrap();
    let keys = operator.keys().clone();
    let base = operator
        .subscriber::<BaseCommand>(&keys.base_cmd_any(), Delivery::Fifo(64))
        .unwrap();
    let events = operator
        .publisher::<EpisodeEvent>(&keys.episode_event(), Qos::COMMAND)
        .unwrap();
    let chunks = operator
        .publisher::<ActionChunk>(&keys.policy_chunk(), Qos::COMMAND)
        .unwrap();
    let clock = operator.clock().clone();
    let event = |kind: u8, controller: &str| {
        let mut e = EpisodeEvent {
            kind,
            controller: controller.into(),
            ..Default::default()
        };
        events.publish(&mut e).unwrap();
    };
    // The START reaches the executor (sessions connect asynchronously: announce it until a fresh chunk
    // plays, which it only does inside the policy's episode).
    let old = Time::from_nanos(clock.now().as_nanos() - 1_000_000_000);
    let first = wait_for(
        || {
            event(EpisodeEvent::START, "policy");
            std::thread::sleep(Duration::from_millis(30));
            chunks.publish_stamped(&chunk(clock.now())).unwrap();
            base.recv_timeout(Duration::from_millis(60))
        },
        "a row of a chunk from after the START",
    );
    assert_eq!(first.msg.target[0], 1.0, "the chunk's first row at once");
    // Its next rows come one period apart, on their due instants.
    let rows: Vec<_> = (0..3)
        .map(|_| wait_for(|| base.try_recv(), "the next rows"))
        .collect();
    for pair in rows.windows(2) {
        let gap = pair[1]
            .arrived
            .duration_since(pair[0].arrived)
            .as_secs_f64();
        assert!((gap - DT).abs() < 0.03, "rows {gap:.3} s apart");
        assert_eq!(pair[1].msg.target[0], pair[0].msg.target[0] + 1.0);
    }
    // A chunk computed before the START is not played.
    event(EpisodeEvent::START, "policy");
    std::thread::sleep(Duration::from_millis(100));
    base.drain();
    chunks.publish_stamped(&chunk(old)).unwrap();
    assert!(
        base.recv_timeout(Duration::from_millis(300)).is_none(),
        "a chunk from before the START was played"
    );
    // Nor anything once the episode ended.
    event(EpisodeEvent::END, "none");
    std::thread::sleep(Duration::from_millis(100));
    chunks.publish_stamped(&chunk(clock.now())).unwrap();
    assert!(
        base.recv_timeout(Duration::from_millis(300)).is_none(),
        "a chunk played after the END"
    );
    stop.store(true, Ordering::Relaxed);
    executor.join().unwrap();
}
