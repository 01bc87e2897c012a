//! `ipl data` with HDF5 support reads in a memory-limited child process
//! (`ipl::experiment::isolate`): a file on which the HDF5 library allocates without bound ends
//! in a named error at the limit, not in an exhausted machine.
#![cfg(all(unix, feature = "hdf5"))]

use ipl::data::{D4rlArrays, Episode};
use ndarray::{Array1, Array2};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// ipl-data's test helpers: a Python with h5py, and the lock that keeps a child from
/// inheriting HDF5's lock on another test's open file.
#[path = "../ipl-data/tests/common/mod.rs"]
mod data_common;

fn ipl_data(args: &[&str], file: &Path, limit_mb: Option<&str>) -> Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_ipl"));
    c.arg("data").args(args).arg(file);
    c.env_remove(ipl::experiment::isolate::CHILD_ENV);
    match limit_mb {
        Some(mb) => c.env(ipl::experiment::isolate::MEMORY_LIMIT_ENV, mb),
        None => c.env_remove(ipl::experiment::isolate::MEMORY_LIMIT_ENV),
    };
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
    D4rlArrays::from_episodes(&[episode])
        .unwrap()
        .write(&path)
        .unwrap();
    path
}

/// The kind of file the `d4rl` fuzzer found (fuzz/README.md), made from a valid one that
/// h5py writes (its default layout: superblock version 0, the root group a symbol table with a
/// local heap): the heap's first free block names itself as the next free block, with size 0.
/// HDF5 2.2 then allocates a list node per step, without bound, while it opens the group.
/// `None` (after saying why) without a Python with h5py.
fn free_list_cycle(dir: &Path) -> Option<PathBuf> {
    let python = data_common::python("free_list_cycle")?;
    let path = dir.join("free-list-cycle.hdf5");
    let script = "import h5py, numpy as np, sys\n\
        with h5py.File(sys.argv[1], 'w') as f:\n\
        \x20   f['observations'] = np.zeros((6, 3), 'f4')\n\
        \x20   f['actions'] = np.zeros((6, 2), 'f4')\n\
        \x20   f['rewards'] = np.zeros(6, 'f4')\n\
        \x20   f['terminals'] = np.zeros(6, bool)\n\
        \x20   f['timeouts'] = np.zeros(6, bool)\n";
    let o = Command::new(python)
        .args(["-c", script])
        .arg(&path)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let mut bytes = std::fs::read(&path).unwrap();
    assert_eq!(
        (bytes[8], bytes[13], bytes[14]),
        (0, 8, 8),
        "superblock v0, 8-byte fields"
    );
    let word = |b: &[u8], at: usize| u64::from_le_bytes(b[at..at + 8].try_into().unwrap());
    let heap = bytes
        .windows(4)
        .position(|w| w == b"HEAP")
        .expect("the root group is a symbol table with a local heap");
    assert_eq!(bytes[heap + 4], 0, "local heap version 0");
    // "HEAP", version, 3 reserved bytes, data size, free-list head offset, data address.
    let head = word(&bytes, heap + 16);
    assert_ne!(head, 1, "the heap has a free block (1 is the empty list)");
    let block = usize::try_from(word(&bytes, heap + 24) + head).unwrap();
    bytes[block..block + 8].copy_from_slice(&head.to_le_bytes());
    bytes[block + 8..block + 16].fill(0);
    std::fs::write(&path, bytes).unwrap();
    Some(path)
}

#[test]
fn a_file_that_makes_hdf5_allocate_without_bound_stops_at_the_limit_with_a_named_error() {
    let _children = data_common::spawning();
    let tmp = tempfile::tempdir().unwrap();
    let Some(file) = free_list_cycle(tmp.path()) else {
        return;
    };
    let out = ipl_data(&["inspect"], &file, Some("512"));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("free-list-cycle.hdf5"), "{err}");
    assert!(
        err.contains("memory limit") && err.contains("of 512 MiB"),
        "{err}"
    );
    assert!(err.contains("IPL_DATA_MEMORY_MB"), "{err}");
}

#[test]
fn a_valid_file_is_inspected_and_converted_through_the_child() {
    let _children = data_common::spawning();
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
    let out = c.output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(ipl::data::read_transitions_npz(&npz).unwrap().len(), 5);
}

#[test]
fn a_limit_that_is_not_a_number_of_mib_is_refused_before_any_work() {
    let _children = data_common::spawning();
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
    let _children = data_common::spawning();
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
        let out = c.output().unwrap();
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
