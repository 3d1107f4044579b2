//! `sim serve` over real Zenoh sessions on loopback: the drivers' far side, cameras, reset/judge, lockstep.

use std::time::{Duration, Instant};

use bus::msg::sensor_msgs::Image as ImageMsg;
use bus::msg::tidybot_msgs::{
    ArmCommand, ArmState, BaseCommand, BaseState, SimEpisode, SimReset, SimTick, Status,
};
use bus::msg::Header;
use bus::pki::Role;
use bus::scratch_pki::ScratchPki;
use bus::{BusError, Camera, Delivery, Node, Qos, SessionConfig};
use sim::render::palette::is_cube_pixel;
use sim::server::{BackgroundServer, ServerConfig, Timing};

/// A simulator on a thread listening on a free port, and a client node `ctl` connected to it (both
/// authenticating with the PKI returned, which must outlive them).
fn start(config: ServerConfig) -> (BackgroundServer, Node, ScratchPki) {
    let pki = ScratchPki::new(&[("ctl", Role::Operator)]).unwrap();
    let port = bus::session::free_loopback_port().unwrap();
    let server =
        BackgroundServer::spawn(pki.session(SessionConfig::listening_on(port)), config).unwrap();
    let client = Node::open("ctl", &pki.session(SessionConfig::connecting_to(port))).unwrap();
    let watch = client.watch_alive().unwrap();
    assert!(
        watch.wait_for("sim", true, Duration::from_secs(10)),
        "sim never came up"
    );
    (server, client, pki)
}

fn arm_command(joints: [f64; 7], gripper: f64) -> ArmCommand {
    ArmCommand {
        mode: ArmCommand::MODE_JOINTS,
        source: "ctl".into(),
        joints,
        gripper,
        ..Default::default()
    }
}

#[test]
fn arm_follows_joint_targets_and_cameras_publish() {
    let (_server, client, _pki) = start(ServerConfig::default());
    let keys = client.keys().clone();
    let arm_state = client
        .subscriber::<ArmState>(&keys.hw("arm", "state").unwrap(), Delivery::Latest(1))
        .unwrap();
    let images = client
        .subscriber::<ImageMsg>(&keys.camera_image(Camera::Base), Delivery::Latest(1))
        .unwrap();
    let cmd = client
        .publisher::<ArmCommand>(&keys.hw("arm", "cmd").unwrap(), Qos::COMMAND)
        .unwrap();
    let mut target = arm::joints::HOME;
    target[0] += 0.3;
    cmd.repeat(
        &arm_command(target, 0.5),
        Duration::from_millis(50),
        Duration::from_millis(1500),
    )
    .unwrap();
    std::thread::sleep(Duration::from_millis(100));
    let state = arm_state.latest().expect("arm state flows").msg;
    assert!(
        (state.position[0] - target[0]).abs() < 1e-3,
        "{:?}",
        state.position
    );
    assert!((state.gripper - 0.5).abs() < 1e-6);
    let image = images
        .recv_timeout(Duration::from_secs(2))
        .expect("images flow")
        .msg;
    assert_eq!(
        (image.width, image.height, image.encoding.as_str()),
        (84, 84, "rgb8")
    );
    let rendered = sim::render::Image {
        width: image.width,
        height: image.height,
        rgb: image.data,
    };
    assert!(rendered.count(is_cube_pixel) >= 2);
}

#[test]
fn base_brakes_when_velocity_commands_stop() {
    let (_server, client, _pki) = start(ServerConfig::default());
    let keys = client.keys().clone();
    let state = client
        .subscriber::<BaseState>(&keys.hw("base", "state").unwrap(), Delivery::Latest(1))
        .unwrap();
    let cmd = client
        .publisher::<BaseCommand>(&keys.hw("base", "cmd").unwrap(), Qos::COMMAND)
        .unwrap();
    let forward = BaseCommand {
        mode: BaseCommand::MODE_VELOCITY,
        source: "ctl".into(),
        target: [0.3, 0.0, 0.0],
        ..Default::default()
    };
    cmd.repeat(
        &forward,
        Duration::from_millis(20),
        Duration::from_millis(1000),
    )
    .unwrap();
    // Silence: after the driver timeout (250 ms) and the braking (0.3 m/s at 0.5 m/s^2: 0.6 s) it stands.
    std::thread::sleep(Duration::from_millis(1200));
    let a = state.latest().unwrap().msg;
    std::thread::sleep(Duration::from_millis(200));
    let b = state.latest().unwrap().msg;
    assert!(a.pose[0] > 0.15, "the base drove: {:?}", a.pose);
    assert!(
        b.velocity.iter().all(|v| v.abs() < 1e-9),
        "{:?}",
        b.velocity
    );
    assert_eq!(a.pose, b.pose);
    assert_eq!(b.mode, BaseState::MODE_IDLE);
}

