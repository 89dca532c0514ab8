//! Result files written whole or not at all: each is written to a temporary file in its folder and
//! renamed over the target, so an interrupted command (Ctrl-C, `kill -9`, a full disk) never
//! leaves a truncated figure, table or summary behind.

use std::{io::Write, path::Path};

use anyhow::Context;

/// Writes `contents` to `path` atomically (same folder, then a rename); the error names the file.
pub fn write_file(path: &Path, contents: impl AsRef<[u8]>) -> anyhow::Result<()> {
    let folder = match path.parent() {
        Some(parent) if !parent.as_os_str().is_empty() => parent,
        _ => Path::new("."),
    };
    let mut file = tempfile::NamedTempFile::new_in(folder)
        .with_context(|| format!("cannot write {}", path.display()))?;
    file.write_all(contents.as_ref())
        .and_then(|()| file.as_file().sync_data())
        .with_context(|| format!("cannot write {}", path.display()))?;
    file.persist(path)
        .map_err(|error| error.error)
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}
