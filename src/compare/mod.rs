//! `stack compare`: the paper's comparison on our task. The DDPM baseline (DDPM-100 and DDIM-15), the EDM
//! teacher (Heun) and its consistency student (CP-1 and CP-3) each evaluated with `stack eval` on the same
//! held-out scenes over the distributed stack, tabled as markdown with their network evaluations, latency and
//! training time. Each evaluation's summary is kept in `OUT/<sampler>.json` and reused when its settings are
//! the same, so a long comparison can be finished in a later session.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::Args;
use policy::checkpoint::Checkpoint;
use policy::sampler::SamplerKind;

use crate::eval::{self, EvalArgs, EvalClock, EvalSummary, Scenes};

mod plots;
mod report;
mod training;

use report::report;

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
    /// Every method with the policy server on a host of its own behind a link (`stack eval --split-hosts`).
    #[command(flatten)]
    pub hosts: crate::split_hosts::TwoHostsArgs,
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

/// The summary of an earlier run with exactly these settings, if there is one: the same checkpoint, task,
/// scenes, clock and execution horizon (the one asked for, else the one the checkpoint deploys).
fn cached(path: &Path, ckpt: &Path, args: &CompareArgs, episodes: u64) -> Option<EvalSummary> {
    let summary: EvalSummary = serde_json::from_str(&std::fs::read_to_string(path).ok()?).ok()?;
    let mut config = Checkpoint::read_meta(ckpt).ok()?.config;
    config.deploy(args.n_action_steps).ok()?;
    let same = summary.ckpt == ckpt
        && summary.task == args.scenes.task.to_string()
        && summary.episodes as u64 == episodes
        && summary.results.first().map(|r| r.seed) == Some(args.scenes.seed)
        && summary.n_action_steps == config.n_action_steps
        && summary.clock == args.clock
        && summary.link == args.hosts.link();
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
                    hosts: args.hosts.clone(),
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
                std::fs::write(&summary_path, serde_json::to_string_pretty(&summary)?)
                    .with_context(|| format!("writing {}", summary_path.display()))?;
                summary
            }
        };
        rows.push((method, summary));
    }
    report(args, &rows)
}

#[cfg(test)]
mod tests;
