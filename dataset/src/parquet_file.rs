//! Parquet files of the dataset, whole or a range of their rows, as arrow record batches; a file is checked
//! before the reader trusts its footer, so a corrupt one is an error, never a panic.

use std::path::Path;

use anyhow::{bail, Context, Result};
use arrow_array::RecordBatch;
use parquet::arrow::arrow_reader::{
    ArrowReaderOptions, ParquetRecordBatchReaderBuilder, RowSelection, RowSelector,
};
use parquet::arrow::ArrowWriter;
use parquet::file::metadata::{KeyValue, ParquetMetaData};
use parquet::file::properties::WriterProperties;

/// Consecutive rows of a table file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RowRange {
    pub skip: usize,
    pub take: usize,
}

/// Writes `batch` as one parquet file; the schema's metadata (e.g. pandas' index description) also goes into
/// the file's key-value metadata, where pyarrow and pandas look for it.
pub fn write_parquet(path: &Path, batch: &RecordBatch) -> Result<()> {
    let metadata: Vec<KeyValue> = batch
        .schema()
        .metadata()
        .iter()
        .map(|(k, v)| KeyValue::new(k.clone(), v.clone()))
        .collect();
    let props = WriterProperties::builder()
        .set_key_value_metadata((!metadata.is_empty()).then_some(metadata))
        .build();
    let mut writer = ArrowWriter::try_new(Vec::new(), batch.schema(), Some(props))?;
    writer.write(batch)?;
    let bytes = writer.into_inner()?;
    Ok(bus::files::write_atomic(path, &bytes)?)
}

/// Every row of a parquet file as record batches.
pub(crate) fn read_parquet(path: &Path) -> Result<Vec<RecordBatch>> {
    read_parquet_rows(path, None)
}

/// Rows `skip..skip + take` of a file (all of them with `None`): the parquet reader skips the rest without
/// decoding what it can avoid, so one episode of a file holding many costs about that episode.
pub(crate) fn read_parquet_rows(path: &Path, rows: Option<RowRange>) -> Result<Vec<RecordBatch>> {
    let file = std::fs::File::open(path).with_context(|| format!("opening {}", path.display()))?;
    let file_len = file
        .metadata()
        .with_context(|| format!("reading the size of {}", path.display()))?
        .len();
    // The arrow schema a writer embeds (`ARROW:schema`, an IPC flatbuffer) is not decoded: a corrupt one
    // panics inside arrow-ipc (found by fuzzing), and the parquet schema says all this reader needs (a
    // fixed-size list then reads as a list, which `vector_column` takes too).
    let options = ArrowReaderOptions::new().with_skip_arrow_metadata(true);
    let mut builder = ParquetRecordBatchReaderBuilder::try_new_with_options(file, options)
        .with_context(|| format!("{} is not a readable parquet file", path.display()))?;
    check_column_chunks(builder.metadata(), file_len)
        .with_context(|| format!("{} has a corrupt footer", path.display()))?;
    if let Some(RowRange { skip, take }) = rows {
        let in_file = builder.metadata().file_metadata().num_rows().max(0) as usize;
        if skip + take > in_file {
            bail!(
                "{}: rows {skip}..{} asked of a file of {in_file}",
                path.display(),
                skip + take
            );
        }
        builder = builder.with_row_selection(RowSelection::from(vec![
            RowSelector::skip(skip),
            RowSelector::select(take),
        ]));
    }
    // The batches carry the file's schema metadata too (pandas' index description, for one).
    let schema = builder.schema().clone();
    let batches = builder
        .build()?
        .collect::<Result<Vec<_>, _>>()
        .with_context(|| format!("reading {}", path.display()))?;
    batches
        .into_iter()
        .map(|b| Ok(b.with_schema(schema.clone())?))
        .collect()
}

/// Every column chunk the footer names must lie inside the file. The parquet reader asserts that a chunk's
/// start and length are not negative (a panic, found by fuzz/fuzz_targets/dataset_open.rs on an episodes
/// table) and reads whatever else the footer says, so the footer is checked first.
fn check_column_chunks(metadata: &ParquetMetaData, file_len: u64) -> Result<()> {
    for (g, group) in metadata.row_groups().iter().enumerate() {
        for (c, chunk) in group.columns().iter().enumerate() {
            let start = chunk
                .dictionary_page_offset()
                .unwrap_or(chunk.data_page_offset());
            let len = chunk.compressed_size();
            let end = start.checked_add(len);
            if start < 0 || len < 0 || end.is_none_or(|end| end as u64 > file_len) {
                bail!(
                    "row group {g} column {c} ({}) names bytes {start} + {len} of a {file_len}-byte file",
                    chunk.column_path()
                );
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use arrow_array::Int64Array;
    use arrow_schema::{DataType, Field, Schema};

    use super::*;
    use crate::columns::int_column;

    #[test]
    fn a_row_range_reads_those_rows_across_row_groups_and_refuses_rows_past_the_end() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.parquet");
        let schema = Arc::new(Schema::new(vec![Field::new(
            "index",
            DataType::Int64,
            false,
        )]));
        let batch = RecordBatch::try_new(
            schema.clone(),
            vec![Arc::new(Int64Array::from_iter_values(0..100))],
        )
        .unwrap();
        let props = WriterProperties::builder()
            .set_max_row_group_row_count(Some(16))
            .build();
        let mut writer =
            ArrowWriter::try_new(std::fs::File::create(&path).unwrap(), schema, Some(props))
                .unwrap();
        writer.write(&batch).unwrap();
        writer.close().unwrap();
        let read = |skip, take| -> Vec<i64> {
            read_parquet_rows(&path, Some(RowRange { skip, take }))
                .unwrap()
                .iter()
                .flat_map(|b| int_column(b, "index").unwrap())
                .collect()
        };
        assert_eq!(read(37, 20), (37..57).collect::<Vec<_>>());
        assert_eq!(read(0, 100), (0..100).collect::<Vec<_>>());
        assert_eq!(read(99, 1), vec![99]);
        assert!(read_parquet_rows(&path, Some(RowRange { skip: 90, take: 11 })).is_err());
    }

    #[test]
    fn a_footer_naming_a_negative_column_start_is_an_error_not_a_panic() {
        // The input fuzz/fuzz_targets/dataset_open.rs crashed the reader with (an episodes table whose footer
        // gives a column chunk a negative offset); it is in the seed corpus too.
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("file-000.parquet");
        std::fs::write(
            &path,
            include_bytes!("testdata/negative_column_start.parquet"),
        )
        .unwrap();
        let err = format!("{:#}", read_parquet(&path).unwrap_err());
        assert!(
            err.contains("corrupt footer") && err.contains("bytes -"),
            "{err}"
        );
    }
}
