//! The policy in the loop: scripted-expert demonstrations (`teleop collect`), a `tiny` teacher trained and
//! distilled here, then `stack eval` rolling the consistency policy out over the distributed stack (sim,
//! base, arm, executor and policy server as processes on Zenoh, lock-stepped on simulated time) and in one
//! process. Chunks arrive and play in order, every rollout is a recording the rerun CLI opens, and the same
//! seeds give the same rollout. (A process killed mid-rollout: tests/process_loss.rs.)

mod common;

use std::path::Path;
use std::time::Duration;

use candle_core::Device;
use common::Proc;
use policy::config::PolicyConfig;
use policy::fit::{distill, train_teacher, FitOptions, Method};
use policy::overrides::StudentOverrides;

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
        keep_every: 0,
    }
}

/// `stack eval` of `student` on one `lift_cube` scene (seed 7) into `out`, then `extra` (CP-1 unless `extra`
/// names a sampler).
fn eval_args<'a>(student: &'a Path, out: &'a Path, extra: &[&'a str]) -> Vec<&'a str> {
    let sampler: &[&str] = match extra.contains(&"--sampler") {
        true => &[],
        false => &["--sampler", "cp1"],
    };
    let args = [
        "eval",
        "--ckpt",
        student.to_str().unwrap(),
        "--task",
        "lift_cube",
        "--episodes",
        "1",
        "--seed",
        "7",
        "--out",
        out.to_str().unwrap(),
    ];
    [&args[..], sampler, extra].concat()
}

fn eval(student: &Path, out: &Path, extra: &[&str]) -> serde_json::Value {
    let (ok, summary) =
        Proc::stack(&eval_args(student, out, extra)).finish(Duration::from_secs(300));
    assert!(ok, "stack eval failed: {summary}");
    summary
}

/// The recording lists the entities a review needs (checked with the official rerun CLI).
fn assert_recording(summary: &serde_json::Value, out: &Path) {
    let recording = summary["recordings"][0].as_str().unwrap();
    assert!(Path::new(recording).starts_with(out));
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
        "world/scene/cube",
        "world/scene/bin",
        "world/robot/odom/base_x_link",
        "robot/joints/joint_1",
    ] {
        assert!(
            listing.contains(entity),
            "{entity} missing from {recording}"
        );
    }
}

