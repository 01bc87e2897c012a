//! MetaWorld v3 through pyo3 (feature `metaworld`): the MT1 env, the scripted expert, and the
//! docs/algorithm.md §5.5 dataset generator on a few episodes. Skipped with a message when `IPL_SIM_VENV` is
//! unset.
#![cfg(feature = "metaworld")]

mod common;

use ipl_envs::metaworld::{self, DataKind, DatasetConfig, ExpertPolicy};
use ipl_envs::{evaluate, Env};

#[test]
fn drawer_open_env_and_expert() {
    if common::venv("IPL_SIM_VENV", "drawer_open_env_and_expert").is_none() {
        return;
    }
    let mut env = metaworld::make("drawer-open", true, 0).unwrap();
    assert_eq!((env.obs_dim(), env.act_dim()), (39, 4));
    assert_eq!(env.max_episode_steps(), 500);
    let a = env.reset(5).unwrap();
    assert_eq!(env.reset(5).unwrap(), a, "reset(seed) is reproducible");
    assert_ne!(env.reset(6).unwrap(), a, "a new seed moves the drawer");
    let expert = ExpertPolicy::new("drawer-open").unwrap();
    let s = evaluate(&mut env, &mut |o| expert.act(o), 3, 0).unwrap();
    assert!(
        s.success_rate > 0.5,
        "the scripted expert solves drawer-open: {s:?}"
    );
    let mut hidden = metaworld::make("drawer-open", false, 0).unwrap();
    let obs = hidden.reset(5).unwrap();
    assert_eq!(&obs[36..], &[0.0; 3], "goal-hidden zeroes the goal");
    assert!(metaworld::make("no-such-task", false, 0).is_err());
}

#[test]
fn generator_writes_labelled_pairs_and_is_deterministic() {
    if common::venv("IPL_SIM_VENV", "generator_writes_labelled_pairs").is_none() {
        return;
    }
    let cfg = DatasetConfig {
        episodes_per_kind: 2,
        pairs: 40,
        ..DatasetConfig::default()
    };
    let dir = tempfile::tempdir().unwrap();
    let (report, pairs) = metaworld::generate_dataset("button-press", &cfg, 3, dir.path()).unwrap();
    assert_eq!(report.kinds.len(), 4);
    assert!(report.kinds.iter().all(|k| k.episodes == 2));
    assert_eq!(pairs.len(), 40);
    assert_eq!(pairs.obs_1().shape(), &[40, 25, 39]);
    assert_eq!(pairs.action_2().shape(), &[40, 25, 4]);
    assert!(pairs.label().iter().all(|&y| y == 0.0 || y == 1.0));
    let back = ipl_data::read_preferences_npz(&report.path).unwrap();
    assert_eq!(back.label(), pairs.label());
    assert_eq!(report.path.file_name().unwrap(), "button-press_40.npz");
    // the same seed gives the same episodes
    let (a, _) = metaworld::generate_episodes("button-press", &cfg, 3).unwrap();
    let (b, _) = metaworld::generate_episodes("button-press", &cfg, 3).unwrap();
    assert_eq!(a.len(), 8);
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(
            (&x.obs, &x.action, &x.reward),
            (&y.obs, &y.action, &y.reward)
        );
    }
    assert!(a.iter().all(|e| e.action.iter().all(|v| v.abs() < 1.0)));
    assert_eq!(DataKind::ALL.map(DataKind::name)[1], "wrong_goal");
}

#[test]
fn the_generator_ends_episodes_at_the_configured_success_count_or_runs_them_full() {
    if common::venv("IPL_SIM_VENV", "generator_episode_end").is_none() {
        return;
    }
    // low noise, so the expert succeeds
    let cfg = |end| DatasetConfig {
        episodes_per_kind: 1,
        epsilon: 0.1,
        end_after_successes: end,
        ..DatasetConfig::default()
    };
    let (full, _) = metaworld::generate_episodes("button-press", &cfg(None), 3).unwrap();
    assert!(
        full.iter().all(|e| e.len() == 500),
        "every episode runs to 500 steps"
    );
    let (early, _) = metaworld::generate_episodes("button-press", &cfg(Some(1)), 3).unwrap();
    assert!(early[0].success, "the expert (first kind) succeeds");
    for e in &early {
        // a success ends the episode at once
        assert_eq!(e.len() < 500, e.success, "length {}", e.len());
    }
    // the first episode draws the same noise in both runs, up to where it ends
    let n = early[0].len();
    assert_eq!(
        early[0].action,
        full[0].action.slice(ndarray::s![..n, ..]).to_owned()
    );
    let err = metaworld::generate_episodes("button-press", &cfg(Some(0)), 3).unwrap_err();
    assert!(err.to_string().contains("end_after_successes"), "{err}");
}
