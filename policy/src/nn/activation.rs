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

    /// The same function on one value (the fused inference kernels). Mish with one exponential in place of
    /// three transcendental calls: with n = e^x (e^x + 2), tanh(ln(1 + e^x)) = n / (n + 2) exactly; past
    /// x = 20 the factor is 1 in f32 (and e^2x would overflow past 44).
    pub(crate) fn scalar(self, x: f32) -> f32 {
        match self {
            Activation::Identity => x,
            Activation::Relu => x.max(0.0),
            Activation::Mish => {
                if x > 20.0 {
                    return x;
                }
                let e = x.exp();
                let n = e * (e + 2.0);
                x * n / (n + 2.0)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_one_exponential_mish_is_the_definition() {
        for i in -4000..=4000 {
            let x = i as f32 * 0.025; // -100 ..= 100
            let reference = x as f64 * (x as f64).exp().ln_1p().tanh();
            let got = Activation::Mish.scalar(x) as f64;
            assert!(
                (got - reference).abs() <= 2e-7 * (1.0 + reference.abs()),
                "mish({x}) = {got}, not {reference}"
            );
        }
        assert_eq!(Activation::Mish.scalar(1e30), 1e30);
        assert_eq!(Activation::Mish.scalar(-1e30), 0.0);
    }
}
