//! IPL on K-way rankings (the paper's appendix "IPL with Rankings"): the ranking update with
//! K = 2 is the pairwise update with hard labels, and IPL-IQL learns the built-in task from
//! scripted 4-way rankings alone.

use ipl::algos::config::{IplConfig, IqlConfig, NetworkConfig};
use ipl::algos::flatten::concat_rows;
use ipl::algos::value_net::Iql;
use ipl::algos::InversePreference;
use ipl::builtin::{evaluate_agent, BuiltinData};
use ipl::core::{
    AgentInit, Batch, BradleyTerry, IplError, OfflineRL, PlackettLuce, PreferenceBatch,
    PreferenceModel, RankingBatch, Transitions, L2,
};
use ipl::data::{write_rankings_npz, write_transitions_npz, TransitionDataset};
use ipl::envs::{evaluate, generate_episodes, rank_segments, BoxSpace, PointReach};
use ipl::testing::checkpoint_tensors;
use ndarray::{Array1, Array2, Array4, Axis};
use rand::{Rng, SeedableRng};
use std::path::{Path, PathBuf};

type IplRank = InversePreference<Iql, PlackettLuce, L2>;

fn learner(width: usize, obs: usize, act: usize, seed: u64) -> IplRank {
    learner_with(PlackettLuce, width, obs, act, seed)
}

fn learner_with<P: PreferenceModel>(
    model: P,
    width: usize,
    obs: usize,
    act: usize,
    seed: u64,
) -> InversePreference<Iql, P, L2> {
    let cfg = IplConfig {
        network: NetworkConfig {
            hidden: vec![width, width],
            ..NetworkConfig::default()
        },
        ..IplConfig::default()
    };
    let agent = InversePreference::new(
        cfg.clone(),
        AgentInit {
            obs_dim: obs,
            act_dim: act,
            seed,
        },
        |c, o, rng| {
            Iql::iql(
                IqlConfig::default(),
                o,
                &c.network.hidden,
                c.network.lr,
                rng,
            )
        },
        model,
        L2 {
            replay_weight: Some(0.5),
        },
    )
    .unwrap();
    assert_eq!(agent.config(), &cfg, "the learner keeps its configuration");
    agent
}

#[test]
fn two_way_ranking_update_equals_the_pairwise_update_with_hard_labels() {
    let (obs, act, pairs, seg, replay) = (3, 2, 5, 4, 16);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let mut rand4 = |d| Array4::from_shape_fn((pairs, 2, seg, d), |_| rng.gen_range(-1.0..1.0));
    let (o, a) = (rand4(obs), rand4(act));
    // segment 2 preferred in pairs 0, 2, 4; segment 1 in pairs 1, 3
    let label = Array1::from_shape_fn(pairs, |i| if i % 2 == 0 { 1.0 } else { 0.0 });
    let order = Array2::from_shape_fn((pairs, 2), |(i, k)| {
        let best = if i % 2 == 0 { 1 } else { 0 };
        if k == 0 {
            best
        } else {
            1 - best
        }
    });
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(12);
    let mut rand2 = |d| Array2::from_shape_fn((replay, d), |_| rng.gen_range(-1.0..1.0));
    let transitions = Transitions {
        obs: rand2(obs),
        action: rand2(act),
        next_obs: rand2(obs),
        discount: Array1::from_elem(replay, 0.99),
        reward: None,
        window: None,
    };
    let pair_batch = Batch {
        replay: Some(transitions.clone()),
        preference: Some(PreferenceBatch {
            obs_1: o.index_axis(Axis(1), 0).to_owned(),
            action_1: a.index_axis(Axis(1), 0).to_owned(),
            obs_2: o.index_axis(Axis(1), 1).to_owned(),
            action_2: a.index_axis(Axis(1), 1).to_owned(),
            label,
            discount: 0.99,
        }),
        rankings: None,
    };
    let ranking = RankingBatch {
        obs: o,
        action: a,
        order,
        discount: 0.99,
    };
    // The real Bradley-Terry learner on pairs against the Plackett-Luce learner on the same
    // queries as 2-way rankings, over several updates (the critics, V and actor all move).
    let mut by_pairs = learner_with(BradleyTerry, 16, obs, act, 3);
    let mut by_rank = learner(16, obs, act, 3);
    for step in 0..4 {
        let mp = by_pairs.update(&pair_batch).unwrap();
        let mr = by_rank
            .update_rankings(&ranking, Some(&transitions))
            .unwrap();
        assert!(
            (mp["preference_loss"] - mr["preference_loss"]).abs() < 1e-5,
            "step {step}: {mp:?} vs {mr:?}"
        );
    }
    let tp = checkpoint_tensors(&by_pairs);
    let tr = checkpoint_tensors(&by_rank);
    assert_eq!(tp.keys().collect::<Vec<_>>(), tr.keys().collect::<Vec<_>>());
    for ((name, x), y) in tp.iter().zip(tr.values()) {
        let worst = x
            .iter()
            .zip(y)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f32::max);
        assert!(worst < 1e-5, "{name} differs by {worst}");
    }
    // and a ranking that disagrees with the labels gives a different update
    let mut flipped = ranking.clone();
    flipped.order.invert_axis(Axis(1));
    let mut other = learner(16, obs, act, 3);
    let first = learner(16, obs, act, 3)
        .update_rankings(&ranking, Some(&transitions))
        .unwrap();
    let mf = other.update_rankings(&flipped, Some(&transitions)).unwrap();
    assert!((mf["preference_loss"] - first["preference_loss"]).abs() > 1e-4);
    // replay rows wider than the segments are a shape error, not a panic or a silent mix
    let mut wide = transitions.clone();
    wide.obs = Array2::zeros((replay, obs + 1));
    wide.next_obs = Array2::zeros((replay, obs + 1));
    let mut fresh = learner(16, obs + 1, act, 3);
    let err = fresh.update_rankings(&ranking, Some(&wide)).unwrap_err();
    assert!(
        matches!(err, IplError::Shape { .. }) && err.to_string().contains("replay vs ranking"),
        "{err}"
    );
    assert_eq!(fresh.steps(), 0);
}

