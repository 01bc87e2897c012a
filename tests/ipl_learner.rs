//! The inverse preference learner: the reference's numbers (parameter counts, ln 2 at
//! initialisation), what one update may and may not change, determinism, checkpoints, validation.

use ipl::algos::config::{IplConfig, IqlConfig, NetworkConfig, RewardModelConfig, TdConfig};
use ipl::algos::flatten::{concat_rows, flatten};
use ipl::algos::methods::{ipl_iql, mr_iql, IplIql};
use ipl::core::nn::dfdx::shapes::HasShape;
use ipl::core::nn::Mlp;
use ipl::core::{
    AdvantageWeighted, AgentInit, Batch, Call, IplError, Known, OfflineRL, PolicyExtraction,
    StepData, ValueUpdate, L2,
};
use ipl::testing::random_batch_shaped;
use rand::{Rng, SeedableRng};

fn net(hidden: Vec<usize>) -> NetworkConfig {
    NetworkConfig {
        hidden,
        ..NetworkConfig::default()
    }
}

fn ipl_with(hidden: Vec<usize>, obs: usize, act: usize, seed: u64) -> IplIql {
    let cfg = IplConfig {
        network: net(hidden),
        ..IplConfig::default()
    };
    let init = AgentInit {
        obs_dim: obs,
        act_dim: act,
        seed,
    };
    let l2 = L2 {
        replay_weight: Some(0.5),
    };
    ipl_iql(cfg, IqlConfig::default(), l2, init).unwrap()
}

#[test]
fn parameter_counts_equal_the_papers() {
    // docs/algorithm.md §8.1: twin critics + V + Gaussian actor (+ reward net for MR).
    assert_eq!(
        ipl_with(vec![256, 256], 11, 3, 0).num_params(),
        278_537,
        "IPL-IQL hopper"
    );
    assert_eq!(
        ipl_with(vec![256, 256], 17, 6, 0).num_params(),
        286_991,
        "IPL-IQL walker2d"
    );
    assert_eq!(
        ipl_with(vec![256; 3], 39, 4, 0).num_params(),
        571_147,
        "IPL-IQL MetaWorld"
    );
    assert_eq!(
        ipl_with(vec![64, 64], 39, 4, 0).num_params(),
        27_851,
        "IPL-IQL [64, 64] MetaWorld"
    );
    let mr = |hidden: Vec<usize>, obs, act| {
        let td = TdConfig {
            network: net(hidden.clone()),
            ..TdConfig::default()
        };
        let reward = RewardModelConfig {
            hidden,
            ..RewardModelConfig::default()
        };
        mr_iql(
            td,
            IqlConfig::default(),
            reward,
            AgentInit {
                obs_dim: obs,
                act_dim: act,
                seed: 0,
            },
        )
        .unwrap()
        .num_params()
    };
    assert_eq!(mr(vec![256, 256], 11, 3), 348_426, "MR hopper");
    assert_eq!(mr(vec![256, 256], 17, 6), 359_184, "MR walker2d");
    assert_eq!(mr(vec![256; 3], 39, 4), 714_252, "MR MetaWorld");
    assert_eq!(mr(vec![35, 35], 39, 4), 14_012, "MR [35, 35] MetaWorld");
}

/// A random batch: `pairs` pairs of `seg`-step segments and `replay` transitions without a
/// reward, labels 0, ½, 1 in turn or all `label`.
fn batch(
    rng: &mut impl Rng,
    obs: usize,
    act: usize,
    pairs: usize,
    seg: usize,
    replay: usize,
    label: Option<f32>,
) -> Batch {
    let mut b = random_batch_shaped(rng, obs, act, pairs, seg, replay);
    if let (Some(l), Some(p)) = (label, b.preference.as_mut()) {
        p.label.fill(l);
    }
    if let Some(r) = b.replay.as_mut() {
        r.reward = None;
    }
    b
}

fn zero_output_layer(m: &mut Mlp) {
    let mut params = m.params_mut();
    let k = params.len();
    for p in params.iter_mut().skip(k - 2) {
        let n = p.as_vec().len();
        p.copy_from(&vec![0.0; n]);
    }
}

