//! `stack eval`: success rate and latency of a checkpoint with one sampler over a seed sequence, each
//! rollout recorded to rerun. The last output line is one JSON object (`EvalSummary`).

use std::cell::RefCell;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use bus::percentiles::Percentiles;
use candle_core::DType;
use clap::Args;
use executor::Counters;
use policy::checkpoint::Checkpoint;
use policy::sampler::{InitialNoise, SamplerKind};
use replay::rrd::EpisodeRecorder;
use replay::RgbImage;
use serde::Serialize;
use sim::episode::{run_episode, EpisodeOptions};
use sim::Task;

use crate::rollout::PolicyDriver;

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
    /// Weights' precision: f32, bf16 or f16.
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
    /// The laptop and the robot as two hosts (`split_hosts`): the policy server in its own network
    /// namespace, across a veth link with `--link-delay-ms` each way. Needs root; with `--clock real`.
    #[arg(long)]
    pub split_hosts: bool,
    /// One-way delay of the laptop <-> robot link (ms), with `--split-hosts`.
    #[arg(long, default_value_t = 0.0)]
    pub link_delay_ms: f64,
    /// Extra one-way delay, uniform in [0, J] (ms), with `--split-hosts`.
    #[arg(long, default_value_t = 0.0)]
    pub link_jitter_ms: f64,
    /// Rows of each new chunk the executor blends with the chunk it replaces (0: plain switching).
    #[arg(long, default_value_t = 0)]
    pub blend_rows: usize,
    /// Set by `--split-hosts` for the run inside the robot's namespace: the laptop's namespace.
    #[arg(long, hide = true)]
    pub policy_netns: Option<String>,
    #[command(flatten)]
    pub security: crate::launch_security::LaunchSecurityArgs,
}

/// The injected delay of a two-host run's link.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct LinkDelay {
    pub delay_ms: f64,
    pub jitter_ms: f64,
}

/// The clock an evaluation runs on.
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum EvalClock {
    Sim,
    Real,
}

/// The checkpoint the README demo runs, committed with the repository.
pub const DEMO_CHECKPOINT: &str =
    concat!(env!("CARGO_MANIFEST_DIR"), "/checkpoints/lite-cp-lift-cube");

/// Rows of each chunk the demo plays: 14 of 16, not the 8 the checkpoint was trained with, because its
/// one-step chunks reach the lift height only in their second half (README, "Playing more of each chunk":
/// CP-1 150/150 held-out scenes at 14 rows against 132/150 at 8).
pub const DEMO_N_ACTION_STEPS: usize = 14;

