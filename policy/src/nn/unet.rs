//! Diffusion Policy's ConditionalUnet1D (`docs/spec/policy.md` section 5), with the consistency student's extra
//! s-conditioning: the same step encoder embeds c_noise(t) and c_noise(s), and the global condition becomes
//! [E(t), E(s), obs].

use candle_core::{Result, Tensor};
use candle_nn::VarBuilder;
use serde::{Deserialize, Serialize};

use super::blocks::{Conv1dBlock, Downsample1d, ResidualBlock, StepEncoder, Upsample1d};
use super::conv::Conv1d;
use super::Mode;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UnetConfig {
    /// Action dimension D_a (input and output channels).
    pub input_dim: usize,
    /// Observation features per sample (n_obs_steps x per-frame features).
    pub obs_dim: usize,
    pub down_dims: Vec<usize>,
    pub kernel_size: usize,
    pub n_groups: usize,
    /// Diffusion step embedding size (128).
    pub step_embed_dim: usize,
    /// Condition on a second time s (the CTM student).
    pub s_conditioning: bool,
    /// One more input channel, the mask of the rows given as a prefix (`crate::prefix`).
    #[serde(default)]
    pub prefix_conditioning: bool,
    /// Dropout in the down and up residual blocks.
    pub dropout_down_up: f64,
    /// Dropout in the two mid blocks.
    pub dropout_mid: f64,
}

impl UnetConfig {
    /// Channels of the network's input: the sample's, and the prefix mask where there is one.
    pub fn input_channels(&self) -> usize {
        self.input_dim + usize::from(self.prefix_conditioning)
    }

    /// Width of the global condition vector every FiLM layer sees.
    pub fn cond_dim(&self) -> usize {
        let times = if self.s_conditioning { 2 } else { 1 };
        times * self.step_embed_dim + self.obs_dim
    }
}

struct Level {
    res: [ResidualBlock; 2],
    down: Option<Downsample1d>,
    up: Option<Upsample1d>,
}

pub struct ConditionalUnet1D {
    config: UnetConfig,
    step_encoder: StepEncoder,
    down: Vec<Level>,
    mid: [ResidualBlock; 2],
    up: Vec<Level>,
    final_block: Conv1dBlock,
    final_conv: Conv1d,
}

impl ConditionalUnet1D {
    pub fn new(config: &UnetConfig, vb: VarBuilder) -> Result<Self> {
        let c = config;
        let cond = c.cond_dim();
        let (k, g) = (c.kernel_size, c.n_groups);
        let mut dims = vec![c.input_channels()];
        dims.extend(&c.down_dims);
        let in_out: Vec<(usize, usize)> = dims.windows(2).map(|w| (w[0], w[1])).collect();
        let n = in_out.len();

        let mut down = Vec::with_capacity(n);
        for (l, &(d_in, d_out)) in in_out.iter().enumerate() {
            let vb = vb.pp(format!("down_modules.{l}"));
            let p = c.dropout_down_up;
            down.push(Level {
                res: [
                    ResidualBlock::new(d_in, d_out, cond, k, g, p, vb.pp("0"))?,
                    ResidualBlock::new(d_out, d_out, cond, k, g, p, vb.pp("1"))?,
                ],
                down: if l + 1 < n {
                    Some(Downsample1d::new(d_out, vb.pp("2"))?)
                } else {
                    None
                },
                up: None,
            });
        }
        let mid_dim = *dims.last().expect("at least one level");
        let mid = [
            ResidualBlock::new(
                mid_dim,
                mid_dim,
                cond,
                k,
                g,
                c.dropout_mid,
                vb.pp("mid_modules.0"),
            )?,
            ResidualBlock::new(
                mid_dim,
                mid_dim,
                cond,
                k,
                g,
                c.dropout_mid,
                vb.pp("mid_modules.1"),
            )?,
        ];
        // Up path over reversed(in_out[1:]); every level upsamples (there are n - 1 of them).
        let mut up = Vec::with_capacity(n - 1);
        for (l, &(d_in, d_out)) in in_out[1..].iter().rev().enumerate() {
            let vb = vb.pp(format!("up_modules.{l}"));
            let p = c.dropout_down_up;
            up.push(Level {
                res: [
                    ResidualBlock::new(d_out * 2, d_in, cond, k, g, p, vb.pp("0"))?,
                    ResidualBlock::new(d_in, d_in, cond, k, g, p, vb.pp("1"))?,
                ],
                down: None,
                up: Some(Upsample1d::new(d_in, vb.pp("2"))?),
            });
        }
        let start = c.down_dims[0];
        Ok(Self {
            config: config.clone(),
            step_encoder: StepEncoder::new(c.step_embed_dim, vb.pp("diffusion_step_encoder"))?,
            down,
            mid,
            up,
            final_block: Conv1dBlock::new(start, start, k, g, vb.pp("final_conv.0"))?,
            final_conv: Conv1d::new(start, c.input_dim, 1, 1, 0, vb.pp("final_conv.1"))?,
        })
    }

    pub fn config(&self) -> &UnetConfig {
        &self.config
    }

    /// The global condition [E(t), (E(s)), obs] for this batch.
    pub fn condition(&self, t_in: &Tensor, s_in: Option<&Tensor>, obs: &Tensor) -> Result<Tensor> {
        let mut parts = vec![self.step_encoder.forward(t_in)?];
        match (self.config.s_conditioning, s_in) {
            (true, Some(s)) => parts.push(self.step_encoder.forward(s)?),
            (false, None) => {}
            (true, None) => candle_core::bail!("this UNet is conditioned on s; pass s"),
            (false, Some(_)) => candle_core::bail!("this UNet has no s-conditioning"),
        }
        parts.push(obs.clone());
        Tensor::cat(&parts, 1)
    }

    /// x: (B, T, D_a) sample; t_in, s_in: (B,) step inputs; obs: (B, obs_dim). Returns (B, T, D_a).
    pub fn forward(
        &self,
        x: &Tensor,
        t_in: &Tensor,
        s_in: Option<&Tensor>,
        obs: &Tensor,
        mode: &mut Mode,
    ) -> Result<Tensor> {
        let cond = self.condition(t_in, s_in, obs)?;
        self.forward_with_condition(x, &cond, mode)
    }

    /// As [`Self::forward`] with the condition vector already built (lets a sampler reuse it).
    pub fn forward_with_condition(
        &self,
        x: &Tensor,
        cond: &Tensor,
        mode: &mut Mode,
    ) -> Result<Tensor> {
        let mut h = x.transpose(1, 2)?.contiguous()?;
        let mut skips = Vec::with_capacity(self.down.len());
        for level in &self.down {
            h = level.res[0].forward(&h, cond, mode)?;
            h = level.res[1].forward(&h, cond, mode)?;
            skips.push(h.clone());
            if let Some(d) = &level.down {
                h = d.forward(&h)?;
            }
        }
        for block in &self.mid {
            h = block.forward(&h, cond, mode)?;
        }
        for level in &self.up {
            let skip = skips.pop().expect("one skip per down level");
            h = Tensor::cat(&[&h, &skip], 1)?;
            h = level.res[0].forward(&h, cond, mode)?;
            h = level.res[1].forward(&h, cond, mode)?;
            if let Some(u) = &level.up {
                h = u.forward(&h)?;
            }
        }
        let h = self.final_conv.forward(&self.final_block.forward(&h)?)?;
        h.transpose(1, 2)?.contiguous()
    }
}
