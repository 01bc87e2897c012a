//! The run directory: its files, the config check and lock that open it, checkpoints with
//! their `run.*` metadata, CSV appends and truncation, atomic writes, and the `done.json` that
//! closes it. Both training loops ([`super::offline`], [`super::online`]) write through here.

use super::config::RunConfig;
use super::evaluator::{EvalRow, EVAL_HEADER};
use super::lock::WriterLock;
use super::tensorboard::EventWriter;
use anyhow::{bail, Context, Result};
pub use ipl_core::fs::write_atomic;
use ipl_core::nn::{CheckpointReader, CheckpointWriter};
use ipl_core::OfflineRL;
use std::collections::HashMap;
use std::io::Write;
use std::path::{Path, PathBuf};

/// The run directory's files.
pub const CONFIG_FILE: &str = "config.toml";
/// The git revision the run was made from.
pub const GIT_FILE: &str = "git_rev.txt";
/// Metrics averaged over each `log_every` window.
pub const METRICS_FILE: &str = "metrics.csv";
/// One row per evaluation.
pub const EVAL_FILE: &str = "eval.csv";
/// The latest checkpoint (agent, sampler, step), written at every evaluation (and every
/// [`TrainOptions::checkpoint_every`] updates).
pub const LAST_CKPT: &str = "last.safetensors";
/// The checkpoint with the best evaluation score (the paper's metric, [`EvalRow::score_mean`]).
pub const BEST_CKPT: &str = "best.safetensors";
/// Written when a run has finished all its steps (sweeps skip such runs).
pub const DONE_FILE: &str = "done.json";
/// An online run's feedback rounds and labelled queries, written when it finishes.
pub const FEEDBACK_FILE: &str = "feedback.json";
/// How to run (what is not part of the experiment's definition).
#[derive(Debug, Clone, Default)]
pub struct TrainOptions {
    /// The run directory.
    pub out: PathBuf,
    /// Continue from `out/last.safetensors` when it exists.
    pub resume: bool,
    /// Stop at the first checkpoint written after this many updates (simulates preemption).
    pub stop_after: Option<u64>,
    /// Also write `last.safetensors` every this many updates (environment steps online)
    /// between evaluations, so that a preempted run loses less; the results do not depend on it.
    pub checkpoint_every: Option<u64>,
    /// Draw a progress bar.
    pub progress: bool,
}

impl TrainOptions {
    /// Whether [`Self::checkpoint_every`] asks for a checkpoint after `n` updates (steps online).
    pub fn checkpoint_due(&self, n: u64) -> bool {
        self.checkpoint_every.is_some_and(|k| n.is_multiple_of(k))
    }
}

/// What a finished (or stopped) run reports.
#[derive(Debug, Clone)]
pub struct RunSummary {
    /// Updates made in total.
    pub updates: u64,
    /// Whether every step of the schedule was made.
    pub finished: bool,
    /// The last evaluation.
    pub last_eval: Option<EvalRow>,
    /// The best evaluation score (the paper's metric; the return on the built-in task).
    pub best_score: Option<f64>,
}

/// The commit this program was built from (`build.rs`), or `unknown` when built without git.
/// Uncommitted changes in the tree it was built from are not recorded.
pub fn git_revision() -> String {
    env!("IPL_GIT_REV").to_string()
}

/// Saves the agent plus run metadata (`run.*` keys) to `path` atomically ([`write_atomic`]).
pub fn save_checkpoint(agent: &dyn OfflineRL, path: &Path, extra: &[(&str, String)]) -> Result<()> {
    save_checkpoint_with(agent, path, extra, |_| Ok(()))
}

/// [`save_checkpoint`] with more state in the same file: `add` writes it (an online run's
/// replay buffer and loop state), so agent and run never disagree after a crash.
pub fn save_checkpoint_with(
    agent: &dyn OfflineRL,
    path: &Path,
    extra: &[(&str, String)],
    add: impl FnOnce(&mut CheckpointWriter) -> ipl_core::Result<()>,
) -> Result<()> {
    let tmp_agent = path.with_extension("agent.tmp");
    let read = agent
        .save(&tmp_agent)
        .and_then(|()| CheckpointReader::open(&tmp_agent));
    let _ = std::fs::remove_file(&tmp_agent);
    let mut w = CheckpointWriter::from_checkpoint(&read?);
    for (k, v) in extra {
        w.meta(format!("run.{k}"), v);
    }
    add(&mut w)?;
    Ok(w.write(path)?)
}

/// The `run.*` metadata of a checkpoint.
pub fn checkpoint_meta(path: &Path) -> Result<HashMap<String, String>> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let (_, header) = safetensors::SafeTensors::read_metadata(&bytes)?;
    Ok(header
        .metadata()
        .clone()
        .unwrap_or_default()
        .into_iter()
        .filter_map(|(k, v)| k.strip_prefix("run.").map(|k| (k.to_string(), v)))
        .collect())
}

