//! Rollouts in this process on simulated time: the simulator stepped by the policy's driver, no bus.

use std::cell::RefCell;

use anyhow::Result;
use dataset::RgbImage;
use executor::Counters;
use policy::checkpoint::Checkpoint;
use policy::planner::ChunkPlanner;
use replay::rrd::EpisodeRecorder;
use sim::episode::{run_episode, EpisodeOptions};

use super::args::EvalArgs;
use super::rollouts::{Measured, Rollouts};
use super::summary::{episode_path, EpisodeResult};
use crate::rollout::PolicyDriver;

/// The in-process rollouts of one evaluation, and what they measured so far.
pub struct InProcess {
    driver: PolicyDriver,
    latencies_ms: Vec<f64>,
    counters: Counters,
}

impl InProcess {
    pub fn new(
        args: &EvalArgs,
        ckpt: &Checkpoint,
        dtype: candle_core::DType,
        device: &candle_core::Device,
    ) -> Result<Self> {
        let mut planner = ChunkPlanner::new(
            ckpt,
            args.sampler,
            args.initial,
            args.scenes.seed,
            dtype,
            device,
        )?;
        if let Some(rows) = args.prefix_rows {
            planner.limit_prefix(rows);
        }
        Ok(Self {
            driver: PolicyDriver::new(planner, ckpt.meta.config.n_action_steps),
            latencies_ms: Vec::new(),
            counters: Counters::default(),
        })
    }
}

impl Rollouts for InProcess {
    fn episode(&mut self, args: &EvalArgs, seed: u64) -> Result<EpisodeResult> {
        let result = episode(args, seed, &mut self.driver, &mut self.latencies_ms)?;
        self.counters += self.driver.schedule().counters();
        Ok(result)
    }

    fn finish(&mut self) -> Measured {
        Measured {
            counters: self.counters,
            latencies_ms: std::mem::take(&mut self.latencies_ms),
            wall_clock: None,
        }
    }
}

fn rgb(image: &sim::render::Image) -> RgbImage {
    RgbImage {
        width: image.width,
        height: image.height,
        rgb: image.rgb.clone(),
    }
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
            let mut recorder = recorder.borrow_mut();
            let _ = recorder.step(
                record.step as i64,
                record.time_s,
                [&images[0], &images[1]],
                &record.state,
                &record.action.to_action(),
            );
            let _ = recorder.robot(record.step as i64, record.time_s, &record.robot.into());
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
