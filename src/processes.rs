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

impl Drop for ChildProcess {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            tracing::debug!("stopping {}", self.name);
            let _ = self.child.kill();
        }
        let _ = self.child.wait();
    }
}
