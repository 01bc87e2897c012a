//! The conformance harness every method passes (d3rlpy-style), public so that a crate defining
//! its own backend runs the same checks on it in one call ([`conformance`]):
//!
//! - one update (after the hand-over of the data set's pairs that precedes a fresh run's first
//!   update, [`OfflineRL::feedback_added`]) changes every trainable tensor, moves the target
//!   critics by Polyak only, and
//!   a second update on the same batch has a lower critic loss than the first (small learning
//!   rate: the step goes downhill, so a sign-flipped loss fails; skipped by
//!   [`conformance_without_descent`] for backends with a sampled critic target);
//! - save → load into an agent built from another seed gives identical actions (deterministic
//!   and sampled), an identical next update and identical tensors;
//! - actions and updates hold their shapes for 1 and 256 rows; ragged observations are errors;
//! - non-finite batches are errors and do not count as updates;
//! - each network's step follows the gradient of the loss the update reports for it (critic,
//!   value, actor, reward network): the gradient the optimiser took, read from Adam's first
//!   moment after one step, against central differences of the reported loss along a random
//!   direction in each tensor ([`steps_follow_the_gradient_of_their_reported_losses`]);
//! - `preference_logits` scores pairs `[E, B]` without training, a deterministic scorer gives
//!   the swapped pair the negated logit, training on labels that prefer segment 2 raises the
//!   logits and on the flipped labels lowers them, and an oracle refuses (it has no preference
//!   model).
//!
//! Each check panics with the method's label and what differed, as a test should.

#[cfg(feature = "fuzzing")]
pub mod fuzz;

use crate::algos::{LearnerConfig, MethodConfig};
use crate::core::nn::{CheckpointReader, CheckpointWriter};
use crate::core::{AgentInit, Batch, IplError, OfflineRL, PreferenceBatch, Transitions, Windows};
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
    steps_follow_the_gradient_of_their_reported_losses(method);
}

/// Windows of `w` steps ending at each transition `(obs, action)`: the even ones inside their
/// trajectory (earlier steps drawn from a sine), the odd ones at its start (zero padding).
fn windows_ending_at(obs: &Array2<f32>, action: &Array2<f32>, w: usize) -> Windows {
    let n = obs.nrows();
    let valid: Vec<usize> = (0..n).map(|i| if i % 2 == 0 { w } else { 1 }).collect();
    let fill = |last: &Array2<f32>| {
        Array3::from_shape_fn((n, w, last.ncols()), |(i, t, k)| match t + valid[i] {
            _ if t == w - 1 => last[[i, k]],
            v if v >= w => ((i * 7 + t * 3 + k) as f32 * 0.53).sin(),
            _ => 0.0,
        })
    };
    Windows {
        obs: fill(obs),
        action: fill(action),
        valid,
    }
}

