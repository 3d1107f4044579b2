//! The robot in a recording: an episode `teleop collect` recorded (the mobile task, so the base moves too) is
//! read back with rerun's own reader (rerun-sdk's dataframe API, `tests/python/rrd_robot.py`). It holds every
//! URDF link as an entity and the URDF text; the tool pose composed from the recorded link transforms equals
//! `arm fk` of the recorded joints (1e-6 m) at three steps, and composed from the root it lands on the tool
//! point the recording draws. The newest rerun CLI on PyPI verifies every kind of recording we write.

mod common;

use std::process::Command;
use std::time::Duration;

use common::{binary, Proc};

/// `tests/python/rrd_robot.py ARGS...` with the test venv's python (rerun-sdk and datafusion).
fn read_robot(args: &[&str]) -> serde_json::Value {
    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/rrd_robot.py");
    let out = Command::new(replay::verify::default_python())
        .arg(script)
        .args(args)
        .env("CI", "1")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "rrd_robot.py: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

fn arm_fk(joints: &[f64]) -> serde_json::Value {
    let q: Vec<String> = joints.iter().map(|v| v.to_string()).collect();
    let mut args = vec!["fk"];
    args.extend(q.iter().map(String::as_str));
    let (ok, pose) = Proc::spawn(&binary("arm"), &args).finish(Duration::from_secs(30));
    assert!(ok, "{pose}");
    pose
}

fn distance(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(a, b)| (a - b).powi(2))
        .sum::<f64>()
        .sqrt()
}

fn vector(v: &serde_json::Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

#[test]
fn a_recording_holds_the_robot_and_its_transforms_compose_to_the_arm_fk() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("demo");
    common::collect_expert("cube_to_bin", 7, 1, &data);
    let rrd = data.join("rrd/episode_000000.rrd");
    // The official CLI still verifies the file.
    replay::verify::rrd_with_rerun_cli(&rrd, &replay::verify::default_rerun()).unwrap();

    let steps = ["0", "30", "60"];
    let mut args = vec![rrd.to_str().unwrap(), "base_link", "tool_frame"];
    args.extend(steps);
    let robot = read_robot(&args);

    assert_eq!(robot["urdf"], urdf::TIDYBOT_URDF);
    let links: Vec<&str> = robot["links"]
        .as_array()
        .unwrap()
        .iter()
        .map(|l| l.as_str().unwrap())
        .collect();
    for link in &urdf::RobotModel::tidybot().urdf().links {
        let entity = format!("/{}", link.name);
        assert!(
            links.iter().any(|l| l.ends_with(&entity)),
            "link {} missing from {links:?}",
            link.name
        );
    }

    let mut base_moved = false;
    for step in steps {
        let at = &robot["steps"][step];
        let fk = arm_fk(&vector(&at["joints"]));
        let (recorded, expected) = (&at["pose"], &fk);
        let dp = distance(
            &vector(&recorded["position"]),
            &vector(&expected["position"]),
        );
        assert!(dp < 1e-6, "step {step}: {recorded} vs arm fk {expected}");
        // Same rotation: |<q1, q2>| = 1 (either sign is the same rotation).
        let dot: f64 = vector(&recorded["quaternion"])
            .iter()
            .zip(vector(&expected["quaternion"]))
            .map(|(a, b)| a * b)
            .sum();
        assert!(
            1.0 - dot.abs() < 1e-9,
            "step {step}: {recorded} vs arm fk {expected}"
        );
        // From odom through the base joints the tool is where the recording's tool point is (f32 in both).
        let (world, point) = (vector(&at["in_world"]), vector(&at["world_tool"]));
        let d = distance(&world, &point);
        assert!(
            d < 1e-5,
            "step {step}: tool at {world:?}, drawn at {point:?}"
        );
        // Where the tool would be had the base stayed at the origin: the base joints are in the composition.
        let mut unmoved = vector(&recorded["position"]);
        unmoved[2] += 0.335;
        base_moved |= distance(&world, &unmoved) > 0.05;
    }
    assert!(base_moved, "the base never left the origin: {robot}");
}

#[test]
fn every_kind_of_recording_verifies_with_the_newest_rerun_cli() {
    let python = std::path::PathBuf::from(common::venv_python("rerun-newest"));
    let newest = python.with_file_name("rerun");
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("demo");
    common::collect_expert("lift_cube", 11, 1, &data);
    let shown = tmp.path().join("shown.rrd");
    let (ok, out) = Proc::spawn(
        &binary("replay"),
        &[
            "show",
            data.to_str().unwrap(),
            "0",
            "--out",
            shown.to_str().unwrap(),
        ],
    )
    .finish(Duration::from_secs(60));
    assert!(ok, "{out}");
    // A simulated episode (robot, scene, blueprint) and a dataset episode shown (no robot).
    for rrd in [data.join("rrd/episode_000000.rrd"), shown] {
        let listing = replay::verify::rrd_with_rerun_cli(&rrd, &newest)
            .unwrap_or_else(|e| panic!("{}: {e:#}", rrd.display()));
        assert!(listing.contains("camera/wrist"), "{listing}");
        // The layout travels in every file, as a blueprint store of its own.
        assert!(
            listing.contains("Blueprint,") && listing.contains("ViewportBlueprint:root_container"),
            "no blueprint in {}",
            rrd.display()
        );
    }
}
