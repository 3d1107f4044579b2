//! Per-channel scale and shift of a (B, C, ...) tensor, with a gradient that costs one pass.
//!
//! A convolution's bias and GroupNorm's affine are broadcasts of a C-vector over batch and space. candle's
//! backward for a broadcast sums the gradient over the broadcast dimensions, and for dimensions that are not
//! the trailing ones its CPU sum computes every element's destination with two integer divisions per
//! dimension: on the `lite` image encoder's activations (64 images x 16 x 38 x 38 at batch 16) those sums
//! were a fifth of a training step. Here the forward is one pass and the backward one pass for the input's
//! gradient and one for both parameter gradients, over contiguous runs of one channel. Off the CPU or in
//! another dtype the same function runs as broadcast tensor ops.

use candle_core::{bail, CpuStorage, CustomOp2, CustomOp3, DType, Layout, Result, Shape, Tensor};

/// x * scale[c] + shift[c] for x (B, C, ...); scale and shift (C). Without `scale`, x + shift[c].
pub fn scale_shift(x: &Tensor, scale: Option<&Tensor>, shift: &Tensor) -> Result<Tensor> {
    if x.rank() < 2 {
        bail!(
            "scale_shift: input of shape {:?} has no channel axis",
            x.dims()
        );
    }
    let fast = x.device().is_cpu()
        && [Some(x), scale, Some(shift)]
            .into_iter()
            .flatten()
            .all(|t| t.dtype() == DType::F32);
    if !fast {
        let mut dims = vec![1; x.rank()];
        dims[1] = x.dim(1)?;
        let y = match scale {
            Some(s) => x.broadcast_mul(&s.reshape(dims.as_slice())?)?,
            None => x.clone(),
        };
        return y.broadcast_add(&shift.reshape(dims.as_slice())?);
    }
    let x = x.contiguous()?;
    match scale {
        Some(s) => x.apply_op3(&s.contiguous()?, &shift.contiguous()?, ScaleShift),
        None => x.apply_op2(&shift.contiguous()?, Shift),
    }
}

/// A contiguous (B, C, ...) tensor's data as runs of one channel, and the C-vectors that go with it.
struct ChannelView<'a> {
    data: &'a [f32],
    vectors: Vec<&'a [f32]>,
    /// The length of one channel's run: the product of the dimensions after C.
    per_channel: usize,
}

fn slices<'a>(
    x: (&'a CpuStorage, &Layout),
    vectors: &[(&'a CpuStorage, &Layout)],
    name: &str,
) -> Result<ChannelView<'a>> {
    let f32_slice = |(s, l): (&'a CpuStorage, &Layout)| super::cpu_f32::storage_slice(s, l, name);
    let data = f32_slice(x)?;
    let dims = x.1.dims();
    let (b, c) = (dims[0], dims[1]);
    let vectors = vectors
        .iter()
        .map(|&v| {
            if v.1.dims() != [c] {
                bail!("{name}: {:?} parameters for {c} channels", v.1.dims());
            }
            f32_slice(v)
        })
        .collect::<Result<Vec<_>>>()?;
    let per_channel = data.len().checked_div(b * c).unwrap_or(0);
    Ok(ChannelView {
        data,
        vectors,
        per_channel,
    })
}

/// y = x * scale[c] + shift[c], over channel runs of `per_channel` values.
fn affine(x: &[f32], scale: Option<&[f32]>, shift: &[f32], per_channel: usize) -> Vec<f32> {
    let mut y = vec![0f32; x.len()];
    let c = shift.len();
    for (i, (src, dst)) in x
        .chunks_exact(per_channel.max(1))
        .zip(y.chunks_exact_mut(per_channel.max(1)))
        .enumerate()
    {
        let (k, b) = (scale.map_or(1.0, |s| s[i % c]), shift[i % c]);
        dst.iter_mut().zip(src).for_each(|(d, s)| *d = s * k + b);
    }
    y
}

/// x + shift[c].
struct Shift;

impl CustomOp2 for Shift {
    fn name(&self) -> &'static str {
        "channel-shift"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let v = slices((s1, l1), &[(s2, l2)], self.name())?;
        let y = affine(v.data, None, v.vectors[0], v.per_channel);
        Ok((CpuStorage::F32(y), l1.shape().clone()))
    }

    fn bwd(
        &self,
        _x: &Tensor,
        _shift: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let grad = grad.contiguous()?;
        // Only the plain sums are needed; pairing the gradient with itself reads no second tensor.
        let sums = grad.apply_op2_no_bwd(&grad, &ChannelSums)?;
        Ok((Some(grad), Some(sums.get(1)?)))
    }
}

/// x * scale[c] + shift[c].
struct ScaleShift;

impl CustomOp3 for ScaleShift {
    fn name(&self) -> &'static str {
        "channel-scale-shift"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let v = slices((s1, l1), &[(s2, l2), (s3, l3)], self.name())?;
        let y = affine(v.data, Some(v.vectors[0]), v.vectors[1], v.per_channel);
        Ok((CpuStorage::F32(y), l1.shape().clone()))
    }

    fn bwd(
        &self,
        x: &Tensor,
        scale: &Tensor,
        _shift: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let grad = grad.contiguous()?;
        let zero = Tensor::zeros_like(scale)?;
        let d_x = grad.apply_op3_no_bwd(scale, &zero, &ScaleShift)?;
        let sums = grad.apply_op2_no_bwd(x, &ChannelSums)?;
        Ok((Some(d_x), Some(sums.get(0)?), Some(sums.get(1)?)))
    }
}

