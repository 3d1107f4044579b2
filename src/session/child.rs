//! Child processes of a session: the stack's binaries beside this executable, always stopped: when
//! the parent returns early with an error (drop), and when it is killed before it can drop them (the kernel's
//! parent-death signal).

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
    /// into `log`, inside network namespace `netns` when given (`ip netns exec`, which execs the binary
    /// itself: the child is the binary, and dies with this process as any other).
    pub fn spawn(
        netns: Option<&str>,
        binary: &str,
        args: &[String],
        log: &std::path::Path,
    ) -> Result<Self> {
        let exe: PathBuf = std::env::current_exe().context("locating the stack executable")?;
        let path = exe.with_file_name(binary);
        anyhow::ensure!(
            path.is_file(),
            "{} is missing: build the workspace's binaries (cargo build --workspace --bins)",
            path.display()
        );
        let out =
            std::fs::File::create(log).with_context(|| format!("creating {}", log.display()))?;
        let mut command = match netns {
            Some(ns) => {
                let mut c = Command::new("ip");
                c.args(["netns", "exec", ns]).arg(&path);
                c
            }
            None => Command::new(&path),
        };
        let child = die_with_parent(command.args(args))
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
}

/// Makes the child get SIGTERM when this process dies, however it dies (a SIGTERM or SIGKILL to the launcher
/// alone, which runs no destructor), so no simulator, daemon or server outlives its session. Linux sends the
/// signal when the *thread* that started the child ends: every session starts its children from the main
/// thread.
fn die_with_parent(command: &mut Command) -> &mut Command {
    #[cfg(target_os = "linux")]
    {
        use std::os::unix::process::CommandExt;
        let parent = std::process::id() as libc::pid_t;
        // SAFETY: between fork and exec the closure calls only async-signal-safe functions (prctl, getppid)
        // and allocates nothing.
        unsafe {
            command.pre_exec(move || {
                if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
                // The parent may have died before the prctl: then nobody would send the signal.
                if libc::getppid() != parent {
                    return Err(std::io::Error::from_raw_os_error(libc::ESRCH));
                }
                Ok(())
            });
        }
    }
    command
}

impl ChildProcess {
    /// Asks it to stop (SIGTERM: the stack's processes finish their loop, a daemon holding the robot); a
    /// child still running when this is dropped is killed.
    pub fn terminate(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            // SAFETY: kill(2) on the pid of a child not yet reaped (try_wait said it runs), so not reused.
            unsafe {
                libc::kill(self.child.id() as libc::pid_t, libc::SIGTERM);
            }
        }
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
