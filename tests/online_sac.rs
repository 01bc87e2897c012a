//! The SAC backend and the online preference-learning loop (docs/algorithm.md §3.4, §4): the soft value
//! target against hand-computed values, the temperature's direction, the query schedule and
//! budget, the scripted teacher's labels, determinism, and a short run on the built-in task that
//! beats random actions. (The reparameterised loss's gradient is checked against finite
//! differences in `ipl-core`'s nn tests.)

use ipl::algos::config::{IplConfig, NetworkConfig, RewardEnsembleConfig, SacConfig, TdConfig};
use ipl::algos::{ActorCritic, Sac};
use ipl::core::nn::{ActorKind, Rng, LOG_STD_MAX, LOG_STD_MIN};
use ipl::core::{
    AgentInit, Call, Layout, OfflineRL, PolicyExtraction, Reparameterized, StepData, ValueUpdate,
};
use ipl::data::SamplerConfig;
use ipl::envs::{evaluate, BoxSpace, PointReach, PointReachConfig, ACT_DIM, OBS_DIM};
use ipl::online::{
    ipl_sac, pebble, run_online, IplSac, OnlineConfig, OnlineRun, OnlineSchedule, Pebble, QueryMode,
};
use rand::{Rng as _, SeedableRng};
use rand_distr::StandardNormal;

const HALF_LOG_2PI: f32 = 0.918_938_5;

/// Actor and twin critics with hand-set weights on 1-D observations and actions: the squashed
/// actor's network outputs the constants `[0.3, ℓ]` (every weight 0), so `μ = 0.3` before the
/// squash and `log σ = −5 + 3.5·(tanh ℓ + 1)`, with `ℓ` chosen to give `log σ = log_std`;
/// `Q̄_e(s, a) = u_e·(s + 5) + w_e·(a + 5) + c_e` (hidden biases of 5 keep both ReLUs in their
/// linear part). Returns the networks and `σ` as the actor computes it.
fn hand_nets(log_std: f32) -> (ActorCritic, f32) {
    let cfg = NetworkConfig {
        hidden: vec![2],
        critic_ensemble: 2,
        actor: ActorKind::Squashed,
        ..NetworkConfig::default()
    };
    let mut ac = ActorCritic::new(&cfg, 1, 1, 0).unwrap();
    let raw = ((log_std - LOG_STD_MIN) / (0.5 * (LOG_STD_MAX - LOG_STD_MIN)) - 1.0).atanh();
    {
        let mut p = ac.actor.params_mut();
        for t in p.iter_mut() {
            let n = t.as_vec().len();
            t.copy_from(&vec![0.0; n]);
        }
        p[3].copy_from(&[0.3, raw]);
    }
    let mut p = ac.target_critic.params_mut();
    // layer 1: [E, 2, 2] identity per member, bias 5
    p[0].copy_from(&[1.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 1.0]);
    p[1].copy_from(&[5.0, 5.0, 5.0, 5.0]);
    // layer 2: [E, 2, 1]: (u_1, w_1), (u_2, w_2); bias c_e
    p[2].copy_from(&[0.5, 2.0, -1.0, 3.0]);
    p[3].copy_from(&[0.25, -0.75]);
    let sigma = (LOG_STD_MIN + 0.5 * (LOG_STD_MAX - LOG_STD_MIN) * (raw.tanh() + 1.0)).exp();
    assert!((sigma.ln() - log_std).abs() < 1e-5);
    (ac, sigma)
}

/// `log π(tanh u)` of the squashed 1-D Gaussian at `u = μ + σ ε`: the Gaussian density of `u`
/// minus `log(1 − tanh² u) = −2 log cosh u` (f64).
fn log_pi_hand(eps: f32, sigma: f32, u: f32) -> f64 {
    let (e, u) = (eps as f64, u as f64);
    -0.5 * e * e - (sigma as f64).ln() - HALF_LOG_2PI as f64 + 2.0 * u.cosh().ln()
}

fn q_hand(e: usize, s: f32, a: f32) -> f32 {
    let (u, w, c) = [(0.5, 2.0, 0.25), (-1.0, 3.0, -0.75)][e];
    u * (s + 5.0) + w * (a + 5.0) + c
}

