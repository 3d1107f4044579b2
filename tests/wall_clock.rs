//! The committed consistency policy over the distributed stack on the wall clock (`stack eval --clock
//! real`): nothing lock-stepped, inference taking the time it takes, the executor playing rows on their due
//! times. A server slowed on purpose (`--inject-delay-ms`) exercises the executor's latency handling: under
//! one period of delay nothing underruns; at three periods the rows computed for instants already gone are
//! skipped as stale and no row is played after the next one was due; a killed server leaves the daemons
//! holding the robot.
//!
//! One session at a time (`ONE_AT_A_TIME`): each is seven processes acting on the wall clock, and two on
//! this 2-core machine would measure each other.

mod common;

use std::path::Path;
use std::sync::Mutex;
use std::time::Duration;

use common::Proc;

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

/// The policy period (s) in ms.
const PERIOD_MS: f64 = 100.0;

/// `stack eval --clock real` of the committed checkpoint on one `lift_cube` scene with `extra`.
fn eval_on_the_wall_clock(out: &Path, extra: &[&str]) -> serde_json::Value {
    let ckpt = Path::new(env!("CARGO_MANIFEST_DIR")).join("checkpoints/lite-cp-lift-cube");
    let args = [
        "eval",
        "--clock",
        "real",
        "--ckpt",
        ckpt.to_str().unwrap(),
        "--sampler",
        "cp1",
        "--n-action-steps",
        "14",
        "--task",
        "lift_cube",
        "--episodes",
        "1",
        "--seed",
        "72000",
        "--out",
        out.to_str().unwrap(),
    ];
    let (ok, summary) = Proc::stack(&[&args[..], extra].concat()).finish(Duration::from_secs(300));
    assert!(ok, "stack eval --clock real failed: {summary}");
    assert_eq!(summary["clock"], "real", "{summary}");
    summary
}

fn percentile(summary: &serde_json::Value, series: &str, q: &str) -> f64 {
    summary["wall_clock"][series][q]
        .as_f64()
        .unwrap_or_else(|| panic!("no {series} {q} in {}", summary["wall_clock"]))
}

#[test]
fn a_server_under_one_period_late_never_leaves_the_robot_without_a_row() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let tmp = tempfile::tempdir().unwrap();
    let summary = eval_on_the_wall_clock(&tmp.path().join("eval"), &["--inject-delay-ms", "50"]);
    let executor = &summary["executor"];
    assert!(
        executor["chunks_accepted"].as_u64().unwrap() >= 2,
        "{executor}"
    );
    assert_eq!(executor["underruns"], 0, "{executor}");
    // Each chunk's first row goes out after the injected delay and within the period after it.
    let latency_p50 = percentile(&summary, "obs_to_action_ms", "p50");
    assert!(latency_p50 >= 50.0, "{}", summary["wall_clock"]);
    assert!(
        percentile(&summary, "obs_to_action_ms", "max") < 50.0 + 2.0 * PERIOD_MS,
        "{}",
        summary["wall_clock"]
    );
    // No row was played after the next one was due.
    assert!(
        percentile(&summary, "lateness_ms", "max") < PERIOD_MS,
        "{}",
        summary["wall_clock"]
    );
    for daemon in ["sim", "arm", "base"] {
        assert!(
            summary["wall_clock"]["jitter_ms"][daemon]["n"]
                .as_u64()
                .unwrap()
                > 100,
            "{daemon} jitter not measured: {}",
            summary["wall_clock"]
        );
    }
    assert!(Path::new(summary["recordings"][0].as_str().unwrap()).is_file());
}

#[test]
fn a_server_three_periods_late_has_its_stale_rows_skipped_never_played_late() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let tmp = tempfile::tempdir().unwrap();
    let summary = eval_on_the_wall_clock(&tmp.path().join("eval"), &["--inject-delay-ms", "300"]);
    let executor = &summary["executor"];
    let chunks = executor["chunks_accepted"].as_u64().unwrap();
    assert!(chunks >= 2, "{executor}");
    // The rows due while a chunk was being computed (three of each) are skipped, not played late.
    assert!(
        executor["actions_skipped"].as_u64().unwrap() >= 3 * chunks,
        "{executor}"
    );
    assert!(
        percentile(&summary, "obs_to_action_ms", "p50") >= 300.0,
        "{}",
        summary["wall_clock"]
    );
    assert!(
        percentile(&summary, "lateness_ms", "max") < PERIOD_MS,
        "{}",
        summary["wall_clock"]
    );
}

#[test]
fn killing_the_policy_server_on_the_wall_clock_leaves_the_robot_held() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("eval");
    let mut eval = common::eval_rolling(&out, "1", &["--clock", "real", "--n-action-steps", "14"]);
    let pid = eval.child().id();
    std::thread::sleep(Duration::from_millis(1500));
    let servers = common::children_named(pid, "policy");
    assert_eq!(servers.len(), 1, "one policy server: {servers:?}");
    let killed = std::process::Command::new("kill")
        .args(["-KILL", &servers[0].to_string()])
        .status()
        .unwrap();
    assert!(killed.success());
    let (ok, summary) = eval.finish(Duration::from_secs(300));
    assert!(ok, "{summary}");
    let first = &summary["results"][0];
    assert_eq!(first["success"], false, "{first}");
    assert!(
        first["failure"].as_str().unwrap().contains("policy server"),
        "{first}"
    );
    assert_eq!(
        first["robot_held"], true,
        "the daemons stopped the robot: {first}"
    );
}

/// Whether this machine lets the test make network namespaces (root and iproute2).
fn netns_available() -> bool {
    let probe = format!("tb-probe-{}", std::process::id());
    let made = std::process::Command::new("ip")
        .args(["netns", "add", &probe])
        .output()
        .is_ok_and(|o| o.status.success());
    if made {
        let _ = std::process::Command::new("ip")
            .args(["netns", "del", &probe])
            .status();
    }
    made
}

#[test]
fn the_policy_on_its_own_host_across_a_delayed_link_keeps_the_robot_supplied() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    if !netns_available() {
        eprintln!(
            "SKIPPED the_policy_on_its_own_host_across_a_delayed_link_keeps_the_robot_supplied: \
             `ip netns add` is not allowed here (needs root and iproute2)"
        );
        return;
    }
    let before = namespaces();
    let tmp = tempfile::tempdir().unwrap();
    let summary = eval_on_the_wall_clock(
        &tmp.path().join("eval"),
        &[
            "--split-hosts",
            "--link-delay-ms",
            "50",
            "--link-jitter-ms",
            "10",
        ],
    );
    assert_eq!(summary["link"]["delay_ms"], 50.0, "{summary}");
    let executor = &summary["executor"];
    assert!(
        executor["chunks_accepted"].as_u64().unwrap() >= 2,
        "{executor}"
    );
    assert_eq!(executor["underruns"], 0, "{executor}");
    // The frame crossed the link to the laptop and the chunk crossed it back: 50 ms each way at least.
    assert!(
        percentile(&summary, "obs_to_action_ms", "p50") >= 100.0,
        "{}",
        summary["wall_clock"]
    );
    assert!(Path::new(summary["recordings"][0].as_str().unwrap()).is_file());
    // Nothing is left of the two hosts.
    let added: Vec<String> = namespaces().difference(&before).cloned().collect();
    assert!(added.is_empty(), "namespaces left behind: {added:?}");
}

/// The network namespaces that exist now.
fn namespaces() -> std::collections::BTreeSet<String> {
    let out = std::process::Command::new("ip")
        .args(["netns", "list"])
        .output()
        .unwrap();
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| l.split_whitespace().next().map(String::from))
        .collect()
}
