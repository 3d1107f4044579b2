//! Consistency Policy in candle (`docs/spec/policy.md`): the Diffusion Policy UNet, the EDM teacher and the
//! CTM-local consistency student, with DDPM/DDIM baselines.

pub mod base_frame;
pub mod bench;
pub mod checkpoint;
pub mod config;
pub mod ctm;
pub mod dataset;
pub mod denoiser;
pub mod device;
pub mod fit;
pub mod inference;
pub mod lead;
pub mod loss;
pub mod memory;
pub mod nn;
pub mod normalizer;
pub mod optim;
pub mod overrides;
pub mod planner;
pub mod prefix;
pub mod rng;
pub mod sample;
pub mod sampler;
pub mod schedule;
pub mod serve;
pub mod train;

#[cfg(test)]
mod testing;
pub mod warm_start;
pub mod workers;
