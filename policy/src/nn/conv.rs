//! 1-D convolutions written as gathers and matrix products.
//!
//! candle 0.11.1's `conv1d` computes wrong results when its *kernel* is not contiguous, and its backward
//! pass feeds it a transposed gradient as the kernel, so the weight gradient of every conv1d is wrong for
//! batch > 1 (reproduced in `tests/gradients.rs`); its `conv_transpose1d` has no backward at all. These
//! versions use only slices, stacks, 2-D matmuls and reshapes, whose gradients are right, and keep PyTorch's weight
//! layouts and names (`weight`, `bias`). Without a gradient on the CPU in f32, Conv1d goes through `im2col.rs`.

use candle_core::{Result, Tensor};
use candle_nn::{Init, VarBuilder};

use super::im2col::{self, Geometry};
use super::{cpu_f32, skinny};

pub(super) fn uniform_bound(fan_in: usize) -> Init {
    let b = 1.0 / (fan_in as f64).sqrt();
    Init::Uniform { lo: -b, up: b }
}

/// What both convolutions hold: a weight, a bias per output channel, stride and padding.
struct ConvParams {
    weight: Tensor,
    bias: Tensor,
    padding: usize,
    stride: usize,
}

impl ConvParams {
    fn load(
        vb: &VarBuilder,
        weight_shape: (usize, usize, usize),
        weight_init: Init,
        c_out: usize,
        bias_init: Init,
        stride: usize,
        padding: usize,
    ) -> Result<Self> {
        Ok(Self {
            weight: vb.get_with_hints(weight_shape, "weight", weight_init)?,
            bias: vb.get_with_hints(c_out, "bias", bias_init)?,
            padding,
            stride,
        })
    }

    /// y (B, C_out, L) + bias per channel.
    fn add_bias(&self, y: &Tensor) -> Result<Tensor> {
        super::channel::scale_shift(y, None, &self.bias)
    }
}

/// Conv1d(C_in -> C_out, K, stride, padding) with bias; weight (C_out, C_in, K).
pub struct Conv1d(ConvParams);

impl Conv1d {
    pub fn new(
        c_in: usize,
        c_out: usize,
        kernel: usize,
        stride: usize,
        padding: usize,
        vb: VarBuilder,
    ) -> Result<Self> {
        Ok(Self(ConvParams::load(
            &vb,
            (c_out, c_in, kernel),
            candle_nn::init::DEFAULT_KAIMING_NORMAL,
            c_out,
            uniform_bound(c_in * kernel),
            stride,
            padding,
        )?))
    }

    /// x: (B, C_in, L) -> (B, C_out, L_out), L_out = (L + 2 padding - K) / stride + 1.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let (c_out, c_in, k) = self.0.weight.dims3()?;
        let (b, _, l) = x.dims3()?;
        let (p, s) = (self.0.padding, self.0.stride);
        if l + 2 * p < k {
            candle_core::bail!("conv1d: length {l} with padding {p} is shorter than kernel {k}");
        }
        if im2col::applies(x, &self.0.weight) {
            let g = Geometry::one_d(c_in, l, k, s, p);
            return im2col::conv_forward(&x.unsqueeze(2)?, &self.0.weight, Some(&self.0.bias), &g)?
                .squeeze(2);
        }
        let l_out = (l + 2 * p - k) / s + 1;
        // Tap kk needs x_padded[kk + s j] for j < l_out: a contiguous run of s * l_out elements from kk, of which
        // every s-th is used. Pad the end so every run fits.
        let extra = (k - 1 + s * l_out).saturating_sub(l + 2 * p);
        let padded = if p > 0 || extra > 0 {
            x.pad_with_zeros(2, p, p + extra)?
        } else {
            x.clone()
        };
        let taps = (0..k)
            .map(|kk| {
                let run = padded.narrow(2, kk, s * l_out)?;
                if s == 1 {
                    Ok(run)
                } else {
                    run.reshape((b, c_in, l_out, s))?
                        .narrow(3, 0, 1)?
                        .squeeze(3)
                }
            })
            .collect::<Result<Vec<_>>>()?;
        // (B, C_in, K, L_out) -> rows (B L_out) x (C_in K), one 2-D matmul against W^T.
        let cols = Tensor::stack(&taps, 2)?
            .permute((0, 3, 1, 2))?
            .contiguous()?
            .reshape((b * l_out, c_in * k))?;
        let w = cpu_f32::widened(&self.0.weight, x)?
            .reshape((c_out, c_in * k))?
            .t()?;
        let y = cols
            .matmul(&w)?
            .reshape((b, l_out, c_out))?
            .transpose(1, 2)?
            .contiguous()?;
        self.0.add_bias(&y)
    }
}

/// ConvTranspose1d(C_in -> C_out, K, stride, padding) with bias; weight (C_in, C_out, K), K a multiple of
/// the stride. A frozen one also keeps its weight transposed, (C_out K, C_in) row-major: the layout in which
/// `skinny` streams it against a few input positions.
pub struct ConvTranspose1d {
    params: ConvParams,
    weight_t: Option<Tensor>,
}