/// A random batch: `pairs` segment pairs of `seg` steps with labels 0, ½, 1 in turn, and
/// `replay` transitions with a reward and windows of 3 steps.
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
    let window = Some(windows_ending_at(&obs, &action, 3));
    Batch {
        replay: (replay > 0).then_some(Transitions {
            obs,
            action,
            next_obs,
            discount: Array1::from_elem(replay, 0.99),
            reward,
            window,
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
        LearnerConfig::Mr { reward, .. } => *reward = with_field(reward, "lr", lr),
        LearnerConfig::Pebble { reward, .. } => reward.lr = lr,
        LearnerConfig::Ipl { .. } | LearnerConfig::Oracle { .. } => {}
    }
    m
}

/// `spec` with its field `key` set to `value` when it has one (reward models without a learning
/// rate, B-REX's, are left as they are).
fn with_field<T>(spec: &crate::algos::Plugin<T>, key: &str, value: f64) -> crate::algos::Plugin<T>
where
    T: ?Sized + serde::Serialize + crate::core::Registry,
    Box<T>: serde::de::DeserializeOwned,
{
    let mut table = serde_json::to_value(spec).expect("a registered config serialises");
    if let Some(field) = table.get_mut(key) {
        *field = value.into();
    }
    serde_json::from_value(table).expect("a registered config reads back with a number changed")
}

/// The agent of `method` built from `seed` after `updates` updates on random batches from `rng`.
fn trained(
    method: &MethodConfig,
    seed: u64,
    updates: usize,
    rng: &mut impl Rng,
) -> Box<dyn OfflineRL + Send> {
    let mut agent = build(method, seed);
    for k in 0..updates {
        let batch = random_batch(rng, 4, 6, 32);
        if k == 0 {
            hand_over(agent.as_mut(), &batch, &method.label());
        }
        agent
            .update(&batch)
            .unwrap_or_else(|e| panic!("{}: update: {e}", method.label()));
    }
    agent
}

/// What the offline loop does before a fresh run's first update: the agent receives every
/// labelled pair of the data set (here, `batch`'s) at once ([`OfflineRL::feedback_added`]).
fn hand_over(agent: &mut dyn OfflineRL, batch: &Batch, label: &str) {
    let pairs = batch.preference.as_ref().expect("the batch has pairs");
    agent
        .feedback_added(pairs)
        .unwrap_or_else(|e| panic!("{label}: feedback_added: {e}"));
}

fn one_update_changes_every_tensor_and_targets_only_by_polyak(method: &MethodConfig) {
    let label = method.label();
    let mut agent = build(method, 1);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
    let before = checkpoint_tensors(agent.as_ref());
    let batch = random_batch(&mut rng, 4, 6, 32);
    // a reward model fit on the whole data set (B-REX) changes on the hand-over, the rest on
    // the update
    hand_over(agent.as_mut(), &batch, &label);
    agent
        .update(&batch)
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
    // The critic's loss on the batch before the update's step: IPL's preference loss, or TD.
    let critic_loss =
        |m: crate::core::Metrics| m.get("preference_loss").or(m.get("td_loss")).copied();
    let first = critic_loss(agent.update(&batch).expect("update")).expect("a critic loss");
    let second = critic_loss(agent.update(&batch).expect("update")).expect("a critic loss");
    assert!(
        second < first,
        "{label}: one small step did not lower the critic loss on its own batch ({first} → {second})"
    );
}

fn save_load_round_trip_gives_identical_actions_and_next_update(method: &MethodConfig) {
    let label = method.label();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let mut agent = trained(method, 4, 3, &mut rng);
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
    // the widths it reports are the ones it was built with (evaluation sizes its rows by them)
    assert_eq!(
        (agent.obs_dim(), agent.act_dim()),
        (OBS, ACT),
        "{label}: obs/act widths"
    );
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
    assert!(
        agent.act(&[], true).is_err(),
        "{label}: no observation at all is an error, not an empty action list"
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
        hand_over(agent.as_mut(), &batch, &label);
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

/// The loss a module's step descends, as the update reports it: the metrics whose sum it is.
fn reported_loss(module: &str) -> Option<&'static [&'static str]> {
    match module {
        // IPL: the preference loss plus λ·ψ(r); TD learners: the TD loss
        "critic" => Some(&["preference_loss", "regularizer", "td_loss"]),
        "actor" => Some(&["actor_loss"]),
        "reward" => Some(&["reward_loss"]),
        m if m.ends_with(".value") => Some(&["value_loss"]),
        _ => None,
    }
}

/// The parameter tensors an optimiser `optim.{module}` steps, in its order.
fn module_params(names: &[&str], module: &str) -> Vec<String> {
    let numbered = |prefix: &str| -> Vec<String> {
        (0..)
            .map(|i| format!("{prefix}.{i}"))
            .take_while(|n| names.contains(&n.as_str()))
            .collect()
    };
    if module == "actor" {
        // the tanh-mean actor's `actor.mean.*` and `actor.log_std`, or the squashed `actor.net.*`
        let mut p = numbered("actor.mean");
        p.extend(numbered("actor.net"));
        p.extend(
            names
                .iter()
                .filter(|n| **n == "actor.log_std")
                .map(|n| n.to_string()),
        );
        p
    } else {
        numbered(module)
    }
}

/// One update's step of every network is a step along the gradient of the loss the update
/// reports for that network, at the parameters before the step: the learner's own code paths
/// (which values are constants, which targets, which signs and scales) checked against central
/// differences, not a re-implementation.
///
/// The agent first takes two updates, so no bias is exactly zero (a row whose hidden units are
/// all off would put the next layer exactly on its ReLU's kink). Adam's step leaves
/// `m1' = β₁·m1 + (1 − β₁)·g` with the gradient `g` it used; for each tensor `T` of each network
/// and a sparse random direction `u`, `Σ g·u` must equal `(L(T + h·u) − L(T − h·u)) / 2h`,
/// where `L` is the reported loss of one update of the same agent from the same state (the same
/// random streams) with `T` moved. A ReLU of some row within `h` of its kink bends a difference
/// quotient at one `h` and not at a smaller one; a wrong gradient differs at every `h`, so the
/// check passes when one of three `h` agrees.
pub fn steps_follow_the_gradient_of_their_reported_losses(method: &MethodConfig) {
    const BETA1: f64 = 0.9;
    const STEPS: [f32; 3] = [1e-3, 3e-4, 1e-4];
    let label = method.label();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(22);
    let agent = trained(method, 21, 2, &mut rng);
    let batch = random_batch(&mut rng, 4, 6, 32);
    let start = scratch_path();
    agent.save(&start).expect("save");
    let base = CheckpointReader::open(&start).expect("the checkpoint reads");
    let update_from = |ckpt: &std::path::Path| {
        let mut agent = build(method, 77);
        agent.load(ckpt).expect("load");
        let metrics = agent
            .update(&batch)
            .unwrap_or_else(|e| panic!("{label}: update: {e}"));
        (agent, metrics)
    };
    let (stepped, metrics) = update_from(&start);
    let after = checkpoint_tensors(stepped.as_ref());
    let names = base.names();
    let modules: Vec<&str> = names
        .iter()
        .filter_map(|n| n.strip_prefix("optim.")?.strip_suffix(".m1.0"))
        .collect();
    let moved = scratch_path();
    let mut checked = 0;
    for module in modules {
        let Some(parts) = reported_loss(module) else {
            continue;
        };
        let loss = |m: &crate::core::Metrics| parts.iter().filter_map(|k| m.get(*k)).sum::<f64>();
        // XQL's value loss is rescaled by a batch constant e^{-max(z_max, -1)} that its step
        // holds outside the gradient (the XQL authors' form), so the reported loss is not the
        // function the step descends; its gradient is held to numpy in tests/loss_fixtures.rs.
        let rescaled = module.ends_with(".value") && method.backend.typetag_name() == "xql";
        if rescaled || !parts.iter().any(|k| metrics.contains_key(*k)) {
            continue;
        }
        for (i, name) in module_params(&names, module).iter().enumerate() {
            let (shape, values) = base.tensor_any(name).expect("the tensor reads");
            // ±1 on three entries: a dense direction moves every hidden unit of every row, and
            // some of them always cross their kink within ±h.
            let mut u = vec![0.0_f32; values.len()];
            for _ in 0..3 {
                u[rng.gen_range(0..values.len())] = if rng.gen::<bool>() { 1.0 } else { -1.0 };
            }
            let moment = format!("optim.{module}.m1.{i}");
            let before = base.tensor_any(&moment).expect("the moment reads").1;
            let analytic: f64 = after[&moment]
                .iter()
                .zip(before)
                .zip(&u)
                .map(|((new, old), u)| {
                    (f64::from(*new) - BETA1 * f64::from(*old)) / (1.0 - BETA1) * f64::from(*u)
                })
                .sum();
            let metrics_at = |step: f32| {
                let mut w = CheckpointWriter::from_checkpoint(&base);
                let v: Vec<f32> = values.iter().zip(&u).map(|(x, u)| x + step * u).collect();
                w.tensor(name.clone(), shape, &v);
                w.write(&moved).expect("write");
                update_from(&moved).1
            };
            let agrees =
                |fd: f64| (fd - analytic).abs() <= 1e-3 + 1e-2 * analytic.abs().max(fd.abs());
            let (mut quotients, mut reads_actor) = (Vec::new(), false);
            for h in STEPS {
                let (plus, minus) = (metrics_at(h), metrics_at(-h));
                // A backend whose targets or advantages sample the policy (AWAC, SAC) makes
                // the actor's loss weights depend on the actor too; they are constants of the
                // actor's step, so differences through the whole update are no check of it.
                // Such a policy read moves what the critic and value steps report. Both actor
                // objectives have their own gradient tests (ipl-core's nn tests: the weighted
                // likelihood and the reparameterised loss against central differences).
                let others = |m: &crate::core::Metrics| {
                    [
                        "preference_loss",
                        "regularizer",
                        "td_loss",
                        "value_loss",
                        "reward",
                    ]
                    .map(|k| m.get(k).copied())
                };
                if module == "actor" && others(&plus) != others(&metrics) {
                    reads_actor = true;
                    break;
                }
                let fd = (loss(&plus) - loss(&minus)) / (2.0 * f64::from(h));
                quotients.push(fd);
                if agrees(fd) {
                    break;
                }
            }
            if reads_actor {
                continue;
            }
            assert!(
                quotients.last().copied().is_some_and(agrees),
                "{label}: {module}'s step on {name}: gradient along a sparse random direction \
                 {analytic}, against central differences of {parts:?} {quotients:?} (h = {STEPS:?})"
            );
            checked += 1;
        }
    }
    let _ = std::fs::remove_file(&start);
    let _ = std::fs::remove_file(&moved);
    assert!(
        checked > 0,
        "{label}: no network's step could be checked against its reported loss"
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
    // and each update that succeeds counts once (schedules and target periods read the count)
    for n in 1..=3 {
        agent
            .update(&random_batch(&mut rng, 2, 4, 8))
            .unwrap_or_else(|e| panic!("{label}: {e}"));
        assert_eq!(agent.steps(), n, "{label}: steps after {n} updates");
    }
}