/// The ensemble's `Q(s, a)` on the first `S − 1` steps of every segment, `[E][query][segment]`
/// summed: with a discount of 0 these are the implicit returns `Σ_t (Q − 0·V_targ)`.
fn critic_returns(agent: &IplRank, obs: &Array4<f32>, action: &Array4<f32>) -> Vec<Vec<Vec<f32>>> {
    let [q, k, s, obs_dim] = *obs.shape() else {
        unreachable!()
    };
    let critic = &agent.actor_critic().critic;
    // rows in (query, segment, step) order
    let steps = |x: &Array4<f32>| -> Vec<f32> {
        x.slice(ndarray::s![.., .., ..s - 1, ..])
            .iter()
            .copied()
            .collect()
    };
    let rows = concat_rows(&steps(obs), obs_dim, &steps(action), action.shape()[3]);
    let n = q * k * (s - 1);
    let dev = ipl::core::nn::Cpu::default();
    let values = critic
        .forward(critic.shared_input(&dev, &rows, n).unwrap())
        .unwrap()
        .as_vec();
    (0..critic.ensemble())
        .map(|m| {
            (0..q)
                .map(|b| {
                    (0..k)
                        .map(|j| {
                            (0..s - 1)
                                .map(|t| values[m * n + (b * k + j) * (s - 1) + t])
                                .sum()
                        })
                        .collect()
                })
                .collect()
        })
        .collect()
}

#[test]
fn top1_accuracy_counts_first_ranked_segments_with_the_strictly_largest_implicit_return() {
    let (o, a, queries, k, s) = (3, 2, 6, 3, 3);
    let mut agent = learner(8, o, a, 4);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(21);
    let mut obs = Array4::from_shape_fn((queries, k, s, o), |_| rng.gen_range(-1.0..1.0f32));
    let mut action = Array4::from_shape_fn((queries, k, s, a), |_| rng.gen_range(-1.0..1.0f32));
    // query 0: member 0's best segment is copied over another, so the two tie exactly at the top
    let before = critic_returns(&agent, &obs, &action);
    let r0 = &before[0][0];
    let best = (0..k).max_by(|&x, &y| r0[x].total_cmp(&r0[y])).unwrap();
    let copy = (best + 1) % k;
    for arr in [&mut obs, &mut action] {
        let seg = arr.slice(ndarray::s![0, best, .., ..]).to_owned();
        arr.slice_mut(ndarray::s![0, copy, .., ..]).assign(&seg);
    }
    let returns = critic_returns(&agent, &obs, &action);
    assert_eq!(returns[0][0][best], returns[0][0][copy]);
    // query 0 ranks the tied best first; query b > 0 ranks segment b % K first
    let order = Array2::from_shape_fn((queries, k), |(b, r)| {
        let first = if b == 0 { best } else { b % k };
        (first + r) % k
    });
    let mut want = 0;
    for member in &returns {
        for (b, ret) in member.iter().enumerate() {
            let first = order[[b, 0]];
            want += usize::from((0..k).all(|j| j == first || ret[j] < ret[first]));
        }
    }
    let cases = returns.len() * queries;
    assert!(
        0 < want && want < cases,
        "the case should separate the counts: {want}"
    );
    let batch = RankingBatch {
        obs,
        action,
        order,
        discount: 0.0,
    };
    let m = agent.update_rankings(&batch, None).unwrap();
    let got = m["rank_top1_accuracy"];
    assert!(
        (got - want as f64 / cases as f64).abs() < 1e-12,
        "top-1 accuracy {got}, by hand {want} / {cases}"
    );
}