impl ConvTranspose1d {
    pub fn new(
        c_in: usize,
        c_out: usize,
        kernel: usize,
        stride: usize,
        padding: usize,
        vb: VarBuilder,
    ) -> Result<Self> {
        if kernel % stride != 0 {
            candle_core::bail!(
                "conv_transpose1d: kernel {kernel} must be a multiple of stride {stride}"
            );
        }
        let init = uniform_bound(c_out * kernel);
        let params = ConvParams::load(
            &vb,
            (c_in, c_out, kernel),
            init,
            c_out,
            init,
            stride,
            padding,
        )?;
        let weight_t = if params.weight.track_op() {
            None
        } else {
            Some(
                params
                    .weight
                    .reshape((c_in, c_out * kernel))?
                    .t()?
                    .contiguous()?,
            )
        };
        Ok(Self { params, weight_t })
    }

    /// x: (B, C_in, L) -> (B, C_out, (L - 1) stride - 2 padding + K).
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let (c_in, c_out, k) = self.params.weight.dims3()?;
        let (b, _, l) = x.dims3()?;
        let s = self.params.stride;
        let q_n = k / s;
        // z[b, l, o, kk] = sum_i x[b, i, l] w[i, o, kk], as one 2-D matmul.
        let rows = x.transpose(1, 2)?.contiguous()?.reshape((b * l, c_in))?;
        let z = match &self.weight_t {
            Some(wt)
                if cpu_f32::inference_with_weight(x, wt) && skinny::suits(wt.dtype(), b * l) =>
            {
                skinny::rows_times_transposed(&rows, wt)?
            }
            _ => {
                rows.matmul(&cpu_f32::widened(&self.params.weight, x)?.reshape((c_in, c_out * k))?)?
            }
        }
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
        let len = (l - 1) * s + k - 2 * self.params.padding;
        self.params
            .add_bias(&full.narrow(2, self.params.padding, len)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::init::SeededVarMap;
    use crate::nn::store::{frozen_builder, frozen_tensors};
    use candle_core::{DType, Device};
    use candle_nn::VarMap;

    fn largest_difference(a: &Tensor, b: &Tensor) -> f32 {
        (a - b)
            .unwrap()
            .abs()
            .unwrap()
            .max_all()
            .unwrap()
            .to_scalar()
            .unwrap()
    }

    #[test]
    fn a_frozen_transposed_convolution_streams_its_weight_and_agrees_with_the_trainable_one() {
        let dev = Device::Cpu;
        let vars = VarMap::new();
        let trainable = ConvTranspose1d::new(
            6,
            5,
            4,
            2,
            1,
            SeededVarMap::builder(&vars, 3, DType::F32, &dev),
        )
        .unwrap();
        assert!(trainable.weight_t.is_none());
        // 1 x 3 positions take the streaming kernel; 2 x 20 go through candle's product.
        for (b, l) in [(1, 3), (2, 20)] {
            let x = crate::rng::randn(&mut crate::rng::seeded(b as u64), (b, 6, l), &dev).unwrap();
            let want = trainable.forward(&x).unwrap();
            for (dtype, tol) in [(DType::F32, 1e-5), (DType::F16, 1e-2), (DType::BF16, 5e-2)] {
                let frozen = ConvTranspose1d::new(
                    6,
                    5,
                    4,
                    2,
                    1,
                    frozen_builder(frozen_tensors(&vars), dtype, &dev),
                )
                .unwrap();
                assert!(frozen.weight_t.is_some());
                let got = frozen.forward(&x).unwrap();
                assert_eq!(got.dims(), &[b, 5, 2 * l]);
                let worst = largest_difference(&got, &want);
                assert!(worst < tol, "b {b}, l {l}, {dtype:?}: {worst}");
            }
        }
    }

    #[test]
    fn a_convolution_with_narrow_weights_agrees_with_f32_on_every_path() {
        let dev = Device::Cpu;
        let vars = VarMap::new();
        let trainable = Conv1d::new(
            6,
            7,
            5,
            1,
            2,
            SeededVarMap::builder(&vars, 4, DType::F32, &dev),
        )
        .unwrap();
        for l in [4, 40] {
            let x = crate::rng::randn(&mut crate::rng::seeded(l as u64), (1, 6, l), &dev).unwrap();
            let want = trainable.forward(&x).unwrap();
            for (dtype, tol) in [(DType::F16, 1e-2), (DType::BF16, 5e-2)] {
                let frozen = Conv1d::new(
                    6,
                    7,
                    5,
                    1,
                    2,
                    frozen_builder(frozen_tensors(&vars), dtype, &dev),
                )
                .unwrap();
                let worst = largest_difference(&frozen.forward(&x).unwrap(), &want);
                assert!(worst < tol, "l {l}, {dtype:?}: {worst}");
            }
        }
    }
}
