//! Distillation on a real (tiny) LeRobot dataset: a consistency checkpoint that samples, and a student with
//! `--ema` that deploys the average of its weights.

mod common;

use std::path::Path;

use candle_core::DType;
use common::jobs::*;
use policy::checkpoint::{Checkpoint, NetworkKind};
use policy::ctm::Objective;
use policy::fit::{distill, FitOptions};
use policy::overrides::StudentOverrides;
use policy::sample::sample_once;
use policy::sampler::{InitialNoise, SamplerKind};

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
