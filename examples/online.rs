//! Online preference-based RL on the built-in task: IPL-SAC (no reward network) next to PEBBLE
//! (SAC on a learned reward ensemble), same seed, same environment steps, same query budget,
//! both taught by the scripted teacher `1[R1 < R2]` on undiscounted segment returns
//! (IPL-REFERENCE §4). Evaluated deterministically over 50 episodes next to the scripted expert.
//!
//! ```text
//! cargo run --release --example online [-- --seed S --steps N --budget Q --per-round K
//!     --every F --hidden W --lambda λ --lr LR --segment L --subsample S (0: none)
//!     --pref-batch B --methods ipl,pebble[,oracle] --min-target B --soft-target B
//!     --unbounded B]
//! ```
//!
//! The defaults are the tuned recipe: 20 000 env steps (1 000 random), a query budget of 400
//! (25 per round every 1 000 steps, so the last round is at step 16 000), segments of 25 cut to
//! windows of 13 in IPL's preference batches, `[64, 64]` networks, 3 critics for IPL-SAC (its
//! disagreement ensemble) and 2 for PEBBLE (plus a 3-member reward ensemble), IPL's χ² weight
//! λ = 0.03. `oracle` adds SAC on the true reward as a reference row.

use anyhow::{bail, Context, Result};
use ipl::algos::config::{
    IplConfig, NetworkConfig, OnlineConfig, RewardEnsembleConfig, SacConfig, TdConfig,
};
use ipl::algos::online::{ipl_sac, pebble, run_online, OnlineRun, QueryScorer};
use ipl::algos::{OracleReward, Sac, TwoPhase};
use ipl::core::OfflineRL;
use ipl::envs::{
    evaluate, expert_action, observed_goal, BoxSpace, EvalStats, PointReach, PointReachConfig,
};
use rand::SeedableRng;
use std::time::Instant;

struct Args {
    seed: u64,
    online: OnlineConfig,
    hidden: usize,
    methods: Vec<String>,
    sac: SacConfig,
    lambda: f32,
    lr: f64,
}

fn parse_args() -> Result<Args> {
    let mut a = Args {
        seed: 0,
        online: OnlineConfig {
            total_steps: 20_000,
            random_steps: 1_000,
            feedback_every: 1_000,
            queries_per_round: 25,
            max_feedback: 400,
            segment_len: 25,
            subsample: Some(13),
            uniform_rounds: 1,
            candidate_multiplier: 10,
            replay_batch: 256,
            pref_batch: 16,
            discount: 0.99,
            eval_every: Some(2_000),
            eval_episodes: 50,
            eval_seed: 1_000_000,
        },
        hidden: 64,
        methods: vec!["ipl".into(), "pebble".into()],
        sac: SacConfig::default(),
        lambda: 0.03,
        lr: 3e-4,
    };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let value = it.next().with_context(|| format!("{flag} needs a value"))?;
        let o = &mut a.online;
        match flag.as_str() {
            "--seed" => a.seed = value.parse().context("--seed")?,
            "--steps" => o.total_steps = value.parse().context("--steps")?,
            "--budget" => o.max_feedback = value.parse().context("--budget")?,
            "--per-round" => o.queries_per_round = value.parse().context("--per-round")?,
            "--every" => o.feedback_every = value.parse().context("--every")?,
            "--hidden" => a.hidden = value.parse().context("--hidden")?,
            "--lambda" => a.lambda = value.parse().context("--lambda")?,
            "--lr" => a.lr = value.parse().context("--lr")?,
            "--segment" => o.segment_len = value.parse().context("--segment")?,
            "--subsample" => o.subsample = value.parse().ok().filter(|s: &usize| *s > 0),
            "--pref-batch" => o.pref_batch = value.parse().context("--pref-batch")?,
            "--methods" => a.methods = value.split(',').map(str::to_string).collect(),
            "--min-target" => a.sac.use_min_target = value.parse().context("--min-target")?,
            "--soft-target" => a.sac.use_soft_target = value.parse().context("--soft-target")?,
            "--unbounded" => {
                if value.parse().context("--unbounded")? {
                    a.sac.action_bound = None;
                }
            }
            _ => bail!(
                "unknown flag {flag} (known: --seed --steps --budget --per-round --every \
                 --hidden --methods ipl,pebble,oracle --soft-target B --unbounded B)"
            ),
        }
    }
    a.online.validate()?;
    Ok(a)
}

struct Row {
    method: &'static str,
    run: OnlineRun,
    seconds: f64,
    /// Whether the method learns from the labels (the oracle row reads the true reward).
    uses_labels: bool,
}

