//! What each fuzz target (`fuzz/`, cargo-fuzz) does with its input: hand arbitrary bytes to
//! one reader, as a file where the reader takes a path, and require that it returns, either
//! an error or a value that holds what the reader promises (finite numbers, consistent
//! widths). A panic, an abort or a hang is a finding.
//!
//! `tests/fuzz_corpus.rs` replays every committed corpus entry under `fuzz/corpus/<target>/`
//! through the same functions, so `cargo test` keeps fixed what the fuzzers found. The targets
//! and how to run them: `fuzz/README.md`.

use crate::algos::config::{IplConfig, IqlConfig, NetworkConfig};
use crate::algos::methods::ipl_iql;
use crate::core::nn::CheckpointReader;
use crate::core::{AgentInit, Env, OfflineRL, L2};
use crate::data;
use crate::online::OnlineLoop;
use std::path::{Path, PathBuf};

/// What a target does with one input.
pub type Target = fn(&[u8]);

/// The targets by name (the `fuzz/fuzz_targets/<name>.rs` binaries and the corpus folders).
pub const TARGETS: &[(&str, Target)] = &[
    ("npz", npz),
    ("pickle", pickle),
    ("checkpoint", checkpoint),
    ("run_config", run_config),
    ("online_checkpoint", online_checkpoint),
    #[cfg(feature = "hdf5")]
    ("d4rl", d4rl),
    #[cfg(feature = "hdf5")]
    ("robomimic", robomimic),
    #[cfg(feature = "hdf5")]
    ("minari", minari),
];

/// The address-space limit of the HDF5 targets, in MiB.
#[cfg(all(unix, feature = "hdf5"))]
pub const HDF5_MEMORY_LIMIT_MB: u64 = 384;

/// Run once before an HDF5 target's first input: the process gets the memory limit that
/// `ipl data` gives its reader process (`experiment::isolate`), so the targets test what the
/// program does. Without it, a file on which HDF5 allocates without bound (fuzz/README.md)
/// stops every run.
#[cfg(all(unix, feature = "hdf5"))]
pub fn limit_memory() {
    crate::experiment::isolate::limit_address_space(HDF5_MEMORY_LIMIT_MB)
        .expect("the fuzzing process can limit its own address space");
}

/// Writes `bytes` to a file of this process with extension `ext`, runs `read` on its path and
/// removes it (the readers take paths; the file lives in the temporary directory).
fn as_file(bytes: &[u8], ext: &str, read: impl FnOnce(&Path)) {
    let path: PathBuf = std::env::temp_dir().join(format!("ipl-fuzz-{}.{ext}", std::process::id()));
    std::fs::write(&path, bytes).expect("the temporary directory is writable");
    read(&path);
    // Best effort: a failure to remove leaves one small file, overwritten by the next input.
    let _ = std::fs::remove_file(&path);
}

fn all_finite<'a>(values: impl IntoIterator<Item = &'a f32>) -> bool {
    values.into_iter().all(|v| v.is_finite())
}

/// The three `.npz` readers (preferences, transitions, rankings) and the key listing.
pub fn npz(bytes: &[u8]) {
    as_file(bytes, "npz", |path| {
        let _ = data::npz_keys(path);
        if let Ok(d) = data::read_preferences_npz(path) {
            assert!(all_finite(d.obs_1()) && all_finite(d.obs_2()));
            assert!(all_finite(d.action_1()) && all_finite(d.action_2()));
            assert!(d.label().iter().all(|l| (0.0..=1.0).contains(l)));
            assert!(d.obs_dim() > 0 && d.act_dim() > 0);
        }
        if let Ok(t) = data::read_transitions_npz(path) {
            assert!(all_finite(t.obs()) && t.obs_dim() > 0 && t.act_dim() > 0);
        }
        if let Ok(r) = data::read_rankings_npz(path) {
            assert!(all_finite(r.obs()) && all_finite(r.action()));
            assert!(r.order().iter().all(|&i| i < r.segments()));
        }
    });
}

/// The label pickle parser (Preference Transformer's `indices*`/`human_label*` files).
pub fn pickle(bytes: &[u8]) {
    let _ = data::pickle::parse_int_pickle(bytes);
}

/// A safetensors checkpoint loaded into a small IPL-IQL agent, which must then still act
/// with finite outputs when the load succeeded.
pub fn checkpoint(bytes: &[u8]) {
    let mut agent = fuzz_agent();
    as_file(bytes, "safetensors", |path| {
        if agent.load(path).is_ok() {
            if let Ok(a) = agent.act(&[0.0; FUZZ_OBS], true) {
                assert!(all_finite(&a));
            }
        }
    });
}

/// Observation width of [`fuzz_agent`].
pub const FUZZ_OBS: usize = 3;
/// Action width of [`fuzz_agent`].
pub const FUZZ_ACT: usize = 2;

