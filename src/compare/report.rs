//! The comparison as markdown: one row per method (evaluations per chunk, success, grasps, latency, speed
//! against DDIM-15), the wall-clock table where the methods ran on it, the paper's two goals checked, and
//! the models with the commands that trained them.

use std::path::Path;

use anyhow::{Context, Result};
use policy::checkpoint::Checkpoint;
use policy::sampler::{InitialNoise, SamplerKind};

use super::training::{training, training_command};
use super::{CompareArgs, Method};
use crate::eval::{EvalClock, EvalSummary};

/// How each method met the wall clock: latency from observation to action, what the executor had to
/// do about it, and the tool path's jerk at chunk switches.
pub(super) fn wall_clock_table(rows: &[(Method, EvalSummary)]) -> String {
    let mut md = "\n| method | obs -> action p50 / p99 (ms) | rows skipped as stale | reserve ticks | underruns | tool-path jerk at switches / within chunks (mm) |\n|---|---|---|---|---|---|\n".to_string();
    for (method, s) in rows {
        let timing = s.wall_clock.as_ref();
        let latency = match timing.and_then(|w| w.obs_to_action_ms) {
            Some(p) => format!("{:.0} / {:.0}", p.p50, p.p99),
            None => "-".into(),
        };
        let jerk = match timing.and_then(|w| w.tool_jerk_mm) {
            Some(j) if j.within_chunks > 0.0 => format!(
                "{:.1} / {:.1} ({:.2}x)",
                j.at_switches,
                j.within_chunks,
                j.at_switches / j.within_chunks
            ),
            _ => "-".into(),
        };
        let e = &s.executor;
        md += &format!(
            "| {} | {latency} | {} | {} | {} | {jerk} |\n",
            method.label, e.actions_skipped, e.reserve_ticks, e.underruns
        );
    }
    md
}

/// The whole report; also written to `--report` when given, with its plots beside it (`plots`).
pub(super) fn report(args: &CompareArgs, rows: &[(Method, EvalSummary)]) -> Result<String> {
    let mut md = format!(
        "# Consistency Policy against its teacher and the DDPM baseline: `{}`\n\n",
        args.scenes.task
    );
    md += &protocol(args);
    md += "| method | network evaluations per chunk | success | grasped the cube | inference per chunk, p50 / p90 (ms) | p50 vs DDIM-15 |\n";
    md += "|---|---|---|---|---|---|\n";
    let p50 = |s: &EvalSummary| s.latency_ms.map(|l| l.p50);
    let ddim_p50 = rows
        .iter()
        .find(|(m, _)| m.sampler == SamplerKind::Ddim)
        .and_then(|(_, s)| p50(s));
    for (method, s) in rows {
        let config = Checkpoint::read_meta(&method.ckpt)
            .with_context(|| format!("reading {}", method.ckpt.display()))?
            .config;
        let evals = method.sampler.network_evaluations(
            &config,
            &policy::planner::sample_config(&config, InitialNoise::Unit),
        );
        let latency = match s.latency_ms {
            Some(l) => format!("{:.1} / {:.1}", l.p50, l.p90),
            None => "-".into(),
        };
        let speedup = match (ddim_p50, p50(s)) {
            _ if method.sampler == SamplerKind::Ddim => "the reference".into(),
            (Some(d), Some(x)) if x > 0.0 && d >= x => format!("{:.1}x faster", d / x),
            (Some(d), Some(x)) if d > 0.0 => format!("{:.1}x slower", x / d),
            _ => "-".into(),
        };
        md += &format!(
            "| {} | {evals} | {}/{} ({:.0} % +- {:.0} %) | {}/{} | {latency} | {speedup} |\n",
            method.label,
            s.successes,
            s.episodes,
            100.0 * s.success_rate,
            100.0 * s.stderr,
            s.grasped,
            s.episodes,
        );
    }
    if args.clock == EvalClock::Real {
        md += &wall_clock_table(rows);
    }
    md += &goals(rows);
    md += &models(args, rows);
    md += &regenerate(args);
    if let Some(path) = &args.report {
        std::fs::write(path, &md).with_context(|| format!("writing {}", path.display()))?;
        super::plots::write(&path.with_extension("rrd"), rows)?;
    }
    Ok(md)
}

