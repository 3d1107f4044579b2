//! `policy bench`: batch-1 latency of every sampler's network work, parameter counts, peak memory, training
//! throughput and reduced-precision inference, per preset. Weights are seeded random: latency does not depend
//! on their values. The UNet rows take observation features as given; the encoder row encodes one new frame of
//! every camera; the end-to-end row is what `policy serve` pays per chunk (`inference::Policy`: the new frame
//! encoded, the older one cached, CP-1, unnormalised).

use std::time::Instant;

use anyhow::Result;
use candle_core::{DType, Device, Tensor};
use candle_nn::VarMap;
use indicatif::{ProgressBar, ProgressStyle};
use rand::rngs::StdRng;
use serde::Serialize;

use crate::checkpoint::{Checkpoint, CheckpointMeta, NetworkKind, Normalizers, FORMAT_VERSION};
use crate::config::PolicyConfig;
use crate::inference::Policy;
use crate::loss::teacher_loss;
use crate::nn::init::SeededVarMap;
use crate::nn::inventory::ParamInventory;
use crate::nn::observation::ObservationEncoder;
use crate::nn::store::{frozen_builder, frozen_tensors};
use crate::nn::vision::Crop;
use crate::nn::ConditionalUnet1D;
use crate::normalizer::Normalizer;
use crate::optim::OptimConfig;
use crate::rng;
use crate::sampler::{
    sample_consistency, sample_ddim, sample_ddpm, sample_heun, SampleConfig, SamplerKind,
};
use crate::schedule::ddpm::DdpmSchedule;
use crate::schedule::karras::huber_c;

mod kernels;
mod training;
use training::{full_teacher_step, FULL_TRAIN_BATCH};
pub mod versus;
use kernels::bench_kernels;
pub use kernels::{peak_memory_mib, KernelTiming};

#[derive(Debug, Clone, Serialize)]
pub struct Timing {
    pub median_ms: f64,
    pub p90_ms: f64,
    pub runs: usize,
}

/// CP-1 with weights stored in a reduced precision: its time, and the largest change of the chunk (normalised
/// units) from f32 weights.
#[derive(Debug, Clone, Serialize)]
pub struct ReducedPrecision {
    pub dtype: String,
    pub timing: Timing,
    pub max_abs_change: f32,
}

#[derive(Debug, Clone, Serialize)]
pub struct PresetReport {
    pub preset: String,
    pub teacher_params: usize,
    pub student_params: usize,
    /// sampler -> network time per chunk
    pub samplers: Vec<(String, usize, Timing)>,
    /// CP-1 with the student's weight matrices stored in bf16, then in f16 (activations f32).
    pub cp1_reduced: Vec<ReducedPrecision>,
    pub teacher_train_steps_per_s: f64,
    pub train_batch: usize,
    /// A whole teacher training step at batch 16 as `policy train` runs it: both cameras' two frames
    /// through the trainable encoder (random crops), the EDM loss, backward, AdamW. None without cameras.
    pub full_train_steps_per_s: Option<f64>,
    /// Encoding one new frame of every camera (what a server does per request; the older frame is cached).
    /// None for a preset without cameras.
    pub encoder_new_frame: Option<Timing>,
    /// One new frame of every camera encoded, then CP-1 on the cached window (the server's path per chunk),
    /// per precision of the stored weights (f32, bf16, f16). Empty for a preset without cameras.
    pub cp1_end_to_end: Vec<(String, Timing)>,
    /// The heap allocations of one such chunk once warm, per precision (None where not counted: the
    /// `policy` binary counts them, a library user's process does not).
    pub cp1_end_to_end_allocations: Vec<(String, Option<crate::memory::Allocations>)>,
}

pub(crate) fn time_runs(
    runs: usize,
    bar: &ProgressBar,
    mut f: impl FnMut() -> Result<()> + Send,
) -> Result<Timing> {
    // On a pool worker, as `inference::Policy` runs (`workers`).
    let mut ms = crate::workers::on_pool(|| -> Result<Vec<f64>> {
        f()?; // warm-up: first-touch allocations and thread pools
        let mut ms = Vec::with_capacity(runs);
        for _ in 0..runs {
            let t = Instant::now();
            f()?;
            ms.push(t.elapsed().as_secs_f64() * 1e3);
            bar.inc(1);
        }
        Ok(ms)
    })?;
    ms.sort_by(f64::total_cmp);
    let at = |q: f64| ms[((q * ms.len() as f64).ceil() as usize).clamp(1, ms.len()) - 1];
    Ok(Timing {
        median_ms: at(0.5),
        p90_ms: at(0.9),
        runs,
    })
}

