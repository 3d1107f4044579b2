//! ResNet-18 trunk with GroupNorm in place of BatchNorm (C/16 groups), as robomimic builds it for Diffusion
//! Policy's image encoder (`docs/spec/policy.md` 6.1): torchvision's module names under `nets.{0,1,4,5,6,7}` (conv1,
//! norm, layer1..layer4), fc and avgpool removed. 76x76 in -> 512 x 3 x 3 out.

use candle_core::{Result, Tensor};
use candle_nn::VarBuilder;

use super::activation::Activation;
use super::conv2d::Conv2d;
use super::norm::GroupNormAct;

fn conv(
    c_in: usize,
    c_out: usize,
    k: usize,
    stride: usize,
    padding: usize,
    vb: VarBuilder,
) -> Result<Conv2d> {
    Conv2d::no_bias(c_in, c_out, k, stride, padding, vb)
}

fn norm(c: usize, act: Activation, vb: VarBuilder) -> Result<GroupNormAct> {
    GroupNormAct::new(c / 16, c, 1e-5, act, vb)
}

struct BasicBlock {
    conv1: Conv2d,
    /// GroupNorm + ReLU.
    bn1: GroupNormAct,
    conv2: Conv2d,
    /// GroupNorm alone: the ReLU comes after the residual sum.
    bn2: GroupNormAct,
    downsample: Option<(Conv2d, GroupNormAct)>,
}

impl BasicBlock {
    fn new(c_in: usize, c_out: usize, stride: usize, vb: VarBuilder) -> Result<Self> {
        let downsample = if stride != 1 || c_in != c_out {
            Some((
                conv(c_in, c_out, 1, stride, 0, vb.pp("downsample.0"))?,
                norm(c_out, Activation::Identity, vb.pp("downsample.1"))?,
            ))
        } else {
            None
        };
        Ok(Self {
            conv1: conv(c_in, c_out, 3, stride, 1, vb.pp("conv1"))?,
            bn1: norm(c_out, Activation::Relu, vb.pp("bn1"))?,
            conv2: conv(c_out, c_out, 3, 1, 1, vb.pp("conv2"))?,
            bn2: norm(c_out, Activation::Identity, vb.pp("bn2"))?,
            downsample,
        })
    }

    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let h = self.bn1.forward(&self.conv1.forward(x)?)?;
        let h = self.bn2.forward(&self.conv2.forward(&h)?)?;
        let identity = match &self.downsample {
            Some((c, n)) => n.forward(&c.forward(x)?)?,
            None => x.clone(),
        };
        (h + identity)?.relu()
    }
}

pub struct ResNet18 {
    conv1: Conv2d,
    /// GroupNorm + ReLU.
    norm1: GroupNormAct,
    layers: Vec<BasicBlock>,
}

impl ResNet18 {
    pub const OUT_CHANNELS: usize = 512;

    pub fn new(vb: VarBuilder) -> Result<Self> {
        let vb = vb.pp("nets");
        let mut layers = Vec::with_capacity(8);
        let mut c_in = 64;
        for (i, &(c, stride)) in [(64, 1), (128, 2), (256, 2), (512, 2)].iter().enumerate() {
            let lvb = vb.pp(4 + i);
            layers.push(BasicBlock::new(c_in, c, stride, lvb.pp("0"))?);
            layers.push(BasicBlock::new(c, c, 1, lvb.pp("1"))?);
            c_in = c;
        }
        Ok(Self {
            conv1: conv(3, 64, 7, 2, 3, vb.pp("0"))?,
            norm1: norm(64, Activation::Relu, vb.pp("1"))?,
            layers,
        })
    }

    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let h = self.norm1.forward(&self.conv1.forward(x)?)?;
        let h = max_pool_3_stride_2(&h)?;
        self.layers.iter().try_fold(h, |h, block| block.forward(&h))
    }
}

/// torchvision's max pool (kernel 3, stride 2, padding 1) over (B, C, H, W) values that are all >= 0 (it
/// follows a ReLU), so zero padding is as good as -inf padding (candle's max_pool2d has none).
fn max_pool_3_stride_2(h: &Tensor) -> Result<Tensor> {
    let padded = h.pad_with_zeros(2, 1, 1)?.pad_with_zeros(3, 1, 1)?;
    if !padded.track_op() {
        return padded.max_pool2d_with_stride(3, 2);
    }
    // candle has no backward for a pool whose window is wider than its stride: in training, the maximum of
    // the nine window taps, each a strided view (`maximum` has a backward; where two taps tie, both get the
    // gradient, which after a ReLU happens at exact zeros, whose gradient the ReLU stops anyway).
    let (b, c, hp, wp) = padded.dims4()?;
    let (ho, wo) = ((hp - 3) / 2 + 1, (wp - 3) / 2 + 1);
    // One more zero row and column, so that every tap can take 2 x out values before keeping every other one;
    // the added ones are never kept.
    let padded = padded.pad_with_zeros(2, 0, 1)?.pad_with_zeros(3, 0, 1)?;
    let tap = |dy: usize, dx: usize| -> Result<Tensor> {
        padded
            .narrow(2, dy, 2 * ho)?
            .narrow(3, dx, 2 * wo)?
            .reshape((b, c, ho, 2, wo, 2))?
            .narrow(3, 0, 1)?
            .narrow(5, 0, 1)?
            .reshape((b, c, ho, wo))
    };
    let mut out = tap(0, 0)?;
    for (dy, dx) in (0..3).flat_map(|dy| (0..3).map(move |dx| (dy, dx))).skip(1) {
        out = out.maximum(&tap(dy, dx)?)?;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use candle_core::{Device, Var};

    use super::*;

    /// The training path of the pool equals candle's pool (the inference path) on odd and even sizes, and
    /// passes a gradient back to its input, which candle's own pool refuses to. Inputs are positive, as after
    /// the ReLU (strictly, to keep ties out of the gradient's sum).
    #[test]
    fn max_pool_trains_and_matches_candles() {
        for (h, w) in [(38, 38), (7, 10)] {
            let x = crate::rng::randn(
                &mut crate::rng::seeded(h as u64),
                (2, 3, h, w),
                &Device::Cpu,
            )
            .unwrap()
            .abs()
            .unwrap()
            .affine(1.0, 0.1)
            .unwrap();
            let want = max_pool_3_stride_2(&x).unwrap();
            let var = Var::from_tensor(&x).unwrap();
            let got = max_pool_3_stride_2(var.as_tensor()).unwrap();
            assert_eq!(got.dims(), want.dims());
            let diff = crate::testing::max_abs_diff(&got, &want);
            assert_eq!(diff, 0.0, "{h}x{w}");
            let grads = got.sum_all().unwrap().backward().unwrap();
            let g = grads.get(&var).expect("a gradient reaches the input");
            // Positive values never tie with the padding (and tie with each other with probability 0), so
            // each output's gradient goes whole to the one input it took its value from.
            let total: f32 = g.sum_all().unwrap().to_scalar().unwrap();
            assert_eq!(total, got.elem_count() as f32);
        }
    }
}
