//! Reading named columns of an arrow record batch, with errors that name the column.

use anyhow::{bail, Context, Result};
use arrow_array::cast::AsArray;
use arrow_array::types::{Float32Type, Float64Type, Int64Type};
use arrow_array::{ArrayRef, RecordBatch};

pub(crate) fn column<'a>(batch: &'a RecordBatch, name: &str) -> Result<&'a ArrayRef> {
    batch
        .column_by_name(name)
        .with_context(|| format!("column `{name}` is missing"))
}

pub(crate) fn int_column(batch: &RecordBatch, name: &str) -> Result<Vec<i64>> {
    let array = column(batch, name)?
        .as_primitive_opt::<Int64Type>()
        .with_context(|| format!("column `{name}` is not int64"))?;
    Ok(array.values().to_vec())
}

/// A float64 column, or a float32 one widened.
pub(crate) fn float_column(batch: &RecordBatch, name: &str) -> Result<Vec<f64>> {
    let c = column(batch, name)?;
    if let Some(a) = c.as_primitive_opt::<Float64Type>() {
        return Ok(a.values().to_vec());
    }
    if let Some(a) = c.as_primitive_opt::<Float32Type>() {
        return Ok(a.values().iter().map(|v| *v as f64).collect());
    }
    bail!("column `{name}` is not float")
}
