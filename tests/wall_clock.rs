//! The committed consistency policy over the distributed stack on the wall clock (`stack eval --clock
//! real`): nothing lock-stepped, inference taking the time it takes, the executor playing rows on their due
//! times. A server slowed on purpose (`--inject-delay-ms`) exercises the executor's latency handling: under
//! one period of delay nothing underruns; at three periods the rows computed for instants already gone are
//! skipped as stale and no row is played after the next one was due; a killed server or executor leaves the
//! daemons holding the robot.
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
    let summary = Proc::stack(&[&args[..], extra].concat())
        .finish_or_show_logs(Duration::from_secs(300), &out.join("logs"));
    assert_eq!(summary["clock"], "real", "{summary}");
    summary
}

/// Asserts that percentile `q` of the summary's wall-clock `series` (ms) lies in `range`.
fn assert_percentile(
    summary: &serde_json::Value,
    series: &str,
    q: &str,
    range: std::ops::Range<f64>,
) {
    let w = &summary["wall_clock"];
    let value = w[series][q]
        .as_f64()
        .unwrap_or_else(|| panic!("no {series} {q} in {w}"));
    assert!(
        range.contains(&value),
        "{series} {q} {value} not in {range:?}: {w}"
    );
}

/// Every row went out before the next one was due, and at least two chunks were played.
fn assert_rows_on_time(summary: &serde_json::Value) -> u64 {
    assert_percentile(summary, "lateness_ms", "max", 0.0..PERIOD_MS);
    let executor = &summary["executor"];
    let chunks = executor["chunks_accepted"].as_u64().unwrap();
    assert!(chunks >= 2, "{executor}");
    chunks
}

#[test]
fn a_server_under_one_period_late_never_leaves_the_robot_without_a_row() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let tmp = tempfile::tempdir().unwrap();
    let summary = eval_on_the_wall_clock(&tmp.path().join("eval"), &["--inject-delay-ms", "50"]);
    assert_rows_on_time(&summary);
    assert_eq!(
        summary["executor"]["underruns"], 0,
        "{}",
        summary["executor"]
    );
    // Each chunk's first row goes out after the injected delay and within the period after it.
    assert_percentile(&summary, "obs_to_action_ms", "p50", 50.0..PERIOD_MS + 50.0);
    assert_percentile(
        &summary,
        "obs_to_action_ms",
        "max",
        50.0..2.0 * PERIOD_MS + 50.0,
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
    let chunks = assert_rows_on_time(&summary);
    // The rows due while a chunk was being computed (three of each) are skipped, not played late.
    let executor = &summary["executor"];
    assert!(
        executor["actions_skipped"].as_u64().unwrap() >= 3 * chunks,
        "{executor}"
    );
    assert_percentile(&summary, "obs_to_action_ms", "p50", 300.0..500.0);
}

/// One wall-clock episode with process `name` (`what` in the failure) killed in it.
fn killing_on_the_wall_clock(name: &str, what: &str) {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("eval");
    let eval = common::eval_rolling(&out, "1", &["--clock", "real", "--n-action-steps", "14"]);
    common::kill_mid_rollout(eval, name, what);
}

#[test]
fn killing_the_policy_server_on_the_wall_clock_leaves_the_robot_held() {
    killing_on_the_wall_clock("policy", "the policy server");
}

#[test]
fn killing_the_executor_on_the_wall_clock_leaves_the_robot_held() {
    killing_on_the_wall_clock("executor", "the executor");
}

#[test]
fn killing_the_simulator_on_the_wall_clock_ends_the_evaluation_at_once_naming_it() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let tmp = tempfile::tempdir().unwrap();
    let (out, stderr) = (tmp.path().join("eval"), tmp.path().join("stderr"));
    let file = std::fs::File::create(&stderr).unwrap();
    let extra = ["--clock", "real", "--n-action-steps", "14"];
    let eval = common::eval_rolling_to(&out, "3", &extra, file.into());
    common::kill_the_simulator_mid_rollout(eval, &out, &stderr, Duration::from_secs(10));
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
    let Some(before) = namespaces_or_skip(
        "the_policy_on_its_own_host_across_a_delayed_link_keeps_the_robot_supplied",
    ) else {
        return;
    };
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
    assert_rows_on_time(&summary);
    assert_eq!(
        summary["executor"]["underruns"], 0,
        "{}",
        summary["executor"]
    );
    // The frame crossed the link to the laptop and the chunk crossed it back: 50 ms each way at least.
    assert_percentile(&summary, "obs_to_action_ms", "p50", 100.0..400.0);
    assert!(Path::new(summary["recordings"][0].as_str().unwrap()).is_file());
    // Nothing is left of the two hosts.
    let added: Vec<String> = namespaces().difference(&before).cloned().collect();
    assert!(added.is_empty(), "namespaces left behind: {added:?}");
}

/// The network namespaces that exist before a two-host test (to find any it leaves behind); None, with
/// the test named as SKIPPED, where namespaces cannot be made here.
fn namespaces_or_skip(test: &str) -> Option<std::collections::BTreeSet<String>> {
    if !netns_available() {
        eprintln!("SKIPPED {test}: `ip netns add` is not allowed here (needs root and iproute2)");
        return None;
    }
    Some(namespaces())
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

#[test]
fn a_comparison_across_the_delayed_link_runs_every_method_there_and_says_so() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let Some(before) = namespaces_or_skip(
        "a_comparison_across_the_delayed_link_runs_every_method_there_and_says_so",
    ) else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let (out, report) = (tmp.path().join("compare"), tmp.path().join("report.md"));
    let student = Path::new(env!("CARGO_MANIFEST_DIR")).join("checkpoints/lite-cp-lift-cube");
    // Only CP-1 (the committed student): the baselines' checkpoints are not committed.
    Proc::stack(&[
        "compare",
        "--ddpm",
        "unused",
        "--teacher",
        "unused",
        "--student",
        student.to_str().unwrap(),
        "--samplers",
        "cp1",
        "--task",
        "lift_cube",
        "--episodes",
        "1",
        "--n-action-steps",
        "14",
        "--clock",
        "real",
        "--split-hosts",
        "--link-delay-ms",
        "20",
        "--out",
        out.to_str().unwrap(),
        "--report",
        report.to_str().unwrap(),
    ])
    .succeed_or_show_logs(Duration::from_secs(300), &out.join("cp1/logs"));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("cp1.json")).unwrap()).unwrap();
    assert_eq!(summary["link"]["delay_ms"], 20.0, "{summary}");
    assert_eq!(summary["clock"], "real", "{summary}");
    assert!(
        report.with_extension("rrd").is_file(),
        "the plots beside the report"
    );
    let report = std::fs::read_to_string(report).unwrap();
    assert!(
        report.contains("with 20 ms (+ up to 0 ms jitter) each way")
            && report.contains("--split-hosts --link-delay-ms 20"),
        "{report}"
    );
    let added: Vec<String> = namespaces().difference(&before).cloned().collect();
    assert!(added.is_empty(), "namespaces left behind: {added:?}");
}