impl EvalArgs {
    /// The demo's settings: the committed checkpoint, CP-1, `lift_cube`, scene seeds 0.. (the demonstrations
    /// it learned from used seeds 1000 and up).
    pub fn demo() -> Self {
        Self {
            n_action_steps: Some(DEMO_N_ACTION_STEPS),
            ..Self::new(
                PathBuf::from(DEMO_CHECKPOINT),
                SamplerKind::Cp1,
                Scenes {
                    task: Task::LiftCube,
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
            split_hosts: false,
            link_delay_ms: 0.0,
            link_jitter_ms: 0.0,
            blend_rows: 0,
            policy_netns: None,
            security: Default::default(),
        }
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct EpisodeResult {
    pub seed: u64,
    pub success: bool,
    pub steps: usize,
    pub elapsed_s: f64,
    pub chunks: usize,
    /// How often the gripper took hold of the cube, and the highest the cube got above its start (metres):
    /// where a failed episode went wrong (never grasped, grasped and dropped, ...).
    pub grasps: u32,
    pub max_cube_lift_m: f64,
    /// The simulator's digest of the whole rollout (world states and images): equal digests, equal rollouts.
    pub digest: String,
    pub recording: PathBuf,
    /// Why the episode could not run to its end (a process of the stack died), if it could not.
    pub failure: Option<String>,
    /// After such a failure: whether the daemons had the robot holding still.
    pub robot_held: Option<bool>,
}

#[derive(Debug, Clone, Serialize)]
pub struct EvalSummary {
    pub ckpt: PathBuf,
    pub sampler: SamplerKind,
    pub task: String,
    pub episodes: usize,
    /// Rows of each chunk played before the next (the checkpoint's n_action_steps unless overridden).
    pub n_action_steps: usize,
    /// The clock the rollouts ran on (in-process rollouts run on simulated time).
    pub clock: EvalClock,
    /// On the wall clock: latency, lateness and jitter (`realtime::WallClockTiming`).
    pub wall_clock: Option<crate::realtime::WallClockTiming>,
    /// With `--split-hosts`: the laptop <-> robot link's one-way delay and jitter (ms).
    pub link: Option<LinkDelay>,
    pub successes: usize,
    pub success_rate: f64,
    /// Standard error of the success rate, sqrt(p (1 - p) / n).
    pub stderr: f64,
    /// Episodes in which the gripper took hold of the cube at least once.
    pub grasped: usize,
    /// Wall-clock time of one chunk's inference (network work on the cached frames).
    pub latency_ms: Option<Percentiles>,
    pub executor: Counters,
    pub recordings: Vec<PathBuf>,
    pub results: Vec<EpisodeResult>,
    pub seconds: f64,
}

impl EvalSummary {
    /// A few lines for people: success, latency, where the recordings are.
    pub fn table(&self) -> String {
        let mut out = format!(
            "{} with {:?} on {}: {}/{} succeeded ({:.0} % +- {:.0} %)\n",
            self.ckpt.display(),
            self.sampler,
            self.task,
            self.successes,
            self.episodes,
            100.0 * self.success_rate,
            100.0 * self.stderr
        );
        out += &format!(
            "grasped the cube in {}/{} episodes\n",
            self.grasped, self.episodes
        );
        if let Some(l) = &self.latency_ms {
            out += &format!(
                "inference per chunk: p50 {:.1} ms, p90 {:.1} ms, p99 {:.1} ms over {} chunks, {} rows played of each\n",
                l.p50, l.p90, l.p99, l.n, self.n_action_steps
            );
        }
        if let Some(w) = &self.wall_clock {
            let c = &self.executor;
            out += &format!(
                "wall clock: {} rows played, {} skipped as stale, {} reserve ticks, {} underruns\n",
                c.actions_played, c.actions_skipped, c.reserve_ticks, c.underruns
            );
            for (what, p) in [
                ("observation -> action", &w.obs_to_action_ms),
                ("row lateness", &w.lateness_ms),
            ] {
                if let Some(p) = p {
                    out += &format!(
                        "  {what}: p50 {:.1} ms, p90 {:.1} ms, p99 {:.1} ms, max {:.1} ms\n",
                        p.p50, p.p90, p.p99, p.max
                    );
                }
            }
            if let Some(j) = &w.tool_jerk_mm {
                out += &format!(
                    "  commanded tool path |third difference|: {:.3} mm at chunk switches, {:.3} mm within chunks (ratio {:.2}), peak {:.2} mm\n",
                    j.at_switches,
                    j.within_chunks,
                    j.at_switches / j.within_chunks.max(1e-9),
                    j.peak_at_switches
                );
            }
            for (name, p) in &w.jitter_ms {
                out += &format!(
                    "  {name} control period jitter: p50 {:.2} ms, p99 {:.2} ms, max {:.1} ms\n",
                    p.p50, p.p99, p.max
                );
            }
        }
        for r in &self.results {
            let verdict = match (&r.failure, r.success) {
                (Some(reason), _) => format!("failure ({reason})"),
                (None, true) => "success".into(),
                (None, false) => "failure".into(),
            };
            out += &format!(
                "  seed {:>4}: {verdict} after {:.1} s -> {}\n",
                r.seed,
                r.elapsed_s,
                r.recording.display()
            );
        }
        out
    }
}

fn rgb(image: &sim::render::Image) -> RgbImage {
    RgbImage {
        width: image.width,
        height: image.height,
        rgb: image.rgb.clone(),
    }
}

pub fn run(args: &EvalArgs, bar: &indicatif::ProgressBar) -> Result<EvalSummary> {
    let start = std::time::Instant::now();
    if (args.split_hosts || args.policy_netns.is_some()) && args.clock != EvalClock::Real {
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
    let (mut results, mut latencies, mut counters) = (Vec::new(), Vec::new(), Counters::default());
    let mut wall_clock = None;
    let note = |results: &mut Vec<EpisodeResult>, result: EpisodeResult| {
        bar.inc(1);
        results.push(result);
        let ok = results.iter().filter(|r| r.success).count();
        bar.set_message(format!("{ok}/{} succeeded", results.len()));
    };
    if args.in_process {
        let mut driver = PolicyDriver::new(
            &ckpt,
            args.sampler,
            args.initial,
            args.scenes.seed,
            dtype,
            &device,
        )?;
        for k in 0..args.scenes.episodes {
            let result = episode(args, args.scenes.seed + k, &mut driver, &mut latencies)?;
            counters += driver.schedule().counters();
            note(&mut results, result);
        }
    } else if args.clock == EvalClock::Real {
        let mut session = crate::realtime::Session::start(args, &ckpt)?;
        for k in 0..args.scenes.episodes {
            let result = session.episode(args, args.scenes.seed + k)?;
            note(&mut results, result);
        }
        counters = session.counters();
        wall_clock = Some(session.timing());
        latencies = std::mem::take(&mut session.latencies_ms);
    } else {
        let mut session = crate::distributed::Session::start(args, &ckpt)?;
        for k in 0..args.scenes.episodes {
            let result = session.episode(args, args.scenes.seed + k)?;
            note(&mut results, result);
        }
        // The executor's counters run over the whole session.
        counters = session.counters();
        latencies = std::mem::take(&mut session.latencies_ms);
    }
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
        wall_clock,
        link: args.policy_netns.as_ref().map(|_| LinkDelay {
            delay_ms: args.link_delay_ms,
            jitter_ms: args.link_jitter_ms,
        }),
        successes,
        success_rate: p,
        stderr: (p * (1.0 - p) / n.max(1) as f64).sqrt(),
        grasped: results.iter().filter(|r| r.grasps > 0).count(),
        latency_ms: Percentiles::of(&latencies),
        executor: counters,
        recordings: results.iter().map(|r| r.recording.clone()).collect(),
        results,
        seconds: start.elapsed().as_secs_f64(),
    })
}

/// One rollout on scene `seed`, recorded to `out/episode_<seed>.rrd`.
fn episode(
    args: &EvalArgs,
    seed: u64,
    driver: &mut PolicyDriver,
    latencies: &mut Vec<f64>,
) -> Result<EpisodeResult> {
    // The sampling noise of each episode depends on its scene seed only.
    driver.reset(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ 0x5eed);
    let id = format!("eval-{}-{:?}-seed-{seed}", args.scenes.task, args.sampler).to_lowercase();
    let recorder = RefCell::new(EpisodeRecorder::create(&args.out, &id)?);
    recorder
        .borrow_mut()
        .scene(&sim::SceneSpec::generate(args.scenes.task, seed))?;
    recorder.borrow_mut().event(
        0,
        0.0,
        &format!(
            "start {} seed {seed} with {:?}",
            args.scenes.task, args.sampler
        ),
    )?;
    let mut failure: Option<anyhow::Error> = None;
    let mut chunks = 0;
    let outcome = run_episode(
        args.scenes.task,
        seed,
        EpisodeOptions {
            command_delay_ticks: args.command_delay_ticks,
            ..EpisodeOptions::default()
        },
        |_, obs| {
            if failure.is_some() {
                return None;
            }
            match driver.act(obs) {
                Ok(command) => {
                    for c in driver.take_chunks() {
                        chunks += 1;
                        latencies.push(c.latency_s * 1e3);
                        if let Err(e) = recorder.borrow_mut().chunk(
                            c.step as i64,
                            c.time_s,
                            &c.actions,
                            c.latency_s,
                        ) {
                            failure = Some(e);
                        }
                    }
                    command
                }
                Err(e) => {
                    failure = Some(e);
                    None
                }
            }
        },
        |record| {
            let Some(images) = record.images else { return };
            let images = [rgb(&images[0]), rgb(&images[1])];
            // A failed write shows up at finish(); the rollout itself goes on.
            let _ = recorder.borrow_mut().step(
                record.step as i64,
                record.time_s,
                [&images[0], &images[1]],
                &record.state,
                &record.action.to_action(),
            );
        },
    );
    if let Some(e) = failure {
        return Err(e.context(format!("episode with seed {seed}")));
    }
    let m = &outcome.metrics;
    let verdict = if m.success { "success" } else { "failure" };
    let mut recorder = recorder.into_inner();
    recorder.event(
        outcome.steps as i64,
        m.elapsed_s,
        &format!("end: {verdict} after {:.1} s", m.elapsed_s),
    )?;
    let recording = recorder.finish(&episode_path(&args.out, seed))?;
    Ok(EpisodeResult {
        seed,
        success: m.success,
        steps: outcome.steps,
        elapsed_s: m.elapsed_s,
        chunks,
        grasps: m.grasps,
        max_cube_lift_m: m.max_cube_lift_m,
        digest: outcome.digest.clone(),
        recording,
        failure: None,
        robot_held: None,
    })
}

pub(crate) fn episode_path(dir: &Path, seed: u64) -> PathBuf {
    replay::recorder::rrd_path(dir, seed)
}
