//! `ipl data` with HDF5 support reads in a memory-limited child process
//! (`ipl::experiment::isolate`): a file on which the HDF5 library allocates without bound ends
//! in a named error at the limit, not in an exhausted machine.
#![cfg(all(unix, feature = "hdf5"))]

use ipl::data::{D4rlArrays, Episode};
use ndarray::{Array1, Array2};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::{Mutex, MutexGuard};

/// Held while this process has an HDF5 file open and while it starts a child. HDF5 opens
/// files without close-on-exec and locks them: a child started by one test while another
/// test writes its file would inherit that lock and make the other test's child fail to open
/// the file ("unable to lock file").
static HDF5_AND_CHILDREN: Mutex<()> = Mutex::new(());

fn exclusive() -> MutexGuard<'static, ()> {
    HDF5_AND_CHILDREN
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// A 4.4 kB file the `d4rl` fuzzer found: its root group's local heap has a free list that
/// loops, and HDF5 2.2 allocates a node per step until memory runs out (fuzz/README.md).
const FREE_LIST_CYCLE: &str = "tests/fixtures/hdf5/local-heap-free-list-cycle.hdf5";

fn ipl_data(args: &[&str], file: &Path, limit_mb: Option<&str>) -> Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_ipl"));
    c.arg("data").args(args).arg(file);
    c.env_remove(ipl::experiment::isolate::CHILD_ENV);
    match limit_mb {
        Some(mb) => c.env(ipl::experiment::isolate::MEMORY_LIMIT_ENV, mb),
        None => c.env_remove(ipl::experiment::isolate::MEMORY_LIMIT_ENV),
    };
    let _exclusive = exclusive();
    c.output().expect("the ipl binary starts")
}

/// A D4RL file `dir/d.hdf5` of one terminal episode of `steps` steps (11-wide observations,
/// 3-wide actions, values that compress poorly).
fn d4rl_file(dir: &Path, steps: usize) -> PathBuf {
    let episode = Episode {
        obs: Array2::from_shape_fn((steps + 1, 11), |(i, j)| {
            ((i * 31 + j * 7) % 101) as f32 / 7.0
        }),
        action: Array2::from_shape_fn((steps, 3), |(i, j)| ((i * 13 + j) % 17) as f32 / 17.0),
        reward: Array1::from_shape_fn(steps, |i| (i % 23) as f32),
        terminal: true,
        success: false,
    };
    let path = dir.join("d.hdf5");
    let _exclusive = exclusive();
    D4rlArrays::from_episodes(&[episode])
        .unwrap()
        .write(&path)
        .unwrap();
    path
}

#[test]
fn a_file_that_makes_hdf5_allocate_without_bound_stops_at_the_limit_with_a_named_error() {
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join(FREE_LIST_CYCLE);
    let out = ipl_data(&["inspect"], &file, Some("512"));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("local-heap-free-list-cycle.hdf5"), "{err}");
    assert!(
        err.contains("memory limit") && err.contains("of 512 MiB"),
        "{err}"
    );
    assert!(err.contains("IPL_DATA_MEMORY_MB"), "{err}");
}

#[test]
fn a_valid_file_is_inspected_and_converted_through_the_child() {
    let tmp = tempfile::tempdir().unwrap();
    let h5 = d4rl_file(tmp.path(), 5);
    let out = ipl_data(&["inspect"], &h5, None);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        text.contains("D4RL HDF5") && text.contains("rows                   5"),
        "{text}"
    );

    let npz = tmp.path().join("t.npz");
    let mut c = Command::new(env!("CARGO_BIN_EXE_ipl"));
    c.args(["data", "convert"]).arg(&h5).arg(&npz);
    let out = {
        let _exclusive = exclusive();
        c.output().unwrap()
    };
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(ipl::data::read_transitions_npz(&npz).unwrap().len(), 5);
}

#[test]
fn a_limit_that_is_not_a_number_of_mib_is_refused_before_any_work() {
    let out = ipl_data(&["inspect"], Path::new("missing.hdf5"), Some("4GB"));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("IPL_DATA_MEMORY_MB=\"4GB\"") && err.contains("MiB"),
        "{err}"
    );
}

/// `ipl data convert` with writes limited to 4 kB (`RLIMIT_FSIZE`, as a full disk would):
/// one error naming the output, no partial or temporary file, and the old output kept.
#[test]
fn a_conversion_that_cannot_be_written_leaves_the_old_output_and_no_temporary_file() {
    use std::os::unix::process::CommandExt;
    let tmp = tempfile::tempdir().unwrap();
    let h5 = d4rl_file(tmp.path(), 2000);
    for name in ["out.npz", "out.hdf5"] {
        let output = tmp.path().join(name);
        std::fs::write(&output, b"old").unwrap();
        let mut c = Command::new(env!("CARGO_BIN_EXE_ipl"));
        c.args(["data", "convert"]).arg(&h5).arg(&output);
        // SAFETY: between fork and exec only async-signal-safe calls (signal, setrlimit).
        unsafe {
            c.pre_exec(|| {
                libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
                let limit = libc::rlimit {
                    rlim_cur: 4096,
                    rlim_max: 4096,
                };
                if libc::setrlimit(libc::RLIMIT_FSIZE, &limit) == 0 {
                    Ok(())
                } else {
                    Err(std::io::Error::last_os_error())
                }
            });
        }
        let out = {
            let _exclusive = exclusive();
            c.output().unwrap()
        };
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{name}: {err}");
        assert_eq!(err.lines().count(), 1, "{name}: one error line: {err}");
        assert!(err.contains(&output.display().to_string()), "{name}: {err}");
        let kept = std::fs::read(&output).unwrap();
        assert!(
            kept == b"old",
            "{name}: old output replaced by {} bytes",
            kept.len()
        );
        let left: Vec<_> = std::fs::read_dir(tmp.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|f| f.contains(".tmp"))
            .collect();
        assert!(left.is_empty(), "{name}: temporary files left: {left:?}");
    }
}
