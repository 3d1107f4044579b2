//! `policy`: train a teacher, distil it, sample a chunk, serve it on the bus, benchmark.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Args, Parser, Subcommand};
use policy::config::PolicyConfig;
use policy::fit::{FitOptions, Method};
use policy::sampler::{InitialNoise, SamplerKind};

#[derive(Parser)]
#[command(
    name = "policy",
    about = "Consistency Policy training, sampling and benchmarks"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// Settings every training run takes.
#[derive(Args)]
struct FitArgs {
    /// The LeRobot v3 dataset to train on (`teleop collect` writes one).
    #[arg(long)]
    dataset: PathBuf,
    /// Output directory: checkpoint, training state, report.json.
    #[arg(long)]
    out: PathBuf,
    #[arg(long, default_value_t = 2000)]
    steps: usize,
    #[arg(long, default_value_t = 64)]
    batch_size: usize,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[arg(long, default_value_t = 1e-4)]
    lr: f64,
    #[arg(long, default_value_t = 500)]
    warmup_steps: usize,
    #[arg(long, default_value_t = 200)]
    validate_every: usize,
    #[arg(long, default_value_t = 500)]
    checkpoint_every: usize,
    /// Every k-th episode is held out for the validation loss (0: none).
    #[arg(long, default_value_t = 10)]
    validation_every_kth_episode: usize,
    /// Continue the run saved in --out.
    #[arg(long)]
    resume: bool,
    /// Stop after this step with the state saved; `--resume` later continues to the same result.
    #[arg(long)]
    stop_after: Option<usize>,
    /// Also keep the checkpoint of every this many steps in OUT/steps/<step> (0: none; a multiple of
    /// --checkpoint-every).
    #[arg(long, default_value_t = 0)]
    keep_every: usize,
    /// cpu or cuda:N (needs the `cuda` feature).
    #[arg(long, default_value = "cpu")]
    device: String,
}

impl FitArgs {
    fn options(&self) -> FitOptions {
        FitOptions {
            steps: self.steps,
            batch_size: self.batch_size,
            seed: self.seed,
            lr: self.lr,
            warmup_steps: self.warmup_steps,
            validate_every: self.validate_every,
            checkpoint_every: self.checkpoint_every,
            validation_every_kth_episode: self.validation_every_kth_episode,
            stop_after: self.stop_after,
            keep_every: self.keep_every,
        }
    }
}

