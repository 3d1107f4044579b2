//! Train or eval, and where dropout masks come from.

use candle_core::{Result, Tensor};
use rand::rngs::StdRng;
use rand::Rng;

/// Evaluation (dropout off) or training with a seeded mask generator.
pub enum Mode<'a> {
    Eval,
    Train(&'a mut StdRng),
}

impl Mode<'_> {
    pub fn is_train(&self) -> bool {
        matches!(self, Mode::Train(_))
    }

    /// Inverted dropout with probability `p`: in training, zero each element with probability p and scale the
    /// rest by 1 / (1 - p); the identity in eval mode or when p = 0.
    pub fn dropout(&mut self, x: &Tensor, p: f64) -> Result<Tensor> {
        match self {
            Mode::Train(rng) if p > 0.0 => {
                let keep = 1.0 / (1.0 - p);
                let mask: Vec<f32> = (0..x.elem_count())
                    .map(|_| {
                        if rng.random::<f64>() < p {
                            0.0
                        } else {
                            keep as f32
                        }
                    })
                    .collect();
                let mask = Tensor::from_vec(mask, x.shape(), x.device())?.to_dtype(x.dtype())?;
                x * mask
            }
            _ => Ok(x.clone()),
        }
    }
}
