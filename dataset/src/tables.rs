//! Two of the dataset's parquet tables (frames, episodes) as arrow record batches, both ways (tasks: `tasks`).
//! Column types follow what LeRobot's Hugging Face `datasets` features become in arrow: fixed-size float32
//! lists for vectors, `struct<bytes: binary, path: string>` for images.

use std::path::Path;
use std::sync::Arc;

use anyhow::{bail, Context, Result};
use arrow_array::builder::{ListBuilder, StringBuilder};
use arrow_array::cast::AsArray;
use arrow_array::types::Float32Type;
use arrow_array::{
    Array, ArrayRef, BinaryArray, FixedSizeListArray, Float32Array, Int64Array, RecordBatch,
    StringArray, StructArray,
};
use arrow_schema::{DataType, Field, Fields, Schema};

use crate::columns::{column, int_column};
use crate::episode_stats::{self, EpisodeStats};
use crate::image::{RgbImage, StoredImage};
use crate::layout::{image_features, ACTION, STATE};
use crate::parquet_file::{read_parquet, read_parquet_rows, RowRange};
use crate::videos::{self, VideoSegment};

/// One frame as stored: vectors, both cameras' images, and its indices.
#[derive(Debug, Clone, PartialEq)]
pub struct StoredFrame {
    pub state: Vec<f32>,
    pub action: Vec<f32>,
    /// Base camera, wrist camera.
    pub images: [StoredImage; 2],
    pub timestamp: f32,
    pub frame_index: i64,
    pub episode_index: i64,
    pub index: i64,
    pub task_index: i64,
}

/// One row of `meta/episodes`.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeRow {
    pub episode_index: i64,
    pub task: String,
    pub length: i64,
    pub data_chunk_index: i64,
    pub data_file_index: i64,
    pub dataset_from_index: i64,
    pub dataset_to_index: i64,
    /// Where each camera's frames are in its video file (video features only).
    pub videos: [Option<VideoSegment>; 2],
    /// The episode's own statistics (`stats/...` columns; absent in datasets written before them).
    pub stats: Option<EpisodeStats>,
}

fn vector_type(n: usize) -> DataType {
    DataType::FixedSizeList(
        Arc::new(Field::new("item", DataType::Float32, true)),
        n as i32,
    )
}

fn image_fields() -> Fields {
    Fields::from(vec![
        Field::new("bytes", DataType::Binary, true),
        Field::new("path", DataType::Utf8, true),
    ])
}

pub fn data_schema(state_dim: usize, action_dim: usize) -> Schema {
    let mut fields = vec![Field::new(STATE, vector_type(state_dim), false)];
    for image in image_features() {
        fields.push(Field::new(image, DataType::Struct(image_fields()), false));
    }
    fields.push(Field::new(ACTION, vector_type(action_dim), false));
    fields.push(Field::new("timestamp", DataType::Float32, false));
    for index in ["frame_index", "episode_index", "index", "task_index"] {
        fields.push(Field::new(index, DataType::Int64, false));
    }
    Schema::new(fields)
}

fn vectors(rows: impl Iterator<Item = Vec<f32>>, n: usize) -> Result<ArrayRef> {
    let flat: Vec<f32> = rows
        .map(|r| {
            if r.len() == n {
                Ok(r)
            } else {
                bail!("a vector has {} values, expected {n}", r.len())
            }
        })
        .collect::<Result<Vec<_>>>()?
        .concat();
    let values = Arc::new(Float32Array::from(flat));
    let field = Arc::new(Field::new("item", DataType::Float32, true));
    Ok(Arc::new(FixedSizeListArray::try_new(
        field, n as i32, values, None,
    )?))
}

fn images(pngs: Vec<&[u8]>) -> Result<ArrayRef> {
    let n = pngs.len();
    let bytes: ArrayRef = Arc::new(BinaryArray::from_vec(pngs));
    let paths: ArrayRef = Arc::new(StringArray::from(vec![None::<&str>; n]));
    Ok(Arc::new(StructArray::try_new(
        image_fields(),
        vec![bytes, paths],
        None,
    )?))
}

/// Camera `slot`'s PNG bytes of every frame (a frame decoded from a video has none to write).
fn pngs(frames: &[StoredFrame], slot: usize) -> Result<Vec<&[u8]>> {
    frames
        .iter()
        .map(|f| match &f.images[slot] {
            StoredImage::Png(bytes) => Ok(bytes.as_slice()),
            StoredImage::Decoded(_) => {
                bail!("a frame decoded from a video cannot go into an image column")
            }
        })
        .collect()
}