fn count(config: &crate::nn::UnetConfig) -> Result<usize> {
    let inv = ParamInventory::default();
    ConditionalUnet1D::new(config, inv.builder())?;
    Ok(inv.count())
}

pub fn bench_preset(cfg: &PolicyConfig, runs: usize, bar: &ProgressBar) -> Result<PresetReport> {
    let dev = Device::Cpu;
    let (tcfg, scfg) = (cfg.teacher_unet(), cfg.student_unet());
    // Trainable variables for the training row; the sampler rows run the same weights frozen, as a loaded
    // checkpoint does (and so through the inference kernels).
    let teacher_vars = VarMap::new();
    let trainable_teacher = ConditionalUnet1D::new(
        &tcfg,
        SeededVarMap::builder(&teacher_vars, 1, DType::F32, &dev),
    )?;
    let teacher = ConditionalUnet1D::new(
        &tcfg,
        frozen_builder(frozen_tensors(&teacher_vars), DType::F32, &dev),
    )?;
    let student_vars = VarMap::new();
    ConditionalUnet1D::new(
        &scfg,
        SeededVarMap::builder(&student_vars, 2, DType::F32, &dev),
    )?;
    let student = ConditionalUnet1D::new(
        &scfg,
        frozen_builder(frozen_tensors(&student_vars), DType::F32, &dev),
    )?;
    let obs = rng::randn(&mut rng::seeded(3), (1, tcfg.obs_dim), &dev)?;
    let sample_cfg = SampleConfig {
        horizon: cfg.horizon,
        action_dim: cfg.action_dim,
        initial: Default::default(),
        chaining: Default::default(),
        heun_bins: None,
        ddim_steps: 15,
    };
    let edm = cfg.edm;
    let sched = DdpmSchedule::squaredcos_cap_v2(cfg.ddpm_train_steps);
    let mut r = rng::seeded(4);
    let mut samplers = Vec::new();
    let slow_runs = (runs / 4).max(3);
    let mut timed = |name: &str,
                     evals: usize,
                     n: usize,
                     f: &mut (dyn FnMut(&mut StdRng) -> candle_core::Result<()> + Send)|
     -> Result<()> {
        bar.set_message(format!("{} {name}", cfg.name));
        samplers.push((
            name.to_string(),
            evals,
            time_runs(n, bar, || Ok(f(&mut r)?))?,
        ));
        Ok(())
    };
    timed("cp1", 1, runs, &mut |r| {
        sample_consistency(&student, &edm, &obs, &sample_cfg, 1, None, r).map(drop)
    })?;
    timed("cp3", 3, runs, &mut |r| {
        sample_consistency(&student, &edm, &obs, &sample_cfg, 3, None, r).map(drop)
    })?;
    timed("ddim15", 15, runs, &mut |r| {
        sample_ddim(&teacher, &sched, &obs, &sample_cfg, r).map(drop)
    })?;
    timed("ddpm100", cfg.ddpm_train_steps, slow_runs, &mut |r| {
        sample_ddpm(&teacher, &sched, &obs, &sample_cfg, r).map(drop)
    })?;
    timed("heun", 2 * (edm.bins - 1), slow_runs, &mut |r| {
        sample_heun(&teacher, &edm, &obs, &sample_cfg, None, r).map(drop)
    })?;

    // Reduced precision: the same student's weights stored in bf16 and in f16, against f32 from the same
    // initial noise.
    let full = sample_consistency(
        &student,
        &edm,
        &obs,
        &sample_cfg,
        1,
        None,
        &mut rng::seeded(9),
    )?;
    let mut cp1_reduced = Vec::new();
    for dtype in [DType::BF16, DType::F16] {
        bar.set_message(format!("{} cp1 {dtype:?}", cfg.name));
        let low = ConditionalUnet1D::new(
            &scfg,
            frozen_builder(frozen_tensors(&student_vars), dtype, &dev),
        )?;
        let timing = time_runs(runs, bar, || {
            sample_consistency(&low, &edm, &obs, &sample_cfg, 1, None, &mut r)?;
            Ok(())
        })?;
        let half = sample_consistency(&low, &edm, &obs, &sample_cfg, 1, None, &mut rng::seeded(9))?;
        let change = (&full - half)?.abs()?.max_all()?.to_scalar::<f32>()?;
        cp1_reduced.push(ReducedPrecision {
            dtype: crate::device::dtype_name(dtype),
            timing,
            max_abs_change: change,
        });
    }

    // Teacher training throughput at batch 64.
    bar.set_message(format!("{} train", cfg.name));
    let batch = 64;
    let ocfg = OptimConfig::default();
    let mut opt = crate::optim::AdamW::new(&teacher_vars, ocfg)?;
    let x0 = rng::randn(&mut r, (batch, cfg.horizon, cfg.action_dim), &dev)?.clamp(-1f32, 1f32)?;
    let obs_b = rng::randn(&mut r, (batch, tcfg.obs_dim), &dev)?;
    let c = huber_c(cfg.horizon, cfg.action_dim);
    let train = time_runs(slow_runs, bar, || {
        let loss = teacher_loss(
            &trainable_teacher,
            &edm,
            &x0,
            &obs_b,
            cfg.distill.distance,
            c,
            cfg.prefix_rows,
            &mut r,
        )?;
        opt.set_learning_rate(ocfg.lr * crate::optim::lr_factor(1000, ocfg.warmup_steps, 10_000));
        opt.backward_step(&loss)?;
        Ok(())
    })?;
    // Encoder: one new frame per camera, centre crop, batch 1.
    bar.set_message(format!("{} encoder", cfg.name));
    let enc_vars = VarMap::new();
    let encoder =
        ObservationEncoder::new(cfg, SeededVarMap::builder(&enc_vars, 5, DType::F32, &dev))
            .and_then(|_| {
                ObservationEncoder::new(
                    cfg,
                    frozen_builder(frozen_tensors(&enc_vars), DType::F32, &dev),
                )
            })
            .ok();
    let size = cfg.observation.image_size;
    let frame = rng::randn(&mut r, (1, 3, size, size), &dev)?;
    let encoder_new_frame = match &encoder {
        Some(enc) => {
            let images = vec![frame.clone(); cfg.observation.cameras.len()];
            Some(time_runs(runs, bar, || {
                Ok(enc.encode_frame(&images).map(drop)?)
            })?)
        }
        None => {
            bar.inc(runs as u64);
            None
        }
    };
    bar.set_message(format!("{} end to end", cfg.name));
    let mut cp1_end_to_end = Vec::new();
    let mut cp1_end_to_end_allocations = Vec::new();
    for weights in WEIGHT_PRECISIONS {
        match &encoder {
            Some(_) => {
                let (timing, allocations) = end_to_end_cp1(
                    cfg,
                    &student_vars,
                    &enc_vars,
                    &frame,
                    &sample_cfg,
                    weights,
                    runs,
                    bar,
                )?;
                let name = crate::device::dtype_name(weights);
                cp1_end_to_end.push((name.clone(), timing));
                cp1_end_to_end_allocations.push((name, allocations));
            }
            None => bar.inc(runs as u64),
        }
    }
    bar.set_message(format!("{} train, encoder", cfg.name));
    let full_train = match &encoder {
        Some(_) => Some(full_teacher_step(cfg, slow_runs, bar)?),
        None => {
            bar.inc(slow_runs as u64);
            None
        }
    };
    Ok(PresetReport {
        full_train_steps_per_s: full_train.map(|t| 1e3 / t.median_ms),
        encoder_new_frame,
        cp1_end_to_end,
        cp1_end_to_end_allocations,
        preset: cfg.name.clone(),
        teacher_params: count(&tcfg)?,
        student_params: count(&scfg)?,
        samplers,
        cp1_reduced,
        teacher_train_steps_per_s: 1e3 / train.median_ms,
        train_batch: batch,
    })
}

