//! Training jobs on a real (small) LeRobot dataset written by the dataset writer: batches have the policy's
//! shapes, a stopped and resumed run ends bit-identical to an uninterrupted one (which keeps the checkpoints
//! of the steps asked for), distillation produces a
//! consistency checkpoint that samples, and bad input is a clear error.

mod common;

use std::path::{Path, PathBuf};

use candle_core::{DType, Device};
use dataset::{DatasetWriter, Episode, Frame, RgbImage};
use policy::checkpoint::{Checkpoint, NetworkKind};
use policy::config::PolicyConfig;
use policy::ctm::Objective;
use policy::dataset::{window_spec, DemoData};
use policy::fit::{distill, kept_checkpoint_dir, train_teacher, FitOptions, FitReport, Method};
use policy::overrides::StudentOverrides;
use policy::sample::sample_once;
use policy::sampler::{InitialNoise, SamplerKind};

const DEV: Device = Device::Cpu;
const SIZE: u32 = 16;

/// The `tiny` preset on 16x16 images, so a training step takes milliseconds.
fn tiny_config() -> PolicyConfig {
    let mut c = PolicyConfig::preset("tiny").unwrap();
    c.horizon = 8;
    c.n_action_steps = 4;
    c.observation.image_size = SIZE as usize;
    c.observation.crop_size = 12;
    c
}

/// A dataset of `episodes` episodes of `frames` frames: the state and action follow the time index and the
/// images get brighter with it, so there is something to learn from each.
fn write_dataset(root: &Path, episodes: usize, frames: usize) {
    let mut w = DatasetWriter::create_or_append(root, 10.0, (SIZE, SIZE)).unwrap();
    for e in 0..episodes {
        let frames = (0..frames)
            .map(|t| {
                let phase = t as f32 / 10.0 + e as f32;
                let image = |offset: u8| RgbImage {
                    width: SIZE,
                    height: SIZE,
                    rgb: (0..SIZE * SIZE * 3)
                        .map(|i| ((i as usize + 7 * t) % 200) as u8 + offset)
                        .collect(),
                };
                Frame {
                    state: (0..bus::layout::STATE_DIM)
                        .map(|i| (phase + i as f32).sin())
                        .collect(),
                    action: (0..bus::layout::ACTION_DIM)
                        .map(|i| (phase + 0.1 + i as f32).cos())
                        .collect(),
                    images: [image(0), image(40)],
                }
            })
            .collect();
        w.append(&Episode {
            task: "tiny".into(),
            frames,
        })
        .unwrap();
    }
}

fn dataset(dir: &Path) -> PathBuf {
    let root = dir.join("data");
    write_dataset(&root, 3, 14);
    root
}

fn options(steps: usize) -> FitOptions {
    FitOptions {
        steps,
        batch_size: 4,
        seed: 21,
        lr: 1e-3,
        warmup_steps: 2,
        validate_every: 3,
        checkpoint_every: 0,
        validation_every_kth_episode: 3,
        stop_after: None,
        keep_every: 0,
    }
}

/// Trains (or resumes) the tiny EDM teacher on `root` into `out`.
fn train_edm(
    root: &Path,
    options: &FitOptions,
    out: &Path,
    resume: bool,
) -> anyhow::Result<FitReport> {
    train_teacher(
        &tiny_config(),
        Method::Edm,
        root,
        options,
        out,
        resume,
        &DEV,
        &hidden(),
    )
}

/// A dataset in `dir` and the tiny EDM teacher trained 4 steps on it: (dataset root, teacher directory).
fn tiny_teacher(dir: &Path) -> (PathBuf, PathBuf) {
    let root = dataset(dir);
    let teacher = dir.join("teacher");
    train_edm(&root, &options(4), &teacher, false).unwrap();
    (root, teacher)
}

fn hidden() -> indicatif::ProgressBar {
    indicatif::ProgressBar::hidden()
}

fn tensors_equal(a: &Path, b: &Path) {
    let ta = candle_core::safetensors::load(a, &DEV).unwrap();
    let tb = candle_core::safetensors::load(b, &DEV).unwrap();
    assert_eq!(ta.len(), tb.len());
    for (name, x) in &ta {
        let y = &tb[name];
        let d = common::max_abs_diff(x, y);
        assert_eq!(d, 0.0, "{name} differs by {d}");
    }
}