#[test]
fn ipl_learns_point_reach_from_four_way_rankings() {
    let recipe = BuiltinData::default();
    let episodes = generate_episodes(&recipe.env, &recipe.generator, 0).unwrap();
    let (queries, k, seg, window) = (250, 4, 25, 16);
    let ranks = rank_segments(&episodes, queries, k, seg, recipe.gamma, 7).unwrap();
    let replay = TransitionDataset::from_episodes(&episodes, recipe.gamma).unwrap();
    let (o, a) = (replay.obs_dim(), replay.act_dim());
    let mut agent = learner(64, o, a, 0);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let mut last = Default::default();
    for _ in 0..3000 {
        // 8 rankings of 4 segments = 32 segments per step, as 16 pairs in tests/learning.rs
        let idx: Vec<usize> = (0..8).map(|_| rng.gen_range(0..queries)).collect();
        let start = rng.gen_range(0..=seg - window);
        let batch = ranks.batch(&idx, start, window, recipe.gamma).unwrap();
        let rows: Vec<usize> = (0..256).map(|_| rng.gen_range(0..replay.len())).collect();
        last = agent
            .update_rankings(&batch, Some(&replay.gather(&rows).unwrap()))
            .unwrap();
    }
    let eval = evaluate_agent(&mut agent, &recipe.env, 30, 500).unwrap();
    let mut env = PointReach::new(recipe.env.clone()).unwrap();
    let space = BoxSpace::symmetric_unit(2);
    let random = evaluate(&mut env, &mut |_| Ok(space.sample(&mut rng)), 30, 500).unwrap();
    eprintln!(
        "rankings: return {:.2} (success {:.2}), random {:.2}; last metrics {last:?}",
        eval.mean_return, eval.success_rate, random.mean_return
    );
    // the same bars as the pairwise learning test (tests/learning.rs)
    assert!(eval.mean_return > random.mean_return + 25.0);
    assert!(eval.success_rate >= 0.5, "success {}", eval.success_rate);
    assert!(
        last["rank_top1_accuracy"] > 0.25,
        "top-1 above chance (1/K)"
    );
}

#[test]
fn plackett_luce_is_selectable_in_a_config_and_equals_bradley_terry_on_hard_labels() {
    let method = |preference: &str| -> ipl::algos::MethodConfig {
        let text = format!(
            "[learner]\nname = \"ipl\"\npreference = \"{preference}\"\n\
             [learner.ipl.network]\nhidden = [16, 16]\n[backend]\nname = \"iql\"\n"
        );
        toml::from_str(&text).unwrap()
    };
    let (bt, pl) = (method("bradley_terry"), method("plackett_luce"));
    assert_ne!(bt, pl);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(21);
    let mut batch = ipl::testing::random_batch(&mut rng, 6, 5, 16);
    if let Some(p) = batch.preference.as_mut() {
        p.label.mapv_inplace(|y| if y < 0.5 { 0.0 } else { 1.0 });
    }
    let (obs, act) = (ipl::testing::OBS, ipl::testing::ACT);
    let (mut a, mut b) = (
        bt.build(AgentInit {
            obs_dim: obs,
            act_dim: act,
            seed: 5,
        })
        .unwrap(),
        pl.build(AgentInit {
            obs_dim: obs,
            act_dim: act,
            seed: 5,
        })
        .unwrap(),
    );
    for _ in 0..3 {
        let (ma, mb) = (a.update(&batch).unwrap(), b.update(&batch).unwrap());
        assert!(
            (ma["preference_loss"] - mb["preference_loss"]).abs() < 1e-5,
            "{ma:?} vs {mb:?}"
        );
    }
    let (ta, tb) = (
        checkpoint_tensors(a.as_ref()),
        checkpoint_tensors(b.as_ref()),
    );
    for (name, x) in &ta {
        let worst = x
            .iter()
            .zip(&tb[name])
            .map(|(p, q)| (p - q).abs())
            .fold(0.0, f32::max);
        assert!(worst < 1e-5, "{name} differs by {worst}");
    }
    // An unknown model is refused with the valid names.
    let err = toml::from_str::<ipl::algos::MethodConfig>(
        "[learner]\nname = \"ipl\"\npreference = \"thurstone\"\n[backend]\nname = \"iql\"\n",
    )
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("bradley_terry") && err.contains("plackett_luce"),
        "{err}"
    );
}