#[test]
fn preference_loss_at_initialisation_on_ties_is_ln2() {
    let mut agent = ipl_with(vec![32, 32], 5, 2, 1);
    let (ac, iql) = agent.parts_mut();
    zero_output_layer(&mut ac.critic);
    zero_output_layer(&mut ac.target_critic);
    zero_output_layer(iql.value_mut());
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
    let m = agent
        .update(&batch(&mut rng, 5, 2, 8, 10, 32, Some(0.5)))
        .unwrap();
    assert!(
        (m["preference_loss"] - std::f64::consts::LN_2).abs() < 1e-4,
        "preference_loss {}",
        m["preference_loss"]
    );
    assert!(
        m["regularizer"].abs() < 1e-12,
        "zero critics and V give zero implicit rewards"
    );
}

/// Makes every member compute `Q(x) = 0.1·Σ_i x_i` on non-negative inputs: first-layer
/// weights 0.1, later layers 1/fan-in, biases 0 (ReLU is the identity on what it sees).
fn sum_network(m: &mut Mlp) {
    let mut params = m.params_mut();
    for (k, p) in params.iter_mut().enumerate() {
        let (_, fan_in, _) = *p.shape();
        let value = match (k % 2, k / 2) {
            (1, _) => 0.0,
            (_, 0) => 0.1,
            _ => 1.0 / fan_in as f32,
        };
        let n = p.as_vec().len();
        p.copy_from(&vec![value; n]);
    }
}

#[test]
fn preference_loss_at_initialisation_on_asymmetric_labels_is_the_hand_computed_one() {
    // With V = 0 the implicit reward is Q(s, a) = 0.1·(Σ s + Σ a), so the logit of pair i is
    // R₂ − R₁ over each segment's S − 1 transitions, and the loss BCE(R₂ − R₁, y) with y =
    // P(segment 2 preferred). The labels are not ties: a flipped sign gives another number.
    let (obs, act, pairs, seg) = (5, 2, 8, 10);
    let mut agent = ipl_with(vec![6, 4], obs, act, 1);
    let (ac, iql) = agent.parts_mut();
    sum_network(&mut ac.critic);
    zero_output_layer(iql.value_mut());
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
    let mut b = batch(&mut rng, obs, act, pairs, seg, 0, None);
    let labels: [f32; 8] = [1.0, 0.0, 1.0, 1.0, 0.0, 1.0, 0.0, 1.0];
    let p = b.preference.as_mut().unwrap();
    for a in [&mut p.obs_1, &mut p.action_1, &mut p.obs_2, &mut p.action_2] {
        a.mapv_inplace(f32::abs);
    }
    p.label.assign(&ndarray::arr1(&labels));
    let segment_return = |o: &ndarray::Array3<f32>, a: &ndarray::Array3<f32>, i: usize| -> f64 {
        let s = ndarray::s![i, ..seg - 1, ..];
        0.1 * (o.slice(s).sum() as f64 + a.slice(s).sum() as f64)
    };
    let bce =
        |logit: f64, y: f64| y * (1.0 + (-logit).exp()).ln() + (1.0 - y) * (1.0 + logit.exp()).ln();
    let (mut want, mut flipped) = (0.0, 0.0);
    for (i, &y) in labels.iter().enumerate() {
        let y = f64::from(y);
        let logit =
            segment_return(&p.obs_2, &p.action_2, i) - segment_return(&p.obs_1, &p.action_1, i);
        want += bce(logit, y) / pairs as f64;
        flipped += bce(-logit, y) / pairs as f64;
    }
    let m = agent.update(&b).unwrap();
    assert!(
        (m["preference_loss"] - want).abs() < 1e-4 * want,
        "preference_loss {} vs {want}",
        m["preference_loss"]
    );
    assert!(
        (flipped - want).abs() > 0.1,
        "the fixture tells the signs apart: {flipped} vs {want}"
    );
}

fn params(m: &Mlp) -> Vec<Vec<f32>> {
    m.params().iter().map(|p| p.as_vec()).collect()
}

