//! The activations after a normalisation: ReLU, and Diffusion Policy's Mish.

use candle_core::{Result, Tensor};

/// Mish(x) = x tanh(softplus(x)) with a softplus that cannot overflow: relu(x) + ln(1 + e^-|x|).
/// (candle's `ops::mish` gives NaN gradients for x >= ~89.)
pub fn mish(x: &Tensor) -> Result<Tensor> {
    let softplus = (x.relu()? + (x.abs()?.neg()?.exp()? + 1.0)?.log()?)?;
    x * softplus.tanh()?
}

/// What follows the normalisation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Activation {
    Identity,
    Relu,
    Mish,
}

impl Activation {
    pub(crate) fn tensor(self, x: Tensor) -> Result<Tensor> {
        match self {
            Activation::Identity => Ok(x),
            Activation::Relu => x.relu(),
            Activation::Mish => mish(&x),
        }
    }

    /// The same function on one value; Mish with the softplus that cannot overflow, as [`mish`].
    pub(crate) fn scalar(self, x: f32) -> f32 {
        match self {
            Activation::Identity => x,
            Activation::Relu => x.max(0.0),
            Activation::Mish => x * (x.max(0.0) + (-x.abs()).exp().ln_1p()).tanh(),
        }
    }
}