#[test]
fn a_distilled_policy_drives_the_simulated_robot_and_every_rollout_is_recorded() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("demos");
    common::collect_expert("lift_cube", 1000, 2, &data);

    // Six rows per chunk rather than the presets' eight: the executor must take its schedule from the
    // checkpoint, as the policy server does, or every chunk would overlap the one before.
    let mut config = PolicyConfig::preset("tiny").unwrap();
    config.n_action_steps = 6;
    let rows = config.n_action_steps as u64;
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
        &StudentOverrides {
            bins: Some(20),
            ..Default::default()
        },
        &options(2),
        &student,
        false,
        &Device::Cpu,
        &hidden,
    )
    .unwrap();

    // The distributed stack: chunks arrive and play one per period, in order and on time: after the
    // episode's first chunk every period has its action (no underruns, nothing skipped), nothing refused.
    let out = tmp.path().join("eval");
    let summary = eval(&student, &out, &[]);
    assert_eq!(summary["episodes"], 1);
    let p = summary["success_rate"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&p));
    assert!(summary["latency_ms"]["p50"].as_f64().unwrap() > 0.0);
    let result = &summary["results"][0];
    assert!(result["failure"].is_null(), "{result}");
    assert_judged(&summary);
    let steps = result["steps"].as_u64().unwrap();
    let ex = &summary["executor"];
    assert_eq!(ex["chunks_refused"], 0, "{ex}");
    assert_eq!(ex["underruns"], 0, "{ex}");
    assert_eq!(ex["actions_skipped"], 0, "{ex}");
    assert_eq!(ex["overlaps"], 0, "{ex}");
    assert_eq!(ex["reserve_ticks"], 0, "{ex}");
    // The first frame (step 1) brings the first chunk; from then on one action per period up to the last
    // frame, where the episode is judged over.
    assert_eq!(ex["actions_played"].as_u64().unwrap(), steps - 1, "{ex}");
    assert!(
        result["chunks"].as_u64().unwrap() >= (steps - 1) / rows,
        "{result}"
    );
    assert_recording(&summary, &out);
    assert_eq!(summary["n_action_steps"], rows);

    // A shorter execution horizon at deployment: policy server and executor both switch to it.
    let short = eval(
        &student,
        &tmp.path().join("eval-horizon-4"),
        &["--n-action-steps", "4"],
    );
    assert_eq!(short["n_action_steps"], 4);
    let ex = &short["executor"];
    assert_eq!(ex["overlaps"], 0, "{ex}");
    assert_eq!(ex["reserve_ticks"], 0, "{ex}");
    assert_eq!(ex["underruns"], 0, "{ex}");
    let short_steps = short["results"][0]["steps"].as_u64().unwrap();
    assert!(
        short["results"][0]["chunks"].as_u64().unwrap() >= (short_steps - 1) / 4,
        "{short}"
    );

    // Two episodes with a chunk on every frame, so the first episode's last (judged) frame has one too:
    // that chunk belongs to the old scene and is never played in the new one.
    let two_out = tmp.path().join("eval-two-episodes");
    let mut args = eval_args(&student, &two_out, &["--n-action-steps", "1"]);
    let episodes = args.iter().position(|a| *a == "--episodes").unwrap();
    args[episodes + 1] = "2";
    let (ok, two) = Proc::stack(&args).finish(Duration::from_secs(300));
    assert!(ok, "stack eval failed: {two}");
    let ex = &two["executor"];
    assert_eq!(ex["overlaps"], 0, "{ex}");
    let frames_after_the_first: u64 = two["results"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["steps"].as_u64().unwrap() - 1)
        .sum();
    assert_eq!(
        ex["actions_played"].as_u64().unwrap(),
        frames_after_the_first,
        "{ex}"
    );

    // Simulated time waits for inference and every hop is lock-stepped: the same seeds give the same
    // rollout, however long each chunk took.
    let again = eval(&student, &tmp.path().join("eval-again"), &[]);
    assert_eq!(again["results"][0]["digest"], result["digest"]);
    assert_eq!(again["results"][0]["success"], result["success"]);
    assert_eq!(again["executor"], summary["executor"]);

    // The same policy in one process, through the same executor schedule.
    let out = tmp.path().join("eval-in-process");
    let summary = eval(&student, &out, &["--in-process"]);
    assert_judged(&summary);
    let steps = summary["results"][0]["steps"].as_u64().unwrap();
    let ex = &summary["executor"];
    assert_eq!(ex["chunks_refused"], 0, "{ex}");
    assert_eq!(ex["underruns"], 0, "{ex}");
    assert_eq!(ex["actions_played"].as_u64().unwrap(), steps, "{ex}");
    assert_eq!(
        ex["chunks_accepted"].as_u64().unwrap(),
        steps.div_ceil(rows),
        "{ex}"
    );
    assert_eq!(ex["actions_skipped"], 0, "{ex}");
    assert_recording(&summary, &out);
    let again = eval(
        &student,
        &tmp.path().join("eval-in-process-again"),
        &["--in-process"],
    );
    assert_eq!(
        again["results"][0]["digest"],
        summary["results"][0]["digest"]
    );

    // The bus's command delay in one process: the flag reaches the rollout; the distributed stack, which has
    // its own timing, refuses it.
    let delayed = eval(
        &student,
        &tmp.path().join("eval-in-process-delayed"),
        &["--in-process", "--command-delay-ticks", "2"],
    );
    assert_judged(&delayed);
    assert_ne!(
        delayed["results"][0]["digest"],
        summary["results"][0]["digest"]
    );
    let bus_out = tmp.path().join("eval-delayed-bus");
    assert_refused(
        &eval_args(&student, &bus_out, &["--command-delay-ticks", "2"]),
        "--command-delay-ticks applies to --in-process",
    );
    // A horizon longer than the chunk holds is refused before anything starts.
    let long_out = tmp.path().join("eval-horizon-16");
    assert_refused(
        &eval_args(&student, &long_out, &["--n-action-steps", "16"]),
        "n_action_steps 16: needs 1 to 15 rows",
    );
}

