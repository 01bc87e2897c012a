//! MetaWorld (v3) from Rust (feature `metaworld`): evaluates the scripted expert and uniform
//! random actions in an MT1 task (docs/algorithm.md §6.1: 500-step episodes, success = any successful
//! step, the task sequence seeded with 0), and with `--generate DIR` writes the data-scaling
//! datasets of docs/algorithm.md §5.5 for the paper's five tasks (or, with `--task`, for one).
//!
//! ```text
//! scripts/setup-python.sh && source .sim/env.sh
//! cargo run --release --features metaworld --example metaworld [-- --task drawer-open
//!     --episodes 20] [-- --generate data/metaworld --episodes-per-kind 100 --pairs 10000
//!     --end-after-successes 25 (none: full 500-step episodes)]
//! ```

mod common;

use anyhow::{bail, Context, Result};
use ipl::envs::metaworld::{self, DatasetConfig, ExpertPolicy, PAPER_TASKS};
use ipl::envs::{evaluate, Env};
use rand::SeedableRng;

const USAGE: &str =
    "usage: metaworld [--task NAME (drawer-open)] [--episodes N (20)] | --generate DIR \
                     [--task NAME (default: every task of the paper)] [--episodes-per-kind N (100)] [--pairs N (10000)] \
                     [--end-after-successes N (25) | none]";

fn main() -> Result<()> {
    // --task: the task evaluated (default drawer-open), or with --generate the one task whose
    // data is written (default every task of the paper)
    let (mut task, mut episodes, mut out) = (None, 20usize, None);
    let mut data = DatasetConfig::default();
    let mut it = std::env::args().skip(1);
    while let Some((flag, value)) = common::next_flag(&mut it, USAGE)? {
        match flag.as_str() {
            "--task" => task = Some(value),
            "--episodes" => episodes = value.parse().context("--episodes")?,
            "--generate" => out = Some(std::path::PathBuf::from(value)),
            "--episodes-per-kind" => data.episodes_per_kind = value.parse().context("count")?,
            "--pairs" => data.pairs = value.parse().context("--pairs")?,
            "--end-after-successes" => {
                data.end_after_successes = match value.as_str() {
                    "none" => None,
                    v => Some(v.parse().context("--end-after-successes")?),
                }
            }
            _ => bail!("unknown flag {flag}\n{USAGE}"),
        }
    }
    if let Some(dir) = out {
        println!("| task | kind | episodes | success | mean length | mean return |");
        println!("|---|---|---:|---:|---:|---:|");
        let tasks: Vec<&str> = match &task {
            Some(t) => vec![t.as_str()],
            None => PAPER_TASKS.to_vec(),
        };
        for task in tasks {
            let (report, _) = metaworld::generate_dataset(task, &data, 0, &dir)?;
            for k in &report.kinds {
                println!(
                    "| {task} | {} | {} | {:.2} | {:.0} | {:.1} |",
                    k.kind.name(),
                    k.episodes,
                    k.success_rate,
                    k.mean_length,
                    k.mean_return
                );
            }
            eprintln!(
                "{task}: wrote {} in {:.1} min",
                report.path.display(),
                report.seconds / 60.0
            );
        }
        return Ok(());
    }
    let task = task.unwrap_or_else(|| "drawer-open".to_string());
    let mut env = metaworld::make(&task, true, 0)?;
    let expert = ExpertPolicy::new(&task)?;
    let space = env.action_space().clone();
    println!("{task}-v3 (goal observable), {episodes} episodes\n");
    println!("| policy | success | return | length |\n|---|---:|---:|---:|");
    let s = evaluate(&mut env, &mut |o| expert.act(o), episodes, 0)?;
    println!(
        "| scripted expert | {:.2} | {:.1} | {:.0} |",
        s.success_rate, s.mean_return, s.mean_length
    );
    // `reset(seed)` re-seeds the task, so the same env gives the random policy the same episodes
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let s = evaluate(&mut env, &mut |_| Ok(space.sample(&mut rng)), episodes, 0)?;
    println!(
        "| uniform random | {:.2} | {:.1} | {:.0} |",
        s.success_rate, s.mean_return, s.mean_length
    );
    Ok(())
}
