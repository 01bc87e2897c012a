//! K seeds of one config in one process (`ipl train --seeds 1,2,3`): each seed is the
//! single-seed run of [`super::run::train`] with `train.seed` set, into `<out>/seed<N>`, and
//! up to `jobs` of them train at once, one thread each.
//!
//! The runs share nothing: networks, optimisers and RNG streams belong to each run, the
//! kernel's scratch buffers to each thread, and the kernel itself is single-threaded. So every
//! seed's run directory is bit-identical to the one `ipl train --seed N` writes
//! (`tests/cli_train.rs`), and `--resume` continues each seed from its own checkpoint.

use super::config::RunConfig;
use super::run::{train, RunSummary, TrainOptions};
use anyhow::{anyhow, bail, Result};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

/// Trains `cfg` once per seed of `seeds` into `opts.out/seed<N>` on at most `jobs` threads
/// (progress bars only when one run trains at a time). Every seed runs even when another fails;
/// the error then names each failed seed. Returns the summaries in the order of `seeds`.
pub fn train_seeds(
    cfg: &RunConfig,
    seeds: &[u64],
    jobs: usize,
    opts: &TrainOptions,
) -> Result<Vec<RunSummary>> {
    if seeds.is_empty() {
        bail!("--seeds: no seed given");
    }
    if let Some(s) = seeds
        .iter()
        .enumerate()
        .find_map(|(i, s)| seeds[..i].contains(s).then_some(s))
    {
        bail!(
            "--seeds: seed {s} is given twice (both runs would write {}/seed{s})",
            opts.out.display()
        );
    }
    let jobs = jobs.clamp(1, seeds.len());
    let next = AtomicUsize::new(0);
    let results: Vec<Mutex<Option<Result<RunSummary>>>> =
        seeds.iter().map(|_| Mutex::new(None)).collect();
    std::thread::scope(|scope| {
        for _ in 0..jobs {
            scope.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                let Some(&seed) = seeds.get(i) else { break };
                let mut seed_cfg = cfg.clone();
                seed_cfg.train.seed = seed;
                let seed_opts = TrainOptions {
                    out: opts.out.join(format!("seed{seed}")),
                    progress: opts.progress && jobs == 1,
                    ..opts.clone()
                };
                let r = train(&seed_cfg, &seed_opts);
                *results[i].lock().unwrap_or_else(|p| p.into_inner()) = Some(r);
            });
        }
    });
    let mut summaries = Vec::with_capacity(seeds.len());
    let mut failed = Vec::new();
    for (seed, r) in seeds.iter().zip(results) {
        match r.into_inner().unwrap_or_else(|p| p.into_inner()) {
            // A panic in a worker re-panics at the end of the scope, so every slot is filled.
            Some(Ok(s)) => summaries.push(s),
            Some(Err(e)) => failed.push(format!("seed {seed}: {e:#}")),
            None => unreachable!("every worker ran until the seeds ran out"),
        }
    }
    if failed.is_empty() {
        Ok(summaries)
    } else {
        Err(anyhow!(
            "{} of {} seeds failed:\n  {}",
            failed.len(),
            seeds.len(),
            failed.join("\n  ")
        ))
    }
}
