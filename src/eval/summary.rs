//! What `stack eval` found: per episode, per run (with its table for people), and where recordings go.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use bus::percentiles::Percentiles;
use executor::Counters;
use policy::sampler::SamplerKind;
use serde::{Deserialize, Serialize};

use super::args::EvalClock;
use crate::split_hosts::LinkDelay;

#[derive(Debug, Clone, Serialize, Deserialize)]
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

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EvalSummary {
    pub ckpt: PathBuf,
    pub sampler: SamplerKind,
    pub task: String,
    pub episodes: usize,
    /// Rows of each chunk played before the next (the checkpoint's n_action_steps unless overridden).
    pub n_action_steps: usize,
    /// The clock the rollouts ran on (in-process rollouts run on simulated time).
    pub clock: EvalClock,
    /// On the wall clock: latency, lateness and jitter.
    pub wall_clock: Option<WallClockTiming>,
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

/// The wall-clock figures of a session, beside success.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct WallClockTiming {
    /// Camera stamp of a chunk's observation -> its first row played (ms).
    pub obs_to_action_ms: Option<Percentiles>,
    /// Play time of each row behind its due time (ms): the executor's control-period jitter.
    pub lateness_ms: Option<Percentiles>,
    /// Per control loop (`sim`, `base`, `arm`): |interval between two state reports - 10 ms| (ms).
    pub jitter_ms: BTreeMap<String, Percentiles>,
    /// The commanded tool path's |third difference| at chunk switches and within chunks (mm per row^3).
    pub tool_jerk_mm: Option<executor::timing::PathJerk>,
}

/// The recording of the episode on scene `seed` in `dir`.
pub fn episode_path(dir: &Path, seed: u64) -> PathBuf {
    replay::recorder::rrd_path(dir, seed)
}
