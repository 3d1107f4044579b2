//! `policy bench-export`: one CP-1 step of a preset's networks (seeded random weights), written out for other
//! engines to run: the checkpoint, the step's inputs and our outputs, and our own times for it.
//! `scripts/bench_vs.py` runs the same step in PyTorch and ONNX Runtime on those weights and inputs, checks
//! that all three agree, and prints one table.
//!
//! The step is the network work of `policy serve` per chunk: one new frame of every camera encoded (centre
//! crop), the frame's features with the state (the older frame of the window taken as the same frame, as
//! after a reset), and one UNet call of the student at (sigma_max, sigma_min).

use std::collections::HashMap;
use std::path::Path;

use serde::Serialize;

use super::*;
use crate::nn::Mode;
use crate::schedule::karras::c_noise;

/// What the other engines need to build the same networks, and our times.
#[derive(Debug, Serialize)]
struct Exported<'a> {
    preset: &'a str,
    threads: usize,
    unet: crate::nn::UnetConfig,
    observation: &'a crate::config::ObservationConfig,
    n_obs_steps: usize,
    /// Per precision of our stored weights.
    ours: Vec<StepTimes>,
}

#[derive(Debug, Serialize)]
struct StepTimes {
    weights: String,
    encoder: Timing,
    unet: Timing,
    step: Timing,
}

/// Writes `out/ckpt` (the checkpoint), `out/io.safetensors` (inputs `input.*`, f32 outputs `output.*`) and
/// `out/ours.json`.
pub fn export(preset: &str, out: &Path, runs: usize) -> Result<()> {
    let cfg = PolicyConfig::preset(preset)?;
    if cfg.observation.cameras.is_empty() {
        anyhow::bail!("preset {preset} has no cameras: nothing for an encoder to compare");
    }
    let dev = Device::Cpu;
    let student_vars = VarMap::new();
    ConditionalUnet1D::new(
        &cfg.student_unet(),
        SeededVarMap::builder(&student_vars, 2, DType::F32, &dev),
    )?;
    let encoder_vars = VarMap::new();
    ObservationEncoder::new(
        &cfg,
        SeededVarMap::builder(&encoder_vars, 5, DType::F32, &dev),
    )?;
    let ckpt = student_checkpoint(&cfg, &student_vars, &encoder_vars)?;
    ckpt.save(&out.join("ckpt"))?;

    let mut r = rng::seeded(12);
    let size = cfg.observation.image_size;
    let images = (0..cfg.observation.cameras.len())
        .map(|_| rng::uniform(&mut r, -1.0, 1.0, (1, 3, size, size), &dev))
        .collect::<candle_core::Result<Vec<_>>>()?;
    let state = rng::uniform(&mut r, -1.0, 1.0, (1, cfg.observation.state_dim), &dev)?;
    let x = rng::randn(&mut r, (1, cfg.horizon, cfg.action_dim), &dev)?;
    let t = Tensor::new(&[c_noise(cfg.edm.sigma_max) as f32], &dev)?;
    let s = Tensor::new(&[c_noise(cfg.edm.sigma_min) as f32], &dev)?;

    let bar = ProgressBar::new((3 * 3 * runs) as u64).with_style(
        ProgressStyle::with_template("{msg:>12} [{bar:30}] {pos}/{len}").expect("valid template"),
    );
    let mut ours = Vec::new();
    let mut outputs = HashMap::new();
    for weights in WEIGHT_PRECISIONS {
        let name = crate::device::dtype_name(weights);
        bar.set_message(name.clone());
        let net = ckpt.frozen_unet(weights, &dev)?;
        let encoder =
            ObservationEncoder::new(&cfg, frozen_builder(ckpt.tensors.clone(), weights, &dev))?;
        let encode = || encoder.encode_frame(&images);
        let window = |features: &[Tensor]| -> candle_core::Result<Tensor> {
            let frame = encoder.frame(features, &state)?;
            Tensor::cat(&vec![&frame; cfg.n_obs_steps], 1)
        };
        let step = || -> candle_core::Result<(Vec<Tensor>, Tensor)> {
            let features = encode()?;
            let y = net.forward(&x, &t, Some(&s), &window(&features)?, &mut Mode::Eval)?;
            Ok((features, y))
        };
        let cond = window(&encode()?)?;
        ours.push(StepTimes {
            weights: name,
            encoder: time_runs(runs, &bar, || Ok(encode().map(drop)?))?,
            unet: time_runs(runs, &bar, || {
                Ok(net
                    .forward(&x, &t, Some(&s), &cond, &mut Mode::Eval)
                    .map(drop)?)
            })?,
            step: time_runs(runs, &bar, || Ok(step().map(drop)?))?,
        });
        if weights == DType::F32 {
            let (features, y) = step()?;
            for (c, f) in features.into_iter().enumerate() {
                outputs.insert(format!("output.features.{c}"), f);
            }
            outputs.insert("output.y".to_string(), y);
        }
    }
    bar.finish_and_clear();
    for (c, image) in images.into_iter().enumerate() {
        outputs.insert(format!("input.image.{c}"), image);
    }
    outputs.insert("input.state".into(), state);
    outputs.insert("input.x".into(), x);
    outputs.insert("input.t".into(), t);
    outputs.insert("input.s".into(), s);
    candle_core::safetensors::save(&outputs, out.join("io.safetensors"))?;
    let exported = Exported {
        preset,
        threads: rayon::current_num_threads(),
        unet: cfg.student_unet(),
        observation: &cfg.observation,
        n_obs_steps: cfg.n_obs_steps,
        ours,
    };
    std::fs::write(
        out.join("ours.json"),
        serde_json::to_string_pretty(&exported)?,
    )?;
    for t in &exported.ours {
        eprintln!(
            "ours, {} weights: encoder {:.2} ms, UNet {:.2} ms, step {:.2} ms (medians of {runs})",
            t.weights, t.encoder.median_ms, t.unet.median_ms, t.step.median_ms
        );
    }
    Ok(())
}
