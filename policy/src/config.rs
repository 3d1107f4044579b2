//! Policy configuration. The presets (`policy/presets/*.json`) are data: the same code builds `paper` and
//! `lite`, and every ablation of `docs/spec/policy.md` is a field here.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::base_frame::BaseFrame;
use crate::ctm::Objective;
use crate::nn::UnetConfig;
use crate::schedule::karras::{Distance, Edm};

/// Per-camera image encoder.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum EncoderConfig {
    /// robomimic's: ResNet-18 with GroupNorm (C/16 groups), SpatialSoftmax(num_keypoints), Linear, ReLU.
    Resnet18SpatialSoftmax {
        num_keypoints: usize,
        feature_dim: usize,
    },
    /// A small CNN that trains on two CPU cores: stride-2 3x3 convs with GroupNorm and ReLU, SpatialSoftmax,
    /// Linear, ReLU.
    SmallCnn {
        channels: Vec<usize>,
        num_keypoints: usize,
        feature_dim: usize,
    },
    /// No cameras: the observation is the proprio state alone (fast CPU benchmarks).
    StateOnly,
}

impl EncoderConfig {
    /// Features per camera.
    pub fn feature_dim(&self) -> usize {
        match self {
            EncoderConfig::Resnet18SpatialSoftmax { feature_dim, .. }
            | EncoderConfig::SmallCnn { feature_dim, .. } => *feature_dim,
            EncoderConfig::StateOnly => 0,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObservationConfig {
    pub cameras: Vec<String>,
    /// Image size as recorded (square).
    pub image_size: usize,
    /// Random crop at training, centre crop at inference.
    pub crop_size: usize,
    pub state_dim: usize,
    pub encoder: EncoderConfig,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UnetPreset {
    pub down_dims: Vec<usize>,
    pub kernel_size: usize,
    pub n_groups: usize,
    pub step_embed_dim: usize,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DistillConfig {
    pub objective: Objective,
    pub distance: Distance,
    pub ctm_weight: f64,
    pub dsm_weight: f64,
    /// Dropout at every residual block of the student: 0.2 in `paper` (docs/spec/policy.md 2.3). `lite` has 0: on its
    /// 50x smaller UNet the ablation (`policy distill --dropout`, README) took CP-1 on `lift_cube` from 42 %
    /// to 74 % and CP-3 from 38 % to 84 %, with the same teacher, steps and seed.
    pub dropout: f64,
    /// Target network decay mu (0: a stop-gradient copy).
    pub target_decay: f64,
    /// Deploy an exponential moving average of the student's weights (Diffusion Policy's, power 0.75, as the
    /// teacher's) instead of its raw weights. The reference has no evaluation EMA for the student (docs/spec/policy.md
    /// 3.4), and off is the default; on the `lite` student, whose success moves by 10 points between
    /// checkpoints 1000 steps apart, it is the ablation `policy distill --ema` (README).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub eval_ema: bool,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PolicyConfig {
    pub name: String,
    pub horizon: usize,
    pub n_obs_steps: usize,
    pub n_action_steps: usize,
    pub action_dim: usize,
    pub observation: ObservationConfig,
    pub unet: UnetPreset,
    /// Teacher mid-block dropout (the reference trains its teacher with 0.2 there).
    pub teacher_mid_dropout: f64,
    pub edm: Edm,
    pub distill: DistillConfig,
    pub ddpm_train_steps: usize,
    /// The execution horizon to deploy with, where it was chosen on held-out scenes after training
    /// (`stack choose-horizon`): what `policy serve` and `stack eval` play unless told otherwise.
    /// `n_action_steps` stays the value the training windows were cut with.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub deploy_n_action_steps: Option<usize>,
    /// Training-time real-time chunking (`policy::prefix`): up to this many leading rows of each training
    /// chunk are given to the network, which predicts the rest to continue them; on the wall clock the
    /// running chunk's rows that play while the next is computed are given. 0: an unconditioned network.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub prefix_rows: usize,
    /// The frame the network sees the base's poses in (`policy::base_frame`): odom as on the wire, or the
    /// base's own at the newest observation. Checkpoints from before it was a choice are odom.
    #[serde(default, skip_serializing_if = "is_odom")]
    pub base_frame: BaseFrame,
}

fn is_odom(frame: &BaseFrame) -> bool {
    *frame == BaseFrame::Odom
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}

#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("{path}: {reason}")]
    Read { path: String, reason: String },
    #[error("invalid policy config: {0}")]
    Invalid(String),
}

impl PolicyConfig {
    pub fn from_json(text: &str) -> Result<Self, ConfigError> {
        let cfg: Self =
            serde_json::from_str(text).map_err(|e| ConfigError::Invalid(e.to_string()))?;
        cfg.validate()?;
        Ok(cfg)
    }

    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|e| ConfigError::Read {
            path: path.display().to_string(),
            reason: e.to_string(),
        })?;
        Self::from_json(&text).map_err(|e| ConfigError::Read {
            path: path.display().to_string(),
            reason: e.to_string(),
        })
    }

    /// A shipped preset by name (`paper`, `lite`, `tiny`).
    pub fn preset(name: &str) -> Result<Self, ConfigError> {
        match name {
            "paper" => Self::from_json(include_str!("../presets/paper.json")),
            "lite" => Self::from_json(include_str!("../presets/lite.json")),
            // Smoke runs and tests: trains in milliseconds a step, learns little.
            "tiny" => Self::from_json(include_str!("../presets/tiny.json")),
            other => Err(ConfigError::Invalid(format!(
                "no preset `{other}` (paper, lite, tiny)"
            ))),
        }
    }

    /// Whether a network can be built from this config: run on every parse, checkpoints' included, so a
    /// bad file is refused with a reason instead of panicking deep in the tensor library.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |m: String| Err(ConfigError::Invalid(m));
        let levels = self.unet.down_dims.len();
        if levels == 0 {
            return bad("unet.down_dims is empty".into());
        }
        // Sizes the network divides by or builds layers of: a zero would panic deep in candle at load,
        // an even kernel would change the sequence length at every convolution.
        let u = &self.unet;
        if u.n_groups == 0 || u.down_dims.contains(&0) {
            return bad("unet.n_groups and every unet.down_dims entry must be at least 1".into());
        }
        if u.kernel_size % 2 == 0 {
            return bad(format!("unet.kernel_size {} must be odd", u.kernel_size));
        }
        if u.step_embed_dim < 4 || u.step_embed_dim % 2 != 0 {
            return bad(format!(
                "unet.step_embed_dim {} must be even and at least 4 (half sines, half cosines)",
                u.step_embed_dim
            ));
        }
        if self.horizon == 0 || self.observation.image_size == 0 || self.observation.crop_size == 0
        {
            return bad("horizon, image_size and crop_size must be at least 1".into());
        }
        let divisor = 1 << (levels - 1);
        if self.horizon % divisor != 0 {
            return bad(format!(
                "horizon {} must be divisible by {divisor} for {levels} UNet levels",
                self.horizon
            ));
        }
        if let Some(d) = self
            .unet
            .down_dims
            .iter()
            .find(|d| *d % self.unet.n_groups != 0)
        {
            return bad(format!(
                "channel count {d} is not divisible by {} groups",
                self.unet.n_groups
            ));
        }
        if self.n_obs_steps == 0 || self.n_obs_steps > self.horizon {
            return bad(format!(
                "n_obs_steps {} must be 1 to horizon {}",
                self.n_obs_steps, self.horizon
            ));
        }
        self.check_execution_horizon(self.n_action_steps)?;
        if let Some(n) = self.deploy_n_action_steps {
            self.check_execution_horizon(n)?;
        }
        if self.observation.crop_size > self.observation.image_size {
            return bad("crop_size is larger than image_size".into());
        }
        if self.prefix_rows >= self.horizon {
            return bad(format!(
                "prefix_rows {} must leave rows to predict in a horizon of {}",
                self.prefix_rows, self.horizon
            ));
        }
        if self.base_frame == BaseFrame::Robot
            && (self.observation.state_dim < 3 || self.action_dim < 3)
        {
            return bad(
                "base_frame robot needs the base pose (x, y, theta) first in the state and the action"
                    .into(),
            );
        }
        Ok(())
    }

    /// Plays `n` rows of every chunk before the next (the execution horizon) in place of the
    /// `n_action_steps` this config was trained with. A deployment choice: the rows are already in each
    /// chunk, and only training windows (`policy::dataset::window_spec`) read the trained value. Refused where
    /// the rows do not fit the horizon after the observation rows.
    pub fn set_execution_horizon(&mut self, n: usize) -> Result<(), ConfigError> {
        self.check_execution_horizon(n)?;
        self.n_action_steps = n;
        Ok(())
    }

    /// Plays the execution horizon `asked` for, else the deployment one recorded in the config, else the
    /// trained one.
    pub fn deploy(&mut self, asked: Option<usize>) -> Result<(), ConfigError> {
        match asked.or(self.deploy_n_action_steps) {
            Some(n) => self.set_execution_horizon(n),
            None => Ok(()),
        }
    }

    /// Rows played per chunk must be at least one (zero would never advance: the executor's schedule and
    /// the training windows both assume one) and fit the horizon after the first n_obs_steps - 1 rows,
    /// which lie in the observed past.
    fn check_execution_horizon(&self, n: usize) -> Result<(), ConfigError> {
        if n >= 1 && self.n_obs_steps + n <= self.horizon + 1 {
            return Ok(());
        }
        Err(ConfigError::Invalid(format!(
            "n_action_steps {n}: needs 1 to {} rows (horizon {}, {} observation steps)",
            (self.horizon + 1).saturating_sub(self.n_obs_steps),
            self.horizon,
            self.n_obs_steps
        )))
    }

    /// Features per observation frame: one block per camera plus the proprio state.
    pub fn frame_features(&self) -> usize {
        self.observation.cameras.len() * self.observation.encoder.feature_dim()
            + self.observation.state_dim
    }

    fn unet(&self, s_conditioning: bool, dropout_down_up: f64, dropout_mid: f64) -> UnetConfig {
        UnetConfig {
            input_dim: self.action_dim,
            obs_dim: self.n_obs_steps * self.frame_features(),
            down_dims: self.unet.down_dims.clone(),
            kernel_size: self.unet.kernel_size,
            n_groups: self.unet.n_groups,
            step_embed_dim: self.unet.step_embed_dim,
            s_conditioning,
            prefix_conditioning: self.prefix_rows > 0,
            dropout_down_up,
            dropout_mid,
        }
    }

    /// The EDM teacher's (and the DDPM baseline's) UNet.
    pub fn teacher_unet(&self) -> UnetConfig {
        self.unet(false, 0.0, self.teacher_mid_dropout)
    }

    /// The consistency student's UNet: s-conditioned, dropout at every block.
    pub fn student_unet(&self) -> UnetConfig {
        self.unet(true, self.distill.dropout, self.distill.dropout)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_execution_horizon_fits_the_chunk_after_its_observation_rows() {
        let mut config = PolicyConfig::preset("lite").unwrap();
        // Horizon 16 with 2 observation steps: row 1 is "now", so up to 15 rows can be played.
        config.set_execution_horizon(15).unwrap();
        assert_eq!(config.n_action_steps, 15);
        for bad in [0, 16] {
            let err = config.set_execution_horizon(bad).unwrap_err().to_string();
            assert!(err.contains(&format!("n_action_steps {bad}")), "{err}");
            assert!(err.contains("1 to 15 rows"), "{err}");
        }
        assert_eq!(
            config.n_action_steps, 15,
            "a refused horizon changes nothing"
        );
    }

    #[test]
    fn sizes_that_would_break_the_network_are_refused_at_load_with_a_reason() {
        type Spoil = fn(&mut PolicyConfig);
        let cases: [(&str, Spoil); 7] = [
            ("down_dims", |c| c.unet.down_dims.clear()),
            ("n_groups", |c| c.unet.n_groups = 0),
            ("down_dims", |c| c.unet.down_dims[0] = 0),
            ("kernel_size", |c| c.unet.kernel_size = 4),
            ("step_embed_dim", |c| c.unet.step_embed_dim = 7),
            ("horizon", |c| c.horizon = 0),
            ("crop_size", |c| c.observation.crop_size = 0),
        ];
        for (field, spoil) in cases {
            let mut config = PolicyConfig::preset("lite").unwrap();
            spoil(&mut config);
            let json = serde_json::to_string(&config).unwrap();
            let err = PolicyConfig::from_json(&json).unwrap_err().to_string();
            assert!(err.contains(field), "{field}: {err}");
        }
    }

    #[test]
    fn a_config_file_is_refused_where_its_execution_horizon_is_not_playable() {
        for (rows, accepted) in [(0, false), (1, true), (15, true), (16, false)] {
            let mut config = PolicyConfig::preset("lite").unwrap();
            config.n_action_steps = rows;
            let json = serde_json::to_string(&config).unwrap();
            match PolicyConfig::from_json(&json) {
                Ok(loaded) => {
                    assert!(accepted, "{rows} rows accepted");
                    assert_eq!(loaded.n_action_steps, rows);
                }
                Err(e) => {
                    assert!(!accepted, "{rows} rows refused: {e}");
                    assert!(e.to_string().contains("1 to 15 rows"), "{e}");
                }
            }
        }
    }
}