/// `stack ARGS` fails, saying `says` on stderr.
fn assert_refused(args: &[&str], says: &str) {
    let refused = std::process::Command::new(env!("CARGO_BIN_EXE_stack"))
        .args(args)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert!(
        !refused.status.success() && stderr.contains(says),
        "{stderr}"
    );
}

/// Each episode carries the judge's grasp count and highest cube lift; the summary counts the episodes that
/// grasped.
fn assert_judged(summary: &serde_json::Value) {
    let results = summary["results"].as_array().unwrap();
    let grasped = results
        .iter()
        .filter(|r| r["grasps"].as_u64().unwrap() > 0)
        .count();
    assert_eq!(
        summary["grasped"].as_u64(),
        Some(grasped as u64),
        "{summary}"
    );
    for r in results {
        assert!(r["max_cube_lift_m"].as_f64().unwrap() >= 0.0, "{r}");
    }
}

/// `stack demo --task TASK --episodes 1` as the README runs it, on the checkpoint committed for the task (a
/// consistency student of at most 30 MB): its JSON summary.
fn demo_of_the_committed_checkpoint(task: &str, checkpoint: &str) -> serde_json::Value {
    let ckpt = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("checkpoints")
        .join(checkpoint);
    let loaded = policy::checkpoint::Checkpoint::load(&ckpt, &Device::Cpu).unwrap();
    assert_eq!(
        loaded.meta.kind,
        policy::checkpoint::NetworkKind::ConsistencyStudent
    );
    let size: u64 = std::fs::read_dir(&ckpt)
        .unwrap()
        .map(|e| e.unwrap().metadata().unwrap().len())
        .sum();
    assert!(size <= 30 << 20, "{checkpoint} is {size} bytes");
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("demo");
    let args = [
        "demo",
        "--task",
        task,
        "--episodes",
        "1",
        "--out",
        out.to_str().unwrap(),
    ];
    let (ok, summary) = Proc::stack(&args).finish(Duration::from_secs(300));
    assert!(ok, "{summary}");
    assert_eq!(summary["episodes"], 1);
    assert_eq!(summary["task"], task);
    assert!(
        summary["ckpt"].as_str().unwrap().ends_with(checkpoint),
        "{summary}"
    );
    assert_eq!(summary["sampler"], "cp1");
    assert!(Path::new(summary["recordings"][0].as_str().unwrap()).is_file());
    summary
}

#[test]
fn the_readme_demo_runs_the_committed_checkpoint() {
    let summary = demo_of_the_committed_checkpoint("lift_cube", "lite-cp-lift-cube");
    assert_eq!(summary["n_action_steps"], 14, "the demo plays 14 rows");
}

#[test]
fn the_readme_demo_runs_the_committed_cube_to_bin_checkpoint() {
    let summary = demo_of_the_committed_checkpoint("cube_to_bin", "lite-cp-cube-to-bin");
    assert_eq!(summary["n_action_steps"], 14, "the demo plays 14 rows");
    assert!(
        summary["results"][0]["chunks"].as_u64().unwrap() > 0,
        "{summary}"
    );
}