pub fn data_batch(
    frames: &[StoredFrame],
    state_dim: usize,
    action_dim: usize,
) -> Result<RecordBatch> {
    let schema = Arc::new(data_schema(state_dim, action_dim));
    let ints = |f: fn(&StoredFrame) -> i64| -> ArrayRef {
        Arc::new(Int64Array::from_iter_values(frames.iter().map(f)))
    };
    let columns: Vec<ArrayRef> = vec![
        vectors(frames.iter().map(|f| f.state.clone()), state_dim)?,
        images(pngs(frames, 0)?)?,
        images(pngs(frames, 1)?)?,
        vectors(frames.iter().map(|f| f.action.clone()), action_dim)?,
        Arc::new(Float32Array::from_iter_values(
            frames.iter().map(|f| f.timestamp),
        )),
        ints(|f| f.frame_index),
        ints(|f| f.episode_index),
        ints(|f| f.index),
        ints(|f| f.task_index),
    ];
    Ok(RecordBatch::try_new(schema, columns)?)
}

/// A column of float32 vectors of one length: a fixed-size list, or a list whose rows all have that length
/// (what a fixed-size list column reads as without the writer's arrow schema).
fn vector_column(batch: &RecordBatch, name: &str) -> Result<Vec<Vec<f32>>> {
    let c = column(batch, name)?;
    let floats = |values: &ArrayRef| -> Result<Vec<f32>> {
        Ok(values
            .as_primitive_opt::<Float32Type>()
            .with_context(|| format!("column `{name}` does not hold float32"))?
            .values()
            .to_vec())
    };
    if let Some(list) = c.as_fixed_size_list_opt() {
        let n = list.value_length() as usize;
        if n == 0 {
            bail!("column `{name}` has rows of zero values");
        }
        return Ok(floats(list.values())?
            .chunks(n)
            .map(|c| c.to_vec())
            .collect());
    }
    let list = c
        .as_list_opt::<i32>()
        .with_context(|| format!("column `{name}` is not a list of vectors"))?;
    let rows: Vec<Vec<f32>> = (0..list.len())
        .map(|r| {
            if list.is_null(r) {
                bail!("column `{name}`: row {r} is null");
            }
            floats(&list.value(r))
        })
        .collect::<Result<_>>()?;
    match rows.first().map(Vec::len) {
        Some(0) => bail!("column `{name}` has rows of zero values"),
        Some(n) if rows.iter().any(|r| r.len() != n) => {
            bail!("column `{name}` has rows of different lengths")
        }
        _ => Ok(rows),
    }
}

fn image_column(batch: &RecordBatch, name: &str) -> Result<Vec<Vec<u8>>> {
    let s = column(batch, name)?
        .as_struct_opt()
        .with_context(|| format!("column `{name}` is not an image struct"))?;
    let bytes = s
        .column_by_name("bytes")
        .and_then(|b| b.as_binary_opt::<i32>())
        .with_context(|| format!("column `{name}` has no binary `bytes`"))?;
    Ok((0..bytes.len()).map(|i| bytes.value(i).to_vec()).collect())
}

/// Which cameras' images are in the data file (image features); the others are video features, whose
/// frames the reader decodes from their own files (`videos`): their images are left empty here.
pub type ImagesInTable = [bool; 2];

pub fn read_data(path: &Path, in_table: ImagesInTable) -> Result<Vec<StoredFrame>> {
    read_data_rows(path, None, in_table)
}

/// Camera `name`'s images of every row: PNG bytes from the table, or empty until decoded from a video.
fn camera_images(batch: &RecordBatch, name: &str, in_table: bool) -> Result<Vec<StoredImage>> {
    if !in_table {
        let empty = RgbImage {
            width: 0,
            height: 0,
            rgb: Vec::new(),
        };
        return Ok(vec![StoredImage::Decoded(empty); batch.num_rows()]);
    }
    Ok(image_column(batch, name)?
        .into_iter()
        .map(StoredImage::Png)
        .collect())
}

