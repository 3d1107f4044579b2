//! `stack eval`: success rate and latency of a checkpoint with one sampler over a seed sequence, each
//! rollout recorded to rerun. The last output line is one JSON object (`EvalSummary`); each episode's result
//! is also appended to `OUT/episodes.jsonl` as it finishes, so an evaluation that ends early (a process
//! lost, a signal, a power cut) keeps what it measured.

mod args;
mod in_process;
pub mod rollouts;
mod summary;

use anyhow::{Context, Result};
use bus::percentiles::Percentiles;
use candle_core::DType;
use policy::checkpoint::Checkpoint;

pub use args::{EvalArgs, EvalClock, Scenes, DEMO_N_ACTION_STEPS};
use in_process::InProcess;
use rollouts::Rollouts;
pub use summary::{episode_path, EpisodeResult, EvalSummary, WallClockTiming};

pub fn run(args: &EvalArgs, bar: &indicatif::ProgressBar) -> Result<EvalSummary> {
    let start = std::time::Instant::now();
    if (args.hosts.split_hosts || args.hosts.policy_netns.is_some())
        && args.clock != EvalClock::Real
    {
        anyhow::bail!("--split-hosts needs --clock real (a robot's link does not lock-step)");
    }
    if args.in_process && (args.clock == EvalClock::Real || args.inject_delay_ms > 0) {
        anyhow::bail!(
            "--clock real and --inject-delay-ms apply to the distributed stack, not --in-process"
        );
    }
    if args.command_delay_ticks > 0 && !args.in_process {
        anyhow::bail!(
            "--command-delay-ticks applies to --in-process rollouts (the distributed stack has its own timing)"
        );
    }
    let device = policy::device::parse(&args.device)?;
    let dtype: DType = policy::device::parse_dtype(&args.dtype)?;
    let mut ckpt = Checkpoint::load(&args.ckpt, &device)
        .with_context(|| format!("loading {}", args.ckpt.display()))?;
    ckpt.meta.config.deploy(args.n_action_steps)?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    bar.set_length(args.scenes.episodes);
    let mut results = Vec::new();
    let mut journal = EpisodeJournal::create(&args.out)?;
    let mut note = |results: &mut Vec<EpisodeResult>, result: EpisodeResult| -> Result<()> {
        journal.append(&result)?;
        bar.inc(1);
        results.push(result);
        let ok = results.iter().filter(|r| r.success).count();
        bar.set_message(format!("{ok}/{} succeeded", results.len()));
        Ok(())
    };
    let mut rollouts: Box<dyn Rollouts> = if args.in_process {
        Box::new(InProcess::new(args, &ckpt, dtype, &device)?)
    } else if args.clock == EvalClock::Real {
        Box::new(crate::realtime::Session::start(args, &ckpt)?)
    } else {
        Box::new(crate::distributed::Session::start(args, &ckpt)?)
    };
    for k in 0..args.scenes.episodes {
        if args
            .max_wall_s
            .is_some_and(|limit| start.elapsed().as_secs_f64() > limit)
        {
            break;
        }
        let result = rollouts
            .episode(args, args.scenes.seed + k)
            .with_context(|| {
                format!(
                    "scene {} of {}; the {} finished before it are in {}",
                    k + 1,
                    args.scenes.episodes,
                    results.len(),
                    args.out.join(EPISODES_FILE).display()
                )
            })?;
        note(&mut results, result)?;
    }
    let measured = rollouts.finish();
    let latencies = measured.latencies_ms;
    let n = results.len();
    let successes = results.iter().filter(|r| r.success).count();
    let p = successes as f64 / n.max(1) as f64;
    Ok(EvalSummary {
        ckpt: args.ckpt.clone(),
        sampler: args.sampler,
        task: args.scenes.task.to_string(),
        episodes: n,
        n_action_steps: ckpt.meta.config.n_action_steps,
        clock: args.clock,
        wall_clock: measured.wall_clock,
        link: args.hosts.link(),
        successes,
        success_rate: p,
        stderr: (p * (1.0 - p) / n.max(1) as f64).sqrt(),
        grasped: results.iter().filter(|r| r.grasps > 0).count(),
        latency_ms: Percentiles::of(&latencies),
        executor: measured.counters,
        recordings: results.iter().map(|r| r.recording.clone()).collect(),
        results,
        seconds: start.elapsed().as_secs_f64(),
    })
}

/// Where each finished episode's result goes, one JSON line each.
pub const EPISODES_FILE: &str = "episodes.jsonl";

/// `OUT/episodes.jsonl`, started afresh by each evaluation into OUT (as its recordings are replaced), each
/// line flushed as its episode finishes.
struct EpisodeJournal {
    path: std::path::PathBuf,
    file: std::fs::File,
}

impl EpisodeJournal {
    fn create(out: &std::path::Path) -> Result<Self> {
        let path = out.join(EPISODES_FILE);
        let file =
            std::fs::File::create(&path).with_context(|| format!("creating {}", path.display()))?;
        Ok(Self { path, file })
    }

    fn append(&mut self, result: &EpisodeResult) -> Result<()> {
        use std::io::Write;
        let line = serde_json::to_string(result)?;
        writeln!(self.file, "{line}")
            .and_then(|()| self.file.sync_data())
            .with_context(|| format!("writing {}", self.path.display()))
    }
}
