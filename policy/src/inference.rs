//! Inference for a robot: observation frames are encoded once, when they arrive, and kept (the newest
//! n_obs_steps); a request samples a chunk from the cached window and returns it unnormalised.

use std::collections::VecDeque;

use candle_core::{DType, Device, Result, Tensor};
use rand::rngs::StdRng;

use crate::checkpoint::{Checkpoint, NetworkKind, Normalizers};
use crate::config::PolicyConfig;
use crate::nn::observation::ObservationEncoder;
use crate::nn::store::frozen_builder;
use crate::nn::ConditionalUnet1D;
use crate::prefix::Prefix;
use crate::sampler::{SampleConfig, SamplerKind};

/// One observation frame: its cameras encoded once, when it arrived; its state as on the wire (where the
/// network sees the base in its own frame, the state is re-expressed against each window's newest frame).
struct Frame {
    stamp_s: f64,
    cameras: Vec<Tensor>,
    state: Vec<f32>,
}

/// A chunk of unnormalised actions, stamped with the newest observation used.
#[derive(Debug, Clone, PartialEq)]
pub struct Chunk {
    pub stamp_s: f64,
    /// horizon x action_dim, row-major.
    pub actions: Vec<Vec<f32>>,
}

impl Chunk {
    /// The wire form (`docs/spec/stack.md` section 4): stamped with the newest observation used, row-major actions.
    pub fn message(
        &self,
        n_obs_steps: usize,
        dt: f64,
        latency_s: f64,
        model_id: &str,
    ) -> bus::msg::tidybot_msgs::ActionChunk {
        let mut m = bus::msg::tidybot_msgs::ActionChunk {
            n_obs_steps: n_obs_steps as u32,
            dt,
            horizon: self.actions.len() as u32,
            action_dim: self.actions.first().map_or(0, |r| r.len()) as u32,
            actions: self.actions.iter().flatten().copied().collect(),
            inference_latency_s: latency_s,
            model_id: model_id.to_string(),
            ..Default::default()
        };
        m.header.stamp = bus::time::Time::from_secs_f64(self.stamp_s);
        m
    }
}

pub struct Policy {
    config: PolicyConfig,
    kind: NetworkKind,
    net: ConditionalUnet1D,
    encoder: ObservationEncoder,
    normalizers: Normalizers,
    frames: VecDeque<Frame>,
    frames_encoded: u64,
    device: Device,
}

impl Policy {
    /// Builds the network and the encoder from a checkpoint (encoder tensors under `obs_encoder.`), with the
    /// weight matrices stored in `weights` (f32, f16 or bf16; activations are f32 whatever it is).
    pub fn from_checkpoint(
        ckpt: &Checkpoint,
        weights: DType,
        device: &Device,
    ) -> anyhow::Result<Self> {
        let net = ckpt.frozen_unet(weights, device)?;
        let vb = frozen_builder(ckpt.tensors.clone(), weights, device);
        let encoder = ObservationEncoder::new(&ckpt.meta.config, vb)?;
        Ok(Self {
            config: ckpt.meta.config.clone(),
            kind: ckpt.meta.kind,
            net,
            encoder,
            normalizers: ckpt.normalizers.clone(),
            frames: VecDeque::new(),
            frames_encoded: 0,
            device: device.clone(),
        })
    }

    /// How many frames have been encoded (each exactly once).
    pub fn frames_encoded(&self) -> u64 {
        self.frames_encoded
    }

    /// Forgets the cached frames (episode start).
    pub fn reset(&mut self) {
        self.frames.clear();
    }

    /// Encodes a new frame: one (1, 3, H, W) image in [-1, 1] per camera, in config order, and the raw state.
    pub fn push_frame(&mut self, stamp_s: f64, images: &[Tensor], state: &[f64]) -> Result<()> {
        if state.iter().any(|v| !v.is_finite()) {
            candle_core::bail!("state has a non-finite value: {state:?}");
        }
        if state.len() != self.config.observation.state_dim {
            candle_core::bail!(
                "state has {} values, expected {}",
                state.len(),
                self.config.observation.state_dim
            );
        }
        let encoder = &self.encoder;
        let cameras = crate::workers::on_pool(|| encoder.encode_frame(images))?;
        self.frames.push_back(Frame {
            stamp_s,
            cameras,
            state: state.iter().map(|&v| v as f32).collect(),
        });
        while self.frames.len() > self.config.n_obs_steps {
            self.frames.pop_front();
        }
        self.frames_encoded += 1;
        Ok(())
    }