#[test]
fn sac_soft_value_target_matches_hand_computation() {
    let next_obs = [0.4f32, -1.2, 2.0, 0.0];
    let n = next_obs.len();
    let zeros = vec![0.0f32; n];
    let step = StepData {
        obs: &zeros,
        action: &zeros,
        next_obs: &next_obs,
        discount: &[0.99; 4],
        layout: Layout {
            replay: n,
            ..Layout::default()
        },
        q_target: &zeros,
    };
    // σ = e^0.5 ≈ 1.65: samples spread over most of (−1, 1), the tanh correction matters
    let (ac, sigma) = hand_nets(0.5);
    for (use_min_target, use_soft_target) in [(false, true), (true, true), (false, false)] {
        let cfg = SacConfig {
            init_alpha: 0.2,
            use_min_target,
            use_soft_target,
            ..SacConfig::default()
        };
        let mut sac = Sac::new(cfg, 1, 3e-4).unwrap();
        assert!((sac.alpha() - 0.2).abs() < 1e-6);
        let mut rng = Rng::seed_from_u64(3);
        let mut hand_rng = rng.clone();
        let mut call = Call {
            step: &step,
            nets: ac.nets(),
            rng: &mut rng,
        };
        let v = sac.target_value(&mut call).unwrap();
        for (i, s) in next_obs.iter().enumerate() {
            let eps: f32 = hand_rng.sample(StandardNormal);
            let u = 0.3 + sigma * eps;
            let a = u.tanh();
            let (q1, q2) = (q_hand(0, *s, a), q_hand(1, *s, a));
            let q = if use_min_target {
                q1.min(q2)
            } else {
                0.5 * (q1 + q2)
            } as f64;
            let want = if use_soft_target {
                q - 0.2 * log_pi_hand(eps, sigma, u)
            } else {
                q
            };
            assert!(
                (v[i] as f64 - want).abs() < 1e-4,
                "row {i} (min {use_min_target}, soft {use_soft_target}): {} vs {want}",
                v[i]
            );
        }
        // SAC extracts its policy by the reparameterised objective at its own α, with the
        // critics' mean (PEBBLE's min is `use_min_actor`)
        let alpha = sac.alpha();
        match sac.policy() {
            PolicyExtraction::Reparameterized(p) => {
                assert_eq!((p.alpha(), p.min_over_critics()), (alpha, false));
            }
            PolicyExtraction::WeightedLikelihood(_) => panic!("SAC extracts by reparameterisation"),
        }
    }
}

#[test]
fn temperature_moves_toward_the_target_entropy() {
    let mut sac = Sac::new(SacConfig::default(), 2, 3e-4).unwrap();
    assert_eq!(sac.target_entropy(), -2.0);
    // policy entropy 3 > −2: α must fall, step after step
    let mut last = sac.alpha();
    for _ in 0..50 {
        let m = sac.update_temperature(&[-3.0; 8]).unwrap();
        assert!((m["entropy"] - 3.0).abs() < 1e-9);
        assert!(
            sac.alpha() < last,
            "α rose while the entropy is above target"
        );
        last = sac.alpha();
    }
    // with a constant gradient sign Adam moves log α by lr per step
    assert!(
        (last.ln() - (0.1f32.ln() - 50.0 * 3e-4)).abs() < 1e-4,
        "log α {} after 50 steps",
        last.ln()
    );
    // entropy −4 < −2: α must rise (a fresh optimiser, so no momentum carries over)
    let mut sac = Sac::new(SacConfig::default(), 2, 3e-4).unwrap();
    let mut last = sac.alpha();
    for _ in 0..50 {
        sac.update_temperature(&[4.0; 8]).unwrap();
        assert!(
            sac.alpha() > last,
            "α fell while the entropy is below target"
        );
        last = sac.alpha();
    }
    // entropy 1 lies between the target −2 and the entropies above: the gap is
    // mean log π + H̄ = −1 − 2 = −3, so α falls, and the loss is −log α · gap
    let mut sac = Sac::new(SacConfig::default(), 2, 3e-4).unwrap();
    let m = sac.update_temperature(&[-1.0; 8]).unwrap();
    let want = -(0.1f64.ln()) * -3.0;
    assert!(
        (m["alpha_loss"] - want).abs() < 1e-5,
        "{} vs {want}",
        m["alpha_loss"]
    );
    assert!(
        sac.alpha() < 0.1,
        "α rose while the entropy is above target"
    );
    // a fixed temperature stays fixed
    let mut fixed = Sac::new(
        SacConfig {
            learn_alpha: false,
            ..SacConfig::default()
        },
        2,
        3e-4,
    )
    .unwrap();
    fixed.update_temperature(&[-3.0; 8]).unwrap();
    assert!((fixed.alpha() - 0.1).abs() < 1e-7);
    assert_eq!(fixed.num_params(), 0);
    assert_eq!(sac.num_params(), 1);
}

