//! `stack up robot` as a user starts it: every process of the session comes up on the bus, the plan it
//! ran is on record, Ctrl-C (SIGTERM) stops them all, and a process that dies takes the session down with
//! an error naming it. A plan file naming anything but the stack's own programs is refused.

mod common;

use std::io::{BufRead, BufReader};
use std::process::Stdio;
use std::time::{Duration, Instant};

use common::Proc;

/// `stack up robot` on a free port, logging into `logs`; returns it once it says it is up, with its port.
fn up(logs: &std::path::Path) -> (Proc, u16) {
    let port = bus::session::free_loopback_port().unwrap();
    let child = common::command(&common::binary("stack"))
        .args([
            "up",
            "robot",
            "--port",
            &port.to_string(),
            "--max-wall-s",
            "120",
        ])
        .arg("--logs")
        .arg(logs)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut proc = Proc::from(child);
    let stdout = proc.child().stdout.take().unwrap();
    let line = BufReader::new(stdout).lines().next();
    let line = line.expect("stack up said nothing").unwrap();
    let said: serde_json::Value = serde_json::from_str(&line).unwrap();
    assert_eq!(said["up"], true, "{said}");
    (proc, port)
}

#[test]
fn the_robot_session_comes_up_whole_and_stops_whole() {
    let logs = tempfile::tempdir().unwrap();
    let (mut up, port) = up(logs.path());
    let observer = common::client_when_up("viewer", port, Duration::from_secs(30));
    let alive = observer.watch_alive().unwrap();
    for node in ["sim", "base", "arm", "executor"] {
        assert!(
            alive.wait_for(node, true, Duration::from_secs(10)),
            "{node} is not up although stack up said so"
        );
    }
    // What ran is the plan `--print` gives for the same arguments.
    let ran: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(logs.path().join("session.json")).unwrap())
            .unwrap();
    assert_eq!(
        ran,
        common::robot_plan(port, &["--max-wall-s", "120"]),
        "session.json"
    );
    let pid = up.child().id();
    let children: Vec<u32> = common::children(pid).into_iter().map(|(p, _)| p).collect();
    assert_eq!(children.len(), 4, "{:?}", common::children(pid));

    // SAFETY: the pid of a child not yet waited for.
    unsafe { libc::kill(pid as i32, libc::SIGTERM) };
    let status = up.wait(Duration::from_secs(20));
    assert!(status.success(), "stack up ended with {status}");
    let left: Vec<&u32> = children.iter().filter(|c| common::running(**c)).collect();
    assert!(
        left.is_empty(),
        "still running after stack up stopped: {left:?}"
    );
}

#[test]
fn a_process_that_dies_ends_the_session_with_its_name() {
    let logs = tempfile::tempdir().unwrap();
    let (mut up, _) = up(logs.path());
    let pid = up.child().id();
    let arm = common::children_named(pid, "arm");
    assert_eq!(arm.len(), 1, "{:?}", common::children(pid));
    let others: Vec<u32> = ["sim", "base", "executor"]
        .iter()
        .flat_map(|n| common::children_named(pid, n))
        .collect();
    assert_eq!(others.len(), 3, "{:?}", common::children(pid));
    // SAFETY: a pid read from /proc a moment ago, a child of the session.
    unsafe { libc::kill(arm[0] as i32, libc::SIGKILL) };
    let started = Instant::now();
    let status = up.wait(Duration::from_secs(20));
    assert!(!status.success(), "stack up went on without its arm daemon");
    assert!(started.elapsed() < Duration::from_secs(10));
    let left: Vec<&u32> = others.iter().filter(|c| common::running(**c)).collect();
    assert!(left.is_empty(), "left behind: {left:?}");
}

#[test]
fn a_plan_that_names_another_program_is_refused() {
    let port = bus::session::free_loopback_port().unwrap();
    let mut plan = common::robot_plan(port, &[]);
    plan["nodes"][1]["binary"] = "../../bin/sh".into();
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("plan.json");
    std::fs::write(&file, plan.to_string()).unwrap();
    let output = common::command(&common::binary("stack"))
        .args(["up", "--plan", file.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(!output.status.success());
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        stderr.contains("is not the name of one of the stack's programs"),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
}

#[test]
fn a_router_that_fails_at_start_ends_the_session_at_once_naming_it() {
    // A plan whose router cannot start (a flag its version does not know): before, the launcher waited
    // its whole start limit for a router that would never listen.
    let port = bus::session::free_loopback_port().unwrap();
    let mut plan = common::robot_plan(port, &[]);
    assert_eq!(plan["nodes"][0]["name"], "sim", "{plan}");
    plan["nodes"][0]["args"]
        .as_array_mut()
        .unwrap()
        .push("--no-such-flag".into());
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("plan.json");
    std::fs::write(&file, plan.to_string()).unwrap();
    let started = Instant::now();
    let output = common::command(&common::binary("stack"))
        .args(["up", "--plan", file.to_str().unwrap(), "--logs"])
        .arg(dir.path().join("logs"))
        .output()
        .unwrap();
    assert!(!output.status.success());
    assert!(
        started.elapsed() < Duration::from_secs(15),
        "{:?}",
        started.elapsed()
    );
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("sim exited"), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
}
