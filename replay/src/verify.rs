//! Checking a dataset: with our reader (every episode loads, indices line up) and independently with pyarrow
//! against the LeRobot v3 layout (the script in `tests/python/check_lerobot.py`, embedded here).

use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{bail, Context, Result};

use dataset::Dataset;

const PYARROW_CHECK: &str = include_str!("../tests/python/check_lerobot.py");

/// Opens the dataset and loads every episode and image; returns (episodes, frames).
pub fn with_our_reader(root: &Path) -> Result<(usize, usize)> {
    let dataset = Dataset::open(root)?;
    let (w, h) = dataset.info().image_size()?;
    let mut frames = 0;
    for i in 0..dataset.episodes().len() {
        for f in dataset.load_episode(i)? {
            for stored in &f.images {
                let image = stored.decode()?;
                if (image.width, image.height) != (w, h) {
                    bail!(
                        "episode {i}: a {}x{} image in a {w}x{h} dataset",
                        image.width,
                        image.height
                    );
                }
            }
            frames += 1;
        }
    }
    Ok((dataset.episodes().len(), frames))
}

/// The Python with the test checkers (pyarrow, rosbags, eclipse-zenoh): `TIDYBOT_PYTHON`, else the
/// repository's `.venv` (made by `scripts/setup-python.sh`), else `python3`.
pub fn default_python() -> PathBuf {
    if let Ok(p) = std::env::var("TIDYBOT_PYTHON") {
        return p.into();
    }
    let venv = Path::new(env!("CARGO_MANIFEST_DIR")).join("../.venv/bin/python");
    if venv.exists() {
        venv
    } else {
        "python3".into()
    }
}

/// Runs the independent pyarrow check; its JSON report on success.
pub fn with_pyarrow(root: &Path, python: &Path) -> Result<serde_json::Value> {
    PyarrowChecker::start(python)?.check(root)
}

/// The pyarrow check as one process that takes dataset after dataset (a Python start and pyarrow's import
/// cost more than a check); its errors go to this process's stderr.
pub struct PyarrowChecker {
    child: std::process::Child,
    to: std::process::ChildStdin,
    from: std::io::BufReader<std::process::ChildStdout>,
}

impl PyarrowChecker {
    pub fn start(python: &Path) -> Result<Self> {
        use std::process::Stdio;
        let mut child = Command::new(python)
            .arg("-c")
            .arg(PYARROW_CHECK)
            .arg("--stdin")
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .spawn()
            .with_context(|| format!("running {}", python.display()))?;
        let to = child.stdin.take().context("the checker's stdin")?;
        let from = std::io::BufReader::new(child.stdout.take().context("the checker's stdout")?);
        Ok(Self { child, to, from })
    }

    /// Checks one dataset; its JSON report on success.
    pub fn check(&mut self, root: &Path) -> Result<serde_json::Value> {
        use std::io::{BufRead, Write};
        writeln!(self.to, "{}", root.display()).context("the pyarrow checker has gone")?;
        self.to.flush()?;
        let mut report = None;
        loop {
            let mut line = String::new();
            if self.from.read_line(&mut line)? == 0 {
                bail!(
                    "the pyarrow checker ended while checking {}",
                    root.display()
                );
            }
            match line.trim_end() {
                "END" => break,
                text => {
                    report = serde_json::from_str::<serde_json::Value>(text)
                        .ok()
                        .or(report)
                }
            }
        }
        let report = report.context("the pyarrow check printed no report")?;
        if report["ok"] != true {
            bail!("pyarrow check of {} failed: {report}", root.display());
        }
        Ok(report)
    }
}

impl Drop for PyarrowChecker {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// The rerun CLI of the same version as our SDK (PyPI `rerun-sdk`, installed beside the checker Python).
pub fn default_rerun() -> PathBuf {
    let python = default_python();
    match python.parent() {
        Some(dir) if dir.join("rerun").exists() => dir.join("rerun"),
        _ => "rerun".into(),
    }
}

/// Checks an `.rrd` with the official CLI (`rerun rrd verify`, which must count one verified file) and returns
/// what `rerun rrd print -v` (entities and components) and `rerun rrd stats` (timelines, as "indexes") list.
pub fn rrd_with_rerun_cli(path: &Path, rerun: &Path) -> Result<String> {
    let run = |args: &[&str]| -> Result<String> {
        let output = Command::new(rerun)
            .env("CI", "1")
            .args(args)
            .arg(path)
            .output()
            .with_context(|| format!("running {}", rerun.display()))?;
        let text = format!(
            "{}{}",
            String::from_utf8_lossy(&output.stdout),
            String::from_utf8_lossy(&output.stderr)
        );
        if !output.status.success() {
            bail!("rerun {} {} failed: {text}", args.join(" "), path.display());
        }
        Ok(text)
    };
    let verified = run(&["rrd", "verify"])?;
    // An empty or garbage file also exits 0, with "0 files verified": read the count.
    if !verified.contains("1 file verified") {
        bail!("rerun rrd verify {}: {verified}", path.display());
    }
    Ok(run(&["rrd", "print", "-v"])? + &run(&["rrd", "stats"])?)
}
