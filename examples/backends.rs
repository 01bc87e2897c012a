//! One table across backends: IPL and its two-phase counterparts (MR on a learned reward,
//! oracle on the true reward) with each offline backend — IQL, XQL and AWAC — on the built-in
//! task, every method built from config alone (`MethodConfig`), same data, seed and updates.
//! (IPL-SAC is online: see `examples/online.rs`.)
//!
//! ```text
//! cargo run --release --example backends [-- --steps N]
//! ```

mod common;

use anyhow::{bail, Context, Result};
use ipl::algos::config::{
    AwacConfig, IplConfig, IqlConfig, NetworkConfig, RewardModelConfig, TdConfig, XqlConfig,
};
use ipl::algos::{BackendSpec, LearnerConfig, MethodConfig, Plugin};
use ipl::builtin::{evaluate_agent, sampler, train, BuiltinData};
use ipl::core::{AgentInit, BradleyTerry, L2};
use ipl::data::SamplerConfig;
use std::time::Instant;

const USAGE: &str = "usage: backends [--steps N (4000)]";

fn main() -> Result<()> {
    let mut steps: u64 = 4000;
    let mut it = std::env::args().skip(1);
    while let Some((flag, value)) = common::next_flag(&mut it, USAGE)? {
        match flag.as_str() {
            "--steps" => steps = value.parse().context("--steps")?,
            _ => bail!("unknown flag {flag}\n{USAGE}"),
        }
    }
    let recipe = BuiltinData::default();
    let data = recipe.generate(0)?;
    let (o, a) = (data.transitions.obs_dim(), data.transitions.act_dim());
    let network = NetworkConfig {
        hidden: vec![128, 128],
        ..NetworkConfig::default()
    };
    let td = TdConfig {
        network: network.clone(),
        actor_cosine_steps: Some(steps),
        ..TdConfig::default()
    };
    let learners = [
        LearnerConfig::Ipl {
            ipl: IplConfig {
                network,
                ..IplConfig::default()
            },
            preference: Plugin::of(BradleyTerry),
            regularizer: Plugin::of(L2 {
                replay_weight: Some(0.5),
            }),
        },
        LearnerConfig::Mr {
            td: td.clone(),
            reward: ipl::algos::Plugin::of(RewardModelConfig {
                hidden: vec![128, 128],
                ..RewardModelConfig::default()
            }),
        },
        LearnerConfig::Oracle { td },
    ];
    let backends: [fn() -> Plugin<dyn BackendSpec>; 3] = [
        || Plugin::of(IqlConfig::default()),
        || Plugin::of(XqlConfig::default()),
        || Plugin::of(AwacConfig::default()),
    ];
    let batches = SamplerConfig {
        pref_batch: 16,
        replay_batch: 256,
        subsample: Some(16),
        discount: recipe.gamma,
        replay_window: None,
    };
    println!("{steps} updates per method, seed 0, 50 evaluation episodes\n");
    println!("| method | parameters | return (mean ± std) | success | train wall time |");
    println!("|---|---:|---:|---:|---:|");
    for backend in &backends {
        for learner in &learners {
            let method = MethodConfig {
                learner: learner.clone(),
                backend: backend(),
            };
            let mut agent = method.build(AgentInit {
                obs_dim: o,
                act_dim: a,
                seed: 0,
            })?;
            let mut s = sampler(&data, batches.clone(), true, 0)?;
            let start = Instant::now();
            train(agent.as_mut(), &mut s, steps, |_, _| {})?;
            let seconds = start.elapsed().as_secs_f64();
            let eval = evaluate_agent(agent.as_mut(), &recipe.env, 50, 10_000)?;
            println!(
                "| {} | {} | {:.2} ± {:.2} | {:.0}% | {:.1} s |",
                method.label(),
                agent.num_params(),
                eval.mean_return,
                eval.std_return,
                100.0 * eval.success_rate,
                seconds
            );
        }
    }
    Ok(())
}