#[test]
fn one_update_moves_what_it_should_and_nothing_else() {
    let mut agent = ipl_with(vec![16, 16], 4, 2, 3);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
    let b = batch(&mut rng, 4, 2, 4, 6, 16, None);
    let before = agent.clone();
    agent.update(&b).unwrap();
    let (old, new) = (before.actor_critic(), agent.actor_critic());
    for (i, (x, y)) in params(&old.critic)
        .iter()
        .zip(params(&new.critic))
        .enumerate()
    {
        assert!(x != &y, "critic param {i} did not change");
    }
    // the mean network's tensors, then log σ
    let (a0, a1) = (old.actor.params(), new.actor.params());
    assert_eq!(a0.len(), 7);
    for (i, (x, y)) in a0.iter().zip(&a1).enumerate() {
        assert_ne!(x.as_vec(), y.as_vec(), "actor param {i} did not change");
    }
    // targets move only by Polyak: Q̄' = (1 − τ)·Q̄ + τ·Q'
    let tau = agent.config().network.tau as f32;
    for ((t0, t1), q1) in params(&old.target_critic)
        .iter()
        .zip(params(&new.target_critic))
        .zip(params(&new.critic))
    {
        for k in 0..t0.len() {
            let want = (1.0 - tau) * t0[k] + tau * q1[k];
            assert!(
                (t1[k] - want).abs() < 1e-6,
                "target moved by more than Polyak"
            );
        }
    }
    // V moves only by its own expectile step: replaying that step alone on the same data gives
    // the same V, so nothing from the implicit reward reached it.
    let mut iql = before.backend().clone();
    let flat = flatten(b.preference.as_ref(), b.replay.as_ref());
    let sa = flat.obs_action();
    let q_target = old.target_min(&sa, flat.layout.len()).unwrap();
    let step = StepData {
        obs: &flat.obs,
        action: &flat.action,
        next_obs: &flat.next_obs,
        discount: &flat.discount,
        layout: flat.layout,
        q_target: &q_target,
    };
    let mut rng2 = old.rng.clone();
    let mut call = Call {
        step: &step,
        nets: old.nets(),
        rng: &mut rng2,
    };
    iql.update_value(&mut call).unwrap();
    assert_eq!(
        params(iql.value()),
        params(agent.backend().value()),
        "V changed beyond its own step"
    );
}

#[test]
fn same_seed_same_parameters_after_100_updates() {
    let run = |seed: u64| {
        let mut agent = ipl_with(vec![16, 16], 4, 2, seed);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        for _ in 0..100 {
            agent
                .update(&batch(&mut rng, 4, 2, 4, 6, 16, None))
                .unwrap();
        }
        let ac = agent.actor_critic();
        (
            params(&ac.critic),
            ac.actor
                .params()
                .iter()
                .map(|p| p.as_vec())
                .collect::<Vec<_>>(),
            params(agent.backend().value()),
        )
    };
    assert_eq!(run(5), run(5), "two runs with one seed differ");
    assert_ne!(run(5).0, run(6).0, "the seed has no effect");
}

#[test]
fn save_load_gives_identical_actions_and_next_update() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("agent.safetensors");
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let mut agent = ipl_with(vec![16, 16], 4, 2, 7);
    for _ in 0..5 {
        agent
            .update(&batch(&mut rng, 4, 2, 4, 6, 16, None))
            .unwrap();
    }
    agent.save(&path).unwrap();
    let mut restored = ipl_with(vec![16, 16], 4, 2, 99);
    restored.load(&path).unwrap();
    let obs: Vec<f32> = (0..12).map(|i| (i as f32 * 0.3).sin()).collect();
    assert_eq!(
        agent.act(&obs, true).unwrap(),
        restored.act(&obs, true).unwrap()
    );
    assert_eq!(
        agent.act(&obs, false).unwrap(),
        restored.act(&obs, false).unwrap(),
        "RNG state restored"
    );
    let next = batch(&mut rng, 4, 2, 4, 6, 16, None);
    assert_eq!(
        agent.update(&next).unwrap(),
        restored.update(&next).unwrap()
    );
    assert_eq!(
        params(&agent.actor_critic().critic),
        params(&restored.actor_critic().critic)
    );
    // a checkpoint of another shape is refused and leaves the agent untouched
    let mut other = ipl_with(vec![8, 8], 4, 2, 1);
    let before = params(&other.actor_critic().critic);
    let err = other.load(&path).unwrap_err();
    assert!(matches!(err, IplError::Checkpoint { .. }), "{err}");
    assert_eq!(before, params(&other.actor_critic().critic));
}

#[test]
fn bad_batches_are_errors_not_nan() {
    let mut agent = ipl_with(vec![8], 4, 2, 1);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let mut b = batch(&mut rng, 4, 2, 2, 4, 8, None);
    b.preference.as_mut().unwrap().obs_2[[1, 2, 3]] = f32::NAN;
    let err = agent.update(&b).unwrap_err().to_string();
    assert!(err.contains("obs_2") && err.contains("finite"), "{err}");
    let wrong = batch(&mut rng, 5, 2, 2, 4, 8, None);
    assert!(matches!(agent.update(&wrong), Err(IplError::Shape { .. })));
    let no_pref = Batch {
        preference: None,
        ..batch(&mut rng, 4, 2, 2, 4, 8, None)
    };
    assert!(matches!(
        agent.update(&no_pref),
        Err(IplError::InvalidConfig { .. })
    ));
    assert_eq!(agent.steps(), 0, "a refused batch is not an update");
}

