//! Online preference-based RL on the built-in task: IPL-SAC (no reward network) next to PEBBLE
//! (SAC on a learned reward ensemble), same seeds, same environment steps, same query budget,
//! both taught by the scripted teacher `1[R1 < R2]` on undiscounted segment returns
//! (docs/algorithm.md §3.4, §4). Evaluated deterministically over 50 episodes next to the scripted expert.
//!
//! ```text
//! cargo run --release --example online [-- FLAGS]     # `-- --help` lists the flags (USAGE)
//! ```
//!
//! The defaults are the recipe of the README's table: the reference's online IPL-SAC config
//! (docs/algorithm.md §7.3) with four settings chosen on seeds 1 and 2 for this 50-step task
//! (the discount, λ, the χ² split and the segment length; README). 20 000 env steps (1 000 random), a
//! query budget of 4 000 (250 per round every 1 000 steps, so the last round is at step
//! 16 000) on segments of 10 used whole, discount γ = 0.9 (an effective horizon of a fifth of
//! the episode, as 0.99 is for MetaWorld's 500 steps; SAC on the true reward does better with
//! it too), preference batches of 32 pairs, `[64, 64]` networks, 3 critics for IPL-SAC (its
//! disagreement ensemble) and 2 for PEBBLE (plus a 3-member reward ensemble), IPL's χ² weight
//! λ = 0.03 on the preference segments only (D_o weighted 0), seeds 0 to 4.
//! The reference's own settings are `--discount 0.99 --segment 25 --subsample 13 --budget 1600
//! --per-round 100 --lambda 0.5 --chi2-replay-weight 0.5`.
//! `oracle` is SAC on the true reward, a reference row.
//!
//! Per method the table gives, over the seeds, the mean ± std of the final evaluation's mean
//! return and success rate, and the best point of the seed-mean learning curve (evaluations
//! every 2 000 steps and the final one; the paper's Table 2 statistic, docs/algorithm.md D9).

use anyhow::{bail, Context, Result};
use ipl::algos::config::{IplConfig, NetworkConfig, RewardEnsembleConfig, SacConfig, TdConfig};
use ipl::algos::{OracleReward, Sac, TwoPhase};
use ipl::core::nn::ActorKind;
use ipl::core::{AgentInit, OfflineRL, L2};
use ipl::data::SamplerConfig;
use ipl::envs::{
    evaluate, expert_action, observed_goal, BoxSpace, EvalStats, PointReach, PointReachConfig,
};
use ipl::experiment::report::{aggregate, mean_std, Curve};
use ipl::online::{ipl_sac, pebble, run_online, OnlineConfig, OnlineRun, OnlineSchedule};
use rand::SeedableRng;
use std::path::PathBuf;
use std::time::Instant;

const USAGE: &str = "usage: online [--seeds 0,1,2,3,4] [--seed S] [--steps N] [--budget Q]
    [--per-round K] [--every F] [--random-steps N] [--hidden W] [--critics E] [--lambda λ]
    [--lr LR] [--segment L] [--subsample S (0: none)] [--pref-batch B]
    [--query-window N (none: whole buffer)] [--updates-per-step U] [--discount γ]
    [--chi2-replay-weight W (none: no split)] [--methods ipl,pebble,oracle]
    [--min-target B] [--soft-target B] [--init-alpha A] [--learn-alpha B]
    [--target-entropy H (none: −|A|)]";

struct Args {
    seeds: Vec<u64>,
    online: OnlineConfig,
    hidden: usize,
    critics: usize,
    methods: Vec<String>,
    sac: SacConfig,
    lambda: f32,
    lr: f64,
    /// IPL's regulariser (its D_o weight `None`: one average over all transitions).
    regularizer: L2,
}

