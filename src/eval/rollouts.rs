//! Where an evaluation's episodes run, behind one trait: in this process on simulated time
//! ([`super::in_process`]), on the distributed stack lock-stepped to the simulator ([`crate::distributed`]),
//! or on the wall clock ([`crate::realtime`]).

use anyhow::Result;
use executor::Counters;

use super::args::EvalArgs;
use super::summary::{EpisodeResult, WallClockTiming};

pub trait Rollouts {
    /// One episode on scene `seed`, recorded in `args.out`.
    fn episode(&mut self, args: &EvalArgs, seed: u64) -> Result<EpisodeResult>;
    /// What the whole run measured, once its episodes are done.
    fn finish(&mut self) -> Measured;
}

/// The executor's counters over the run, every chunk's inference latency (ms), and on the wall clock its
/// timing.
pub struct Measured {
    pub counters: Counters,
    pub latencies_ms: Vec<f64>,
    pub wall_clock: Option<WallClockTiming>,
}
