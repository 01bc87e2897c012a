//! A run's data made ready: the source's feedback and replay data under the run's sampler, the
//! observation and action widths, and the evaluation task beside them.

use super::config::RunConfig;
use anyhow::{bail, Result};
use ipl_data::Sampler;
use ipl_envs::EvalTask;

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

/// Builds the data and the sampler of `cfg` from `seed`.
pub fn prepare(cfg: &RunConfig, seed: u64) -> Result<Prepared> {
    let eval_task = cfg.eval_task()?;
    let (sampler, obs_dim, act_dim) = load_sampler(cfg, seed)?;
    if eval_task.is_none() && cfg.eval.env.is_none() {
        eprintln!(
            "note: data.env {:?} names no known simulator and eval.env is unset; \
             the run is not evaluated",
            cfg.data.env_name()
        );
    }
    Ok(Prepared {
        sampler,
        obs_dim,
        act_dim,
        eval_task,
    })
}

/// The data of an offline `cfg` under its sampler, with the data's observation and action
/// widths: [`prepare`] without the evaluation task (what a learner trained outside `ipl
/// train` needs, e.g. from Python).
pub fn load_sampler(cfg: &RunConfig, seed: u64) -> Result<(Sampler, usize, usize)> {
    let loaded = cfg.data.load(seed)?;
    let Some((obs_dim, act_dim)) = loaded.dims() else {
        bail!(
            "data source {:?} yields neither feedback nor replay data",
            cfg.data.name()
        );
    };
    let sampler =
        Sampler::with_feedback(loaded.feedback, loaded.replay, cfg.sampler.clone(), seed)?;
    Ok((sampler, obs_dim, act_dim))
}

/// The observation and action widths of a run's data (an online run's: its environment's) and
/// its evaluation task.
pub fn run_widths(cfg: &RunConfig) -> Result<(usize, usize, Option<EvalTask>)> {
    let seed = cfg.train.seed;
    if cfg.data.online().is_some() {
        let e = cfg.train_env()?.make(seed)?;
        return Ok((e.obs_dim(), e.act_dim(), cfg.eval_task()?));
    }
    let prep = prepare(cfg, seed)?;
    Ok((prep.obs_dim, prep.act_dim, prep.eval_task))
}
