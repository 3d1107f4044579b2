use super::report::{goals, wall_clock_table};
use super::training::training_command;
use super::*;
use bus::percentiles::Percentiles;
use policy::checkpoint::{CheckpointMeta, NetworkKind, FORMAT_VERSION};
use policy::config::PolicyConfig;
use policy::fit::{FitOptions, FitReport};
use sim::Task;

use crate::eval::{EpisodeResult, WallClockTiming};

fn args() -> CompareArgs {
    CompareArgs {
        ddpm: "d".into(),
        teacher: "t".into(),
        student: "s".into(),
        scenes: Scenes {
            task: Task::LiftCube,
            episodes: 50,
            seed: 0,
        },
        out: "o".into(),
        report: None,
        samplers: vec![],
        slow_episodes: None,
        n_action_steps: None,
        clock: EvalClock::Sim,
        hosts: Default::default(),
    }
}

/// A summary of `episodes` scenes from seed 0 of checkpoint `ckpt`, played `n_action_steps` rows a chunk.
fn summary(ckpt: &str, episodes: usize, n_action_steps: usize) -> EvalSummary {
    let result = |seed: u64| EpisodeResult {
        seed,
        success: true,
        steps: 10,
        elapsed_s: 1.0,
        chunks: 1,
        grasps: 1,
        max_cube_lift_m: 0.1,
        digest: String::new(),
        recording: "r".into(),
        failure: None,
        robot_held: None,
    };
    EvalSummary {
        ckpt: ckpt.into(),
        sampler: SamplerKind::Cp1,
        task: "lift_cube".into(),
        episodes,
        n_action_steps,
        clock: EvalClock::Sim,
        wall_clock: None,
        link: None,
        successes: episodes,
        success_rate: 1.0,
        stderr: 0.0,
        grasped: episodes,
        latency_ms: None,
        executor: Default::default(),
        recordings: vec![],
        results: (0..episodes as u64).map(result).collect(),
        seconds: 1.0,
    }
}

fn row(sampler: SamplerKind, success: f64, p50: f64) -> (Method, EvalSummary) {
    let summary = EvalSummary {
        success_rate: success,
        latency_ms: Percentiles::of(&[p50]),
        ..summary("c", 50, 8)
    };
    let method = Method {
        label: "x",
        sampler,
        ckpt: "c".into(),
    };
    (method, summary)
}

/// A tool path rougher within chunks than at switches.
fn jerk() -> executor::timing::PathJerk {
    executor::timing::PathJerk {
        at_switches: 21.0,
        within_chunks: 28.0,
        peak_at_switches: 30.0,
        rows: 100,
    }
}

#[test]
fn the_wall_clock_table_reports_latency_underruns_and_jerk() {
    let (method, mut summary) = row(SamplerKind::Cp1, 1.0, 6.0);
    summary.executor.actions_skipped = 136;
    summary.executor.underruns = 2;
    summary.wall_clock = Some(WallClockTiming {
        obs_to_action_ms: Some(Percentiles {
            n: 2,
            p50: 100.1,
            p90: 101.0,
            p99: 101.0,
            max: 101.0,
        }),
        tool_jerk_mm: Some(jerk()),
        ..Default::default()
    });
    let md = wall_clock_table(&[(method, summary)]);
    assert!(
        md.contains("| 100 / 101 | 136 | 0 | 2 | 21.0 / 28.0 (0.75x) |"),
        "{md}"
    );
}

#[test]
fn the_papers_goals_are_checked_on_the_numbers() {
    let rows = [
        row(SamplerKind::Heun, 0.40, 900.0),
        row(SamplerKind::Ddim, 0.30, 100.0),
        row(SamplerKind::Cp1, 0.36, 5.0),
    ];
    let text = goals(&rows);
    assert!(
        text.contains("teacher: **met** (36 % against 40 %"),
        "{text}"
    );
    assert!(text.contains("DDIM-15: **met** (20.0x)"), "{text}");
    let rows = [
        row(SamplerKind::Heun, 0.40, 900.0),
        row(SamplerKind::Ddim, 0.3, 40.0),
        row(SamplerKind::Cp1, 0.30, 5.0),
    ];
    let text = goals(&rows);
    assert!(text.contains("teacher: **not met**"), "{text}");
    assert!(text.contains("DDIM-15: **not met** (8.0x)"), "{text}");
    let rows = [
        row(SamplerKind::Heun, 0.0, 900.0),
        row(SamplerKind::Cp1, 0.0, 5.0),
    ];
    assert!(
        goals(&rows).contains("teacher: **not established"),
        "{}",
        goals(&rows)
    );
}

