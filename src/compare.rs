//! `stack compare`: the paper's comparison on our task. The DDPM baseline (DDPM-100 and DDIM-15), the EDM
//! teacher (Heun) and its consistency student (CP-1 and CP-3) each evaluated with `stack eval` on the same
//! held-out scenes over the distributed stack, tabled as markdown with their network evaluations, latency and
//! training time. Each evaluation's summary is kept in `OUT/<sampler>.json` and reused when its settings are
//! the same, so a long comparison can be finished in a later session.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::Args;
use policy::checkpoint::Checkpoint;
use policy::config::PolicyConfig;
use policy::overrides::StudentOverrides;
use policy::sampler::{InitialNoise, SamplerKind};
use serde_json::Value;

use crate::eval::{self, EvalArgs, EvalClock, Scenes};

#[derive(Args, Debug, Clone)]
pub struct CompareArgs {
    /// The DDPM baseline checkpoint (`policy train --method ddpm`): DDPM-100 and DDIM-15.
    #[arg(long)]
    pub ddpm: PathBuf,
    /// The EDM teacher checkpoint (`policy train --method edm`): Heun.
    #[arg(long)]
    pub teacher: PathBuf,
    /// The consistency student distilled from it (`policy distill`): CP-1 and CP-3.
    #[arg(long)]
    pub student: PathBuf,
    #[command(flatten)]
    pub scenes: Scenes,
    /// Where the evaluations (summaries, recordings, logs) go.
    #[arg(long)]
    pub out: PathBuf,
    /// Also write the markdown report here.
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// Only these samplers (default: all five).
    #[arg(long, value_delimiter = ',', value_enum)]
    pub samplers: Vec<SamplerKind>,
    /// Scenes for DDPM-100 and Heun, which take 100 and 158 network evaluations per chunk (default: as
    /// many as the others); their rows then cover the first N scenes only.
    #[arg(long)]
    pub slow_episodes: Option<u64>,
    /// Rows of each chunk played before the next, for every method (`stack eval --n-action-steps`; default:
    /// each checkpoint's n_action_steps).
    #[arg(long)]
    pub n_action_steps: Option<usize>,
    /// The clock every method runs on (`stack eval --clock`).
    #[arg(long, value_enum, default_value = "sim")]
    pub clock: EvalClock,
}

/// Whether a sampler is one of the many-step ones `--slow-episodes` applies to.
fn slow(sampler: SamplerKind) -> bool {
    matches!(sampler, SamplerKind::Ddpm | SamplerKind::Heun)
}

impl CompareArgs {
    fn episodes_for(&self, sampler: SamplerKind) -> u64 {
        match self.slow_episodes {
            Some(n) if slow(sampler) => n.min(self.scenes.episodes),
            _ => self.scenes.episodes,
        }
    }
}

/// One line of the table: which checkpoint, which sampler.
struct Method {
    label: &'static str,
    sampler: SamplerKind,
    ckpt: PathBuf,
}

fn methods(args: &CompareArgs) -> Vec<Method> {
    let all = [
        ("DDPM-100 (baseline)", SamplerKind::Ddpm, &args.ddpm),
        ("DDIM-15 (baseline)", SamplerKind::Ddim, &args.ddpm),
        ("EDM teacher, Heun", SamplerKind::Heun, &args.teacher),
        (
            "Consistency Policy, 1 step",
            SamplerKind::Cp1,
            &args.student,
        ),
        (
            "Consistency Policy, 3 steps",
            SamplerKind::Cp3,
            &args.student,
        ),
    ];
    all.into_iter()
        .filter(|(_, s, _)| args.samplers.is_empty() || args.samplers.contains(s))
        .map(|(label, sampler, ckpt)| Method {
            label,
            sampler,
            ckpt: ckpt.clone(),
        })
        .collect()
}

fn name(sampler: SamplerKind) -> String {
    format!("{sampler:?}").to_lowercase()
}

/// The summary of an earlier run with exactly these settings, if there is one.
fn cached(path: &Path, ckpt: &Path, args: &CompareArgs, episodes: u64) -> Option<Value> {
    let summary: Value = serde_json::from_str(&std::fs::read_to_string(path).ok()?).ok()?;
    let same = summary["ckpt"].as_str() == Some(&ckpt.display().to_string())
        && summary["task"].as_str() == Some(&args.scenes.task.to_string())
        && summary["episodes"].as_u64() == Some(episodes)
        && summary["results"][0]["seed"].as_u64() == Some(args.scenes.seed);
    // The execution horizon asked for and the one played; summaries from before it was recorded played the
    // checkpoint's own.
    let trained = recorded_config(ckpt).and_then(|c| {
        c["deploy_n_action_steps"]
            .as_u64()
            .or(c["n_action_steps"].as_u64())
    });
    let wanted = args.n_action_steps.map(|n| n as u64).or(trained);
    let played = summary["n_action_steps"].as_u64().or(trained);
    // Summaries from before the clock was recorded ran lock-stepped.
    let clock = summary["clock"].as_str().unwrap_or("sim");
    let same =
        same && wanted == played && serde_json::to_value(args.clock).ok()?.as_str() == Some(clock);
    same.then_some(summary)
}

