//! The comparison's plots, as a rerun recording beside the report (`REPORT.rrd`, open it with `rerun`):
//! each method's success against its latency, and on the wall clock its tool-path jerk at chunk switches
//! beside the jerk within chunks.

use std::path::{Path, PathBuf};

use anyhow::Result;
use replay::figure::Figure;

use super::{name, Method};
use crate::eval::EvalSummary;

/// Writes the plots of `rows` to `path`.
pub(super) fn write(path: &Path, rows: &[(Method, EvalSummary)]) -> Result<PathBuf> {
    let figure = Figure::create(path, "tidybot_compare")?;
    let wall_clock = rows.iter().any(|(_, s)| s.wall_clock.is_some());
    let latency = if wall_clock {
        "observation-to-action latency p50 (ms: camera stamp to the chunk's first row played)"
    } else {
        "inference per chunk p50 (ms)"
    };
    figure.note(
        "about",
        &format!(
            "# {}\n\n`success_vs_latency/<method>`: x = {latency}, y = success (%).\n\n\
             `tool_jerk/<method>` (wall clock): mean |third difference| of the commanded tool path (mm), \
             at chunk switches (first bar) and within chunks (second).",
            path.file_stem().and_then(|s| s.to_str()).unwrap_or("comparison")
        ),
    )?;
    for (method, summary) in rows {
        let timing = summary.wall_clock.as_ref();
        let x = match timing.and_then(|w| w.obs_to_action_ms) {
            Some(p) => Some(p.p50),
            None => summary.latency_ms.map(|l| l.p50),
        };
        if let Some(x) = x {
            figure.point(
                &format!("success_vs_latency/{}", name(method.sampler)),
                x,
                100.0 * summary.success_rate,
                method.label,
            )?;
        }
        if let Some(jerk) = timing.and_then(|w| w.tool_jerk_mm) {
            figure.bars(
                &format!("tool_jerk/{}", name(method.sampler)),
                &[jerk.at_switches, jerk.within_chunks],
            )?;
        }
    }
    figure.finish()
}
