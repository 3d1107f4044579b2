//! A daemon killed (SIGKILL) mid-motion, on the robot side as the README starts it (`sim serve`, `base run`,
//! `arm run` as processes), with this test as the teleoperator driving the base at speed and the arm along a
//! joint move. What stops the robot then is its low-level controllers (here the simulator standing in for
//! them, as the Gen3's and the base's motor controllers do on hardware): a base velocity command times out
//! and the base brakes within its deceleration limit; a joint target left standing is one to stop at. The
//! test measures both on the hardware's own state (`hw/*/state`), not on the dead daemon's.

mod common;

use std::time::{Duration, Instant};

use bus::msg::tidybot_msgs::{ArmCommand, ArmState, BaseCommand, BaseState};
use bus::{Delivery, Node, Received, Subscriber};
use common::{client_when_up, Proc};

/// The simulator's base velocity command timeout (`sim::server::ServerConfig::default`).
const BASE_COMMAND_TIMEOUT_S: f64 = 0.25;
/// The base's translational deceleration limit (m/s^2), `sim::robot`'s base limits.
const BASE_DECELERATION: f64 = 0.5;

/// The robot side with both daemons, and a viewer's session on it.
fn robot() -> (common::RobotSide, Node) {
    let robot = common::robot_side(&["base", "arm"]);
    let viewer = client_when_up("viewer", robot.port, Duration::from_secs(60));
    (robot, viewer)
}

/// The hardware's own state stream `part` (`base` or `arm`), as the simulator publishes it.
fn hw_state<M: bus::Message>(viewer: &Node, part: &str) -> Subscriber<M> {
    let key = viewer.keys().hw(part, "state").unwrap();
    viewer.subscriber(&key, Delivery::Fifo(8192)).unwrap()
}

/// SIGKILL (what `Child::kill` sends), then reaped.
fn kill(mut process: Proc) {
    process.child().kill().unwrap();
    process.child().wait().unwrap();
}

/// Streams the teleoperator's command `publish` every 20 ms until `done` says so (or `limit` passes).
fn drive_until(publish: &mut dyn FnMut(), limit: Duration, mut done: impl FnMut() -> bool) -> bool {
    let end = Instant::now() + limit;
    while Instant::now() < end {
        publish();
        if done() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    false
}

#[test]
fn a_base_daemon_killed_at_speed_leaves_the_base_braking_to_a_stop() {
    let (mut robot, viewer) = robot();
    let states: Subscriber<BaseState> = hw_state(&viewer, "base");
    let teleop = common::Teleoperator::on(&robot.teleop, Delivery::Latest(1));
    let mut forward = || {
        teleop
            .base_cmd
            .publish(&mut BaseCommand {
                mode: BaseCommand::MODE_VELOCITY,
                source: "teleop".into(),
                target: [0.5, 0.0, 0.0],
                ..Default::default()
            })
            .unwrap();
    };
    let mut newest: Option<BaseState> = None;
    let at_speed = drive_until(&mut forward, Duration::from_secs(10), || {
        if let Some(r) = states.drain().pop() {
            newest = Some(r.msg);
        }
        newest.as_ref().is_some_and(|s| s.velocity[0] > 0.45)
    });
    assert!(at_speed, "the base never reached speed: {newest:?}");
    kill(robot.daemons.remove("base").unwrap());
    let killed = states.drain().pop().map_or(newest.unwrap(), |r| r.msg);
    // The teleoperator goes on commanding: nobody is there to pass it on.
    drive_until(&mut forward, Duration::from_millis(2000), || false);
    let after: Vec<Received<BaseState>> = states.drain();
    let last = &after.last().expect("the hardware still reports").msg;
    let v = killed.velocity[0];
    // The command times out on the simulator's tick (10 ms), then it brakes.
    let bound = v * (BASE_COMMAND_TIMEOUT_S + 0.01) + v * v / (2.0 * BASE_DECELERATION) + 0.02;
    let travelled = last.pose[0] - killed.pose[0];
    eprintln!("base killed at {v:.3} m/s: travelled {travelled:.3} m (bound {bound:.3} m)");
    assert!(
        travelled <= bound,
        "travelled {travelled:.3} m after the kill at {v:.2} m/s (bound {bound:.3} m)"
    );
    assert!(
        last.velocity.iter().all(|v| v.abs() < 1e-6),
        "still moving: {:?}",
        last.velocity
    );
    // It did not stop dead either: it braked (a stop from 0.5 m/s within one tick would be a crash).
    assert!(
        travelled > v * v / (2.0 * BASE_DECELERATION) * 0.5,
        "{travelled}"
    );
}

#[test]
fn an_arm_daemon_killed_mid_move_leaves_the_arm_stopped_at_its_last_target() {
    let (mut robot, viewer) = robot();
    let states: Subscriber<ArmState> = hw_state(&viewer, "arm");
    let teleop = common::Teleoperator::on(&robot.teleop, Delivery::Latest(1));
    let start = states
        .recv_timeout(Duration::from_secs(10))
        .expect("the arm reports")
        .msg;
    let mut target = start.position;
    target[0] += 1.0;
    let mut towards = || {
        teleop
            .arm_cmd
            .publish(&mut ArmCommand {
                mode: ArmCommand::MODE_JOINTS,
                source: "teleop".into(),
                joints: target,
                gripper: start.gripper,
                ..Default::default()
            })
            .unwrap();
    };
    let mut newest = start.clone();
    let moving = drive_until(&mut towards, Duration::from_secs(10), || {
        if let Some(r) = states.drain().pop() {
            newest = r.msg;
        }
        newest.velocity[0].abs() > 0.2 && (newest.position[0] - start.position[0]).abs() > 0.1
    });
    assert!(moving, "the arm never moved: {newest:?}");
    kill(robot.daemons.remove("arm").unwrap());
    let killed = states.drain().pop().map_or(newest, |r| r.msg);
    drive_until(&mut towards, Duration::from_millis(1500), || false);
    let after: Vec<ArmState> = states.drain().into_iter().map(|r| r.msg).collect();
    let last = after.last().expect("the hardware still reports").clone();
    for i in 0..7 {
        let v = killed.velocity[i];
        // The last target the daemon sent is at most one control period ahead on its trajectory; the servo
        // brakes within the joint's acceleration limit, overshooting it by the braking distance, and comes
        // back to it (plus a few milliradians).
        let bound = v.abs() * 0.05 + v * v / (2.0 * arm::joints::ACCELERATION_LIMITS[i]) + 0.01;
        let excursion = after
            .iter()
            .map(|s| (s.position[i] - killed.position[i]).abs())
            .fold(0.0, f64::max);
        let rest = (last.position[i] - killed.position[i]).abs();
        eprintln!(
            "joint {i} killed at {v:.3} rad/s: went {excursion:.4} rad at most (bound {bound:.4}), came to \
             rest {rest:.4} rad from there"
        );
        assert!(
            excursion <= bound,
            "joint {i} went {excursion:.4} rad after the kill at {v:.3} rad/s (bound {bound:.4})"
        );
        assert!(
            rest <= v.abs() * 0.05 + 0.01,
            "joint {i} came to rest {rest:.4} rad away, not at the last target"
        );
    }
    assert!(
        (last.position[0] - target[0]).abs() > 0.1,
        "the arm went on to the teleoperator's target after its daemon died"
    );
    assert!(
        last.velocity.iter().all(|v| v.abs() < 1e-6),
        "still moving: {:?}",
        last.velocity
    );
}
