//! The e-stop as an operator uses it (issue 27), on the robot side as the README starts it (`sim serve`,
//! `base run`, `arm run` as processes) with this test as the teleoperator: `stack estop` engages it and the
//! teleoperator's commands then move nothing (joints within 1e-6 rad, the gripper within 1e-6 of its travel,
//! the base still); an arm daemon killed with SIGKILL and started again comes up latched, because the base
//! daemon still holds the e-stop and answers it; `stack estop --reset` frees both, and still nothing moves
//! until an operator STARTs an episode. With `--estop-file` the latch outlives a restart of every holder
//! at once (no peer left to ask).

mod common;

use std::time::{Duration, Instant};

use bus::msg::tidybot_msgs::{ArmCommand, ArmState, BaseCommand};
use bus::session::loopback_endpoint;
use bus::{Delivery, Node};
use common::{client_when_up, Proc};

/// `stack estop` with `extra` flags; its JSON report.
fn estop(hub: &str, extra: &[&str]) -> serde_json::Value {
    let args = [&["estop", "--mode", "client", "--connect", hub][..], extra].concat();
    let (ok, report) = Proc::stack(&args).finish(Duration::from_secs(60));
    assert!(ok, "stack estop {extra:?} failed: {report}");
    report
}

/// How far the robot moved while the teleoperator streamed commands towards a target away from it for
/// `seconds`: (largest joint change, gripper change, largest base speed), and the arm's last mode.
fn motion_while_driving(teleop: &Node, seconds: f64) -> (f64, f64, f64, u8) {
    let common::Teleoperator {
        base_state,
        arm_state,
        base_cmd,
        arm_cmd,
    } = common::Teleoperator::on(teleop, Delivery::Fifo(4096));
    let before = arm_state
        .recv_timeout(Duration::from_secs(10))
        .expect("the arm reports")
        .msg;
    let end = Instant::now() + Duration::from_secs_f64(seconds);
    while Instant::now() < end {
        let mut target = before.position;
        target[0] += 0.3;
        target[3] += 0.2;
        arm_cmd
            .publish(&mut ArmCommand {
                mode: ArmCommand::MODE_JOINTS,
                source: "teleop".into(),
                joints: target,
                gripper: if before.gripper > 0.5 { 0.0 } else { 1.0 },
                ..Default::default()
            })
            .unwrap();
        base_cmd
            .publish(&mut BaseCommand {
                mode: BaseCommand::MODE_VELOCITY,
                source: "teleop".into(),
                target: [0.2, 0.0, 0.0],
                ..Default::default()
            })
            .unwrap();
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(300));
    let arms = arm_state.drain();
    let last = arms.last().map(|r| r.msg.clone()).unwrap_or(before.clone());
    let joints = before
        .position
        .iter()
        .zip(last.position)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    let speed = base_state
        .drain()
        .iter()
        .map(|r| r.msg.velocity[0].hypot(r.msg.velocity[1]))
        .fold(0.0, f64::max);
    (
        joints,
        (last.gripper - before.gripper).abs(),
        speed,
        last.mode,
    )
}

#[test]
fn the_e_stop_holds_through_a_daemon_restart_and_only_an_operator_frees_it() {
    let mut robot = common::robot_side(&["base", "arm"]);
    let hub = loopback_endpoint(robot.port);
    let (teleop, plan) = (&robot.teleop, &robot.plan);
    let mut arm = robot.daemons.remove("arm");
    let watch = teleop.watch_alive().unwrap();

    // The commands move the robot before the e-stop.
    let (joints, gripper, speed, _) = motion_while_driving(teleop, 1.0);
    assert!(
        joints > 0.01 && speed > 0.05,
        "no motion to stop: {joints} rad, {speed} m/s"
    );
    assert!(gripper > 0.01, "the gripper never moved ({gripper})");

    let engaged = estop(&hub, &["--reason", "test"]);
    assert_eq!(engaged["engaged"], true, "{engaged}");
    let holders = engaged["holders"].to_string();
    assert!(
        holders.contains("arm") && holders.contains("base"),
        "{engaged}"
    );
    std::thread::sleep(Duration::from_millis(800)); // the base brakes to a stop
    let (joints, gripper, speed, mode) = motion_while_driving(teleop, 1.0);
    assert!(
        joints < 1e-6 && gripper < 1e-6 && speed < 1e-6,
        "engaged, yet the arm moved {joints} rad, the gripper {gripper}, the base at {speed} m/s"
    );
    assert_eq!(mode, ArmState::MODE_ESTOP);

    // A restarted arm daemon comes up latched: the base daemon tells it the e-stop is engaged.
    drop(arm.take());
    assert!(
        watch.wait_for("arm", false, Duration::from_secs(30)),
        "the arm daemon did not die"
    );
    arm = Some(common::start_node(plan, "arm"));
    assert!(
        watch.wait_for("arm", true, Duration::from_secs(60)),
        "the arm daemon did not restart"
    );
    let (joints, gripper, _, mode) = motion_while_driving(teleop, 1.0);
    assert!(
        joints < 1e-6 && gripper < 1e-6,
        "restarted, the arm moved {joints} rad, its gripper {gripper}"
    );
    assert_eq!(
        mode,
        ArmState::MODE_ESTOP,
        "the restarted arm daemon is not latched"
    );

    // A viewer may not reset it; an operator may, and still nothing moves until a START.
    let mut viewer = Proc::stack(&[
        "estop",
        "--reset",
        "--mode",
        "client",
        "--connect",
        &hub,
        "--identity",
        "viewer",
    ]);
    let refused = viewer.wait(Duration::from_secs(60));
    assert!(!refused.success(), "a viewer's reset was confirmed");
    let (joints, _, _, mode) = motion_while_driving(teleop, 0.5);
    assert!(
        joints < 1e-6 && mode == ArmState::MODE_ESTOP,
        "a viewer's reset freed the arm"
    );
    let reset = estop(&hub, &["--reset"]);
    assert_eq!(reset["engaged"], false, "{reset}");
    let (joints, _, speed, _) = motion_while_driving(teleop, 1.0);
    assert!(
        joints < 1e-6 && speed < 1e-6,
        "reset without a START, yet the arm moved {joints} rad, the base at {speed} m/s"
    );
    drop(arm);
}