/// The precisions the end-to-end row stores the weights in.
const WEIGHT_PRECISIONS: [DType; 3] = [DType::F32, DType::BF16, DType::F16];

/// `policy serve`'s work per chunk with the student's and the encoder's weights: a new frame of every camera
/// (and the state) pushed, the older frame kept from the last push, CP-1, unnormalised. Its time, and the
/// allocations of one more chunk after the timed ones.
#[allow(clippy::too_many_arguments)]
fn end_to_end_cp1(
    cfg: &PolicyConfig,
    student_vars: &VarMap,
    encoder_vars: &VarMap,
    frame: &Tensor,
    sample_cfg: &SampleConfig,
    weights: DType,
    runs: usize,
    bar: &ProgressBar,
) -> Result<(Timing, Option<crate::memory::Allocations>)> {
    let ckpt = student_checkpoint(cfg, student_vars, encoder_vars)?;
    let state_dim = cfg.observation.state_dim;
    let mut policy = Policy::from_checkpoint(&ckpt, weights, &Device::Cpu)?;
    let images = vec![frame.clone(); cfg.observation.cameras.len()];
    let state = vec![0.0; state_dim];
    let mut rng = rng::seeded(6);
    let mut stamp = 0.0;
    policy.push_frame(stamp, &images, &state)?; // the older frame of the first window
    let mut chunk = || -> Result<()> {
        stamp += 0.1;
        policy.push_frame(stamp, &images, &state)?;
        policy.sample(SamplerKind::Cp1, sample_cfg, &mut rng)?;
        Ok(())
    };
    let timing = time_runs(runs, bar, &mut chunk)?;
    let (done, allocations) = crate::memory::allocations(&mut chunk);
    done?;
    Ok((timing, allocations))
}

