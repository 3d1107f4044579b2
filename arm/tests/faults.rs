//! Commands the arm daemon must not carry out although they are well formed and from the controller in
//! charge: stamped in the future (a host's clock stepped, a spoof), older than `safety::MAX_COMMAND_AGE_S`,
//! or held up by a network partition (a loopback TCP proxy between the controller and the router) and
//! delivered when it heals.

mod common;

use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use bus::delay_proxy::{run_partitionable, DelayProxyArgs};
use bus::msg::geometry_msgs::Pose as PoseMsg;
use bus::msg::tidybot_msgs::{ArmState, EStop};
use bus::Time;
use common::*;

fn assert_still(before: &[f64; 7], after: &[f64; 7], what: &str) {
    for i in 0..7 {
        assert!(
            (after[i] - before[i]).abs() < 1e-6,
            "joint {} moved {} rad: {what}",
            i + 1,
            after[i] - before[i]
        );
    }
}

fn position(p: &PoseMsg) -> [f64; 3] {
    [p.position.x, p.position.y, p.position.z]
}

#[test]
fn commands_stamped_in_the_future_or_long_ago_are_refused_and_counted() {
    let s = setup();
    let start = s.latest();
    let target = pre_grasp(&start.tool_pose);
    let clock = s.teleop.as_ref().unwrap().0.clock().clone();
    for (offset_s, why) in [
        (3600.0, "an hour ahead"),
        (0.3, "0.3 s ahead"),
        (-1.0, "a second old"),
    ] {
        for _ in 0..6 {
            let mut cmd = tool_command(target, [1.0, 0.0, 0.0, 0.0]);
            cmd.header.stamp = Time::from_secs_f64(clock.now().as_secs_f64() + offset_s);
            s.cmd.publish_stamped(&cmd).unwrap();
            std::thread::sleep(Duration::from_millis(50));
        }
        std::thread::sleep(Duration::from_millis(100));
        assert_still(&start.position, &s.latest().position, why);
    }
    let codes = s.codes();
    for code in ["command_from_the_future", "stale_command"] {
        assert!(codes.iter().any(|c| c == code), "no `{code}` in {codes:?}");
    }
    // Freshly stamped, the same command is carried out.
    s.stream(
        &tool_command(target, [1.0, 0.0, 0.0, 0.0]),
        Duration::from_secs(3),
    );
    assert!(distance(&s.latest().tool_pose, target) < 0.005);
}

#[test]
fn commands_held_up_by_a_partition_do_not_move_the_arm_once_it_heals() {
    let held = Arc::new(AtomicBool::new(false));
    let stop_proxy = Arc::new(AtomicBool::new(false));
    let proxy_port = bus::session::free_loopback_port().unwrap();
    let (h, stop) = (held.clone(), stop_proxy.clone());
    let s = setup_full(None, false, move |router| {
        let args = DelayProxyArgs {
            listen: SocketAddr::from(([127, 0, 0, 1], proxy_port)),
            upstream: SocketAddr::from(([127, 0, 0, 1], router)),
            delay_ms: 0.0,
            jitter_ms: 0.0,
            seed: 0,
            max_seconds: 120.0,
        };
        std::thread::spawn(move || run_partitionable(&args, &stop, h));
        proxy_port
    });
    let home = s.latest().tool_pose;
    let q = [1.0, 0.0, 0.0, 0.0];
    let a = pre_grasp(&home);
    // Through the proxy the controller drives the arm as ever.
    s.stream(&tool_command(a, q), Duration::from_secs(3));
    let at_a = s.latest();
    assert!(
        distance(&at_a.tool_pose, a) < 0.005,
        "not at {a:?} through the proxy"
    );
    // The link goes down; the controller asks for another pose for 0.6 s and then gives up.
    held.store(true, Ordering::Relaxed);
    let b = [a[0], a[1] + 0.2, a[2]];
    s.stream(&tool_command(b, q), Duration::from_millis(600));
    std::thread::sleep(Duration::from_millis(700));
    let before = s.latest();
    assert_still(&at_a.position, &before.position, "during the partition");
    // It heals: every held command arrives, all older than the daemon takes.
    held.store(false, Ordering::Relaxed);
    std::thread::sleep(Duration::from_millis(1000));
    let after = s.latest();
    assert_still(
        &before.position,
        &after.position,
        "after the partition healed",
    );
    assert!(
        distance(&after.tool_pose, a) < 0.005,
        "moved toward {b:?}: at {:?}",
        position(&after.tool_pose)
    );
    let codes = s.codes();
    assert!(
        codes.iter().any(|c| c == "stale_command"),
        "the held commands never arrived: {codes:?}"
    );
    stop_proxy.store(true, Ordering::Relaxed);
}

