//! `policy sample`: one chunk from a checkpoint, for an observation out of a dataset or a neutral one.

use std::path::Path;

use anyhow::{bail, Result};
use candle_core::{DType, Device};
use serde::Serialize;

use crate::checkpoint::Checkpoint;
use crate::inference::Policy;
use crate::planner::{image_input, sample_config};
use crate::sampler::{InitialNoise, SamplerKind};

#[derive(Debug, Clone, Serialize)]
pub struct SampledChunk {
    pub sampler: SamplerKind,
    pub seed: u64,
    pub kind: crate::checkpoint::NetworkKind,
    pub horizon: usize,
    pub action_dim: usize,
    pub names: Vec<String>,
    /// horizon x action_dim, unnormalised.
    pub actions: Vec<Vec<f32>>,
    pub latency_ms: f64,
}

pub fn sample_once(
    ckpt_dir: &Path,
    sampler: SamplerKind,
    seed: u64,
    observation: Option<(&Path, usize, usize)>,
    initial: InitialNoise,
    dtype: DType,
    device: &Device,
) -> Result<SampledChunk> {
    let ckpt = Checkpoint::load(ckpt_dir, device)?;
    let config = ckpt.meta.config.clone();
    let mut policy = Policy::from_checkpoint(&ckpt, dtype, device)?;
    let size = config.observation.image_size;
    match observation {
        Some((root, episode, frame)) => {
            let dataset = dataset::Dataset::open(root)?;
            let frames = dataset.load_episode(episode)?;
            if frame >= frames.len() {
                bail!(
                    "episode {episode} has {} frames, no frame {frame}",
                    frames.len()
                );
            }
            let first = (frame + 1).saturating_sub(config.n_obs_steps);
            for (k, f) in frames.iter().enumerate().take(frame + 1).skip(first) {
                let images = config
                    .observation
                    .cameras
                    .iter()
                    .map(|c| {
                        let slot = dataset::layout::camera_slot(c)?;
                        let img = f.images[slot].decode()?;
                        image_input(&img.rgb, size, device)
                    })
                    .collect::<Result<Vec<_>>>()?;
                let state: Vec<f64> = f.state.iter().map(|&v| v as f64).collect();
                policy.push_frame(k as f64 * bus::layout::POLICY_DT, &images, &state)?;
            }
        }
        None => {
            let grey = vec![128u8; size * size * 3];
            let images = (0..config.observation.cameras.len())
                .map(|_| image_input(&grey, size, device))
                .collect::<Result<Vec<_>>>()?;
            let n = &ckpt.normalizers.state;
            let centre: Vec<f64> = n
                .min
                .iter()
                .zip(&n.max)
                .map(|(a, b)| 0.5 * (a + b))
                .collect();
            policy.push_frame(0.0, &images, &centre)?;
        }
    }
    let cfg = sample_config(&config, initial);
    let start = std::time::Instant::now();
    let chunk = policy.sample(sampler, &cfg, &mut crate::rng::seeded(seed))?;
    Ok(SampledChunk {
        sampler,
        seed,
        kind: ckpt.meta.kind,
        horizon: config.horizon,
        action_dim: config.action_dim,
        names: ckpt.normalizers.action.names.clone(),
        actions: chunk.actions,
        latency_ms: start.elapsed().as_secs_f64() * 1e3,
    })
}
