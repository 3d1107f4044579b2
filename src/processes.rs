//! Child processes of a session: started from this same executable (or its siblings) and always stopped, even
//! when the parent returns early with an error.

use std::path::PathBuf;
use std::process::{Child, Command, Stdio};

use anyhow::{Context, Result};

/// A running child that is killed and reaped when dropped.
pub struct ChildProcess {
    name: String,
    child: Child,
}

impl ChildProcess {
    /// Runs the workspace binary `binary` (built next to this executable) with `args`, its stdout and stderr
    /// into `log`.
    pub fn spawn_sibling(binary: &str, args: &[String], log: &std::path::Path) -> Result<Self> {
        let exe: PathBuf = std::env::current_exe().context("locating the stack executable")?;
        let path = exe.with_file_name(binary);
        anyhow::ensure!(
            path.is_file(),
            "{} is missing: build the workspace's binaries (cargo build --workspace --bins)",
            path.display()
        );
        let out =
            std::fs::File::create(log).with_context(|| format!("creating {}", log.display()))?;
        let child = Command::new(&path)
            .args(args)
            .stdin(Stdio::null())
            .stdout(out.try_clone()?)
            .stderr(out)
            .spawn()
            .with_context(|| format!("starting {}", path.display()))?;
        Ok(Self {
            name: binary.to_string(),
            child,
        })
    }

    /// Runs this executable again with `args` (a node of the session).
    pub fn spawn_self(name: &str, args: &[String]) -> Result<Self> {
        let exe: PathBuf = std::env::current_exe().context("locating the stack executable")?;
        let child = Command::new(&exe)
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .spawn()
            .with_context(|| format!("starting {name} ({})", exe.display()))?;
        Ok(Self {
            name: name.to_string(),
            child,
        })
    }
}

impl ChildProcess {
    pub fn name(&self) -> &str {
        &self.name
    }

    /// How it ended, if it has.
    pub fn exited(&mut self) -> Option<std::process::ExitStatus> {
        self.child.try_wait().ok().flatten()
    }
}

impl Drop for ChildProcess {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            tracing::debug!("stopping {}", self.name);
            let _ = self.child.kill();
        }
        let _ = self.child.wait();
    }
}
