//! The evaluator every run measures its agent with: environment copies made once per run and
//! reset with the same episode seeds at every evaluation, scored by the task's metric into one
//! `eval.csv` row.

use anyhow::{bail, Result};
use ipl_core::{evaluate_lockstep, Env, OfflineRL};
use ipl_envs::EvalTask;

/// The header of [`EVAL_FILE`].
pub const EVAL_HEADER: &str =
    "step,updates,return_mean,return_std,success_rate,length_mean,score_mean,score_std,metric";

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
        let (score_mean, score_std) = mean_std(&scores);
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

/// mean, population std.
pub fn mean_std(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    (
        m,
        (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n).sqrt(),
    )
}
