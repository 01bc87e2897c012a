//! HDF5 files read in a child process under a memory limit (Unix, feature `hdf5`).
//!
//! The bundled HDF5 2.2 allocates without bound on some corrupt files before ipl can check
//! anything (a cyclic local-heap free list, found by the `d4rl` fuzzer: fuzz/README.md). No
//! check in ipl can run first, so `ipl data` runs its work again in a child process whose
//! address space is limited: there the library's allocation fails and it returns an error, or
//! the child dies, and this process reports which file and which limit instead of dying with
//! it. The fuzz targets run under the same limit, so they test what `ipl data` does.

use std::ffi::OsString;
use std::path::Path;
use std::process::{Command, ExitStatus};

/// The environment variable a user sets to change the limit, in MiB.
pub const MEMORY_LIMIT_ENV: &str = "IPL_DATA_MEMORY_MB";

/// Set by the parent in the child's environment: the limit the child applies to itself, in MiB.
pub const CHILD_ENV: &str = "IPL_DATA_CHILD_LIMIT_MB";

/// The default limit: 4 GiB, several times what the largest D4RL file needs. A file that
/// makes HDF5 allocate without bound reaches it in about 25 s here (it reached 16 GiB in 100 s).
pub const DEFAULT_MEMORY_LIMIT_MB: u64 = 4 * 1024;

/// Below this the program itself cannot start (its code, HDF5's and the allocator's arenas).
pub const MIN_MEMORY_LIMIT_MB: u64 = 256;

/// Errors of the isolation.
#[derive(Debug, thiserror::Error)]
pub enum IsolateError {
    /// The limit variable holds something other than a whole number of MiB in range.
    #[error("{var}={value:?}: expected a whole number of MiB, at least {MIN_MEMORY_LIMIT_MB}")]
    BadLimit {
        /// The variable's name.
        var: &'static str,
        /// What it holds.
        value: String,
    },
    /// `setrlimit` refused the limit.
    #[error("cannot limit this process's address space to {mb} MiB: {source}")]
    Limit {
        /// The limit asked for.
        mb: u64,
        /// The system's error.
        source: std::io::Error,
    },
    /// The child could not be started.
    #[error("cannot start the reader process {exe}: {source}")]
    Spawn {
        /// The program started.
        exe: String,
        /// The system's error.
        source: std::io::Error,
    },
    /// The child failed after using nearly all of its memory limit.
    #[error(
        "reading {file}: the reader process failed at its memory limit (peak {peak_mb} MiB of \
         {limit_mb} MiB; the HDF5 error above may be an allocation that failed). A corrupt \
         HDF5 file can make the HDF5 library allocate without bound. If the file is valid and \
         needs more, set {MEMORY_LIMIT_ENV} (MiB)"
    )]
    AtLimit {
        /// The input file.
        file: String,
        /// The child's peak resident memory.
        peak_mb: u64,
        /// The limit it ran under.
        limit_mb: u64,
    },
    /// The child was killed by a signal: a crash in the HDF5 library, or the memory limit.
    #[error(
        "reading {file}: the reader process was killed by signal {signal}{what}. A corrupt \
         HDF5 file can make the HDF5 library allocate without bound; this run allowed \
         {limit_mb} MiB. If the file is valid and needs more, set {MEMORY_LIMIT_ENV} (MiB)"
    )]
    Killed {
        /// The input file.
        file: String,
        /// The signal's number.
        signal: i32,
        /// The signal's name and meaning, with a leading separator.
        what: &'static str,
        /// The limit it ran under.
        limit_mb: u64,
    },
}

/// The limit in MiB that `var` asks for, or `default` when it is unset.
///
/// Errors: [`IsolateError::BadLimit`] when it is set to anything but a whole number of MiB
/// of at least [`MIN_MEMORY_LIMIT_MB`].
pub fn limit_from_env(var: &'static str, default: u64) -> Result<u64, IsolateError> {
    let Some(value) = std::env::var_os(var) else {
        return Ok(default);
    };
    let value = value.to_string_lossy().into_owned();
    match value.trim().parse::<u64>() {
        Ok(mb) if (MIN_MEMORY_LIMIT_MB..=(u64::MAX >> 20)).contains(&mb) => Ok(mb),
        _ => Err(IsolateError::BadLimit { var, value }),
    }
}

