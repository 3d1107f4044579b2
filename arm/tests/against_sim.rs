//! The arm daemon against a real simulator over Zenoh on loopback: tool poses reached, bad commands refused
//! with reasons, holding when the controller dies.

mod common;

use std::sync::atomic::{AtomicI64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use bus::msg::tidybot_msgs::{ArmCommand, ArmState};
use bus::{Delivery, Qos};
use common::*;
#[test]
fn a_commanded_tool_pose_is_reached_within_5_mm_in_3_s() {
    let s = setup();
    let home = s.latest().tool_pose;
    let target = pre_grasp(&home);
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
fn a_clock_stepped_back_an_hour_still_stops_the_arm_on_silence() {
    let step = Arc::new(AtomicI64::new(0));
    let s = setup_with(Some(step.clone()), false);
    let home = s.latest().tool_pose;
    let target = [home.position.x, home.position.y - 0.3, home.position.z];
    let q = home.orientation.to_xyzw();
    s.stream(&tool_command(target, q), Duration::from_millis(400));
    // The driver's clock steps back an hour as the controller goes quiet: the watchdog, on the daemon's
    // own clock, fires all the same.
    step.store(-HOUR_S, Ordering::Relaxed);
    let silent = std::time::Instant::now();
    let held_after = loop {
        let state = s.latest();
        if state.mode == ArmState::MODE_HOLDING {
            break silent.elapsed();
        }
        assert!(
            silent.elapsed() < Duration::from_secs(3),
            "the arm never held after the clock stepped back (mode {})",
            state.mode
        );
    };
    assert!(
        held_after < Duration::from_millis(350),
        "held {held_after:?} after the last command (watchdog 250 ms)"
    );
    std::thread::sleep(Duration::from_millis(1000));
    held_short_of(&s, target);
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
    let held = held_short_of(&s, target);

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
    // A reset on the engage key does nothing; on its own key it resets the e-stop, but the arm stays
    // still under the same commands until an operator starts an episode again.
    estop.publish(&mut reset).unwrap();
    s.stream(&tool_command(target, q), Duration::from_millis(400));
    assert_eq!(s.latest().mode, ArmState::MODE_ESTOP);
    let reset_key = teleop
        .publisher::<bus::msg::tidybot_msgs::EStop>(&teleop.keys().estop_reset(), Qos::COMMAND)
        .unwrap();
    reset_key.publish(&mut reset).unwrap();
    s.codes();
    s.stream(&tool_command(target, q), Duration::from_millis(600));
    let after_reset = s.latest();
    assert_eq!(after_reset.mode, ArmState::MODE_ESTOP);
    assert_eq!(
        after_reset.position, held.position,
        "moved after a reset alone"
    );
    assert!(
        s.codes().iter().any(|c| c == "estop_reset_awaiting_start"),
        "no reason given"
    );
    let mut start = bus::msg::tidybot_msgs::EpisodeEvent {
        kind: bus::msg::tidybot_msgs::EpisodeEvent::START,
        controller: "teleop".into(),
        ..Default::default()
    };
    teleop
        .publisher(&teleop.keys().episode_event(), Qos::COMMAND)
        .unwrap()
        .publish(&mut start)
        .unwrap();
    s.stream(&tool_command(target, q), Duration::from_secs(3));
    assert!(
        distance(&s.latest().tool_pose, target) < 0.005,
        "the arm did not resume after the reset and a START"
    );
}

#[test]
fn a_flood_from_another_source_does_not_starve_the_controller_in_charge() {
    // The daemon keeps the newest few commands of each source: a second controller identity sending as
    // fast as it can on its own key pushes out only its own, and the teleoperator's stream still drives.
    let s = setup_with(None, true);
    let home = s.latest().tool_pose;
    let target = pre_grasp(&home);
    let teleop = &s.teleop.as_ref().unwrap().0;
    let states = teleop
        .subscriber::<ArmState>(&teleop.keys().arm_state(), Delivery::Fifo(4096))
        .unwrap();
    let mut spoof = tool_command(
        [home.position.x, home.position.y, home.position.z + 0.2],
        [1.0, 0.0, 0.0, 0.0],
    );
    spoof.source = "policy".into();
    let key = teleop.keys().arm_cmd_from("policy").unwrap();
    let (stop, flooding) = flood(&s, &key, spoof, Qos::COMMAND);
    let started = std::time::Instant::now();
    s.stream(
        &tool_command(target, [1.0, 0.0, 0.0, 0.0]),
        Duration::from_secs(3),
    );
    let streamed = std::time::Instant::now();
    stop.store(true, Ordering::Relaxed);
    let rate = flooding.join().unwrap() as f64 / started.elapsed().as_secs_f64();
    // How long since the daemon last applied one of the teleoperator's commands (sent every 50 ms), from
    // half a second in to the stream's end (after it, the age grows as it should): with every one applied,
    // under 50 ms plus a control period or two (here about 0.04 s at a 22 kHz flood; with the oldest-first
    // inbox of before, 0.33 s). The bound sits between the two: on two cores also running the flooder, the
    // router and the simulator, a CI run has read 0.14 and 0.16 s with every command still applied.
    let mut ages: Vec<f64> = states
        .drain()
        .into_iter()
        .filter(|r| r.arrived > started + Duration::from_millis(500) && r.arrived < streamed)
        .map(|r| r.msg.command_age_s)
        .collect();
    ages.sort_by(f64::total_cmp);
    let p95 = ages[ages.len() * 95 / 100];
    assert!(
        p95 < 0.2,
        "under a flood of {rate:.0} commands/s the teleoperator's commands are applied late or not at \
         all: 95th percentile of the command age {p95:.3} s over {} states",
        ages.len()
    );
    let error = distance(&s.latest().tool_pose, target);
    assert!(
        error < 0.005,
        "under a flood of {rate:.0} commands/s the tool is {error} m from the teleoperator's target"
    );
    let statuses = s.statuses();
    assert!(
        statuses.iter().any(|s| s.code == "not_controller"),
        "the flood reached the daemon"
    );
    // The rate limit's counters say whose flood it was: the spoofer's, not the teleoperator's (one command
    // per 50 ms, less than one per control period; two may share a period when the loop runs late).
    let per_source = common::superseded_per_source(&statuses);
    let spoofed = per_source.get("policy").copied().unwrap_or(0);
    assert!(spoofed > 100, "flood counted {spoofed}: {per_source:?}");
    let teleop = per_source.get("teleop").copied().unwrap_or(0);
    assert!(teleop * 20 < spoofed, "{per_source:?}");
}
