//! Appending episodes to a dataset. Each episode becomes its own data file, written whole (temporary file +
//! rename); the metadata follows, the whole of `meta/` swapped in at once (`commit`): the commit point.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};

use crate::commit;
use crate::image::{encode_png, RgbImage, StoredImage};
use crate::layout::{self, image_features, Info};
use crate::parquet_file;
use crate::reader::Dataset;
use crate::stats::Stats;
use crate::tables::{self, EpisodeRow, StoredFrame};
use crate::tasks;
use crate::videos;
use bus::files::write_atomic;

/// One recorded step.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    pub state: Vec<f32>,
    pub action: Vec<f32>,
    /// Base camera, wrist camera.
    pub images: [RgbImage; 2],
}

#[derive(Debug, Clone, PartialEq, Default)]
pub struct Episode {
    pub task: String,
    pub frames: Vec<Frame>,
}

/// What one stored frame adds to the statistics; `images` are its cameras' decoded RGB bytes.
fn push_frame_stats(stats: &mut Stats, frame: &StoredFrame, images: [&[u8]; 2]) {
    for (rgb, name) in images.iter().zip(image_features()) {
        stats.push_image(&name, rgb);
    }
    let f64s = |v: &[f32]| v.iter().map(|x| *x as f64).collect::<Vec<_>>();
    stats.push(layout::STATE, &f64s(&frame.state), false);
    stats.push(layout::ACTION, &f64s(&frame.action), false);
    stats.push("timestamp", &[frame.timestamp as f64], false);
    stats.push("frame_index", &[frame.frame_index as f64], false);
    stats.push("episode_index", &[frame.episode_index as f64], false);
    stats.push("index", &[frame.index as f64], false);
    stats.push("task_index", &[frame.task_index as f64], false);
}

/// Committed episode `i`'s statistics, from its frames.
fn episode_stats_from_frames(dataset: &Dataset, i: usize) -> Result<Stats> {
    let mut stats = Stats::default();
    for frame in dataset.load_episode(i)? {
        let images = [frame.images[0].decode()?, frame.images[1].decode()?];
        push_frame_stats(&mut stats, &frame, [&images[0].rgb, &images[1].rgb]);
    }
    Ok(stats)
}

/// The committed episodes' rows, each with its statistics (made from its frames where `meta/episodes` has
/// none, as in datasets written before they were kept), and, with `restat`, the dataset's statistics made
/// from the frames and merged episode by episode as `append` merges them (so they equal, bit for bit, what
/// an uninterrupted run of appends wrote).
fn committed_rows(dataset: &Dataset, restat: bool) -> Result<(Vec<EpisodeRow>, Stats)> {
    let mut rows = dataset.episodes().to_vec();
    let mut stats = Stats::default();
    for (i, row) in rows.iter_mut().enumerate() {
        if row.stats.is_none() || restat {
            let episode = episode_stats_from_frames(dataset, i)?;
            row.stats.get_or_insert_with(|| episode.to_json());
            stats.merge(&episode);
        }
    }
    Ok((rows, stats))
}

pub struct DatasetWriter {
    root: PathBuf,
    info: Info,
    episodes: Vec<EpisodeRow>,
    tasks: Vec<String>,
    stats: Stats,
}

impl DatasetWriter {
    /// Opens the dataset at `root` for appending, or creates it (recording at `fps`, images of `image_size`).
    /// What an append cut short left (see `commit`) is cleared first.
    pub fn create_or_append(root: &Path, fps: f64, image_size: (u32, u32)) -> Result<Self> {
        commit::finish_swap(root)?;
        if layout::info_path(root).exists() {
            let dataset = Dataset::open(root)?;
            let info = dataset.info().clone();
            if videos::video_cameras(&info).contains(&true) {
                // Our episodes go in as PNG images: a dataset keeps one storage per camera.
                bail!(
                    "{} stores its cameras as video; this writer appends image episodes only",
                    root.display()
                );
            }
            commit::clear_leftovers(root, info.total_episodes, |path| {
                dataset
                    .episodes()
                    .iter()
                    .any(|e| layout::data_file(root, e.data_chunk_index, e.data_file_index) == path)
            })?;
            if (info.fps - fps).abs() > 1e-9 || info.image_size()? != image_size {
                bail!(
                    "{} records at {} fps with {:?} images, not {fps} fps with {image_size:?}",
                    root.display(),
                    info.fps,
                    info.image_size()?
                );
            }
            // stats.json commits with info.json (`commit`), but a dataset written otherwise (by LeRobot,
            // or by this writer before the two were one commit) may disagree: it is only trusted when it
            // covers exactly the committed frames, else made again from them.
            let written = std::fs::read(layout::stats_path(root))
                .ok()
                .and_then(|bytes| serde_json::from_slice(&bytes).ok())
                .map(|json| Stats::from_json(&json));
            let trusted = written.filter(|s| s.frames() == Some(info.total_frames as u64));
            let (episodes, made) = committed_rows(&dataset, trusted.is_none())?;
            let stats = trusted.unwrap_or(made);
            return Ok(Self {
                root: root.to_path_buf(),
                episodes,
                tasks: dataset.tasks().to_vec(),
                info,
                stats,
            });
        }
        std::fs::create_dir_all(root).with_context(|| format!("creating {}", root.display()))?;
        commit::clear_leftovers(root, 0, |_| false)?;
        Ok(Self {
            root: root.to_path_buf(),
            info: Info::new(fps, image_size.0, image_size.1),
            episodes: Vec::new(),
            tasks: Vec::new(),
            stats: Stats::default(),
        })
    }

