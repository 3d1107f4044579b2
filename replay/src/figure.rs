//! Figures as rerun recordings, for what people would rather see than read (`stack compare`'s plots):
//! labelled points on a plane and groups of bars, each an entity of one `.rrd`, with a note saying what the
//! axes are. Everything is logged static: a figure has no timeline.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

pub struct Figure {
    stream: rerun::RecordingStream,
    path: PathBuf,
}

impl Figure {
    /// A new recording at `path`, application `name`.
    pub fn create(path: &Path, name: &'static str) -> Result<Self> {
        let stream = rerun::RecordingStreamBuilder::new(name)
            .save(path)
            .with_context(|| format!("creating {}", path.display()))?;
        // No wall-clock timeline: the same figures make the same file.
        stream.set_log_time_enabled(false);
        Ok(Self {
            stream,
            path: path.to_path_buf(),
        })
    }

    /// What the axes and entities mean, as a markdown note at `entity`.
    pub fn note(&self, entity: &str, markdown: &str) -> Result<()> {
        self.stream.log_static(
            entity,
            &rerun::TextDocument::from_markdown(markdown.to_string()),
        )?;
        Ok(())
    }

    /// One labelled point (x, y) at `entity`.
    pub fn point(&self, entity: &str, x: f64, y: f64, label: &str) -> Result<()> {
        self.stream.log_static(
            entity,
            &rerun::Points2D::new([(x as f32, y as f32)])
                .with_labels([label.to_string()])
                .with_radii([4.0]),
        )?;
        Ok(())
    }

    /// Bars at `entity`, in the order given.
    pub fn bars(&self, entity: &str, values: &[f64]) -> Result<()> {
        self.stream
            .log_static(entity, &rerun::BarChart::new(values.to_vec()))?;
        Ok(())
    }

    /// Writes the file out.
    pub fn finish(self) -> Result<PathBuf> {
        self.stream.flush_blocking()?;
        Ok(self.path)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_figure_verifies_with_the_rerun_cli_and_lists_its_entities() {
        let dir = tempfile::tempdir().unwrap();
        let figure = Figure::create(&dir.path().join("f.rrd"), "test").unwrap();
        figure
            .note("about", "x: latency (ms); y: success (%)")
            .unwrap();
        figure.point("success/cp1", 100.0, 98.0, "CP-1").unwrap();
        figure.bars("jerk/cp1", &[21.0, 28.0]).unwrap();
        let path = figure.finish().unwrap();
        let listing =
            crate::verify::rrd_with_rerun_cli(&path, &crate::verify::default_rerun()).unwrap();
        for entity in ["about", "success/cp1", "jerk/cp1"] {
            assert!(listing.contains(entity), "{entity} missing:\n{listing}");
        }
    }
}