/// Limits this process's address space to `mb` MiB (`RLIMIT_AS`): from then on an allocation
/// past it fails (HDF5 returns an error; Rust's allocator aborts) instead of exhausting the
/// machine.
///
/// Errors: [`IsolateError::Limit`] when the system refuses (e.g. above a lower hard limit).
pub fn limit_address_space(mb: u64) -> Result<(), IsolateError> {
    let bytes = (mb << 20) as libc::rlim_t;
    let limit = libc::rlimit {
        rlim_cur: bytes,
        rlim_max: bytes,
    };
    // SAFETY: setrlimit reads the struct it is given and touches no memory of ours.
    if unsafe { libc::setrlimit(libc::RLIMIT_AS, &limit) } == 0 {
        Ok(())
    } else {
        Err(IsolateError::Limit {
            mb,
            source: std::io::Error::last_os_error(),
        })
    }
}

/// Runs this program again with `args` in a child limited to `limit_mb` MiB, with the
/// standard streams shared, and returns its exit code.
///
/// Errors: [`IsolateError::Spawn`] when it cannot start; [`IsolateError::Killed`] (naming
/// `file` and the limit) when a signal ended it.
pub fn run_in_child(args: &[OsString], file: &Path, limit_mb: u64) -> Result<i32, IsolateError> {
    let spawn_err = |exe: String, source| IsolateError::Spawn { exe, source };
    let exe = std::env::current_exe().map_err(|e| spawn_err("(this program)".into(), e))?;
    let status = Command::new(&exe)
        .args(args)
        .env(CHILD_ENV, limit_mb.to_string())
        .status()
        .map_err(|e| spawn_err(exe.display().to_string(), e))?;
    let code = exit_code(status, file, limit_mb)?;
    let peak_mb = peak_child_rss_mb();
    // Resident memory stays below the address-space limit; within 10 % of it, the failure
    // is most likely an allocation the limit refused.
    if code != 0 && peak_mb * 10 >= limit_mb * 9 {
        return Err(IsolateError::AtLimit {
            file: file.display().to_string(),
            peak_mb,
            limit_mb,
        });
    }
    Ok(code)
}

/// The peak resident memory of the largest child this process has waited for, in MiB.
fn peak_child_rss_mb() -> u64 {
    // SAFETY: getrusage fills the zeroed struct it is given.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    if unsafe { libc::getrusage(libc::RUSAGE_CHILDREN, &mut usage) } != 0 {
        return 0;
    }
    // Linux reports ru_maxrss in KiB.
    u64::try_from(usage.ru_maxrss).unwrap_or(0) >> 10
}

fn exit_code(status: ExitStatus, file: &Path, limit_mb: u64) -> Result<i32, IsolateError> {
    use std::os::unix::process::ExitStatusExt;
    if let Some(code) = status.code() {
        return Ok(code);
    }
    let signal = status.signal().unwrap_or(0);
    let what = match signal {
        libc::SIGABRT => " (SIGABRT: an allocation failed, most likely at the memory limit)",
        libc::SIGKILL => " (SIGKILL: most likely the system ran out of memory)",
        libc::SIGSEGV => " (SIGSEGV: a crash in the HDF5 library)",
        libc::SIGBUS => " (SIGBUS: the file changed or was truncated while it was read)",
        _ => "",
    };
    Err(IsolateError::Killed {
        file: file.display().to_string(),
        signal,
        what,
        limit_mb,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_limit_outside_its_range_is_refused_by_name() {
        // The process's environment is shared by the tests: use a variable no other test sets.
        const VAR: &str = "IPL_TEST_ISOLATE_LIMIT";
        assert_eq!(limit_from_env(VAR, 1234).unwrap(), 1234);
        for bad in ["12", "lots", "-1", "1e4", ""] {
            std::env::set_var(VAR, bad);
            let msg = limit_from_env(VAR, 1234).unwrap_err().to_string();
            assert!(msg.contains(VAR) && msg.contains("256"), "{bad}: {msg}");
        }
        std::env::set_var(VAR, " 4096 ");
        assert_eq!(limit_from_env(VAR, 1234).unwrap(), 4096);
        std::env::remove_var(VAR);
    }

    #[test]
    fn a_signal_names_the_file_and_the_limit() {
        use std::os::unix::process::ExitStatusExt;
        let status = ExitStatus::from_raw(libc::SIGABRT);
        let msg = exit_code(status, Path::new("bad.hdf5"), 512)
            .unwrap_err()
            .to_string();
        assert!(msg.contains("bad.hdf5") && msg.contains("512 MiB") && msg.contains("SIGABRT"));
        assert!(msg.contains(MEMORY_LIMIT_ENV), "{msg}");
        assert_eq!(
            exit_code(ExitStatus::from_raw(3 << 8), Path::new("f"), 512).ok(),
            Some(3)
        );
    }
}
