//! The arm daemon against a real simulator over Zenoh on loopback: tool poses reached, bad commands refused
//! with reasons, holding when the controller dies.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use arm::controller::ArmConfig;
use arm::daemon::ArmDaemon;
use arm::driver::SimArmDriver;
use bus::msg::geometry_msgs::Pose as PoseMsg;
use bus::msg::tidybot_msgs::{ArmCommand, ArmState, Status};
use bus::pki::Role;
use bus::scratch_pki::ScratchPki;
use bus::{Delivery, Node, Publisher, Qos, SessionConfig, Subscriber};
use sim::server::{BackgroundServer, ServerConfig};

/// The simulator as the router, the arm daemon on a thread, and a controller `teleop` (all clients).
struct Setup {
    _sim: BackgroundServer,
    stop: Arc<AtomicBool>,
    daemon: Option<std::thread::JoinHandle<()>>,
    teleop: Option<(Node, bus::liveliness::AliveToken)>,
    _observer: Node,
    cmd: Publisher<ArmCommand>,
    state: Subscriber<ArmState>,
    status: Subscriber<Status>,
    /// Last: every session above authenticates with it.
    _pki: ScratchPki,
}

impl Drop for Setup {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(h) = self.daemon.take() {
            h.join().ok();
        }
    }
}

fn setup() -> Setup {
    let pki = ScratchPki::new(&[("observer", Role::Viewer)]).unwrap();
    let port = bus::session::free_loopback_port().unwrap();
    let sim = BackgroundServer::spawn(
        pki.session(SessionConfig::router_on(port)),
        ServerConfig::default(),
    )
    .unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    let client = pki.session(SessionConfig::client_of(port));
    let daemon_session = client.clone();
    let daemon = std::thread::spawn(move || {
        let node = Node::open("arm", &daemon_session).unwrap();
        let driver = SimArmDriver::new(&node).unwrap();
        ArmDaemon::new(node, driver, ArmConfig::default(), "teleop")
            .unwrap()
            .run(&flag);
    });
    // The controlling process and a bystander that watches (the test's eyes outlive the controller).
    let teleop = Node::open("teleop", &client).unwrap();
    let observer = Node::open("observer", &client).unwrap();
    let keys = teleop.keys().clone();
    let state = observer
        .subscriber(&keys.arm_state(), Delivery::Latest(1))
        .unwrap();
    let status = observer
        .subscriber(&keys.status("arm").unwrap(), Delivery::Fifo(64))
        .unwrap();
    let cmd = teleop
        .publisher(&keys.arm_cmd_from("teleop").unwrap(), Qos::COMMAND)
        .unwrap();
    let alive = teleop.declare_alive().unwrap();
    assert!(observer
        .watch_alive()
        .unwrap()
        .wait_for("arm", true, Duration::from_secs(10)));
    assert!(
        state.recv_timeout(Duration::from_secs(10)).is_some(),
        "no arm state"
    );
    Setup {
        _sim: sim,
        stop,
        daemon: Some(daemon),
        teleop: Some((teleop, alive)),
        _observer: observer,
        cmd,
        state,
        status,
        _pki: pki,
    }
}

impl Setup {
    fn latest(&self) -> ArmState {
        std::thread::sleep(Duration::from_millis(30));
        // A loaded machine (the test command runs tests in parallel) may leave 30 ms without a report.
        self.state
            .latest_within(Duration::from_secs(2))
            .expect("arm state flows")
            .msg
    }

    fn stream(&self, cmd: &ArmCommand, duration: Duration) {
        self.cmd
            .repeat(cmd, Duration::from_millis(50), duration)
            .unwrap();
    }

    fn codes(&self) -> Vec<String> {
        self.status
            .drain()
            .into_iter()
            .map(|r| r.msg.code)
            .collect()
    }
}

fn tool_command(position: [f64; 3], quaternion: [f64; 4]) -> ArmCommand {
    ArmCommand {
        mode: ArmCommand::MODE_TOOL_POSE,
        source: "teleop".into(),
        tool_pose: PoseMsg::new(position, quaternion),
        gripper: 0.3,
        ..Default::default()
    }
}

fn distance(a: &PoseMsg, b: [f64; 3]) -> f64 {
    let p = &a.position;
    ((p.x - b[0]).powi(2) + (p.y - b[1]).powi(2) + (p.z - b[2]).powi(2)).sqrt()
}

#[test]
fn a_commanded_tool_pose_is_reached_within_5_mm_in_3_s() {
    let s = setup();
    let home = s.latest().tool_pose;
    // 25 cm away, pointing down (a pre-grasp pose).
    let target = [
        home.position.x - 0.1,
        home.position.y - 0.15,
        home.position.z - 0.15,
    ];
    let down = [1.0, 0.0, 0.0, 0.0];
    s.stream(&tool_command(target, down), Duration::from_secs(3));
    let state = s.latest();
    let error = distance(&state.tool_pose, target);
    assert!(
        error < 0.005,
        "tool {:?} is {error} m from {target:?}",
        state.tool_pose
    );
    assert!((state.gripper - 0.3).abs() < 1e-6);
    assert!(
        state.velocity.iter().all(|v| v.abs() < 1e-3),
        "still moving: {:?}",
        state.velocity
    );
    assert_eq!(state.mode, ArmState::MODE_TRACKING);
}