fn parse_args() -> Result<Args> {
    let mut a = Args {
        seeds: vec![0, 1, 2, 3, 4],
        online: OnlineConfig {
            total_steps: 20_000,
            schedule: OnlineSchedule {
                random_steps: 1_000,
                feedback_every: 1_000,
                queries_per_round: 250,
                max_feedback: 4_000,
                segment_len: 10,
                uniform_rounds: 1,
                candidate_multiplier: 10,
                query_window: None,
                updates_per_step: 1,
            },
            sampler: SamplerConfig {
                replay_batch: 256,
                pref_batch: 32,
                subsample: None,
                discount: 0.9,
                replay_window: None,
            },
            eval_every: Some(2_000),
            eval_episodes: 50,
            eval_seed: 1_000_000,
        },
        hidden: 64,
        critics: 3,
        methods: vec!["ipl".into(), "pebble".into(), "oracle".into()],
        sac: SacConfig::default(),
        lambda: 0.03,
        lr: 3e-4,
        regularizer: L2 {
            replay_weight: Some(0.0),
        },
    };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        if flag == "--help" || flag == "-h" {
            println!("{USAGE}");
            std::process::exit(0);
        }
        let value = it.next().with_context(|| format!("{flag} needs a value"))?;
        let o = &mut a.online;
        let ctx = || flag.clone();
        match flag.as_str() {
            "--seed" => a.seeds = vec![value.parse().with_context(ctx)?],
            "--seeds" => {
                a.seeds = value
                    .split(',')
                    .map(str::parse)
                    .collect::<Result<_, _>>()
                    .with_context(ctx)?
            }
            "--steps" => o.total_steps = value.parse().with_context(ctx)?,
            "--random-steps" => o.schedule.random_steps = value.parse().with_context(ctx)?,
            "--budget" => o.schedule.max_feedback = value.parse().with_context(ctx)?,
            "--per-round" => o.schedule.queries_per_round = value.parse().with_context(ctx)?,
            "--every" => o.schedule.feedback_every = value.parse().with_context(ctx)?,
            "--segment" => o.schedule.segment_len = value.parse().with_context(ctx)?,
            "--subsample" => {
                o.sampler.subsample = Some(value.parse().with_context(ctx)?).filter(|s| *s > 0)
            }
            "--pref-batch" => o.sampler.pref_batch = value.parse().with_context(ctx)?,
            "--updates-per-step" => {
                o.schedule.updates_per_step = value.parse().with_context(ctx)?
            }
            "--discount" => o.sampler.discount = value.parse().with_context(ctx)?,
            "--query-window" => {
                o.schedule.query_window = match value.as_str() {
                    "none" => None,
                    v => Some(v.parse().with_context(ctx)?),
                }
            }
            "--hidden" => a.hidden = value.parse().with_context(ctx)?,
            "--critics" => a.critics = value.parse().with_context(ctx)?,
            "--lambda" => a.lambda = value.parse().with_context(ctx)?,
            "--lr" => a.lr = value.parse().with_context(ctx)?,
            "--chi2-replay-weight" => {
                a.regularizer.replay_weight = match value.as_str() {
                    "none" => None,
                    v => Some(v.parse().with_context(ctx)?),
                }
            }
            "--methods" => a.methods = value.split(',').map(str::to_string).collect(),
            "--min-target" => a.sac.use_min_target = value.parse().with_context(ctx)?,
            "--soft-target" => a.sac.use_soft_target = value.parse().with_context(ctx)?,
            "--init-alpha" => a.sac.init_alpha = value.parse().with_context(ctx)?,
            "--learn-alpha" => a.sac.learn_alpha = value.parse().with_context(ctx)?,
            "--target-entropy" => {
                a.sac.target_entropy = match value.as_str() {
                    "none" => None,
                    v => Some(v.parse().with_context(ctx)?),
                }
            }
            _ => bail!("unknown flag {flag}\n{USAGE}"),
        }
    }
    if a.seeds.is_empty() {
        bail!("--seeds needs at least one seed");
    }
    a.online.validate()?;
    a.sac.validate()?;
    Ok(a)
}

/// One method's runs, one per seed.
struct Row {
    method: &'static str,
    runs: Vec<OnlineRun>,
    seconds: f64,
    /// Whether the method learns from the labels (the oracle row reads the true reward).
    uses_labels: bool,
}

