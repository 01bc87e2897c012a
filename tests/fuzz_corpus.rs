//! Every committed fuzz corpus entry (`fuzz/corpus/<target>/*`, seeded from the malformed-file
//! tests and minimised from the fuzzers' runs) goes through its target's function
//! (`ipl::testing::fuzz`), so `cargo test` keeps fixed what the fuzzers found. The HDF5
//! targets run when this test is built with the `hdf5` feature, as `.ci/run` does.

use ipl::testing::fuzz::TARGETS;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};

fn corpus_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/corpus")
}

fn entries(dir: &Path) -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.expect("a readable corpus folder").path())
        .collect();
    files.sort();
    files
}

#[test]
fn every_corpus_entry_returns_through_its_target() {
    let mut failures = Vec::new();
    let mut ran = 0;
    for (name, target) in TARGETS {
        let files = entries(&corpus_root().join(name));
        assert!(!files.is_empty(), "fuzz/corpus/{name} holds no entry");
        for file in files {
            let bytes = std::fs::read(&file).expect("a readable corpus entry");
            if catch_unwind(AssertUnwindSafe(|| target(&bytes))).is_err() {
                failures.push(file.display().to_string());
            }
            ran += 1;
        }
    }
    assert!(
        failures.is_empty(),
        "{} of {ran} corpus entries panicked:\n{}",
        failures.len(),
        failures.join("\n")
    );
}

#[test]
fn every_corpus_folder_belongs_to_a_target() {
    for dir in entries(&corpus_root()) {
        let name = dir.file_name().and_then(|n| n.to_str()).unwrap_or("");
        let known = TARGETS.iter().any(|(t, _)| *t == name)
            || (!cfg!(feature = "hdf5") && ["d4rl", "robomimic", "minari"].contains(&name));
        assert!(known, "fuzz/corpus/{name} is not a fuzz target's corpus");
    }
}

/// The checkpoint corpus starts from the file the fuzz agent itself saves, so mutations reach
/// past the shape checks; it must keep loading as the checkpoint format evolves. With
/// `IPL_FUZZ_SEEDS=fuzz/corpus` this test writes it (fuzz/README.md).
#[test]
fn the_checkpoint_seed_is_the_fuzz_agents_own_file() {
    use ipl::testing::{checkpoint_file, fuzz::fuzz_agent};
    let dir = tempfile::tempdir().unwrap();
    let fresh = dir.path().join("agent.safetensors");
    fuzz_agent().save(&fresh).unwrap();
    if let Some(corpus) = std::env::var_os("IPL_FUZZ_SEEDS") {
        let target = Path::new(&corpus).join("checkpoint");
        std::fs::create_dir_all(&target).unwrap();
        std::fs::copy(&fresh, target.join("seed-agent")).unwrap();
    }
    let seed = corpus_root().join("checkpoint/seed-agent");
    fuzz_agent()
        .load(&seed)
        .expect("fuzz/corpus/checkpoint/seed-agent loads into the fuzz agent");
    assert_eq!(
        checkpoint_file(&seed),
        checkpoint_file(&fresh),
        "fuzz/corpus/checkpoint/seed-agent is not what the fuzz agent saves: regenerate it"
    );
}