    pub fn info(&self) -> &Info {
        &self.info
    }

    /// Appends one episode; returns its index. Nothing of it is visible until this returns.
    pub fn append(&mut self, episode: &Episode) -> Result<usize> {
        if episode.frames.is_empty() {
            bail!("an episode needs at least one frame");
        }
        let (w, h) = self.info.image_size()?;
        let index = self.info.total_episodes;
        let mut tasks = self.tasks.clone();
        let task_index = match tasks.iter().position(|t| *t == episode.task) {
            Some(i) => i,
            None => {
                tasks.push(episode.task.clone());
                tasks.len() - 1
            }
        };
        let first = self.info.total_frames as i64;
        let mut stats = Stats::default();
        let mut stored = Vec::with_capacity(episode.frames.len());
        for (k, frame) in episode.frames.iter().enumerate() {
            if frame.state.len() != bus::layout::STATE_DIM
                || frame.action.len() != bus::layout::ACTION_DIM
            {
                bail!(
                    "frame {k}: state/action of {} and {} values",
                    frame.state.len(),
                    frame.action.len()
                );
            }
            if !frame
                .state
                .iter()
                .chain(&frame.action)
                .all(|v| v.is_finite())
            {
                bail!("frame {k}: a NaN or infinite value in the state or action");
            }
            for (image, name) in frame.images.iter().zip(image_features()) {
                if (image.width, image.height) != (w, h) {
                    bail!(
                        "frame {k}: {name} is {}x{}, the dataset's images are {w}x{h}",
                        image.width,
                        image.height
                    );
                }
            }
            let timestamp = (k as f64 / self.info.fps) as f32;
            let stored_frame = StoredFrame {
                state: frame.state.clone(),
                action: frame.action.clone(),
                images: [
                    StoredImage::Png(encode_png(&frame.images[0])?),
                    StoredImage::Png(encode_png(&frame.images[1])?),
                ],
                timestamp,
                frame_index: k as i64,
                episode_index: index as i64,
                index: first + k as i64,
                task_index: task_index as i64,
            };
            push_frame_stats(
                &mut stats,
                &stored_frame,
                [&frame.images[0].rgb, &frame.images[1].rgb],
            );
            stored.push(stored_frame);
        }
        let batch = tables::data_batch(&stored, bus::layout::STATE_DIM, bus::layout::ACTION_DIM)?;
        parquet_file::write_parquet(&layout::data_path(&self.root, index), &batch)?;

        let (chunk, file) = layout::data_location(index);
        let len = episode.frames.len() as i64;
        let mut episodes = self.episodes.clone();
        episodes.push(EpisodeRow {
            episode_index: index as i64,
            task: episode.task.clone(),
            length: len,
            data_chunk_index: chunk as i64,
            data_file_index: file as i64,
            dataset_from_index: first,
            dataset_to_index: first + len,
            videos: [None, None],
            stats: Some(stats.to_json()),
        });
        let mut all_stats = self.stats.clone();
        all_stats.merge(&stats);
        let mut info = self.info.clone();
        info.total_episodes = index + 1;
        info.total_frames = (first + len) as usize;
        info.total_tasks = tasks.len();
        info.splits
            .insert("train".into(), format!("0:{}", index + 1));
        // The new meta/ whole, then one swap: the commit point (`commit`).
        let staging = commit::stage(&self.root)?;
        write_atomic(
            &layout::stats_path(&staging),
            &serde_json::to_vec_pretty(&all_stats.to_json())?,
        )?;
        parquet_file::write_parquet(&layout::tasks_path(&staging), &tasks::tasks_batch(&tasks)?)?;
        parquet_file::write_parquet(
            &layout::episodes_path(&staging),
            &tables::episodes_batch(&episodes)?,
        )?;
        write_atomic(
            &layout::info_path(&staging),
            &serde_json::to_vec_pretty(&info)?,
        )?;
        commit::commit(&self.root)?;
        (self.episodes, self.stats, self.info, self.tasks) = (episodes, all_stats, info, tasks);
        Ok(index)
    }
}
