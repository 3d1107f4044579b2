//! GroupNorm and the activation after it, as one module: every GroupNorm in Diffusion Policy's UNet is
//! followed by Mish, and in ResNet-18 and the `lite` CNN mostly by ReLU.
//!
//! Training goes through candle's GroupNorm arithmetic and the activation as tensor ops, which are
//! differentiable; the affine step is `channel::scale_shift`, whose gradient is cheap. At inference (the CPU
//! in f32, no gradient) the same arithmetic runs in two passes over the data: candle's version is about 17
//! tensor operations, each allocating and walking the whole tensor, and at batch 1 those operations cost
//! more than the UNet's arithmetic between its weight reads.

use candle_core::{Result, Tensor};
use candle_nn::{Init, VarBuilder};

use super::activation::Activation;
use super::{channel, cpu_f32};

/// GroupNorm(groups, channels) with affine weight and bias (names `weight`, `bias`), then `act`.
pub struct GroupNormAct {
    weight: Tensor,
    bias: Tensor,
    groups: usize,
    eps: f64,
    act: Activation,
}

impl GroupNormAct {
    pub fn new(
        groups: usize,
        channels: usize,
        eps: f64,
        act: Activation,
        vb: VarBuilder,
    ) -> Result<Self> {
        let weight = vb.get_with_hints(channels, "weight", Init::Const(1.))?;
        let bias = vb.get_with_hints(channels, "bias", Init::Const(0.))?;
        Ok(Self {
            weight,
            bias,
            groups,
            eps,
            act,
        })
    }

    /// x: (B, C, ...) -> the same shape.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let inference = cpu_f32::inference(&[x, &self.weight, &self.bias]);
        if inference && x.rank() >= 3 && x.dim(1)? == self.weight.dim(0)? {
            self.fused(x)
        } else {
            self.act.tensor(self.differentiable(x)?)
        }
    }

    /// candle's GroupNorm (`candle_nn::GroupNorm::forward`, in f32 for half types), its affine step
    /// replaced by `channel::scale_shift`.
    fn differentiable(&self, x: &Tensor) -> Result<Tensor> {
        let dims = x.dims();
        if dims.len() < 3 || dims[1] != self.weight.dim(0)? || dims[1] % self.groups != 0 {
            candle_core::bail!(
                "GroupNorm({} groups, {} channels): input of shape {dims:?}",
                self.groups,
                self.weight.dim(0)?
            );
        }
        let group_len = x.elem_count() / (dims[0] * self.groups);
        let dtype = x.dtype();
        let internal = match dtype {
            candle_core::DType::F16 | candle_core::DType::BF16 => candle_core::DType::F32,
            d => d,
        };
        let grouped = x
            .reshape((dims[0], self.groups, group_len))?
            .to_dtype(internal)?;
        let mean = (grouped.sum_keepdim(2)? / group_len as f64)?;
        let centred = grouped.broadcast_sub(&mean)?;
        let var = (centred.sqr()?.sum_keepdim(2)? / group_len as f64)?;
        let normed = centred.broadcast_div(&(var + self.eps)?.sqrt()?)?;
        let normed = normed.to_dtype(dtype)?.reshape(dims)?;
        channel::scale_shift(&normed, Some(&self.weight), &self.bias)
    }

    fn fused(&self, x: &Tensor) -> Result<Tensor> {
        let (b, c) = (x.dim(0)?, x.dim(1)?);
        let per_channel = x.elem_count() / (b * c);
        let per_group = c / self.groups;
        let gamma = self.weight.to_vec1::<f32>()?;
        let beta = self.bias.to_vec1::<f32>()?;
        let group_len = per_group * per_channel;
        let out = cpu_f32::with_slice(x, |data| {
            self.normalise(data, group_len, per_channel, &gamma, &beta)
        })?;
        Tensor::from_vec(out, x.shape(), x.device())
    }

    /// GroupNorm + activation over contiguous (B, C, ...) elements, one group of `group_len` at a time.
    fn normalise(
        &self,
        data: &[f32],
        group_len: usize,
        per_channel: usize,
        gamma: &[f32],
        beta: &[f32],
    ) -> Vec<f32> {
        let per_group = group_len / per_channel;
        let mut out = vec![0f32; data.len()];
        for (g, (src, dst)) in data
            .chunks_exact(group_len)
            .zip(out.chunks_exact_mut(group_len))
            .enumerate()
        {
            // Mean first, then the variance about it (as candle computes it), accumulated in f64.
            let n = group_len as f64;
            let mean = src.iter().map(|&v| v as f64).sum::<f64>() / n;
            let var = src.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / n;
            let inv_std = 1.0 / (var + self.eps).sqrt();
            let first_channel = (g % self.groups) * per_group;
            for (k, (s, d)) in src
                .chunks_exact(per_channel)
                .zip(dst.chunks_exact_mut(per_channel))
                .enumerate()
            {
                let ch = first_channel + k;
                let scale = (gamma[ch] as f64 * inv_std) as f32;
                let shift = (beta[ch] as f64 - mean * gamma[ch] as f64 * inv_std) as f32;
                for (s, d) in s.iter().zip(d.iter_mut()) {
                    *d = self.act.scalar(s * scale + shift);
                }
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::init::SeededVarMap;
    use crate::nn::store::{frozen_builder, frozen_tensors};
    use candle_core::{DType, Device};
    use candle_nn::VarMap;

    #[test]
    fn fused_and_tensor_paths_agree() {
        let dev = Device::Cpu;
        for act in [Activation::Identity, Activation::Relu, Activation::Mish] {
            for shape in [vec![2, 16, 5], vec![1, 32, 4, 3], vec![3, 8, 7, 7]] {
                let c = shape[1];
                let vars = VarMap::new();
                let vb = SeededVarMap::builder(&vars, 3, DType::F32, &dev);
                let trainable = GroupNormAct::new(c / 4, c, 1e-5, act, vb).unwrap();
                // Non-trivial affine parameters, so scale and shift per channel are both exercised.
                for (name, var) in vars.data().lock().unwrap().iter() {
                    let n = var.elem_count();
                    let v: Vec<f32> = (0..n).map(|i| 0.5 + (i % 5) as f32 * 0.3).collect();
                    let v = if name.ends_with("bias") {
                        v.iter().map(|x| x - 1.0).collect()
                    } else {
                        v
                    };
                    var.set(&Tensor::from_vec(v, n, &dev).unwrap()).unwrap();
                }
                let frozen = GroupNormAct::new(
                    c / 4,
                    c,
                    1e-5,
                    act,
                    frozen_builder(frozen_tensors(&vars), DType::F32, &dev),
                )
                .unwrap();
                let x = (crate::rng::randn(&mut crate::rng::seeded(1), shape.as_slice(), &dev)
                    .unwrap()
                    * 3.0)
                    .unwrap();
                let want = trainable.forward(&x).unwrap();
                let got = frozen.forward(&x).unwrap();
                assert_eq!(want.dims(), got.dims());
                let diff = crate::testing::max_abs_diff(&want, &got);
                assert!(diff < 1e-5, "{act:?} {shape:?}: {diff}");
            }
        }
    }
}