#[test]
fn bad_commands_leave_the_arm_still_with_reasons() {
    let s = setup();
    let start = s.latest().position;
    let home = s.latest().tool_pose;
    let here = [home.position.x, home.position.y, home.position.z];
    let q = home.orientation.to_xyzw();
    let bad = [
        tool_command([f64::NAN, 0.0, 0.3], q),
        tool_command([1e9, 0.0, 0.3], q),
        tool_command([0.4, 0.0, -0.6], q),
        tool_command([here[0] + 0.1, here[1], here[2]], [0.0, 0.0, 0.0, 0.2]),
        tool_command([here[0] - 0.45, here[1] + 0.45, here[2]], q),
        ArmCommand {
            mode: 9,
            ..tool_command(here, q)
        },
    ];
    for c in &bad {
        s.stream(c, Duration::from_millis(150));
    }
    std::thread::sleep(Duration::from_millis(300));
    let after = s.latest().position;
    for i in 0..7 {
        assert!((after[i] - start[i]).abs() < 1e-9, "joint {i} moved");
    }
    let codes = s.codes();
    for code in [
        "non_finite",
        "outside_workspace",
        "bad_quaternion",
        "step_too_large",
        "bad_mode",
    ] {
        assert!(codes.iter().any(|c| c == code), "no `{code}` in {codes:?}");
    }
}

#[test]
fn killing_the_controller_makes_the_arm_hold() {
    let mut s = setup();
    let home = s.latest().tool_pose;
    let target = [home.position.x, home.position.y + 0.3, home.position.z];
    // Move, and vanish mid-motion.
    s.stream(
        &tool_command(target, home.orientation.to_xyzw()),
        Duration::from_millis(500),
    );
    drop(s.teleop.take());
    std::thread::sleep(Duration::from_millis(800));
    let a = s.latest();
    std::thread::sleep(Duration::from_millis(300));
    let b = s.latest();
    assert!(
        distance(&b.tool_pose, target) > 0.02,
        "the arm went on to the target"
    );
    for i in 0..7 {
        assert!(
            (a.position[i] - b.position[i]).abs() < 1e-6,
            "joint {i} still moving"
        );
    }
    assert_eq!(b.mode, ArmState::MODE_HOLDING);
    assert!(s.codes().iter().any(|c| c == "controller_lost"));
}

#[test]
fn silence_holds_the_arm_and_estop_latches() {
    let s = setup();
    let home = s.latest().tool_pose;
    let target = [home.position.x, home.position.y - 0.3, home.position.z];
    let q = home.orientation.to_xyzw();
    // The controller lives but goes quiet mid-motion: the watchdog holds the arm short of the target.
    s.stream(&tool_command(target, q), Duration::from_millis(400));
    std::thread::sleep(Duration::from_millis(1500));
    let held = s.latest();
    assert!(
        distance(&held.tool_pose, target) > 0.02,
        "the arm went on to the target"
    );
    assert!(
        held.velocity.iter().all(|v| v.abs() < 1e-6),
        "{:?}",
        held.velocity
    );
    assert!(s.codes().iter().any(|c| c == "watchdog"));

    let (teleop, _) = s.teleop.as_ref().unwrap();
    let estop = teleop
        .publisher::<bus::msg::tidybot_msgs::EStop>(&teleop.keys().estop(), Qos::COMMAND)
        .unwrap();
    let mut engage = bus::msg::tidybot_msgs::EStop {
        engaged: true,
        source: "test".into(),
        ..Default::default()
    };
    estop.publish(&mut engage).unwrap();
    std::thread::sleep(Duration::from_millis(100));
    s.stream(&tool_command(target, q), Duration::from_millis(600));
    let stopped = s.latest();
    assert_eq!(stopped.mode, ArmState::MODE_ESTOP);
    assert_eq!(stopped.position, held.position);
    let mut reset = bus::msg::tidybot_msgs::EStop {
        engaged: false,
        source: "test".into(),
        ..Default::default()
    };
    // A reset on the engage key does nothing; on its own key it frees the arm.
    estop.publish(&mut reset).unwrap();
    s.stream(&tool_command(target, q), Duration::from_millis(400));
    assert_eq!(s.latest().mode, ArmState::MODE_ESTOP);
    let reset_key = teleop
        .publisher::<bus::msg::tidybot_msgs::EStop>(&teleop.keys().estop_reset(), Qos::COMMAND)
        .unwrap();
    reset_key.publish(&mut reset).unwrap();
    s.stream(&tool_command(target, q), Duration::from_secs(3));
    assert!(
        distance(&s.latest().tool_pose, target) < 0.005,
        "the arm did not resume after the reset"
    );
}
