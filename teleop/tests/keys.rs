//! Keyboard teleop against the simulator and both daemons over loopback: the key map's samples through the
//! station move the arm, then the base with the hand staying put in the world, close the gripper, and the
//! episode keys walk the state machine, and Backspace engages the e-stop (u resets it). (The terminal loop around it, `teleop keys`, only reads keys.)

mod common;

use std::time::Duration;

use bus::msg::tidybot_msgs::ArmState;
use bus::Node;
use common::SimRobot;
use teleop::keys::{action_of, Key, KeyAction, KeyPad};
use teleop::station::Station;

/// Presses `key` `times` times, 50 ms apart (a held key's repeat, 0.1 m/s), as `teleop keys` does.
fn press(station: &mut Station, pad: &mut KeyPad, key: Key, times: usize) {
    for _ in 0..times {
        match action_of(key).expect("a mapped key") {
            KeyAction::EStop(engage) => {
                pad.press(KeyAction::EStop(engage));
                station.estop(engage, "the operator's key").unwrap();
            }
            KeyAction::Episode(button) => {
                pad.press(KeyAction::Episode(button));
                station.episode(button).unwrap();
            }
            other => {
                for sample in pad.press(other) {
                    station.sample(sample).unwrap();
                }
            }
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[test]
fn the_keyboard_drives_the_simulated_robot_through_the_station() {
    let robot = SimRobot::start(5);
    let start = robot.tool_at_start;
    let node = Node::open(teleop::station::CONTROLLER, &robot.client()).unwrap();
    let mut station = Station::new(node, "lift_cube", 5).unwrap();
    let mut pad = KeyPad::default();

    press(&mut station, &mut pad, Key::Enter, 1);
    assert_eq!(station.status().episode, "running (teleop)");
    // 20 presses of w: the tool 0.1 m forward; then 20 of Up: the base 0.1 m forward, the tool still.
    press(&mut station, &mut pad, Key::Char('w'), 20);
    press(&mut station, &mut pad, Key::Char(' '), 1);
    press(&mut station, &mut pad, Key::Up, 20);
    // Keep the operator alive while the robot settles.
    for _ in 0..30 {
        station.sample(pad.sample()).unwrap();
        std::thread::sleep(Duration::from_millis(50));
    }
    let (base, arm) = robot.states(Duration::from_millis(100));
    let p = arm.tool_pose.position;
    assert!(
        (base.pose[0] - 0.1).abs() < 0.03 && base.pose[1].abs() < 0.02,
        "base at {:?}",
        base.pose
    );
    let world_x = base.pose[0] + p.x;
    assert!(
        (world_x - (start.x + 0.1)).abs() < 0.03,
        "tool at x {world_x:.3} in the world, started at {:.3}",
        start.x
    );
    assert!((p.z - start.z).abs() < 0.02, "the tool moved in z: {p:?}");
    assert!(arm.gripper > 0.5, "gripper at {}", arm.gripper);

    press(&mut station, &mut pad, Key::Char('x'), 1);
    assert!(
        station.status().episode.starts_with("ended"),
        "{:?}",
        station.status()
    );
    press(&mut station, &mut pad, Key::Char('n'), 1);
    let status = station.status();
    assert_eq!((status.episode.as_str(), status.episode_index), ("idle", 1));
    assert!(status.last_error.is_none(), "{status:?}");

    // Backspace engages the e-stop on the daemons; u resets it.
    press(&mut station, &mut pad, Key::Backspace, 1);
    let (_, arm) = robot.states(Duration::from_millis(300));
    assert_eq!(
        arm.mode,
        ArmState::MODE_ESTOP,
        "the arm daemon did not stop"
    );
    assert!(station.status().estop.is_some(), "{:?}", station.status());
    press(&mut station, &mut pad, Key::Char('u'), 1);
    std::thread::sleep(Duration::from_millis(300));
    assert!(station.status().estop.is_none(), "{:?}", station.status());
}
