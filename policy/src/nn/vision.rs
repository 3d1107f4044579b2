//! Per-camera image encoders: crop, convolutional trunk, SpatialSoftmax keypoints, Linear, ReLU
//! (`docs/spec/policy.md` 6.1). The `lite` trunk is a small stride-2 CNN that trains on two CPU cores.

use candle_core::{DType, Result, Tensor, D};
use candle_nn::VarBuilder;
use rand::rngs::StdRng;
use rand::Rng;

use super::activation::Activation;
use super::conv2d::Conv2d;
use super::linear::Linear;
use super::norm::GroupNormAct;

/// Where a crop is taken.
pub enum Crop<'a> {
    /// Training: a seeded random offset per sample, in 0..=(size - crop - 1) like DP's CropRandomizer
    /// (the last offset is never drawn).
    Random(&'a mut StdRng),
    /// Inference: the centre (offset round((size - crop) / 2)).
    Center,
}

/// Crops (B, C, H, W) images to (B, C, crop, crop).
pub fn crop(images: &Tensor, size: usize, how: Crop) -> Result<Tensor> {
    let (b, _, h, w) = images.dims4()?;
    if size > h || size > w {
        candle_core::bail!("crop {size} is larger than the {h}x{w} image");
    }
    match how {
        Crop::Center => {
            let (top, left) = (
                ((h - size) as f64 / 2.0).round() as usize,
                ((w - size) as f64 / 2.0).round() as usize,
            );
            images.narrow(2, top, size)?.narrow(3, left, size)
        }
        Crop::Random(rng) => {
            let parts = (0..b)
                .map(|i| {
                    let top = if h > size {
                        rng.random_range(0..h - size)
                    } else {
                        0
                    };
                    let left = if w > size {
                        rng.random_range(0..w - size)
                    } else {
                        0
                    };
                    images
                        .narrow(0, i, 1)?
                        .narrow(2, top, size)?
                        .narrow(3, left, size)
                })
                .collect::<Result<Vec<_>>>()?;
            Tensor::cat(&parts, 0)
        }
    }
}

/// uint8 RGB images (B, H, W, 3) to floats (B, 3, H, W) in [-1, 1] (the normaliser's scale 2, offset -1).
pub fn images_to_input(rgb: &Tensor) -> Result<Tensor> {
    rgb.to_dtype(DType::F32)?
        .permute((0, 3, 1, 2))?
        .affine(2.0 / 255.0, -1.0)
}

/// SpatialSoftmax: a 1x1 conv to K keypoint maps, a softmax over positions, and the expected (x, y) of each
/// with x = linspace(-1, 1, W) along the width and y = linspace(-1, 1, H); output (B, 2K) keypoint-major.
pub struct SpatialSoftmax {
    conv: Conv2d,
    keypoints: usize,
}

impl SpatialSoftmax {
    pub fn new(c_in: usize, keypoints: usize, vb: VarBuilder) -> Result<Self> {
        Ok(Self {
            conv: Conv2d::new(c_in, keypoints, 1, 1, 0, vb.pp("nets"))?,
            keypoints,
        })
    }

    pub fn forward(&self, features: &Tensor) -> Result<Tensor> {
        let (b, _, h, w) = features.dims4()?;
        let maps = self
            .conv
            .forward(features)?
            .reshape((b, self.keypoints, h * w))?;
        // candle's softmax_last_dim has no backward; ops::softmax does.
        let p = candle_nn::ops::softmax(&maps, D::Minus1)?;
        let lin = |n: usize| -> Vec<f32> {
            (0..n)
                .map(|i| {
                    if n == 1 {
                        0.0
                    } else {
                        -1.0 + 2.0 * i as f32 / (n - 1) as f32
                    }
                })
                .collect()
        };
        let (xs, ys) = (lin(w), lin(h));
        let mut grid = Vec::with_capacity(h * w * 2);
        for y in &ys {
            for x in &xs {
                grid.push(*x);
                grid.push(*y);
            }
        }
        let grid =
            Tensor::from_vec(grid, (h * w, 2), features.device())?.to_dtype(features.dtype())?;
        // (B, K, HW) x (HW, 2) -> (B, K, 2)
        p.broadcast_matmul(&grid)?.reshape((b, self.keypoints * 2))
    }
}

/// The `lite` trunk: 3x3 stride-2 convolutions, each followed by GroupNorm and ReLU.
pub struct SmallCnn {
    layers: Vec<(Conv2d, GroupNormAct)>,
}

impl SmallCnn {
    pub fn new(channels: &[usize], vb: VarBuilder) -> Result<Self> {
        let mut layers = Vec::with_capacity(channels.len());
        let mut c_in = 3;
        for (i, &c) in channels.iter().enumerate() {
            let conv = Conv2d::new(c_in, c, 3, 2, 1, vb.pp(format!("layers.{i}.conv")))?;
            // C/16 groups as robomimic's GroupNorm swap, at least one.
            let norm = GroupNormAct::new(
                (c / 16).max(1),
                c,
                1e-5,
                Activation::Relu,
                vb.pp(format!("layers.{i}.norm")),
            )?;
            layers.push((conv, norm));
            c_in = c;
        }
        Ok(Self { layers })
    }

    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let mut h = x.clone();
        for (conv, norm) in &self.layers {
            h = norm.forward(&conv.forward(&h)?)?;
        }
        Ok(h)
    }
}

/// A camera encoder's convolutional trunk.
enum Backbone {
    SmallCnn(SmallCnn),
    ResNet18(super::resnet::ResNet18),
}

impl Backbone {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        match self {
            Backbone::SmallCnn(b) => b.forward(x),
            Backbone::ResNet18(b) => b.forward(x),
        }
    }
}

/// One camera's encoder: trunk -> SpatialSoftmax -> Linear -> ReLU. Names: `backbone.*`, `pool.*`, `linear.*`.
pub struct CameraEncoder {
    backbone: Backbone,
    pool: SpatialSoftmax,
    linear: Linear,
}

impl CameraEncoder {
    /// The `paper` encoder: ResNet-18 (GroupNorm) -> SpatialSoftmax(keypoints) -> Linear -> ReLU.
    pub fn resnet18(keypoints: usize, feature_dim: usize, vb: VarBuilder) -> Result<Self> {
        Ok(Self {
            backbone: Backbone::ResNet18(super::resnet::ResNet18::new(vb.pp("backbone"))?),
            pool: SpatialSoftmax::new(
                super::resnet::ResNet18::OUT_CHANNELS,
                keypoints,
                vb.pp("pool"),
            )?,
            linear: Linear::new(2 * keypoints, feature_dim, vb.pp("linear"))?,
        })
    }

    pub fn small_cnn(
        channels: &[usize],
        keypoints: usize,
        feature_dim: usize,
        vb: VarBuilder,
    ) -> Result<Self> {
        let last = *channels
            .last()
            .ok_or_else(|| candle_core::Error::Msg("no CNN channels".into()))?;
        Ok(Self {
            backbone: Backbone::SmallCnn(SmallCnn::new(channels, vb.pp("backbone"))?),
            pool: SpatialSoftmax::new(last, keypoints, vb.pp("pool"))?,
            linear: Linear::new(2 * keypoints, feature_dim, vb.pp("linear"))?,
        })
    }

    /// images: (B, 3, crop, crop) in [-1, 1] -> (B, feature_dim).
    pub fn forward(&self, images: &Tensor) -> Result<Tensor> {
        let keypoints = self.pool.forward(&self.backbone.forward(images)?)?;
        self.linear.forward(&keypoints)?.relu()
    }
}