/// Keeps the header and the rows whose first column (the step) is below `end`.
pub(super) fn truncate_csv(path: &Path, end: u64) -> Result<()> {
    if !path.exists() {
        return Ok(());
    }
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut kept = String::new();
    for (i, line) in text.lines().enumerate() {
        let step = line.split(',').next().and_then(|s| s.parse::<u64>().ok());
        if i == 0 || step.is_some_and(|s| s < end) {
            kept.push_str(line);
            kept.push('\n');
        }
    }
    write_atomic(path, kept.as_bytes())?;
    Ok(())
}

pub(super) fn append(path: &Path, header: &str, row: &str) -> Result<()> {
    let new = !path.exists();
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .with_context(|| format!("opening {}", path.display()))?;
    if new {
        writeln!(f, "{header}")?;
    }
    writeln!(f, "{row}")?;
    Ok(())
}

/// Locks `opts.out` for this process (a second writer is refused, naming the holder) and
/// checks it against `cfg`: a directory of another run is refused, and one of the same run
/// only with `--resume`. Returns the resolved config text, whether a checkpoint is resumed,
/// and the lock, to hold until the run is done.
pub(super) fn open_run(cfg: &RunConfig, opts: &TrainOptions) -> Result<(String, bool, WriterLock)> {
    let dir = &opts.out;
    let resolved = cfg.to_toml()?;
    let lock = WriterLock::run_dir(dir)?;
    if dir.join(CONFIG_FILE).exists() {
        let path = dir.join(CONFIG_FILE);
        let old = std::fs::read_to_string(&path)
            .with_context(|| format!("reading {} to resume", path.display()))?;
        if !opts.resume {
            bail!(
                "{} already holds a run; pass --resume to continue it or choose another --out",
                dir.display()
            );
        }
        // What to do when the recorded config cannot be read: the checkpoint still holds the
        // run, and a resume with the same config and --set values writes the config anew.
        let recover = format!(
            "if the run's checkpoint is intact, remove {} and resume with the same command              (same config, --set values and --resume), which writes it again",
            path.display()
        );
        if old.trim().is_empty() {
            bail!(
                "{} is empty: the run's config was lost (a crash while it was written, or an                  edit); {recover}",
                path.display()
            );
        }
        let recorded = super::config::parse(&old, &[]);
        if let Err(e) = &recorded {
            if old != resolved {
                bail!(
                    "{} cannot be read as a run config ({e}): it is cut short or damaged;                      {recover}",
                    path.display()
                );
            }
        }
        // The same run even if a newer ipl writes its config with more (defaulted) fields.
        let same = old == resolved || recorded.is_ok_and(|o| &o == cfg);
        if !same {
            bail!(
                "{} holds a run of a different config; resume with the same config and --set",
                dir.display()
            );
        }
    }
    Ok((resolved, opts.resume && dir.join(LAST_CKPT).exists(), lock))
}

/// Creates the run directory with its config and git revision.
pub(super) fn write_run_files(dir: &Path, resolved: &str) -> Result<()> {
    ipl_core::fs::create_dir_all(dir)?;
    write_atomic(&dir.join(CONFIG_FILE), resolved.as_bytes())?;
    write_atomic(&dir.join(GIT_FILE), (git_revision() + "\n").as_bytes())?;
    Ok(())
}

/// Removes what an earlier run of a directory left (a fresh start).
pub(super) fn clear_outputs(dir: &Path) {
    for f in [
        METRICS_FILE,
        EVAL_FILE,
        DONE_FILE,
        LAST_CKPT,
        BEST_CKPT,
        FEEDBACK_FILE,
    ] {
        let _ = std::fs::remove_file(dir.join(f));
    }
}

/// Appends an evaluation to `eval.csv` (and TensorBoard).
pub(super) fn log_eval(dir: &Path, tb: &mut EventWriter, e: &EvalRow, updates: u64) -> Result<()> {
    append(&dir.join(EVAL_FILE), EVAL_HEADER, &e.csv(updates))?;
    tb.scalar("eval/return", e.step, e.return_mean as f32)?;
    tb.scalar("eval/success_rate", e.step, e.success_rate as f32)?;
    if e.metric != "return" {
        tb.scalar(&format!("eval/{}", e.metric), e.step, e.score_mean as f32)?;
    }
    Ok(())
}

pub(super) fn finish(
    dir: &Path,
    updates: u64,
    finished: bool,
    last_eval: Option<EvalRow>,
    best: Option<f64>,
) -> Result<RunSummary> {
    let done = serde_json::json!({
        "updates": updates,
        "final_return": last_eval.map(|e| e.return_mean),
        "final_score": last_eval.map(|e| e.score_mean),
        "metric": last_eval.map(|e| e.metric),
        "best_score": best,
    });
    write_atomic(&dir.join(DONE_FILE), format!("{done}\n").as_bytes())?;
    Ok(RunSummary {
        updates,
        finished,
        last_eval,
        best_score: best,
    })
}