#[test]
fn sac_keeps_its_config_and_sets_only_a_valid_temperature() {
    let cfg = SacConfig {
        init_alpha: 0.3,
        use_min_target: true,
        ..SacConfig::default()
    };
    let mut sac = Sac::new(cfg.clone(), 1, 3e-4).unwrap();
    assert_eq!(sac.config(), &cfg);
    assert_eq!(sac.name(), "sac");
    sac.set_alpha(0.5).unwrap();
    assert!((sac.alpha() - 0.5).abs() < 1e-6, "α {}", sac.alpha());
    // a tiny positive α is valid: only zero, negative and non-finite values are refused
    sac.set_alpha(1e-30).unwrap();
    assert!(sac.alpha() > 0.0 && sac.alpha() < 1e-29);
    sac.set_alpha(0.5).unwrap();
    for bad in [0.0, -0.5, f32::NAN, f32::INFINITY] {
        let err = sac.set_alpha(bad).unwrap_err().to_string();
        assert!(err.contains("sac.alpha"), "{bad}: {err}");
        assert!((sac.alpha() - 0.5).abs() < 1e-6, "{bad} changed α");
    }
}

#[test]
fn ipl_sac_training_moves_alpha_the_way_the_entropy_gap_says() {
    // The closed loop inside the learner: every update reports the policy's entropy and the
    // temperature after its step; α must have moved in the direction of the gap each time.
    let mut agent = ipl_agent(0);
    let mut alphas = vec![agent.backend().alpha() as f64];
    let mut gaps = Vec::new();
    run_online(&mut agent, &env(), &schedule_config(), 0, |p| {
        if let Some(m) = p.metrics {
            alphas.push(m["alpha"]);
            gaps.push(m["entropy"] - (-2.0));
        }
    })
    .unwrap();
    assert_eq!(gaps.len(), 500);
    for (i, gap) in gaps.iter().enumerate() {
        let (before, after) = (alphas[i], alphas[i + 1]);
        if gap.abs() > 1e-3 {
            assert_eq!(
                after < before,
                *gap > 0.0,
                "update {i}: entropy gap {gap}, α {before} → {after}"
            );
        }
    }
}

fn small_net(ensemble: usize) -> NetworkConfig {
    NetworkConfig {
        hidden: vec![32, 32],
        critic_ensemble: ensemble,
        lr: 1e-3,
        actor: ActorKind::Squashed,
        ..NetworkConfig::default()
    }
}

fn ipl_agent(seed: u64) -> IplSac {
    let cfg = IplConfig {
        network: small_net(3),
        lambda: 0.03,
        ..IplConfig::default()
    };
    ipl_sac(
        cfg,
        SacConfig::default(),
        ipl::core::L2 {
            replay_weight: Some(0.5),
        },
        AgentInit {
            obs_dim: OBS_DIM,
            act_dim: ACT_DIM,
            seed,
        },
    )
    .unwrap()
}

fn pebble_agent(seed: u64) -> Pebble {
    let td = TdConfig::pebble(small_net(2));
    let reward = RewardEnsembleConfig {
        hidden: vec![32, 32],
        max_epochs: 5,
        ..RewardEnsembleConfig::default()
    };
    pebble(
        td,
        SacConfig::pebble(),
        reward,
        AgentInit {
            obs_dim: OBS_DIM,
            act_dim: ACT_DIM,
            seed,
        },
    )
    .unwrap()
}

/// 600 steps; rounds at 100, 200, …, 500 of 7 queries but a budget of 30, so the last round
/// gets 2 and there is no sixth; two uniform rounds, then disagreement.
fn schedule_config() -> OnlineConfig {
    OnlineConfig {
        total_steps: 600,
        schedule: OnlineSchedule {
            random_steps: 100,
            feedback_every: 100,
            queries_per_round: 7,
            max_feedback: 30,
            segment_len: 10,
            uniform_rounds: 2,
            candidate_multiplier: 4,
            query_window: None,
            updates_per_step: 1,
        },
        sampler: SamplerConfig {
            replay_batch: 32,
            pref_batch: 4,
            subsample: Some(6),
            discount: 0.99,
            replay_window: None,
        },
        eval_every: Some(300),
        eval_episodes: 3,
        eval_seed: 1_000_000,
    }
}

