//! `arm fk` as a user runs it: one JSON object on stdout, clear errors on bad input.

use std::process::Command;

fn arm(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_arm"))
        .args(args)
        .output()
        .expect("arm runs")
}

fn pose(args: &[&str]) -> ([f64; 3], [f64; 4]) {
    let out = arm(args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let p: Vec<f64> = serde_json::from_value(v["position"].clone()).unwrap();
    let q: Vec<f64> = serde_json::from_value(v["quaternion"].clone()).unwrap();
    (p.try_into().unwrap(), q.try_into().unwrap())
}

const HOME: [&str; 8] = ["fk", "0", "0.26", "3.14", "-2.27", "0", "0.96", "1.57"];

#[test]
fn home_pose_in_both_frames() {
    let (tool, q) = pose(&HOME);
    let want = [0.576100, 0.002172, 0.434285];
    for i in 0..3 {
        assert!((tool[i] - want[i]).abs() < 5e-5, "{tool:?}");
    }
    assert!(q[3] >= 0.0);
    let mut flange = HOME.to_vec();
    flange.extend(["--frame", "end_effector_link"]);
    let (ee, _) = pose(&flange);
    assert!((ee[0] - 0.456100).abs() < 5e-5, "{ee:?}");
}

#[test]
fn bad_input_is_a_clear_error() {
    let out = arm(&["fk", "0", "0", "0", "0", "0", "0", "nan"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("finite"));

    let out = arm(&["fk", "0", "0", "0"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("7 values required"));

    let mut bad_frame = HOME.to_vec();
    bad_frame.extend(["--frame", "wrist"]);
    let out = arm(&bad_frame);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("unknown arm frame"));
}

#[test]
fn a_limit_that_would_turn_a_check_off_is_refused_at_start() {
    // `step > NaN` is never true: taken, `--max-tool-step-m nan` would accept any step.
    for bad in ["nan", "inf", "0", "-0.5"] {
        let out = arm(&["run", &format!("--max-tool-step-m={bad}")]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{bad} taken");
        assert!(stderr.contains("positive, finite"), "{bad}: {stderr}");
    }
}