#[derive(Subcommand)]
enum Command {
    /// Train the EDM teacher (or the DDPM baseline) on a dataset.
    Train {
        /// A preset name (lite, paper) or a config JSON file.
        #[arg(long, default_value = "lite")]
        config: String,
        #[arg(long, value_enum, default_value = "edm")]
        method: Method,
        /// Training-time real-time chunking: each training chunk is given its first 0 to N rows, so on
        /// the wall clock the next chunk continues the rows that play while it is computed (EDM teacher
        /// only; its student inherits it). Default: the config's (0, none).
        #[arg(long)]
        prefix_rows: Option<usize>,
        /// The frame the network sees the base's poses in: odom, as on the wire, or robot, the base's own
        /// at the newest observation (chunks still leave the policy in odom; the student inherits it).
        /// Default: the config's (odom).
        #[arg(long, value_enum)]
        base_frame: Option<policy::base_frame::BaseFrame>,
        #[command(flatten)]
        fit: FitArgs,
    },
    /// Distil an EDM teacher checkpoint into a consistency student (CTM-local).
    Distill {
        #[arg(long)]
        teacher: PathBuf,
        /// Karras bins N of the student's mesh (default: the teacher's config).
        #[arg(long)]
        bins: Option<usize>,
        /// Weight of the DSM term beside the CTM term (default: the teacher's config, 1; 0 switches it off).
        #[arg(long)]
        dsm_weight: Option<f64>,
        /// Dropout at every residual block of the student (default: the teacher's config; `lite` 0, `paper` 0.2).
        #[arg(long)]
        dropout: Option<f64>,
        /// Deploy an exponential moving average of the student's weights (as the teacher's: power 0.75)
        /// rather than the raw weights, which the reference deploys.
        #[arg(long)]
        ema: bool,
        /// The consistency objective (default: the teacher's config, ctm-local).
        #[arg(long, value_enum)]
        objective: Option<policy::ctm::Objective>,
        #[command(flatten)]
        fit: FitArgs,
    },
    /// Sample one chunk and print it as JSON.
    Sample {
        #[arg(long)]
        ckpt: PathBuf,
        #[arg(long, value_enum)]
        sampler: SamplerKind,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Observation from this dataset (else a mid-grey scene with the state at its normaliser's centre).
        #[arg(long)]
        dataset: Option<PathBuf>,
        #[arg(long, default_value_t = 0)]
        episode: usize,
        /// The newest observation frame used.
        #[arg(long, default_value_t = 0)]
        frame: usize,
        #[arg(long, value_enum, default_value = "unit")]
        initial: InitialNoise,
        /// How the weight matrices are stored: f32, or bf16/f16 (half the bytes read per chunk; activations
        /// stay f32).
        #[arg(long, default_value = "f32")]
        dtype: String,
        #[arg(long, default_value = "cpu")]
        device: String,
    },
    /// Serve a checkpoint on the bus: cameras and base/arm state in, <robot>/policy/chunk out,
    /// <robot>/policy/info answered.
    Serve {
        #[arg(long)]
        ckpt: PathBuf,
        #[arg(long, value_enum, default_value = "cp1")]
        sampler: SamplerKind,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        #[arg(long, value_enum, default_value = "unit")]
        initial: InitialNoise,
        /// How the weight matrices are stored: f32, or bf16/f16 (half the bytes read per chunk; activations
        /// stay f32).
        #[arg(long, default_value = "f32")]
        dtype: String,
        #[arg(long, default_value = "cpu")]
        device: String,
        /// Largest gap between the camera stamps and the states paired with them, and the longest wait for
        /// a late camera (s).
        #[arg(long, default_value_t = 0.1, value_parser = safety::limit_arg::positive_finite)]
        max_skew_s: f64,
        /// Largest gap between the images of one frame (s): independent cameras never share a stamp, so
        /// their images within this of each other are one frame, stamped with the newest. Default: half a
        /// policy period.
        #[arg(long, default_value_t = 0.5 * bus::layout::POLICY_DT, value_parser = safety::limit_arg::positive_finite)]
        max_camera_skew_s: f64,
        /// Answer `sim serve --clock sim --lockstep policy,...` tick by tick: simulated time waits for
        /// inference, so results do not depend on how fast this machine is.
        #[arg(long)]
        lockstep: bool,
        /// Frames between chunks, the rows of each chunk the executor plays (default: the checkpoint's
        /// n_action_steps); give the executor the same.
        #[arg(long)]
        n_action_steps: Option<usize>,
        /// A prefix-conditioned checkpoint (`policy train --prefix-rows`) is given at most this many rows
        /// of the running chunk (default: the checkpoint's prefix_rows; 0: none, plain switching).
        #[arg(long)]
        prefix_rows: Option<usize>,
        /// Testing only: hold every chunk this long (ms) before publishing it, as a slower network would,
        /// so the executor's handling of late chunks can be exercised.
        #[arg(long, default_value_t = 0)]
        inject_delay_ms: u64,
        #[command(flatten)]
        session: bus::SessionConfig,
    },
    /// Batch-1 latency of each sampler's network work, parameter counts, bf16, training throughput.
    Bench {
        /// Presets to measure.
        #[arg(long, value_delimiter = ',', default_value = "lite,paper")]
        presets: Vec<String>,
        /// Timed runs per fast sampler (a quarter of that for DDPM-100 and Heun).
        #[arg(long, default_value_t = 20)]
        runs: usize,
        /// Also print one JSON object with the same figures on the last line.
        #[arg(long)]
        json: bool,
    },
    /// Write one CP-1 step of a preset's networks (seeded weights, inputs, our outputs and times) for
    /// `scripts/bench_vs.sh` to run in PyTorch and ONNX Runtime.
    BenchExport {
        #[arg(long, default_value = "paper")]
        preset: String,
        #[arg(long)]
        out: PathBuf,
        /// Timed runs of each part.
        #[arg(long, default_value_t = 20)]
        runs: usize,
    },
}

fn load_config(name: &str) -> Result<PolicyConfig> {
    let path = std::path::Path::new(name);
    if path.is_file() {
        Ok(PolicyConfig::load(path)?)
    } else {
        Ok(PolicyConfig::preset(name)?)
    }
}

/// Counts allocations while `policy bench` measures (`policy::memory::allocations`), so it can say how
/// many the inference path makes per chunk once warm.
#[global_allocator]
static ALLOCATOR: policy::memory::CountingAllocator = policy::memory::CountingAllocator;

fn main() -> Result<()> {
    policy::memory::retain_freed_memory();
    policy::workers::settle_thread_count();
    match Cli::parse().command {
        Command::Train {
            config,
            method,
            prefix_rows,
            base_frame,
            fit,
        } => {
            let mut config = load_config(&config)?;
            if let Some(rows) = prefix_rows {
                config.prefix_rows = rows;
            }
            if let Some(frame) = base_frame {
                config.base_frame = frame;
            }
            config.validate()?;
            let device = policy::device::parse(&fit.device)?;
            let bar = policy::train::progress_bar(&format!("train {method:?}"));
            let report = policy::fit::train_teacher(
                &config,
                method,
                &fit.dataset,
                &fit.options(),
                &fit.out,
                fit.resume,
                &device,
                &bar,
            )?;
            bar.finish();
            println!("{}", serde_json::to_string(&report)?);
        }
        Command::Distill {
            teacher,
            bins,
            dsm_weight,
            dropout,
            ema,
            objective,
            fit,
        } => {
            let device = policy::device::parse(&fit.device)?;
            let bar = policy::train::progress_bar("distill");
            let report = policy::fit::distill(
                &teacher,
                &fit.dataset,
                &policy::overrides::StudentOverrides {
                    bins,
                    dsm_weight,
                    dropout,
                    eval_ema: ema,
                    objective,
                },
                &fit.options(),
                &fit.out,
                fit.resume,
                &device,
                &bar,
            )?;
            bar.finish();
            println!("{}", serde_json::to_string(&report)?);
        }
        Command::Sample {
            ckpt,
            sampler,
            seed,
            dataset,
            episode,
            frame,
            initial,
            dtype,
            device,
        } => {
            let device = policy::device::parse(&device)?;
            let dtype = policy::device::parse_dtype(&dtype)?;
            let out = policy::sample::sample_once(
                &ckpt,
                sampler,
                seed,
                dataset.as_deref().map(|d| (d, episode, frame)),
                initial,
                dtype,
                &device,
            )
            .with_context(|| format!("sampling {}", ckpt.display()))?;
            println!("{}", serde_json::to_string(&out)?);
        }
        Command::Serve {
            ckpt,
            sampler,
            seed,
            initial,
            dtype,
            device,
            max_skew_s,
            max_camera_skew_s,
            lockstep,
            n_action_steps,
            prefix_rows,
            inject_delay_ms,
            session,
        } => {
            bus::logging::init();
            let device = policy::device::parse(&device)?;
            let dtype = policy::device::parse_dtype(&dtype)?;
            let node = bus::Node::open(policy::serve::NODE_NAME, &session)?;
            let options = policy::serve::ServeOptions {
                sampler,
                initial,
                seed,
                max_skew_s,
                max_camera_skew_s,
                lockstep,
                n_action_steps,
                prefix_rows,
                inject_delay: std::time::Duration::from_millis(inject_delay_ms),
                ..Default::default()
            };
            policy::serve::serve(node, &ckpt, options, dtype, &device)?;
        }
        Command::Bench {
            presets,
            runs,
            json,
        } => policy::bench::run(&presets, runs, json)?,
        Command::BenchExport { preset, out, runs } => {
            policy::bench::versus::export(&preset, &out, runs)?
        }
    }
    Ok(())
}
