//! The reward sources against values recomputed here, row by row, from their networks' forward
//! passes: segment-return logits, the ensemble's mean reward, the oracle's refusals, MR's
//! training phase, the PEBBLE fit's minibatches, stopping rule and metrics, and checkpoints.

use super::*;
use crate::flatten::flatten;
use ipl_core::Transitions;
use ndarray::{s, Array1, Array2, Array3, Zip};

const OBS: usize = 3;
const ACT: usize = 2;
const STEPS: usize = 4;

/// `b` pairs of `STEPS` steps with distinct, deterministic observations and actions.
fn pairs(labels: &[f32]) -> PreferenceBatch {
    let b = labels.len();
    let seg = |cols: usize, phase: f32| {
        Array3::from_shape_fn((b, STEPS, cols), |(i, t, k)| {
            (((i * STEPS + t) * cols + k) as f32 * 0.37 + phase).sin()
        })
    };
    PreferenceBatch {
        obs_1: seg(OBS, 0.0),
        action_1: seg(ACT, 1.0),
        obs_2: seg(OBS, 2.0),
        action_2: seg(ACT, 3.0),
        label: Array1::from(labels.to_vec()),
        discount: 0.99,
    }
}

fn dataset(p: &PreferenceBatch) -> PreferenceDataset {
    PreferenceDataset::new(
        p.obs_1.clone(),
        p.action_1.clone(),
        p.obs_2.clone(),
        p.action_2.clone(),
        p.label.clone(),
    )
    .unwrap()
}

fn ensemble(members: usize, batch: usize, max_epochs: usize, target: f32) -> RewardEnsemble {
    let cfg = RewardEnsembleConfig {
        members,
        hidden: vec![8],
        lr: 1e-2,
        batch,
        max_epochs,
        target_accuracy: target,
        ..RewardEnsembleConfig::default()
    };
    RewardEnsemble::new(cfg, OBS, ACT, &mut Rng::seed_from_u64(3)).unwrap()
}

fn markovian(reward_steps: u64) -> MarkovianReward {
    let cfg = RewardModelConfig {
        hidden: vec![8],
        lr: 1e-2,
        reward_steps,
    };
    MarkovianReward::new(cfg, OBS, ACT, &mut Rng::seed_from_u64(4)).unwrap()
}

/// Every member's reward of one `[s, a]` row, by a forward pass of that row alone.
fn row_rewards(net: &Mlp, s: &[f32], a: &[f32]) -> Vec<f32> {
    let dev = Cpu::default();
    let row: Vec<f32> = s.iter().chain(a).copied().collect();
    net.forward(net.shared_input(&dev, &row, 1).unwrap())
        .unwrap()
        .as_vec()
}

/// `[E, B]` logits `Σ_t r̂_e(seg 2) − Σ_t r̂_e(seg 1)`, one step at a time.
fn logits_by_hand(net: &Mlp, p: &PreferenceBatch) -> Vec<f32> {
    let (e, b) = (net.ensemble(), p.pairs());
    let mut out = vec![0f32; e * b];
    for q in 0..b {
        for t in 0..STEPS {
            let step = |obs: &Array3<f32>, act: &Array3<f32>| {
                let s: Vec<f32> = (0..OBS).map(|k| obs[[q, t, k]]).collect();
                let a: Vec<f32> = (0..ACT).map(|k| act[[q, t, k]]).collect();
                row_rewards(net, &s, &a)
            };
            let (r1, r2) = (step(&p.obs_1, &p.action_1), step(&p.obs_2, &p.action_2));
            for m in 0..e {
                out[m * b + q] += r2[m] - r1[m];
            }
        }
    }
    out
}

/// Bradley-Terry's BCE of one logit `l` of `P(2 ≻ 1)` against label `y`: `softplus(l) − y·l`.
fn bce(l: f32, y: f32) -> f64 {
    let l = f64::from(l);
    l.max(0.0) + (-l.abs()).exp().ln_1p() - f64::from(y) * l
}

/// `Σ_members mean_pairs BCE` of `[E, B]` logits.
fn summed_bce(logits: &[f32], labels: &[f32]) -> f64 {
    let b = labels.len();
    logits
        .iter()
        .enumerate()
        .map(|(i, &l)| bce(l, labels[i % b]))
        .sum::<f64>()
        / b as f64
}

