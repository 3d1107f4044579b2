//! Checkpoints: a directory with `model.safetensors` (tensors under the reference PyTorch names, `model.` +
//! the UNet's state-dict keys), `config.json` (what network this is and the full policy config) and
//! `normalizer.json`. Files are written beside the target and renamed into place, so a crash never leaves a
//! half-written checkpoint; a corrupt or mismatched one is an error that names the file or the tensor.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use candle_core::{DType, Device, Tensor};
use candle_nn::VarMap;
use serde::{Deserialize, Serialize};

use crate::config::PolicyConfig;
use crate::nn::inventory::ParamInventory;
use crate::nn::store::frozen_builder;
use crate::nn::{ConditionalUnet1D, UnetConfig};
use crate::normalizer::Normalizer;

pub const FORMAT_VERSION: u32 = 1;
/// Prefix of the UNet's tensors, as in the reference policy's state dict.
pub const UNET_PREFIX: &str = "model.";

/// Which network a checkpoint holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NetworkKind {
    EdmTeacher,
    ConsistencyStudent,
    Ddpm,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CheckpointMeta {
    pub format_version: u32,
    pub kind: NetworkKind,
    pub step: u64,
    pub seed: u64,
    pub config: PolicyConfig,
}

impl CheckpointMeta {
    pub fn unet_config(&self) -> UnetConfig {
        match self.kind {
            NetworkKind::ConsistencyStudent => self.config.student_unet(),
            NetworkKind::EdmTeacher | NetworkKind::Ddpm => self.config.teacher_unet(),
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Normalizers {
    pub state: Normalizer,
    pub action: Normalizer,
}

#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("{path}: {reason}")]
    Io { path: PathBuf, reason: String },
    #[error("{path} is not a readable checkpoint file: {reason}")]
    Corrupt { path: PathBuf, reason: String },
    #[error("checkpoint format {0} is not supported (this build reads {FORMAT_VERSION})")]
    Version(u32),
    #[error("tensor `{0}` is missing from the checkpoint")]
    Missing(String),
    #[error("tensor `{name}` has shape {got:?}, the network expects {expected:?}")]
    Shape {
        name: String,
        got: Vec<usize>,
        expected: Vec<usize>,
    },
    #[error("the checkpoint has tensors the network does not: {0:?}")]
    Unexpected(Vec<String>),
    #[error("building the network: {0}")]
    Build(String),
}

fn io(path: &Path, e: impl std::fmt::Display) -> CheckpointError {
    CheckpointError::Io {
        path: path.to_path_buf(),
        reason: e.to_string(),
    }
}

/// A checkpoint's JSON file: missing or unreadable is an I/O error, unparsable a corrupt checkpoint.
fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, CheckpointError> {
    let text = std::fs::read_to_string(path).map_err(|e| io(path, e))?;
    serde_json::from_str(&text).map_err(|e| CheckpointError::Corrupt {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })
}

/// Writes `path` through a temporary file in the same directory and a rename.
pub(crate) fn write_atomically(
    path: &Path,
    write: impl FnOnce(&Path) -> Result<(), String>,
) -> Result<(), CheckpointError> {
    let tmp = path.with_extension("partial");
    write(&tmp).map_err(|e| io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| io(path, e))
}

pub struct Checkpoint {
    pub meta: CheckpointMeta,
    pub normalizers: Normalizers,
    /// Every tensor by its full name (`model.down_modules...`).
    pub tensors: HashMap<String, Tensor>,
}

impl Checkpoint {
    /// A checkpoint of a trained UNet held in `varmap` (names without the prefix).
    pub fn from_varmap(meta: CheckpointMeta, normalizers: Normalizers, varmap: &VarMap) -> Self {
        let tensors = crate::nn::store::frozen_tensors(varmap)
            .into_iter()
            .map(|(k, v)| (format!("{UNET_PREFIX}{k}"), v))
            .collect();
        Self {
            meta,
            normalizers,
            tensors,
        }
    }

    /// Adds the observation encoder's variables (their names already start with `obs_encoder.`).
    pub fn with_encoder(mut self, encoder_vars: &VarMap) -> Self {
        self.tensors
            .extend(crate::nn::store::frozen_tensors(encoder_vars));
        self
    }

    /// What a chunk names as its model: preset, network kind and training step.
    pub fn model_id(&self) -> String {
        format!(
            "{}-{:?}-step{}",
            self.meta.config.name, self.meta.kind, self.meta.step
        )
    }

    pub fn save(&self, dir: &Path) -> Result<(), CheckpointError> {
        std::fs::create_dir_all(dir).map_err(|e| io(dir, e))?;
        write_atomically(&dir.join("model.safetensors"), |p| {
            candle_core::safetensors::save(&self.tensors, p).map_err(|e| e.to_string())
        })?;
        write_atomically(&dir.join("normalizer.json"), |p| {
            std::fs::write(p, pretty(&self.normalizers)).map_err(|e| e.to_string())
        })?;
        // config.json last: its presence marks a complete checkpoint.
        write_atomically(&dir.join("config.json"), |p| {
            std::fs::write(p, pretty(&self.meta)).map_err(|e| e.to_string())
        })
    }

    /// Rewrites only `config.json` of the checkpoint in `dir` (a deployment setting chosen after training;
    /// the weights are untouched), atomically.
    pub fn write_meta(dir: &Path, meta: &CheckpointMeta) -> Result<(), CheckpointError> {
        write_atomically(&dir.join("config.json"), |p| {
            std::fs::write(p, pretty(meta)).map_err(|e| e.to_string())
        })
    }

    /// What network the checkpoint in `dir` is and its full policy config (`config.json`), without its weights.
    pub fn read_meta(dir: &Path) -> Result<CheckpointMeta, CheckpointError> {
        let path = dir.join("config.json");
        let meta: CheckpointMeta = read_json(&path)?;
        if meta.format_version != FORMAT_VERSION {
            return Err(CheckpointError::Version(meta.format_version));
        }
        meta.config
            .validate()
            .map_err(|e| CheckpointError::Corrupt {
                path,
                reason: e.to_string(),
            })?;
        Ok(meta)
    }

    pub fn load(dir: &Path, device: &Device) -> Result<Self, CheckpointError> {
        let meta = Self::read_meta(dir)?;
        let normalizers = read_json(&dir.join("normalizer.json"))?;
        let path = dir.join("model.safetensors");
        if !path.is_file() {
            return Err(io(&path, "no such file"));
        }
        let tensors = candle_core::safetensors::load(&path, device).map_err(|e| {
            CheckpointError::Corrupt {
                path: path.clone(),
                reason: e.to_string(),
            }
        })?;
        Ok(Self {
            meta,
            normalizers,
            tensors,
        })
    }

    /// The UNet's tensors (prefix stripped), checked name by name and shape by shape against `config`.
    pub fn unet_tensors(
        &self,
        config: &UnetConfig,
    ) -> Result<HashMap<String, Tensor>, CheckpointError> {
        checked_unet_tensors(&self.tensors, config)
    }

    /// The UNet with frozen weights, its weight matrices stored in `weights` (inference; f16/bf16 halve the
    /// bytes read per evaluation, activations stay f32).
    pub fn frozen_unet(
        &self,
        weights: DType,
        device: &Device,
    ) -> Result<ConditionalUnet1D, CheckpointError> {
        let config = self.meta.unet_config();
        let tensors = self.unet_tensors(&config)?;
        ConditionalUnet1D::new(&config, frozen_builder(tensors, weights, device))
            .map_err(|e| CheckpointError::Build(e.to_string()))
    }
}

/// Pretty JSON for the small serde types stored beside the tensors.
fn pretty<T: Serialize>(value: &T) -> String {
    serde_json::to_string_pretty(value).expect("plain data serialises")
}

/// The UNet's tensors out of a full state dict (`model.` + names), checked against the network `config`
/// would build: every expected tensor present with its shape, nothing unexpected under the prefix.
pub fn checked_unet_tensors(
    tensors: &HashMap<String, Tensor>,
    config: &UnetConfig,
) -> Result<HashMap<String, Tensor>, CheckpointError> {
    let inventory = ParamInventory::default();
    ConditionalUnet1D::new(config, inventory.builder())
        .map_err(|e| CheckpointError::Build(e.to_string()))?;
    let expected = inventory.shapes();
    let mut out = HashMap::new();
    for (name, shape) in &expected {
        let full = format!("{UNET_PREFIX}{name}");
        let t = tensors
            .get(&full)
            .ok_or_else(|| CheckpointError::Missing(full.clone()))?;
        if t.dims() != shape.as_slice() {
            return Err(CheckpointError::Shape {
                name: full,
                got: t.dims().to_vec(),
                expected: shape.clone(),
            });
        }
        out.insert(name.clone(), t.clone());
    }
    let mut unexpected: Vec<String> = tensors
        .keys()
        .filter(|k| {
            k.strip_prefix(UNET_PREFIX)
                .is_some_and(|n| !expected.contains_key(n))
        })
        .cloned()
        .collect();
    if !unexpected.is_empty() {
        unexpected.sort();
        return Err(CheckpointError::Unexpected(unexpected));
    }
    Ok(out)
}