#[test]
fn batches_have_the_policy_shapes_and_normalised_values() {
    let tmp = tempfile::tempdir().unwrap();
    let root = dataset(tmp.path());
    let config = tiny_config();
    let data = DemoData::load(&root, &config, &hidden()).unwrap();
    assert_eq!((data.num_episodes(), data.num_frames()), (3, 42));
    let (train, val) = data.split_validation(3);
    assert_eq!(train.num_episodes(), 2);
    assert_eq!(val.as_ref().map(|v| v.num_episodes()), Some(1));
    let normalizers = train.fit_normalizers().unwrap();
    let spec = window_spec(&config);
    let windows = train.windows(&spec);
    assert!(!windows.is_empty());
    let batch = train
        .batch(&spec, &windows[..5], &normalizers, &DEV)
        .unwrap();
    assert_eq!(batch.images.len(), config.n_obs_steps);
    assert_eq!(batch.images[0].len(), 2);
    assert_eq!(batch.images[0][0].dims(), &[5, 3, 16, 16]);
    assert_eq!(batch.states[1].dims(), &[5, bus::layout::STATE_DIM]);
    assert_eq!(batch.actions.dims(), &[5, 8, bus::layout::ACTION_DIM]);
    let range = |t: &candle_core::Tensor| {
        let v: Vec<f32> = t.flatten_all().unwrap().to_vec1().unwrap();
        v.iter()
            .fold((f32::MAX, f32::MIN), |(lo, hi), &x| (lo.min(x), hi.max(x)))
    };
    // Min-max normalised over the training frames: inside [-1, 1], and using the range.
    let (lo, hi) = range(&batch.actions);
    assert!(
        lo >= -1.0 - 1e-5 && hi <= 1.0 + 1e-5,
        "actions in [{lo}, {hi}]"
    );
    let (lo, hi) = range(&batch.images[1][1]);
    assert!(lo >= -1.0 && hi <= 1.0 && hi > lo, "images in [{lo}, {hi}]");
}

#[test]
fn a_stopped_and_resumed_run_ends_where_the_uninterrupted_one_does() {
    let tmp = tempfile::tempdir().unwrap();
    let root = dataset(tmp.path());
    let straight = tmp.path().join("straight");
    // Saving more often and keeping the checkpoints of steps 4 and 8 changes nothing in the run.
    let keeping = FitOptions {
        checkpoint_every: 2,
        keep_every: 4,
        ..options(8)
    };
    let report = train_edm(&root, &keeping, &straight, false).unwrap();
    assert_eq!(
        report.report.validation.len(),
        3,
        "validation at 3, 6 and 8"
    );
    assert_eq!(report.validation_episodes, 1);
    let kept: Vec<PathBuf> = walk(&straight.join("steps"))
        .into_iter()
        .filter(|p| p.ends_with("config.json"))
        .collect();
    assert_eq!(kept.len(), 2, "{kept:?}");
    for step in [4, 8] {
        let dir = kept_checkpoint_dir(&straight, step);
        let ckpt = Checkpoint::load(&dir, &DEV).unwrap();
        assert_eq!(ckpt.meta.step, step as u64);
    }
    tensors_equal(
        &kept_checkpoint_dir(&straight, 8).join("model.safetensors"),
        &straight.join("model.safetensors"),
    );
    let never_saved = FitOptions {
        checkpoint_every: 2,
        keep_every: 3,
        ..options(8)
    };
    let err = train_edm(&root, &never_saved, &tmp.path().join("refused"), false).unwrap_err();
    assert!(format!("{err:#}").contains("keep every 3"), "{err:#}");

    let split = tmp.path().join("split");
    let first = FitOptions {
        stop_after: Some(5),
        ..options(8)
    };
    let part = train_edm(&root, &first, &split, false).unwrap();
    let state: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(split.join("train_state.json")).unwrap())
            .unwrap();
    assert_eq!(state["counters"]["step"], 5);
    let resumed = train_edm(&root, &options(8), &split, true).unwrap();
    // The resumed run reports the whole run: the first part's validations (and the one at its stop), then
    // its own, with the same losses as the uninterrupted run at the same steps, and both parts' time.
    let steps: Vec<usize> = resumed.report.validation.iter().map(|v| v.0).collect();
    assert_eq!(steps, [3, 5, 6, 8]);
    for (step, loss) in &report.report.validation {
        let same = resumed.report.validation.iter().find(|v| v.0 == *step);
        assert_eq!(same.map(|v| v.1), Some(*loss), "validation at step {step}");
    }
    assert!(resumed.report.seconds > part.report.seconds);
    assert_eq!(resumed.report.train_losses.len(), 4);
    tensors_equal(
        &straight.join("model.safetensors"),
        &split.join("model.safetensors"),
    );
    tensors_equal(
        &straight.join("train_state.safetensors"),
        &split.join("train_state.safetensors"),
    );

    // A resume with settings that shape the run differently is refused, naming the file.
    let other = FitOptions {
        lr: 5e-4,
        ..options(8)
    };
    let err = train_edm(&root, &other, &split, true).unwrap_err();
    assert!(format!("{err:#}").contains("train_state.json"), "{err:#}");
}