/// `(correct, decided)` over members and non-tied pairs: a logit is right when its sign
/// matches the label's side.
fn accuracy_counts(logits: &[f32], labels: &[f32]) -> (usize, usize) {
    let b = labels.len();
    let decided: Vec<(f32, f32)> = logits
        .iter()
        .enumerate()
        .map(|(i, &l)| (l, labels[i % b]))
        .filter(|&(_, y)| y != 0.5)
        .collect();
    let correct = decided
        .iter()
        .filter(|&&(l, y)| (l > 0.0) == (y > 0.5))
        .count();
    (correct, decided.len())
}

fn close(got: f64, want: f64, what: &str) {
    assert!(
        (got - want).abs() <= 1e-5 * want.abs().max(1.0),
        "{what}: {got} against {want}"
    );
}

fn params(net: &Mlp) -> Vec<Vec<f32>> {
    net.params().iter().map(|p| p.as_vec()).collect()
}

#[test]
fn pair_logits_are_each_members_segment_return_difference() {
    let p = pairs(&[1.0, 0.0, 0.5]);
    let ens = ensemble(2, 64, 1, 0.95);
    let mr = markovian(10);
    for (what, source, net) in [
        ("ensemble", &ens as &dyn RewardSource, ens.net()),
        ("mr", &mr as &dyn RewardSource, mr.net()),
    ] {
        let (e, got) = source.pair_logits(&p).unwrap();
        let want = logits_by_hand(net, &p);
        assert_eq!((e, got.len()), (net.ensemble(), want.len()), "{what}");
        for (k, (g, w)) in got.iter().zip(&want).enumerate() {
            close(f64::from(*g), f64::from(*w), &format!("{what} logit {k}"));
        }
    }
    assert_eq!(ens.net().ensemble(), 2);
}

#[test]
fn td_rewards_are_the_networks_and_the_ensembles_members_mean() {
    let n = 5;
    let rows = |cols: usize, phase: f32| {
        Array2::from_shape_fn((n, cols), |(i, k)| {
            ((i * cols + k) as f32 * 0.9 + phase).cos()
        })
    };
    let replay = Transitions {
        obs: rows(OBS, 0.0),
        action: rows(ACT, 1.0),
        next_obs: rows(OBS, 2.0),
        discount: Array1::from_elem(n, 0.99),
        reward: None,
        window: None,
    };
    let flat = flatten(None, Some(&replay));
    let sa = flat.obs_action();
    let (ens, mr) = (ensemble(3, 64, 1, 0.95), markovian(10));
    let (got_ens, got_mr) = (
        ens.rewards(&flat, &sa).unwrap(),
        mr.rewards(&flat, &sa).unwrap(),
    );
    assert_eq!((got_ens.len(), got_mr.len()), (n, n));
    for i in 0..n {
        let (s, a) = (replay.obs.row(i).to_vec(), replay.action.row(i).to_vec());
        let members = row_rewards(ens.net(), &s, &a);
        assert_eq!(members.len(), 3);
        let mean = members.iter().map(|r| f64::from(*r)).sum::<f64>() / 3.0;
        close(f64::from(got_ens[i]), mean, &format!("ensemble row {i}"));
        let r = row_rewards(mr.net(), &s, &a)[0];
        close(f64::from(got_mr[i]), f64::from(r), &format!("mr row {i}"));
    }
    // member_rewards is `[E, N]`: member 1's rewards come second
    let all = ens.member_rewards(&sa, n).unwrap();
    let s0 = replay.obs.row(0).to_vec();
    let a0 = replay.action.row(0).to_vec();
    close(
        f64::from(all[n]),
        f64::from(row_rewards(ens.net(), &s0, &a0)[1]),
        "member 1, row 0",
    );
}

#[test]
fn the_oracle_reads_the_replay_reward_and_refuses_batches_without_one() {
    let n = 3;
    let replay = Transitions {
        obs: Array2::zeros((n, OBS)),
        action: Array2::zeros((n, ACT)),
        next_obs: Array2::zeros((n, OBS)),
        discount: Array1::from_elem(n, 0.99),
        reward: Some(Array1::from(vec![1.5, -2.0, 0.25])),
        window: None,
    };
    let oracle = OracleReward;
    let flat = flatten(None, Some(&replay));
    assert_eq!(
        oracle.rewards(&flat, &flat.obs_action()).unwrap(),
        vec![1.5, -2.0, 0.25]
    );
    let unrewarded = Transitions {
        reward: None,
        ..replay.clone()
    };
    let p = pairs(&[1.0]);
    for flat in [
        flatten(None, Some(&unrewarded)),
        flatten(Some(&p), Some(&replay)),
    ] {
        let err = oracle.rewards(&flat, &flat.obs_action()).unwrap_err();
        assert!(err.to_string().contains("batch.replay.reward"), "{err}");
    }
    let err = oracle.pair_logits(&p).unwrap_err().to_string();
    assert!(err.contains("oracle"), "{err}");
    assert_eq!((oracle.name(), oracle.num_params()), ("oracle", 0));
}

