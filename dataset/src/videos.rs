//! Video features: LeRobot's default way to store cameras (`dtype: "video"`), one mp4 file per camera holding
//! one or more episodes one after another; `meta/episodes` says which file and from which to which second
//! each episode's frames are. The reader decodes an episode's stretch (the `video` crate, GStreamer) and
//! gives each frame the image shown at its timestamp.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use arrow_array::RecordBatch;

use crate::columns::{float_column, int_column};
use crate::layout::{image_features, Info};

/// How far a decoded frame's presentation time may be from the frame's timestamp (seconds): LeRobot's own
/// reader allows 1e-4; mp4 timescales round stamps by a little more.
pub const TIMESTAMP_TOLERANCE_S: f64 = 1e-3;

/// Where one episode's frames of one camera are.
#[derive(Debug, Clone, PartialEq)]
pub struct VideoSegment {
    pub chunk_index: i64,
    pub file_index: i64,
    pub from_timestamp: f64,
    pub to_timestamp: f64,
}

/// Each row's video segments, for the cameras `meta/episodes` has video columns for.
pub fn read_segments(batch: &RecordBatch) -> Result<Vec<[Option<VideoSegment>; 2]>> {
    let mut rows = vec![[None, None]; batch.num_rows()];
    for (slot, key) in image_features().iter().enumerate() {
        let prefix = format!("videos/{key}");
        if batch
            .column_by_name(&format!("{prefix}/chunk_index"))
            .is_none()
        {
            continue;
        }
        let chunk = int_column(batch, &format!("{prefix}/chunk_index"))?;
        let file = int_column(batch, &format!("{prefix}/file_index"))?;
        let from = float_column(batch, &format!("{prefix}/from_timestamp"))?;
        let to = float_column(batch, &format!("{prefix}/to_timestamp"))?;
        for (r, row) in rows.iter_mut().enumerate() {
            row[slot] = Some(VideoSegment {
                chunk_index: chunk[r],
                file_index: file[r],
                from_timestamp: from[r],
                to_timestamp: to[r],
            });
        }
    }
    Ok(rows)
}

/// Whether each camera is a video feature of `info`.
pub fn video_cameras(info: &Info) -> [bool; 2] {
    image_features().map(|key| info.features.get(&key).is_some_and(|f| f.dtype == "video"))
}

/// The file `info.video_path` names for camera `key` and `segment` (LeRobot's template, e.g.
/// `videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4`).
pub fn video_file(root: &Path, info: &Info, key: &str, segment: &VideoSegment) -> Result<PathBuf> {
    let template = info
        .video_path
        .as_deref()
        .context("info.json has video features but no video_path")?;
    let relative = template
        .replace("{video_key}", key)
        .replace("{chunk_index:03d}", &format!("{:03}", segment.chunk_index))
        .replace("{file_index:03d}", &format!("{:03}", segment.file_index));
    if relative.contains('{')
        || relative.split('/').any(|part| part == "..")
        || Path::new(&relative).is_absolute()
    {
        bail!("video_path `{template}` is not a template this reader fills");
    }
    Ok(root.join(relative))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn info_with(video_path: Option<&str>) -> Info {
        let mut info = Info::new(10.0, 84, 84);
        info.video_path = video_path.map(String::from);
        info
    }

    #[test]
    fn lerobots_video_path_template_is_filled_and_nothing_leaves_the_dataset() {
        let segment = VideoSegment {
            chunk_index: 1,
            file_index: 23,
            from_timestamp: 0.0,
            to_timestamp: 1.0,
        };
        let root = Path::new("/data/d");
        let lerobot = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4";
        assert_eq!(
            video_file(
                root,
                &info_with(Some(lerobot)),
                "observation.images.base",
                &segment
            )
            .unwrap(),
            root.join("videos/observation.images.base/chunk-001/file-023.mp4")
        );
        for bad in [
            Some("../{video_key}/{chunk_index:03d}-{file_index:03d}.mp4"),
            Some("/etc/{video_key}"),
            Some("videos/{video_key}/{episode_index}.mp4"),
            None,
        ] {
            assert!(
                video_file(root, &info_with(bad), "observation.images.base", &segment).is_err(),
                "{bad:?}"
            );
        }
    }

    #[test]
    fn only_video_features_are_decoded_from_files() {
        let mut info = info_with(None);
        assert_eq!(video_cameras(&info), [false, false]);
        let wrist = image_features()[1].clone();
        info.features.get_mut(&wrist).unwrap().dtype = "video".into();
        assert_eq!(video_cameras(&info), [false, true]);
    }
}