#[test]
fn reset_judge_and_bad_requests() {
    let (_server, client, _pki) = start(ServerConfig {
        timing: Timing::Simulated {
            lockstep: vec![],
            lockstep_timeout: Duration::from_secs(1),
        },
        ..ServerConfig::default()
    });
    let keys = client.keys().clone();
    let timeout = Duration::from_secs(5);
    let status = client
        .subscriber::<Status>(&keys.status("sim").unwrap(), Delivery::Fifo(16))
        .unwrap();
    let reply: SimEpisode = client
        .call(
            &keys.sim_reset(),
            &SimReset {
                task: "lift_cube".into(),
                seed: 4,
                ..Default::default()
            },
            timeout,
        )
        .unwrap();
    assert_eq!((reply.task.as_str(), reply.seed), ("lift_cube", 4));
    assert!(!reply.success);
    let judged: SimEpisode = client
        .call(&keys.sim_judge(), &SimReset::default(), timeout)
        .unwrap();
    assert_eq!((judged.task.as_str(), judged.seed), ("lift_cube", 4));
    assert!(judged.elapsed_s >= reply.elapsed_s);
    let bad = SimReset {
        task: "juggle".into(),
        ..Default::default()
    };
    match client.call::<_, SimEpisode>(&keys.sim_reset(), &bad, timeout) {
        Err(BusError::Refused { reason, .. }) => {
            assert!(reason.contains("unknown task"), "{reason}")
        }
        other => panic!("expected a refusal, got {other:?}"),
    }
    // A NaN joint target is refused with a reason on the status topic, and the server lives on.
    let cmd = client
        .publisher::<ArmCommand>(&keys.hw("arm", "cmd").unwrap(), Qos::COMMAND)
        .unwrap();
    let mut nan = arm_command([f64::NAN; 7], 0.0);
    let deadline = Instant::now() + Duration::from_secs(5);
    let mut reason = None;
    while reason.is_none() && Instant::now() < deadline {
        cmd.publish(&mut nan).unwrap();
        reason = status
            .recv_timeout(Duration::from_millis(100))
            .map(|r| r.msg.code);
    }
    assert_eq!(reason.as_deref(), Some("non_finite"));
    let after: SimEpisode = client
        .call(&keys.sim_judge(), &SimReset::default(), timeout)
        .unwrap();
    assert_eq!(after.task, "lift_cube");
}

#[test]
fn lockstep_waits_for_its_client() {
    let (_server, client, _pki) = start(ServerConfig {
        timing: Timing::Simulated {
            lockstep: vec!["ctl".into()],
            lockstep_timeout: Duration::from_secs(30),
        },
        ..ServerConfig::default()
    });
    let keys = client.keys().clone();
    let ticks = client
        .subscriber::<SimTick>(&keys.topic("sim", "clock").unwrap(), Delivery::Fifo(256))
        .unwrap();
    let cmd = client
        .publisher::<ArmCommand>(&keys.hw("arm", "cmd").unwrap(), Qos::COMMAND)
        .unwrap();
    let _alive = client.declare_alive().unwrap();
    // Ticks from before the simulator saw us alive ran free and are queued: answer the newest one (the tick it
    // now waits on) and drop the rest, so the silence below counts only ticks run without our answer.
    std::thread::sleep(Duration::from_millis(300));
    let newest = ticks.drain().pop().expect("the clock ticks").msg;
    let mut answer = arm_command(arm::joints::HOME, 0.0);
    answer.header = Header::new(newest.header.stamp, "base_link");
    cmd.publish_stamped(&answer).unwrap();
    // Answer 30 ticks, each with a command stamped at the tick's time.
    let mut last = None;
    for _ in 0..30 {
        let tick = ticks
            .recv_timeout(Duration::from_secs(10))
            .expect("the clock ticks")
            .msg;
        let mut answer = arm_command(arm::joints::HOME, 0.0);
        answer.header = Header::new(tick.header.stamp, "base_link");
        cmd.publish_stamped(&answer).unwrap();
        last = Some(tick);
    }
    let last = last.unwrap();
    assert!(last.lockstep);
    // Silence: the simulator waits (at most one tick already in flight).
    std::thread::sleep(Duration::from_millis(500));
    let during = ticks.drain();
    assert!(
        during.len() <= 2,
        "{} ticks while the client was silent",
        during.len()
    );
    let newest = during.last().map(|r| r.msg.tick).unwrap_or(last.tick);
    assert!(newest <= last.tick + 2);
}

#[test]
fn sim_serve_runs_as_a_process() {
    let pki = ScratchPki::new(&[("ctl", Role::Operator)]).unwrap();
    let port = bus::session::free_loopback_port().unwrap();
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_sim"))
        .env("TIDYBOT_PKI", pki.dir())
        .args([
            "serve",
            "--clock",
            "sim",
            "--task",
            "lift_cube",
            "--seed",
            "9",
            "--max-wall-s",
            "30",
        ])
        .arg("--listen")
        .arg(bus::session::loopback_endpoint(port))
        .spawn()
        .expect("sim starts");
    let client = Node::open("ctl", &pki.session(SessionConfig::connecting_to(port))).unwrap();
    let up = client
        .watch_alive()
        .unwrap()
        .wait_for("sim", true, Duration::from_secs(20));
    let judged = up.then(|| {
        client.call::<_, SimEpisode>(
            &client.keys().sim_judge(),
            &SimReset::default(),
            Duration::from_secs(5),
        )
    });
    child.kill().ok();
    child.wait().ok();
    assert!(up, "sim serve never came up");
    let judged = judged.unwrap().unwrap();
    assert_eq!((judged.task.as_str(), judged.seed), ("lift_cube", 9));
    // Free-running simulated time: far ahead of the wall clock.
    assert!(judged.elapsed_s > 0.0);
}

#[test]
fn other_nodes_follow_the_simulated_clock() {
    let (_server, client, _pki) = start(ServerConfig {
        timing: Timing::Simulated {
            lockstep: vec![],
            lockstep_timeout: Duration::from_secs(1),
        },
        ..ServerConfig::default()
    });
    let clock = bus::sim_clock::SimClock::follow(&client).unwrap();
    let target = bus::Time::from_nanos(2_000_000_000);
    assert!(
        clock.wait_until(target, Duration::from_secs(20)),
        "simulated time never reached 2 s"
    );
    use bus::Clock;
    let a = clock.now();
    assert!(a >= target);
    // Stamps of a node on this clock are simulated time, far from the wall clock's epoch seconds.
    let node = client.with_clock(clock);
    assert!(node.clock().now().sec < 1_000_000);
}
