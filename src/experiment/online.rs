//! `ipl train` of an online run (`[data] source = "online"`): the loop of [`crate::online`] in
//! a run directory, with the same logs, evaluations and checkpoints as an offline run. Steps are
//! environment steps. A checkpoint holds the agent and the whole loop (replay buffer, queries,
//! RNGs), taken at the first episode boundary at or after each evaluation, so `--resume`
//! continues bit-identically from there.

use super::config::RunConfig;
use super::evaluator::{EvalRow, Evaluator, EVAL_SEED};
use super::log_check::{check_rows, rows_meta};
use super::metric_window::MetricsWindow;
use super::run_dir::{
    checkpoint_meta, clear_outputs, finish, log_eval, open_run, save_checkpoint,
    save_checkpoint_with, truncate_csv, write_atomic, write_run_files, RunSummary, TrainOptions,
    BEST_CKPT, EVAL_FILE, FEEDBACK_FILE, LAST_CKPT, METRICS_FILE,
};
use super::tensorboard::EventWriter;
use crate::online::OnlineLoop;
use anyhow::{anyhow, bail, Context, Result};
use ipl_core::nn::CheckpointReader;
use ipl_core::{AgentInit, Env, OfflineRL};

/// Runs (or resumes) the online run `cfg` into `opts.out` with the agent `make` builds;
/// `opts.stop_after` and `opts.checkpoint_every` count environment steps here.
pub(super) fn train_online(
    cfg: &RunConfig,
    opts: &TrainOptions,
    make: impl FnOnce(AgentInit) -> Result<Box<dyn OfflineRL + Send>>,
) -> Result<RunSummary> {
    if cfg.data.online().is_none() {
        bail!("not an online run: data.source is not \"online\"");
    }
    let (t, seed, dir) = (&cfg.train, cfg.train.seed, &opts.out);
    let online = cfg
        .online(EVAL_SEED)
        .ok_or_else(|| anyhow!("not an online run"))?;
    let last_path = dir.join(LAST_CKPT);
    let (resolved, resuming, _lock) = open_run(cfg, opts)?;
    let task = cfg.train_env()?;
    let train_env = task
        .make(seed)
        .with_context(|| format!("the online run's environment {:?}", task.name()))?;
    let init = AgentInit {
        obs_dim: train_env.obs_dim(),
        act_dim: train_env.act_dim(),
        seed,
    };
    let mut evaluator = cfg
        .eval_task()?
        .map(|task| Evaluator::new(task, cfg.eval.lanes, t.eval_episodes, seed))
        .transpose()?;
    if let Some(e) = &evaluator {
        e.check_widths(init.obs_dim, init.act_dim)?;
    }
    let mut agent = make(init)?;
    let mut run = OnlineLoop::new(train_env, (agent.obs_dim(), agent.act_dim()), &online, seed)?;
    write_run_files(dir, &resolved)?;

    let (mut best, mut window) = (None, MetricsWindow::default());
    // the checkpoint's run metadata (none on a fresh start, where the log check below passes)
    let meta = match resuming {
        true => checkpoint_meta(&last_path)?,
        false => std::collections::HashMap::new(),
    };
    if resuming {
        agent.load(&last_path)?;
        best = meta.get("best_score").and_then(|s| s.parse().ok());
        window = MetricsWindow::read(&meta)?;
        let steps = meta
            .get("steps")
            .ok_or_else(|| anyhow!("{}: missing run.steps", last_path.display()))?;
        let steps: u64 = steps.parse().with_context(|| {
            format!(
                "{}: run.steps {steps:?} is not a count",
                last_path.display()
            )
        })?;
        if steps >= t.steps {
            let updates = meta.get("updates").and_then(|u| u.parse().ok());
            return finish(dir, updates.unwrap_or_default(), true, None, best);
        }
        run.restore(&CheckpointReader::open(&last_path)?)
            .with_context(|| format!("resuming {}", last_path.display()))?;
    } else {
        clear_outputs(dir);
    }
    // rows logged after the checkpoint are made again
    truncate_csv(&dir.join(METRICS_FILE), run.steps() + 1)?;
    truncate_csv(&dir.join(EVAL_FILE), run.steps() + 1)?;
    check_rows(dir, &meta, &last_path)?;
    let mut tb = EventWriter::create(&dir.join("tb"))?;
    let mut last_eval: Option<EvalRow> = None;
    let mut scored = Scored {
        evaluator: evaluator.as_mut(),
        dir,
        best: &mut best,
    };
    if !resuming {
        last_eval = scored.evaluate(&mut agent, &run, &mut tb)?.or(last_eval);
    }
    // a checkpoint is due from the last evaluation (or `checkpoint_every` step) until the next
    // episode boundary
    let mut due = !resuming;
    loop {
        if due && run.at_episode_boundary() {
            tb.flush()?;
            let mut m = loop_meta(&window, *scored.best, &run);
            m.extend(rows_meta(dir)?);
            save_checkpoint_with(agent.as_ref(), &last_path, &m, |w| run.save(w))?;
            due = false;
            if opts.stop_after.is_some_and(|k| run.steps() >= k) {
                return Ok(RunSummary {
                    updates: run.updates(),
                    finished: false,
                    last_eval,
                    best_score: *scored.best,
                });
            }
        }
        if run.finished() {
            break;
        }
        let report = run.step(agent.as_mut())?;
        report.updates.iter().for_each(|m| window.add(m));
        let step = run.steps();
        if (step.is_multiple_of(t.log_every) || step == t.steps) && !window.is_empty() {
            window.log(dir, &mut tb, step)?;
        }
        if step.is_multiple_of(t.eval_every) || step == t.steps {
            last_eval = scored.evaluate(&mut agent, &run, &mut tb)?.or(last_eval);
            due = step < t.steps;
        } else if opts.checkpoint_due(step) {
            due = true;
        }
    }
    tb.flush()?;
    let best = *scored.best;
    // before the final checkpoint: a resume after that checkpoint finds the run over
    write_feedback(dir, &run)?;
    // the final agent, for `ipl eval` (the loop may stand mid-episode: the run is over)
    save_checkpoint(agent.as_ref(), &last_path, &loop_meta(&window, best, &run))?;
    finish(dir, run.updates(), true, last_eval, best)
}