/// The arm's mode once it reports `want`, or its last mode after `limit`.
fn arm_mode_within(teleop: &Node, want: Option<u8>, limit: Duration) -> u8 {
    let states = teleop
        .subscriber::<ArmState>(&teleop.keys().arm_state(), Delivery::Latest(1))
        .unwrap();
    let end = Instant::now() + limit;
    let mut mode = u8::MAX;
    while Instant::now() < end && Some(mode) != want {
        if let Some(r) = states.recv_timeout(Duration::from_millis(200)) {
            mode = r.msg.mode;
        }
    }
    mode
}

/// The arm's mode once it reports ESTOP (or its last after 10 s).
fn arm_latches(teleop: &Node) -> u8 {
    arm_mode_within(teleop, Some(ArmState::MODE_ESTOP), Duration::from_secs(10))
}

/// The arm's mode 1.5 s from now, long after a latch it comes up with or a reset it hears would show.
fn arm_mode_settled(teleop: &Node) -> u8 {
    arm_mode_within(teleop, None, Duration::from_millis(1500))
}

/// The record once it says `engaged` (it is written in the background, moments after the latch changes).
fn record_once(record: &std::path::Path, engaged: bool) -> serde_json::Value {
    let end = Instant::now() + Duration::from_secs(5);
    loop {
        let written: serde_json::Value = std::fs::read(record)
            .ok()
            .and_then(|bytes| serde_json::from_slice(&bytes).ok())
            .unwrap_or_default();
        if written["engaged"] == engaged || Instant::now() > end {
            return written;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn with_a_record_on_disk_the_e_stop_outlives_a_restart_of_every_holder() {
    let port = bus::session::free_loopback_port().unwrap();
    let hub = loopback_endpoint(port);
    let plan = common::robot_plan(port, &["--controller", "teleop", "--max-wall-s", "120"]);
    let _sim = common::start_node(&plan, "sim");
    let teleop = client_when_up("teleop", port, Duration::from_secs(60));
    let watch = teleop.watch_alive().unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let record = tmp.path().join("state/estop-arm.json");
    let record_arg = record.to_str().unwrap();
    // The arm daemon is the e-stop's only holder here: when it is down, nobody remembers the e-stop.
    let start_arm = |with_record: bool| {
        let extra: &[&str] = if with_record {
            &["--estop-file", record_arg]
        } else {
            &[]
        };
        let arm = common::start_node_with(&plan, "arm", extra);
        assert!(
            watch.wait_for("arm", true, Duration::from_secs(60)),
            "the arm never came up"
        );
        arm
    };
    let stop_arm = |arm: Proc| {
        drop(arm); // SIGKILL
        assert!(
            watch.wait_for("arm", false, Duration::from_secs(30)),
            "the arm did not die"
        );
    };

    let arm = start_arm(true);
    let engaged = estop(&hub, &["--reason", "power cut drill"]);
    assert_eq!(engaged["engaged"], true, "{engaged}");
    assert_eq!(arm_latches(&teleop), ArmState::MODE_ESTOP);
    let written = record_once(&record, true);
    assert_eq!(written["engaged"], true, "{written}");
    assert_eq!(written["reason"], "power cut drill", "{written}");
    stop_arm(arm);

    // Without its record a daemon that starts alone has nobody to ask: it comes up free. That is what the
    // record is for.
    let arm = start_arm(false);
    let mode = arm_mode_settled(&teleop);
    assert_ne!(
        mode,
        ArmState::MODE_ESTOP,
        "latched with no record and no peer?"
    );
    stop_arm(arm);

    // With it, it comes up latched, and stays so until an operator resets it.
    let arm = start_arm(true);
    let (joints, gripper, _, mode) = motion_while_driving(&teleop, 1.0);
    assert_eq!(
        mode,
        ArmState::MODE_ESTOP,
        "the record did not latch the restarted arm"
    );
    assert!(
        joints < 1e-6 && gripper < 1e-6,
        "latched, yet it moved {joints} rad, {gripper}"
    );
    let reset = estop(&hub, &["--reset"]);
    assert_eq!(reset["engaged"], false, "{reset}");
    // (It stays stopped until a START, as after any reset: the record is what changed.)
    let written = record_once(&record, false);
    assert_eq!(written["engaged"], false, "{written}");
    stop_arm(arm);

    // The reset is on disk too: the next start is free.
    let arm = start_arm(true);
    let mode = arm_mode_settled(&teleop);
    assert_ne!(mode, ArmState::MODE_ESTOP, "a reset record latched the arm");
    drop(arm);
}
