//! Each episode's statistics as columns of `meta/episodes` (`stats/<feature>/<min|max|mean|std|count>`), as
//! LeRobot writes them: its dataset tools (deleting, splitting, merging episodes) make the new
//! `stats.json` from the kept episodes' columns, so without them a dataset of ours came out of
//! `delete_episodes` with empty statistics.

use std::collections::BTreeMap;
use std::sync::Arc;

use anyhow::{Context, Result};
use arrow_array::{ArrayRef, RecordBatch};
use arrow_schema::{DataType, Field, Schema};

use crate::stats::FeatureStats;

/// One episode's statistics, feature by feature (what stats.json holds for the whole dataset).
pub type EpisodeStats = BTreeMap<String, FeatureStats>;

const PREFIX: &str = "stats/";
const VALUES: [&str; 4] = ["min", "max", "mean", "std"];

fn list_of(inner: DataType) -> DataType {
    DataType::List(Arc::new(Field::new("item", inner, true)))
}

/// The columns of every row's statistics (none unless every row has them: a parquet file has one schema).
pub fn columns(rows: &[Option<&EpisodeStats>]) -> Result<Vec<(String, ArrayRef)>> {
    let Some(all) = rows.iter().copied().collect::<Option<Vec<_>>>() else {
        return Ok(Vec::new());
    };
    let Some(first) = all.first() else {
        return Ok(Vec::new());
    };
    let mut fields = Vec::new();
    for (feature, stats) in first.iter() {
        // Images' statistics are per channel, shaped [3, 1, 1].
        let image = matches!(&stats.mean, serde_json::Value::Array(a) if a.first().is_some_and(|x| x.is_array()));
        let values = if image {
            list_of(list_of(list_of(DataType::Float64)))
        } else {
            list_of(DataType::Float64)
        };
        for stat in VALUES {
            fields.push(Field::new(
                format!("{PREFIX}{feature}/{stat}"),
                values.clone(),
                true,
            ));
        }
        fields.push(Field::new(
            format!("{PREFIX}{feature}/count"),
            list_of(DataType::Int64),
            true,
        ));
    }
    let json_rows: Vec<serde_json::Map<String, serde_json::Value>> = all
        .iter()
        .map(|stats| {
            let mut row = serde_json::Map::new();
            for (feature, s) in stats.iter() {
                for (stat, value) in VALUES.iter().zip([&s.min, &s.max, &s.mean, &s.std]) {
                    row.insert(format!("{PREFIX}{feature}/{stat}"), value.clone());
                }
                row.insert(
                    format!("{PREFIX}{feature}/count"),
                    serde_json::json!(s.count),
                );
            }
            row
        })
        .collect();
    let schema = Arc::new(Schema::new(fields));
    let mut decoder = arrow_json::ReaderBuilder::new(schema.clone()).build_decoder()?;
    decoder.serialize(&json_rows)?;
    let batch = decoder.flush()?.context("statistics of no episodes")?;
    Ok(schema
        .fields()
        .iter()
        .map(|f| f.name().clone())
        .zip(batch.columns().iter().cloned())
        .collect())
}

/// Each row's statistics, if `meta/episodes` has them (LeRobot's extra ones, such as quantiles, are left
/// out: this stack neither computes nor needs them).
pub fn read(batch: &RecordBatch) -> Result<Vec<Option<EpisodeStats>>> {
    let indices: Vec<usize> = batch
        .schema()
        .fields()
        .iter()
        .enumerate()
        .filter(|(_, f)| f.name().starts_with(PREFIX))
        .map(|(i, _)| i)
        .collect();
    if indices.is_empty() {
        return Ok(vec![None; batch.num_rows()]);
    }
    let projected = batch.project(&indices)?;
    let mut writer = arrow_json::ArrayWriter::new(Vec::new());
    writer.write_batches(&[&projected])?;
    writer.finish()?;
    let rows: Vec<serde_json::Map<String, serde_json::Value>> =
        serde_json::from_slice(&writer.into_inner())?;
    rows.into_iter()
        .map(|row| {
            let mut by_feature: BTreeMap<String, serde_json::Map<String, serde_json::Value>> =
                BTreeMap::new();
            for (key, value) in row {
                if let Some((feature, stat)) = key[PREFIX.len()..].rsplit_once('/') {
                    by_feature
                        .entry(feature.to_string())
                        .or_default()
                        .insert(stat.to_string(), value);
                }
            }
            let stats = by_feature
                .into_iter()
                .map(|(feature, stats)| {
                    let parsed: FeatureStats =
                        serde_json::from_value(serde_json::Value::Object(stats))
                            .with_context(|| format!("meta/episodes: statistics of `{feature}`"))?;
                    Ok((feature, parsed))
                })
                .collect::<Result<EpisodeStats>>()?;
            Ok(Some(stats))
        })
        .collect()
}