#[test]
fn every_sampling_option_of_stack_eval_reaches_the_policy_server() {
    // The options a user gives `stack eval` travel as flags to a separate `policy serve`; a value spelled
    // the wrong way there (`sigmamax` for `sigma-max`) kills the server at start. The server's own account
    // of what it serves (its log) must name each one.
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("eval");
    let ckpt =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("checkpoints/lite-cp-lift-cube");
    let options = [
        "--sampler",
        "cp3",
        "--initial",
        "sigma-max",
        "--dtype",
        "f16",
        "--n-action-steps",
        "10",
    ];
    let summary = eval(&ckpt, &out, &options);
    assert_eq!(summary["episodes"], 1, "{summary}");
    assert_eq!(summary["sampler"], "cp3", "{summary}");
    assert_eq!(summary["n_action_steps"], 10, "{summary}");
    assert!(
        summary["results"][0]["chunks"].as_u64() > Some(0),
        "{summary}"
    );
    let log = std::fs::read_to_string(out.join("logs/policy.log")).unwrap();
    assert!(
        log.contains("sampler cp3, initial sigma-max, dtype f16, 10 rows per chunk"),
        "the policy server says otherwise:\n{log}"
    );
}

#[test]
fn the_committed_student_succeeds_alike_with_every_weight_precision_offered() {
    // `--dtype bf16` once failed every request in silence (candle's CPU convolution has no bf16 product), so
    // the robot never moved. Every precision `--dtype` offers must keep the policy's success, episode by
    // episode, over the bus, on held-out scenes.
    let tmp = tempfile::tempdir().unwrap();
    let ckpt = Path::new(env!("CARGO_MANIFEST_DIR")).join("checkpoints/lite-cp-lift-cube");
    let outcome = |dtype: &str| -> Vec<bool> {
        let out = tmp.path().join(dtype);
        let args = [
            "eval",
            "--ckpt",
            ckpt.to_str().unwrap(),
            "--task",
            "lift_cube",
            "--episodes",
            "2",
            "--seed",
            "72000",
            "--sampler",
            "cp1",
            "--n-action-steps",
            "14",
            "--dtype",
            dtype,
            "--out",
            out.to_str().unwrap(),
        ];
        let (ok, summary) = Proc::stack(&args).finish(Duration::from_secs(300));
        assert!(ok, "stack eval --dtype {dtype} failed: {summary}");
        let log = std::fs::read_to_string(out.join("logs/policy.log")).unwrap();
        assert!(log.contains(&format!("dtype {dtype}")), "{log}");
        summary["results"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| r["success"].as_bool().unwrap())
            .collect()
    };
    let full = outcome("f32");
    assert_eq!(
        full,
        [true, true],
        "the committed student lifts both scenes in f32"
    );
    for dtype in ["bf16", "f16"] {
        assert_eq!(outcome(dtype), full, "{dtype} weights change the outcome");
    }
}

#[test]
fn an_evaluation_with_a_wall_time_limit_stops_starting_scenes_and_reports_those_run() {
    // How `scripts/soak.sh` keeps one stack running for hours: more scenes than fit, and a time limit.
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("limited");
    let args = common::committed_eval_args(&out, "100000", &["--seed", "7", "--max-wall-s", "4"]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let (ok, summary) = Proc::stack(&args).finish(Duration::from_secs(300));
    assert!(ok, "{summary}");
    let episodes = summary["episodes"].as_u64().unwrap();
    assert!((1..100_000).contains(&episodes), "{episodes} scenes in 4 s");
    assert_eq!(
        summary["results"].as_array().unwrap().len() as u64,
        episodes
    );
    assert!(summary["seconds"].as_f64().unwrap() < 120.0, "{summary}");
}

#[test]
fn the_lock_stepped_evaluation_runs_with_every_process_in_ros_2_mode() {
    // TIDYBOT_ROS2 as a user sets it (`1`): every process the launcher starts reads it (it used to be
    // refused as "not true or false" by each of them, and the launcher waited for a router that had exited).
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("ros2");
    let child = common::command(Path::new(env!("CARGO_BIN_EXE_stack")))
        .env("TIDYBOT_ROS2", "1")
        .args(common::committed_eval_args(
            &out,
            "1",
            &["--n-action-steps", "14", "--seed", "7"],
        ))
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let (ok, summary) = Proc::from(child).finish(Duration::from_secs(300));
    assert!(ok, "{summary}");
    assert_eq!(summary["successes"], 1, "{summary}");
}
