//! The e-stop as an operator uses it (issue 27), on the robot side as the README starts it (`sim serve`,
//! `base run`, `arm run` as processes) with this test as the teleoperator: `stack estop` engages it and the
//! teleoperator's commands then move nothing (joints within 1e-6 rad, the gripper within 1e-6 of its travel,
//! the base still); an arm daemon killed with SIGKILL and started again comes up latched, because the base
//! daemon still holds the e-stop and answers it; `stack estop --reset` frees both, and still nothing moves
//! until an operator STARTs an episode.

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
    let port = bus::session::free_loopback_port().unwrap();
    let hub = loopback_endpoint(port);
    let plan = common::robot_plan(port, &["--controller", "teleop", "--max-wall-s", "120"]);
    let _sim = common::start_node(&plan, "sim");
    let teleop = client_when_up("teleop", port, Duration::from_secs(60));
    let _base = common::start_node(&plan, "base");
    let mut arm = Some(common::start_node(&plan, "arm"));
    let _alive = teleop.declare_alive().unwrap();
    let watch = teleop.watch_alive().unwrap();
    for node in ["sim", "base", "arm"] {
        assert!(
            watch.wait_for(node, true, Duration::from_secs(60)),
            "{node} never came up"
        );
    }

    // The commands move the robot before the e-stop.
    let (joints, gripper, speed, _) = motion_while_driving(&teleop, 1.0);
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
    let (joints, gripper, speed, mode) = motion_while_driving(&teleop, 1.0);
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
    arm = Some(common::start_node(&plan, "arm"));
    assert!(
        watch.wait_for("arm", true, Duration::from_secs(60)),
        "the arm daemon did not restart"
    );
    let (joints, gripper, _, mode) = motion_while_driving(&teleop, 1.0);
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
    let (joints, _, _, mode) = motion_while_driving(&teleop, 0.5);
    assert!(
        joints < 1e-6 && mode == ArmState::MODE_ESTOP,
        "a viewer's reset freed the arm"
    );
    let reset = estop(&hub, &["--reset"]);
    assert_eq!(reset["engaged"], false, "{reset}");
    let (joints, _, speed, _) = motion_while_driving(&teleop, 1.0);
    assert!(
        joints < 1e-6 && speed < 1e-6,
        "reset without a START, yet the arm moved {joints} rad, the base at {speed} m/s"
    );
    drop(arm);
}
