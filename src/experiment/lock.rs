//! One writer per run directory (and per sweep manifest): an exclusive advisory lock on a file
//! inside it, held for as long as the process writes there. The operating system drops the
//! lock when the process ends, however it ends, so a `kill -9` never leaves a stale lock; the
//! file keeps the holder's pid only so that a refused process can name it.

use anyhow::{bail, Context, Result};
use std::fs::{File, OpenOptions, TryLockError};
use std::io::{Read, Seek, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// The lock file a run directory holds while a process trains into it.
pub const LOCK_FILE: &str = "ipl.lock";

/// An exclusive lock, released when dropped (or when the process dies).
#[derive(Debug)]
pub struct WriterLock {
    _file: File,
    path: PathBuf,
}

impl WriterLock {
    /// Locks `dir/ipl.lock` for a run (creating `dir`), or fails within a second naming the
    /// directory and the pid of the process that holds it.
    pub fn run_dir(dir: &Path) -> Result<Self> {
        ipl_core::fs::create_dir_all(dir)?;
        Self::file(
            &dir.join(LOCK_FILE),
            &format!("run directory {}", dir.display()),
        )
    }

    /// Locks `path` (created if missing) for the thing `what` names, e.g. "sweep manifest …".
    pub fn file(path: &Path, what: &str) -> Result<Self> {
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(path)
            .with_context(|| format!("opening the lock file {}", path.display()))?;
        match try_lock_briefly(&file) {
            Ok(()) => {}
            Err(TryLockError::WouldBlock) => {
                let mut holder = String::new();
                // The holder wrote its pid right after taking the lock; an empty file means it
                // is between the two.
                let _ = file.read_to_string(&mut holder);
                let holder = match holder.trim() {
                    "" => "another process".to_string(),
                    pid => format!("process {pid}"),
                };
                bail!(
                    "{what} is in use by {holder} (lock {}): wait for it to finish, or stop it, \
                     or choose another --out",
                    path.display()
                );
            }
            Err(TryLockError::Error(e)) => {
                return Err(e).with_context(|| format!("locking {}", path.display()))
            }
        }
        file.set_len(0)
            .and_then(|()| file.rewind())
            .and_then(|()| writeln!(file, "{}", std::process::id()))
            .with_context(|| format!("writing the pid into {}", path.display()))?;
        Ok(Self {
            _file: file,
            path: path.to_path_buf(),
        })
    }

    /// The lock file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

/// How long a lock that is taken is retried before the holder is named.
const RETRY_FOR: Duration = Duration::from_secs(1);

/// `file.try_lock()`, retried for up to [`RETRY_FOR`]: a child process that another thread of
/// this process is starting holds a copy of every open file until it runs its program (the
/// lock file is opened close-on-exec), so a lock just released can look taken for that long.
/// A real second writer holds it for its whole run.
fn try_lock_briefly(file: &File) -> Result<(), TryLockError> {
    let start = Instant::now();
    loop {
        match file.try_lock() {
            Err(TryLockError::WouldBlock) if start.elapsed() < RETRY_FOR => {
                std::thread::sleep(Duration::from_millis(10));
            }
            other => return other,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_lock_is_refused_naming_the_holder_and_a_dropped_one_is_free() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("run");
        let first = WriterLock::run_dir(&dir).unwrap();
        assert_eq!(first.path(), dir.join(LOCK_FILE));
        // flock locks belong to the open file description, so a second open in the same
        // process is refused too: the same check two processes get.
        let err = WriterLock::run_dir(&dir).unwrap_err().to_string();
        assert!(err.contains(&dir.display().to_string()), "{err}");
        assert!(
            err.contains(&format!("process {}", std::process::id())),
            "{err}"
        );
        drop(first);
        WriterLock::run_dir(&dir).unwrap();
    }
}