/// A checkpoint directory's `config.json` for `config` (no weights: the report reads none).
fn write_config(dir: &Path, kind: NetworkKind, config: PolicyConfig) {
    let meta = CheckpointMeta {
        format_version: FORMAT_VERSION,
        kind,
        step: 0,
        seed: 0,
        config,
    };
    std::fs::write(
        dir.join("config.json"),
        serde_json::to_string(&meta).unwrap(),
    )
    .unwrap();
}

#[test]
fn each_model_is_listed_with_the_command_that_trained_it() {
    let report = |kind: NetworkKind, stop: Option<usize>| FitReport {
        kind,
        options: FitOptions {
            steps: 3000,
            batch_size: 16,
            lr: 0.0003,
            warmup_steps: 100,
            seed: 1,
            validation_every_kth_episode: 10,
            stop_after: stop,
            ..Default::default()
        },
        dataset: "demos".into(),
        train_episodes: 90,
        validation_episodes: 10,
        train_frames: 5000,
        report: Default::default(),
        teacher: None,
    };
    let dir = tempfile::tempdir().unwrap();
    let lite = PolicyConfig::preset("lite").unwrap();
    write_config(dir.path(), NetworkKind::Ddpm, lite.clone());
    let line = training_command(
        dir.path(),
        &report(NetworkKind::Ddpm, Some(3000)),
        Path::new("t"),
    );
    let want = format!(
        "policy train --config lite --method ddpm --dataset demos --out {} --steps 3000 \
         --batch-size 16 --lr 0.0003 --warmup-steps 100 --seed 1",
        dir.path().display()
    );
    assert_eq!(line, want);
    let stopped = training_command(
        dir.path(),
        &report(NetworkKind::EdmTeacher, Some(700)),
        Path::new("t"),
    );
    assert!(
        stopped.contains("--method edm") && stopped.ends_with(" --stop-after 700"),
        "{stopped}"
    );
    // A student names its teacher, else the comparison's teacher is taken.
    let mut student = report(NetworkKind::ConsistencyStudent, None);
    let line = training_command(dir.path(), &student, Path::new("t"));
    assert!(
        line.starts_with("policy distill --teacher t --dataset"),
        "{line}"
    );
    student.teacher = Some("elsewhere".into());
    let line = training_command(dir.path(), &student, Path::new("t"));
    assert!(
        line.starts_with("policy distill --teacher elsewhere "),
        "{line}"
    );
    // Where the student's config departs from its teacher's, the options that made it are listed.
    let teacher = tempfile::tempdir().unwrap();
    let config = |bins: usize, dropout: f64| {
        let mut config = lite.clone();
        config.edm.bins = bins;
        config.distill.dropout = dropout;
        config
    };
    write_config(teacher.path(), NetworkKind::EdmTeacher, config(80, 0.2));
    write_config(dir.path(), NetworkKind::ConsistencyStudent, config(80, 0.0));
    student.teacher = Some(teacher.path().to_path_buf());
    let line = training_command(dir.path(), &student, Path::new("t"));
    let want = format!(
        "--teacher {} --dropout 0.0 --dataset",
        teacher.path().display()
    );
    assert!(line.contains(&want), "{line}");
    write_config(dir.path(), NetworkKind::ConsistencyStudent, config(20, 0.2));
    let line = training_command(dir.path(), &student, Path::new("t"));
    assert!(
        line.contains(" --bins 20 --dataset") && !line.contains("--dropout"),
        "{line}"
    );
}

