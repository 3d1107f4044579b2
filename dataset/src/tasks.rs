//! `meta/tasks.parquet` as LeRobot writes and reads it: a pandas DataFrame whose *index* is the task text and
//! whose one column is `task_index` (`lerobot.datasets.utils.write_tasks`: `tasks.to_parquet(path)`). In
//! parquet that is a `task_index` int64 column, a large-string column `__index_level_0__` holding the text,
//! and the schema's `pandas` metadata naming that column as the index: without it pandas gives a plain range
//! index, and LeRobot reads every frame's task as `0` (its `tasks.iloc[task_index].name`). Datasets written
//! before (a `task` column, no metadata) are still read.

use std::collections::HashMap;
use std::path::Path;
use std::sync::Arc;

use anyhow::{bail, Context, Result};
use arrow_array::cast::AsArray;
use arrow_array::{
    ArrayRef, GenericStringArray, Int64Array, LargeStringArray, OffsetSizeTrait, RecordBatch,
};
use arrow_schema::{DataType, Field, Schema};

use crate::columns::int_column;
use crate::parquet_file::read_parquet;

/// The column pandas stores an unnamed index in.
const INDEX_COLUMN: &str = "__index_level_0__";
/// The column our datasets of before held the text in.
const OLD_TASK_COLUMN: &str = "task";

/// The pandas metadata pyarrow writes for a DataFrame with an unnamed string index and an int64
/// `task_index` column (the same JSON, field for field, as `DataFrame.to_parquet` gives).
fn pandas_metadata() -> String {
    serde_json::json!({
        "index_columns": [INDEX_COLUMN],
        "column_indexes": [{"name": null, "field_name": null, "pandas_type": "unicode",
            "numpy_type": "object", "metadata": {"encoding": "UTF-8"}}],
        "columns": [
            {"name": "task_index", "field_name": "task_index", "pandas_type": "int64",
             "numpy_type": "int64", "metadata": null},
            {"name": null, "field_name": INDEX_COLUMN, "pandas_type": "unicode",
             "numpy_type": "object", "metadata": null},
        ],
        "attributes": {},
        "creator": {"library": "pyarrow", "version": "26.0.1"},
        "pandas_version": "2.2.3",
    })
    .to_string()
}

/// The tasks table: task k's text as the index of row k.
pub fn tasks_batch(tasks: &[String]) -> Result<RecordBatch> {
    let schema = Schema::new(vec![
        Field::new("task_index", DataType::Int64, true),
        Field::new(INDEX_COLUMN, DataType::LargeUtf8, true),
    ])
    .with_metadata(HashMap::from([("pandas".to_string(), pandas_metadata())]));
    let index: ArrayRef = Arc::new(Int64Array::from_iter_values(0..tasks.len() as i64));
    let names: ArrayRef = Arc::new(LargeStringArray::from_iter_values(tasks.iter()));
    Ok(RecordBatch::try_new(Arc::new(schema), vec![index, names])?)
}

/// The column that holds the task text: the pandas index the metadata names, else `__index_level_0__`, else
/// our old `task` column.
fn text_column(batch: &RecordBatch) -> Result<String> {
    let named = batch
        .schema()
        .metadata()
        .get("pandas")
        .and_then(|m| serde_json::from_str::<serde_json::Value>(m).ok())
        .and_then(|m| m["index_columns"][0].as_str().map(String::from));
    let candidates = named
        .into_iter()
        .chain([INDEX_COLUMN.to_string(), OLD_TASK_COLUMN.to_string()]);
    for name in candidates {
        if batch.column_by_name(&name).is_some() {
            return Ok(name);
        }
    }
    bail!("tasks.parquet has no task text (no pandas index column and no `task` column)")
}

/// Every value of string column `name`; a null is an error.
fn texts<O: OffsetSizeTrait>(column: &GenericStringArray<O>, name: &str) -> Result<Vec<String>> {
    column
        .iter()
        .enumerate()
        .map(|(i, v)| {
            v.map(String::from)
                .with_context(|| format!("task {i} in `{name}` is null"))
        })
        .collect()
}

/// The text of a string column, whichever width of offsets it was written with.
fn strings(column: &ArrayRef, name: &str) -> Result<Vec<String>> {
    if let Some(a) = column.as_string_opt::<i32>() {
        return texts(a, name);
    }
    if let Some(a) = column.as_string_opt::<i64>() {
        return texts(a, name);
    }
    bail!("`{name}` in tasks.parquet is not a string column")
}

/// Every task's text in task_index order.
pub fn read_tasks(path: &Path) -> Result<Vec<String>> {
    let mut rows: Vec<(i64, String)> = Vec::new();
    for batch in read_parquet(path)? {
        let name = text_column(&batch).with_context(|| path.display().to_string())?;
        let names = strings(batch.column_by_name(&name).expect("found above"), &name)?;
        let index = int_column(&batch, "task_index")?;
        rows.extend(index.into_iter().zip(names));
    }
    // LeRobot keeps the rows in the order tasks were first seen, which is task_index order; take any order
    // as long as every index from 0 appears once.
    rows.sort_by_key(|(i, _)| *i);
    for (k, (i, _)) in rows.iter().enumerate() {
        if *i != k as i64 {
            bail!(
                "{}: task_index {i} where {k} was expected (indices must be 0..n, each once)",
                path.display()
            );
        }
    }
    Ok(rows.into_iter().map(|(_, text)| text).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tasks_round_trip_with_the_text_as_the_pandas_index() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("tasks.parquet");
        let tasks = vec!["lift the cube".to_string(), "put it in the bin".to_string()];
        crate::parquet_file::write_parquet(&path, &tasks_batch(&tasks).unwrap()).unwrap();
        assert_eq!(read_tasks(&path).unwrap(), tasks);
        let file = std::fs::File::open(&path).unwrap();
        let reader =
            parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::try_new(file).unwrap();
        let pandas: serde_json::Value =
            serde_json::from_str(&reader.schema().metadata()["pandas"]).unwrap();
        assert_eq!(pandas["index_columns"][0], INDEX_COLUMN);
    }

    #[test]
    fn the_old_task_column_is_still_read_and_a_gap_in_the_indices_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("tasks.parquet");
        let old = |indices: Vec<i64>| {
            let n = indices.len();
            let index: ArrayRef = Arc::new(Int64Array::from(indices));
            let text: ArrayRef = Arc::new(arrow_array::StringArray::from_iter_values(
                (0..n).map(|i| format!("task {i}")),
            ));
            RecordBatch::try_from_iter(vec![("task_index", index), (OLD_TASK_COLUMN, text)])
                .unwrap()
        };
        crate::parquet_file::write_parquet(&path, &old(vec![0, 1])).unwrap();
        assert_eq!(read_tasks(&path).unwrap(), ["task 0", "task 1"]);
        crate::parquet_file::write_parquet(&path, &old(vec![0, 2])).unwrap();
        let err = read_tasks(&path).unwrap_err().to_string();
        assert!(err.contains("task_index 2 where 1 was expected"), "{err}");
    }
}