fn train<A: OfflineRL + QueryScorer>(
    name: &'static str,
    agent: &mut A,
    env: &PointReach,
    args: &Args,
) -> Result<Row> {
    let start = Instant::now();
    let run = run_online(agent, env, &args.online, args.seed, |p| {
        if let Some(r) = p.round {
            let extra = r
                .metrics
                .get("reward_accuracy")
                .map(|a| format!(", reward accuracy {a:.3}"))
                .unwrap_or_default();
            eprintln!(
                "{name:>8} step {:>6}: {:?} round, {} queries ({} used){extra}",
                p.step, r.mode, r.queries, p.queries_used
            );
        }
        if let Some(e) = p.eval {
            let m = p.metrics.cloned().unwrap_or_default();
            let get = |k: &str| m.get(k).copied().unwrap_or(f64::NAN);
            eprintln!(
                "{name:>8} step {:>6}: return {:>7.2}, success {:.2} (α {:.3}, entropy {:.2}, q {:.2})",
                p.step,
                e.mean_return,
                e.success_rate,
                get("alpha"),
                get("entropy"),
                get("q"),
            );
        }
    })?;
    Ok(Row {
        method: name,
        run,
        seconds: start.elapsed().as_secs_f64(),
        uses_labels: true,
    })
}

fn main() -> Result<()> {
    let args = parse_args()?;
    let env_cfg = PointReachConfig::default();
    let env = PointReach::new(env_cfg.clone())?;
    let (obs_dim, act_dim) = (ipl::envs::OBS_DIM, ipl::envs::ACT_DIM);
    let o = &args.online;

    let mut eval_env = PointReach::new(env_cfg.clone())?;
    let expert = evaluate(
        &mut eval_env,
        &mut |obs: &[f32]| Ok(expert_action(obs, observed_goal(obs)?)?.to_vec()),
        o.eval_episodes,
        o.eval_seed,
    )?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(args.seed);
    let space = BoxSpace::symmetric_unit(act_dim);
    let random = evaluate(
        &mut eval_env,
        &mut |_| Ok(space.sample(&mut rng)),
        o.eval_episodes,
        o.eval_seed,
    )?;

    let network = NetworkConfig {
        hidden: vec![args.hidden, args.hidden],
        critic_ensemble: 3,
        lr: args.lr,
        ..NetworkConfig::default()
    };
    let mut rows = Vec::new();
    let wants = |m: &str| args.methods.iter().any(|x| x == m);
    if wants("ipl") {
        let cfg = IplConfig {
            network: network.clone(),
            lambda: args.lambda,
            ..IplConfig::default()
        };
        let mut agent = ipl_sac(
            cfg,
            args.sac.clone(),
            Some(0.5),
            obs_dim,
            act_dim,
            args.seed,
        )?;
        rows.push(train("IPL-SAC", &mut agent, &env, &args)?);
    }
    if wants("pebble") {
        let td = TdConfig {
            network: NetworkConfig {
                critic_ensemble: 2,
                ..network.clone()
            },
            actor_cosine_steps: None,
        };
        let reward = RewardEnsembleConfig {
            hidden: vec![args.hidden, args.hidden],
            ..RewardEnsembleConfig::default()
        };
        let mut agent = pebble(td, args.sac.clone(), reward, obs_dim, act_dim, args.seed)?;
        rows.push(train("PEBBLE", &mut agent, &env, &args)?);
    }
    if wants("oracle") {
        let td = TdConfig {
            network: NetworkConfig {
                critic_ensemble: 2,
                ..network.clone()
            },
            actor_cosine_steps: None,
        };
        let mut agent = TwoPhase::new(
            td,
            obs_dim,
            act_dim,
            args.seed,
            |c, _, _| Sac::new(args.sac.clone(), act_dim, c.network.lr),
            |_| Ok(OracleReward),
        )?;
        let mut row = train("SAC (true reward)", &mut agent, &env, &args)?;
        row.uses_labels = false;
        rows.push(row);
    }

    println!(
        "\nPointReach, seed {}, {} env steps ({} random), query budget {} ({} per round every {} \
         steps, segments of {}, first round uniform then disagreement among {}× candidates), \
         hidden [{}, {}], IPL λ {}, {} deterministic eval episodes\n",
        args.seed,
        o.total_steps,
        o.random_steps,
        o.max_feedback,
        o.queries_per_round,
        o.feedback_every,
        o.segment_len,
        o.candidate_multiplier,
        args.hidden,
        args.hidden,
        args.lambda,
        o.eval_episodes,
    );
    println!("| method | queries used | env steps | return | success | wall time (s) |");
    println!("|---|---:|---:|---:|---:|---:|");
    let line = |name: &str, q: String, steps: String, e: &EvalStats, t: String| {
        println!(
            "| {name} | {q} | {steps} | {:.2} ± {:.2} | {:.2} | {t} |",
            e.mean_return, e.std_return, e.success_rate
        );
    };
    for r in &rows {
        line(
            r.method,
            if r.uses_labels {
                r.run.queries_used.to_string()
            } else {
                "– (true reward)".into()
            },
            r.run.env_steps.to_string(),
            &r.run.final_eval,
            format!("{:.1}", r.seconds),
        );
    }
    line(
        "scripted expert",
        "–".into(),
        "–".into(),
        &expert,
        "–".into(),
    );
    line(
        "uniform random",
        "–".into(),
        "–".into(),
        &random,
        "–".into(),
    );
    Ok(())
}
