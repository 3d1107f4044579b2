//! Training jobs on a demonstration dataset: the EDM teacher or the DDPM baseline (encoder and UNet trained
//! together, EMA evaluation weights), and CTM-local distillation of a teacher into the consistency student
//! (frozen encoder, raw teacher weights, docs/spec/policy.md 2.4 and 3).
//!
//! An output directory is a checkpoint (`config.json`, `normalizer.json`, `model.safetensors` = the weights
//! to deploy) plus the training state (`train_state.safetensors`: raw weights, optimizer moments, EMA;
//! `train_state.json`) and `report.json`. `--resume` continues from the training state to the same result
//! the uninterrupted run gives.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use candle_core::{DType, Device, Tensor, Var};
use candle_nn::VarMap;
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::checkpoint::{Checkpoint, CheckpointMeta, NetworkKind, Normalizers, FORMAT_VERSION};
use crate::config::PolicyConfig;
use crate::dataset::{window_spec, Batch, DemoData};
use crate::loss::{ddpm_loss, teacher_loss, CtmLossConfig, Distillation};
use crate::nn::init::SeededVarMap;
use crate::nn::observation::ObservationEncoder;
use crate::nn::store::{frozen_builder, frozen_tensors};
use crate::nn::vision::Crop;
use crate::nn::ConditionalUnet1D;
use crate::optim::OptimConfig;
use crate::overrides::StudentOverrides;
use crate::schedule::ddpm::DdpmSchedule;
use crate::schedule::karras::huber_c;
use crate::train::{RunConfig, StateCounters, TrainReport, Trainer};

mod distill;
pub use distill::distill;

/// Settings of one training or distillation run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FitOptions {
    pub steps: usize,
    pub batch_size: usize,
    pub seed: u64,
    pub lr: f64,
    pub warmup_steps: usize,
    /// Validation loss every this many steps (0: only at the end).
    pub validate_every: usize,
    /// Save checkpoint and training state every this many steps (0: only at the end).
    pub checkpoint_every: usize,
    /// Every k-th episode is held out for validation (0: none).
    pub validation_every_kth_episode: usize,
    /// Stop after this step with the state saved, as if interrupted (`--resume` continues the same run).
    #[serde(default)]
    pub stop_after: Option<usize>,
    /// Also keep the deployable checkpoint of every this many steps in `OUT/steps/<step>` (0: none), to
    /// evaluate how success grows with training. A multiple of `checkpoint_every`, the steps that save.
    #[serde(default)]
    pub keep_every: usize,
}

impl Default for FitOptions {
    fn default() -> Self {
        Self {
            steps: 1000,
            batch_size: 64,
            seed: 0,
            lr: 1e-4,
            warmup_steps: 500,
            validate_every: 200,
            checkpoint_every: 500,
            validation_every_kth_episode: 10,
            stop_after: None,
            keep_every: 0,
        }
    }
}

impl FitOptions {
    /// Settings that cannot run, refused before any data is loaded.
    pub fn check(&self) -> Result<()> {
        if self.batch_size == 0 {
            bail!("batch size 0");
        }
        if self.keep_every > 0
            && (self.checkpoint_every == 0 || self.keep_every % self.checkpoint_every != 0)
        {
            bail!(
                "keep every {} steps: not a multiple of checkpoint every {}, so those steps never save",
                self.keep_every,
                self.checkpoint_every
            );
        }
        Ok(())
    }
}

/// Where a run in `out` keeps the checkpoint of `step` (`FitOptions::keep_every`).
pub fn kept_checkpoint_dir(out: &Path, step: usize) -> PathBuf {
    out.join("steps").join(format!("{step:06}"))
}

/// What `train_state.json` holds: enough to refuse a resume with different settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct StateFile {
    counters: StateCounters,
    kind: NetworkKind,
    options: FitOptions,
    /// The report up to the saved step (absent in states saved before it was kept).
    #[serde(default)]
    history: TrainReport,
}

