//! Evaluates a policy in native MuJoCo Hopper-v5 (feature `mujoco`): uniform random actions
//! and a zero-torque policy by default, or an agent checkpoint trained on 11-d Hopper
//! observations, reporting returns and D4RL normalised scores (docs/algorithm.md §6.1: deterministic
//! actions, 10 episodes, the 1000-step limit).
//!
//! ```text
//! scripts/setup-python.sh && source .sim/env.sh
//! cargo run --release --features mujoco --example hopper [-- --task hopper|walker2d|halfcheetah
//!     --episodes N --checkpoint agent.safetensors --method method.toml]
//! ```
//!
//! `--method` is a TOML file holding one `MethodConfig` (the `[method]` table of a run config);
//! the checkpoint must come from that method with this task's observation and action sizes.

mod common;

use anyhow::{bail, Context, Result};
use ipl::algos::MethodConfig;
use ipl::core::AgentInit;
use ipl::envs::mujoco::{d4rl_normalized_score, Locomotion, LocomotionTask};
use ipl::envs::{evaluate, BoxSpace, Env, EvalStats};
use rand::SeedableRng;

fn row(name: &str, task: LocomotionTask, s: &EvalStats) {
    println!(
        "| {name} | {:.1} ± {:.1} | {:.1} | {:.0} |",
        s.mean_return,
        s.std_return,
        d4rl_normalized_score(task, s.mean_return),
        s.mean_length
    );
}

const USAGE: &str =
    "usage: hopper [--task hopper|walker2d|halfcheetah (hopper)] [--episodes N (10)] \
                     [--checkpoint agent.safetensors --method method.toml]";

fn main() -> Result<()> {
    let (mut task, mut episodes, mut checkpoint, mut method) =
        (LocomotionTask::Hopper, 10usize, None, None);
    let mut it = std::env::args().skip(1);
    while let Some((flag, value)) = common::next_flag(&mut it, USAGE)? {
        match flag.as_str() {
            "--task" => {
                task = match value.as_str() {
                    "hopper" => LocomotionTask::Hopper,
                    "walker2d" => LocomotionTask::Walker2d,
                    "halfcheetah" => LocomotionTask::HalfCheetah,
                    other => bail!("--task {other}: expected hopper, walker2d or halfcheetah"),
                }
            }
            "--episodes" => episodes = value.parse().context("--episodes")?,
            "--checkpoint" => checkpoint = Some(value),
            "--method" => method = Some(value),
            _ => bail!("unknown flag {flag}\n{USAGE}"),
        }
    }
    let mut env = Locomotion::new(task)?;
    let (obs_dim, act_dim) = (env.obs_dim(), env.act_dim());
    println!(
        "{} (native MuJoCo 3.17.0), {episodes} episodes\n",
        task.gym_id()
    );
    println!("| policy | return | D4RL score | length |\n|---|---:|---:|---:|");
    let space = BoxSpace::symmetric_unit(act_dim);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let random = evaluate(&mut env, &mut |_| Ok(space.sample(&mut rng)), episodes, 0)?;
    row("uniform random", task, &random);
    let zero = evaluate(&mut env, &mut |_| Ok(vec![0.0; act_dim]), episodes, 0)?;
    row("zero torque", task, &zero);
    if let Some(path) = checkpoint {
        let method = method.context("--checkpoint needs --method (the agent's MethodConfig)")?;
        let text = std::fs::read_to_string(&method).with_context(|| method.clone())?;
        let cfg: MethodConfig = toml::from_str(&text).with_context(|| method.clone())?;
        let mut agent = cfg.build(AgentInit {
            obs_dim,
            act_dim,
            seed: 0,
        })?;
        agent
            .load(std::path::Path::new(&path))
            .with_context(|| format!("loading {path} as {}", cfg.label()))?;
        let s = evaluate(&mut env, &mut |o| agent.act(o, true), episodes, 0)?;
        row(&cfg.label(), task, &s);
    }
    Ok(())
}