#[test]
fn an_update_that_overflows_is_a_divergence_error_naming_the_metric_and_step() {
    let mut agent = ipl_with(vec![8], 4, 2, 1);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    agent.update(&batch(&mut rng, 4, 2, 2, 4, 8, None)).unwrap();
    // critic weights of 1e30: Q overflows f32, so the update's metrics are not finite
    for p in agent.parts_mut().0.critic.params_mut() {
        let huge = vec![1e30; p.as_vec().len()];
        p.copy_from(&huge);
    }
    match agent.update(&batch(&mut rng, 4, 2, 2, 4, 8, None)) {
        Err(IplError::Diverged {
            metric,
            value,
            step,
        }) => {
            assert!(!value.is_finite(), "{metric} = {value}");
            assert_eq!(step, 2, "the update counter when it happened");
        }
        other => panic!("expected a divergence error, got {other:?}"),
    }
}

#[test]
fn invalid_hyper_parameters_are_rejected_before_training() {
    const SMALL: AgentInit = AgentInit {
        obs_dim: 4,
        act_dim: 2,
        seed: 0,
    };
    let bad_lambda = IplConfig {
        lambda: -0.1,
        ..IplConfig::default()
    };
    let err = ipl_iql(bad_lambda, IqlConfig::default(), L2::default(), SMALL)
        .unwrap_err()
        .to_string();
    assert!(err.contains("ipl.lambda"), "{err}");
    for tau in [0.0, 1.0, 1.5] {
        let iql = IqlConfig {
            expectile: tau,
            ..IqlConfig::default()
        };
        let err = ipl_iql(IplConfig::default(), iql, L2::default(), SMALL)
            .unwrap_err()
            .to_string();
        assert!(err.contains("iql.expectile"), "{err}");
    }
    let clip_without_lambda = IplConfig {
        lambda: 0.0,
        target_clipping: true,
        ..IplConfig::default()
    };
    assert!(ipl_iql(
        clip_without_lambda,
        IqlConfig::default(),
        L2::default(),
        SMALL
    )
    .is_err());
    let no_layers = IplConfig {
        network: net(vec![]),
        ..IplConfig::default()
    };
    assert!(
        ipl_iql(no_layers, IqlConfig::default(), L2::default(), SMALL)
            .unwrap_err()
            .to_string()
            .contains("network.hidden")
    );
    let bad_weight = IplConfig {
        policy_replay_weight: Some(1.5),
        ..IplConfig::default()
    };
    assert!(ipl_iql(bad_weight, IqlConfig::default(), L2::default(), SMALL).is_err());
    let unknown = serde_json::from_str::<IplConfig>(r#"{"lambda": 0.5, "lamda": 1.0}"#);
    assert!(unknown.unwrap_err().to_string().contains("lamda"));
}

/// What the learner handed to `advantage`: the rows and the critics' `Q(s, a)`.
#[derive(Debug, Clone)]
struct Seen {
    obs: Vec<f32>,
    action: Vec<f32>,
    q_online: Option<Vec<f32>>,
}

/// A backend that records what the learner hands to `advantage`.
#[derive(Debug, Clone, Default)]
struct AdvantageSpy {
    seen: Option<Seen>,
}

impl ValueUpdate for AdvantageSpy {
    fn name(&self) -> &'static str {
        "spy"
    }

    fn target_value(&mut self, call: &mut Call<'_>) -> ipl::core::Result<Vec<f32>> {
        let step = call.step;
        // V_targ(s') = the sum of s' (a row-dependent value, so that γ·V does not cancel in
        // the difference of two segments' returns)
        let n = step.len();
        let width = step.next_obs.len() / n.max(1);
        Ok(step
            .next_obs
            .chunks(width.max(1))
            .map(|o| o.iter().sum())
            .collect())
    }

    fn policy(&mut self) -> PolicyExtraction<'_> {
        PolicyExtraction::WeightedLikelihood(self)
    }
}

impl AdvantageWeighted for AdvantageSpy {
    fn advantage(&mut self, call: &mut Call<'_>, known: Known<'_>) -> ipl::core::Result<Vec<f32>> {
        let step = call.step;
        self.seen = Some(Seen {
            obs: step.obs.to_vec(),
            action: step.action.to_vec(),
            q_online: known.q.map(<[f32]>::to_vec),
        });
        Ok(vec![0.0; step.len()])
    }