#[test]
fn mr_trains_by_bradley_terry_during_its_reward_steps_only() {
    let mut mr = markovian(2);
    assert_eq!(mr.name(), "mr");
    // (5 + 1)·8 + (8 + 1)·1 parameters
    assert_eq!(mr.num_params(), 57);
    let p = pairs(&[1.0, 0.0, 0.5, 1.0]);
    let labels = p.label.to_vec();
    let batch = Batch {
        preference: Some(p.clone()),
        ..Batch::default()
    };
    let before = mr.pair_logits(&p).unwrap().1;
    let m = mr.update(&batch, 0).unwrap();
    let want = summed_bce(&before, &labels);
    close(m["reward_loss"], want, "reward_loss at step 0");
    let after = mr.pair_logits(&p).unwrap().1;
    assert!(
        summed_bce(&after, &labels) < want,
        "a step raised its own batch's loss"
    );
    mr.update(&batch, 1).unwrap();
    // from step 2 on: no metrics, no change, and no preference batch needed
    let trained = params(mr.net());
    for step in [2, 3, 100] {
        assert!(mr.update(&batch, step).unwrap().is_empty());
        assert!(mr.update(&Batch::default(), step).unwrap().is_empty());
    }
    assert_eq!(params(mr.net()), trained);
    let err = markovian(2)
        .update(&Batch::default(), 1)
        .unwrap_err()
        .to_string();
    assert!(err.contains("batch.preference"), "{err}");
}

/// One epoch over 5 pairs in minibatches of 2 (2, 2, 1 pairs), with a learning rate so small
/// that the reported loss and accuracy are those of the initial networks on each minibatch.
#[test]
fn a_fit_epoch_reports_the_minibatch_mean_of_the_summed_bce_and_the_decided_accuracy() {
    let p = pairs(&[1.0, 0.0, 0.5, 1.0, 0.0]);
    let labels = p.label.to_vec();
    let mut ens = ensemble(2, 2, 1, 0.95);
    ens.opt.set_lr(1e-12);
    let mut order: Vec<usize> = (0..5).collect();
    order.shuffle(&mut ens.rng.clone());
    let logits = logits_by_hand(ens.net(), &p);
    let (mut loss, mut correct, mut decided) = (0.0, 0, 0);
    for chunk in order.chunks(2) {
        let ls: Vec<f32> = (0..2)
            .flat_map(|m| chunk.iter().map(move |&q| (m, q)))
            .map(|(m, q)| logits[m * 5 + q])
            .collect();
        let ys: Vec<f32> = chunk.iter().map(|&q| labels[q]).collect();
        loss += summed_bce(&ls, &ys);
        let (c, d) = accuracy_counts(&ls, &ys);
        (correct, decided) = (correct + c, decided + d);
    }
    let m = ens.fit(&dataset(&p)).unwrap();
    close(m["reward_loss"], loss / 3.0, "reward_loss");
    close(
        m["reward_accuracy"],
        correct as f64 / decided as f64,
        "reward_accuracy",
    );
    assert_eq!(decided, 8, "two members × four decided pairs");
    assert_eq!((m["reward_epochs"], ens.epochs()), (1.0, 1));
}

/// Swaps pair `q`'s two segments, which negates its logits.
fn swap_segments(p: &mut PreferenceBatch, q: usize) {
    for (one, two) in [
        (&mut p.obs_1, &mut p.obs_2),
        (&mut p.action_1, &mut p.action_2),
    ] {
        Zip::from(one.slice_mut(s![q, .., ..]))
            .and(two.slice_mut(s![q, .., ..]))
            .for_each(std::mem::swap);
    }
}

