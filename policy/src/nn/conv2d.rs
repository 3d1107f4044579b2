//! 2-D convolution as one gather (im2col) and one matrix product.
//!
//! candle 0.11.1's CPU `conv2d` runs at ~24 GFLOP/s and its backward is slower still
//! (`docs/spec/dependencies.md`), which made the image encoder the cost of every training step. Here
//! the input goes channels-last, every output position's receptive field is gathered with one
//! `index_select` (whose backward is one `index_add`), and the gathered rows meet the weight in a single 2-D
//! matmul, which candle runs through `gemm` at matmul speed. The weight keeps PyTorch's layout
//! (C_out, C_in, K, K) and names (`weight`, `bias`), so checkpoints load unchanged. Where no gradient can flow
//! (inference, a frozen encoder) on the CPU in f32, `im2col.rs` runs instead; in other dtypes and on other
//! devices, candle's own forward.

use candle_core::{Result, Tensor};
use candle_nn::VarBuilder;

use super::conv::uniform_bound;
use super::im2col::{self, Geometry};

/// Conv2d(C_in -> C_out, K x K, stride, padding), with or without a bias.
pub struct Conv2d {
    weight: Tensor,
    bias: Option<Tensor>,
    stride: usize,
    padding: usize,
}

impl Conv2d {
    /// With a bias (PyTorch's default init: Kaiming-uniform-like weight, bias in +-1/sqrt(fan_in)).
    pub fn new(
        c_in: usize,
        c_out: usize,
        kernel: usize,
        stride: usize,
        padding: usize,
        vb: VarBuilder,
    ) -> Result<Self> {
        let mut conv = Self::no_bias(c_in, c_out, kernel, stride, padding, vb.clone())?;
        conv.bias =
            Some(vb.get_with_hints(c_out, "bias", uniform_bound(c_in * kernel * kernel))?);
        Ok(conv)
    }

    pub fn no_bias(
        c_in: usize,
        c_out: usize,
        kernel: usize,
        stride: usize,
        padding: usize,
        vb: VarBuilder,
    ) -> Result<Self> {
        if stride == 0 {
            candle_core::bail!("conv2d: stride must be at least 1");
        }
        let weight = vb.get_with_hints(
            (c_out, c_in, kernel, kernel),
            "weight",
            candle_nn::init::DEFAULT_KAIMING_NORMAL,
        )?;
        Ok(Self {
            weight,
            bias: None,
            stride,
            padding,
        })
    }

    pub fn weight(&self) -> &Tensor {
        &self.weight
    }

    /// x: (B, C_in, H, W) -> (B, C_out, H_out, W_out), H_out = (H + 2 padding - K) / stride + 1.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let (c_out, c_in, k, _) = self.weight.dims4()?;
        let (b, c, h, w) = x.dims4()?;
        if c != c_in {
            candle_core::bail!("conv2d: input has {c} channels, the weight expects {c_in}");
        }
        let (p, s) = (self.padding, self.stride);
        if h + 2 * p < k || w + 2 * p < k {
            candle_core::bail!("conv2d: {h}x{w} input with padding {p} is smaller than kernel {k}");
        }
        if im2col::applies(x, &self.weight) {
            let g = Geometry::square(c_in, h, w, k, s, p);
            return im2col::conv_forward(x, &self.weight, self.bias.as_ref(), &g);
        }
        if !(self.weight.track_op() || x.track_op()) {
            // No gradient will flow on another device: candle's own forward, the weight widened to the
            // activations' f32 where it is stored narrower.
            let y = x.conv2d(&super::cpu_f32::widened(&self.weight, x)?, p, s, 1, 1)?;
            return match &self.bias {
                Some(bias) => y.broadcast_add(&bias.reshape((1, c_out, 1, 1))?),
                None => Ok(y),
            };
        }
        let (h_out, w_out) = ((h + 2 * p - k) / s + 1, (w + 2 * p - k) / s + 1);
        // Channels-last, so each gathered position is a contiguous run of C_in values. Padding is not
        // materialised: taps that fall outside the image read one appended row of zeros.
        let nhwc = x.permute((0, 2, 3, 1))?.contiguous()?;
        let rows = if k == 1 && s == 1 && p == 0 {
            // A 1x1 convolution is the matmul alone.
            nhwc.reshape((b * h_out * w_out, c_in))?
        } else {
            let index = receptive_fields(h, w, k, s, p, h_out, w_out, x.device())?;
            let flat = nhwc.reshape((b, h * w, c_in))?;
            let zero = Tensor::zeros((b, 1, c_in), x.dtype(), x.device())?;
            Tensor::cat(&[&flat, &zero], 1)?
                .index_select(&index, 1)?
                .reshape((b * h_out * w_out, k * k * c_in))?
        };
        // Weight rows in the same (ky, kx, c) order as the gathered columns.
        let w2 = self
            .weight
            .permute((0, 2, 3, 1))?
            .reshape((c_out, k * k * c_in))?;
        let y = rows
            .matmul(&w2.t()?)?
            .reshape((b, h_out, w_out, c_out))?
            .permute((0, 3, 1, 2))?
            .contiguous()?;
        match &self.bias {
            // After the permute, where each channel is a contiguous run and the bias gradient is cheap.
            Some(bias) => super::channel::scale_shift(&y, None, bias),
            None => Ok(y),
        }
    }
}

/// Flat indices into an (h x w) image followed by one zero row (index h w): for each output (i, j), in
/// row-major order, the K x K taps (ky, kx) at (s i + ky - p, s j + kx - p), the zero row where that falls
/// in the padding.
#[allow(clippy::too_many_arguments)]
fn receptive_fields(
    h: usize,
    w: usize,
    k: usize,
    s: usize,
    p: usize,
    h_out: usize,
    w_out: usize,
    device: &candle_core::Device,
) -> Result<Tensor> {
    let zero_row = (h * w) as u32;
    let mut index = Vec::with_capacity(h_out * w_out * k * k);
    for i in 0..h_out {
        for j in 0..w_out {
            for ky in 0..k {
                let y = (s * i + ky).checked_sub(p).filter(|&y| y < h);
                for kx in 0..k {
                    let x = (s * j + kx).checked_sub(p).filter(|&x| x < w);
                    index.push(match (y, x) {
                        (Some(y), Some(x)) => (y * w + x) as u32,
                        _ => zero_row,
                    });
                }
            }
        }
    }
    Tensor::from_vec(index, h_out * w_out * k * k, device)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::init::SeededVarMap;
    use candle_core::{DType, Device};
    use candle_nn::VarMap;

    #[test]
    fn wrong_channel_count_is_an_error() {
        let vars = VarMap::new();
        let vb = SeededVarMap::builder(&vars, 7, DType::F32, &Device::Cpu);
        let conv = Conv2d::new(3, 4, 3, 2, 1, vb).unwrap();
        let x = Tensor::zeros((1, 2, 8, 8), DType::F32, &Device::Cpu).unwrap();
        let err = conv.forward(&x).unwrap_err().to_string();
        assert!(err.contains("2 channels"), "{err}");
    }
}
