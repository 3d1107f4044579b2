//! Atomic file writes: the bytes go to a temporary file beside the target (`.<name>.tmp-<pid>`), are synced,
//! then renamed over it, and the directory is synced, so a reader (or a process started after a crash) sees
//! the old file or the new one, never half of one. The dataset's metadata and the daemons' e-stop record
//! are written this way.

use std::io::Write;
use std::path::Path;

/// An I/O error that names the file it is about.
fn about(path: &Path, doing: &str, e: std::io::Error) -> std::io::Error {
    std::io::Error::new(e.kind(), format!("{doing} {}: {e}", path.display()))
}

pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let dir = match path.parent() {
        Some(dir) if !dir.as_os_str().is_empty() => dir,
        _ => Path::new("."),
    };
    std::fs::create_dir_all(dir).map_err(|e| about(dir, "creating", e))?;
    let name = path.file_name().unwrap_or_default().to_string_lossy();
    let tmp = dir.join(format!(".{name}.tmp-{}", std::process::id()));
    {
        let mut file = std::fs::File::create(&tmp).map_err(|e| about(&tmp, "creating", e))?;
        file.write_all(bytes)
            .and_then(|()| file.sync_all())
            .map_err(|e| about(&tmp, "writing", e))?;
    }
    std::fs::rename(&tmp, path).map_err(|e| about(path, "renaming into", e))?;
    // Make the rename itself durable.
    if let Ok(d) = std::fs::File::open(dir) {
        let _ = d.sync_all();
    }
    Ok(())
}
