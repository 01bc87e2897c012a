//! Files that are never left half-written.

use crate::error::{IplError, Result};
use std::io::Write;
use std::path::{Path, PathBuf};

/// Writes `bytes` to `path` so that a crash or a full disk never leaves it half-written: into
/// `path.tmp` beside it, flushed to disk, then renamed over `path`. On failure the temporary
/// file is removed and `path` keeps its old content; the error names `path`.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    let written = (|| -> std::io::Result<()> {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    written.map_err(|source| {
        let _ = std::fs::remove_file(&tmp);
        IplError::Io {
            path: path.to_path_buf(),
            source,
        }
    })
}
