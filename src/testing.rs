//! The conformance harness every method passes (d3rlpy-style), public so that a crate defining
//! its own backend runs the same checks on it in one call ([`conformance`]):
//!
//! - one update changes every trainable tensor, moves the target critics by Polyak only, and
//!   a second update on the same batch has a lower critic loss than the first (small learning
//!   rate: the step goes downhill, so a sign-flipped loss fails; skipped by
//!   [`conformance_without_descent`] for backends with a sampled critic target);
//! - save → load into an agent built from another seed gives identical actions (deterministic
//!   and sampled), an identical next update and identical tensors;
//! - actions and updates hold their shapes for 1 and 256 rows; ragged observations are errors;
//! - non-finite batches are errors and do not count as updates;
//! - `preference_logits` scores pairs `[E, B]` without training, a deterministic scorer gives
//!   the swapped pair the negated logit, training on labels that prefer segment 2 raises the
//!   logits and on the flipped labels lowers them, and an oracle refuses (it has no preference
//!   model).
//!
//! Each check panics with the method's label and what differed, as a test should.

pub mod fuzz;

use crate::algos::{LearnerConfig, MethodConfig};
use crate::core::nn::CheckpointReader;
use crate::core::{AgentInit, Batch, IplError, OfflineRL, PreferenceBatch, Transitions};
use ndarray::{Array1, Array2, Array3};
use rand::{Rng, SeedableRng};
use std::collections::BTreeMap;
use std::path::PathBuf;

/// Observation and action widths of the harness's random batches.
pub const OBS: usize = 4;
/// See [`OBS`].
pub const ACT: usize = 2;

/// Runs every check on `method` (networks as the config gives them; small widths keep it fast).
pub fn conformance(method: &MethodConfig) {
    conformance_without_descent(method);
    a_second_update_on_the_same_batch_has_a_lower_critic_loss(method);
}

/// Every check but the descent one, for a backend whose critic target is sampled afresh at each
/// update (SAC's `V_targ(s')` at a new policy sample): on a fixed batch its loss then moves by
/// the sampling noise as well as by the step, so one small step need not lower it.
pub fn conformance_without_descent(method: &MethodConfig) {
    one_update_changes_every_tensor_and_targets_only_by_polyak(method);
    save_load_round_trip_gives_identical_actions_and_next_update(method);
    shapes_hold_for_1_and_256_rows(method);
    non_finite_batches_are_errors_and_do_not_count(method);
    preference_logits_score_pairs_without_training(method);
}

/// A random batch: `pairs` segment pairs of `seg` steps with labels 0, ½, 1 in turn, and
/// `replay` transitions with a reward.
pub fn random_batch(rng: &mut impl Rng, pairs: usize, seg: usize, replay: usize) -> Batch {
    random_batch_shaped(rng, OBS, ACT, pairs, seg, replay)
}

