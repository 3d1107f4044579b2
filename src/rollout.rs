//! The policy driving the simulated robot in-process: each 10 Hz observation is encoded once, a chunk is
//! sampled whenever the executed part of the current one is used up, and the chunk executor's schedule
//! (`executor::ChunkSchedule`, the same code the robot runs) picks the action due at each step.
//!
//! Simulated time stands still while the network runs, so a rollout depends only on the seeds, never on how
//! loaded the machine is; the wall-clock latency of every chunk is measured and reported beside it.

use std::time::Instant;

use anyhow::{Context, Result};
use bus::time::Time;
use candle_core::{DType, Device};
use executor::ChunkSchedule;
use policy::checkpoint::Checkpoint;
use policy::inference::Policy;
use policy::sample::{image_input, sample_config};
use policy::sampler::{InitialNoise, SampleConfig, SamplerKind};
use rand::rngs::StdRng;
use sim::episode::Observation;
use sim::stack::TeleopCommand;

/// One chunk as the rollout produced it.
#[derive(Debug, Clone)]
pub struct PlannedChunk {
    pub step: usize,
    pub time_s: f64,
    pub actions: Vec<Vec<f32>>,
    pub latency_s: f64,
}

pub struct PolicyDriver {
    policy: Policy,
    sampler: SamplerKind,
    sample: SampleConfig,
    rng: StdRng,
    schedule: ChunkSchedule,
    n_obs_steps: usize,
    n_action_steps: usize,
    image_size: usize,
    model_id: String,
    device: Device,
    /// Chunks planned since the last `take_chunks`.
    planned: Vec<PlannedChunk>,
}

/// Control period of the policy (docs/spec/stack.md section 3).
pub use bus::layout::POLICY_DT;

impl PolicyDriver {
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
            rng: policy::rng::seeded(seed),
            schedule: ChunkSchedule::new(config.n_action_steps),
            n_obs_steps: config.n_obs_steps,
            n_action_steps: config.n_action_steps,
            image_size: config.observation.image_size,
            model_id: ckpt.model_id(),
            device: device.clone(),
            planned: Vec::new(),
        })
    }

    /// A fresh episode: no frames, no chunk, a new sampling seed.
    pub fn reset(&mut self, seed: u64) {
        self.policy.reset();
        self.schedule = ChunkSchedule::new(self.n_action_steps);
        self.rng = policy::rng::seeded(seed);
        self.planned.clear();
    }

    pub fn schedule(&self) -> &ChunkSchedule {
        &self.schedule
    }

    pub fn take_chunks(&mut self) -> Vec<PlannedChunk> {
        std::mem::take(&mut self.planned)
    }

    /// The command for this observation (None: nothing due, the previous command stays).
    pub fn act(&mut self, obs: &Observation) -> Result<Option<TeleopCommand>> {
        let images = obs
            .images
            .context("the policy needs camera images; the episode must render")?;
        let inputs = images
            .iter()
            .map(|i| image_input(&i.rgb, self.image_size, &self.device))
            .collect::<Result<Vec<_>>>()?;
        let state: Vec<f64> = obs.state.iter().map(|&v| v as f64).collect();
        self.policy.push_frame(obs.time_s, &inputs, &state)?;
        let now = Time::from_secs_f64(obs.time_s);
        if self.schedule.executed_rows_left() == 0 {
            let start = Instant::now();
            let chunk = self
                .policy
                .sample(self.sampler, &self.sample, &mut self.rng)?;
            let latency_s = start.elapsed().as_secs_f64();
            let message = chunk.message(self.n_obs_steps, POLICY_DT, latency_s, &self.model_id);
            self.schedule
                .accept(&message, now)
                .map_err(|r| anyhow::anyhow!("the executor refused our own chunk: {r}"))?;
            self.planned.push(PlannedChunk {
                step: obs.step,
                time_s: obs.time_s,
                actions: chunk.actions,
                latency_s,
            });
        }
        Ok(self
            .schedule
            .tick(now)
            .map(|due| TeleopCommand::from_action(&due.action)))
    }
}
