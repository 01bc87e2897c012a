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
    if jobs == 0 {
        bail!("--jobs: at least 1 seed must train at a time, got 0");
    }
    let jobs = jobs.min(seeds.len());
    let next = AtomicUsize::new(0);
    // Each worker takes the next seed until none is left and returns (seed index, result).
    let mut results: Vec<(usize, Result<RunSummary>)> = std::thread::scope(|scope| {
        let workers: Vec<_> = (0..jobs)
            .map(|_| {
                scope.spawn(|| {
                    let mut done = Vec::new();
                    loop {
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        let Some(&seed) = seeds.get(i) else {
                            break done;
                        };
                        let mut seed_cfg = cfg.clone();
                        seed_cfg.train.seed = seed;
                        let seed_opts = TrainOptions {
                            out: opts.out.join(format!("seed{seed}")),
                            progress: opts.progress && jobs == 1,
                            ..opts.clone()
                        };
                        done.push((i, train(&seed_cfg, &seed_opts)));
                    }
                })
            })
            .collect();
        workers
            .into_iter()
            .flat_map(|w| w.join().unwrap_or_else(|p| std::panic::resume_unwind(p)))
            .collect()
    });
    results.sort_by_key(|(i, _)| *i);
    let mut summaries = Vec::with_capacity(seeds.len());
    let mut failed = Vec::new();
    for (i, r) in results {
        match r {
            Ok(s) => summaries.push(s),
            Err(e) => failed.push(format!("seed {}: {e:#}", seeds[i])),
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
