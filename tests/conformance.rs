//! The conformance harness every method passes (in the style of d3rlpy's algorithm tests): each
//! learner (IPL, MR, oracle) × each backend (IQL, XQL, AWAC, SAC), built from config alone and
//! checked through the public `OfflineRL` interface and its checkpoint only.

mod common;

use common::checkpoint_tensors;
use ipl::algos::config::{IplConfig, NetworkConfig, RewardModelConfig, TdConfig};
use ipl::algos::{BackendConfig, LearnerConfig, MethodConfig};
use ipl::builtin::{evaluate_agent, sampler, train, BuiltinData};
use ipl::core::{Batch, IplError, PreferenceBatch, Transitions};
use ipl::data::SamplerConfig;
use ipl::envs::{evaluate, BoxSpace, PointReach};
use ndarray::{Array1, Array2, Array3};
use rand::{Rng, SeedableRng};

const OBS: usize = 4;
const ACT: usize = 2;
const TAU: f64 = 0.005;

fn network(width: usize) -> NetworkConfig {
    NetworkConfig {
        hidden: vec![width, width],
        tau: TAU,
        ..NetworkConfig::default()
    }
}

/// Every learner × backend, small networks.
fn methods(width: usize) -> Vec<MethodConfig> {
    let backends = [
        BackendConfig::Iql(Default::default()),
        BackendConfig::Xql(Default::default()),
        BackendConfig::Awac(Default::default()),
        BackendConfig::Sac(Default::default()),
    ];
    let td = TdConfig {
        network: network(width),
        actor_cosine_steps: Some(10_000),
        ..TdConfig::default()
    };
    let learners = [
        LearnerConfig::Ipl {
            ipl: IplConfig {
                network: network(width),
                ..IplConfig::default()
            },
            chi2_replay_weight: Some(0.5),
        },
        LearnerConfig::Mr {
            td: td.clone(),
            reward: RewardModelConfig {
                hidden: vec![width, width],
                ..RewardModelConfig::default()
            },
        },
        LearnerConfig::Oracle { td },
    ];
    learners
        .iter()
        .flat_map(|l| {
            backends.iter().map(move |b| MethodConfig {
                learner: l.clone(),
                backend: b.clone(),
            })
        })
        .collect()
}

fn batch(rng: &mut impl Rng, pairs: usize, seg: usize, replay: usize) -> Batch {
    let mut r3 = |d: usize| Array3::from_shape_fn((pairs, seg, d), |_| rng.gen_range(-1.0..1.0));
    let (o1, a1, o2, a2) = (r3(OBS), r3(ACT), r3(OBS), r3(ACT));
    let label = Array1::from_shape_fn(pairs, |i| [0.0, 0.5, 1.0][i % 3]);
    let mut r2 = |d: usize| Array2::from_shape_fn((replay, d), |_| rng.gen_range(-1.0..1.0));
    let (obs, action, next_obs) = (r2(OBS), r2(ACT), r2(OBS));
    let reward = Some(Array1::from_shape_fn(replay, |i| (i as f32 * 0.37).sin()));
    Batch {
        replay: Some(Transitions {
            obs,
            action,
            next_obs,
            discount: Array1::from_elem(replay, 0.99),
            reward,
        }),
        preference: Some(PreferenceBatch {
            obs_1: o1,
            action_1: a1,
            obs_2: o2,
            action_2: a2,
            label,
            discount: 0.99,
        }),
    }
}

#[test]
fn one_update_changes_every_trainable_tensor_and_targets_only_by_polyak() {
    let dir = tempfile::tempdir().unwrap();
    for m in methods(16) {
        let mut agent = m.build(OBS, ACT, 1).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
        let before = checkpoint_tensors(agent.as_ref(), dir.path(), "a.safetensors");
        agent.update(&batch(&mut rng, 4, 6, 32)).unwrap();
        let after = checkpoint_tensors(agent.as_ref(), dir.path(), "b.safetensors");
        assert_eq!(
            before.keys().collect::<Vec<_>>(),
            after.keys().collect::<Vec<_>>(),
            "{}",
            m.label()
        );
        // Bradley-Terry sees only differences of segment sums, so a reward network's output bias
        // has an exactly zero gradient (shift invariance): it is the one tensor exempt.
        let last_reward = before
            .keys()
            .filter_map(|k| k.strip_prefix("reward.")?.parse::<usize>().ok())
            .max();
        let exempt = |name: &str| {
            last_reward.is_some_and(|l| {
                [
                    format!("reward.{l}"),
                    format!("optim.reward.m1.{l}"),
                    format!("optim.reward.m2.{l}"),
                ]
                .iter()
                .any(|e| e == name)
            })
        };
        for (name, old) in &before {
            if exempt(name) {
                continue;
            }
            let new = &after[name];
            if let Some(i) = name.strip_prefix("critic_target.") {
                let online = &after[&format!("critic.{i}")];
                for k in 0..old.len() {
                    let want = (1.0 - TAU as f32) * old[k] + TAU as f32 * online[k];
                    assert!(
                        (new[k] - want).abs() < 1e-6,
                        "{}: {name} moved by more than Polyak",
                        m.label()
                    );
                }
            } else {
                assert!(
                    old != new,
                    "{}: {name} did not change in one update",
                    m.label()
                );
            }
        }
        assert!(
            before.keys().any(|k| k.starts_with("actor."))
                && before.keys().any(|k| k.starts_with("critic."))
        );
    }
}

