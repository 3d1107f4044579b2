//! The LeRobot v3 layout as this stack writes it, and `meta/info.json`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use bus::Camera;
use serde::{Deserialize, Serialize};

pub const CODEBASE_VERSION: &str = "v3.0";
/// Episodes per chunk directory.
pub const CHUNK_SIZE: usize = 1000;
pub const STATE: &str = "observation.state";
pub const ACTION: &str = "action";

/// The image feature of `camera`: `observation.images.base`, ...
pub fn image_feature(camera: Camera) -> String {
    format!("observation.images.{camera}")
}

/// The image features in the order a frame stores its images: the robot's cameras, `bus::Camera::ALL`.
pub fn image_features() -> [String; 2] {
    Camera::ALL.map(image_feature)
}

/// Where a frame stores the image of the camera named `name`.
pub fn camera_slot(name: &str) -> Result<usize> {
    Camera::ALL
        .iter()
        .position(|c| c.name() == name)
        .with_context(|| {
            format!(
                "camera `{name}` is not in the dataset ({:?})",
                Camera::ALL.map(Camera::name)
            )
        })
}

pub const DATA_PATH: &str = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet";

/// `meta/info.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Info {
    pub codebase_version: String,
    /// Null in datasets LeRobot writes without a robot.
    pub robot_type: Option<String>,
    pub total_episodes: usize,
    pub total_frames: usize,
    pub total_tasks: usize,
    pub chunks_size: usize,
    pub data_files_size_in_mb: f64,
    pub video_files_size_in_mb: f64,
    pub fps: f64,
    pub splits: BTreeMap<String, String>,
    pub data_path: String,
    pub video_path: Option<String>,
    pub features: BTreeMap<String, Feature>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Feature {
    pub dtype: String,
    pub shape: Vec<usize>,
    pub names: Option<serde_json::Value>,
    /// What LeRobot notes of a video feature (codec, pixel format, fps); kept as written.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub info: Option<serde_json::Value>,
}

impl Info {
    /// A new, empty dataset of this stack's robot at `fps`, images `width` x `height`.
    pub fn new(fps: f64, width: u32, height: u32) -> Self {
        let vector = |names: &[&str]| Feature {
            dtype: "float32".into(),
            shape: vec![names.len()],
            names: Some(serde_json::json!(names)),
            info: None,
        };
        let scalar = |dtype: &str| Feature {
            dtype: dtype.into(),
            shape: vec![1],
            names: None,
            info: None,
        };
        let mut features = BTreeMap::new();
        features.insert(STATE.to_string(), vector(&bus::layout::STATE_NAMES));
        features.insert(ACTION.to_string(), vector(&bus::layout::ACTION_NAMES));
        for image in image_features() {
            features.insert(
                image,
                Feature {
                    dtype: "image".into(),
                    shape: vec![height as usize, width as usize, 3],
                    names: Some(serde_json::json!(["height", "width", "channels"])),
                    info: None,
                },
            );
        }
        features.insert("timestamp".into(), scalar("float32"));
        for index in ["frame_index", "episode_index", "index", "task_index"] {
            features.insert(index.into(), scalar("int64"));
        }
        Self {
            codebase_version: CODEBASE_VERSION.into(),
            robot_type: Some("tidybot_gen3_2f85".into()),
            total_episodes: 0,
            total_frames: 0,
            total_tasks: 0,
            chunks_size: CHUNK_SIZE,
            data_files_size_in_mb: 100.0,
            video_files_size_in_mb: 500.0,
            fps,
            splits: BTreeMap::new(),
            data_path: DATA_PATH.into(),
            video_path: None,
            features,
        }
    }

    /// Image size (width, height) of the dataset's cameras.
    pub fn image_size(&self) -> Result<(u32, u32)> {
        let f = self
            .features
            .get(&image_feature(Camera::ALL[0]))
            .context("info.json has no base camera feature")?;
        match f.shape.as_slice() {
            [h, w, 3] => Ok((*w as u32, *h as u32)),
            other => anyhow::bail!("image shape {other:?} is not [height, width, 3]"),
        }
    }
}

pub fn info_path(root: &Path) -> PathBuf {
    root.join("meta/info.json")
}
pub fn stats_path(root: &Path) -> PathBuf {
    root.join("meta/stats.json")
}
pub fn tasks_path(root: &Path) -> PathBuf {
    root.join("meta/tasks.parquet")
}
pub fn episodes_path(root: &Path) -> PathBuf {
    root.join("meta/episodes/chunk-000/file-000.parquet")
}

/// (chunk, file) of an episode's data file: one file per episode, so each is written whole or not at all.
pub fn data_location(episode: usize) -> (usize, usize) {
    (episode / CHUNK_SIZE, episode % CHUNK_SIZE)
}

/// Where this stack writes episode `episode`'s frames.
pub fn data_path(root: &Path, episode: usize) -> PathBuf {
    let (chunk, file) = data_location(episode);
    data_file(root, chunk as i64, file as i64)
}

/// Data file `file` of chunk `chunk`: where `meta/episodes` says an episode's frames are (LeRobot puts
/// several episodes in one file).
pub fn data_file(root: &Path, chunk: i64, file: i64) -> PathBuf {
    root.join(format!("data/chunk-{chunk:03}/file-{file:03}.parquet"))
}