#[test]
fn distillation_gives_a_consistency_checkpoint_that_samples() {
    let tmp = tempfile::tempdir().unwrap();
    let (root, teacher) = tiny_teacher(tmp.path());
    let student = tmp.path().join("student");
    let report = distill(
        &teacher,
        &root,
        &StudentOverrides {
            bins: Some(20),
            dsm_weight: Some(0.5),
            dropout: Some(0.0),
            objective: Some(Objective::ConsistencyDistillation),
            ..Default::default()
        },
        &options(4),
        &student,
        false,
        &DEV,
        &hidden(),
    )
    .unwrap();
    assert_eq!(report.kind, NetworkKind::ConsistencyStudent);
    assert!(report.report.train_losses.iter().all(|l| l.is_finite()));
    // report.json names the teacher (`stack compare` lists the command that made each model).
    let written: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(student.join("report.json")).unwrap())
            .unwrap();
    assert_eq!(written["teacher"].as_str(), teacher.to_str());

    let ckpt = Checkpoint::load(&student, &DEV).unwrap();
    assert_eq!(ckpt.meta.kind, NetworkKind::ConsistencyStudent);
    assert_eq!(ckpt.meta.config.edm.bins, 20);
    assert_eq!(ckpt.meta.config.distill.dsm_weight, 0.5);
    assert_eq!(ckpt.meta.config.distill.dropout, 0.0);
    assert_eq!(
        ckpt.meta.config.distill.objective,
        Objective::ConsistencyDistillation
    );
    for (bad, says) in [
        (
            StudentOverrides {
                dsm_weight: Some(f64::NAN),
                ..Default::default()
            },
            "DSM weight NaN",
        ),
        (
            StudentOverrides {
                bins: Some(1),
                ..Default::default()
            },
            "1 bins",
        ),
        (
            StudentOverrides {
                dropout: Some(1.0),
                ..Default::default()
            },
            "dropout 1",
        ),
    ] {
        let out = tmp.path().join("refused");
        let err = distill(
            &teacher,
            &root,
            &bad,
            &options(4),
            &out,
            false,
            &DEV,
            &hidden(),
        )
        .unwrap_err();
        assert!(format!("{err:#}").contains(says), "{err:#}");
        assert!(!out.exists(), "nothing written for a refused run");
    }
    // The frozen encoder ships with the student, unchanged from the teacher's raw weights.
    let teacher_raw =
        candle_core::safetensors::load(teacher.join("train_state.safetensors"), &DEV).unwrap();
    let enc = ckpt
        .tensors
        .keys()
        .filter(|k| k.starts_with("obs_encoder."))
        .count();
    assert!(enc > 0);
    for (k, v) in ckpt
        .tensors
        .iter()
        .filter(|(k, _)| k.starts_with("obs_encoder."))
    {
        let raw = &teacher_raw[&format!("var.{k}")];
        let d = common::max_abs_diff(v, raw);
        assert_eq!(d, 0.0, "{k} changed during distillation");
    }

    for sampler in [SamplerKind::Cp1, SamplerKind::Cp3] {
        let a = sample_once(
            &student,
            sampler,
            4,
            Some((&root, 1, 5)),
            InitialNoise::Unit,
            DType::F32,
            &DEV,
        )
        .unwrap();
        let b = sample_once(
            &student,
            sampler,
            4,
            Some((&root, 1, 5)),
            InitialNoise::Unit,
            DType::F32,
            &DEV,
        )
        .unwrap();
        assert_eq!(a.actions, b.actions, "same seed, same chunk");
        assert_eq!(a.actions.len(), 8);
        assert!(a.actions.iter().flatten().all(|v| v.is_finite()));
    }
    // The CLI prints the same chunk as JSON.
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_policy"))
        .args([
            "sample",
            "--ckpt",
            student.to_str().unwrap(),
            "--sampler",
            "cp3",
            "--seed",
            "4",
        ])
        .args([
            "--dataset",
            root.to_str().unwrap(),
            "--episode",
            "1",
            "--frame",
            "5",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let json: serde_json::Value =
        serde_json::from_str(String::from_utf8_lossy(&out.stdout).lines().last().unwrap()).unwrap();
    let direct = sample_once(
        &student,
        SamplerKind::Cp3,
        4,
        Some((&root, 1, 5)),
        InitialNoise::Unit,
        DType::F32,
        &DEV,
    )
    .unwrap();
    let printed: Vec<Vec<f32>> = serde_json::from_value(json["actions"].clone()).unwrap();
    assert_eq!(printed, direct.actions);
    assert_eq!(json["sampler"], "cp3");
    // A sampler that does not suit the checkpoint is an error, not a chunk.
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_policy"))
        .args([
            "sample",
            "--ckpt",
            student.to_str().unwrap(),
            "--sampler",
            "ddim",
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("does not apply"));

    // The teacher samples with Heun; a student is not a teacher.
    sample_once(
        &teacher,
        SamplerKind::Heun,
        1,
        None,
        InitialNoise::Unit,
        DType::F32,
        &DEV,
    )
    .unwrap();
    // A student is distilled only from an EDM teacher.
    let err = distill(
        &student,
        &root,
        &StudentOverrides::default(),
        &options(2),
        &tmp.path().join("x"),
        false,
        &DEV,
        &hidden(),
    )
    .unwrap_err();
    assert!(format!("{err:#}").contains("EDM teacher"), "{err:#}");
}

/// The largest difference between the deployed UNet weights of `student` and its raw training weights.
fn deployed_minus_raw(student: &Path) -> f64 {
    let ckpt = Checkpoint::load(student, &DEV).unwrap();
    let raw =
        candle_core::safetensors::load(student.join("train_state.safetensors"), &DEV).unwrap();
    ckpt.tensors
        .iter()
        .filter(|(k, _)| k.starts_with("model."))
        .map(|(k, v)| common::max_abs_diff(v, &raw[&format!("var.{k}")]))
        .fold(0.0, f64::max)
}

#[test]
fn an_ema_student_deploys_the_average_of_its_weights() {
    let tmp = tempfile::tempdir().unwrap();
    let (root, teacher) = tiny_teacher(tmp.path());
    let run = |overrides: StudentOverrides, out: &Path, opts: &FitOptions, resume: bool| {
        distill(
            &teacher,
            &root,
            &overrides,
            opts,
            out,
            resume,
            &DEV,
            &hidden(),
        )
    };
    let ema = StudentOverrides {
        eval_ema: true,
        ..Default::default()
    };
    let (raw_dir, ema_dir) = (tmp.path().join("raw"), tmp.path().join("ema"));
    run(StudentOverrides::default(), &raw_dir, &options(4), false).unwrap();
    run(ema, &ema_dir, &options(4), false).unwrap();
    // Without --ema the checkpoint is the raw weights (the reference); with it, their average.
    assert_eq!(deployed_minus_raw(&raw_dir), 0.0);
    assert!(deployed_minus_raw(&ema_dir) > 0.0);
    let config = Checkpoint::load(&ema_dir, &DEV).unwrap().meta.config;
    assert!(config.distill.eval_ema);
    let teacher_config = Checkpoint::load(&teacher, &DEV).unwrap().meta.config;
    let overrides = StudentOverrides::between(&teacher_config, &config);
    assert_eq!(overrides, ema);
    assert_eq!(overrides.cli_args(), " --ema");
    // The raw weights train the same with or without the average beside them.
    let state = |dir: &Path| {
        candle_core::safetensors::load(dir.join("train_state.safetensors"), &DEV).unwrap()
    };
    let (plain, averaged) = (state(&raw_dir), state(&ema_dir));
    for (name, w) in plain.iter().filter(|(k, _)| k.starts_with("var.")) {
        assert_eq!(common::max_abs_diff(w, &averaged[name]), 0.0, "{name}");
    }
    assert!(averaged.keys().any(|k| k.starts_with("ema.")));

    // Resuming a run with another student config is refused, naming the saved config.
    let part = tmp.path().join("part");
    let stop = FitOptions {
        stop_after: Some(2),
        ..options(4)
    };
    run(StudentOverrides::default(), &part, &stop, false).unwrap();
    let err = run(ema, &part, &options(4), true).unwrap_err();
    assert!(format!("{err:#}").contains("config.json"), "{err:#}");
    run(StudentOverrides::default(), &part, &options(4), true).unwrap();
}

#[test]
fn bad_datasets_are_clear_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let root = dataset(tmp.path());
    let config = tiny_config();

    // Image size differs from the config's.
    let mut big = config.clone();
    big.observation.image_size = 84;
    big.observation.crop_size = 76;
    let err = DemoData::load(&root, &big, &hidden()).err().unwrap();
    assert!(format!("{err:#}").contains("16x16"), "{err:#}");

    // A missing dataset.
    let err = DemoData::load(&tmp.path().join("nope"), &config, &hidden())
        .err()
        .unwrap();
    assert!(format!("{err:#}").contains("nope"), "{err:#}");

    // A truncated episode file names itself.
    let data_file = walk(&root)
        .into_iter()
        .find(|p| p.to_string_lossy().contains("data/chunk"))
        .unwrap();
    let bytes = std::fs::read(&data_file).unwrap();
    std::fs::write(&data_file, &bytes[..bytes.len() / 2]).unwrap();
    let err = DemoData::load(&root, &config, &hidden()).err().unwrap();
    let text = format!("{err:#}");
    assert!(text.contains("file-000.parquet"), "{text}");
}

fn walk(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir(dir).unwrap() {
        let p = entry.unwrap().path();
        if p.is_dir() {
            out.extend(walk(&p));
        } else {
            out.push(p);
        }
    }
    out.sort();
    out
}
