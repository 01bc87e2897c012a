//! `ipl train`: one run from a config and a seed into a run directory, with CSV and TensorBoard
//! logs, evaluation, `last`/`best` checkpoints, exact resume and divergence handling.

use super::config::{DataConfig, RunConfig};
use super::lock::WriterLock;
use super::log_check::{check_rows, rows_meta};
use super::tensorboard::EventWriter;
use crate::builtin;
use anyhow::{anyhow, bail, Context, Result};
pub use ipl_core::fs::write_atomic;
use ipl_core::nn::{CheckpointReader, CheckpointWriter};
use ipl_core::{evaluate_lockstep, AgentInit, Env, IplError, Metrics, OfflineRL};
use ipl_data::{
    read_preferences_npz, read_rankings_npz, read_transitions_npz, Feedback, Sampler, SamplerState,
};
use ipl_envs::EvalTask;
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
/// The latest checkpoint (agent, sampler, step), written at every evaluation.
pub const LAST_CKPT: &str = "last.safetensors";
/// The checkpoint with the best evaluation score (the paper's metric, [`EvalRow::score_mean`]).
pub const BEST_CKPT: &str = "best.safetensors";
/// Written when a run has finished all its steps (sweeps skip such runs).
pub const DONE_FILE: &str = "done.json";
/// An online run's feedback rounds and labelled queries, written when it finishes.
pub const FEEDBACK_FILE: &str = "feedback.json";
/// The header of [`EVAL_FILE`].
pub const EVAL_HEADER: &str =
    "step,updates,return_mean,return_std,success_rate,length_mean,score_mean,score_std,metric";

/// How to run (what is not part of the experiment's definition).
#[derive(Debug, Clone, Default)]
pub struct TrainOptions {
    /// The run directory.
    pub out: PathBuf,
    /// Continue from `out/last.safetensors` when it exists.
    pub resume: bool,
    /// Stop at the first checkpoint written after this many updates (simulates preemption).
    pub stop_after: Option<u64>,
    /// Draw a progress bar.
    pub progress: bool,
}

/// One evaluation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EvalRow {
    /// Step id after which it ran.
    pub step: u64,
    /// Mean episode return.
    pub return_mean: f64,
    /// Std of the episode returns.
    pub return_std: f64,
    /// Fraction of successful episodes.
    pub success_rate: f64,
    /// Mean episode length.
    pub length_mean: f64,
    /// Mean over episodes of the paper's metric ([`ipl_envs::Metric`]).
    pub score_mean: f64,
    /// Population std over episodes of the paper's metric.
    pub score_std: f64,
    /// The metric's name (`d4rl_score`, `success_%`, `return`).
    pub metric: &'static str,
}