#[test]
fn a_summary_is_reused_only_for_the_same_settings() {
    let dir = tempfile::tempdir().unwrap();
    let ckpt = dir.path().join("s");
    std::fs::create_dir_all(&ckpt).unwrap();
    // The checkpoint trained with 8 rows per chunk.
    let lite = PolicyConfig::preset("lite").unwrap();
    assert_eq!(lite.n_action_steps, 8);
    write_config(&ckpt, NetworkKind::ConsistencyStudent, lite);
    let write = |name: &str, s: &EvalSummary| {
        let path = dir.path().join(name);
        std::fs::write(&path, serde_json::to_string(s).unwrap()).unwrap();
        path
    };
    let path = write("cp1.json", &summary(ckpt.to_str().unwrap(), 50, 8));
    let a = args();
    assert!(cached(&path, &ckpt, &a, 50).is_some());
    assert!(cached(&path, &dir.path().join("other"), &a, 50).is_none());
    assert!(cached(&path, &ckpt, &a, 10).is_none());
    let elsewhere = CompareArgs {
        scenes: Scenes {
            seed: 5,
            ..a.scenes
        },
        ..a.clone()
    };
    assert!(cached(&path, &ckpt, &elsewhere, 50).is_none());
    let real = CompareArgs {
        clock: EvalClock::Real,
        ..a.clone()
    };
    assert!(cached(&path, &ckpt, &real, 50).is_none());
    // Nor one run on one host for a run across a delayed link, nor across another delay.
    let linked = |delay_ms: f64| CompareArgs {
        hosts: crate::split_hosts::TwoHostsArgs {
            split_hosts: true,
            link_delay_ms: delay_ms,
            link_jitter_ms: 0.0,
            policy_netns: Some("laptop".into()),
        },
        ..a.clone()
    };
    assert!(cached(&path, &ckpt, &linked(50.0), 50).is_none());
    let mut over_link = summary(ckpt.to_str().unwrap(), 50, 8);
    over_link.link = linked(50.0).hosts.link();
    let over_link = write("link.json", &over_link);
    assert!(cached(&over_link, &ckpt, &linked(50.0), 50).is_some());
    assert!(cached(&over_link, &ckpt, &linked(20.0), 50).is_none());
    assert!(cached(&over_link, &ckpt, &a, 50).is_none());
    assert!(cached(&dir.path().join("missing.json"), &ckpt, &a, 50).is_none());
    let garbled = dir.path().join("garbled.json");
    std::fs::write(&garbled, "{\"ckpt\": ").unwrap();
    assert!(cached(&garbled, &ckpt, &a, 50).is_none());
    // A summary played at another execution horizon is not reused.
    let horizon = |n: Option<usize>| CompareArgs {
        n_action_steps: n,
        ..a.clone()
    };
    assert!(cached(&path, &ckpt, &horizon(Some(14)), 50).is_none());
    let long = write("long.json", &summary(ckpt.to_str().unwrap(), 50, 14));
    assert!(cached(&long, &ckpt, &horizon(Some(14)), 50).is_some());
    assert!(cached(&long, &ckpt, &horizon(Some(8)), 50).is_none());
    assert!(cached(&long, &ckpt, &a, 50).is_none());
    let few = CompareArgs {
        slow_episodes: Some(5),
        ..a.clone()
    };
    assert_eq!(few.episodes_for(SamplerKind::Heun), 5);
    assert_eq!(few.episodes_for(SamplerKind::Ddpm), 5);
    assert_eq!(few.episodes_for(SamplerKind::Cp1), 50);
    assert_eq!(
        methods(&CompareArgs {
            samplers: vec![SamplerKind::Cp1],
            ..a.clone()
        })
        .len(),
        1
    );
    assert_eq!(methods(&a).len(), 5);
}

#[test]
fn the_plots_beside_the_report_open_in_rerun_with_a_point_per_method() {
    let (cp1, mut wall) = row(SamplerKind::Cp1, 0.98, 6.0);
    wall.wall_clock = Some(WallClockTiming {
        obs_to_action_ms: Percentiles::of(&[100.0, 101.0]),
        tool_jerk_mm: Some(jerk()),
        ..Default::default()
    });
    let ddim = row(SamplerKind::Ddim, 0.5, 80.0);
    let tmp = tempfile::tempdir().unwrap();
    let path = super::plots::write(&tmp.path().join("report.rrd"), &[(cp1, wall), ddim]).unwrap();
    let listing =
        replay::verify::rrd_with_rerun_cli(&path, &replay::verify::default_rerun()).unwrap();
    for entity in [
        "about",
        "success_vs_latency/cp1",
        "success_vs_latency/ddim",
        "tool_jerk/cp1",
    ] {
        assert!(listing.contains(entity), "{entity} missing:\n{listing}");
    }
    assert!(
        !listing.contains("tool_jerk/ddim"),
        "no wall-clock jerk for DDIM here"
    );
}
