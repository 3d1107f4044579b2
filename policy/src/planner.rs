//! Frames in, a chunk out when due: the one path from camera images and the state to an `ActionChunk`,
//! shared by the policy server (`serve`) and the in-process rollout of `stack eval`. On simulated time both
//! plan by one rule, [`ChunkPlanner::due_every`]: on the first frame of an episode, then every
//! n_action_steps frames. Only the server on the wall clock departs from it, asking early by its measured
//! latency (`lead`), because there inference takes real time.

use std::time::{Duration, Instant};

use anyhow::{bail, Result};
use bus::msg::tidybot_msgs::ActionChunk;
use candle_core::{DType, Device, Tensor};
use rand::rngs::StdRng;

use crate::checkpoint::Checkpoint;
use crate::config::PolicyConfig;
use crate::inference::Policy;
use crate::nn::vision::images_to_input;
use crate::sampler::{InitialNoise, SampleConfig, SamplerKind};

/// The sampler settings a checkpoint's config implies.
pub fn sample_config(policy: &PolicyConfig, initial: InitialNoise) -> SampleConfig {
    SampleConfig {
        horizon: policy.horizon,
        action_dim: policy.action_dim,
        initial,
        chaining: Default::default(),
        heun_bins: None,
        ddim_steps: 15,
    }
}

/// A camera image (H, W, 3 bytes) as the (1, 3, H, W) network input.
pub fn image_input(rgb: &[u8], size: usize, device: &Device) -> Result<Tensor> {
    if rgb.len() != size * size * 3 {
        bail!("image has {} bytes, expected {size}x{size}x3", rgb.len());
    }
    Ok(images_to_input(&Tensor::from_vec(
        rgb.to_vec(),
        (1, size, size, 3),
        device,
    )?)?)
}

/// One chunk as planned: its wire form, its rows (unnormalised) and the inference time.
pub struct Planned {
    pub message: ActionChunk,
    pub actions: Vec<Vec<f32>>,
    pub latency_s: f64,
}

pub struct ChunkPlanner {
    policy: Policy,
    sampler: SamplerKind,
    sample: SampleConfig,
    rng: StdRng,
    image_size: usize,
    n_obs_steps: usize,
    model_id: String,
    device: Device,
    /// Frames pushed since the last chunk was planned; None before the episode's first chunk.
    frames_since_plan: Option<usize>,
    /// Stamp of the newest frame pushed.
    newest_stamp_s: f64,
    /// The episode's last chunk, whose rows a prefix-conditioned network continues; None before the
    /// first and for a network without a prefix.
    running: Option<crate::inference::Chunk>,
    /// The most leading rows the network is given (the checkpoint's `prefix_rows`; 0: none).
    prefix_rows: usize,
}

impl ChunkPlanner {
    /// The checkpoint's policy sampled with `sampler`, its noise seeded with `seed`.
    pub fn new(
        ckpt: &Checkpoint,
        sampler: SamplerKind,
        initial: InitialNoise,
        seed: u64,
        dtype: DType,
        device: &Device,
    ) -> Result<Self> {
        let config = &ckpt.meta.config;
        Ok(Self {
            policy: Policy::from_checkpoint(ckpt, dtype, device)?,
            sampler,
            sample: sample_config(config, initial),
            rng: crate::rng::seeded(seed),
            image_size: config.observation.image_size,
            n_obs_steps: config.n_obs_steps,
            model_id: ckpt.model_id(),
            device: device.clone(),
            frames_since_plan: None,
            newest_stamp_s: 0.0,
            running: None,
            prefix_rows: config.prefix_rows,
        })
    }

    /// A new episode: no frames, and the sampling noise from `seed`.
    pub fn reset(&mut self, seed: u64) {
        self.policy.reset();
        self.rng = crate::rng::seeded(seed);
        self.frames_since_plan = None;
        self.running = None;
    }

    /// Whether a chunk is due on simulated time, where inference takes none: on the episode's first frame,
    /// then once `n_action_steps` frames (the rows each chunk plays) have come since the last.
    pub fn due_every(&self, n_action_steps: usize) -> bool {
        self.frames_since_plan.is_none_or(|n| n >= n_action_steps)
    }

    /// One frame at `stamp_s`: each camera's image (H, W, 3 bytes, in the config's camera order) encoded
    /// once, and the raw state.
    pub fn push<'a>(
        &mut self,
        stamp_s: f64,
        images: impl IntoIterator<Item = &'a [u8]>,
        state: &[f64],
    ) -> Result<()> {
        let inputs = images
            .into_iter()
            .map(|rgb| image_input(rgb, self.image_size, &self.device))
            .collect::<Result<Vec<_>>>()?;
        self.policy.push_frame(stamp_s, &inputs, state)?;
        self.newest_stamp_s = stamp_s;
        if let Some(n) = &mut self.frames_since_plan {
            *n += 1;
        }
        Ok(())
    }

    /// A chunk from the frames so far, rows `dt` apart; `hold` is added to the measured latency's wait (a
    /// test's injected delay, slept inside the measurement). `played_meanwhile`: the rows from now on that
    /// the robot plays from the running chunk before this one arrives (the measured latency in periods; 0
    /// on simulated time); a prefix-conditioned network is given them, with the observed past before them.
    pub fn plan(&mut self, dt: f64, played_meanwhile: usize, hold: Duration) -> Result<Planned> {
        let start = Instant::now();
        let given = self.continued_rows(dt, self.n_obs_steps - 1 + played_meanwhile);
        let chunk =
            self.policy
                .sample_continuing(self.sampler, &self.sample, &given, &mut self.rng)?;
        std::thread::sleep(hold);
        let latency_s = start.elapsed().as_secs_f64();
        let message = chunk.message(self.n_obs_steps, dt, latency_s, &self.model_id);
        self.frames_since_plan = Some(0);
        let actions = chunk.actions.clone();
        if self.prefix_rows > 0 {
            self.running = Some(chunk);
        }
        Ok(Planned {
            message,
            actions,
            latency_s,
        })
    }

    /// The running chunk's rows due at the instants of the next chunk's first `rows` rows (a chunk's row i
    /// is due at its stamp + (i - (n_obs_steps - 1)) dt, so the next chunk's row i is the running one's row
    /// i + (stamp difference) / dt), at most the network's `prefix_rows` and as many as the running chunk
    /// has; none before an episode's first chunk.
    pub fn continued_rows(&self, dt: f64, rows: usize) -> Vec<Vec<f32>> {
        let Some(running) = &self.running else {
            return Vec::new();
        };
        let offset = ((self.newest_stamp_s - running.stamp_s) / dt).round();
        if !(offset.is_finite() && offset >= 0.0) {
            return Vec::new();
        }
        running
            .actions
            .iter()
            .skip(offset as usize)
            .take(rows.min(self.prefix_rows))
            .cloned()
            .collect()
    }

    /// Gives the network at most `rows` rows of the running chunk (0: none, plain switching).
    pub fn limit_prefix(&mut self, rows: usize) {
        self.prefix_rows = self.prefix_rows.min(rows);
    }

    /// The most rows of the running chunk the network is given.
    pub fn prefix_rows(&self) -> usize {
        self.prefix_rows
    }

    pub fn model_id(&self) -> &str {
        &self.model_id
    }

    pub fn n_obs_steps(&self) -> usize {
        self.n_obs_steps
    }

    pub fn image_size(&self) -> usize {
        self.image_size
    }

    pub fn frames_encoded(&self) -> u64 {
        self.policy.frames_encoded()
    }
}
