use super::*;
use sim::Task;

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
    }
}

fn row(sampler: SamplerKind, success: f64, p50: f64) -> (Method, Value) {
    let summary = serde_json::json!({"success_rate": success, "latency_ms": {"p50": p50}});
    let method = Method {
        label: "x",
        sampler,
        ckpt: "c".into(),
    };
    (method, summary)
}

#[test]
fn the_wall_clock_table_reports_latency_underruns_and_jerk() {
    let (method, mut summary) = row(SamplerKind::Cp1, 1.0, 6.0);
    summary["executor"] =
        serde_json::json!({"actions_skipped": 136, "reserve_ticks": 0, "underruns": 2});
    summary["wall_clock"] = serde_json::json!({
        "obs_to_action_ms": {"p50": 100.1, "p99": 101.0},
        "tool_jerk_mm": {"at_switches": 21.0, "within_chunks": 28.0},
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

#[test]
fn each_model_is_listed_with_the_command_that_trained_it() {
    let report = |kind: &str, stop: Value| {
        serde_json::json!({"kind": kind, "dataset": "demos", "options": {"steps": 3000,
            "batch_size": 16, "lr": 0.0003, "warmup_steps": 100, "seed": 1,
            "validation_every_kth_episode": 10, "stop_after": stop}})
    };
    let dir = tempfile::tempdir().unwrap();
    let meta = serde_json::json!({"config": {"name": "lite"}});
    std::fs::write(dir.path().join("config.json"), meta.to_string()).unwrap();
    let line = training_command(dir.path(), &report("ddpm", 3000.into()), Path::new("t"));
    let want = format!(
        "policy train --config lite --method ddpm --dataset demos --out {} --steps 3000 \
         --batch-size 16 --lr 0.0003 --warmup-steps 100 --seed 1",
        dir.path().display()
    );
    assert_eq!(line, want);
    let stopped = training_command(
        dir.path(),
        &report("edm_teacher", 700.into()),
        Path::new("t"),
    );
    assert!(
        stopped.contains("--method edm") && stopped.ends_with(" --stop-after 700"),
        "{stopped}"
    );
    // A student names its teacher, else the comparison's teacher is taken.
    let mut student = report("consistency_student", Value::Null);
    let line = training_command(dir.path(), &student, Path::new("t"));
    assert!(
        line.starts_with("policy distill --teacher t --dataset"),
        "{line}"
    );
    student["teacher"] = "elsewhere".into();
    let line = training_command(dir.path(), &student, Path::new("t"));
    assert!(
        line.starts_with("policy distill --teacher elsewhere "),
        "{line}"
    );
    // Where the student's config departs from its teacher's, the options that made it are listed.
    let teacher = tempfile::tempdir().unwrap();
    let config = |bins: usize, dropout: f64| {
        let mut config = PolicyConfig::preset("lite").unwrap();
        config.edm.bins = bins;
        config.distill.dropout = dropout;
        serde_json::json!({ "config": config }).to_string()
    };
    std::fs::write(teacher.path().join("config.json"), config(80, 0.2)).unwrap();
    std::fs::write(dir.path().join("config.json"), config(80, 0.0)).unwrap();
    student["teacher"] = teacher.path().to_str().unwrap().into();
    let line = training_command(dir.path(), &student, Path::new("t"));
    let want = format!(
        "--teacher {} --dropout 0.0 --dataset",
        teacher.path().display()
    );
    assert!(line.contains(&want), "{line}");
    std::fs::write(dir.path().join("config.json"), config(20, 0.2)).unwrap();
    let line = training_command(dir.path(), &student, Path::new("t"));
    assert!(
        line.contains(" --bins 20 --dataset") && !line.contains("--dropout"),
        "{line}"
    );
}

#[test]
fn a_summary_is_reused_only_for_the_same_settings() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("cp1.json");
    let summary = serde_json::json!({"ckpt": "s", "task": "lift_cube", "episodes": 50,
        "results": [{"seed": 0}]});
    std::fs::write(&path, summary.to_string()).unwrap();
    let a = args();
    assert!(cached(&path, Path::new("s"), &a, 50).is_some());
    assert!(cached(&path, Path::new("other"), &a, 50).is_none());
    assert!(cached(&path, Path::new("s"), &a, 10).is_none());
    let elsewhere = CompareArgs {
        scenes: Scenes {
            seed: 5,
            ..a.scenes
        },
        ..a.clone()
    };
    assert!(cached(&path, Path::new("s"), &elsewhere, 50).is_none());
    assert!(cached(&dir.path().join("missing.json"), Path::new("s"), &a, 50).is_none());
    // A summary played at another execution horizon is not reused.
    let horizon = |n: Option<usize>| CompareArgs {
        n_action_steps: n,
        ..a.clone()
    };
    assert!(cached(&path, Path::new("s"), &horizon(Some(14)), 50).is_none());
    let long = dir.path().join("long.json");
    let mut played_14 = summary.clone();
    played_14["n_action_steps"] = 14.into();
    std::fs::write(&long, played_14.to_string()).unwrap();
    assert!(cached(&long, Path::new("s"), &horizon(Some(14)), 50).is_some());
    assert!(cached(&long, Path::new("s"), &horizon(Some(8)), 50).is_none());
    assert!(cached(&long, Path::new("s"), &a, 50).is_none());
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
