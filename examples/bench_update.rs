//! Times one workload's update for the interleaved comparison with PyTorch
//! (`benches/pytorch/compare.py`, docs/performance.md), or writes what the loss-equality
//! check needs.
//!
//! ```text
//! cargo run --release --example bench_update -- hopper-labels 20      # one JSON line
//! cargo run --release --example bench_update -- hopper-labels 20 --agents 5
//! cargo run --release --example bench_update -- hopper-labels --dump DIR
//! ```
//! `--agents K` times K agents (seeds 1…K) at once in this process, one thread each, and
//! reports their summed rate: what `ipl train --seeds` gets, for `benches/seeds.py` to set
//! against K processes.
//! `--dump` writes `DIR/init.safetensors` (the agent before its first update),
//! `DIR/batch.safetensors` (that update's batch), `DIR/metrics.json` (its losses) and
//! `DIR/after.safetensors` (the agent after it).

use anyhow::{bail, Context, Result};
use ipl::bench::{flops_of_update, workload, WORKLOADS};
use ipl::core::Batch;
use ndarray::{arr0, ArrayViewD};
use safetensors::tensor::{Dtype, TensorView};
use std::path::Path;
use std::time::Instant;

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match args.as_slice() {
        [name, flag, dir] if flag == "--dump" => dump(name, Path::new(dir)),
        [name, seconds] => time(name, seconds.parse().context("seconds: a number")?, 1),
        [name, seconds, flag, k] if flag == "--agents" => time(
            name,
            seconds.parse().context("seconds: a number")?,
            k.parse().context("--agents: a positive whole number")?,
        ),
        _ => {
            let names: Vec<_> = WORKLOADS.iter().map(|w| w.name).collect();
            bail!(
                "usage: bench_update <workload> <seconds> [--agents K] | <workload> --dump <dir>; \
                 workloads: {}",
                names.join(", ")
            )
        }
    }
}

fn time(name: &str, seconds: f64, agents: usize) -> Result<()> {
    if agents == 0 {
        bail!("--agents: at least 1");
    }
    let w = workload(name)?;
    // Counted before the threads start: the kernel's FLOP counter is shared by all of them.
    let flops = flops_of_update(w.agent(1)?.as_mut(), &w.batches(2, 1)?[0])?;
    let start = std::sync::Barrier::new(agents);
    // (updates, seconds) of each agent
    let runs: Vec<(usize, f64)> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..agents as u64)
            .map(|i| {
                let start = &start;
                scope.spawn(move || -> Result<(usize, f64)> {
                    let mut agent = w.agent(1 + i)?;
                    let batches = w.batches(2 + i, 16)?;
                    for b in &batches {
                        agent.update(b)?; // warm-up: allocator caches, page faults
                    }
                    start.wait();
                    let (t0, mut n) = (Instant::now(), 0usize);
                    while n == 0 || t0.elapsed().as_secs_f64() < seconds {
                        agent.update(&batches[n % batches.len()])?;
                        n += 1;
                    }
                    Ok((n, t0.elapsed().as_secs_f64()))
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| {
                h.join()
                    .map_err(|_| anyhow::anyhow!("an agent's thread panicked"))?
            })
            .collect::<Result<_>>()
    })?;
    let rate: f64 = runs.iter().map(|(n, s)| *n as f64 / s).sum();
    let n: usize = runs.iter().map(|r| r.0).sum();
    let s = runs.iter().map(|r| r.1).fold(0.0, f64::max);
    println!(
        "{{\"side\":\"ipl\",\"workload\":\"{name}\",\"agents\":{agents},\"updates\":{n},\
         \"seconds\":{s:.3},\"updates_per_s\":{rate:.3},\"gflop_per_update\":{:.4},\
         \"gflops\":{:.2}}}",
        flops as f64 / 1e9,
        flops as f64 * rate / 1e9
    );
    Ok(())
}

fn dump(name: &str, dir: &Path) -> Result<()> {
    let w = workload(name)?;
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut agent = w.agent(1)?;
    let batch = &w.batches(2, 1)?[0];
    agent.save(&dir.join("init.safetensors"))?;
    write_batch(batch, &dir.join("batch.safetensors"))?;
    let metrics = agent.update(batch)?;
    agent.save(&dir.join("after.safetensors"))?;
    let path = dir.join("metrics.json");
    std::fs::write(&path, serde_json::to_string_pretty(&metrics)?)
        .with_context(|| format!("writing {}", path.display()))?;
    println!("wrote {}", dir.display());
    Ok(())
}

/// The batch's arrays by field name (`preference.obs_1`, `replay.obs`, …), f32, row-major.
fn write_batch(batch: &Batch, path: &Path) -> Result<()> {
    let mut arrays: Vec<(&str, Vec<usize>, Vec<u8>)> = Vec::new();
    let mut add = |name, a: ArrayViewD<f32>| {
        let bytes = a.iter().flat_map(|x| x.to_le_bytes()).collect();
        arrays.push((name, a.shape().to_vec(), bytes))
    };
    if let Some(p) = &batch.preference {
        add("preference.obs_1", p.obs_1.view().into_dyn());
        add("preference.action_1", p.action_1.view().into_dyn());
        add("preference.obs_2", p.obs_2.view().into_dyn());
        add("preference.action_2", p.action_2.view().into_dyn());
        add("preference.label", p.label.view().into_dyn());
        add("preference.discount", arr0(p.discount).into_dyn().view());
    }
    if let Some(r) = &batch.replay {
        add("replay.obs", r.obs.view().into_dyn());
        add("replay.action", r.action.view().into_dyn());
        add("replay.next_obs", r.next_obs.view().into_dyn());
        add("replay.discount", r.discount.view().into_dyn());
    }
    let views = arrays
        .iter()
        .map(|(name, shape, bytes)| Ok((*name, TensorView::new(Dtype::F32, shape.clone(), bytes)?)))
        .collect::<Result<Vec<_>>>()?;
    safetensors::serialize_to_file(views, None, path)
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}
