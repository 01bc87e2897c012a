//! `ipl train` and `ipl eval` as library calls: one run from a config and a seed into a run
//! directory ([`train`], [`train_with`]), offline or online, and the re-evaluation of a run's
//! checkpoint ([`eval_run`]). The loops live in [`super::offline`] and [`super::online`]; the
//! run directory's files and checkpoints in [`super::run_dir`], re-exported here.

use super::config::RunConfig;
use super::data::run_widths;
use anyhow::{anyhow, bail, Result};
use ipl_core::{AgentInit, OfflineRL};
use std::path::Path;

pub use super::data::{prepare, Prepared};
pub use super::evaluator::{EvalRow, Evaluator, EVAL_HEADER, EVAL_SEED};
pub use super::run_dir::{
    checkpoint_meta, git_revision, save_checkpoint, save_checkpoint_with, write_atomic, RunSummary,
    TrainOptions, BEST_CKPT, CONFIG_FILE, DONE_FILE, EVAL_FILE, FEEDBACK_FILE, GIT_FILE, LAST_CKPT,
    METRICS_FILE,
};
pub use super::source::{
    BuiltinSource, DataSource, FilesSource, Loaded, OnlineSource, RankingsSource,
};

/// Runs (or resumes) `cfg` with seed `cfg.train.seed` into `opts.out`.
pub fn train(cfg: &RunConfig, opts: &TrainOptions) -> Result<RunSummary> {
    train_with(cfg, opts, |init| Ok(cfg.method.build(init)?))
}

/// [`train`] with an agent built in code rather than from `cfg.method`: `make` receives the
/// data's observation and action widths and the run's seed ([`AgentInit`]). Everything else
/// (data, sampler, evaluation, logs, checkpoints, `--resume`) is the run directory machinery of
/// `cfg`, whose `method` then only names the run (`cfg.label()`) and must stay the same across
/// a resume.
pub fn train_with(
    cfg: &RunConfig,
    opts: &TrainOptions,
    make: impl FnOnce(AgentInit) -> Result<Box<dyn OfflineRL + Send>>,
) -> Result<RunSummary> {
    if opts.checkpoint_every == Some(0) {
        bail!("checkpoint_every must be at least 1 (updates), got 0");
    }
    match cfg.data.online() {
        Some(_) => super::online::train_online(cfg, opts, make),
        None => super::offline::train_offline(cfg, opts, make),
    }
}

/// Re-evaluates the `which` checkpoint (`last` or `best`) of a run directory.
pub fn eval_run(dir: &Path, which: &str, episodes: Option<usize>) -> Result<EvalRow> {
    let cfg = super::config::load(&dir.join(CONFIG_FILE), &[])?;
    let path = dir.join(format!("{which}.safetensors"));
    if !path.exists() {
        bail!("{} does not exist", path.display());
    }
    let (obs_dim, act_dim, task) = run_widths(&cfg)?;
    let task = task.ok_or_else(|| {
        anyhow!(
            "{}: the run has no evaluation task (eval.env = \"none\", or data.env names no \
             known simulator); set eval.env in its config",
            dir.display()
        )
    })?;
    let episodes = episodes.unwrap_or(cfg.train.eval_episodes);
    let mut evaluator = Evaluator::new(task, cfg.eval.lanes, episodes, cfg.train.seed)?;
    evaluator.check_widths(obs_dim, act_dim)?;
    let mut agent = cfg.method.build(AgentInit {
        obs_dim,
        act_dim,
        seed: cfg.train.seed,
    })?;
    agent.load(&path)?;
    let step = agent.steps().saturating_sub(1);
    evaluator.run(agent.as_mut(), step)
}