/// Evaluates every method (or reuses its summary) and returns the markdown report.
pub fn run(args: &CompareArgs, bar: &indicatif::ProgressBar) -> Result<String> {
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let mut rows = Vec::new();
    for method in methods(args) {
        let summary_path = args.out.join(format!("{}.json", name(method.sampler)));
        let episodes = args.episodes_for(method.sampler);
        let summary = match cached(&summary_path, &method.ckpt, args, episodes) {
            Some(s) => s,
            None => {
                bar.set_prefix(format!("{} ", method.label));
                bar.set_position(0);
                let eval_args = EvalArgs {
                    n_action_steps: args.n_action_steps,
                    clock: args.clock,
                    ..EvalArgs::new(
                        method.ckpt.clone(),
                        method.sampler,
                        Scenes {
                            episodes,
                            ..args.scenes
                        },
                        args.out.join(name(method.sampler)),
                    )
                };

                let summary = eval::run(&eval_args, bar)?;
                eprintln!("{}", summary.table());
                let summary = serde_json::to_value(summary)?;
                std::fs::write(&summary_path, serde_json::to_string_pretty(&summary)?)
                    .with_context(|| format!("writing {}", summary_path.display()))?;
                summary
            }
        };
        rows.push((method, summary));
    }
    report(args, &rows)
}

/// How each method met the wall clock: latency from observation to action, what the executor had to
/// do about it, and the tool path's jerk at chunk switches.
fn wall_clock_table(rows: &[(Method, Value)]) -> String {
    let mut md = "\n| method | obs -> action p50 / p99 (ms) | rows skipped as stale | reserve ticks | underruns | tool-path jerk at switches / within chunks (mm) |\n|---|---|---|---|---|---|\n".to_string();
    for (method, s) in rows {
        let w = &s["wall_clock"];
        let e = &s["executor"];
        let latency = match (
            w["obs_to_action_ms"]["p50"].as_f64(),
            w["obs_to_action_ms"]["p99"].as_f64(),
        ) {
            (Some(a), Some(b)) => format!("{a:.0} / {b:.0}"),
            _ => "-".into(),
        };
        let jerk = match (
            w["tool_jerk_mm"]["at_switches"].as_f64(),
            w["tool_jerk_mm"]["within_chunks"].as_f64(),
        ) {
            (Some(a), Some(b)) if b > 0.0 => format!("{a:.1} / {b:.1} ({:.2}x)", a / b),
            _ => "-".into(),
        };
        md += &format!(
            "| {} | {latency} | {} | {} | {} | {jerk} |\n",
            method.label, e["actions_skipped"], e["reserve_ticks"], e["underruns"]
        );
    }
    md
}

fn training(ckpt: &Path) -> Option<Value> {
    serde_json::from_str(&std::fs::read_to_string(ckpt.join("report.json")).ok()?).ok()
}

