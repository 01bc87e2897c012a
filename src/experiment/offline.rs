//! The offline training loop of `ipl train`: updates on batches of the run's sampler, with
//! metric rows, evaluations, `last`/`best` checkpoints, exact resume and divergence handling
//! (docs/experiments.md). It reads and writes the run directory through [`super::run_dir`].

use super::config::RunConfig;
use super::data::{prepare, Prepared};
use super::evaluator::{EvalRow, Evaluator};
use super::log_check::{check_rows, rows_meta};
use super::metric_window::MetricsWindow;
use super::run_dir::{
    checkpoint_meta, clear_outputs, finish, log_eval, open_run, save_checkpoint, truncate_csv,
    write_atomic, write_run_files, RunSummary, TrainOptions, BEST_CKPT, EVAL_FILE, LAST_CKPT,
    METRICS_FILE,
};
use super::tensorboard::EventWriter;
use anyhow::{anyhow, bail, Context, Result};
use ipl_core::{check_finite, AgentInit, IplError, Metrics, OfflineRL};
use ipl_data::SamplerState;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// An agent as the loops hold it.
type Agent = Box<dyn OfflineRL + Send>;

/// Runs (or resumes) the offline run `cfg` into `opts.out` with the agent `make` builds.
pub(super) fn train_offline(
    cfg: &RunConfig,
    opts: &TrainOptions,
    make: impl FnOnce(AgentInit) -> Result<Agent>,
) -> Result<RunSummary> {
    let (seed, dir) = (cfg.train.seed, &opts.out);
    let (resolved, resuming, _lock) = open_run(cfg, opts)?;
    let mut prep = prepare(cfg, seed)?;
    let evaluator = prep
        .eval_task
        .clone()
        .map(|task| Evaluator::new(task, cfg.eval.lanes, cfg.train.eval_episodes, seed))
        .transpose()?;
    if let Some(e) = &evaluator {
        e.check_widths(prep.obs_dim, prep.act_dim)?;
    }
    let mut agent = build_agent(&prep, seed, make)?;
    write_run_files(dir, &resolved)?;

    let last_path = dir.join(LAST_CKPT);
    let resumed = match resuming {
        true => Resumed::read(&last_path, agent.as_mut(), &mut prep)?,
        false => {
            clear_outputs(dir);
            // a resumed run has what the hand-over fits in its checkpoint
            prep.sampler.hand_over_pairs(agent.as_mut())?;
            Resumed::default()
        }
    };
    truncate_csv(&dir.join(METRICS_FILE), resumed.start)?;
    truncate_csv(&dir.join(EVAL_FILE), resumed.start)?;
    check_rows(dir, &resumed.meta, &last_path)?;
    if resumed.start >= cfg.train.steps {
        return finish(dir, resumed.start, true, None, resumed.best);
    }
    let mut run = OfflineRun {
        dir,
        last_path,
        prep,
        evaluator,
        agent,
        best: resumed.best,
        window: resumed.window,
        tb: EventWriter::create(&dir.join("tb"))?,
        last_eval: None,
        last_ckpt: resumed.start,
    };
    run.train(cfg, opts, resumed.start)
}

/// The agent for the data's widths, refused if it was built for others.
fn build_agent(
    prep: &Prepared,
    seed: u64,
    make: impl FnOnce(AgentInit) -> Result<Agent>,
) -> Result<Agent> {
    let agent = make(AgentInit {
        obs_dim: prep.obs_dim,
        act_dim: prep.act_dim,
        seed,
    })?;
    if (agent.obs_dim(), agent.act_dim()) != (prep.obs_dim, prep.act_dim) {
        bail!(
            "the agent has obs/act widths {}/{}, the run's data {}/{}",
            agent.obs_dim(),
            agent.act_dim(),
            prep.obs_dim,
            prep.act_dim
        );
    }
    Ok(agent)
}

/// What a resumed run takes from its last checkpoint (all empty on a fresh start, where the
/// log check passes).
#[derive(Default)]
struct Resumed {
    start: u64,
    best: Option<f64>,
    window: MetricsWindow,
    meta: HashMap<String, String>,
}

impl Resumed {
    /// Loads the agent and the sampler's position from `last_path` and reads the run's
    /// counters, best score and metric window from its metadata.
    fn read(last_path: &Path, agent: &mut dyn OfflineRL, prep: &mut Prepared) -> Result<Self> {
        let meta = checkpoint_meta(last_path)?;
        agent.load(last_path)?;
        let get = |k: &str| {
            meta.get(k)
                .ok_or_else(|| anyhow!("{}: missing run.{k}", last_path.display()))
        };
        let updates = get("updates")?;
        let start = updates.parse().with_context(|| {
            format!(
                "{}: run.updates {updates:?} is not a count",
                last_path.display()
            )
        })?;
        let st: SamplerState = serde_json::from_str(get("sampler")?)
            .with_context(|| format!("{}: run.sampler", last_path.display()))?;
        prep.sampler.restore(&st)?;
        let best = meta.get("best_score").and_then(|s| s.parse().ok());
        let window = MetricsWindow::read(&meta)?;
        if agent.steps() != start {
            bail!(
                "{}: agent has {} updates, the run {start}",
                last_path.display(),
                agent.steps()
            );
        }
        Ok(Self {
            start,
            best,
            window,
            meta,
        })
    }
}

