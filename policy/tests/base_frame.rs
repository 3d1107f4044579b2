//! The network seeing the base in its own frame (`policy train --base-frame robot`), as a user runs it: the
//! teacher and its student record the choice, training windows carry the base's poses relative to their
//! newest observation, and the deployed policy is the same wherever odom starts: moving every observed base
//! pose by one rigid motion moves every base target of the chunk by it and leaves the arm's rows alone.

mod common;

use std::path::Path;
use std::process::Command;

use candle_core::DType;
use common::jobs::{dataset, hidden, tiny_config, DEV};
use policy::base_frame::{absolute, BaseFrame};
use policy::checkpoint::Checkpoint;
use policy::dataset::{window_spec, DemoData};
use policy::planner::ChunkPlanner;
use policy::sampler::{InitialNoise, SamplerKind};

fn fit(command: &str, source: (&str, &Path), data: &Path, out: &Path, extra: &[&str]) {
    let mut args = vec![command, source.0, source.1.to_str().unwrap()];
    args.extend(["--dataset", data.to_str().unwrap()]);
    args.extend(["--out", out.to_str().unwrap()]);
    args.extend(["--steps", "3", "--batch-size", "4"]);
    args.extend(["--warmup-steps", "1", "--validate-every", "0"]);
    args.extend(extra);
    let out = Command::new(env!("CARGO_BIN_EXE_policy"))
        .args(&args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn frame_of(ckpt: &Path) -> BaseFrame {
    Checkpoint::load(ckpt, &DEV).unwrap().meta.config.base_frame
}

/// The CP-1 chunk of `ckpt` after two frames whose states carry the base poses `bases` (the arm's part,
/// the images and the seed the same every call).
fn chunk_after(ckpt: &Checkpoint, bases: [[f64; 3]; 2]) -> Vec<Vec<f32>> {
    let cfg = &ckpt.meta.config;
    let size = cfg.observation.image_size;
    let image = vec![120u8; size * size * 3];
    let mut planner = ChunkPlanner::new(
        ckpt,
        SamplerKind::Cp1,
        InitialNoise::Unit,
        7,
        DType::F32,
        &DEV,
    )
    .unwrap();
    for (k, base) in bases.iter().enumerate() {
        let mut state = vec![0.3; bus::layout::STATE_DIM];
        state[..3].copy_from_slice(base);
        let images = cfg.observation.cameras.iter().map(|_| image.as_slice());
        planner.push(k as f64 * 0.1, images, &state).unwrap();
    }
    planner
        .plan(0.1, 0, std::time::Duration::ZERO)
        .unwrap()
        .actions
}

#[test]
fn a_robot_frame_student_drives_the_same_wherever_odom_starts() {
    let tmp = tempfile::tempdir().unwrap();
    let data = dataset(tmp.path());
    let config = tmp.path().join("tiny.json");
    std::fs::write(&config, serde_json::to_string(&tiny_config()).unwrap()).unwrap();
    let teacher = tmp.path().join("teacher");
    fit(
        "train",
        ("--config", &config),
        &data,
        &teacher,
        &["--base-frame", "robot"],
    );
    assert_eq!(frame_of(&teacher), BaseFrame::Robot);
    let student = tmp.path().join("student");
    fit("distill", ("--teacher", &teacher), &data, &student, &[]);
    assert_eq!(
        frame_of(&student),
        BaseFrame::Robot,
        "the student inherits it"
    );

    let ckpt = Checkpoint::load(&student, &DEV).unwrap();
    let path = [[0.10, -0.05, 0.20], [0.14, -0.03, 0.26]];
    let here = chunk_after(&ckpt, path);
    // The same drive seen from an odom that started 2 m away and a third of a turn round.
    let elsewhere = [1.5, -2.0, 2.1];
    let moved = path.map(|p| absolute(elsewhere, p));
    let there = chunk_after(&ckpt, moved);
    assert_eq!(here.len(), there.len());
    for (i, (a, b)) in here.iter().zip(&there).enumerate() {
        let target = [a[0] as f64, a[1] as f64, a[2] as f64];
        let expected = absolute(elsewhere, target);
        for k in 0..3 {
            assert!(
                (b[k] as f64 - expected[k]).abs() < 1e-4,
                "row {i}: the base target {:?} should be {expected:?}",
                &b[..3]
            );
        }
        for k in 3..a.len() {
            assert!(
                (a[k] - b[k]).abs() < 1e-5,
                "row {i} column {k}: {a:?} vs {b:?}"
            );
        }
    }
    // And the targets are where a robot-frame network put them, not the odom ones: here they moved by the
    // 2 m of the other start.
    let shift = (there[0][0] - here[0][0]).hypot(there[0][1] - here[0][1]);
    assert!(shift > 1.0, "the targets moved {shift} m");
}

#[test]
fn robot_frame_windows_carry_the_base_relative_to_their_newest_observation() {
    let tmp = tempfile::tempdir().unwrap();
    let root = dataset(tmp.path());
    let mut config = tiny_config();
    config.base_frame = BaseFrame::Robot;
    let data = DemoData::load(&root, &config, &hidden()).unwrap();
    let normalizers = data.fit_normalizers(&window_spec(&config)).unwrap();
    let spec = window_spec(&config);
    let windows = data.windows(&spec);
    let batch = data.batch(&spec, &windows, &normalizers, &DEV).unwrap();
    let raw = |t: &candle_core::Tensor| -> Vec<Vec<f32>> { t.to_vec2().unwrap() };
    let newest = raw(&normalizers
        .state
        .unnormalize(batch.states.last().unwrap())
        .unwrap());
    for s in &newest {
        assert!(s[..3].iter().all(|v| v.abs() < 1e-4), "{s:?}");
    }
    // The arm's part is as recorded (the dataset's state follows sin(phase + i)), and the ranges were fitted
    // over the windows as the network sees them: every normalised value inside [-1, 1].
    assert!(newest.iter().all(|s| s[3..].iter().any(|v| v.abs() > 1e-3)));
    let values: Vec<f32> = batch.actions.flatten_all().unwrap().to_vec1().unwrap();
    assert!(values.iter().all(|v| v.abs() <= 1.0 + 1e-5));
    let odom = DemoData::load(&root, &tiny_config(), &hidden())
        .unwrap()
        .fit_normalizers(&window_spec(&tiny_config()))
        .unwrap();
    assert_ne!(
        odom.action, normalizers.action,
        "the robot frame's ranges are the relative targets'"
    );
}