const STATE_TENSORS: &str = "train_state.safetensors";
const STATE_JSON: &str = "train_state.json";
const REPORT: &str = "report.json";

/// The teacher's training method.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// The EDM teacher (DSM loss, log-normal sigmas, Karras weights).
    Edm,
    /// Diffusion Policy's DDPM baseline (epsilon, squaredcos_cap_v2).
    Ddpm,
}

/// A run's report with where it came from, as written to `report.json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct FitReport {
    pub kind: NetworkKind,
    pub options: FitOptions,
    pub dataset: PathBuf,
    pub train_episodes: usize,
    pub validation_episodes: usize,
    pub train_frames: usize,
    pub report: TrainReport,
    /// The teacher a student was distilled from (absent for teachers, and in reports written before it was
    /// kept).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub teacher: Option<PathBuf>,
}

/// The pieces every job shares: the data, its windows and normalisers, and where results go.
struct Job<'a> {
    config: PolicyConfig,
    kind: NetworkKind,
    options: FitOptions,
    train: &'a DemoData,
    val: Option<&'a DemoData>,
    normalizers: Normalizers,
    out: &'a Path,
    device: Device,
}

impl Job<'_> {
    fn run_config(&self, ema: bool) -> RunConfig {
        RunConfig {
            steps: self.options.steps,
            seed: self.options.seed,
            optim: OptimConfig {
                lr: self.options.lr,
                warmup_steps: self.options.warmup_steps,
                ..OptimConfig::default()
            },
            // Diffusion Policy's EMA (docs/spec/policy.md 1.7); the student deploys its raw weights (3.4) unless
            // `DistillConfig::eval_ema`.
            ema: ema.then_some((0.75, 0.9999)),
            validate_every: self.options.validate_every,
            stop_after: self.options.stop_after,
        }
    }

    fn meta(&self, step: usize) -> CheckpointMeta {
        CheckpointMeta {
            format_version: FORMAT_VERSION,
            kind: self.kind,
            step: step as u64,
            seed: self.options.seed,
            config: self.config.clone(),
        }
    }

    /// Writes the deployable checkpoint (the trainer's evaluation weights and `fixed`) and the training state.
    fn save(&self, trainer: &Trainer, fixed: &HashMap<String, Tensor>) -> candle_core::Result<()> {
        let mut tensors = trainer.eval_weights();
        tensors.extend(fixed.iter().map(|(k, v)| (k.clone(), v.clone())));
        let (counters, state) = trainer.state();
        let err = |e: anyhow::Error| candle_core::Error::Msg(format!("{e:#}"));
        std::fs::create_dir_all(self.out).map_err(|e| err(e.into()))?;
        crate::checkpoint::write_atomically(&self.out.join(STATE_TENSORS), |p| {
            candle_core::safetensors::save(&state, p).map_err(|e| e.to_string())
        })
        .map_err(|e| err(e.into()))?;
        let file = StateFile {
            counters,
            kind: self.kind,
            options: self.options.clone(),
            history: trainer.history().clone(),
        };
        crate::checkpoint::write_atomically(&self.out.join(STATE_JSON), |p| {
            std::fs::write(p, serde_json::to_string_pretty(&file).expect("plain data"))
                .map_err(|e| e.to_string())
        })
        .map_err(|e| err(e.into()))?;
        let checkpoint = Checkpoint {
            meta: self.meta(trainer.step()),
            normalizers: self.normalizers.clone(),
            tensors,
        };
        checkpoint.save(self.out).map_err(|e| err(e.into()))?;
        let keep = self.options.keep_every;
        if keep > 0 && trainer.step() % keep == 0 {
            checkpoint
                .save(&kept_checkpoint_dir(self.out, trainer.step()))
                .map_err(|e| err(e.into()))?;
        }
        Ok(())
    }

    /// Restores the trainer from `out`'s training state, which must come from a run with these settings.
    fn resume(&self, trainer: &mut Trainer) -> Result<()> {
        let json = self.out.join(STATE_JSON);
        let text = std::fs::read_to_string(&json)
            .with_context(|| format!("--resume: no training state at {}", json.display()))?;
        let file: StateFile = serde_json::from_str(&text)
            .with_context(|| format!("{} does not parse", json.display()))?;
        if file.kind != self.kind {
            bail!(
                "{}: a {:?} run, not {:?}",
                json.display(),
                file.kind,
                self.kind
            );
        }
        let (mut saved, mut now) = (file.options.clone(), self.options.clone());
        // Checkpoint and validation cadence and where to stop may change on resume; what shapes the run may not.
        (saved.checkpoint_every, now.checkpoint_every) = (0, 0);
        (saved.validate_every, now.validate_every) = (0, 0);
        (saved.stop_after, now.stop_after) = (None, None);
        (saved.keep_every, now.keep_every) = (0, 0);
        if saved != now {
            bail!(
                "{}: saved with {:?}, resumed with {:?}",
                json.display(),
                file.options,
                self.options
            );
        }
        // The policy config (e.g. a student's --dropout or --ema) shapes the run as much as the options do.
        let saved = Checkpoint::read_meta(self.out).context("--resume")?;
        if saved.config != self.config {
            bail!(
                "{}: saved with another policy config than this run's (a student's --bins, --dsm-weight, \
                 --dropout or --ema, or an edited preset)",
                self.out.join("config.json").display()
            );
        }
        let path = self.out.join(STATE_TENSORS);
        let tensors = candle_core::safetensors::load(&path, &self.device)
            .with_context(|| format!("{} is not a readable training state", path.display()))?;
        trainer
            .restore(file.counters, &tensors)
            .with_context(|| format!("restoring {}", path.display()))?;
        trainer.restore_history(file.history);
        Ok(())
    }

    /// Fixed validation batches: up to 4 x batch_size windows spread over the held-out episodes.
    fn validation_batches(&self) -> Result<Vec<Batch>> {
        let Some(val) = self.val else {
            return Ok(Vec::new());
        };
        let spec = window_spec(&self.config);
        let all = val.windows(&spec);
        let want = (4 * self.options.batch_size).min(all.len());
        let picked: Vec<(usize, i64)> = (0..want)
            .map(|i| all[i * all.len() / want.max(1)])
            .collect();
        picked
            .chunks(self.options.batch_size)
            .map(|w| val.batch(&spec, w, &self.normalizers, &self.device))
            .collect()
    }

    /// Trains on random batches of the training windows (random crops), validates on the fixed held-out
    /// batches (centre crops), and saves `fixed` beside the trained weights at every checkpoint.
    fn fit(
        &self,
        trainer: &mut Trainer,
        bar: &indicatif::ProgressBar,
        fixed: &HashMap<String, Tensor>,
        loss_of: impl Fn(&Batch, Crop, &mut rand::rngs::StdRng) -> candle_core::Result<Tensor>,
    ) -> Result<TrainReport> {
        let spec = window_spec(&self.config);
        let windows = self.train.windows(&spec);
        let val_batches = self.validation_batches()?;
        let step_loss = |_: usize, r: &mut rand::rngs::StdRng| {
            let batch = self
                .train
                .random_batch(
                    &spec,
                    &windows,
                    self.options.batch_size,
                    &self.normalizers,
                    r,
                    &self.device,
                )
                .map_err(|e| candle_core::Error::Msg(format!("{e:#}")))?;
            let mut crop_rng = crate::rng::seeded(r.random());
            loss_of(&batch, Crop::Random(&mut crop_rng), r)
        };
        let validate =
            |_: &Trainer| validation_loss(&val_batches, |b, r| loss_of(b, Crop::Center, r));
        Ok(trainer.run(
            bar,
            step_loss,
            validate,
            self.options.checkpoint_every,
            |t| self.save(t, fixed),
        )?)
    }

    fn report(&self, report: TrainReport) -> Result<FitReport> {
        let fit = FitReport {
            kind: self.kind,
            options: self.options.clone(),
            dataset: PathBuf::new(),
            train_episodes: self.train.num_episodes(),
            validation_episodes: self.val.map_or(0, |v| v.num_episodes()),
            train_frames: self.train.num_frames(),
            report,
            teacher: None,
        };
        Ok(fit)
    }
}

