//! The e-stop's latch on disk (`--estop-file`): a whole-robot restart (power cut, every daemon and the
//! operator station gone at once) leaves no peer to ask, so a daemon given a record reads it when it starts
//! and writes every engage and reset to it. The writes happen on a thread of their own
//! ([`RecordWriter`]): a control loop that brakes for an e-stop must not first wait for a disk.

use std::path::{Path, PathBuf};
use std::sync::mpsc;

use bus::msg::tidybot_msgs::EStop;

/// One daemon's record of the e-stop: a small JSON file, `{"engaged": false}` or the engaging message.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct EStopRecord {
    path: PathBuf,
}

impl EStopRecord {
    pub fn new(path: impl Into<PathBuf>) -> Self {
        Self { path: path.into() }
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// What the record says: the engaging message while engaged, None when reset or never written. A record
    /// that cannot be read or parsed counts as engaged (the safe side): an operator's reset rewrites it.
    pub fn load(&self) -> Option<EStop> {
        let bytes = match std::fs::read(&self.path) {
            Ok(bytes) => bytes,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return None,
            Err(e) => return Some(unreadable(&self.path, &e.to_string())),
        };
        match serde_json::from_slice::<EStop>(&bytes) {
            Ok(state) => state.engaged.then_some(state),
            Err(e) => Some(unreadable(&self.path, &e.to_string())),
        }
    }

    /// Writes `engaged` (None: reset) whole or not at all (`bus::files::write_atomic`), so a crash leaves the
    /// old record or the new one.
    pub fn store(&self, engaged: Option<&EStop>) -> std::io::Result<()> {
        let state = engaged.cloned().unwrap_or_default();
        let bytes = serde_json::to_vec_pretty(&state).map_err(std::io::Error::other)?;
        bus::files::write_atomic(&self.path, &bytes)
    }
}

/// Writes a record's new states in the background, the newest first when several are waiting.
pub struct RecordWriter {
    states: mpsc::Sender<Option<EStop>>,
}

impl RecordWriter {
    pub fn spawn(record: EStopRecord) -> Self {
        let (states, pending) = mpsc::channel::<Option<EStop>>();
        std::thread::Builder::new()
            .name("estop-record".into())
            .spawn(move || {
                while let Ok(mut state) = pending.recv() {
                    while let Ok(newer) = pending.try_recv() {
                        state = newer;
                    }
                    if let Err(e) = record.store(state.as_ref()) {
                        tracing::error!(path = %record.path().display(), "cannot write the e-stop record: {e}");
                    }
                }
            })
            .expect("a thread for the e-stop record");
        Self { states }
    }

    /// Queues `engaged` (None: reset) to be written.
    pub fn write(&self, engaged: Option<&EStop>) {
        // The thread lives as long as this sender; a send cannot fail before it is dropped.
        let _ = self.states.send(engaged.cloned());
    }
}

fn unreadable(path: &Path, why: &str) -> EStop {
    EStop {
        engaged: true,
        source: "estop-file".into(),
        reason: format!(
            "{} unreadable ({why}): latched until an operator resets",
            path.display()
        ),
        ..Default::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_record_keeps_an_engage_until_a_reset_and_a_broken_one_latches() {
        let dir = tempfile::tempdir().unwrap();
        let record = EStopRecord::new(dir.path().join("state/estop-arm.json"));
        assert_eq!(record.load(), None, "no record: not engaged");
        let engage = EStop {
            engaged: true,
            source: "teleop".into(),
            reason: "hand in the way".into(),
            ..Default::default()
        };
        record.store(Some(&engage)).unwrap();
        assert_eq!(record.load(), Some(engage));
        record.store(None).unwrap();
        assert_eq!(record.load(), None);
        std::fs::write(record.path(), b"{\"engaged\": tru").unwrap();
        let broken = record.load().expect("a broken record latches");
        assert!(broken.reason.contains("unreadable"), "{broken:?}");
        // No temporary file is left beside it.
        let names: Vec<_> = std::fs::read_dir(dir.path().join("state"))
            .unwrap()
            .flatten()
            .collect();
        assert_eq!(names.len(), 1, "{names:?}");
    }
}
