//! Diffusion Policy's 1-D components: Conv1dBlock, down/upsampling, the sinusoidal step embedding and
//! the FiLM-conditioned residual block.

use candle_core::{DType, Result, Tensor, D};
use candle_nn::VarBuilder;

use super::activation::{mish, Activation};
use super::conv::{Conv1d, ConvTranspose1d};
use super::linear::Linear;
use super::norm::GroupNormAct;
use super::Mode;

/// Conv1d -> GroupNorm -> Mish. Names: `block.0` (conv), `block.1` (group norm).
pub struct Conv1dBlock {
    conv: Conv1d,
    norm: GroupNormAct,
}

impl Conv1dBlock {
    pub fn new(
        c_in: usize,
        c_out: usize,
        kernel: usize,
        n_groups: usize,
        vb: VarBuilder,
    ) -> Result<Self> {
        let conv = Conv1d::new(c_in, c_out, kernel, 1, kernel / 2, vb.pp("block.0"))?;
        let norm = GroupNormAct::new(n_groups, c_out, 1e-5, Activation::Mish, vb.pp("block.1"))?;
        Ok(Self { conv, norm })
    }

    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.norm.forward(&self.conv.forward(x)?)
    }
}

/// Conv1d(C, C, 3, stride 2, padding 1): T -> T / 2. Name: `conv`.
pub struct Downsample1d {
    conv: Conv1d,
}

impl Downsample1d {
    pub fn new(c: usize, vb: VarBuilder) -> Result<Self> {
        Ok(Self {
            conv: Conv1d::new(c, c, 3, 2, 1, vb.pp("conv"))?,
        })
    }

    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.conv.forward(x)
    }
}

/// ConvTranspose1d(C, C, 4, stride 2, padding 1): T -> 2T. Name: `conv`, PyTorch weight layout (C_in, C_out, 4).
pub struct Upsample1d {
    conv: ConvTranspose1d,
}

impl Upsample1d {
    pub fn new(c: usize, vb: VarBuilder) -> Result<Self> {
        Ok(Self {
            conv: ConvTranspose1d::new(c, c, 4, 2, 1, vb.pp("conv"))?,
        })
    }

    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.conv.forward(x)
    }
}

/// SinusoidalPosEmb(dim): [sin(x f_j), cos(x f_j)], f_j = exp(-j ln(10000) / (dim/2 - 1)), in f32.
pub fn sinusoidal_embedding(x: &Tensor, dim: usize) -> Result<Tensor> {
    let half = dim / 2;
    let scale = (10000f64).ln() / (half - 1) as f64;
    let freqs: Vec<f32> = (0..half)
        .map(|j| (-(j as f64) * scale).exp() as f32)
        .collect();
    let freqs = Tensor::from_vec(freqs, (1, half), x.device())?;
    let args = x
        .to_dtype(DType::F32)?
        .unsqueeze(1)?
        .broadcast_mul(&freqs)?;
    Tensor::cat(&[args.sin()?, args.cos()?], D::Minus1)?.to_dtype(x.dtype())
}

/// The diffusion step encoder: SinusoidalPosEmb(dsed) -> Linear(dsed, 4 dsed) -> Mish -> Linear(4 dsed, dsed).
/// Names `1` and `3` (PyTorch Sequential indices).
pub struct StepEncoder {
    dim: usize,
    l1: Linear,
    l2: Linear,
}

impl StepEncoder {
    pub fn new(dim: usize, vb: VarBuilder) -> Result<Self> {
        Ok(Self {
            dim,
            l1: Linear::new(dim, dim * 4, vb.pp("1"))?,
            l2: Linear::new(dim * 4, dim, vb.pp("3"))?,
        })
    }

    /// `steps`: (B,) timestep inputs (the integer DDPM step, or c_noise for EDM/CTM). The sinusoids are
    /// computed in f32 whatever the network's precision (c_noise reaches +-1000, where bf16 cannot even tell
    /// neighbouring integers apart), then given the activations' dtype (f64 in the gradient tests).
    pub fn forward(&self, steps: &Tensor) -> Result<Tensor> {
        let e = sinusoidal_embedding(&steps.to_dtype(DType::F32)?, self.dim)?
            .to_dtype(self.l1.activation_dtype())?;
        self.l2.forward(&mish(&self.l1.forward(&e)?)?)
    }
}

/// ConditionalResidualBlock1D with FiLM (scale and bias, no "+1") and the consistency policy's two dropout
/// sites (after the first conv block; on the output).
pub struct ResidualBlock {
    blocks: [Conv1dBlock; 2],
    cond_encoder: Linear,
    residual_conv: Option<Conv1d>,
    c_out: usize,
    dropout: f64,
}

impl ResidualBlock {
    pub fn new(
        c_in: usize,
        c_out: usize,
        cond_dim: usize,
        kernel: usize,
        n_groups: usize,
        dropout: f64,
        vb: VarBuilder,
    ) -> Result<Self> {
        let blocks = [
            Conv1dBlock::new(c_in, c_out, kernel, n_groups, vb.pp("blocks.0"))?,
            Conv1dBlock::new(c_out, c_out, kernel, n_groups, vb.pp("blocks.1"))?,
        ];
        let cond_encoder = Linear::new(cond_dim, 2 * c_out, vb.pp("cond_encoder.1"))?;
        let residual_conv = if c_in != c_out {
            Some(Conv1d::new(c_in, c_out, 1, 1, 0, vb.pp("residual_conv"))?)
        } else {
            None
        };
        Ok(Self {
            blocks,
            cond_encoder,
            residual_conv,
            c_out,
            dropout,
        })
    }

    /// x: (B, C_in, T); cond: (B, cond_dim).
    pub fn forward(&self, x: &Tensor, cond: &Tensor, mode: &mut Mode) -> Result<Tensor> {
        let h = mode.dropout(&self.blocks[0].forward(x)?, self.dropout)?;
        let film = self.cond_encoder.forward(&mish(cond)?)?; // (B, 2 C_out)
        let b = film.dim(0)?;
        let film = film.reshape((b, 2, self.c_out, 1))?;
        let scale = film.narrow(1, 0, 1)?.squeeze(1)?;
        let bias = film.narrow(1, 1, 1)?.squeeze(1)?;
        let h = h.broadcast_mul(&scale)?.broadcast_add(&bias)?;
        let h = self.blocks[1].forward(&h)?;
        let residual = match &self.residual_conv {
            Some(conv) => conv.forward(x)?,
            None => x.clone(),
        };
        mode.dropout(&(h + residual)?, self.dropout)
    }
}