/// The agent the checkpoint target loads into: IPL-IQL with one hidden layer of 8 (small, so
/// that building one per input is cheap); its saved file seeds the corpus.
pub fn fuzz_agent() -> Box<dyn OfflineRL> {
    let cfg = IplConfig {
        network: NetworkConfig {
            hidden: vec![8],
            ..NetworkConfig::default()
        },
        ..IplConfig::default()
    };
    let init = AgentInit {
        obs_dim: FUZZ_OBS,
        act_dim: FUZZ_ACT,
        seed: 0,
    };
    Box::new(
        ipl_iql(
            cfg,
            IqlConfig::default(),
            L2 {
                replay_weight: Some(0.5),
            },
            init,
        )
        .expect("a valid config"),
    )
}

/// An online run's checkpoint (the agent and the loop: replay buffer, labelled queries,
/// feedback rounds, RNG positions, the round's sampler) restored into the small online IPL-SAC
/// run of [`fuzz_online`]; when both load, the loop must go on stepping (updates, queries)
/// with finite actions, or stop with an error.
pub fn online_checkpoint(bytes: &[u8]) {
    let (mut agent, mut run) = fuzz_online();
    as_file(bytes, "safetensors", |path| {
        let Ok(reader) = CheckpointReader::open(path) else {
            return;
        };
        if agent.load(path).is_err() || run.restore(&reader).is_err() {
            return;
        }
        for _ in 0..FUZZ_ONLINE_STEPS {
            if run.finished() || run.step(agent.as_mut()).is_err() {
                break;
            }
        }
        if let Ok(a) = agent.act(&[0.0; 2], true) {
            assert!(all_finite(&a));
        }
    });
}

/// Steps [`online_checkpoint`] makes after a restore: past the next feedback round of
/// [`fuzz_online`]'s schedule from any checkpoint of it.
const FUZZ_ONLINE_STEPS: usize = 40;

/// The online run the `online_checkpoint` target restores into: the built-in online IPL-SAC
/// preset shrunk (hidden layers of 8, a feedback round every 20 steps, 120 steps), with its
/// agent; the corpus seed is its own checkpoint after 60 steps.
pub fn fuzz_online() -> (Box<dyn OfflineRL + Send>, OnlineLoop<Box<dyn Env>>) {
    let sets: Vec<String> = [
        "method.learner.ipl.network.hidden=[8]",
        "data.online.random_steps=20",
        "data.online.feedback_every=20",
        "data.online.queries_per_round=4",
        "data.online.max_feedback=12",
        "sampler.replay_batch=8",
        "sampler.pref_batch=2",
        "train.steps=120",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    let preset = include_str!("../../configs/builtin/online/ipl_sac.toml");
    let cfg = crate::experiment::config::parse(preset, &sets).expect("a valid preset");
    let online = cfg.online(0).expect("an online preset");
    let env = crate::envs::parse_task("builtin", None)
        .and_then(|t| t.make(0))
        .expect("the built-in task");
    let dims = (env.obs_dim(), env.act_dim());
    let agent = cfg
        .method
        .build(AgentInit {
            obs_dim: dims.0,
            act_dim: dims.1,
            seed: 0,
        })
        .expect("a valid method");
    let run = OnlineLoop::new(env, dims, &online, 0).expect("a valid schedule");
    (agent, run)
}

/// A run configuration (`ipl train`'s TOML): parsed and validated; one that parses writes
/// back to TOML that parses again to the same configuration.
pub fn run_config(bytes: &[u8]) {
    let Ok(text) = std::str::from_utf8(bytes) else {
        return;
    };
    if let Ok(cfg) = crate::experiment::config::parse(text, &[]) {
        let written = cfg.to_toml().expect("a parsed config serialises");
        let again =
            crate::experiment::config::parse(&written, &[]).expect("a written config parses again");
        assert_eq!(again.to_toml().ok(), Some(written));
    }
}

/// The D4RL readers: episodes, the Q-learning view and the summary.
#[cfg(feature = "hdf5")]
pub fn d4rl(bytes: &[u8]) {
    as_file(bytes, "hdf5", |path| {
        if let Ok(v) = data::read_d4rl_episodes(path, &data::D4rlOptions::default()) {
            let t = &v.transitions;
            assert!(all_finite(t.obs()) && t.obs_dim() > 0 && t.act_dim() > 0);
        }
        let _ = data::read_d4rl_qlearning(path);
        let _ = data::summarize_d4rl(path);
    });
}

/// The robomimic readers with the default observation keys, and the summary.
#[cfg(feature = "hdf5")]
pub fn robomimic(bytes: &[u8]) {
    as_file(bytes, "hdf5", |path| {
        let _ = data::read_robomimic(path, &data::RobomimicOptions::default());
        let _ = data::summarize_robomimic(path);
    });
}

/// The Minari reader (a `main_data.hdf5` given by path).
#[cfg(feature = "hdf5")]
pub fn minari(bytes: &[u8]) {
    as_file(bytes, "hdf5", |path| {
        if let Ok(m) = data::read_minari(path) {
            let _ = m.transitions(0.99);
        }
    });
}