/// A consistency student's checkpoint of the bench's seeded weights, with identity normalisers.
pub(crate) fn student_checkpoint(
    cfg: &PolicyConfig,
    student_vars: &VarMap,
    encoder_vars: &VarMap,
) -> Result<Checkpoint> {
    let meta = CheckpointMeta {
        format_version: FORMAT_VERSION,
        kind: NetworkKind::ConsistencyStudent,
        step: 0,
        seed: 0,
        config: cfg.clone(),
    };
    let normalizers = Normalizers {
        state: unit_normalizer("state", cfg.observation.state_dim)?,
        action: unit_normalizer("action", cfg.action_dim)?,
    };
    Ok(Checkpoint::from_varmap(meta, normalizers, student_vars).with_encoder(encoder_vars))
}

/// The identity on [-1, 1] for `d` dimensions named `<prefix>_<i>` (the bench's weights are random anyway).
fn unit_normalizer(prefix: &str, d: usize) -> Result<Normalizer> {
    let names: Vec<String> = (0..d).map(|i| format!("{prefix}_{i}")).collect();
    let names: Vec<&str> = names.iter().map(String::as_str).collect();
    Ok(Normalizer::fit(&names, &[vec![-1.0; d], vec![1.0; d]])?)
}

pub fn run(presets: &[String], runs: usize, json: bool) -> Result<()> {
    let configs: Vec<PolicyConfig> = presets
        .iter()
        .map(|p| PolicyConfig::preset(p))
        .collect::<Result<_, _>>()?;
    let per_preset = 5 * runs + 4 * (runs / 4).max(3) + (1 + WEIGHT_PRECISIONS.len()) * runs;
    let kernel_runs = 4 * 6 * runs;
    let bar = ProgressBar::new((per_preset * configs.len() + kernel_runs) as u64).with_style(
        ProgressStyle::with_template("{msg:>16} [{bar:30}] {pos}/{len}").expect("valid template"),
    );
    let reports: Vec<PresetReport> = configs
        .iter()
        .map(|c| bench_preset(c, runs, &bar))
        .collect::<Result<_>>()?;
    bar.set_message("kernels");
    let kernels = bench_kernels(runs, &bar)?;
    bar.finish_and_clear();
    let peak = peak_memory_mib();

    // The count the products split over (`workers::settle_thread_count`), not the machine's CPUs.
    let threads = candle_core::utils::get_num_threads();
    println!("Consistency Policy networks, batch 1, CPU ({threads} threads); sampler rows are UNet work with observation features given\n");
    println!("| preset | sampler | network evals | median ms | p90 ms |");
    println!("|---|---|---:|---:|---:|");
    for r in &reports {
        for (name, evals, t) in &r.samplers {
            println!(
                "| {} | {name} | {evals} | {:.2} | {:.2} |",
                r.preset, t.median_ms, t.p90_ms
            );
        }
        for low in &r.cp1_reduced {
            println!(
                "| {} | cp1 {} | 1 | {:.2} | {:.2} |",
                r.preset, low.dtype, low.timing.median_ms, low.timing.p90_ms
            );
        }
        match &r.encoder_new_frame {
            Some(t) => println!(
                "| {} | encoder: one new frame of each camera | - | {:.2} | {:.2} |",
                r.preset, t.median_ms, t.p90_ms
            ),
            None => println!("| {} | encoder | - | no cameras | |", r.preset),
        }
        for (weights, t) in &r.cp1_end_to_end {
            println!(
                "| {} | cp1 end to end: new frame encoded + CP-1, {weights} weights | 1 | {:.2} | {:.2} |",
                r.preset, t.median_ms, t.p90_ms
            );
        }
        for (weights, counted) in &r.cp1_end_to_end_allocations {
            if let Some(a) = counted {
                println!(
                    "| {} | cp1 end to end, {weights} weights: heap allocations per chunk once warm | {} ({:.1} MB) | | |",
                    r.preset,
                    a.count,
                    a.bytes as f64 / 1e6
                );
            }
        }
    }
    println!("\n| preset | teacher params | student params | DDIM-15 / CP-1 | CP-1 max change bf16 / f16 | teacher train steps/s (UNet only, batch 64) | teacher train steps/s (encoder included, batch {FULL_TRAIN_BATCH}) |");
    println!("|---|---:|---:|---:|---:|---:|---:|");
    for r in &reports {
        let ms = |n: &str| {
            r.samplers
                .iter()
                .find(|s| s.0 == n)
                .map(|s| s.2.median_ms)
                .unwrap_or(f64::NAN)
        };
        let changes: Vec<String> = r
            .cp1_reduced
            .iter()
            .map(|l| format!("{:.4}", l.max_abs_change))
            .collect();
        let full = r
            .full_train_steps_per_s
            .map_or("-".to_string(), |v| format!("{v:.2}"));
        println!(
            "| {} | {} | {} | {:.1}x | {} | {:.2} | {full} |",
            r.preset,
            r.teacher_params,
            r.student_params,
            ms("ddim15") / ms("cp1"),
            changes.join(" / "),
            r.teacher_train_steps_per_s
        );
    }
    println!(
        "\nWeight x columns products at batch 1 (why `nn::skinny` takes up to {} columns):\n",
        crate::nn::skinny::MAX_COLUMNS
    );
    println!("| weight | columns | gemm ms | skinny ms | skinny weight GB/s | skinny bf16 ms | skinny f16 ms |");
    println!("|---|---:|---:|---:|---:|---:|---:|");
    for k in &kernels {
        let half: Vec<String> = k
            .skinny_half
            .iter()
            .map(|(_, t)| format!("{:.3}", t.median_ms))
            .collect();
        println!(
            "| {} x {} | {} | {:.3} | {:.3} | {:.1} | {} |",
            k.rows,
            k.depth,
            k.columns,
            k.gemm.median_ms,
            k.skinny.median_ms,
            (k.rows * k.depth * 4) as f64 / k.skinny.median_ms / 1e6,
            half.join(" | ")
        );
    }
    if let Some(p) = peak {
        println!("\npeak memory: {p:.0} MiB");
    }
    if json {
        let keyed: serde_json::Map<String, serde_json::Value> = reports
            .iter()
            .map(|r| (r.preset.clone(), serde_json::json!(r)))
            .collect();
        println!(
            "{}",
            serde_json::json!({"bench": keyed, "kernels": kernels, "peak_memory_mib": peak, "threads": threads})
        );
    }
    Ok(())
}
