//! What `stack eval` is asked: the checkpoint, sampler, scenes and output, and how the stack runs them.

use std::path::{Path, PathBuf};

use clap::Args;
use policy::sampler::{InitialNoise, SamplerKind};
use serde::{Deserialize, Serialize};
use sim::Task;

/// The held-out scenes an evaluation runs on: `episodes` scenes of `task` from seed `seed` on.
#[derive(Args, Debug, Clone, Copy)]
pub struct Scenes {
    #[arg(long, default_value = "cube_to_bin")]
    pub task: Task,
    #[arg(long, default_value_t = 50)]
    pub episodes: u64,
    /// First scene seed; episode k uses seed + k. Keep it apart from the seeds the demonstrations used.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

#[derive(Args, Debug, Clone)]
pub struct EvalArgs {
    /// A trained checkpoint directory (`policy train` / `policy distill` output).
    #[arg(long)]
    pub ckpt: PathBuf,
    #[arg(long, value_enum)]
    pub sampler: SamplerKind,
    #[command(flatten)]
    pub scenes: Scenes,
    /// Where the recordings go (`DIR/episode_<seed>.rrd`).
    #[arg(long, default_value = "eval")]
    pub out: PathBuf,
    #[arg(long, value_enum, default_value = "unit")]
    pub initial: InitialNoise,
    /// How the policy server stores the weight matrices: f32, or bf16/f16 (activations stay f32).
    #[arg(long, default_value = "f32")]
    pub dtype: String,
    #[arg(long, default_value = "cpu")]
    pub device: String,
    /// Run the policy and the robot in this process (one loop, no bus) instead of the distributed stack.
    #[arg(long)]
    pub in_process: bool,
    /// In-process only: control ticks (10 ms) each action waits before it takes effect. 0 applies it at
    /// once; 2 is the timing of the lock-stepped distributed stack (`sim::episode::BUS_COMMAND_DELAY_TICKS`).
    #[arg(long, default_value_t = 0)]
    pub command_delay_ticks: usize,
    /// Rows of each chunk played before the next (the execution horizon; default: the checkpoint's
    /// n_action_steps, 8 in both presets). The policy server and the executor both get it.
    #[arg(long)]
    pub n_action_steps: Option<usize>,
    /// `sim`: the distributed stack lock-stepped on simulated time (reproducible tables). `real`: on the
    /// wall clock as on a robot, inference taking the time it takes; the summary adds latency and jitter.
    #[arg(long, value_enum, default_value = "sim")]
    pub clock: EvalClock,
    /// Testing only: the policy server holds every chunk this long (ms) before publishing it.
    #[arg(long, default_value_t = 0)]
    pub inject_delay_ms: u64,
    #[command(flatten)]
    pub hosts: crate::split_hosts::TwoHostsArgs,
    /// Rows of each new chunk the executor blends with the chunk it replaces (0: plain switching).
    #[arg(long, default_value_t = 0)]
    pub blend_rows: usize,
    /// A prefix-conditioned checkpoint (`policy train --prefix-rows`) is given at most this many rows of
    /// the running chunk (`policy serve --prefix-rows`; default: the checkpoint's; 0: none).
    #[arg(long)]
    pub prefix_rows: Option<usize>,
    #[command(flatten)]
    pub security: crate::launch_security::LaunchSecurityArgs,
    /// Start no scene after this many seconds of wall time; the summary covers the scenes run (a soak runs
    /// one long-lived stack this way, `scripts/soak.sh`).
    #[arg(long, value_parser = safety::limit_arg::positive_finite)]
    pub max_wall_s: Option<f64>,
}

/// The clock an evaluation runs on.
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum EvalClock {
    Sim,
    Real,
}

/// The checkpoints the README demo runs, committed with the repository: one per task.
pub fn demo_checkpoint(task: Task) -> PathBuf {
    let name = match task {
        Task::LiftCube => "lite-cp-lift-cube",
        Task::CubeToBin => "lite-cp-cube-to-bin",
    };
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("checkpoints")
        .join(name)
}

/// Rows of each chunk the demo plays: 14 of 16, not the 8 the checkpoints were trained with, because the
/// `lift_cube` student's one-step chunks reach the lift height only in their second half (README, "Playing
/// more of each chunk": CP-1 150/150 held-out scenes at 14 rows against 132/150 at 8). Decided on
/// `lift_cube` before the `cube_to_bin` student existed, and kept for it (docs/results.md reports both).
pub const DEMO_N_ACTION_STEPS: usize = 14;

impl EvalArgs {
    /// The demo's settings: the committed checkpoint of `task`, CP-1, scene seeds 0.. (the demonstrations it
    /// learned from used seeds 1000 and up).
    pub fn demo(task: Task) -> Self {
        Self {
            n_action_steps: Some(DEMO_N_ACTION_STEPS),
            ..Self::new(
                demo_checkpoint(task),
                SamplerKind::Cp1,
                Scenes {
                    task,
                    episodes: 3,
                    seed: 0,
                },
                PathBuf::from("demo"),
            )
        }
    }

    /// `sampler` of `ckpt` on `scenes` into `out`, every other setting as `stack eval` defaults it
    /// (lock-stepped distributed stack, f32 on the CPU, the checkpoint's execution horizon).
    pub fn new(ckpt: PathBuf, sampler: SamplerKind, scenes: Scenes, out: PathBuf) -> Self {
        Self {
            ckpt,
            sampler,
            scenes,
            out,
            initial: InitialNoise::Unit,
            dtype: "f32".into(),
            device: "cpu".into(),
            in_process: false,
            command_delay_ticks: 0,
            n_action_steps: None,
            clock: EvalClock::Sim,
            inject_delay_ms: 0,
            hosts: Default::default(),
            blend_rows: 0,
            prefix_rows: None,
            security: Default::default(),
            max_wall_s: None,
        }
    }
}
