//! Every committed fuzz corpus entry (`fuzz/corpus/<target>/*`, seeded from the malformed-file
//! tests and minimised from the fuzzers' runs) goes through its target's function
//! (`ipl::testing::fuzz`), so `cargo test` keeps fixed what the fuzzers found. The HDF5
//! targets run when this test is built with the `hdf5` feature, as `.ci/run` does; the test
//! needs the `fuzzing` feature (the targets' entry points), which `--all-features` turns on.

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

/// The online checkpoint corpus starts from the fuzz run's own checkpoint after 60 steps (two
/// feedback rounds, a round's sampler, a replay buffer), so mutations reach past the format
/// checks. Its tensors come from training, whose last bits depend on the CPU's matmul kernel,
/// so the seed is checked for restoring, not for its bits. With `IPL_FUZZ_SEEDS=fuzz/corpus`
/// this test writes it (fuzz/README.md).
#[test]
fn the_online_checkpoint_seed_restores_into_the_fuzz_run() {
    use ipl::core::nn::CheckpointReader;
    use ipl::experiment::run::save_checkpoint_with;
    use ipl::testing::fuzz::fuzz_online;
    let (mut agent, mut run) = fuzz_online();
    while run.steps() < 60 || !run.at_episode_boundary() {
        run.step(agent.as_mut()).unwrap();
    }
    assert!(
        run.queries().len() >= 8,
        "two feedback rounds before the checkpoint"
    );
    if let Some(corpus) = std::env::var_os("IPL_FUZZ_SEEDS") {
        let target = Path::new(&corpus).join("online_checkpoint");
        std::fs::create_dir_all(&target).unwrap();
        let path = target.join("seed-online");
        save_checkpoint_with(agent.as_ref(), &path, &[], |w| run.save(w)).unwrap();
    }
    let seed = corpus_root().join("online_checkpoint/seed-online");
    let (mut agent, mut run) = fuzz_online();
    agent
        .load(&seed)
        .expect("fuzz/corpus/online_checkpoint/seed-online loads into the fuzz agent");
    run.restore(&CheckpointReader::open(&seed).unwrap())
        .expect("fuzz/corpus/online_checkpoint/seed-online restores into the fuzz run");
    assert!(run.steps() >= 60 && run.queries().len() >= 8);
    // the seed with a labelled query edited to name a segment past the buffer's end (a panic
    // on the first round after the restore before) is refused, naming the query
    let edited = corpus_root().join("online_checkpoint/seed-query-segment-past-buffer-end");
    let (_, mut run) = fuzz_online();
    let err = run
        .restore(&CheckpointReader::open(&edited).unwrap())
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("query 3 names a segment of 10 steps at replay index 97"),
        "{err}"
    );
}