/// The fit's accuracy on pairs whose logit signs the test sets: each pair is oriented (its two
/// segments swapped if need be) so that the one-member ensemble's logit has the wanted sign,
/// one pair has two identical segments (logit exactly 0, which counts as "segment 1"), one is
/// a tie. Right: three `l > 0, y = 1`, one `l < 0, y = 0`; wrong: one `l > 0, y = 0`, the
/// `l = 0, y = 1` pair: 4 of 6 decided, which a flipped or loosened comparison changes.
#[test]
fn fit_accuracy_counts_logit_signs_against_labels_over_decided_pairs() {
    let mut p = pairs(&[1.0, 1.0, 1.0, 0.0, 0.0, 1.0, 0.5]);
    let mut ens = ensemble(1, 64, 1, 0.95);
    ens.opt.set_lr(1e-12);
    let initial = logits_by_hand(ens.net(), &p);
    let positive = [true, true, true, true, false];
    for (q, &want_positive) in positive.iter().enumerate() {
        if (initial[q] > 0.0) != want_positive {
            swap_segments(&mut p, q);
        }
    }
    p.obs_2
        .slice_mut(s![5, .., ..])
        .assign(&p.obs_1.slice(s![5, .., ..]));
    p.action_2
        .slice_mut(s![5, .., ..])
        .assign(&p.action_1.slice(s![5, .., ..]));
    let logits = logits_by_hand(ens.net(), &p);
    for (q, &want_positive) in positive.iter().enumerate() {
        assert_eq!(
            logits[q] > 0.0,
            want_positive,
            "pair {q}: logit {}",
            logits[q]
        );
        assert_ne!(logits[q], 0.0);
    }
    assert_eq!(logits[5], 0.0);
    assert_eq!(accuracy_counts(&logits, &p.label.to_vec()), (4, 6));
    let m = ens.fit(&dataset(&p)).unwrap();
    assert_eq!(m["reward_accuracy"], 4.0 / 6.0);
}

#[test]
fn fit_runs_until_the_target_accuracy_or_the_epoch_cap_and_counts_epochs_over_rounds() {
    // pairs 0 and 1 are the same segments with opposite labels: no network gets both right,
    // so an accuracy of 1 is out of reach and every round runs its cap
    let mut p = pairs(&[1.0, 0.0, 1.0, 0.0]);
    for a in [&mut p.obs_1, &mut p.action_1, &mut p.obs_2, &mut p.action_2] {
        let first = a.index_axis(ndarray::Axis(0), 0).to_owned();
        a.index_axis_mut(ndarray::Axis(0), 1).assign(&first);
    }
    let data = dataset(&p);
    let mut capped = ensemble(2, 64, 3, 1.0);
    let m = capped.fit(&data).unwrap();
    assert_eq!(m["reward_epochs"], 3.0);
    assert!(m["reward_accuracy"] < 1.0);
    capped.fit(&data).unwrap();
    assert_eq!(capped.epochs(), 6);
    // a target the first epoch reaches stops the round there
    let mut easy = ensemble(2, 64, 5, 0.01);
    let (correct, _) = accuracy_counts(&logits_by_hand(easy.net(), &p), &p.label.to_vec());
    assert!(
        correct > 0,
        "the test needs one right logit at initialisation"
    );
    assert_eq!(easy.fit(&data).unwrap()["reward_epochs"], 1.0);
    // only ties: nothing is decided and the accuracy counts as reached
    let ties = dataset(&pairs(&[0.5, 0.5]));
    let m = ensemble(2, 64, 5, 1.0).fit(&ties).unwrap();
    assert_eq!((m["reward_accuracy"], m["reward_epochs"]), (1.0, 1.0));
}

#[test]
fn fit_feedback_is_a_fit_on_the_whole_buffer() {
    let p = pairs(&[1.0, 0.0, 0.5, 1.0, 0.0]);
    let (mut a, mut b) = (ensemble(2, 2, 3, 0.99), ensemble(2, 2, 3, 0.99));
    let ma = a.fit(&dataset(&p)).unwrap();
    let mb = b.fit_feedback(&p).unwrap();
    assert_eq!(ma, mb);
    assert_eq!(params(a.net()), params(b.net()));
    assert_ne!(params(a.net()), params(ensemble(2, 2, 3, 0.99).net()));
    assert_eq!(a.name(), "pebble");
    assert_eq!(a.num_params(), a.net().num_params());
    assert_eq!(a.num_params(), 2 * 57);
}