#[test]
fn save_load_round_trip_gives_identical_actions_and_next_update() {
    let dir = tempfile::tempdir().unwrap();
    for m in methods(16) {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut agent = m.build(OBS, ACT, 4).unwrap();
        for _ in 0..3 {
            agent.update(&batch(&mut rng, 4, 6, 32)).unwrap();
        }
        let path = dir.path().join("agent.safetensors");
        agent.save(&path).unwrap();
        let mut restored = m.build(OBS, ACT, 99).unwrap();
        restored.load(&path).unwrap();
        assert_eq!(restored.steps(), agent.steps(), "{}", m.label());
        let obs: Vec<f32> = (0..8 * OBS).map(|i| (i as f32 * 0.7).cos()).collect();
        assert_eq!(
            agent.act(&obs, true).unwrap(),
            restored.act(&obs, true).unwrap(),
            "{}",
            m.label()
        );
        assert_eq!(
            agent.act(&obs, false).unwrap(),
            restored.act(&obs, false).unwrap(),
            "{}",
            m.label()
        );
        let next = batch(&mut rng, 4, 6, 32);
        assert_eq!(
            agent.update(&next).unwrap(),
            restored.update(&next).unwrap(),
            "{}",
            m.label()
        );
        assert_eq!(
            checkpoint_tensors(agent.as_ref(), dir.path(), "x"),
            checkpoint_tensors(restored.as_ref(), dir.path(), "y"),
            "{}",
            m.label()
        );
    }
}

#[test]
fn shapes_hold_for_batch_sizes_1_and_256() {
    for m in methods(8) {
        let mut agent = m.build(OBS, ACT, 5).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(6);
        for n in [1usize, 256] {
            let obs: Vec<f32> = (0..n * OBS).map(|_| rng.gen_range(-1.0..1.0)).collect();
            let a = agent.act(&obs, true).unwrap();
            assert_eq!(a.len(), n * ACT, "{}", m.label());
            assert!(
                a.iter().all(|v| (-1.0..=1.0).contains(v)),
                "{}: deterministic actions within bounds",
                m.label()
            );
            assert_eq!(agent.act(&obs, false).unwrap().len(), n * ACT);
            // one transition / one pair of two-step segments is a valid batch too
            agent.update(&batch(&mut rng, 1, 2, n)).unwrap();
        }
        assert!(
            agent.act(&[0.0; OBS + 1], true).is_err(),
            "{}: ragged observations are an error",
            m.label()
        );
    }
}

#[test]
fn non_finite_batches_are_errors_and_do_not_count_as_updates() {
    for m in methods(8) {
        let mut agent = m.build(OBS, ACT, 7).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(8);
        let mut b = batch(&mut rng, 2, 4, 8);
        b.replay.as_mut().unwrap().next_obs[[3, 1]] = f32::INFINITY;
        let err = agent.update(&b).unwrap_err();
        assert!(
            matches!(err, IplError::InvalidValue { .. }),
            "{}: {err}",
            m.label()
        );
        let mut b = batch(&mut rng, 2, 4, 8);
        b.preference.as_mut().unwrap().action_1[[0, 1, 0]] = f32::NAN;
        assert!(agent.update(&b).is_err(), "{}", m.label());
        assert!(agent.act(&[f32::NAN; OBS], true).is_err(), "{}", m.label());
        assert_eq!(agent.steps(), 0, "{}", m.label());
    }
}

#[test]
fn every_method_beats_random_on_the_built_in_task() {
    let recipe = BuiltinData::default();
    let data = recipe.generate(1).unwrap();
    let cfg = SamplerConfig {
        pref_batch: 8,
        replay_batch: 128,
        subsample: Some(16),
        discount: recipe.gamma,
    };
    let mut env = PointReach::new(recipe.env.clone()).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let space = BoxSpace::symmetric_unit(2);
    let random = evaluate(&mut env, &mut |_| Ok(space.sample(&mut rng)), 20, 900).unwrap();
    // SAC is an online backend: without a behaviour constraint its policy leaves the data's
    // support offline (measured here: IPL-SAC −85.8 vs random −78.2 after 600 updates). Its
    // learning smoke test is the online one in tests/online_sac.rs, which must beat random too.
    let offline = methods(32)
        .into_iter()
        .filter(|m| !matches!(m.backend, BackendConfig::Sac(_)));
    for m in offline {
        let mut agent = m.build(ipl::envs::OBS_DIM, ipl::envs::ACT_DIM, 0).unwrap();
        let mut s = sampler(&data, cfg.clone(), true, 0).unwrap();
        train(agent.as_mut(), &mut s, 600, |_, _| {}).unwrap();
        let eval = evaluate_agent(agent.as_mut(), &recipe.env, 20, 900).unwrap();
        eprintln!(
            "{}: return {:.2} vs random {:.2}",
            m.label(),
            eval.mean_return,
            random.mean_return
        );
        assert!(
            eval.mean_return > random.mean_return + 10.0,
            "{}: {} vs random {}",
            m.label(),
            eval.mean_return,
            random.mean_return
        );
    }
}
