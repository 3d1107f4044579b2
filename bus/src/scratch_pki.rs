//! A throwaway PKI for one test or one short-lived session: the stack's identities
//! ([`crate::pki::LOCAL_IDENTITIES`]) and any others asked for, in a fresh directory that goes when this is
//! dropped. Tests run under the secure default this way without touching the user's PKI.

use std::path::{Path, PathBuf};

use crate::pki::{Pki, PkiError, Role};
use crate::session::SessionConfig;

pub struct ScratchPki {
    pki: Pki,
    root: PathBuf,
}

impl ScratchPki {
    /// The stack's identities plus `extra` (e.g. a test's `observer` as a viewer).
    pub fn new(extra: &[(&str, Role)]) -> Result<Self, PkiError> {
        static COUNT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
        let root = std::env::temp_dir().join(format!(
            "tidybot-pki-{}-{}",
            std::process::id(),
            COUNT.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
        ));
        let pki = Pki::provision_local(&root.join("pki"), crate::keys::DEFAULT_ROBOT)?;
        for (name, role) in extra {
            pki.issue(name, *role)?;
        }
        Ok(Self { pki, root })
    }

    pub fn dir(&self) -> &Path {
        self.pki.dir()
    }

    /// `config`, authenticating with this PKI.
    pub fn session(&self, config: SessionConfig) -> SessionConfig {
        config.with_pki(self.dir())
    }
}

impl Drop for ScratchPki {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.root);
    }
}