impl EvalRow {
    /// The row as `eval.csv` writes it ([`EVAL_HEADER`]), `updates` after the step.
    pub fn csv(&self, updates: u64) -> String {
        format!(
            "{},{updates},{},{},{},{},{},{},{}",
            self.step,
            self.return_mean,
            self.return_std,
            self.success_rate,
            self.length_mean,
            self.score_mean,
            self.score_std,
            self.metric
        )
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

/// The environment copies a run evaluates with, made once per run (a Python simulator takes
/// seconds to start) and reset with the run's fixed episode seeds at every evaluation.
pub struct Evaluator {
    task: EvalTask,
    envs: Vec<Box<dyn Env>>,
    episodes: usize,
    seed: u64,
}

/// Evaluation episode `i` of every run is reset with `EVAL_SEED + i`, whatever the run's seed:
/// every seed and method is measured on the same start states (the authors seed MetaWorld's
/// evaluation env with 0 in every run for the same reason; docs/algorithm.md §6.1).
pub const EVAL_SEED: u64 = 1_000_003;

impl Evaluator {
    /// `lanes` copies of `task` (default: one per episode) for `episodes`-episode evaluations,
    /// episode `i` reset with [`EVAL_SEED`]` + i` at every evaluation; `seed` seeds the copies'
    /// own construction only.
    pub fn new(task: EvalTask, lanes: Option<usize>, episodes: usize, seed: u64) -> Result<Self> {
        let lanes = lanes.unwrap_or(episodes).clamp(1, episodes.max(1));
        let envs = (0..lanes)
            .map(|j| task.make(seed.wrapping_add(j as u64)))
            .collect::<ipl_core::Result<Vec<_>>>()?;
        Ok(Self {
            task,
            envs,
            episodes,
            seed: EVAL_SEED,
        })
    }

    /// Checks that the task's widths are the data's.
    pub fn check_widths(&self, obs_dim: usize, act_dim: usize) -> Result<()> {
        let env = &self.envs[0];
        if (env.obs_dim(), env.act_dim()) != (obs_dim, act_dim) {
            bail!(
                "evaluation task {:?} has obs/act widths {}/{}, the data {obs_dim}/{act_dim}; \
                 set eval.env to the data's simulator (or \"none\")",
                env.name(),
                env.obs_dim(),
                env.act_dim()
            );
        }
        Ok(())
    }

    /// One deterministic evaluation of `agent`, reported as after step `step`.
    pub fn run(&mut self, agent: &mut dyn OfflineRL, step: u64) -> Result<EvalRow> {
        let s = evaluate_lockstep(
            &mut self.envs,
            &mut |obs: &[f32]| agent.act(obs, true),
            self.episodes,
            self.seed,
        )?;
        let metric = self.task.metric();
        let scores: Vec<f64> = s
            .returns
            .iter()
            .zip(&s.successes)
            .map(|(&r, &ok)| metric.episode_score(r, ok))
            .collect();
        let (score_mean, score_std) = super::report::mean_std(&scores);
        Ok(EvalRow {
            step,
            return_mean: s.mean_return,
            return_std: s.std_return,
            success_rate: s.success_rate,
            length_mean: s.mean_length,
            score_mean,
            score_std,
            metric: metric.name(),
        })
    }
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
fn run_widths(cfg: &RunConfig) -> Result<(usize, usize, Option<EvalTask>)> {
    let seed = cfg.train.seed;
    match &cfg.data {
        DataConfig::Online { env, .. } => {
            let e = EvalTask::parse(env, cfg.eval.horizon)?.make(seed)?;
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

/// The git revision of the working directory, or `unknown`.
pub fn git_revision() -> String {
    std::process::Command::new("git")
        .args(["rev-parse", "HEAD"])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .and_then(|o| String::from_utf8(o.stdout).ok())
        .map(|s| s.trim().to_string())
        .filter(|s| !s.is_empty())
        .unwrap_or_else(|| "unknown".into())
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

fn append(path: &Path, header: &str, row: &str) -> Result<()> {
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

/// Runs (or resumes) `cfg` with seed `cfg.train.seed` into `opts.out`.
pub fn train(cfg: &RunConfig, opts: &TrainOptions) -> Result<RunSummary> {
    train_with(cfg, opts, |init| Ok(cfg.method.build(init)?))
}

/// [`train`] with an agent built in code rather than from `cfg.method`: `make` receives the
/// data's observation and action widths and the run's seed ([`AgentInit`]). Everything else (data, sampler,
/// evaluation, logs, checkpoints, `--resume`) is the run directory machinery of `cfg`, whose
/// `method` then only names the run (`cfg.label()`) and must stay the same across a resume.
pub fn train_with(
    cfg: &RunConfig,
    opts: &TrainOptions,
    make: impl FnOnce(AgentInit) -> Result<Box<dyn OfflineRL + Send>>,
) -> Result<RunSummary> {
    if let DataConfig::Online { .. } = &cfg.data {
        return super::online::train_online(cfg, opts, make);
    }
    let seed = cfg.train.seed;
    let t = cfg.train.clone();
    let dir = &opts.out;
    let last_path = dir.join(LAST_CKPT);
    let best_path = dir.join(BEST_CKPT);
    let (resolved, resuming, _lock) = open_run(cfg, opts)?;
    let mut prep = prepare(cfg, seed)?;
    let mut evaluator = prep
        .eval_task
        .clone()
        .map(|task| Evaluator::new(task, cfg.eval.lanes, t.eval_episodes, seed))
        .transpose()?;
    if let Some(e) = &evaluator {
        e.check_widths(prep.obs_dim, prep.act_dim)?;
    }
    let mut agent = make(AgentInit {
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
    write_run_files(dir, &resolved)?;

    let mut start = 0u64;
    let mut best: Option<f64> = None;
    let mut window = MetricsWindow::default();
    // the checkpoint's run metadata (none on a fresh start, where the log check below passes)
    let ckpt_meta = match resuming {
        true => checkpoint_meta(&last_path)?,
        false => HashMap::new(),
    };
    if resuming {
        agent.load(&last_path)?;
        let get = |k: &str| {
            ckpt_meta
                .get(k)
                .ok_or_else(|| anyhow!("{}: missing run.{k}", last_path.display()))
        };
        let updates = get("updates")?;
        start = updates.parse().with_context(|| {
            format!(
                "{}: run.updates {updates:?} is not a count",
                last_path.display()
            )
        })?;
        let st: SamplerState = serde_json::from_str(get("sampler")?)
            .with_context(|| format!("{}: run.sampler", last_path.display()))?;
        prep.sampler.restore(&st)?;
        best = ckpt_meta.get("best_score").and_then(|s| s.parse().ok());
        window = MetricsWindow::read(&ckpt_meta)?;
        if agent.steps() != start {
            bail!(
                "{}: agent has {} updates, the run {start}",
                last_path.display(),
                agent.steps()
            );
        }
    } else {
        clear_outputs(dir);
    }
    truncate_csv(&dir.join(METRICS_FILE), start)?;
    truncate_csv(&dir.join(EVAL_FILE), start)?;
    check_rows(dir, &ckpt_meta, &last_path)?;
    if start >= t.steps {
        return finish(dir, start, start >= t.steps, None, best);
    }
    let mut tb = EventWriter::create(&dir.join("tb"))?;

    let bar = if opts.progress {
        indicatif::ProgressBar::new(t.steps)
    } else {
        indicatif::ProgressBar::hidden()
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {wide_bar} {pos}/{len} {per_sec} {msg}",
        )
        .expect("valid template"),
    );
    bar.set_position(start);
    bar.reset_eta();

    let mut last_eval = None;
    let mut last_ckpt = start;
    for i in start..t.steps {
        let batch = prep.sampler.next_batch();
        let m = agent
            .update(&batch)
            .and_then(|m| match m.iter().find(|(_, v)| !v.is_finite()) {
                Some((k, v)) => Err(IplError::Diverged {
                    metric: k.clone(),
                    value: *v,
                    step: i,
                }),
                None => Ok(m),
            });
        let m = match m {
            Ok(m) => m,
            Err(IplError::Diverged { metric, value, .. }) => {
                bar.abandon();
                let kept = if last_path.exists() {
                    format!(
                        "the last good checkpoint is {} (after {last_ckpt} updates)",
                        last_path.display()
                    )
                } else {
                    "no checkpoint was written before".to_string()
                };
                let msg = format!("run diverged at step {i}; {kept}");
                let full = format!("{msg}: non-finite {metric} ({value})");
                write_atomic(&dir.join("diverged.txt"), format!("{full}\n").as_bytes())?;
                return Err(IplError::Diverged {
                    metric,
                    value,
                    step: i,
                })
                .context(msg);
            }
            Err(e) => return Err(e.into()),
        };
        window.add(&m);
        let updates = i + 1;
        if updates % t.log_every == 0 || updates == t.steps {
            window.log(dir, &mut tb, i)?;
        }
        if i % t.eval_every == 0 || updates == t.steps {
            if let Some(evaluator) = evaluator.as_mut() {
                let e = evaluator.run(agent.as_mut(), i)?;
                log_eval(dir, &mut tb, &e, updates)?;
                bar.set_message(format!("eval {:.2} (step {i})", e.return_mean));
                if best.is_none_or(|b| e.score_mean > b) {
                    best = Some(e.score_mean);
                    save_checkpoint(
                        agent.as_ref(),
                        &best_path,
                        &meta(updates, &prep, best, &window),
                    )?;
                }
                last_eval = Some(e);
            }
            tb.flush()?;
            let mut m = meta(updates, &prep, best, &window);
            m.extend(rows_meta(dir)?);
            save_checkpoint(agent.as_ref(), &last_path, &m)?;
            last_ckpt = updates;
            if opts.stop_after.is_some_and(|k| updates >= k) && updates < t.steps {
                bar.abandon();
                return Ok(RunSummary {
                    updates,
                    finished: false,
                    last_eval,
                    best_score: best,
                });
            }
        }
        bar.inc(1);
    }
    bar.finish();
    finish(dir, t.steps, true, last_eval, best)
}

fn meta(
    updates: u64,
    prep: &Prepared,
    best: Option<f64>,
    window: &MetricsWindow,
) -> Vec<(&'static str, String)> {
    let mut m = window.run_meta(best);
    m.push(("updates", updates.to_string()));
    m.push((
        "sampler",
        serde_json::to_string(&prep.sampler.state()).expect("serialisable"),
    ));
    m
}

/// The metrics of the updates since the last `metrics.csv` row, summed; saved in checkpoints
/// (exactly, as f64 bits) so that a resumed run logs the same rows.
#[derive(Debug, Clone, Default)]
pub(super) struct MetricsWindow {
    sum: Metrics,
    n: u64,
}

impl MetricsWindow {
    /// Adds one update's metrics.
    pub(super) fn add(&mut self, m: &Metrics) {
        for (k, v) in m {
            *self.sum.entry(k.clone()).or_default() += v;
        }
        self.n += 1;
    }

    /// Whether no update was added since the last row.
    pub(super) fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// Writes the window's means as the `metrics.csv` row of `step` (and to TensorBoard),
    /// then empties it.
    pub(super) fn log(&mut self, dir: &Path, tb: &mut EventWriter, step: u64) -> Result<()> {
        let means: Metrics = self
            .sum
            .iter()
            .map(|(k, v)| (k.clone(), v / self.n as f64))
            .collect();
        for (k, v) in &means {
            tb.scalar(&format!("train/{k}"), step, *v as f32)?;
        }
        super::metrics_csv::append_metrics(&dir.join(METRICS_FILE), step, &means)?;
        *self = Self::default();
        Ok(())
    }

    /// The `run.*` metadata every run's checkpoint carries: this window and the best score.
    pub(super) fn run_meta(&self, best: Option<f64>) -> Vec<(&'static str, String)> {
        let bits: std::collections::BTreeMap<&String, u64> =
            self.sum.iter().map(|(k, v)| (k, v.to_bits())).collect();
        let mut m = vec![(
            "window",
            serde_json::to_string(&(self.n, bits)).expect("serialisable"),
        )];
        if let Some(b) = best {
            m.push(("best_score", b.to_string()));
        }
        m
    }

    /// The window [`MetricsWindow::run_meta`] recorded (empty when the checkpoint has none).
    pub(super) fn read(meta: &HashMap<String, String>) -> Result<Self> {
        let Some(w) = meta.get("window") else {
            return Ok(Self::default());
        };
        let (n, bits): (u64, std::collections::BTreeMap<String, u64>) = serde_json::from_str(w)
            .with_context(|| format!("checkpoint metadata run.window {w:?}"))?;
        let sum = bits
            .into_iter()
            .map(|(k, b)| (k, f64::from_bits(b)))
            .collect();
        Ok(Self { sum, n })
    }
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