fn env() -> PointReach {
    PointReach::new(PointReachConfig::default()).unwrap()
}

fn short_run<A: OfflineRL>(mut agent: A, seed: u64, cfg: OnlineConfig) -> (OnlineRun, A) {
    let budget = cfg.schedule.max_feedback;
    let mut seen_steps = 0;
    let run = run_online(&mut agent, &env(), &cfg, seed, |p| {
        seen_steps += 1;
        assert_eq!(p.step, seen_steps);
        assert!(
            p.queries_used <= budget,
            "budget exceeded at step {}",
            p.step
        );
    })
    .unwrap();
    assert_eq!(seen_steps, cfg.total_steps);
    (run, agent)
}

/// [`short_run`], checked against the schedule and for the teacher's labels.
fn scheduled_run<A: OfflineRL>(agent: A, seed: u64, cfg: &OnlineConfig) -> (OnlineRun, A) {
    let (run, agent) = short_run(agent, seed, cfg.clone());
    check_schedule(&run, cfg);
    check_labels(&run, cfg.schedule.segment_len);
    (run, agent)
}

fn check_schedule(run: &OnlineRun, cfg: &OnlineConfig) {
    let steps: Vec<u64> = run.rounds.iter().map(|r| r.step).collect();
    assert_eq!(steps, vec![100, 200, 300, 400, 500]);
    let sizes: Vec<usize> = run.rounds.iter().map(|r| r.queries).collect();
    assert_eq!(sizes, vec![7, 7, 7, 7, 2]);
    assert_eq!(run.queries_used, 30);
    assert_eq!(run.queries.len(), 30);
    let modes: Vec<QueryMode> = run.rounds.iter().map(|r| r.mode).collect();
    use QueryMode::{Disagreement as D, Uniform as U};
    assert_eq!(modes, vec![U, U, D, D, D]);
    for r in &run.rounds {
        match r.mode {
            QueryMode::Uniform => {
                assert_eq!(r.candidates, r.queries);
                assert!(r.min_selected_score.is_none());
            }
            QueryMode::Disagreement => {
                assert_eq!(r.candidates, r.queries * cfg.schedule.candidate_multiplier);
                let (lo, hi) = (r.min_selected_score.unwrap(), r.max_rejected_score.unwrap());
                assert!(
                    lo >= hi,
                    "kept a query less disputed ({lo}) than one dropped ({hi})"
                );
            }
        }
    }
    // queries are recorded round by round
    let mut expect = Vec::new();
    for (i, r) in run.rounds.iter().enumerate() {
        expect.extend(std::iter::repeat_n(i, r.queries));
    }
    assert_eq!(
        run.queries.iter().map(|q| q.round).collect::<Vec<_>>(),
        expect
    );
    assert_eq!(
        run.updates,
        (cfg.total_steps - cfg.schedule.random_steps) * cfg.schedule.updates_per_step as u64
    );
    assert_eq!(run.evals.iter().map(|e| e.0).collect::<Vec<_>>(), vec![300]);
}

fn check_labels(run: &OnlineRun, len: usize) {
    let (rewards, episodes) = (run.replay.rewards(), run.replay.episodes());
    let mut ones = 0;
    for q in &run.queries {
        for s in [q.start_1, q.start_2] {
            assert_eq!(
                episodes[s],
                episodes[s + len - 1],
                "segment at {s} crosses an episode boundary"
            );
        }
        let ret = |s: usize| {
            rewards[s..s + len]
                .iter()
                .map(|r| f64::from(*r))
                .sum::<f64>()
        };
        let (r1, r2) = (ret(q.start_1), ret(q.start_2));
        assert!((r1 - q.return_1).abs() < 1e-9 && (r2 - q.return_2).abs() < 1e-9);
        let want = if r1 < r2 { 1.0 } else { 0.0 };
        assert_eq!(q.label, want, "label of {q:?}");
        ones += usize::from(want == 1.0);
    }
    assert!(
        ones > 0 && ones < run.queries.len(),
        "labels are all one way"
    );
}

