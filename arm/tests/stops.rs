//! How the arm stops, against the physics: once stopped mid-motion the daemon says on status how long the
//! stop took and how far each joint went, and both must agree with braking at the joints' acceleration limits
//! from the speed the arm had, and with the joint states the test saw itself.

mod common;

use std::time::{Duration, Instant};

use arm::joints::ACCELERATION_LIMITS;
use bus::msg::tidybot_msgs::{ArmState, Status};
use bus::Delivery;
use common::*;

/// The control period of the daemon and the simulator (s).
const PERIOD_S: f64 = 0.01;

fn value<'a>(status: &'a Status, key: &str) -> &'a str {
    status
        .values
        .iter()
        .find(|kv| kv.key == key)
        .unwrap_or_else(|| panic!("no `{key}` in {:?}", status.values))
        .value
        .as_str()
}

fn list(status: &Status, key: &str) -> Vec<f64> {
    value(status, key)
        .split(',')
        .map(|x| x.parse().unwrap())
        .collect()
}

#[test]
fn a_stop_mid_motion_is_reported_and_brakes_within_the_joint_acceleration_limits() {
    let s = setup();
    let observer = bus::Node::open("observer", &s.client).unwrap();
    let states = observer
        .subscriber::<ArmState>(&observer.keys().arm_state(), Delivery::Fifo(4096))
        .unwrap();
    let home = s.latest().tool_pose;
    let target = [home.position.x, home.position.y + 0.3, home.position.z];
    // The controller goes quiet 300 ms into a 30 cm move: the watchdog stops the arm at speed.
    s.stream(
        &tool_command(target, home.orientation.to_xyzw()),
        Duration::from_millis(300),
    );
    let asked = Instant::now();
    let report = loop {
        if let Some(r) = s
            .status
            .drain()
            .into_iter()
            .find(|r| r.msg.code == "arm_stopped")
        {
            break r.msg;
        }
        assert!(asked.elapsed() < Duration::from_secs(5), "no stop report");
        std::thread::sleep(Duration::from_millis(20));
    };
    assert_eq!(value(&report, "reason"), "watchdog");
    let time: f64 = value(&report, "stop_time_s").parse().unwrap();
    let speed = list(&report, "joint_speed_rad_s");
    let travel = list(&report, "joint_travel_rad");
    let fastest = speed.iter().copied().fold(0.0, f64::max);
    assert!(fastest > 0.05, "the arm was barely moving: {speed:?}");
    // Braking from v at a takes v/a and covers v^2/2a; the measured joints trail the commanded ones by a
    // period, so allow two periods at the starting speed.
    let braking_time = (0..7)
        .map(|i| speed[i] / ACCELERATION_LIMITS[i])
        .fold(0.0, f64::max);
    assert!(
        time > 0.0 && time <= braking_time + 3.0 * PERIOD_S,
        "stopped in {time} s; braking at the limits takes {braking_time} s"
    );
    for i in 0..7 {
        let bound =
            speed[i].powi(2) / (2.0 * ACCELERATION_LIMITS[i]) + 2.0 * PERIOD_S * speed[i] + 1e-4;
        assert!(
            travel[i] <= bound,
            "joint {} travelled {} rad after the stop, braking at the limit allows {bound}",
            i + 1,
            travel[i]
        );
    }
    // What the test saw agrees: from the first holding state after the motion on, no joint moves farther than reported.
    let seen: Vec<ArmState> = states.drain().into_iter().map(|r| r.msg).collect();
    let tracking = seen
        .iter()
        .rposition(|st| st.mode == ArmState::MODE_TRACKING)
        .expect("a tracking state");
    let first = tracking + 1;
    assert_eq!(seen[first].mode, ArmState::MODE_HOLDING);
    let rest = seen.last().unwrap();
    assert!(
        rest.velocity.iter().all(|v| v.abs() < 1e-3),
        "{:?}",
        rest.velocity
    );
    for (i, reported) in travel.iter().enumerate() {
        let moved = (rest.position[i] - seen[first].position[i]).abs();
        assert!(
            moved <= reported + 1e-6,
            "joint {} moved {moved} rad after holding began, the report says {reported}",
            i + 1
        );
    }
    // The tool moves no farther than the joints' travel swings it: no point of the Gen3 with its gripper is
    // more than 1.3 m from any joint axis.
    let tool: f64 = value(&report, "tool_travel_m").parse().unwrap();
    let swing: f64 = travel.iter().map(|t| t * 1.3).sum();
    eprintln!("{}: {:?}", report.message, report.values);
    assert!(
        tool > 0.0 && tool <= swing,
        "tool travelled {tool} m while stopping; the joints' travel allows {swing} m"
    );
}