/// (2, C): the sum of grad * x and the sum of grad over batch and space, per channel.
struct ChannelSums;

impl CustomOp2 for ChannelSums {
    fn name(&self) -> &'static str {
        "channel-sums"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let grad_view = slices((s1, l1), &[], self.name())?;
        let (grad, per_channel) = (grad_view.data, grad_view.per_channel);
        let x = slices((s2, l2), &[], self.name())?.data;
        if x.len() != grad.len() {
            bail!(
                "channel-sums: {} gradients for {} inputs",
                grad.len(),
                x.len()
            );
        }
        let c = l1.dims()[1];
        // Accumulated in f64: a channel of the first image layer sums about 92,000 products at batch 16.
        let (mut weighted, mut plain) = (vec![0f64; c], vec![0f64; c]);
        for (i, (g, x)) in grad
            .chunks_exact(per_channel.max(1))
            .zip(x.chunks_exact(per_channel.max(1)))
            .enumerate()
        {
            let (mut gx, mut gs) = (0f32, 0f32);
            g.iter().zip(x).for_each(|(g, x)| {
                gx += g * x;
                gs += g;
            });
            weighted[i % c] += gx as f64;
            plain[i % c] += gs as f64;
        }
        let out = weighted.iter().chain(&plain).map(|&v| v as f32).collect();
        Ok((CpuStorage::F32(out), Shape::from((2, c))))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Var};

    use crate::testing::max_abs_diff;

    fn randn(shape: &[usize], seed: u64) -> Tensor {
        crate::rng::randn(&mut crate::rng::seeded(seed), shape, &Device::Cpu).unwrap()
    }

    /// The custom ops against the broadcast expression: values and every gradient, with and without a
    /// scale, on a shape whose space is not a multiple of anything in particular.
    #[test]
    fn value_and_gradients_match_the_broadcast_expression() {
        for with_scale in [true, false] {
            let x = Var::from_tensor(&randn(&[3, 4, 5, 7], 1)).unwrap();
            let scale = Var::from_tensor(&randn(&[4], 2)).unwrap();
            let shift = Var::from_tensor(&randn(&[4], 3)).unwrap();
            let weights = randn(&[3, 4, 5, 7], 4);
            let s = with_scale.then_some(scale.as_tensor());
            let ours = scale_shift(&x, s, &shift).unwrap();
            let mut y = x.as_tensor().clone();
            if with_scale {
                y = y
                    .broadcast_mul(&scale.reshape((1, 4, 1, 1)).unwrap())
                    .unwrap();
            }
            let reference = y
                .broadcast_add(&shift.reshape((1, 4, 1, 1)).unwrap())
                .unwrap();
            assert!(max_abs_diff(&ours, &reference) < 1e-6);
            let loss = |t: &Tensor| (t * &weights).unwrap().sum_all().unwrap();
            let (g_ours, g_ref) = (
                loss(&ours).backward().unwrap(),
                loss(&reference).backward().unwrap(),
            );
            let mut vars = vec![&x, &shift];
            if with_scale {
                vars.push(&scale);
            }
            for v in vars {
                let (a, b) = (g_ours.get(v).unwrap(), g_ref.get(v).unwrap());
                assert!(
                    max_abs_diff(a, b) < 1e-5,
                    "gradient of {:?}: {}",
                    v.dims(),
                    max_abs_diff(a, b)
                );
            }
        }
    }

    #[test]
    fn other_dtypes_take_the_broadcast_path_and_bad_shapes_are_errors() {
        let x = randn(&[2, 3, 4], 5).to_dtype(DType::F64).unwrap();
        let shift = randn(&[3], 6).to_dtype(DType::F64).unwrap();
        let y = scale_shift(&x, None, &shift).unwrap();
        assert_eq!(y.dtype(), DType::F64);
        let err = scale_shift(&randn(&[2, 3, 4], 7), None, &randn(&[5], 8)).unwrap_err();
        assert!(err.to_string().contains("for 3 channels"), "{err}");
        assert!(scale_shift(&randn(&[3], 9), None, &randn(&[3], 9)).is_err());
    }
}