fn write_report(out: &Path, dataset: &Path, mut fit: FitReport) -> Result<FitReport> {
    fit.dataset = dataset.to_path_buf();
    std::fs::write(out.join(REPORT), serde_json::to_string_pretty(&fit)?)
        .with_context(|| format!("writing {}", out.join(REPORT).display()))?;
    Ok(fit)
}

/// Trains the EDM teacher or the DDPM baseline from scratch (or resumes it) on `data`.
#[allow(clippy::too_many_arguments)]
pub fn train_teacher(
    config: &PolicyConfig,
    method: Method,
    dataset: &Path,
    options: &FitOptions,
    out: &Path,
    resume: bool,
    device: &Device,
    bar: &indicatif::ProgressBar,
) -> Result<FitReport> {
    options.check()?;
    if method == Method::Ddpm && config.prefix_rows > 0 {
        anyhow::bail!(
            "prefix conditioning (--prefix-rows) is for the EDM teacher and its student, not the DDPM baseline"
        );
    }
    let data = DemoData::load(dataset, config, &indicatif::ProgressBar::hidden())?;
    let (train, val) = data.split_validation(options.validation_every_kth_episode);
    let job = Job {
        config: config.clone(),
        kind: match method {
            Method::Edm => NetworkKind::EdmTeacher,
            Method::Ddpm => NetworkKind::Ddpm,
        },
        options: options.clone(),
        normalizers: train.fit_normalizers(&window_spec(config))?,
        train: &train,
        val: val.as_ref(),
        out,
        device: device.clone(),
    };
    let vars = VarMap::new();
    let vb = SeededVarMap::builder(&vars, options.seed, DType::F32, device);
    let net = ConditionalUnet1D::new(&config.teacher_unet(), vb.pp("model"))?;
    let encoder = ObservationEncoder::new(config, vb)?;
    let mut trainer = Trainer::new(&vars, &job.run_config(true))?;
    if resume {
        job.resume(&mut trainer)?;
    }
    let c = huber_c(config.horizon, config.action_dim);
    let sched = DdpmSchedule::squaredcos_cap_v2(config.ddpm_train_steps);
    let loss_of = |batch: &Batch, crop: Crop, r: &mut rand::rngs::StdRng| {
        let obs = encoder.encode_window(&batch.images, &batch.states, crop)?;
        match method {
            Method::Edm => teacher_loss(
                &net,
                &config.edm,
                &batch.actions,
                &obs,
                config.distill.distance,
                c,
                config.prefix_rows,
                r,
            ),
            Method::Ddpm => ddpm_loss(&net, &sched, &batch.actions, &obs, r),
        }
    };
    let report = job.fit(&mut trainer, bar, &HashMap::new(), loss_of)?;
    write_report(out, dataset, job.report(report)?)
}

/// Mean loss over fixed batches with fixed randomness (comparable from one validation to the next).
fn validation_loss(
    batches: &[Batch],
    mut loss: impl FnMut(&Batch, &mut rand::rngs::StdRng) -> candle_core::Result<Tensor>,
) -> candle_core::Result<Option<f64>> {
    if batches.is_empty() {
        return Ok(None);
    }
    let mut r = crate::rng::seeded(0x5eed);
    let mut total = 0.0;
    for b in batches {
        total += loss(b, &mut r)?.to_scalar::<f32>()? as f64;
    }
    Ok(Some(total / batches.len() as f64))
}