fn report(args: &CompareArgs, rows: &[(Method, Value)]) -> Result<String> {
    let mut md = format!(
        "# Consistency Policy against its teacher and the DDPM baseline: `{}`\n\n",
        args.scenes.task
    );
    let slow_note = match args.slow_episodes {
        Some(n) if n < args.scenes.episodes => format!(
            " DDPM-100 and Heun (100 and 158 network evaluations per chunk) ran on the first {n} of those scenes \
             only (`--slow-episodes`), so their success rates carry the wider error bars shown."
        ),
        _ => String::new(),
    };
    let horizon_note = args.n_action_steps.map_or(String::new(), |n| {
        format!(
            " Every method plays {n} rows of each chunk before the next (`--n-action-steps {n}`, in \
             place of the n_action_steps each checkpoint was trained with)."
        )
    });
    let clock_note = match args.clock {
        EvalClock::Sim => "lock-stepped on simulated time, so success does not depend on the machine",
        EvalClock::Real => {
            "on the wall clock as on a robot (`--clock real`): inference takes the time it takes, and \
             success depends on this machine's speed"
        }
    };
    md += &format!(
        "{} held-out scenes (seeds {}..{}), each rollout over the distributed stack (sim, base, arm, executor \
         and policy server as processes on Zenoh, {clock_note}). Latency is the wall-clock network time of one chunk (the encoder runs once per frame, \
         outside it), measured on this machine: {}.{slow_note}{horizon_note} \"Grasped the cube\" counts the episodes in \
         which the gripper took hold of the cube at least once (the simulator's judge), to tell the failures \
         that never grasp from those that lose the cube later.\n\n",
        args.scenes.episodes,
        args.scenes.seed,
        args.scenes.seed + args.scenes.episodes.saturating_sub(1),
        machine()
    );
    md += "| method | network evaluations per chunk | success | grasped the cube | inference per chunk, p50 / p90 (ms) | p50 vs DDIM-15 |\n";
    md += "|---|---|---|---|---|---|\n";
    let p50 = |s: &Value| s["latency_ms"]["p50"].as_f64();
    let ddim_p50 = rows
        .iter()
        .find(|(m, _)| m.sampler == SamplerKind::Ddim)
        .and_then(|(_, s)| p50(s));
    for (method, s) in rows {
        let ckpt = Checkpoint::load(&method.ckpt, &candle_core::Device::Cpu)
            .with_context(|| format!("loading {}", method.ckpt.display()))?;
        let config = &ckpt.meta.config;
        let evals = method.sampler.network_evaluations(
            config,
            &policy::planner::sample_config(config, InitialNoise::Unit),
        );
        let latency = match (p50(s), s["latency_ms"]["p90"].as_f64()) {
            (Some(a), Some(b)) => format!("{a:.1} / {b:.1}"),
            _ => "-".into(),
        };
        let speedup = match (ddim_p50, p50(s)) {
            _ if method.sampler == SamplerKind::Ddim => "the reference".into(),
            (Some(d), Some(x)) if x > 0.0 && d >= x => format!("{:.1}x faster", d / x),
            (Some(d), Some(x)) if d > 0.0 => format!("{:.1}x slower", x / d),
            _ => "-".into(),
        };
        // Summaries written before grasps were counted have no such field.
        let grasped = s["grasped"]
            .as_u64()
            .map_or("-".into(), |g| format!("{g}/{}", s["episodes"]));
        md += &format!(
            "| {} | {evals} | {}/{} ({:.0} % +- {:.0} %) | {grasped} | {latency} | {speedup} |\n",
            method.label,
            s["successes"],
            s["episodes"],
            100.0 * s["success_rate"].as_f64().unwrap_or(0.0),
            100.0 * s["stderr"].as_f64().unwrap_or(0.0),
        );
    }
    if args.clock == EvalClock::Real {
        md += &wall_clock_table(rows);
    }
    md += &goals(rows);
    md += "\n## The models\n\n| checkpoint | kind | trained on | steps x batch | time | steps/s |\n|---|---|---|---|---|---|\n";
    let mut seen = Vec::new();
    let mut commands = Vec::new();
    for (method, _) in rows {
        if seen.contains(&method.ckpt) {
            continue;
        }
        seen.push(method.ckpt.clone());
        let trained = training(&method.ckpt);
        if let Some(t) = &trained {
            commands.push(training_command(&method.ckpt, t, &args.teacher));
        }
        md += &match trained {
            Some(t) => format!(
                "| `{}` | {} | `{}` ({} episodes, {} frames) | {} x {} | {:.0} min | {:.2} |\n",
                method.ckpt.display(),
                t["kind"].as_str().unwrap_or("?"),
                t["dataset"].as_str().unwrap_or("?"),
                t["train_episodes"],
                t["train_frames"],
                t["report"]["validation"]
                    .as_array()
                    .and_then(|v| v.last())
                    .and_then(|v| v[0].as_u64())
                    .unwrap_or(0),
                t["options"]["batch_size"],
                t["report"]["seconds"].as_f64().unwrap_or(0.0) / 60.0,
                t["report"]["steps_per_s"].as_f64().unwrap_or(0.0),
            ),
            None => format!(
                "| `{}` | | | | not recorded (no report.json: the run was stopped before it wrote one) | |\n",
                method.ckpt.display()
            ),
        };
    }
    if !commands.is_empty() {
        md += "\nTrained with (`scripts/compare.sh` runs these):\n\n```\n";
        md += &commands.join("\n");
        md += "\n```\n";
    }
    md += &format!(
        "\nRegenerate: `stack compare --ddpm {} --teacher {} --student {} --task {} --episodes {} --seed {} --out {}{}{}{}` \
         (`scripts/compare.sh` trains the three checkpoints first when they are missing). Per-episode results, \
         recordings and process logs are under the `--out` directory.\n",
        args.ddpm.display(),
        args.teacher.display(),
        args.student.display(),
        args.scenes.task,
        args.scenes.episodes,
        args.scenes.seed,
        args.out.display(),
        args.slow_episodes
            .map(|n| format!(" --slow-episodes {n}"))
            .unwrap_or_default(),
        args.n_action_steps
            .map(|n| format!(" --n-action-steps {n}"))
            .unwrap_or_default(),
        args.report
            .as_ref()
            .map(|r| format!(" --report {}", r.display()))
            .unwrap_or_default(),
    );
    if let Some(path) = &args.report {
        std::fs::write(path, &md).with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(md)
}

/// The policy config a checkpoint directory records (`config.json`'s `config`), read without its weights.
fn recorded_config(dir: &Path) -> Option<Value> {
    let text = std::fs::read_to_string(dir.join("config.json")).ok()?;
    let mut meta: Value = serde_json::from_str(&text).ok()?;
    Some(meta["config"].take())
}

/// `policy distill`'s options for where the student's config departs from its teacher's (the ablations).
fn student_override_args(student: &Value, teacher_dir: &Path) -> Option<String> {
    let typed = |v: Value| serde_json::from_value::<PolicyConfig>(v).ok();
    let (student, teacher) = (
        typed(student.clone())?,
        typed(recorded_config(teacher_dir)?)?,
    );
    Some(StudentOverrides::between(&teacher, &student).cli_args())
}

/// The `policy` command that trained the checkpoint in `ckpt`, from its `report.json` (`t`). A student's
/// report names its teacher (one written before reports did is taken to come from `teacher`), and the options
/// by which its config departs from that teacher's are listed.
fn training_command(ckpt: &Path, t: &Value, teacher: &Path) -> String {
    let o = &t["options"];
    let recorded = recorded_config(ckpt).unwrap_or(Value::Null);
    let config = recorded["name"].as_str().unwrap_or("?");
    let head = match t["kind"].as_str() {
        Some("consistency_student") => {
            let teacher = t["teacher"]
                .as_str()
                .map_or(teacher.to_path_buf(), PathBuf::from);
            let overrides = student_override_args(&recorded, &teacher).unwrap_or_default();
            format!("policy distill --teacher {}{overrides}", teacher.display())
        }
        Some("ddpm") => format!("policy train --config {config} --method ddpm"),
        _ => format!("policy train --config {config} --method edm"),
    };
    let mut line = format!(
        "{head} --dataset {} --out {} --steps {} --batch-size {} --lr {} --warmup-steps {} --seed {}",
        t["dataset"].as_str().unwrap_or("?"),
        ckpt.display(),
        o["steps"],
        o["batch_size"],
        o["lr"],
        o["warmup_steps"],
        o["seed"],
    );
    if o["validation_every_kth_episode"].as_u64() != Some(10) {
        line += &format!(
            " --validation-every-kth-episode {}",
            o["validation_every_kth_episode"]
        );
    }
    // A run stopped before the end of its schedule is a different model from the whole run.
    if let Some(stop) = o["stop_after"].as_u64() {
        if Some(stop) < o["steps"].as_u64() {
            line += &format!(" --stop-after {stop}");
        }
    }
    line
}

/// The paper's two claims, checked on these numbers.
fn goals(rows: &[(Method, Value)]) -> String {
    let find = |k: SamplerKind| rows.iter().find(|(m, _)| m.sampler == k).map(|(_, s)| s);
    let mut out = String::new();
    if let (Some(cp1), Some(heun)) = (find(SamplerKind::Cp1), find(SamplerKind::Heun)) {
        let (a, b) = (
            cp1["success_rate"].as_f64().unwrap_or(0.0),
            heun["success_rate"].as_f64().unwrap_or(0.0),
        );
        // A teacher that never succeeds gives nothing to be close to: 0 % against 0 % says only that the
        // models have not learned the task.
        let verdict = if b == 0.0 {
            "not established (the teacher succeeds on no scene)"
        } else if a >= b - 0.05 {
            "met"
        } else {
            "not met"
        };
        out += &format!(
            "\n- CP-1 within 5 points of the teacher: **{verdict}** ({:.0} % against {:.0} %, over {} and {} scenes).\n",
            100.0 * a,
            100.0 * b,
            cp1["episodes"],
            heun["episodes"]
        );
    }
    if let (Some(cp1), Some(ddim)) = (find(SamplerKind::Cp1), find(SamplerKind::Ddim)) {
        if let (Some(a), Some(b)) = (
            cp1["latency_ms"]["p50"].as_f64(),
            ddim["latency_ms"]["p50"].as_f64(),
        ) {
            let verdict = if b >= 10.0 * a { "met" } else { "not met" };
            out += &format!(
                "- CP-1 at least 10x faster per chunk than DDIM-15: **{verdict}** ({:.1}x).\n",
                b / a
            );
        }
    }
    out
}

fn machine() -> String {
    let cores = std::thread::available_parallelism().map_or(0, |n| n.get());
    let profile = if cfg!(debug_assertions) {
        "debug-profile binaries with optimised dependencies"
    } else {
        "release binaries"
    };
    format!("{cores} CPU cores, {profile}")
}

#[cfg(test)]
mod tests;
