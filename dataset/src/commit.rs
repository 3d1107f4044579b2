//! The commit of an append: every file of `meta/` changes with each episode (info, stats, tasks, episodes),
//! and a reader (ours, LeRobot's, pyarrow) must never see some of them new and some old. So the new `meta/`
//! is written whole into a staging directory, `<root>/.commit/meta`, synced, and swapped with `<root>/meta`
//! in one atomic rename (Linux `renameat2(RENAME_EXCHANGE)`); the old one, now in the staging directory, is
//! removed after. A crash at any instant leaves `meta/` entirely old or entirely new.
//!
//! What a crash can leave beside it, and [`clear_leftovers`] (run by the writer on opening) removes: the
//! staging directory, temporary files of an interrupted atomic write, and the data file of the episode that
//! never committed. Where the exchange is not available (not Linux, or a filesystem without it) the swap is
//! two renames, old `meta/` aside first; a crash between them leaves no `meta/`, and [`finish_swap`]
//! completes it on the next open.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

use crate::layout;

/// Root of the staging copy: its `meta/` is the next commit.
pub(crate) fn staging_root(root: &Path) -> PathBuf {
    root.join(".commit")
}

/// Where the old `meta/` waits between the two renames of the fallback swap.
fn set_aside(root: &Path) -> PathBuf {
    staging_root(root).join("old-meta")
}

/// A fresh staging `meta/` holding a copy of every file of the current one, so files this writer does not
/// rewrite (a LeRobot-written dataset's extra metadata) survive the swap; returns the staging root. Copies,
/// not hard links: a file written in place in the staging copy must not change the live one.
pub(crate) fn stage(root: &Path) -> Result<PathBuf> {
    let staging = staging_root(root);
    remove_dir_if_present(&staging)?;
    let meta = root.join("meta");
    let staged = staging.join("meta");
    std::fs::create_dir_all(&staged).with_context(|| format!("creating {}", staged.display()))?;
    if meta.is_dir() {
        copy_tree(&meta, &staged)?;
    }
    Ok(staging)
}

/// Makes the staged `meta/` the dataset's, in one step (see the module docs).
pub(crate) fn commit(root: &Path) -> Result<()> {
    let staging = staging_root(root);
    let staged = staging.join("meta");
    let meta = root.join("meta");
    sync_dir(&staged);
    if !meta.exists() {
        rename(&staged, &meta)?;
    } else if !exchange(&staged, &meta)? {
        rename(&meta, &set_aside(root))?;
        rename(&staged, &meta)?;
    }
    sync_dir(root);
    remove_dir_if_present(&staging)
}

/// Finishes a fallback swap that stopped between its two renames (no `meta/`, the old one set aside): the
/// staged meta was complete before the first rename. Runs before anything reads `meta/`.
pub(crate) fn finish_swap(root: &Path) -> Result<()> {
    let meta = root.join("meta");
    let staged = staging_root(root).join("meta");
    if !meta.exists() && set_aside(root).is_dir() && staged.is_dir() {
        rename(&staged, &meta)?;
        sync_dir(root);
    }
    Ok(())
}

/// Clears what a crash during an append left (see the module docs). `next_episode` is the index the
/// interrupted append was writing (the committed count): its data file goes unless a committed row names it
/// (`referenced`). Nothing else in `data/` is touched but temporary files: a data file of a LeRobot-written
/// dataset that this reader does not account for is still somebody's data.
pub(crate) fn clear_leftovers(
    root: &Path,
    next_episode: usize,
    referenced: impl Fn(&Path) -> bool,
) -> Result<()> {
    remove_dir_if_present(&staging_root(root))?;
    let uncommitted = layout::data_path(root, next_episode);
    if uncommitted.exists() && !referenced(&uncommitted) {
        std::fs::remove_file(&uncommitted)
            .with_context(|| format!("removing {}", uncommitted.display()))?;
    }
    let data = root.join("data");
    if !data.is_dir() {
        return Ok(());
    }
    for chunk in read_dir(&data)? {
        if !chunk.is_dir() {
            continue;
        }
        for file in read_dir(&chunk)? {
            if is_temporary(&file) {
                std::fs::remove_file(&file)
                    .with_context(|| format!("removing {}", file.display()))?;
            }
        }
    }
    Ok(())
}

/// A temporary file of `bus::files::write_atomic` (`.<name>.tmp-<pid>`).
fn is_temporary(path: &Path) -> bool {
    path.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .is_some_and(|n| n.starts_with('.') && n.contains(".tmp-"))
}

/// Whether `path` is a leftover of an interrupted append (for tests and checkers): inside the staging
/// directory, or a temporary file.
pub fn is_leftover(root: &Path, path: &Path) -> bool {
    path.starts_with(staging_root(root)) || is_temporary(path)
}

