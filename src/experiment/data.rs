//! A run's data: the feedback and replay files (or the built-in task's generated data) read
//! and checked, the sampler over them, and the evaluation task beside them.

use super::config::{DataConfig, RunConfig};
use crate::builtin;
use anyhow::{bail, Result};
use ipl_data::{read_preferences_npz, read_rankings_npz, read_transitions_npz, Feedback, Sampler};
use ipl_envs::EvalTask;
use std::path::{Path, PathBuf};

/// The data, the sampler over it and the evaluation task of a run.
pub struct Prepared {
    /// Batches for every update.
    pub sampler: Sampler,
    /// Observation width.
    pub obs_dim: usize,
    /// Action width.
    pub act_dim: usize,
    /// The task evaluations run on (`None`: the run is not evaluated).
    pub eval_task: Option<EvalTask>,
}

fn need_file(p: &Path, key: &str) -> Result<()> {
    match std::fs::metadata(p) {
        Ok(_) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => bail!(
            "missing data file {} ({key}); download or convert it first (`ipl data convert`), \
             or point {key} at it with --set {key}=PATH",
            p.display()
        ),
        // a symlink loop, a permission: not "missing"
        Err(e) => bail!("data file {} ({key}) cannot be read: {e}", p.display()),
    }
}

/// Builds the data and the sampler of `cfg` from `seed`.
pub fn prepare(cfg: &RunConfig, seed: u64) -> Result<Prepared> {
    let eval_task = cfg.eval_task()?;
    match &cfg.data {
        DataConfig::Builtin { task, replay } => {
            let data = task.generate(seed)?;
            Ok(Prepared {
                obs_dim: data.transitions.obs_dim(),
                act_dim: data.transitions.act_dim(),
                sampler: builtin::sampler(&data, cfg.sampler.clone(), *replay, seed)?,
                eval_task,
            })
        }
        DataConfig::Files {
            preferences,
            replay,
            capacity,
            env,
        } => {
            need_file(preferences, "data.preferences")?;
            let mut p = read_preferences_npz(preferences)?;
            if let Some(k) = capacity {
                p = p.with_capacity(*k)?;
            }
            files_prepared(cfg, seed, Feedback::Pairs(p), replay, env, eval_task)
        }
        DataConfig::Rankings {
            rankings,
            replay,
            capacity,
            env,
        } => {
            need_file(rankings, "data.rankings")?;
            let mut r = read_rankings_npz(rankings)?;
            if let Some(k) = capacity {
                r = r.with_capacity(*k)?;
            }
            files_prepared(cfg, seed, Feedback::Rankings(r), replay, env, eval_task)
        }
        DataConfig::Online { .. } => {
            bail!("an online run collects its own data; `ipl train` runs it, there is nothing to prepare")
        }
    }
}

/// The observation and action widths of a run's data (an online run's: its environment's) and
/// its evaluation task.
pub(super) fn run_widths(cfg: &RunConfig) -> Result<(usize, usize, Option<EvalTask>)> {
    let seed = cfg.train.seed;
    match &cfg.data {
        DataConfig::Online { .. } => {
            let e = cfg.train_env()?.make(seed)?;
            Ok((e.obs_dim(), e.act_dim(), cfg.eval_task()?))
        }
        _ => {
            let prep = prepare(cfg, seed)?;
            Ok((prep.obs_dim, prep.act_dim, prep.eval_task))
        }
    }
}

/// The sampler over file feedback and the optional replay file.
fn files_prepared(
    cfg: &RunConfig,
    seed: u64,
    feedback: Feedback,
    replay: &Option<PathBuf>,
    env: &Option<String>,
    eval_task: Option<EvalTask>,
) -> Result<Prepared> {
    if let Some(r) = replay {
        need_file(r, "data.replay")?;
    }
    let r = replay.as_ref().map(read_transitions_npz).transpose()?;
    let (obs_dim, act_dim) = feedback.dims();
    if eval_task.is_none() && cfg.eval.env.is_none() {
        eprintln!(
            "note: data.env {env:?} names no known simulator and eval.env is unset; \
             the run is not evaluated"
        );
    }
    Ok(Prepared {
        sampler: Sampler::with_feedback(Some(feedback), r, cfg.sampler.clone(), seed)?,
        obs_dim,
        act_dim,
        eval_task,
    })
}
