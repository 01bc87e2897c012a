//! Files that are never left half-written.

use crate::error::{IplError, Result};
use std::path::{Path, PathBuf};

/// Writes `bytes` to `path` so that a crash or a full disk never leaves it half-written: into
/// `path.tmp` beside it, flushed to disk, then renamed over `path`. On failure the temporary
/// file is removed and `path` keeps its old content; the error names `path`.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    write_atomic_with(path, |tmp| {
        std::fs::write(tmp, bytes).map_err(|source| io_error(path, source))
    })
}

/// [`write_atomic`] for a writer that creates the file itself (e.g. the HDF5 library):
/// `write` creates and fills the temporary path it is given; that file is then flushed to
/// disk and renamed over `path`. On failure, `write`'s included, the temporary file is removed
/// and `path` keeps its old content. Errors of `write` come back as they are; the flush and
/// the rename give [`IplError::Io`] naming `path`.
pub fn write_atomic_with(path: &Path, write: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    let written = write(&tmp).and_then(|()| {
        std::fs::File::open(&tmp)
            .and_then(|f| f.sync_all())
            .and_then(|()| std::fs::rename(&tmp, path))
            .map_err(|source| io_error(path, source))
    });
    if written.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    written
}

fn io_error(path: &Path, source: std::io::Error) -> IplError {
    IplError::Io {
        path: path.to_path_buf(),
        source,
    }
}