fn train<A: OfflineRL>(
    name: &'static str,
    agent: &mut A,
    env: &PointReach,
    online: &OnlineConfig,
    seed: u64,
) -> Result<OnlineRun> {
    let run = run_online(agent, env, online, seed, |p| {
        if let Some(r) = p.round {
            let extra = r
                .metrics
                .get("reward_accuracy")
                .map(|a| format!(", reward accuracy {a:.3}"))
                .unwrap_or_default();
            eprintln!(
                "{name:>8} seed {seed} step {:>6}: {:?} round, {} queries ({} used){extra}",
                p.step, r.mode, r.queries, p.queries_used
            );
        }
        if let Some(e) = p.eval {
            let m = p.metrics.cloned().unwrap_or_default();
            let get = |k: &str| m.get(k).copied().unwrap_or(f64::NAN);
            eprintln!(
                "{name:>8} seed {seed} step {:>6}: return {:>7.2}, success {:.2} (α {:.3}, \
                 entropy {:.2}, q {:.2}, implicit-vs-true reward correlation {:.3})",
                p.step,
                e.mean_return,
                e.success_rate,
                get("alpha"),
                get("entropy"),
                get("q"),
                get("reward_correlation"),
            );
        }
    })?;
    Ok(run)
}

/// The best point `(step, mean return)` of the seed-mean learning curve (intermediate
/// evaluations and the final one), by the aggregation `ipl report` uses.
fn best_of_mean_curve(method: &str, runs: &[OnlineRun]) -> Option<(u64, f64)> {
    let curves: Vec<Curve> = runs
        .iter()
        .map(|r| Curve {
            dir: PathBuf::new(),
            label: method.to_string(),
            metric: "return".to_string(),
            points: r
                .evals
                .iter()
                .map(|(s, e)| (*s, e.mean_return))
                .chain([(r.env_steps, r.final_eval.mean_return)])
                .collect(),
        })
        .collect();
    let best = aggregate(&curves).first()?.max_of_mean()?;
    Some((best.0, best.1))
}

fn main() -> Result<()> {
    let args = parse_args()?;
    let env_cfg = PointReachConfig::default();
    let env = PointReach::new(env_cfg.clone())?;
    let (expert, random) = reference_evals(&env_cfg, &args.online)?;
    let rows = run_methods(&args, &env)?;
    print_table(&args, &rows, &expert, &random)
}

/// The scripted expert's and a uniform random policy's evaluations, the table's reference rows.
fn reference_evals(env_cfg: &PointReachConfig, o: &OnlineConfig) -> Result<(EvalStats, EvalStats)> {
    let act_dim = ipl::envs::ACT_DIM;
    let mut eval_env = PointReach::new(env_cfg.clone())?;
    let expert = evaluate(
        &mut eval_env,
        &mut |obs: &[f32]| Ok(expert_action(obs, observed_goal(obs)?)?.to_vec()),
        o.eval_episodes,
        o.eval_seed,
    )?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let space = BoxSpace::symmetric_unit(act_dim);
    let random = evaluate(
        &mut eval_env,
        &mut |_| Ok(space.sample(&mut rng)),
        o.eval_episodes,
        o.eval_seed,
    )?;
    Ok((expert, random))
}

