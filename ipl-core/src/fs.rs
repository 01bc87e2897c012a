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

/// [`std::fs::create_dir_all`] whose error names the folder and, when a file stands where one
/// of its folders must be, that file (the system only says "File exists").
pub fn create_dir_all(path: &Path) -> Result<()> {
    std::fs::create_dir_all(path).map_err(|e| {
        let blocking = path
            .ancestors()
            .find(|a| std::fs::metadata(a).is_ok_and(|m| !m.is_dir()));
        let source = match blocking {
            Some(file) => std::io::Error::new(
                e.kind(),
                format!(
                    "cannot create this folder: {} is a file, not a folder ({e})",
                    file.display()
                ),
            ),
            None => e,
        };
        io_error(path, source)
    })
}

fn io_error(path: &Path, source: std::io::Error) -> IplError {
    IplError::Io {
        path: path.to_path_buf(),
        source,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_file_where_a_folder_must_be_is_named() {
        let tmp = tempfile::tempdir().unwrap();
        let file = tmp.path().join("runs");
        std::fs::write(&file, "not a folder").unwrap();
        let want = file.join("a/b");
        let err = create_dir_all(&want).unwrap_err().to_string();
        assert!(
            err.starts_with(&want.display().to_string())
                && err.contains(&format!("{} is a file, not a folder", file.display())),
            "{err}"
        );
        create_dir_all(&tmp.path().join("x/y")).unwrap();
        assert!(tmp.path().join("x/y").is_dir());
    }
}