/// What was run, on which scenes and clock, and what the columns mean.
fn protocol(args: &CompareArgs) -> String {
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
    let link_note = match args.hosts.link() {
        Some(l) => format!(
            " The policy server ran on a host of its own (`--split-hosts`: two network namespaces and a veth \
             link) with {} ms (+ up to {} ms jitter) each way.",
            l.delay_ms, l.jitter_ms
        ),
        None => String::new(),
    };
    let clock_note = match args.clock {
        EvalClock::Sim => "lock-stepped on simulated time, so success does not depend on the machine",
        EvalClock::Real => {
            "on the wall clock as on a robot (`--clock real`): inference takes the time it takes, and \
             success depends on this machine's speed"
        }
    };
    format!(
        "{} held-out scenes (seeds {}..{}), each rollout over the distributed stack (sim, base, arm, executor \
         and policy server as processes on Zenoh, {clock_note}). Latency is the wall-clock network time of one chunk (the encoder runs once per frame, \
         outside it), measured on this machine: {}.{slow_note}{horizon_note}{link_note} \"Grasped the cube\" counts the episodes in \
         which the gripper took hold of the cube at least once (the simulator's judge), to tell the failures \
         that never grasp from those that lose the cube later.\n\n",
        args.scenes.episodes,
        args.scenes.seed,
        args.scenes.seed + args.scenes.episodes.saturating_sub(1),
        machine()
    )
}

/// Each checkpoint once, with its training (from its `report.json`) and the command that trained it.
fn models(args: &CompareArgs, rows: &[(Method, EvalSummary)]) -> String {
    let mut md = "\n## The models\n\n| checkpoint | kind | trained on | steps x batch | time | steps/s |\n|---|---|---|---|---|---|\n".to_string();
    let mut seen: Vec<&Path> = Vec::new();
    let mut commands = Vec::new();
    for (method, _) in rows {
        if seen.contains(&method.ckpt.as_path()) {
            continue;
        }
        seen.push(&method.ckpt);
        let trained = training(&method.ckpt);
        if let Some(t) = &trained {
            commands.push(training_command(&method.ckpt, t, &args.teacher));
        }
        md += &match trained {
            Some(t) => format!(
                "| `{}` | {} | `{}` ({} episodes, {} frames) | {} x {} | {:.0} min | {:.2} |\n",
                method.ckpt.display(),
                serde_json::to_value(t.kind)
                    .ok()
                    .and_then(|k| k.as_str().map(String::from))
                    .unwrap_or_default(),
                t.dataset.display(),
                t.train_episodes,
                t.train_frames,
                t.report.validation.last().map_or(0, |(step, _)| *step),
                t.options.batch_size,
                t.report.seconds / 60.0,
                t.report.steps_per_s,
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
    md
}

/// The command that gives this report again.
fn regenerate(args: &CompareArgs) -> String {
    format!(
        "\nRegenerate: `stack compare --ddpm {} --teacher {} --student {} --task {} --episodes {} --seed {} --out {}{}{}{}{}{}` \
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
        match args.clock {
            EvalClock::Real => " --clock real",
            EvalClock::Sim => "",
        },
        // Inside the two hosts the run knows its link by the laptop's namespace (`--split-hosts` itself
        // was the outer run's).
        args.hosts
            .link()
            .map(|l| format!(
                " --split-hosts --link-delay-ms {} --link-jitter-ms {}",
                l.delay_ms, l.jitter_ms
            ))
            .unwrap_or_default(),
        args.report
            .as_ref()
            .map(|r| format!(" --report {}", r.display()))
            .unwrap_or_default(),
    )
}

/// The paper's two claims, checked on these numbers.
pub(super) fn goals(rows: &[(Method, EvalSummary)]) -> String {
    let find = |k: SamplerKind| rows.iter().find(|(m, _)| m.sampler == k).map(|(_, s)| s);
    let mut out = String::new();
    if let (Some(cp1), Some(heun)) = (find(SamplerKind::Cp1), find(SamplerKind::Heun)) {
        let (a, b) = (cp1.success_rate, heun.success_rate);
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
            cp1.episodes,
            heun.episodes
        );
    }
    if let (Some(cp1), Some(ddim)) = (find(SamplerKind::Cp1), find(SamplerKind::Ddim)) {
        if let (Some(a), Some(b)) = (
            cp1.latency_ms.map(|l| l.p50),
            ddim.latency_ms.map(|l| l.p50),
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
