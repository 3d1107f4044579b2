//! A process of a lock-stepped `stack eval` of the committed student killed (SIGKILL) mid-rollout: the
//! policy server or the executor fails that episode only (the daemons hold the robot) and is started again
//! for the next one; the simulator (the robot and its router) ends the evaluation at once, naming it, with
//! the finished episodes kept; the launcher itself takes every process it started with it.

mod common;

use std::path::Path;
use std::time::Duration;

/// Two episodes, process `name` (`what` in the failure) killed in the first: only that episode fails, the
/// process is started again and the second runs, with chunks.
fn killing_fails_only_that_episode(name: &str, what: &str) {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("eval");
    let eval = common::eval_rolling(&out, "2", &[]);
    let summary = common::kill_mid_rollout(eval, name, what);
    let first = &summary["results"][0];
    assert!(Path::new(first["recording"].as_str().unwrap()).is_file());
    let second = &summary["results"][1];
    assert!(second["failure"].is_null(), "{second}");
    assert!(second["chunks"].as_u64().unwrap() > 0, "{second}");
    assert!(
        out.join(format!("logs/{name}.1.log")).is_file(),
        "{what} was restarted"
    );
}

#[test]
fn killing_the_policy_server_stops_the_robot_and_fails_only_that_episode() {
    killing_fails_only_that_episode("policy", "the policy server");
}

#[test]
fn killing_the_executor_stops_the_robot_and_fails_only_that_episode() {
    // The process that plays the chunks dies mid-motion: the daemons' watchdog holds the robot.
    killing_fails_only_that_episode("executor", "the executor");
}

#[test]
fn killing_the_simulator_ends_the_evaluation_at_once_naming_it() {
    // The robot and its router gone: nothing can go on, and the operator is told which process it was
    // (not, a minute later, that the recorder did not report).
    let tmp = tempfile::tempdir().unwrap();
    let (out, stderr) = (tmp.path().join("eval"), tmp.path().join("stderr"));
    let file = std::fs::File::create(&stderr).unwrap();
    let eval = common::eval_rolling_to(&out, "3", &[], file.into());
    common::kill_the_simulator_mid_rollout(eval, &out, &stderr, Duration::from_secs(10));
}

#[test]
fn killing_the_evaluation_stops_every_process_it_started() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("eval");
    let mut eval = common::eval_rolling(&out, "1", &[]);
    let pid = eval.child().id();
    let started = common::children(pid);
    let names: Vec<&str> = started.iter().map(|(_, n)| n.as_str()).collect();
    for name in ["sim", "base", "arm", "executor", "policy", "replay"] {
        assert!(names.contains(&name), "no {name} among {names:?}");
    }
    // SIGKILL: the launcher runs no destructor, so only the parent-death signal can stop its children.
    eval.child().kill().unwrap();
    eval.child().wait().unwrap();
    let deadline = std::time::Instant::now() + Duration::from_secs(20);
    loop {
        let left: Vec<&(u32, String)> = started
            .iter()
            .filter(|(p, _)| common::running(*p))
            .collect();
        if left.is_empty() {
            break;
        }
        assert!(
            std::time::Instant::now() < deadline,
            "still running 20 s after the launcher was killed: {left:?}"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}