#[test]
fn ipl_sac_query_schedule_budget_and_teacher_labels() {
    let cfg = schedule_config();
    let (run, _) = scheduled_run(ipl_agent(1), 1, &cfg);
    // IPL's rounds report nothing of their own; the learner reports its temperature
    assert!(run.rounds.iter().all(|r| r.metrics.is_empty()));
    assert!(
        run.last_metrics.contains_key("alpha") && run.last_metrics.contains_key("preference_loss")
    );
}

#[test]
fn pebble_query_schedule_budget_teacher_labels_and_reward_training() {
    let cfg = schedule_config();
    let (run, agent) = scheduled_run(pebble_agent(2), 2, &cfg);
    for r in &run.rounds {
        let epochs = r.metrics["reward_epochs"];
        assert!((1.0..=5.0).contains(&epochs), "reward epochs {epochs}");
        let acc = r.metrics["reward_accuracy"];
        assert!(
            epochs == 5.0 || acc > 0.97,
            "stopped early at accuracy {acc}"
        );
    }
    assert!(agent.reward_source().epochs() >= 5);
}

#[test]
fn a_query_window_keeps_candidates_among_the_newest_transitions() {
    // rounds at steps 100..500 (= replay length then); a window of 60 is 6 segments of 10
    let mut cfg = schedule_config();
    cfg.schedule.query_window = Some(60);
    let (run, _) = scheduled_run(ipl_agent(3), 3, &cfg);
    for q in &run.queries {
        let newest = run.rounds[q.round].step as usize;
        for s in [q.start_1, q.start_2] {
            assert!(
                s >= newest - 60 && s + cfg.schedule.segment_len <= newest,
                "round {} at step {newest} queried a segment at {s}",
                q.round
            );
        }
    }
    // without the window some queries reach further back
    let (whole, _) = short_run(ipl_agent(3), 3, schedule_config());
    assert!(whole
        .queries
        .iter()
        .any(|q| q.start_1.min(q.start_2) + 60 < whole.rounds[q.round].step as usize));
}

#[test]
fn several_updates_per_step_keep_the_schedule_and_change_the_run() {
    let mut cfg = schedule_config();
    cfg.schedule.updates_per_step = 3;
    let (run, _) = short_run(ipl_agent(6), 6, cfg.clone());
    // the query schedule, the labels and the update count (3 per step) hold
    check_schedule(&run, &cfg);
    check_labels(&run, cfg.schedule.segment_len);
    // the environment is the same but the policy has been trained harder: its actions differ
    let (one, _) = short_run(ipl_agent(6), 6, schedule_config());
    let random_phase = cfg.schedule.random_steps as usize * ACT_DIM;
    assert_eq!(
        run.replay.actions()[..random_phase],
        one.replay.actions()[..random_phase],
        "the random phase depends only on the seed"
    );
    assert_ne!(run.replay.actions(), one.replay.actions());
}

#[test]
fn online_runs_are_deterministic_from_the_seed() {
    let cfg = OnlineConfig {
        total_steps: 300,
        eval_every: None,
        ..schedule_config()
    };
    let fingerprint = |seed: u64| {
        let (run, mut agent) = short_run(ipl_agent(seed), seed, cfg.clone());
        let labels: Vec<(usize, usize, f32)> = run
            .queries
            .iter()
            .map(|q| (q.start_1, q.start_2, q.label))
            .collect();
        let act = agent.act(&[0.1, -0.2, 0.0, 0.3, 0.5, -0.5], true).unwrap();
        (
            labels,
            run.replay.actions().to_vec(),
            run.final_eval.returns.clone(),
            act,
        )
    };
    let (a, b) = (fingerprint(4), fingerprint(4));
    assert_eq!(a, b, "two runs with one seed differ");
    let c = fingerprint(5);
    assert_ne!(a.1, c.1, "the seed has no effect");
}