    fn weights(&self, advantages: &[f32]) -> Vec<f32> {
        vec![1.0; advantages.len()]
    }
}

fn spy_learner(
    obs: usize,
    act: usize,
) -> ipl::algos::InversePreference<AdvantageSpy, ipl::core::BradleyTerry, ipl::core::L2> {
    let cfg = IplConfig {
        network: net(vec![8, 8]),
        ..IplConfig::default()
    };
    let init = AgentInit {
        obs_dim: obs,
        act_dim: act,
        seed: 2,
    };
    ipl::algos::InversePreference::new(
        cfg,
        init,
        |_, _, _| Ok(AdvantageSpy::default()),
        ipl::core::BradleyTerry,
        ipl::core::L2 {
            replay_weight: Some(0.5),
        },
    )
    .unwrap()
}

/// The ensemble's `Q(s, a)` on `[s, a]` rows, row-major `[E, N]`.
fn critic_values(net: &Mlp, sa: &[f32], n: usize) -> Vec<f32> {
    let dev = ipl::core::nn::Cpu::default();
    net.forward(net.shared_input(&dev, sa, n).unwrap())
        .unwrap()
        .as_vec()
}

#[test]
fn the_actor_step_gets_the_critics_q_from_before_their_step() {
    let (obs, act) = (3, 2);
    let mut agent = spy_learner(obs, act);
    let before = agent.actor_critic().critic.clone();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(8);
    agent
        .update(&batch(&mut rng, obs, act, 4, 3, 6, None))
        .unwrap();
    let Seen {
        obs: o,
        action: a,
        q_online,
    } = agent.backend().seen.clone().expect("advantage was called");
    let q = q_online.expect("the learner hands the backend its Q(s, a)");
    let n = q.len();
    let sa = concat_rows(&o, obs, &a, act);
    let mean_q = |net: &Mlp| -> Vec<f32> {
        let v = critic_values(net, &sa, n);
        let e = net.ensemble();
        (0..n)
            .map(|i| (0..e).map(|m| v[m * n + i]).sum::<f32>() / e as f32)
            .collect()
    };
    let (pre, post) = (mean_q(&before), mean_q(&agent.actor_critic().critic));
    for i in 0..n {
        assert!(
            (q[i] - pre[i]).abs() < 1e-5,
            "row {i}: {} vs {}",
            q[i],
            pre[i]
        );
    }
    assert!(
        q.iter().zip(&post).any(|(x, y)| (x - y).abs() > 1e-4),
        "the critics did not move, so the test cannot tell before from after"
    );
}

#[test]
fn preference_logits_are_differences_of_implicit_returns_with_the_backends_v() {
    let (obs, act, pairs, seg) = (3, 2, 4, 3);
    let mut agent = spy_learner(obs, act);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
    let p = batch(&mut rng, obs, act, pairs, seg, 0, None)
        .preference
        .unwrap();
    let (e, logits) = agent.preference_logits(&p).unwrap();
    let critic = &agent.actor_critic().critic;
    assert_eq!((e, logits.len()), (critic.ensemble(), e * pairs));
    // Σ_t Q_m(s_t, a_t) − γ·V(s_{t+1}) over the S − 1 transitions, V(s') = Σ s' as the spy says
    let implicit_return = |o: &ndarray::Array3<f32>,
                           a: &ndarray::Array3<f32>,
                           b: usize,
                           m: usize| {
        let steps = |x: &ndarray::Array3<f32>| {
            x.slice(ndarray::s![b, ..seg - 1, ..])
                .iter()
                .copied()
                .collect::<Vec<f32>>()
        };
        let sa = concat_rows(&steps(o), obs, &steps(a), act);
        let q = critic_values(critic, &sa, seg - 1);
        (0..seg - 1)
            .map(|t| q[m * (seg - 1) + t] - p.discount * o.slice(ndarray::s![b, t + 1, ..]).sum())
            .sum::<f32>()
    };
    for m in 0..e {
        for b in 0..pairs {
            let want = implicit_return(&p.obs_2, &p.action_2, b, m)
                - implicit_return(&p.obs_1, &p.action_1, b, m);
            let got = logits[m * pairs + b];
            assert!(
                (got - want).abs() < 1e-4,
                "member {m} pair {b}: {got} vs {want}"
            );
        }
    }
}
