//! Opening a dataset: `meta/info.json` is the commit point, so rows of a last episode whose info.json never
//! got written are ignored, and everything the totals name must be there.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};

use crate::image::{RgbImage, StoredImage};
use crate::layout::{self, image_features, Info};
use crate::parquet_file;
use crate::tables::{self, EpisodeRow, StoredFrame};
use crate::tasks;
use crate::videos;

pub struct Dataset {
    root: PathBuf,
    info: Info,
    episodes: Vec<EpisodeRow>,
    tasks: Vec<String>,
}

impl Dataset {
    pub fn open(root: &Path) -> Result<Self> {
        let info_path = layout::info_path(root);
        let info: Info = serde_json::from_slice(&std::fs::read(&info_path).with_context(|| {
            format!(
                "{} is not a dataset: no {}",
                root.display(),
                info_path.display()
            )
        })?)
        .with_context(|| format!("{} does not parse", info_path.display()))?;
        if info.codebase_version != layout::CODEBASE_VERSION {
            bail!(
                "{}: codebase_version {} (this reader knows {})",
                root.display(),
                info.codebase_version,
                layout::CODEBASE_VERSION
            );
        }
        let (mut episodes, mut tasks) = (Vec::new(), Vec::new());
        if info.total_episodes > 0 {
            episodes = tables::read_episodes(&layout::episodes_path(root))?;
            tasks = tasks::read_tasks(&layout::tasks_path(root))?;
        }
        if episodes.len() < info.total_episodes {
            bail!(
                "{}: info.json counts {} episodes, meta/episodes has {}",
                root.display(),
                info.total_episodes,
                episodes.len()
            );
        }
        // Rows past the committed total belong to an append that did not finish.
        episodes.truncate(info.total_episodes);
        let mut next = 0i64;
        for (i, e) in episodes.iter().enumerate() {
            if e.episode_index != i as i64
                || e.dataset_from_index != next
                || e.dataset_to_index != next + e.length
            {
                bail!("{}: episode {i} has inconsistent indices", root.display());
            }
            next = e.dataset_to_index;
        }
        if next as usize != info.total_frames {
            bail!(
                "{}: episodes hold {next} frames, info.json says {}",
                root.display(),
                info.total_frames
            );
        }
        Ok(Self {
            root: root.to_path_buf(),
            info,
            episodes,
            tasks,
        })
    }

    pub fn root(&self) -> &Path {
        &self.root
    }
    pub fn info(&self) -> &Info {
        &self.info
    }
    pub fn episodes(&self) -> &[EpisodeRow] {
        &self.episodes
    }
    pub fn tasks(&self) -> &[String] {
        &self.tasks
    }
    pub fn num_frames(&self) -> usize {
        self.info.total_frames
    }

    /// Every frame of episode `i`, checked against its metadata row.
    pub fn load_episode(&self, i: usize) -> Result<Vec<StoredFrame>> {
        let row = self
            .episodes
            .get(i)
            .with_context(|| format!("no episode {i} (the dataset has {})", self.episodes.len()))?;
        let path = layout::data_file(&self.root, row.data_chunk_index, row.data_file_index);
        // A file may hold several episodes (LeRobot's writer fills one up to data_files_size_in_mb), one after
        // another in index order: this one's rows start where its first index is past the file's first.
        let file_start = self
            .episodes
            .iter()
            .filter(|e| {
                (e.data_chunk_index, e.data_file_index)
                    == (row.data_chunk_index, row.data_file_index)
            })
            .map(|e| e.dataset_from_index)
            .min()
            .unwrap_or(row.dataset_from_index);
        let rows = parquet_file::RowRange {
            skip: usize::try_from(row.dataset_from_index - file_start)
                .context("negative row offset")?,
            take: usize::try_from(row.length).context("negative episode length")?,
        };
        let in_table = videos::video_cameras(&self.info).map(|video| !video);
        let selected = tables::read_data_rows(&path, Some(rows), in_table);
        let mut frames: Vec<StoredFrame> = match selected {
            Ok(frames) if frames.iter().all(|f| f.episode_index == i as i64) => frames,
            // A file laid out otherwise (episodes interleaved, or rows the metadata does not account for):
            // read it whole and keep this episode's rows; the checks below still apply.
            _ => tables::read_data(&path, in_table)?
                .into_iter()
                .filter(|f| f.episode_index == i as i64)
                .collect(),
        };
        if frames.len() as i64 != row.length {
            bail!(
                "{}: {} frames, meta/episodes says {}",
                path.display(),
                frames.len(),
                row.length
            );
        }
        for (k, f) in frames.iter().enumerate() {
            if f.episode_index != i as i64
                || f.frame_index != k as i64
                || f.index != row.dataset_from_index + k as i64
            {
                bail!("{}: frame {k} has inconsistent indices", path.display());
            }
        }
        fill_video_images(&self.root, &self.info, row, &mut frames)?;
        Ok(frames)
    }
}

/// Fills `frames` (one episode, `row`) with the images of each video camera, decoded from its file at each
/// frame's timestamp.
fn fill_video_images(
    root: &Path,
    info: &Info,
    row: &EpisodeRow,
    frames: &mut [StoredFrame],
) -> Result<()> {
    let (width, height) = info.image_size()?;
    for (slot, is_video) in videos::video_cameras(info).into_iter().enumerate() {
        if !is_video {
            continue;
        }
        let key = &image_features()[slot];
        let segment = row.videos[slot].as_ref().with_context(|| {
            format!(
                "episode {}: meta/episodes has no video columns for {key}",
                row.episode_index
            )
        })?;
        let path = videos::video_file(root, info, key, segment)?;
        let decoded = video::decode_segment(
            &path,
            segment.from_timestamp,
            segment.to_timestamp + videos::TIMESTAMP_TOLERANCE_S,
            (width, height),
        )?;
        let mut next = 0;
        for frame in frames.iter_mut() {
            let at = segment.from_timestamp + frame.timestamp as f64;
            // Frames come in presentation order, as the episode's timestamps do.
            while next < decoded.len() && decoded[next].pts_s < at - videos::TIMESTAMP_TOLERANCE_S {
                next += 1;
            }
            let Some(shown) = decoded
                .get(next)
                .filter(|d| (d.pts_s - at).abs() <= videos::TIMESTAMP_TOLERANCE_S)
            else {
                bail!(
                    "{}: no frame at {at:.4} s (episode {} frame {})",
                    path.display(),
                    row.episode_index,
                    frame.frame_index
                );
            };
            frame.images[slot] = StoredImage::Decoded(RgbImage {
                width,
                height,
                rgb: shown.rgb.clone(),
            });
        }
    }
    Ok(())
}