#[test]
fn checkpoints_restore_the_networks_moments_shuffle_rng_and_epochs() {
    let dir = std::env::temp_dir().join(format!("ipl-reward-ckpt-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("reward.safetensors");
    let p = pairs(&[1.0, 0.0, 0.5, 1.0, 0.0]);
    let data = dataset(&p);
    let mut ens = ensemble(2, 2, 2, 0.99);
    ens.fit(&data).unwrap();
    let mut w = CheckpointWriter::new();
    ens.save(&mut w);
    w.write(&path).unwrap();
    let mut restored =
        RewardEnsemble::new(ens.cfg.clone(), OBS, ACT, &mut Rng::seed_from_u64(99)).unwrap();
    restored
        .load(&CheckpointReader::open(&path).unwrap())
        .unwrap();
    assert_eq!(restored.epochs(), ens.epochs());
    // the next round (shuffles and Adam steps) is the same from the restored state
    assert_eq!(restored.fit(&data).unwrap(), ens.fit(&data).unwrap());
    assert_eq!(params(restored.net()), params(ens.net()));

    let mut mr = markovian(10);
    let batch = Batch {
        preference: Some(p),
        ..Batch::default()
    };
    mr.update(&batch, 0).unwrap();
    let mut w = CheckpointWriter::new();
    mr.save(&mut w);
    w.write(&path).unwrap();
    let mut other =
        MarkovianReward::new(mr.cfg.clone(), OBS, ACT, &mut Rng::seed_from_u64(98)).unwrap();
    other.load(&CheckpointReader::open(&path).unwrap()).unwrap();
    assert_eq!(params(other.net()), params(mr.net()));
    assert_eq!(
        other.update(&batch, 1).unwrap(),
        mr.update(&batch, 1).unwrap()
    );
    assert_eq!(params(other.net()), params(mr.net()));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_reward_table_without_a_name_is_the_markovian_mlp_and_a_named_one_the_registered_model() {
    use crate::methods::{LearnerConfig, MethodConfig};
    let method = |reward: &str| -> MethodConfig {
        let text = format!(
            r#"{{"learner": {{"name": "mr", "reward": {reward}}}, "backend": {{"name": "iql"}}}}"#
        );
        serde_json::from_str(&text).unwrap_or_else(|e| panic!("{reward}: {e}"))
    };
    let unnamed = method(r#"{"hidden": [8], "reward_steps": 7}"#);
    let LearnerConfig::Mr { reward, .. } = &unnamed.learner else {
        panic!("an mr learner")
    };
    assert_eq!(reward.name(), "mr");
    let mr: RewardModelConfig = reward.view("mr").unwrap();
    assert_eq!((mr.hidden, mr.reward_steps), (vec![8], 7));
    assert_eq!(unnamed.label(), "MR-IQL");
    assert_eq!(
        unnamed,
        method(r#"{"name": "mr", "hidden": [8], "reward_steps": 7}"#)
    );
    let brex = method(r#"{"name": "brex", "features": 16}"#);
    assert_eq!(brex.label(), "B-REX-IQL");
    let agent = brex
        .build(ipl_core::AgentInit {
            obs_dim: OBS,
            act_dim: ACT,
            seed: 1,
        })
        .unwrap();
    // the reward model's parameters count with the learner's: B-REX's are its 16 weights
    let oracle: MethodConfig =
        serde_json::from_str(r#"{"learner": {"name": "oracle"}, "backend": {"name": "iql"}}"#)
            .unwrap();
    let init = ipl_core::AgentInit {
        obs_dim: OBS,
        act_dim: ACT,
        seed: 1,
    };
    assert_eq!(
        agent.num_params(),
        oracle.build(init).unwrap().num_params() + 16
    );
    // an unknown field of a named model is refused, naming it
    let err = serde_json::from_str::<MethodConfig>(
        r#"{"learner": {"name": "mr", "reward": {"name": "brex", "hidden": [8]}}, "backend": "iql"}"#,
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("hidden"), "{err}");
}

#[test]
fn pairs_of_other_widths_are_refused_before_a_reward_model_reads_them() {
    use crate::methods::MethodConfig;
    for reward in [
        r#"{"name": "brex", "chain": 100, "burn_in": 10}"#,
        r#"{"name": "nmr", "embed": [4], "hidden": 2, "head": [2]}"#,
    ] {
        let text =
            format!(r#"{{"learner": {{"name": "mr", "reward": {reward}}}, "backend": "iql"}}"#);
        let method: MethodConfig = serde_json::from_str(&text).unwrap();
        let init = ipl_core::AgentInit {
            obs_dim: OBS + 1,
            act_dim: ACT,
            seed: 1,
        };
        let mut agent = method.build(init).unwrap();
        let p = pairs(&[1.0, 0.0]);
        let err = agent.feedback_added(&p).unwrap_err();
        assert!(matches!(err, IplError::Shape { .. }), "{reward}: {err}");
        assert!(err.to_string().contains("feedback pairs"), "{err}");
        let batch = Batch {
            preference: Some(p),
            ..Batch::default()
        };
        assert!(
            matches!(agent.update(&batch), Err(IplError::Shape { .. })),
            "{reward}"
        );
        assert_eq!(agent.steps(), 0);
    }
}