/// Trains every method `args.methods` names, each on every seed.
fn run_methods(args: &Args, env: &PointReach) -> Result<Vec<Row>> {
    let (obs_dim, act_dim) = (ipl::envs::OBS_DIM, ipl::envs::ACT_DIM);
    let init = |seed| AgentInit {
        obs_dim,
        act_dim,
        seed,
    };
    let o = &args.online;
    // every method here is SAC, whose policy is the squashed actor (docs/algorithm.md §3.4)
    let network = NetworkConfig {
        hidden: vec![args.hidden, args.hidden],
        critic_ensemble: args.critics,
        lr: args.lr,
        actor: ActorKind::Squashed,
        ..NetworkConfig::default()
    };
    let td = TdConfig {
        network: NetworkConfig {
            critic_ensemble: 2,
            ..network.clone()
        },
        ..TdConfig::default()
    };
    let mut rows = Vec::new();
    let wants = |m: &str| args.methods.iter().any(|x| x == m);
    let mut each_seed = |method: &'static str,
                         uses_labels: bool,
                         one: &mut dyn FnMut(u64) -> Result<OnlineRun>|
     -> Result<()> {
        let start = Instant::now();
        let runs = args.seeds.iter().map(|s| one(*s)).collect::<Result<_>>()?;
        rows.push(Row {
            method,
            runs,
            seconds: start.elapsed().as_secs_f64(),
            uses_labels,
        });
        Ok(())
    };
    if wants("ipl") {
        let cfg = IplConfig {
            network: network.clone(),
            lambda: args.lambda,
            ..IplConfig::default()
        };
        each_seed("IPL-SAC", true, &mut |seed| {
            let mut agent = ipl_sac(cfg.clone(), args.sac.clone(), args.regularizer, init(seed))?;
            train("IPL-SAC", &mut agent, env, o, seed)
        })?;
    }
    if wants("pebble") {
        let reward = RewardEnsembleConfig {
            hidden: vec![args.hidden, args.hidden],
            ..RewardEnsembleConfig::default()
        };
        // PEBBLE as its authors run it: critics first, targets every 2, min over critics.
        let pebble_td = TdConfig::pebble(td.network.clone());
        let pebble_sac = SacConfig {
            use_min_target: true,
            use_min_actor: true,
            ..args.sac.clone()
        };
        each_seed("PEBBLE", true, &mut |seed| {
            let mut agent = pebble(
                pebble_td.clone(),
                pebble_sac.clone(),
                reward.clone(),
                init(seed),
            )?;
            train("PEBBLE", &mut agent, env, o, seed)
        })?;
    }
    if wants("oracle") {
        each_seed("SAC (true reward)", false, &mut |seed| {
            let mut agent = TwoPhase::new(
                td.clone(),
                init(seed),
                |c, _, _| Sac::new(args.sac.clone(), act_dim, c.network.lr),
                |_| Ok(OracleReward),
            )?;
            train("SAC", &mut agent, env, o, seed)
        })?;
    }
    Ok(rows)
}

/// Prints the run's settings and the results table (Markdown), reference rows last.
fn print_table(args: &Args, rows: &[Row], expert: &EvalStats, random: &EvalStats) -> Result<()> {
    let o = &args.online;
    println!(
        "\nPointReach, seeds {:?}, {} env steps ({} random), query budget {} ({} per round every \
         {} steps, segments of {}, first round uniform then disagreement among {}× candidates), \
         hidden [{}, {}], γ {}, IPL λ {} (D_o weight {}), {} deterministic eval episodes\n",
        args.seeds,
        o.total_steps,
        o.schedule.random_steps,
        o.schedule.max_feedback,
        o.schedule.queries_per_round,
        o.schedule.feedback_every,
        o.schedule.segment_len,
        o.schedule.candidate_multiplier,
        args.hidden,
        args.hidden,
        o.sampler.discount,
        args.lambda,
        args.regularizer
            .replay_weight
            .map_or("none: one average".to_string(), |w| w.to_string()),
        o.eval_episodes,
    );
    println!(
        "| method | queries used | env steps | final return | final success | best of seed-mean \
         curve (step) | per-seed final returns | wall time (s) |"
    );
    println!("|---|---:|---:|---:|---:|---:|---|---:|");
    for r in rows {
        let finals: Vec<f64> = r.runs.iter().map(|x| x.final_eval.mean_return).collect();
        let success: Vec<f64> = r.runs.iter().map(|x| x.final_eval.success_rate).collect();
        let ((m, s), (sm, ss)) = (mean_std(&finals), mean_std(&success));
        let (best_step, best) =
            best_of_mean_curve(r.method, &r.runs).context("a method without evaluations")?;
        let per_seed: Vec<String> = finals.iter().map(|v| format!("{v:.2}")).collect();
        let queries = if r.uses_labels {
            r.runs[0].queries_used.to_string()
        } else {
            "– (true reward)".into()
        };
        println!(
            "| {} | {queries} | {} | {m:.2} ± {s:.2} | {sm:.2} ± {ss:.2} | {best:.2} ({best_step}) \
             | {} | {:.1} |",
            r.method,
            r.runs[0].env_steps,
            per_seed.join(", "),
            r.seconds
        );
    }
    let line = |name: &str, e: &EvalStats| {
        println!(
            "| {name} | – | – | {:.2} ± {:.2} (episodes) | {:.2} | – | – | – |",
            e.mean_return, e.std_return, e.success_rate
        );
    };
    line("scripted expert", expert);
    line("uniform random", random);
    Ok(())
}