    /// The condition from the cached frames, and the base pose (odom) of the newest, which the network's
    /// base poses are relative to where it sees them in the robot's frame; before n_obs_steps frames exist
    /// the oldest is repeated (as the dataset pads episode starts).
    fn window(&self) -> Result<(f64, Tensor, [f64; 3])> {
        let newest = self
            .frames
            .back()
            .ok_or_else(|| candle_core::Error::Msg("no observation frame yet".into()))?;
        let reference = self.config.base_frame.reference(&newest.state);
        let n = self.config.n_obs_steps;
        let missing = n - self.frames.len();
        let oldest = &self.frames[0];
        let parts = std::iter::repeat_n(oldest, missing)
            .chain(self.frames.iter())
            .map(|f| {
                let mut state = f.state.clone();
                self.config.base_frame.to_network(reference, &mut state);
                let raw = Tensor::from_vec(state, (1, f.state.len()), &self.device)?;
                let state = self.normalizers.state.normalize(&raw)?;
                self.encoder.frame(&f.cameras, &state)
            })
            .collect::<Result<Vec<_>>>()?;
        Ok((newest.stamp_s, Tensor::cat(&parts, 1)?, reference))
    }

    /// Samples one chunk with `sampler` (which must suit the checkpoint's network kind), on a worker of the
    /// thread pool (`workers`).
    pub fn sample(
        &self,
        sampler: SamplerKind,
        cfg: &SampleConfig,
        rng: &mut StdRng,
    ) -> Result<Chunk> {
        self.sample_continuing(sampler, cfg, &[], rng)
    }

    /// As [`Self::sample`], the chunk's first rows given (unnormalised, as a chunk's): the rows of the
    /// running chunk that play while this one is computed. Only for a checkpoint trained with a prefix
    /// (`PolicyConfig::prefix_rows`); an empty prefix is none.
    pub fn sample_continuing(
        &self,
        sampler: SamplerKind,
        cfg: &SampleConfig,
        prefix: &[Vec<f32>],
        rng: &mut StdRng,
    ) -> Result<Chunk> {
        crate::workers::on_pool(|| {
            let (stamp_s, obs, reference) = self.window()?;
            let sampler_of_kind = sampler.sampler(&self.config);
            if sampler_of_kind.network() != self.kind {
                candle_core::bail!(
                    "sampler {sampler:?} does not apply to a {:?} checkpoint",
                    self.kind
                )
            }
            let prefix = self.normalised_prefix(prefix, reference, cfg, &obs)?;
            let normalised = sampler_of_kind.sample(&self.net, &obs, cfg, prefix.as_ref(), rng)?;
            let mut actions = self
                .normalizers
                .action
                .unnormalize(&normalised)?
                .squeeze(0)?
                .to_vec2::<f32>()?;
            for row in &mut actions {
                self.config.base_frame.to_odom(reference, row);
            }
            Ok(Chunk { stamp_s, actions })
        })
    }

    /// Unnormalised leading rows (odom) as the sampler's prefix: in the network's base frame against
    /// `reference`, normalised, clipped to the chunk's [-1, 1] and padded to the horizon, in the dtype the
    /// network runs in; None for no rows.
    fn normalised_prefix(
        &self,
        rows: &[Vec<f32>],
        reference: [f64; 3],
        cfg: &SampleConfig,
        like: &Tensor,
    ) -> Result<Option<Prefix>> {
        if rows.is_empty() {
            return Ok(None);
        }
        if rows.len() > self.config.prefix_rows || rows.iter().any(|r| r.len() != cfg.action_dim) {
            candle_core::bail!(
                "a prefix of {} rows of {:?} values: this checkpoint takes up to {} rows of {}",
                rows.len(),
                rows.iter().map(Vec::len).collect::<Vec<_>>(),
                self.config.prefix_rows,
                cfg.action_dim
            );
        }
        if rows.iter().flatten().any(|v| !v.is_finite()) {
            candle_core::bail!("a prefix row has a non-finite value");
        }
        let mut network_rows = rows.to_vec();
        for row in &mut network_rows {
            self.config.base_frame.to_network(reference, row);
        }
        let raw = Tensor::from_vec(
            network_rows.into_iter().flatten().collect::<Vec<_>>(),
            (1, rows.len(), cfg.action_dim),
            &self.device,
        )?;
        let given = self
            .normalizers
            .action
            .normalize(&raw)?
            .clamp(-1f32, 1f32)?;
        let padding = Tensor::zeros(
            (1, cfg.horizon - rows.len(), cfg.action_dim),
            DType::F32,
            &self.device,
        )?;
        let chunk = Tensor::cat(&[&given, &padding], 1)?.to_dtype(like.dtype())?;
        Prefix::leading(&chunk, &[rows.len()]).map(Some)
    }
}