#[test]
fn online_ipl_sac_beats_random_actions_on_point_reach() {
    let cfg = OnlineConfig {
        total_steps: 6_000,
        schedule: OnlineSchedule {
            random_steps: 1_000,
            feedback_every: 1_000,
            queries_per_round: 25,
            max_feedback: 125,
            segment_len: 25,
            uniform_rounds: 1,
            candidate_multiplier: 10,
            query_window: None,
            updates_per_step: 1,
        },
        sampler: SamplerConfig {
            replay_batch: 128,
            pref_batch: 8,
            subsample: Some(13),
            discount: 0.99,
            replay_window: None,
        },
        eval_every: None,
        eval_episodes: 30,
        eval_seed: 1_000_000,
    };
    let start = std::time::Instant::now();
    let (run, _) = short_run(ipl_agent(0), 0, cfg.clone());
    let mut env = env();
    let mut rng = Rng::seed_from_u64(0);
    let space = BoxSpace::symmetric_unit(ACT_DIM);
    let random = evaluate(
        &mut env,
        &mut |_| Ok(space.sample(&mut rng)),
        cfg.eval_episodes,
        cfg.eval_seed,
    )
    .unwrap();
    eprintln!(
        "online IPL-SAC {:.2} (success {:.2}) vs random {:.2} after {} steps, {} queries, {:.1} s",
        run.final_eval.mean_return,
        run.final_eval.success_rate,
        random.mean_return,
        run.env_steps,
        run.queries_used,
        start.elapsed().as_secs_f64()
    );
    assert!(
        run.final_eval.mean_return > random.mean_return + 20.0,
        "IPL-SAC {} does not beat random {}",
        run.final_eval.mean_return,
        random.mean_return
    );
}

