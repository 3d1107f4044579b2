//! Small training jobs on a real (tiny) LeRobot dataset written by the dataset writer, for the fit and
//! distillation tests.

use std::path::{Path, PathBuf};

use candle_core::Device;
use dataset::{DatasetWriter, Episode, Frame, RgbImage};
use policy::config::PolicyConfig;
use policy::fit::{train_teacher, FitOptions, FitReport, Method};

pub const DEV: Device = Device::Cpu;
pub const SIZE: u32 = 16;

/// The `tiny` preset on 16x16 images, so a training step takes milliseconds.
pub fn tiny_config() -> PolicyConfig {
    let mut c = PolicyConfig::preset("tiny").unwrap();
    c.horizon = 8;
    c.n_action_steps = 4;
    c.observation.image_size = SIZE as usize;
    c.observation.crop_size = 12;
    c
}

/// A dataset of `episodes` episodes of `frames` frames: the state and action follow the time index and the
/// images get brighter with it, so there is something to learn from each.
pub fn write_dataset(root: &Path, episodes: usize, frames: usize) {
    let mut w = DatasetWriter::create_or_append(root, 10.0, (SIZE, SIZE)).unwrap();
    for e in 0..episodes {
        let frames = (0..frames)
            .map(|t| {
                let phase = t as f32 / 10.0 + e as f32;
                let image = |offset: u8| RgbImage {
                    width: SIZE,
                    height: SIZE,
                    rgb: (0..SIZE * SIZE * 3)
                        .map(|i| ((i as usize + 7 * t) % 200) as u8 + offset)
                        .collect(),
                };
                Frame {
                    state: (0..bus::layout::STATE_DIM)
                        .map(|i| (phase + i as f32).sin())
                        .collect(),
                    action: (0..bus::layout::ACTION_DIM)
                        .map(|i| (phase + 0.1 + i as f32).cos())
                        .collect(),
                    images: [image(0), image(40)],
                }
            })
            .collect();
        w.append(&Episode {
            task: "tiny".into(),
            frames,
        })
        .unwrap();
    }
}

pub fn dataset(dir: &Path) -> PathBuf {
    let root = dir.join("data");
    write_dataset(&root, 3, 14);
    root
}

pub fn options(steps: usize) -> FitOptions {
    FitOptions {
        steps,
        batch_size: 4,
        seed: 21,
        lr: 1e-3,
        warmup_steps: 2,
        validate_every: 3,
        checkpoint_every: 0,
        validation_every_kth_episode: 3,
        stop_after: None,
        keep_every: 0,
    }
}

/// Trains (or resumes) the tiny EDM teacher on `root` into `out`.
pub fn train_edm(
    root: &Path,
    options: &FitOptions,
    out: &Path,
    resume: bool,
) -> anyhow::Result<FitReport> {
    train_teacher(
        &tiny_config(),
        Method::Edm,
        root,
        options,
        out,
        resume,
        &DEV,
        &hidden(),
    )
}

/// A dataset in `dir` and the tiny EDM teacher trained 4 steps on it: (dataset root, teacher directory).
pub fn tiny_teacher(dir: &Path) -> (PathBuf, PathBuf) {
    let root = dataset(dir);
    let teacher = dir.join("teacher");
    train_edm(&root, &options(4), &teacher, false).unwrap();
    (root, teacher)
}

pub fn hidden() -> indicatif::ProgressBar {
    indicatif::ProgressBar::hidden()
}

pub fn tensors_equal(a: &Path, b: &Path) {
    let ta = candle_core::safetensors::load(a, &DEV).unwrap();
    let tb = candle_core::safetensors::load(b, &DEV).unwrap();
    assert_eq!(ta.len(), tb.len());
    for (name, x) in &ta {
        let y = &tb[name];
        let d = super::max_abs_diff(x, y);
        assert_eq!(d, 0.0, "{name} differs by {d}");
    }
}

pub fn walk(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir(dir).unwrap() {
        let p = entry.unwrap().path();
        if p.is_dir() {
            out.extend(walk(&p));
        } else {
            out.push(p);
        }
    }
    out.sort();
    out
}