/// [`random_batch`] with observation width `obs` and action width `act`.
pub fn random_batch_shaped(
    rng: &mut impl Rng,
    obs: usize,
    act: usize,
    pairs: usize,
    seg: usize,
    replay: usize,
) -> Batch {
    let mut r3 = |d: usize| Array3::from_shape_fn((pairs, seg, d), |_| rng.gen_range(-1.0..1.0));
    let (o1, a1, o2, a2) = (r3(obs), r3(act), r3(obs), r3(act));
    let label = Array1::from_shape_fn(pairs, |i| [0.0, 0.5, 1.0][i % 3]);
    let mut r2 = |d: usize| Array2::from_shape_fn((replay, d), |_| rng.gen_range(-1.0..1.0));
    let (obs, action, next_obs) = (r2(obs), r2(act), r2(obs));
    let reward = Some(Array1::from_shape_fn(replay, |i| (i as f32 * 0.37).sin()));
    Batch {
        replay: (replay > 0).then_some(Transitions {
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
        rankings: None,
    }
}

/// Every tensor of `agent`'s checkpoint (networks, optimiser moments, counters) by name.
pub fn checkpoint_tensors(agent: &dyn OfflineRL) -> BTreeMap<String, Vec<f32>> {
    let path = scratch_path();
    agent.save(&path).expect("the agent saves a checkpoint");
    let tensors = checkpoint_file(&path);
    let _ = std::fs::remove_file(&path);
    tensors
}

/// Every tensor of the checkpoint file `path` by name (to compare two runs' checkpoints).
pub fn checkpoint_file(path: &std::path::Path) -> BTreeMap<String, Vec<f32>> {
    let r = CheckpointReader::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    r.names()
        .into_iter()
        .map(|n| {
            let values = r.tensor_any(n).expect("a listed tensor reads").1.to_vec();
            (n.to_string(), values)
        })
        .collect()
}

/// A fresh file name in the system's temporary folder.
fn scratch_path() -> PathBuf {
    use std::sync::atomic::{AtomicU64, Ordering};
    static NEXT: AtomicU64 = AtomicU64::new(0);
    let n = NEXT.fetch_add(1, Ordering::Relaxed);
    std::env::temp_dir().join(format!(
        "ipl-testing-{}-{n}.safetensors",
        std::process::id()
    ))
}

fn build(method: &MethodConfig, seed: u64) -> Box<dyn OfflineRL + Send> {
    method
        .build(AgentInit {
            obs_dim: OBS,
            act_dim: ACT,
            seed,
        })
        .unwrap_or_else(|e| panic!("{}: build: {e}", method.label()))
}

/// The Polyak rate of the method's critics.
fn tau(method: &MethodConfig) -> f32 {
    method.learner.network().tau as f32
}

/// The method with every learning rate scaled to `lr`.
fn with_lr(method: &MethodConfig, lr: f64) -> MethodConfig {
    let mut m = method.clone();
    m.learner.network_mut().lr = lr;
    match &mut m.learner {
        LearnerConfig::Mr { reward, .. } => reward.lr = lr,
        LearnerConfig::Pebble { reward, .. } => reward.lr = lr,
        LearnerConfig::Ipl { .. } | LearnerConfig::Oracle { .. } => {}
    }
    m
}

fn one_update_changes_every_tensor_and_targets_only_by_polyak(method: &MethodConfig) {
    let label = method.label();
    let mut agent = build(method, 1);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
    let before = checkpoint_tensors(agent.as_ref());
    agent
        .update(&random_batch(&mut rng, 4, 6, 32))
        .unwrap_or_else(|e| panic!("{label}: update: {e}"));
    let after = checkpoint_tensors(agent.as_ref());
    assert_eq!(
        before.keys().collect::<Vec<_>>(),
        after.keys().collect::<Vec<_>>(),
        "{label}: an update added or removed checkpoint tensors"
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
    let tau = tau(method);
    for (name, old) in before.iter().filter(|(n, _)| !exempt(n)) {
        let new = &after[name];
        if let Some(i) = name.strip_prefix("critic_target.") {
            let online = &after[&format!("critic.{i}")];
            for k in 0..old.len() {
                let want = (1.0 - tau) * old[k] + tau * online[k];
                assert!(
                    (new[k] - want).abs() < 1e-6,
                    "{label}: {name} moved by more than Polyak"
                );
            }
        } else {
            assert!(old != new, "{label}: {name} did not change in one update");
        }
    }
    assert!(
        before.keys().any(|k| k.starts_with("actor."))
            && before.keys().any(|k| k.starts_with("critic.")),
        "{label}: the checkpoint holds no actor or critic"
    );
}

fn a_second_update_on_the_same_batch_has_a_lower_critic_loss(method: &MethodConfig) {
    let method = with_lr(method, 1e-4);
    let label = method.label();
    let mut agent = build(&method, 11);
    let batch = random_batch(&mut rand_chacha::ChaCha8Rng::seed_from_u64(12), 8, 6, 64);
    // `q_loss` is the critic's loss on the batch before the update's step.
    let first = agent.update(&batch).expect("update")["q_loss"];
    let second = agent.update(&batch).expect("update")["q_loss"];
    assert!(
        second < first,
        "{label}: one small step did not lower the critic loss on its own batch ({first} → {second})"
    );
}

fn save_load_round_trip_gives_identical_actions_and_next_update(method: &MethodConfig) {
    let label = method.label();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let mut agent = build(method, 4);
    for _ in 0..3 {
        agent
            .update(&random_batch(&mut rng, 4, 6, 32))
            .expect("update");
    }
    let path = scratch_path();
    agent.save(&path).expect("save");
    let mut restored = build(method, 99);
    restored.load(&path).expect("load");
    let _ = std::fs::remove_file(&path);
    assert_eq!(restored.steps(), agent.steps(), "{label}: steps");
    let obs: Vec<f32> = (0..8 * OBS).map(|i| (i as f32 * 0.7).cos()).collect();
    for deterministic in [true, false] {
        assert_eq!(
            agent.act(&obs, deterministic).expect("act"),
            restored.act(&obs, deterministic).expect("act"),
            "{label}: actions (deterministic {deterministic}) after a round trip"
        );
    }
    let next = random_batch(&mut rng, 4, 6, 32);
    assert_eq!(
        agent.update(&next).expect("update"),
        restored.update(&next).expect("update"),
        "{label}: the next update after a round trip"
    );
    assert_eq!(
        checkpoint_tensors(agent.as_ref()),
        checkpoint_tensors(restored.as_ref()),
        "{label}: tensors after the next update"
    );
}

fn shapes_hold_for_1_and_256_rows(method: &MethodConfig) {
    let label = method.label();
    let mut agent = build(method, 5);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(6);
    for n in [1usize, 256] {
        let obs: Vec<f32> = (0..n * OBS).map(|_| rng.gen_range(-1.0..1.0)).collect();
        let a = agent.act(&obs, true).expect("act");
        assert_eq!(a.len(), n * ACT, "{label}: action rows");
        assert!(
            a.iter().all(|v| (-1.0..=1.0).contains(v)),
            "{label}: deterministic actions within bounds"
        );
        assert_eq!(agent.act(&obs, false).expect("act").len(), n * ACT);
        // one transition / one pair of two-step segments is a valid batch too
        agent
            .update(&random_batch(&mut rng, 1, 2, n))
            .unwrap_or_else(|e| panic!("{label}: update with {n} rows: {e}"));
    }
    assert!(
        agent.act(&[0.0; OBS + 1], true).is_err(),
        "{label}: ragged observations are an error"
    );
}

fn preference_logits_score_pairs_without_training(method: &MethodConfig) {
    let label = method.label();
    let mut agent = build(method, 9);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(10);
    agent
        .update(&random_batch(&mut rng, 4, 6, 32))
        .expect("update");
    let pairs = random_batch(&mut rng, 5, 6, 0)
        .preference
        .expect("the batch has pairs");
    let scored = agent.preference_logits(&pairs);
    if matches!(method.learner, LearnerConfig::Oracle { .. }) {
        assert!(
            matches!(scored, Err(IplError::Unsupported { .. })),
            "{label}: an oracle has no preference model to score pairs with"
        );
        return;
    }
    // the learner's random stream may move (a policy sample for V_targ); nothing else may
    let trained = |a: &dyn OfflineRL| {
        let mut t = checkpoint_tensors(a);
        t.retain(|name, _| !name.ends_with("rng"));
        t
    };
    let before = trained(agent.as_ref());
    let (members, logits) = scored.unwrap_or_else(|e| panic!("{label}: preference_logits: {e}"));
    assert!(
        members >= 1 && logits.len() == members * 5,
        "{label}: logits [E, B]"
    );
    assert!(
        logits.iter().all(|l| l.is_finite()),
        "{label}: finite logits"
    );
    assert_eq!(before, trained(agent.as_ref()), "{label}: scoring trained");
    // a deterministic scorer sees the pair from the other side as the negated logit
    let (_, again) = agent.preference_logits(&pairs).expect("logits");
    if again == logits {
        let swapped = PreferenceBatch {
            obs_1: pairs.obs_2.clone(),
            action_1: pairs.action_2.clone(),
            obs_2: pairs.obs_1.clone(),
            action_2: pairs.action_1.clone(),
            ..pairs.clone()
        };
        let (_, mirrored) = agent.preference_logits(&swapped).expect("logits");
        for (l, m) in logits.iter().zip(&mirrored) {
            assert!((l + m).abs() < 1e-4, "{label}: logit {l} vs swapped {m}");
        }
    }
    // training on labels that all prefer segment 2 raises the pairs' logits, and on the
    // flipped labels lowers them (the sign the learner scores with is the one it trains with,
    // and the label convention is label 1 = segment 2 preferred)
    let method = with_lr(method, 1e-3);
    let batch = random_batch(&mut rng, 8, 6, 32);
    for (value, raises) in [(1.0, true), (0.0, false)] {
        let mut agent = build(&method, 13);
        let mut batch = batch.clone();
        let labelled = batch.preference.as_mut().expect("pairs");
        labelled.label.fill(value);
        let seen = labelled.clone();
        let mean_logit = |a: &mut Box<dyn OfflineRL + Send>| {
            let (_, l) = a.preference_logits(&seen).expect("logits");
            l.iter().sum::<f32>() / l.len() as f32
        };
        let before = mean_logit(&mut agent);
        for _ in 0..10 {
            agent.update(&batch).expect("update");
        }
        let after = mean_logit(&mut agent);
        assert!(
            (after > before) == raises,
            "{label}: training on labels {value} moved the logits from {before} to {after}"
        );
    }
    let narrow = PreferenceBatch {
        obs_1: pairs.obs_1.slice(ndarray::s![.., .., ..OBS - 1]).to_owned(),
        obs_2: pairs.obs_2.slice(ndarray::s![.., .., ..OBS - 1]).to_owned(),
        ..pairs
    };
    assert!(
        matches!(
            agent.preference_logits(&narrow),
            Err(IplError::Shape { .. })
        ),
        "{label}: pairs of another observation width are a shape error"
    );
}

fn non_finite_batches_are_errors_and_do_not_count(method: &MethodConfig) {
    let label = method.label();
    let mut agent = build(method, 7);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(8);
    let mut b = random_batch(&mut rng, 2, 4, 8);
    if let Some(r) = b.replay.as_mut() {
        r.next_obs[[3, 1]] = f32::INFINITY;
    }
    let err = agent
        .update(&b)
        .expect_err("an infinite observation is an error");
    assert!(
        matches!(err, IplError::InvalidValue { .. }),
        "{label}: {err}"
    );
    let mut b = random_batch(&mut rng, 2, 4, 8);
    if let Some(p) = b.preference.as_mut() {
        p.action_1[[0, 1, 0]] = f32::NAN;
    }
    assert!(
        agent.update(&b).is_err(),
        "{label}: a NaN action is an error"
    );
    assert!(agent.act(&[f32::NAN; OBS], true).is_err(), "{label}");
    assert_eq!(agent.steps(), 0, "{label}: failed updates counted");
}
