//! `stack choose-horizon`: the execution horizon to deploy a checkpoint with, chosen on held-out scenes.
//! Each candidate number of rows per chunk is evaluated over the same scenes (`stack eval`, on the clock
//! asked for); the most successful wins, ties going to fewer underruns and then to fewer rows (a policy
//! that looks again sooner reacts sooner). With `--write` the choice goes into the checkpoint's
//! `config.json` as `deploy_n_action_steps`, which `policy serve` and `stack eval` then play by default.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use policy::checkpoint::Checkpoint;
use policy::sampler::SamplerKind;
use serde::Serialize;

use crate::eval::{self, EvalArgs, EvalClock, Scenes};

#[derive(Args, Debug, Clone)]
pub struct ChooseHorizonArgs {
    #[arg(long)]
    pub ckpt: PathBuf,
    #[arg(long, value_enum, default_value = "cp1")]
    pub sampler: SamplerKind,
    /// Held-out scenes: keep them apart from the demonstrations' and from the evaluation's seeds.
    #[command(flatten)]
    pub scenes: Scenes,
    /// Rows per chunk to try.
    #[arg(long, value_delimiter = ',', default_value = "8,10,12,14")]
    pub candidates: Vec<usize>,
    #[arg(long, value_enum, default_value = "sim")]
    pub clock: EvalClock,
    /// Where the evaluations go (`DIR/rows_<n>/`).
    #[arg(long)]
    pub out: PathBuf,
    /// Write the choice into the checkpoint's config.json.
    #[arg(long)]
    pub write: bool,
}

/// One candidate's outcome.
#[derive(Debug, Clone, Serialize)]
pub struct Candidate {
    pub n_action_steps: usize,
    pub successes: usize,
    pub episodes: usize,
    pub underruns: u64,
}

#[derive(Debug, Clone, Serialize)]
pub struct HorizonChoice {
    pub ckpt: PathBuf,
    pub first_seed: u64,
    pub candidates: Vec<Candidate>,
    pub chosen: usize,
    pub written: bool,
}

/// The winner: most successes, then fewest underruns, then fewest rows.
pub fn best(candidates: &[Candidate]) -> Option<usize> {
    candidates
        .iter()
        .min_by_key(|c| {
            (
                std::cmp::Reverse(c.successes),
                c.underruns,
                c.n_action_steps,
            )
        })
        .map(|c| c.n_action_steps)
}

pub fn run(args: &ChooseHorizonArgs, bar: &indicatif::ProgressBar) -> Result<HorizonChoice> {
    anyhow::ensure!(!args.candidates.is_empty(), "--candidates is empty");
    let mut candidates = Vec::new();
    for &n in &args.candidates {
        bar.set_prefix(format!("{n} rows "));
        let eval_args = EvalArgs {
            n_action_steps: Some(n),
            clock: args.clock,
            ..EvalArgs::new(
                args.ckpt.clone(),
                args.sampler,
                args.scenes,
                args.out.join(format!("rows_{n}")),
            )
        };
        let summary = eval::run(&eval_args, bar)?;
        eprintln!("{}", summary.table());
        candidates.push(Candidate {
            n_action_steps: n,
            successes: summary.successes,
            episodes: summary.episodes,
            underruns: summary.executor.underruns,
        });
    }
    let chosen = best(&candidates).context("no candidate")?;
    if args.write {
        let mut meta = Checkpoint::read_meta(&args.ckpt)?;
        meta.config.deploy_n_action_steps = Some(chosen);
        // Refused here, before writing, if it does not fit the chunk.
        meta.config.clone().deploy(None)?;
        Checkpoint::write_meta(&args.ckpt, &meta)?;
    }
    Ok(HorizonChoice {
        ckpt: args.ckpt.clone(),
        first_seed: args.scenes.seed,
        candidates,
        chosen,
        written: args.write,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn c(n: usize, successes: usize, underruns: u64) -> Candidate {
        Candidate {
            n_action_steps: n,
            successes,
            episodes: 10,
            underruns,
        }
    }

    #[test]
    fn success_first_then_underruns_then_fewer_rows() {
        assert_eq!(best(&[c(8, 7, 0), c(14, 9, 0), c(12, 9, 0)]), Some(12));
        assert_eq!(best(&[c(8, 9, 3), c(14, 9, 0)]), Some(14));
        assert_eq!(best(&[]), None);
    }
}
