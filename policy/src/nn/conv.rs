//! 1-D convolutions written as gathers and matrix products.
//!
//! candle 0.11.1's `conv1d` computes wrong results when its *kernel* is not contiguous, and its backward
//! pass feeds it a transposed gradient as the kernel, so the weight gradient of every conv1d is wrong for
//! batch > 1 (reproduced in `tests/gradients.rs`); its `conv_transpose1d` has no backward at all. These
//! versions use only index_select, matmul and reshapes, whose gradients are right, and keep PyTorch's weight
//! layouts and names (`weight`, `bias`).

use candle_core::{Result, Tensor};
use candle_nn::{Init, VarBuilder};

fn uniform_bound(fan_in: usize) -> Init {
    let b = 1.0 / (fan_in as f64).sqrt();
    Init::Uniform { lo: -b, up: b }
}

/// Conv1d(C_in -> C_out, K, stride, padding) with bias; weight (C_out, C_in, K).
pub struct Conv1d {
    weight: Tensor,
    bias: Tensor,
    padding: usize,
    stride: usize,
}

impl Conv1d {
    pub fn new(c_in: usize, c_out: usize, kernel: usize, stride: usize, padding: usize, vb: VarBuilder) -> Result<Self> {
        let weight = vb.get_with_hints((c_out, c_in, kernel), "weight", candle_nn::init::DEFAULT_KAIMING_NORMAL)?;
        let bias = vb.get_with_hints(c_out, "bias", uniform_bound(c_in * kernel))?;
        Ok(Self {
            weight,
            bias,
            padding,
            stride,
        })
    }

    /// x: (B, C_in, L) -> (B, C_out, L_out), L_out = (L + 2 padding - K) / stride + 1.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let (c_out, c_in, k) = self.weight.dims3()?;
        let (b, _, l) = x.dims3()?;
        let padded = if self.padding > 0 {
            x.pad_with_zeros(2, self.padding, self.padding)?
        } else {
            x.clone()
        };
        let l_padded = l + 2 * self.padding;
        if l_padded < k {
            candle_core::bail!("conv1d: length {l} with padding {} is shorter than kernel {k}", self.padding);
        }
        let l_out = (l_padded - k) / self.stride + 1;
        let cols = if k == 1 && self.stride == 1 {
            padded
        } else {
            // column (c, k, j) holds x[c, k + stride j]
            let idx: Vec<u32> = (0..k)
                .flat_map(|kk| (0..l_out).map(move |j| (kk + self.stride * j) as u32))
                .collect();
            let idx = Tensor::from_vec(idx, k * l_out, x.device())?;
            padded.index_select(&idx, 2)?.reshape((b, c_in * k, l_out))?
        };
        let w = self.weight.reshape((c_out, c_in * k))?;
        w.broadcast_matmul(&cols)?
            .broadcast_add(&self.bias.reshape((1, c_out, 1))?)
    }
}

/// ConvTranspose1d(C_in -> C_out, K, stride, padding) with bias; weight (C_in, C_out, K), K a multiple of
/// the stride.
pub struct ConvTranspose1d {
    weight: Tensor,
    bias: Tensor,
    padding: usize,
    stride: usize,
}

impl ConvTranspose1d {
    pub fn new(c_in: usize, c_out: usize, kernel: usize, stride: usize, padding: usize, vb: VarBuilder) -> Result<Self> {
        if kernel % stride != 0 {
            candle_core::bail!("conv_transpose1d: kernel {kernel} must be a multiple of stride {stride}");
        }
        let init = uniform_bound(c_out * kernel);
        let weight = vb.get_with_hints((c_in, c_out, kernel), "weight", init)?;
        let bias = vb.get_with_hints(c_out, "bias", init)?;
        Ok(Self {
            weight,
            bias,
            padding,
            stride,
        })
    }

    /// x: (B, C_in, L) -> (B, C_out, (L - 1) stride - 2 padding + K).
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let (c_in, c_out, k) = self.weight.dims3()?;
        let (b, _, l) = x.dims3()?;
        let s = self.stride;
        let q_n = k / s;
        // z[b, l, o, kk] = sum_i x[b, i, l] w[i, o, kk]
        let z = x
            .transpose(1, 2)?
            .contiguous()?
            .broadcast_matmul(&self.weight.reshape((c_in, c_out * k))?)?
            .reshape((b, l, c_out, q_n, s))?;
        // Output position (l + q) s + r collects z[l, kk = q s + r]: shift each q by q rows and add.
        let rows = l + q_n - 1;
        let mut acc: Option<Tensor> = None;
        for q in 0..q_n {
            let part = z.narrow(3, q, 1)?.squeeze(3)?; // (B, L, C_out, s)
            let shifted = part.pad_with_zeros(1, q, q_n - 1 - q)?; // (B, rows, C_out, s)
            acc = Some(match acc {
                Some(a) => (a + shifted)?,
                None => shifted,
            });
        }
        let full = acc
            .expect("kernel >= stride")
            .permute((0, 2, 1, 3))? // (B, C_out, rows, s)
            .reshape((b, c_out, rows * s))?;
        let len = (l - 1) * s + k - 2 * self.padding;
        full.narrow(2, self.padding, len)?
            .broadcast_add(&self.bias.reshape((1, c_out, 1))?)
    }
}
