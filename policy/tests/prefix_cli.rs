//! Training-time real-time chunking as a user runs it: `policy train --prefix-rows`, a student distilled
//! from that teacher inheriting it, and the planner giving the student the running chunk's rows due at
//! the instants of the new chunk's first rows.

mod common;

use std::path::Path;
use std::process::Command;

use candle_core::DType;
use common::jobs::{dataset, tiny_config, DEV};
use policy::checkpoint::Checkpoint;
use policy::planner::ChunkPlanner;
use policy::sampler::{InitialNoise, SamplerKind};

fn policy(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_policy"))
        .args(args)
        .output()
        .unwrap()
}

fn fit(
    command: &str,
    source: (&str, &Path),
    data: &Path,
    out: &Path,
    extra: &[&str],
) -> std::process::Output {
    let mut args = vec![command, source.0, source.1.to_str().unwrap()];
    args.extend([
        "--dataset",
        data.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    args.extend([
        "--steps",
        "3",
        "--batch-size",
        "4",
        "--warmup-steps",
        "1",
        "--validate-every",
        "0",
    ]);
    args.extend(extra);
    policy(&args)
}

fn prefix_rows(ckpt: &Path) -> usize {
    Checkpoint::load(ckpt, &DEV)
        .unwrap()
        .meta
        .config
        .prefix_rows
}

#[test]
fn a_prefix_teacher_gives_a_prefix_student_whose_chunks_continue_the_running_one() {
    let tmp = tempfile::tempdir().unwrap();
    let data = dataset(tmp.path());
    let config = tmp.path().join("tiny.json");
    std::fs::write(&config, serde_json::to_string(&tiny_config()).unwrap()).unwrap();

    // Refused with a reason: the DDPM baseline, and a prefix as long as the chunk (horizon 8).
    for (extra, reason) in [
        (
            &["--method", "ddpm", "--prefix-rows", "3"][..],
            "not the DDPM baseline",
        ),
        (&["--prefix-rows", "8"][..], "prefix_rows 8"),
    ] {
        let out = fit(
            "train",
            ("--config", &config),
            &data,
            &tmp.path().join("bad"),
            extra,
        );
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success() && err.contains(reason),
            "{extra:?}: {err}"
        );
    }

    let teacher = tmp.path().join("teacher");
    let out = fit(
        "train",
        ("--config", &config),
        &data,
        &teacher,
        &["--prefix-rows", "3"],
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(prefix_rows(&teacher), 3);
    let student = tmp.path().join("student");
    let out = fit("distill", ("--teacher", &teacher), &data, &student, &[]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(
        prefix_rows(&student),
        3,
        "the student inherits the teacher's prefix"
    );

    let ckpt = Checkpoint::load(&student, &DEV).unwrap();
    let cfg = &ckpt.meta.config;
    let size = cfg.observation.image_size;
    let image = vec![90u8; size * size * 3];
    let state = vec![0.1; bus::layout::STATE_DIM];
    let mut planner = ChunkPlanner::new(
        &ckpt,
        SamplerKind::Cp1,
        InitialNoise::Unit,
        0,
        DType::F32,
        &DEV,
    )
    .unwrap();
    let dt = 0.1;
    let push = |planner: &mut ChunkPlanner, k: usize| {
        let images = cfg.observation.cameras.iter().map(|_| image.as_slice());
        planner.push(k as f64 * dt, images, &state).unwrap();
    };
    push(&mut planner, 0);
    let running = planner
        .plan(dt, 0, std::time::Duration::ZERO)
        .unwrap()
        .actions;
    for k in 1..=2 {
        push(&mut planner, k);
    }
    // Two frames on, with one period played meanwhile: the observed past row and two more, i.e. the
    // running chunk's rows 2, 3 and 4, are given, and come back as the new chunk's first three rows.
    let rows = planner.continued_rows(dt, 1 + 2);
    assert_eq!(rows, running[2..5].to_vec());
    let next = planner
        .plan(dt, 2, std::time::Duration::ZERO)
        .unwrap()
        .actions;
    for (i, (given, got)) in running[2..5].iter().zip(&next).enumerate() {
        for (a, b) in given.iter().zip(got) {
            assert!(
                (a - b).abs() < 1e-4 * (1.0 + a.abs()),
                "row {i}: {given:?} vs {got:?}"
            );
        }
    }
    // Asked for more than the network takes: its prefix_rows.
    assert_eq!(planner.continued_rows(dt, 7).len(), 3);
    // A new episode continues nothing; a planner limited to 0 rows gives none.
    planner.reset(1);
    assert!(planner.continued_rows(dt, 3).is_empty());
    planner.limit_prefix(0);
    push(&mut planner, 10);
    planner.plan(dt, 0, std::time::Duration::ZERO).unwrap();
    push(&mut planner, 11);
    assert!(planner.continued_rows(dt, 3).is_empty());
}