#[test]
fn online_config_rejects_bad_values() {
    let ok = schedule_config();
    ok.validate().unwrap();
    let edits: [fn(&mut OnlineConfig); 7] = [
        |c| c.schedule.random_steps = 5,
        |c| c.total_steps = 100,
        |c| c.sampler.subsample = Some(11),
        |c| c.schedule.max_feedback = 0,
        |c| c.sampler.discount = 1.5,
        |c| c.schedule.query_window = Some(9),
        |c| c.schedule.updates_per_step = 0,
    ];
    let bad = edits.map(|edit| {
        let mut c = ok.clone();
        edit(&mut c);
        c
    });
    for cfg in bad {
        assert!(cfg.validate().is_err(), "{cfg:?} was accepted");
        let mut agent = ipl_agent(0);
        assert!(run_online(&mut agent, &env(), &cfg, 0, |_| {}).is_err());
    }
    // an episode shorter than a segment cannot be queried
    let short = PointReach::new(PointReachConfig {
        horizon: 8,
        ..PointReachConfig::default()
    })
    .unwrap();
    let mut agent = ipl_agent(0);
    let err = run_online(&mut agent, &short, &ok, 0, |_| {}).unwrap_err();
    assert!(err.to_string().contains("segment_len"), "{err}");
    // serde: unknown fields are refused
    let json = serde_json::to_string(&ok).unwrap();
    let back: OnlineConfig = serde_json::from_str(&json).unwrap();
    assert_eq!(back, ok);
    assert!(serde_json::from_str::<OnlineConfig>(r#"{"total_step": 5}"#).is_err());
    assert!(serde_json::from_str::<SacConfig>(r#"{"alpha": 5}"#).is_err());
    assert!(SacConfig {
        init_alpha: 0.0,
        ..SacConfig::default()
    }
    .validate()
    .is_err());
}

#[test]
fn sac_checkpoint_round_trip_keeps_the_temperature() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("ipl_sac.safetensors");
    let cfg = OnlineConfig {
        total_steps: 200,
        eval_every: None,
        ..schedule_config()
    };
    let (_, agent) = short_run(ipl_agent(3), 3, cfg);
    agent.save(&path).unwrap();
    // the checkpoint names the learner by the backend's name
    let r = ipl::core::nn::CheckpointReader::open(&path).unwrap();
    assert_eq!(r.meta("algorithm").unwrap(), "ipl-sac");
    let mut restored = ipl_agent(99);
    restored.load(&path).unwrap();
    assert_eq!(restored.backend().alpha(), agent.backend().alpha());
    let obs = [0.3, 0.1, 0.0, 0.0, -0.4, 0.2];
    let mut a = agent.clone();
    assert_eq!(
        a.act(&obs, false).unwrap(),
        restored.act(&obs, false).unwrap()
    );
}

#[test]
fn reparameterized_step_moves_the_actor_and_leaves_the_critics() {
    let mut ac = ActorCritic::new(&small_net(3), OBS_DIM, ACT_DIM, 8).unwrap();
    let before = ac.clone();
    let obs: Vec<f32> = (0..5 * OBS_DIM).map(|i| (i as f32 * 0.37).sin()).collect();
    let (loss, log_prob) = ac
        .reparameterized_step(&obs, &[0.2; 5], 0.1, false)
        .unwrap();
    assert!(loss.is_finite() && log_prob.len() == 5);
    let params = |m: &ipl::core::nn::Mlp| m.params().iter().map(|p| p.as_vec()).collect::<Vec<_>>();
    assert_eq!(params(&before.critic), params(&ac.critic), "critic stepped");
    assert_eq!(params(&before.target_critic), params(&ac.target_critic));
    for (i, (a, b)) in before
        .actor
        .params()
        .iter()
        .zip(ac.actor.params())
        .enumerate()
    {
        assert_ne!(a.as_vec(), b.as_vec(), "actor param {i} did not move");
    }
    assert_eq!(ac.actor_opt.steps(), 1);
    assert_eq!(ac.critic_opt.steps(), 0);
}

#[test]
fn pebble_steps_critics_first_and_its_targets_every_second_update() {
    // PEBBLE as its authors run it (docs/algorithm.md §4.4): targets move on updates 0, 2, 4, …
    // and stay put in between; the critics are stepped before the actor.
    let mut agent = pebble_agent(0);
    assert!(agent.config().critic_first && agent.config().target_every == 2);
    let mut rng = Rng::seed_from_u64(3);
    let mut rows =
        |d: usize| ndarray::Array2::from_shape_fn((32, d), |_| rng.gen_range(-1.0f32..1.0));
    let batch = ipl::core::Batch {
        replay: Some(ipl::core::Transitions {
            obs: rows(OBS_DIM),
            action: rows(ACT_DIM),
            next_obs: rows(OBS_DIM),
            discount: ndarray::Array1::from_elem(32, 0.99),
            reward: None,
            window: None,
        }),
        preference: None,
        rankings: None,
    };
    let targets = |a: &Pebble| {
        let t = &a.actor_critic().target_critic;
        t.params().iter().map(|p| p.as_vec()).collect::<Vec<_>>()
    };
    let mut moved = Vec::new();
    for _ in 0..4 {
        let before = targets(&agent);
        agent.update(&batch).unwrap();
        moved.push(targets(&agent) != before);
    }
    assert_eq!(moved, [true, false, true, false]);
}

#[test]
fn a_learner_refuses_an_actor_its_backend_cannot_train() {
    // SAC on the offline tanh-mean actor (the saturating setting, docs/algorithm.md §3.4)
    let mut tanh_mean = small_net(3);
    tanh_mean.actor = ActorKind::TanhMean;
    let init = AgentInit {
        obs_dim: OBS_DIM,
        act_dim: ACT_DIM,
        seed: 0,
    };
    let cfg = IplConfig {
        network: tanh_mean.clone(),
        ..IplConfig::default()
    };
    // the learner's error, which must name the actor setting and the kind it needs
    let refused = |built: ipl::core::Result<()>, needs: &str| {
        let err = built.unwrap_err().to_string();
        assert!(
            err.contains("network.actor") && err.contains(needs),
            "{err}"
        );
    };
    let ipl = ipl_sac(cfg, SacConfig::default(), ipl::core::L2::default(), init);
    refused(ipl.map(|_| ()), "\"squashed\"");
    let td = TdConfig::pebble(tanh_mean);
    let pebble = pebble(
        td,
        SacConfig::pebble(),
        RewardEnsembleConfig::default(),
        init,
    );
    refused(pebble.map(|_| ()), "\"squashed\"");
    // weighted likelihood (IQL) on the squashed actor
    let cfg = IplConfig {
        network: small_net(2),
        ..IplConfig::default()
    };
    let iql = ipl::algos::config::IqlConfig::default();
    let ipl = ipl::algos::methods::ipl_iql(cfg, iql, ipl::core::L2::default(), init);
    refused(ipl.map(|_| ()), "\"tanh_mean\"");
    // dropout only acts in the weighted-likelihood step
    let dropout = NetworkConfig {
        actor_dropout: 0.1,
        ..small_net(2)
    };
    let err = dropout.validate().unwrap_err().to_string();
    assert!(err.contains("network.actor_dropout"), "{err}");
}
