//! How the processes a launcher starts (`stack eval`, `stack demo`, `stack compare`) authenticate: with the
//! PKI the user names (`--pki`, `TIDYBOT_PKI`), else with a short-lived one the launcher makes in its own
//! output directory, so a session never depends on, or writes to, the user's default PKI. Plain TCP only
//! with `--insecure`. `stack up` starts what a user would start by hand, so it names a PKI only when told.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use bus::pki::Pki;
use bus::SessionConfig;
use clap::Args;

#[derive(Args, Debug, Clone, Default)]
pub struct LaunchSecurityArgs {
    /// The PKI every process authenticates with (default: a new one in OUT/pki, made on first use).
    #[arg(long, value_name = "DIR", env = "TIDYBOT_PKI")]
    pub pki: Option<PathBuf>,
    /// Plain TCP on loopback, no authentication (tests of the bus's own mechanics; never on a robot).
    #[arg(long, env = "TIDYBOT_INSECURE")]
    pub insecure: bool,
}

/// What every process of one session is told.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum LaunchSecurity {
    Pki(PathBuf),
    Insecure,
    /// Nothing: each process uses its own default PKI, as when started by hand (`stack up`).
    ProcessDefault,
}

impl LaunchSecurity {
    /// The security of processes a user could have started by hand: the PKI named (each process opens
    /// it), plain TCP, or else each process's own default.
    pub fn as_named(pki: Option<&Path>, insecure: bool) -> Self {
        match (pki, insecure) {
            (_, true) => Self::Insecure,
            (Some(dir), false) => Self::Pki(dir.to_path_buf()),
            (None, false) => Self::ProcessDefault,
        }
    }

    /// The session's security; makes `out/pki` where no PKI is named.
    pub fn for_session(args: &LaunchSecurityArgs, out: &Path) -> Result<Self> {
        if args.insecure {
            return Ok(Self::Insecure);
        }
        let pki = match &args.pki {
            Some(dir) => Pki::open(dir)
                .map_err(|e| anyhow::anyhow!("{e} (`stack pki init --dir {}`)", dir.display()))?,
            None => {
                let dir = out.join("pki");
                Pki::provision_local(&dir, bus::keys::DEFAULT_ROBOT)
                    .with_context(|| format!("making the session's PKI in {}", dir.display()))?
            }
        };
        Ok(Self::Pki(pki.dir().to_path_buf()))
    }

    /// The flags that tell a child process the same.
    pub fn child_args(&self) -> Vec<String> {
        match self {
            Self::Pki(dir) => vec!["--pki".into(), dir.display().to_string()],
            Self::Insecure => vec!["--insecure".into()],
            Self::ProcessDefault => Vec::new(),
        }
    }

    /// `config` with this security (the launcher's own sessions).
    pub fn apply(&self, config: SessionConfig) -> SessionConfig {
        match self {
            Self::Pki(dir) => config.with_pki(dir),
            Self::Insecure => config.insecure(),
            Self::ProcessDefault => config,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_session_without_a_named_pki_makes_its_own_and_reuses_it() {
        let out = tempfile::tempdir().unwrap();
        let first =
            LaunchSecurity::for_session(&LaunchSecurityArgs::default(), out.path()).unwrap();
        assert_eq!(first, LaunchSecurity::Pki(out.path().join("pki")));
        let ca = std::fs::read(out.path().join("pki/ca.pem")).unwrap();
        LaunchSecurity::for_session(&LaunchSecurityArgs::default(), out.path()).unwrap();
        assert_eq!(std::fs::read(out.path().join("pki/ca.pem")).unwrap(), ca);
        let named = LaunchSecurityArgs {
            pki: Some(out.path().join("missing")),
            insecure: false,
        };
        let err = LaunchSecurity::for_session(&named, out.path()).unwrap_err();
        assert!(err.to_string().contains("stack pki init"), "{err}");
    }
}
