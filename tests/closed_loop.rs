//! The policy in the loop: scripted-expert demonstrations (`teleop collect`), a `tiny` teacher trained and
//! distilled here, then `stack eval` rolling the consistency policy out in the simulator through the chunk
//! executor's schedule. Chunks arrive and play in order, every rollout is a recording the rerun CLI opens,
//! and the same seeds give the same rollout.

mod common;

use std::path::Path;
use std::time::Duration;

use candle_core::Device;
use common::{binary, Proc};
use policy::config::PolicyConfig;
use policy::fit::{distill, train_teacher, FitOptions, Method};

fn options(steps: usize) -> FitOptions {
    FitOptions {
        steps,
        batch_size: 4,
        seed: 3,
        lr: 1e-3,
        warmup_steps: 1,
        validate_every: 0,
        checkpoint_every: 0,
        validation_every_kth_episode: 0,
        stop_after: None,
    }
}

fn eval(student: &Path, out: &Path) -> serde_json::Value {
    let (ok, summary) = Proc::stack(&[
        "eval",
        "--ckpt",
        student.to_str().unwrap(),
        "--sampler",
        "cp1",
        "--task",
        "lift_cube",
        "--episodes",
        "1",
        "--seed",
        "7",
        "--out",
        out.to_str().unwrap(),
    ])
    .finish(Duration::from_secs(300));
    assert!(ok, "stack eval failed: {summary}");
    summary
}

#[test]
fn a_distilled_policy_drives_the_simulated_robot_and_every_rollout_is_recorded() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("demos");
    let (ok, collected) = Proc::spawn(
        &binary("teleop"),
        &[
            "collect",
            "--expert",
            "--episodes",
            "2",
            "--task",
            "lift_cube",
            "--seed",
            "1000",
            "--out",
            data.to_str().unwrap(),
        ],
    )
    .finish(Duration::from_secs(120));
    assert!(ok && collected["collected"] == 2, "{collected}");

    let config = PolicyConfig::preset("tiny").unwrap();
    let hidden = indicatif::ProgressBar::hidden();
    let teacher = tmp.path().join("teacher");
    train_teacher(
        &config,
        Method::Edm,
        &data,
        &options(3),
        &teacher,
        false,
        &Device::Cpu,
        &hidden,
    )
    .unwrap();
    let student = tmp.path().join("student");
    distill(
        &teacher,
        &data,
        Some(20),
        &options(2),
        &student,
        false,
        &Device::Cpu,
        &hidden,
    )
    .unwrap();

    let out = tmp.path().join("eval");
    let summary = eval(&student, &out);
    assert_eq!(summary["episodes"], 1);
    let p = summary["success_rate"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&p));
    assert!(summary["latency_ms"]["p50"].as_f64().unwrap() > 0.0);

    // Chunks arrived and played in order: every step after the first has an action due (no underruns), one
    // chunk per n_action_steps = 8 steps, and nothing was refused.
    let steps = summary["results"][0]["steps"].as_u64().unwrap();
    let ex = &summary["executor"];
    assert_eq!(ex["chunks_refused"], 0, "{ex}");
    assert_eq!(ex["underruns"], 0, "{ex}");
    assert_eq!(ex["actions_played"].as_u64().unwrap(), steps, "{ex}");
    assert_eq!(
        ex["chunks_accepted"].as_u64().unwrap(),
        steps.div_ceil(8),
        "{ex}"
    );
    assert_eq!(
        ex["actions_skipped"], 0,
        "simulated time waits for inference: {ex}"
    );

    let recording = summary["recordings"][0].as_str().unwrap();
    assert!(Path::new(recording).starts_with(&out));
    let listing =
        replay::verify::rrd_with_rerun_cli(Path::new(recording), &replay::verify::default_rerun())
            .unwrap();
    for entity in [
        "camera/wrist",
        "state/gripper",
        "action/arm_pos_z",
        "world/predicted/tool_path",
        "policy/latency_ms",
        "events",
    ] {
        assert!(
            listing.contains(entity),
            "{entity} missing from {recording}"
        );
    }

    // Simulated time stands still during inference: the same seeds give the same rollout, however long
    // each chunk took.
    let again = eval(&student, &tmp.path().join("eval-again"));
    assert_eq!(
        again["results"][0]["digest"],
        summary["results"][0]["digest"]
    );
    assert_eq!(
        again["results"][0]["success"],
        summary["results"][0]["success"]
    );
    assert_eq!(again["executor"], summary["executor"]);
}

#[test]
fn the_readme_demo_runs_the_committed_checkpoint() {
    let ckpt = Path::new(env!("CARGO_MANIFEST_DIR")).join("checkpoints/lite-cp-lift-cube");
    let loaded = policy::checkpoint::Checkpoint::load(&ckpt, &Device::Cpu).unwrap();
    assert_eq!(
        loaded.meta.kind,
        policy::checkpoint::NetworkKind::ConsistencyStudent
    );
    let size: u64 = std::fs::read_dir(&ckpt)
        .unwrap()
        .map(|e| e.unwrap().metadata().unwrap().len())
        .sum();
    assert!(size <= 30 << 20, "the committed checkpoint is {size} bytes");
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("demo");
    let (ok, summary) = Proc::stack(&["demo", "--episodes", "1", "--out", out.to_str().unwrap()])
        .finish(Duration::from_secs(300));
    assert!(ok, "{summary}");
    assert_eq!(summary["episodes"], 1);
    assert_eq!(summary["sampler"], "cp1");
    assert!(Path::new(summary["recordings"][0].as_str().unwrap()).is_file());
}
