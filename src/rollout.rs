//! The policy driving the simulated robot in-process: each 10 Hz observation is encoded once, a chunk is
//! sampled by the planner's one rule (`ChunkPlanner::due_every`: every n_action_steps frames, as the
//! lock-stepped policy server does, when the executed part of the current one is used up), and the chunk
//! executor's schedule
//! (`executor::ChunkSchedule`, the same code the robot runs) picks the action due at each step.
//!
//! Simulated time stands still while the network runs, so a rollout depends only on the seeds, never on how
//! loaded the machine is; the wall-clock latency of every chunk is measured and reported beside it.

use std::time::Duration;

use anyhow::{Context, Result};
use bus::time::Time;
use executor::ChunkSchedule;
use policy::planner::ChunkPlanner;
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
    planner: ChunkPlanner,
    schedule: ChunkSchedule,
    n_action_steps: usize,
    /// Chunks planned since the last `take_chunks`.
    planned: Vec<PlannedChunk>,
}

/// Control period of the policy (docs/spec/stack.md section 3).
pub use bus::layout::POLICY_DT;

impl PolicyDriver {
    /// Plans with `planner`, playing `n_action_steps` rows of each chunk.
    pub fn new(planner: ChunkPlanner, n_action_steps: usize) -> Self {
        Self {
            planner,
            schedule: ChunkSchedule::new(n_action_steps),
            n_action_steps,
            planned: Vec::new(),
        }
    }

    /// A fresh episode: no frames, no chunk, a new sampling seed.
    pub fn reset(&mut self, seed: u64) {
        self.planner.reset(seed);
        self.schedule = ChunkSchedule::new(self.n_action_steps);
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
        let state: Vec<f64> = obs.state.iter().map(|&v| v as f64).collect();
        self.planner
            .push(obs.time_s, images.iter().map(|i| i.rgb.as_slice()), &state)?;
        let now = Time::from_secs_f64(obs.time_s);
        if self.planner.due_every(self.n_action_steps) {
            let planned = self.planner.plan(POLICY_DT, 0, Duration::ZERO)?;
            self.schedule
                .accept(&planned.message, now)
                .map_err(|r| anyhow::anyhow!("the executor refused our own chunk: {r}"))?;
            self.planned.push(PlannedChunk {
                step: obs.step,
                time_s: obs.time_s,
                actions: planned.actions,
                latency_s: planned.latency_s,
            });
        }
        Ok(self
            .schedule
            .tick(now)
            .map(|due| TeleopCommand::from_action(&due.action)))
    }
}
