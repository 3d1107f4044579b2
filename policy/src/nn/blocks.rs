//! Diffusion Policy's 1-D components: Mish, Conv1dBlock, down/upsampling, the sinusoidal step embedding and
//! the FiLM-conditioned residual block.

use candle_core::{DType, Module, Result, Tensor, D};
use candle_nn::{Conv1d, Conv1dConfig, GroupNorm, Linear, VarBuilder};

use super::Mode;

/// Mish(x) = x tanh(softplus(x)) with a softplus that cannot overflow: relu(x) + ln(1 + e^-|x|).
/// (candle's `ops::mish` gives NaN gradients for x >= ~89.)
pub fn mish(x: &Tensor) -> Result<Tensor> {
    let softplus = (x.relu()? + (x.abs()?.neg()?.exp()? + 1.0)?.log()?)?;
    x * softplus.tanh()?
}

/// Conv1d -> GroupNorm -> Mish. Names: `block.0` (conv), `block.1` (group norm).
pub struct Conv1dBlock {
    conv: Conv1d,
    norm: GroupNorm,
}

impl Conv1dBlock {
    pub fn new(
        c_in: usize,
        c_out: usize,
        kernel: usize,
        n_groups: usize,
        vb: VarBuilder,
    ) -> Result<Self> {
        let cfg = Conv1dConfig {
            padding: kernel / 2,
            ..Default::default()
        };
        let conv = candle_nn::conv1d(c_in, c_out, kernel, cfg, vb.pp("block.0"))?;
        let norm = candle_nn::group_norm(n_groups, c_out, 1e-5, vb.pp("block.1"))?;
        Ok(Self { conv, norm })
    }

    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        mish(&self.norm.forward(&self.conv.forward(x)?)?)
    }
}

/// Conv1d(C, C, 3, stride 2, padding 1): T -> T / 2. Name: `conv`.
pub struct Downsample1d {
    conv: Conv1d,
}

impl Downsample1d {
    pub fn new(c: usize, vb: VarBuilder) -> Result<Self> {
        let cfg = Conv1dConfig {
            padding: 1,
            stride: 2,
            ..Default::default()
        };
        Ok(Self {
            conv: candle_nn::conv1d(c, c, 3, cfg, vb.pp("conv"))?,
        })
    }

    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.conv.forward(x)
    }
}

/// ConvTranspose1d(C, C, 4, stride 2, padding 1): T -> 2T. Name: `conv`, PyTorch weight layout (C_in, C_out, 4).
///
/// candle's conv_transpose1d has no backward, so this runs conv_transpose2d on (B, C, 1, T) without padding
/// and crops the padding by hand, which is the same operation with correct gradients.
pub struct Upsample1d {
    weight: Tensor,
    bias: Tensor,
}

impl Upsample1d {
    const KERNEL: usize = 4;
    const PADDING: usize = 1;

    pub fn new(c: usize, vb: VarBuilder) -> Result<Self> {
        let vb = vb.pp("conv");
        let bound = 1.0 / ((c * Self::KERNEL) as f64).sqrt();
        let init = candle_nn::Init::Uniform {
            lo: -bound,
            up: bound,
        };
        let weight = vb.get_with_hints((c, c, Self::KERNEL), "weight", init)?;
        let bias = vb.get_with_hints(c, "bias", init)?;
        Ok(Self { weight, bias })
    }

    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let (c_in, c_out, k) = self.weight.dims3()?;
        let t = x.dim(2)?;
        let kernel = self.weight.reshape((c_in, c_out, 1, k))?;
        let full = x.unsqueeze(2)?.conv_transpose2d(&kernel, 0, 0, 2, 1)?; // (B, C, 1, 2T + 2)
        let cropped = full.narrow(3, Self::PADDING, 2 * t)?.squeeze(2)?;
        cropped.broadcast_add(&self.bias.reshape((1, c_out, 1))?)
    }
}

/// SinusoidalPosEmb(dim): [sin(x f_j), cos(x f_j)], f_j = exp(-j ln(10000) / (dim/2 - 1)).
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
            l1: candle_nn::linear(dim, dim * 4, vb.pp("1"))?,
            l2: candle_nn::linear(dim * 4, dim, vb.pp("3"))?,
        })
    }

    /// `steps`: (B,) timestep inputs (the integer DDPM step, or c_noise for EDM/CTM).
    pub fn forward(&self, steps: &Tensor) -> Result<Tensor> {
        let e = sinusoidal_embedding(steps, self.dim)?;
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
        let cond_encoder = candle_nn::linear(cond_dim, 2 * c_out, vb.pp("cond_encoder.1"))?;
        let residual_conv = if c_in != c_out {
            Some(candle_nn::conv1d(
                c_in,
                c_out,
                1,
                Default::default(),
                vb.pp("residual_conv"),
            )?)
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
