//! The robot's side with no simulator: `bus router` as the hub, the TidyBot++ base's Phoenix 6 driver
//! (`base/phoenix6/tidybot_base_driver.py --sim`: CTRE's simulated TalonFX and CANcoder devices under the
//! caster physics of `plant.py`) where `sim serve` stands in simulation, and `base run` on it, each as the
//! README starts it. The teleoperator drives the base to a pose through the daemon; the driver's odometry
//! is checked against the plant's true pose; the daemon is killed at speed and the driver's own watchdog
//! brakes the base; a malformed and a NaN command reach the driver and move nothing.

mod common;

use std::path::Path;
use std::time::{Duration, Instant};

use bus::msg::tidybot_msgs::{BaseCommand, BaseState, Status};
use bus::session::loopback_endpoint;
use bus::{Delivery, Node, Qos, Subscriber};
use common::{binary, client_when_up, Proc};

/// The driver's defaults: its command watchdog (s) and deceleration limit (m/s^2).
const DRIVER_WATCHDOG_S: f64 = 0.25;
const DRIVER_DECELERATION: f64 = 1.0;
/// How far the simulated wheels' speed trails its setpoint (s): the plant's time constant.
const MOTOR_LAG_S: f64 = 0.05;

fn driver(hub: &str, extra: &[&str]) -> Proc {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("base/phoenix6/tidybot_base_driver.py");
    let pki = common::test_pki();
    let child = std::process::Command::new(replay::verify::default_python())
        .arg(script)
        .args(["--router", hub, "--sim", "--seconds", "100"])
        .args(extra)
        .arg("--pki")
        .arg(pki)
        .stdout(std::process::Stdio::piped())
        .spawn()
        .expect("python runs");
    Proc::from(child)
}

/// The newest of what arrived, or `held` if nothing did.
fn newest<M: bus::Message + Clone>(sub: &Subscriber<M>, held: &mut Option<M>) -> Option<M> {
    if let Some(r) = sub.drain().pop() {
        *held = Some(r.msg);
    }
    held.clone()
}

fn base_command(mode: u8, target: [f64; 3]) -> BaseCommand {
    BaseCommand {
        mode,
        source: "teleop".into(),
        target,
        ..Default::default()
    }
}