fn copy_tree(from: &Path, to: &Path) -> Result<()> {
    for entry in read_dir(from)? {
        let target = to.join(entry.file_name().context("a directory entry has a name")?);
        if entry.is_dir() {
            std::fs::create_dir_all(&target)
                .with_context(|| format!("creating {}", target.display()))?;
            copy_tree(&entry, &target)?;
        } else {
            std::fs::copy(&entry, &target)
                .with_context(|| format!("copying {} to {}", entry.display(), target.display()))?;
            // Durable before the swap makes it the live one.
            std::fs::File::open(&target)
                .and_then(|f| f.sync_all())
                .with_context(|| format!("syncing {}", target.display()))?;
        }
    }
    Ok(())
}

fn read_dir(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut paths = std::fs::read_dir(dir)
        .with_context(|| format!("reading {}", dir.display()))?
        .map(|e| e.map(|e| e.path()))
        .collect::<std::io::Result<Vec<_>>>()?;
    paths.sort();
    Ok(paths)
}

fn rename(from: &Path, to: &Path) -> Result<()> {
    std::fs::rename(from, to)
        .with_context(|| format!("renaming {} to {}", from.display(), to.display()))
}

fn remove_dir_if_present(dir: &Path) -> Result<()> {
    match std::fs::remove_dir_all(dir) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
            Err(e).with_context(|| format!("removing {}", dir.display()))
        }
        _ => Ok(()),
    }
}

/// Makes renames in `dir` durable; a filesystem that cannot sync a directory still renamed atomically.
fn sync_dir(dir: &Path) {
    if let Ok(d) = std::fs::File::open(dir) {
        let _ = d.sync_all();
    }
}

/// Swaps two paths in one step; false where this system or filesystem cannot.
#[cfg(target_os = "linux")]
fn exchange(a: &Path, b: &Path) -> Result<bool> {
    use std::ffi::CString;
    use std::os::unix::ffi::OsStrExt;
    let c = |p: &Path| CString::new(p.as_os_str().as_bytes()).context("a path with a NUL byte");
    let (ca, cb) = (c(a)?, c(b)?);
    // SAFETY: both are valid NUL-terminated paths that live across the call.
    let rc = unsafe {
        libc::renameat2(
            libc::AT_FDCWD,
            ca.as_ptr(),
            libc::AT_FDCWD,
            cb.as_ptr(),
            libc::RENAME_EXCHANGE,
        )
    };
    if rc == 0 {
        return Ok(true);
    }
    let e = std::io::Error::last_os_error();
    match e.raw_os_error() {
        Some(libc::EINVAL) | Some(libc::ENOSYS) | Some(libc::ENOTSUP) => Ok(false),
        _ => Err(e).with_context(|| format!("exchanging {} and {}", a.display(), b.display())),
    }
}

#[cfg(not(target_os = "linux"))]
fn exchange(_a: &Path, _b: &Path) -> Result<bool> {
    Ok(false)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(path: &Path, text: &str) {
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(path, text).unwrap();
    }

    fn read(path: &Path) -> String {
        std::fs::read_to_string(path).unwrap()
    }

    #[test]
    fn a_commit_swaps_the_whole_meta_and_keeps_files_it_did_not_rewrite() {
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path();
        stage(root).unwrap();
        write(&staging_root(root).join("meta/info.json"), "1");
        commit(root).unwrap();
        assert_eq!(read(&root.join("meta/info.json")), "1");
        write(&root.join("meta/extra.json"), "LeRobot's");
        let staging = stage(root).unwrap();
        write(&staging.join("meta/info.json"), "2");
        // The old file is untouched until the swap.
        assert_eq!(read(&root.join("meta/info.json")), "1");
        commit(root).unwrap();
        assert_eq!(read(&root.join("meta/info.json")), "2");
        assert_eq!(read(&root.join("meta/extra.json")), "LeRobot's");
        assert!(!staging_root(root).exists());
    }

    #[test]
    fn a_fallback_swap_cut_between_its_renames_is_finished() {
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path();
        // The state two renames leave when cut after the first: the old meta aside, the new one staged.
        write(&set_aside(root).join("info.json"), "old");
        write(&staging_root(root).join("meta/info.json"), "new");
        finish_swap(root).unwrap();
        assert_eq!(read(&root.join("meta/info.json")), "new");
        clear_leftovers(root, 0, |_| false).unwrap();
        assert!(!staging_root(root).exists());
    }

    #[test]
    fn leftovers_go_and_committed_or_foreign_data_stays() {
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path();
        let committed = layout::data_path(root, 0);
        let uncommitted = layout::data_path(root, 1);
        let foreign = layout::data_path(root, 7);
        let temporary = committed.with_file_name(".file-001.parquet.tmp-42");
        for p in [&committed, &uncommitted, &foreign, &temporary] {
            write(p, "x");
        }
        write(&staging_root(root).join("meta/info.json"), "half");
        clear_leftovers(root, 1, |p| p == committed).unwrap();
        assert!(committed.exists() && foreign.exists());
        assert!(!uncommitted.exists() && !temporary.exists());
        assert!(!staging_root(root).exists());
        assert!(is_leftover(root, &temporary));
        assert!(!is_leftover(root, &committed));
    }
}