/// `feedback.json` of a finished online run: every feedback round and labelled query (the
/// replay indices of both segments, their true returns and the teacher's label), in order.
fn write_feedback(dir: &std::path::Path, run: &OnlineLoop<Box<dyn Env>>) -> Result<()> {
    let feedback = serde_json::json!({ "rounds": run.rounds(), "queries": run.queries() });
    let text = serde_json::to_string_pretty(&feedback)?;
    write_atomic(&dir.join(FEEDBACK_FILE), format!("{text}\n").as_bytes())?;
    Ok(())
}

/// The `run.*` metadata of an online checkpoint: the metrics window, the best score, and the
/// environment steps and updates made.
fn loop_meta(
    window: &MetricsWindow,
    best: Option<f64>,
    run: &OnlineLoop<Box<dyn Env>>,
) -> Vec<(&'static str, String)> {
    let mut m = window.run_meta(best);
    m.push(("steps", run.steps().to_string()));
    m.push(("updates", run.updates().to_string()));
    m
}

/// Evaluations of a run, with the best score and its checkpoint.
struct Scored<'a> {
    evaluator: Option<&'a mut Evaluator>,
    dir: &'a std::path::Path,
    best: &'a mut Option<f64>,
}

impl Scored<'_> {
    /// Evaluates the agent after `run.steps()` steps (nothing without an evaluation task),
    /// logs the row and keeps `best.safetensors`.
    fn evaluate(
        &mut self,
        agent: &mut Box<dyn OfflineRL + Send>,
        run: &OnlineLoop<Box<dyn Env>>,
        tb: &mut EventWriter,
    ) -> Result<Option<EvalRow>> {
        let Some(evaluator) = self.evaluator.as_deref_mut() else {
            return Ok(None);
        };
        let e = evaluator.run(agent.as_mut(), run.steps())?;
        log_eval(self.dir, tb, &e, run.updates())?;
        if self.best.is_none_or(|b| e.score_mean > b) {
            *self.best = Some(e.score_mean);
            let meta = MetricsWindow::default().run_meta(*self.best);
            save_checkpoint(agent.as_ref(), &self.dir.join(BEST_CKPT), &meta)?;
        }
        Ok(Some(e))
    }
}
