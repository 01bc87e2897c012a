//! Helpers shared by the integration tests: a Python with numpy + h5py (when there is one), the
//! committed fixture script, and small pickle writers.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::{PoisonError, RwLock, RwLockReadGuard, RwLockWriteGuard};

/// HDF5 takes an `flock` on every file it opens, on a descriptor without close-on-exec. A Python
/// child started while another test thread has an HDF5 file open inherits that descriptor and
/// holds the lock until it exits, so the thread's next open of the file fails with EAGAIN
/// ("unable to lock file"). Tests of one binary run as parallel threads: in a binary that both
/// starts Python and does HDF5 I/O, each test holds this lock, shared ([`hdf5_io`]) while it only
/// does HDF5 I/O, exclusive ([`spawning`]) for the whole of a test that starts a process.
static CHILDREN: RwLock<()> = RwLock::new(());

/// Held by a test that does HDF5 I/O and starts no process (see [`CHILDREN`]).
pub fn hdf5_io() -> RwLockReadGuard<'static, ()> {
    CHILDREN.read().unwrap_or_else(PoisonError::into_inner)
}

/// Held for the whole of a test that starts a process (see [`CHILDREN`]); never together with
/// [`hdf5_io`] in one test, which would deadlock.
pub fn spawning() -> RwLockWriteGuard<'static, ()> {
    CHILDREN.write().unwrap_or_else(PoisonError::into_inner)
}

/// The workspace root (the parent of `ipl-data`).
pub fn workspace() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
}

/// A Python interpreter that imports numpy and h5py: `$IPL_PYTHON` (`.ci/run` sets it to the
/// venv of `scripts/setup-python.sh`), `${TMPDIR:-/tmp}/ipl-ci-venv`, `/tmp/ipl-venv`, or
/// `python3`. `None` (after printing why)
/// when none does, so the caller can skip.
pub fn python(test: &str) -> Option<PathBuf> {
    let tmp = std::env::var_os("TMPDIR").map_or(PathBuf::from("/tmp"), PathBuf::from);
    let mut candidates: Vec<PathBuf> = Vec::new();
    if let Some(p) = std::env::var_os("IPL_PYTHON") {
        candidates.push(PathBuf::from(p));
    }
    candidates.push(tmp.join("ipl-ci-venv/bin/python"));
    candidates.push(PathBuf::from("/tmp/ipl-venv/bin/python"));
    candidates.push(PathBuf::from("python3"));
    for c in &candidates {
        let ok = Command::new(c)
            .args(["-c", "import numpy, h5py"])
            .output()
            .is_ok_and(|o| o.status.success());
        if ok {
            return Some(c.clone());
        }
    }
    eprintln!(
        "SKIPPED {test}: no Python with numpy and h5py found (tried $IPL_PYTHON, {candidates:?}); \
         install them (`pip install numpy h5py`) or set IPL_PYTHON"
    );
    None
}

/// Runs `scripts/make_pt_fixture.py` into `out`; panics with its output if it fails.
pub fn make_fixtures(python: &Path, out: &Path, segment_len: usize) {
    let script = workspace().join("scripts/make_pt_fixture.py");
    let o = Command::new(python)
        .arg(&script)
        .arg(out)
        .args(["--segment-len", &segment_len.to_string()])
        .output()
        .expect("run the fixture script");
    assert!(
        o.status.success(),
        "{} failed:\n{}\n{}",
        script.display(),
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
}

fn short_str(out: &mut Vec<u8>, s: &str) {
    out.push(0x8c);
    out.push(s.len() as u8);
    out.extend_from_slice(s.as_bytes());
    out.push(0x94);
}

/// Pickle bytes (protocol 4, as numpy 1.x writes them) of a 1-D numpy int32 (`wide = false`) or
/// int64 array: `pickle.loads` gives `np.array(values, dtype=...)`.
pub fn numpy_int_pickle(values: &[i64], wide: bool) -> Vec<u8> {
    let mut b = vec![0x80, 4];
    short_str(&mut b, "numpy.core.multiarray");
    short_str(&mut b, "_reconstruct");
    b.extend([0x93, 0x94]);
    short_str(&mut b, "numpy");
    short_str(&mut b, "ndarray");
    b.extend([
        0x93, 0x94, b'K', 0, 0x85, 0x94, b'C', 1, b'b', 0x94, 0x87, 0x94, b'R', 0x94,
    ]);
    b.push(b'(');
    b.extend([b'K', 1]);
    b.push(b'J');
    b.extend((values.len() as i32).to_le_bytes());
    b.extend([0x85, 0x94]);
    short_str(&mut b, "numpy");
    short_str(&mut b, "dtype");
    b.extend([0x93, 0x94]);
    short_str(&mut b, if wide { "i8" } else { "i4" });
    b.extend([0x89, 0x88, 0x87, b'R', 0x94]);
    b.extend([b'(', b'K', 3]);
    short_str(&mut b, "<");
    b.extend([
        b'N', b'N', b'N', b'J', 0xff, 0xff, 0xff, 0xff, b'J', 0xff, 0xff, 0xff, 0xff,
    ]);
    b.extend([b'K', 0, b't', b'b', 0x89]);
    let mut data = Vec::new();
    for &v in values {
        if wide {
            data.extend(v.to_le_bytes());
        } else {
            data.extend((v as i32).to_le_bytes());
        }
    }
    b.push(b'B');
    b.extend((data.len() as u32).to_le_bytes());
    b.extend(data);
    b.extend([0x94, b't', 0x94, b'b', b'.']);
    b
}

/// Pickle bytes (protocol 4) of a Python list of ints.
pub fn int_list_pickle(values: &[i64]) -> Vec<u8> {
    let mut b = vec![0x80, 4, b']', 0x94, b'('];
    for &v in values {
        b.push(b'J');
        b.extend((v as i32).to_le_bytes());
    }
    b.extend([b'e', b'.']);
    b
}

/// Writes a PT label set (`indices_num{n}[_q{l}]`, `indices_2_num…`, `label_human`) into `dir`.
pub fn write_pt_labels(dir: &Path, tail: &str, i1: &[i64], i2: &[i64], labels: &[i64]) {
    std::fs::create_dir_all(dir).unwrap();
    std::fs::write(
        dir.join(format!("indices_num{tail}")),
        numpy_int_pickle(i1, false),
    )
    .unwrap();
    std::fs::write(
        dir.join(format!("indices_2_num{tail}")),
        numpy_int_pickle(i2, false),
    )
    .unwrap();
    std::fs::write(dir.join("label_human"), int_list_pickle(labels)).unwrap();
}
