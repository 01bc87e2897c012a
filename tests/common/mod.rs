//! Shared by the integration tests.

use std::path::{Path, PathBuf};

/// Every `.toml` file below `dir`, recursively (the presets and sweeps under `configs/`).
pub fn tomls(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            tomls(&p, out);
        } else if p.extension().is_some_and(|x| x == "toml") {
            out.push(p);
        }
    }
}