/// A run in progress: the agent, its data and evaluator, and what the run directory holds.
struct OfflineRun<'a> {
    dir: &'a Path,
    last_path: PathBuf,
    prep: Prepared,
    evaluator: Option<Evaluator>,
    agent: Agent,
    best: Option<f64>,
    window: MetricsWindow,
    tb: EventWriter,
    last_eval: Option<EvalRow>,
    /// Updates at the last `last.safetensors`.
    last_ckpt: u64,
}

impl OfflineRun<'_> {
    /// Updates from `start` to `train.steps`: a metrics row every `log_every` updates, an
    /// evaluation and checkpoint every `eval_every` (and at the end), a checkpoint alone every
    /// `opts.checkpoint_every`, a stop at the first checkpoint after `opts.stop_after` updates.
    fn train(&mut self, cfg: &RunConfig, opts: &TrainOptions, start: u64) -> Result<RunSummary> {
        let t = &cfg.train;
        let bar = progress_bar(opts.progress, t.steps, start);
        for i in start..t.steps {
            let m = self.update(i, &bar)?;
            self.window.add(&m);
            let updates = i + 1;
            if updates.is_multiple_of(t.log_every) || updates == t.steps {
                self.window.log(self.dir, &mut self.tb, i)?;
            }
            let evaluate = i.is_multiple_of(t.eval_every) || updates == t.steps;
            if evaluate {
                self.evaluate(i, &bar)?;
            }
            if evaluate || opts.checkpoint_due(updates) {
                self.write_last(updates)?;
                if opts.stop_after.is_some_and(|k| updates >= k) && updates < t.steps {
                    bar.abandon();
                    return Ok(self.summary(updates, false));
                }
            }
            bar.inc(1);
        }
        bar.finish();
        finish(self.dir, t.steps, true, self.last_eval, self.best)
    }

    /// Update `i`; a non-finite metric ends the run with `diverged.txt`, naming the last good
    /// checkpoint (which stays as it was).
    fn update(&mut self, i: u64, bar: &indicatif::ProgressBar) -> Result<Metrics> {
        let batch = self.prep.sampler.next_batch();
        // every agent's metrics, a plugin's too: a non-finite one ends the run
        let m = self
            .agent
            .update(&batch)
            .and_then(|m| check_finite(&m, i).map(|()| m));
        match m {
            Ok(m) => Ok(m),
            Err(IplError::Diverged { metric, value, .. }) => {
                bar.abandon();
                let kept = if self.last_path.exists() {
                    format!(
                        "the last good checkpoint is {} (after {} updates)",
                        self.last_path.display(),
                        self.last_ckpt
                    )
                } else {
                    "no checkpoint was written before".to_string()
                };
                let msg = format!("run diverged at step {i}; {kept}");
                let full = format!("{msg}: non-finite {metric} ({value})");
                write_atomic(
                    &self.dir.join("diverged.txt"),
                    format!("{full}\n").as_bytes(),
                )?;
                Err(IplError::Diverged {
                    metric,
                    value,
                    step: i,
                })
                .context(msg)
            }
            Err(e) => Err(e.into()),
        }
    }

    /// After update `i`: an evaluation (keeping `best.safetensors`) when the run has a task.
    fn evaluate(&mut self, i: u64, bar: &indicatif::ProgressBar) -> Result<()> {
        let updates = i + 1;
        if let Some(evaluator) = self.evaluator.as_mut() {
            let e = evaluator.run(self.agent.as_mut(), i)?;
            log_eval(self.dir, &mut self.tb, &e, updates)?;
            bar.set_message(format!("eval {:.2} (step {i})", e.return_mean));
            if self.best.is_none_or(|b| e.score_mean > b) {
                self.best = Some(e.score_mean);
                let best_path = self.dir.join(BEST_CKPT);
                save_checkpoint(self.agent.as_ref(), &best_path, &self.meta(updates))?;
            }
            self.last_eval = Some(e);
        }
        Ok(())
    }

    /// `last.safetensors` after `updates` updates, with the run's metadata and log row counts.
    fn write_last(&mut self, updates: u64) -> Result<()> {
        self.tb.flush()?;
        let mut m = self.meta(updates);
        m.extend(rows_meta(self.dir)?);
        save_checkpoint(self.agent.as_ref(), &self.last_path, &m)?;
        self.last_ckpt = updates;
        Ok(())
    }

    /// The `run.*` metadata of a checkpoint after `updates` updates: the metric window, the
    /// best score, the update count and the sampler's position.
    fn meta(&self, updates: u64) -> Vec<(&'static str, String)> {
        let mut m = self.window.run_meta(self.best);
        m.push(("updates", updates.to_string()));
        m.push((
            "sampler",
            serde_json::to_string(&self.prep.sampler.state()).expect("serialisable"),
        ));
        m
    }

    fn summary(&self, updates: u64, finished: bool) -> RunSummary {
        RunSummary {
            updates,
            finished,
            last_eval: self.last_eval,
            best_score: self.best,
        }
    }
}

/// The progress bar of a run at `start` of `steps` updates (hidden unless `show`).
fn progress_bar(show: bool, steps: u64, start: u64) -> indicatif::ProgressBar {
    let bar = match show {
        true => indicatif::ProgressBar::new(steps),
        false => indicatif::ProgressBar::hidden(),
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {wide_bar} {pos}/{len} {per_sec} {msg}",
        )
        .expect("valid template"),
    );
    bar.set_position(start);
    bar.reset_eta();
    bar
}
