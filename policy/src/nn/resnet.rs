//! ResNet-18 trunk with GroupNorm in place of BatchNorm (C/16 groups), as robomimic builds it for Diffusion
//! Policy's image encoder (`policy.md` 6.1): torchvision's module names under `nets.{0,1,4,5,6,7}` (conv1,
//! norm, layer1..layer4), fc and avgpool removed. 76x76 in -> 512 x 3 x 3 out.

use candle_core::{Result, Tensor};
use candle_nn::VarBuilder;

use super::conv2d::Conv2d;
use super::norm::{Activation, GroupNormAct};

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
        // max pool 3 / stride 2 / padding 1: after the ReLU every value is >= 0, so zero padding is as good
        // as -inf padding (candle's max_pool2d has no padding).
        let h = h
            .pad_with_zeros(2, 1, 1)?
            .pad_with_zeros(3, 1, 1)?
            .max_pool2d_with_stride(3, 2)?;
        self.layers.iter().try_fold(h, |h, block| block.forward(&h))
    }
}
