//! The main job on the built-in task: IPL-IQL learns PointReach from preferences alone, next to
//! the paper's two baselines (MR: a reward network + IQL; oracle IQL on the true reward), all
//! with the same data, seed and number of updates.
//!
//! ```text
//! cargo run --release --example quickstart [-- --steps N --seed S --hidden W --eval-episodes N]
//! ```

mod common;

use anyhow::{bail, Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use ipl::algos::config::{IplConfig, IqlConfig, NetworkConfig, RewardModelConfig, TdConfig};
use ipl::algos::methods::{ipl_iql, mr_iql, oracle_iql};
use ipl::builtin::{evaluate_agent, sampler, train, BuiltinData};
use ipl::core::{AgentInit, OfflineRL};
use ipl::data::SamplerConfig;
use ipl::envs::{evaluate, expert_action, observed_goal, EvalStats, PointReach};
use std::time::Instant;

const USAGE: &str = "usage: quickstart [--steps N (4000)] [--seed S (0)] [--hidden W (128)] \
                     [--eval-episodes N (50)]";

/// Command-line knobs; everything else is the fixed recipe below.
struct Args {
    steps: u64,
    seed: u64,
    hidden: usize,
    eval_episodes: usize,
}

fn parse_args() -> Result<Args> {
    let mut a = Args {
        steps: 4000,
        seed: 0,
        hidden: 128,
        eval_episodes: 50,
    };
    let mut it = std::env::args().skip(1);
    while let Some((flag, value)) = common::next_flag(&mut it, USAGE)? {
        match flag.as_str() {
            "--steps" => a.steps = value.parse().context("--steps")?,
            "--seed" => a.seed = value.parse().context("--seed")?,
            "--hidden" => a.hidden = value.parse().context("--hidden")?,
            "--eval-episodes" => a.eval_episodes = value.parse().context("--eval-episodes")?,
            _ => bail!("unknown flag {flag}\n{USAGE}"),
        }
    }
    Ok(a)
}

struct Row {
    method: &'static str,
    params: Option<usize>,
    eval: EvalStats,
    seconds: f64,
}

fn run(
    name: &'static str,
    agent: &mut dyn OfflineRL,
    data: &ipl::builtin::TaskData,
    args: &Args,
    env: &ipl::envs::PointReachConfig,
) -> Result<Row> {
    let cfg = SamplerConfig {
        pref_batch: 16,
        replay_batch: 256,
        subsample: Some(16),
        discount: 0.99,
        replay_window: None,
    };
    let mut s = sampler(data, cfg, true, args.seed)?;
    let bar = ProgressBar::new(args.steps).with_style(
        ProgressStyle::with_template(
            "{prefix:>12} [{bar:30}] {pos}/{len} {per_sec:>10} eta {eta:>4} {msg}",
        )?
        .progress_chars("=> "),
    );
    bar.set_prefix(name);
    let start = Instant::now();
    train(agent, &mut s, args.steps, |step, m| {
        bar.inc(1);
        if step % 100 == 0 {
            let loss = m.get("preference_loss").copied().unwrap_or(f64::NAN);
            bar.set_message(format!("preference_loss {loss:.4}"));
        }
    })?;
    let seconds = start.elapsed().as_secs_f64();
    let eval = evaluate_agent(agent, env, args.eval_episodes, 10_000 + args.seed)?;
    bar.finish_with_message(format!(
        "return {:.2}, success {:.0}%",
        eval.mean_return,
        100.0 * eval.success_rate
    ));
    Ok(Row {
        method: name,
        params: Some(agent.num_params()),
        eval,
        seconds,
    })
}

fn main() -> Result<()> {
    let args = parse_args()?;
    let recipe = BuiltinData::default();
    let t0 = Instant::now();
    let data = recipe.generate(args.seed)?;
    let counts = data.preferences.label_counts();
    println!(
        "PointReach: {} offline transitions (expert / noisy / wrong-goal / random episodes), {} labelled pairs (segment {}, {} prefer segment 2), generated in {:.1}s",
        data.transitions.len(),
        data.preferences.len(),
        recipe.segment_len,
        counts.one,
        t0.elapsed().as_secs_f64()
    );
    let init = AgentInit {
        obs_dim: data.transitions.obs_dim(),
        act_dim: data.transitions.act_dim(),
        seed: args.seed,
    };
    let network = NetworkConfig {
        hidden: vec![args.hidden; 2],
        ..NetworkConfig::default()
    };
    let iql = IqlConfig::default();
    let td = TdConfig {
        network: network.clone(),
        actor_cosine_steps: Some(args.steps),
        ..TdConfig::default()
    };
    let mut rows = Vec::new();
    let mut agent = ipl_iql(
        IplConfig {
            network: network.clone(),
            ..IplConfig::default()
        },
        iql.clone(),
        ipl::core::L2 {
            replay_weight: Some(0.5),
        },
        init,
    )?;
    rows.push(run("IPL-IQL", &mut agent, &data, &args, &recipe.env)?);
    let reward = RewardModelConfig {
        hidden: vec![args.hidden; 2],
        ..RewardModelConfig::default()
    };
    let mut agent = mr_iql(td.clone(), iql.clone(), reward, init)?;
    rows.push(run("MR-IQL", &mut agent, &data, &args, &recipe.env)?);
    let mut agent = oracle_iql(td, iql, init)?;
    rows.push(run("Oracle IQL", &mut agent, &data, &args, &recipe.env)?);

    // References: the scripted expert and uniform random actions on the same evaluation seeds.
    let mut env = PointReach::new(recipe.env.clone())?;
    let expert = evaluate(
        &mut env,
        &mut |obs| Ok(expert_action(obs, observed_goal(obs)?)?.to_vec()),
        args.eval_episodes,
        10_000 + args.seed,
    )?;
    rows.push(Row {
        method: "expert (scripted)",
        params: None,
        eval: expert,
        seconds: 0.0,
    });
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(args.seed);
    let space = ipl::envs::BoxSpace::symmetric_unit(init.act_dim);
    let random = evaluate(
        &mut env,
        &mut |_| Ok(space.sample(&mut rng)),
        args.eval_episodes,
        10_000 + args.seed,
    )?;
    rows.push(Row {
        method: "random",
        params: None,
        eval: random,
        seconds: 0.0,
    });

    println!(
        "\n{} updates per method, seed {}, {} evaluation episodes\n",
        args.steps, args.seed, args.eval_episodes
    );
    println!("| method | parameters | return (mean ± std) | success | train wall time |");
    println!("|---|---:|---:|---:|---:|");
    for r in &rows {
        let params = r.params.map_or("–".to_string(), |p| p.to_string());
        let wall = if r.seconds > 0.0 {
            format!("{:.1} s", r.seconds)
        } else {
            "–".into()
        };
        println!(
            "| {} | {} | {:.2} ± {:.2} | {:.0}% | {} |",
            r.method,
            params,
            r.eval.mean_return,
            r.eval.std_return,
            100.0 * r.eval.success_rate,
            wall
        );
    }
    Ok(())
}