/// The frames in `rows` of a data file (all of them with `None`).
pub fn read_data_rows(
    path: &Path,
    rows: Option<RowRange>,
    in_table: ImagesInTable,
) -> Result<Vec<StoredFrame>> {
    let mut frames = Vec::new();
    for batch in read_parquet_rows(path, rows)? {
        let state = vector_column(&batch, STATE)?;
        let action = vector_column(&batch, ACTION)?;
        let [base, wrist] = image_features();
        let (base, wrist) = (
            camera_images(&batch, &base, in_table[0])?,
            camera_images(&batch, &wrist, in_table[1])?,
        );
        let timestamp = column(&batch, "timestamp")?
            .as_primitive_opt::<Float32Type>()
            .context("`timestamp` is not float32")?
            .values()
            .to_vec();
        let (fi, ei, ii, ti) = (
            int_column(&batch, "frame_index")?,
            int_column(&batch, "episode_index")?,
            int_column(&batch, "index")?,
            int_column(&batch, "task_index")?,
        );
        let rows = batch.num_rows();
        if [
            state.len(),
            action.len(),
            base.len(),
            wrist.len(),
            timestamp.len(),
        ]
        .iter()
        .any(|&n| n != rows)
        {
            bail!("{}: columns of different lengths", path.display());
        }
        for (r, ((state, action), (base, wrist))) in state
            .into_iter()
            .zip(action)
            .zip(base.into_iter().zip(wrist))
            .enumerate()
        {
            frames.push(StoredFrame {
                state,
                action,
                images: [base, wrist],
                timestamp: timestamp[r],
                frame_index: fi[r],
                episode_index: ei[r],
                index: ii[r],
                task_index: ti[r],
            });
        }
    }
    Ok(frames)
}

pub fn episodes_batch(rows: &[EpisodeRow]) -> Result<RecordBatch> {
    let mut tasks = ListBuilder::new(StringBuilder::new());
    for r in rows {
        tasks.values().append_value(&r.task);
        tasks.append(true);
    }
    let ints = |f: fn(&EpisodeRow) -> i64| -> ArrayRef {
        Arc::new(Int64Array::from_iter_values(rows.iter().map(f)))
    };
    let zeros = || -> ArrayRef { Arc::new(Int64Array::from(vec![0i64; rows.len()])) };
    let tasks: ArrayRef = Arc::new(tasks.finish());
    let mut columns: Vec<(String, ArrayRef)> = vec![
        ("episode_index", ints(|r| r.episode_index)),
        ("tasks", tasks),
        ("length", ints(|r| r.length)),
        ("data/chunk_index", ints(|r| r.data_chunk_index)),
        ("data/file_index", ints(|r| r.data_file_index)),
        ("dataset_from_index", ints(|r| r.dataset_from_index)),
        ("dataset_to_index", ints(|r| r.dataset_to_index)),
        ("meta/episodes/chunk_index", zeros()),
        ("meta/episodes/file_index", zeros()),
    ]
    .into_iter()
    .map(|(name, column)| (name.to_string(), column))
    .collect();
    let stats: Vec<Option<&EpisodeStats>> = rows.iter().map(|r| r.stats.as_ref()).collect();
    columns.extend(episode_stats::columns(&stats)?);
    Ok(RecordBatch::try_from_iter(columns)?)
}

pub fn read_episodes(path: &Path) -> Result<Vec<EpisodeRow>> {
    let mut rows = Vec::new();
    for batch in read_parquet(path)? {
        let segments = videos::read_segments(&batch)?;
        let stats = episode_stats::read(&batch)?;
        let tasks = column(&batch, "tasks")?
            .as_list_opt::<i32>()
            .context("`tasks` is not a list")?;
        let (ep, len, chunk, file, from, to) = (
            int_column(&batch, "episode_index")?,
            int_column(&batch, "length")?,
            int_column(&batch, "data/chunk_index")?,
            int_column(&batch, "data/file_index")?,
            int_column(&batch, "dataset_from_index")?,
            int_column(&batch, "dataset_to_index")?,
        );
        for r in 0..batch.num_rows() {
            let task = tasks.value(r);
            let task = task
                .as_string_opt::<i32>()
                .filter(|t| !t.is_empty())
                .map(|t| t.value(0).to_string())
                .context("an episode without a task")?;
            rows.push(EpisodeRow {
                episode_index: ep[r],
                task,
                length: len[r],
                data_chunk_index: chunk[r],
                data_file_index: file[r],
                dataset_from_index: from[r],
                dataset_to_index: to[r],
                videos: segments[r].clone(),
                stats: stats[r].clone(),
            });
        }
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_zero_width_vector_column_is_a_clear_error() {
        let values = Arc::new(Float32Array::from(Vec::<f32>::new()));
        let item = Arc::new(Field::new("item", DataType::Float32, false));
        let list = FixedSizeListArray::new(item, 0, values, None);
        let schema = Schema::new(vec![Field::new(STATE, list.data_type().clone(), false)]);
        let batch = RecordBatch::try_new(Arc::new(schema), vec![Arc::new(list)]).unwrap();
        let err = vector_column(&batch, STATE).unwrap_err().to_string();
        assert!(err.contains("zero values"), "{err}");
    }
}