#[test]
fn a_real_estop_gets_through_a_flood_of_resets_on_its_key_at_once() {
    // Anyone may engage, so anyone may flood the engage key; what floods it (resets, which it ignores) must
    // not crowd out the operator's engage.
    let s = setup_with(None, true);
    let teleop = &s.teleop.as_ref().unwrap().0;
    let keys = teleop.keys().clone();
    let states = teleop
        .subscriber::<ArmState>(&keys.arm_state(), bus::Delivery::Fifo(4096))
        .unwrap();
    let spoof = EStop {
        engaged: false,
        source: "policy".into(),
        ..Default::default()
    };
    let (stop, flooding) = flood(&s, &keys.estop(), spoof, bus::Qos::COMMAND);
    std::thread::sleep(Duration::from_millis(500));
    let engage = teleop
        .publisher::<EStop>(&keys.estop(), bus::Qos::ESTOP)
        .unwrap();
    states.drain();
    let pressed = std::time::Instant::now();
    engage
        .publish(&mut EStop {
            engaged: true,
            source: "teleop".into(),
            ..Default::default()
        })
        .unwrap();
    let honoured = loop {
        let state = states
            .recv_timeout(Duration::from_secs(2))
            .expect("arm state flows");
        if state.msg.mode == ArmState::MODE_ESTOP {
            break state.arrived - pressed;
        }
        assert!(
            pressed.elapsed() < Duration::from_secs(2),
            "the e-stop never took"
        );
    };
    stop.store(true, Ordering::Relaxed);
    let rate = flooding.join().unwrap() as f64 / (pressed.elapsed().as_secs_f64() + 0.5);
    eprintln!("e-stop honoured {honoured:?} after the press, under a flood of {rate:.0} resets/s");
    assert!(rate > 2000.0, "a flood of only {rate:.0}/s");
    // The daemon checks the latch every period (10 ms) and publishes the state that says so in that period;
    // the rest is the flooded router and two loaded cores (22-42 ms measured with a fuzzer on one of them).
    // An engage crowded out of a first-come inbox, as before, never takes at all.
    assert!(
        honoured < Duration::from_millis(100),
        "the e-stop took {honoured:?} under a flood of {rate:.0} resets/s"
    );
}

#[test]
fn the_controller_flooding_its_own_key_is_taken_once_a_period_and_still_drives() {
    // A controller gone wrong sends its target as fast as it can: the daemon takes its newest command once
    // a control period (counting the rest as superseded, unchecked) and the arm still goes where they say.
    let s = setup_with(None, true);
    let home = s.latest().tool_pose;
    let target = pre_grasp(&home);
    let teleop = &s.teleop.as_ref().unwrap().0;
    let key = teleop.keys().arm_cmd_from("teleop").unwrap();
    let node = bus::Node::open("teleop", &s.client).unwrap();
    let publisher = node
        .publisher::<bus::msg::tidybot_msgs::ArmCommand>(&key, bus::Qos::COMMAND)
        .unwrap();
    let started = std::time::Instant::now();
    let mut sent = 0u64;
    let mut cmd = tool_command(target, [1.0, 0.0, 0.0, 0.0]);
    // 2 kHz, twenty per control period: what the loop can be buried in while the link keeps up (a flood
    // the link cannot carry arrives late, and late commands are refused as stale).
    while started.elapsed() < Duration::from_secs(3) {
        publisher.publish(&mut cmd).unwrap();
        sent += 1;
        std::thread::sleep(Duration::from_micros(500));
    }
    let rate = sent as f64 / started.elapsed().as_secs_f64();
    assert!(rate > 1000.0, "a flood of only {rate:.0}/s");
    let error = distance(&s.latest().tool_pose, target);
    let statuses = s.statuses();
    let codes: Vec<&str> = statuses.iter().map(|s| s.code.as_str()).collect();
    assert!(
        error < 0.005,
        "{error} m from the target under its own flood of {rate:.0}/s: {codes:?}"
    );
    // The rate limit's counter names the source: all but one of the 20 commands of each period were passed
    // over, in the loop or dropped by the inbox on arrival (the status is sent at most once a second, so
    // its count may miss the last second's).
    let per_source = common::superseded_per_source(&statuses);
    let from_teleop = per_source.get("teleop").copied().unwrap_or(0);
    assert!(
        from_teleop as f64 > 0.5 * sent as f64 && from_teleop < sent,
        "{from_teleop} of {sent} commands counted as superseded: {per_source:?}"
    );
}

#[test]
fn a_robot_clock_stepped_an_hour_either_way_mid_motion_holds_the_arm_and_says_why() {
    // The controller's commands keep coming, stamped on its own (correct) clock; the robot's clock jumps.
    // Forward, every command looks an hour old; back, an hour ahead: either way none is taken, and the arm
    // holds within the watchdog period instead of following commands it cannot place in time.
    for (step_s, code) in [
        (HOUR_S, "stale_command"),
        (-HOUR_S, "command_from_the_future"),
    ] {
        let step = Arc::new(std::sync::atomic::AtomicI64::new(0));
        let s = setup_with(Some(step.clone()), false);
        let home = s.latest().tool_pose;
        let target = [home.position.x, home.position.y + 0.3, home.position.z];
        let cmd = tool_command(target, home.orientation.to_xyzw());
        s.stream(&cmd, Duration::from_millis(300));
        step.store(step_s, Ordering::Relaxed);
        s.stream(&cmd, Duration::from_millis(1200));
        let held = s.latest();
        std::thread::sleep(Duration::from_millis(200));
        let later = s.latest();
        assert_eq!(later.mode, ArmState::MODE_HOLDING, "step {step_s} s");
        assert_still(&held.position, &later.position, "commands kept coming");
        assert!(
            distance(&later.tool_pose, target) > 0.02,
            "went on to the target"
        );
        let codes = s.codes();
        assert!(
            codes.iter().any(|c| c == code),
            "step {step_s} s: {codes:?}"
        );
    }
}