/// Publishes `command` every 20 ms until `done` (or `limit`); whether `done` said so.
fn stream_until(
    teleop: &common::Teleoperator,
    command: &BaseCommand,
    limit: Duration,
    mut done: impl FnMut() -> bool,
) -> bool {
    let end = Instant::now() + limit;
    while Instant::now() < end {
        teleop.base_cmd.publish(&mut command.clone()).unwrap();
        if done() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    false
}

/// The robot's side on hardware's terms: `bus router`, the driver (`--sim`), `base run`, and a teleoperator's
/// session once the driver and the daemon are up; everything in ROS 2 mode with `ros2`.
struct Robot {
    port: u16,
    _router: Proc,
    driver: Proc,
    daemon: Proc,
    viewer: Node,
    teleop: common::Teleoperator,
    _alive: bus::liveliness::AliveToken,
}

fn robot(ros2: bool) -> Robot {
    let port = bus::session::free_loopback_port().unwrap();
    let hub = loopback_endpoint(port);
    let mode: &[&str] = if ros2 { &["--ros2"] } else { &[] };
    let router = Proc::spawn(
        &binary("bus"),
        &[
            &[
                "router",
                "--listen",
                &hub,
                "--max-seconds",
                "120",
                "--status-every-s",
                "1",
            ][..],
            mode,
        ]
        .concat(),
    );
    let config = bus::SessionConfig {
        ros2,
        ..bus::SessionConfig::client_of(port)
    };
    let viewer = Node::open_when_up("teleop", &common::session(config), Duration::from_secs(30))
        .expect("the router is up");
    let driver = driver(&hub, mode);
    let connect = ["--mode", "client", "--connect", hub.as_str()];
    let daemon = Proc::spawn(
        &binary("base"),
        &[&["run", "--controller", "teleop"][..], &connect, mode].concat(),
    );
    let alive = viewer.declare_alive().unwrap();
    let watch = viewer.watch_alive().unwrap();
    for node in ["base_driver", "base"] {
        assert!(
            watch.wait_for(node, true, Duration::from_secs(60)),
            "{node} never came up"
        );
    }
    let teleop = common::Teleoperator::on(&viewer, Delivery::Latest(1));
    Robot {
        port,
        _router: router,
        driver,
        daemon,
        viewer,
        teleop,
        _alive: alive,
    }
}

/// Streams a pose target to the daemon until the base rests there (1 cm, 0.01 rad); the last state.
fn drive_to(teleop: &common::Teleoperator, goal: [f64; 3]) -> BaseState {
    let mut state = None;
    let reached = stream_until(
        teleop,
        &base_command(BaseCommand::MODE_POSE, goal),
        Duration::from_secs(20),
        || {
            newest(&teleop.base_state, &mut state).is_some_and(|s: BaseState| {
                (0..3).all(|i| (s.pose[i] - goal[i]).abs() < 0.01)
                    && s.velocity.iter().all(|v| v.abs() < 0.01)
            })
        },
    );
    assert!(
        reached,
        "the base did not come to rest at {goal:?}: {state:?}"
    );
    state.unwrap()
}

#[test]
fn the_phoenix_6_base_driver_under_the_base_daemon_on_the_hardware_router() {
    let mut robot = robot(false);
    let (port, viewer, teleop) = (robot.port, &robot.viewer, &robot.teleop);
    let keys = viewer.keys().clone();
    let router_status: Subscriber<Status> = viewer
        .subscriber(&keys.status("router").unwrap(), Delivery::Fifo(64))
        .unwrap();
    let hw: Subscriber<BaseState> = viewer
        .subscriber(&keys.hw("base", "state").unwrap(), Delivery::Fifo(8192))
        .unwrap();
    // A pose through the daemon: it plans, the driver turns its velocities into the casters' motions.
    drive_to(teleop, [0.3, -0.2, 0.5]);
    std::thread::sleep(Duration::from_millis(1200));

    // The router lists who is connected, by identity.
    let listed = router_status.drain().into_iter().map(|r| r.msg).rfind(|s| {
        ["base", "base_driver", "teleop"].iter().all(|who| {
            s.values
                .iter()
                .any(|kv| kv.key == format!("identity/{who}"))
        })
    });
    assert!(
        listed.is_some(),
        "the router never listed base, base_driver and teleop"
    );

    // The daemon killed at speed: the driver's watchdog brakes the base within its deceleration limit.
    let forward = base_command(BaseCommand::MODE_VELOCITY, [0.4, 0.0, 0.0]);
    let mut at = None;
    let at_speed = stream_until(teleop, &forward, Duration::from_secs(10), || {
        newest(&hw, &mut at).is_some_and(|s: BaseState| s.velocity[0].hypot(s.velocity[1]) > 0.35)
    });
    assert!(at_speed, "the base never reached speed: {at:?}");
    robot.daemon.child().kill().unwrap();
    robot.daemon.child().wait().unwrap();
    let killed = newest(&hw, &mut at).unwrap();
    stream_until(teleop, &forward, Duration::from_millis(2000), || false);
    let last = newest(&hw, &mut at).unwrap();
    let v = killed.velocity[0].hypot(killed.velocity[1]);
    let travelled = (last.pose[0] - killed.pose[0]).hypot(last.pose[1] - killed.pose[1]);
    // The driver goes on at the last speed it was told (at most the teleoperator's) until its watchdog (on a
    // 4 ms loop; the state stream's 10 ms beside it), then ramps down; the wheels follow their setpoints
    // through the motors' own lag (about 50 ms at the plant's inertia and tidybot2's gains).
    let told = v.max(forward.target[0]);
    let bound = told * (DRIVER_WATCHDOG_S + 0.02 + MOTOR_LAG_S)
        + told * told / (2.0 * DRIVER_DECELERATION)
        + 0.01;
    eprintln!(
        "daemon killed at {v:.3} m/s: the base travelled {travelled:.3} m (bound {bound:.3} m)"
    );
    assert!(
        travelled <= bound,
        "travelled {travelled:.3} m (bound {bound:.3} m)"
    );
    assert!(
        last.velocity.iter().all(|v| v.abs() < 0.01),
        "still moving: {:?}",
        last.velocity
    );

    // What the daemon's identity could send the driver and must not move it: bytes that are no message,
    // and a velocity that is not a number.
    let as_daemon = client_when_up("base", port, Duration::from_secs(10));
    let cmd_key = keys.hw("base", "cmd").unwrap();
    use zenoh::Wait;
    as_daemon
        .session()
        .put(&cmd_key, vec![0xff_u8; 7])
        .wait()
        .unwrap();
    let nan = as_daemon
        .publisher::<BaseCommand>(&cmd_key, Qos::COMMAND)
        .unwrap();
    let still = newest(&hw, &mut at).unwrap();
    for _ in 0..25 {
        nan.publish(&mut base_command(
            BaseCommand::MODE_VELOCITY,
            [f64::NAN, 0.2, 0.0],
        ))
        .unwrap();
        std::thread::sleep(Duration::from_millis(20));
    }
    let after = newest(&hw, &mut at).unwrap();
    let moved = (after.pose[0] - still.pose[0]).hypot(after.pose[1] - still.pose[1]);
    assert!(moved < 0.002, "a NaN command moved the base {moved} m");

    // SIGTERM: the driver stops its motors and says what it counted; odometry against the plant's truth.
    let driver = &mut robot.driver;
    unsafe { libc::kill(driver.child().id() as i32, libc::SIGTERM) };
    let mut stdout = String::new();
    std::io::Read::read_to_string(&mut driver.child().stdout.take().unwrap(), &mut stdout).unwrap();
    assert!(
        driver.wait(Duration::from_secs(10)).success(),
        "the driver failed: {stdout}"
    );
    let summary: serde_json::Value =
        serde_json::from_str(stdout.lines().last().unwrap_or_default())
            .unwrap_or_else(|e| panic!("{e}: {stdout}"));
    eprintln!("driver: {summary}");
    assert!(summary["commands"].as_u64().unwrap() > 100, "{summary}");
    assert!(
        summary["malformed_commands"].as_u64().unwrap() >= 1,
        "{summary}"
    );
    assert!(
        summary["refused_commands"].as_u64().unwrap() >= 1,
        "{summary}"
    );
    assert!(
        summary["watchdog_stops"].as_u64().unwrap() >= 1,
        "{summary}"
    );
    let odometry: Vec<f64> = serde_json::from_value(summary["odometry"].clone()).unwrap();
    let truth: Vec<f64> = serde_json::from_value(summary["true_pose"].clone()).unwrap();
    let error = (odometry[0] - truth[0]).hypot(odometry[1] - truth[1]);
    assert!(
        error < 0.01,
        "odometry {odometry:?} against the true pose {truth:?}"
    );
    assert!(
        (odometry[2] - truth[2]).abs() < 0.01,
        "{odometry:?} {truth:?}"
    );
}

#[test]
fn in_ros_2_mode_the_driver_meets_the_daemon_on_rmw_zenoh_s_keys_and_graph() {
    let robot = robot(true);
    drive_to(&robot.teleop, [-0.2, 0.1, -0.3]);
    // The driver is a node of ROS 2's graph, with its publisher of the base's state.
    use zenoh::Wait;
    let replies = robot
        .viewer
        .session()
        .liveliness()
        .get("@ros2_lv/0/**")
        .wait()
        .unwrap();
    let tokens: Vec<String> =
        std::iter::from_fn(|| replies.recv_timeout(Duration::from_secs(2)).ok().flatten())
            .filter_map(|r| r.into_result().ok().map(|s| s.key_expr().to_string()))
            .collect();
    let driver_tokens: Vec<&String> = tokens
        .iter()
        .filter(|t| t.contains("/%tidybot/base_driver"))
        .collect();
    assert!(
        driver_tokens.iter().any(|t| t.contains("/NN/")),
        "no node token of the driver in {tokens:?}"
    );
    assert!(
        driver_tokens.iter().any(|t| t.contains("/MP/")
            && t.contains("%tidybot%hw%base%state/tidybot_msgs::msg::dds_::BaseState_/RIHS01_")),
        "no publisher token of the driver's state in {driver_tokens:?}"
    );
    // Stopped as a user stops it, so it removes its simulated devices' directory.
    let mut robot = robot;
    unsafe { libc::kill(robot.driver.child().id() as i32, libc::SIGTERM) };
    assert!(robot.driver.wait(Duration::from_secs(10)).success());
}

#[test]
fn the_driver_s_control_loop_handles_lost_readings_and_bad_commands() {
    // What Phoenix 6's simulation cannot produce (its devices report whatever they are fed), against
    // stand-ins for the CAN devices: base/phoenix6/test_control_loop.py.
    let out = std::process::Command::new(replay::verify::default_python())
        .args(["-m", "unittest", "-v", "base/phoenix6/test_control_loop.py"])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("python runs");
    let said = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{said}");
    assert!(said.contains("Ran 2 tests"), "{said}");
}