/// A rankings file and a replay file of the built-in task, and a config that trains on them.
fn ranking_run(dir: &Path, preference: &str, learner: &str) -> ipl::experiment::RunConfig {
    let recipe = BuiltinData::default();
    let episodes = generate_episodes(&recipe.env, &recipe.generator, 0).unwrap();
    let ranks = rank_segments(&episodes, 30, 3, 10, recipe.gamma, 3).unwrap();
    let replay = TransitionDataset::from_episodes(&episodes, recipe.gamma).unwrap();
    let (r, t) = (dir.join("rankings.npz"), dir.join("replay.npz"));
    write_rankings_npz(&r, &ranks).unwrap();
    write_transitions_npz(&t, &replay).unwrap();
    let text = format!(
        "[method.learner]\n{learner}\n[method.backend]\nname = \"iql\"\n\
         [data]\nsource = \"rankings\"\nrankings = {r:?}\nreplay = {t:?}\n\
         [sampler]\npref_batch = 4\nreplay_batch = 16\nsubsample = 8\ndiscount = 0.99\n\
         [train]\nsteps = 30\nlog_every = 5\neval_every = 10\neval_episodes = 2\nseed = 4\n\
         [eval]\nenv = \"builtin\"\n"
    );
    let text = text.replace("PREFERENCE", preference);
    ipl::experiment::config::parse(&text, &[]).unwrap()
}

const IPL_SMALL: &str = "name = \"ipl\"\npreference = \"PREFERENCE\"\n\
                         [method.learner.ipl.network]\nhidden = [16, 16]";

#[test]
fn rankings_from_a_file_train_checkpoint_and_resume_through_ipl_train() {
    use ipl::experiment::run::{self, TrainOptions};
    let tmp = tempfile::tempdir().unwrap();
    let cfg = ranking_run(tmp.path(), "plackett_luce", IPL_SMALL);
    let opts = |out: PathBuf| TrainOptions {
        out,
        ..Default::default()
    };
    let (whole, split) = (tmp.path().join("whole"), tmp.path().join("split"));
    assert!(run::train(&cfg, &opts(whole.clone())).unwrap().finished);
    let stopped = TrainOptions {
        stop_after: Some(10),
        ..opts(split.clone())
    };
    assert!(!run::train(&cfg, &stopped).unwrap().finished);
    let resumed = TrainOptions {
        resume: true,
        ..opts(split.clone())
    };
    assert!(run::train(&cfg, &resumed).unwrap().finished);
    let tensors = |dir: &Path| ipl::testing::checkpoint_file(&dir.join(run::LAST_CKPT));
    assert_eq!(tensors(&whole), tensors(&split), "resume is bit-identical");
    // the ranking loss is what trained: its own accuracy metric is logged
    let metrics = std::fs::read_to_string(whole.join(run::METRICS_FILE)).unwrap();
    assert!(metrics
        .lines()
        .next()
        .unwrap()
        .contains("rank_top1_accuracy"));

    // a model without a ranking form, and a pair-only learner, are told why
    for (preference, learner) in [
        ("bradley_terry", IPL_SMALL),
        (
            "-",
            "name = \"mr\"\n[method.learner.td.network]\nhidden = [16, 16]",
        ),
    ] {
        let dir = tempfile::tempdir().unwrap();
        let cfg = ranking_run(dir.path(), preference, learner);
        let err = run::train(&cfg, &opts(dir.path().join("run"))).unwrap_err();
        let err = format!("{err:#}");
        assert!(
            err.contains("rankings") && err.contains("plackett_luce"),
            "{err}"
        );
    }
}
