//! Seeded randomness. candle's CPU RNG cannot be seeded, so every random tensor of training and sampling
//! (noise, dropout masks, crops, initial weights) is drawn here from `StdRng` and uploaded.

use candle_core::{Device, Result, Shape, Tensor};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;

pub fn seeded(seed: u64) -> StdRng {
    StdRng::seed_from_u64(seed)
}

/// Standard normal noise of `shape` (f32).
pub fn randn(rng: &mut StdRng, shape: impl Into<Shape>, device: &Device) -> Result<Tensor> {
    let shape = shape.into();
    let values: Vec<f32> = (0..shape.elem_count())
        .map(|_| rng.sample::<f32, _>(StandardNormal))
        .collect();
    Tensor::from_vec(values, shape, device)
}

/// Uniform [lo, hi) values of `shape` (f32).
pub fn uniform(
    rng: &mut StdRng,
    lo: f64,
    hi: f64,
    shape: impl Into<Shape>,
    device: &Device,
) -> Result<Tensor> {
    let shape = shape.into();
    let values: Vec<f32> = (0..shape.elem_count())
        .map(|_| rng.random_range(lo..hi) as f32)
        .collect();
    Tensor::from_vec(values, shape, device)
}
