//! The observation path (`docs/spec/policy.md` 1.9, 6): one encoder per camera plus the normalised proprio state make a
//! frame's features, [cam_0 | cam_1 | ... | state]; n_obs_steps frames are concatenated frame-major into the
//! UNet's global condition.

use candle_core::{Result, Tensor};
use candle_nn::VarBuilder;

use super::vision::{crop, CameraEncoder, Crop};
use crate::config::{EncoderConfig, PolicyConfig};

pub struct ObservationEncoder {
    cameras: Vec<(String, CameraEncoder)>,
    crop_size: usize,
    state_dim: usize,
}

impl ObservationEncoder {
    /// Encoders named `obs_encoder.<camera>.*`.
    pub fn new(config: &PolicyConfig, vb: VarBuilder) -> Result<Self> {
        let obs = &config.observation;
        let vb = vb.pp("obs_encoder");
        let cameras = obs
            .cameras
            .iter()
            .map(|name| {
                let enc = match &obs.encoder {
                    EncoderConfig::SmallCnn {
                        channels,
                        num_keypoints,
                        feature_dim,
                    } => CameraEncoder::small_cnn(
                        channels,
                        *num_keypoints,
                        *feature_dim,
                        vb.pp(name),
                    )?,
                    EncoderConfig::Resnet18SpatialSoftmax {
                        num_keypoints,
                        feature_dim,
                    } => CameraEncoder::resnet18(*num_keypoints, *feature_dim, vb.pp(name))?,
                    EncoderConfig::StateOnly => {
                        candle_core::bail!("a state-only config has no cameras to encode")
                    }
                };
                Ok((name.clone(), enc))
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Self {
            cameras,
            crop_size: obs.crop_size,
            state_dim: obs.state_dim,
        })
    }

    pub fn camera_names(&self) -> impl Iterator<Item = &str> {
        self.cameras.iter().map(|(n, _)| n.as_str())
    }

    /// One camera's features for one frame: images (B, 3, H, W) in [-1, 1] -> (B, feature_dim). Cropped at
    /// random (training) or centrally (inference). A server calls this once per arriving frame and caches it.
    pub fn encode_camera(&self, camera: usize, images: &Tensor, how: Crop) -> Result<Tensor> {
        let (_, enc) = self
            .cameras
            .get(camera)
            .ok_or_else(|| candle_core::Error::Msg(format!("no camera {camera}")))?;
        enc.forward(&crop(images, self.crop_size, how)?)
    }

    /// Every camera's features for one new frame (`images` in config order, centre crop), the cameras
    /// encoded side by side on the thread pool: at batch 1 one camera's small products leave a core idle.
    pub fn encode_frame(&self, images: &[Tensor]) -> Result<Vec<Tensor>> {
        use rayon::prelude::*;
        if images.len() != self.cameras.len() {
            candle_core::bail!("{} images for {} cameras", images.len(), self.cameras.len());
        }
        images
            .par_iter()
            .enumerate()
            .map(|(c, img)| self.encode_camera(c, img, Crop::Center))
            .collect()
    }

    /// A frame's features from already-encoded cameras and the normalised state (B, state_dim).
    pub fn frame(&self, camera_features: &[Tensor], state: &Tensor) -> Result<Tensor> {
        if camera_features.len() != self.cameras.len() {
            candle_core::bail!(
                "{} camera features for {} cameras",
                camera_features.len(),
                self.cameras.len()
            );
        }
        if state.dim(1)? != self.state_dim {
            candle_core::bail!(
                "state has {} values, expected {}",
                state.dim(1)?,
                self.state_dim
            );
        }
        let mut parts: Vec<Tensor> = camera_features.to_vec();
        parts.push(state.clone());
        Tensor::cat(&parts, 1)
    }

    /// Encodes a whole window for training: `images[f][c]` (B, 3, H, W) and `states[f]` (B, state_dim) for
    /// frames f < n_obs_steps; returns (B, n_obs_steps x frame_features), frame-major.
    pub fn encode_window(
        &self,
        images: &[Vec<Tensor>],
        states: &[Tensor],
        mut how: Crop,
    ) -> Result<Tensor> {
        let frames = images
            .iter()
            .zip(states)
            .map(|(cams, state)| {
                let feats = cams
                    .iter()
                    .enumerate()
                    .map(|(c, img)| {
                        let mode = match &mut how {
                            Crop::Random(rng) => Crop::Random(rng),
                            Crop::Center => Crop::Center,
                        };
                        self.encode_camera(c, img, mode)
                    })
                    .collect::<Result<Vec<_>>>()?;
                self.frame(&feats, state)
            })
            .collect::<Result<Vec<_>>>()?;
        Tensor::cat(&frames, 1)
    }
}
