//! MetaWorld MT1 v3 tasks (feature `metaworld`): the environment, its scripted expert, and the
//! generator of the paper's data-scaling datasets (docs/algorithm.md §5.5).
//!
//! MetaWorld on PyPI has only v3 tasks; the paper used v2, so every number produced here is a v3
//! number (docs/algorithm.md D10). Evaluation follows docs/algorithm.md §6.1: 500-step episodes, a new random goal at
//! each reset, the task sequence fixed by the construction seed (the reference always uses 0).

use crate::label::label_pairs;
use crate::python::{call_shim, sim_err, PyTask};
use ipl_core::{IplError, Result};
use ipl_data::{write_preferences_npz, Episode, PreferenceDataset};
use numpy::{PyReadonlyArray1, PyReadonlyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The five tasks of the paper's MetaWorld data-scaling table.
pub const PAPER_TASKS: [&str; 5] = [
    "button-press",
    "drawer-open",
    "sweep-into",
    "plate-slide",
    "assembly",
];

/// A MetaWorld MT1 task as an [`Env`](crate::Env).
pub type MetaWorldEnv = PyTask;

/// The MT1 task `task` (e.g. `drawer-open`; the `-v3` suffix is added), goal observable or
/// hidden, seeded with `seed`. `reset(seed)` re-seeds MetaWorld's RNG before drawing the new
/// object/goal position, so episode `i` of [`evaluate`](fn@crate::evaluate) (seed `seed + i`) is the
/// same in every evaluation: the fixed evaluation seeding of docs/algorithm.md §6.1.
pub fn make(task: &str, goal_observable: bool, seed: u64) -> Result<MetaWorldEnv> {
    PyTask::build(
        format!("metaworld {task}"),
        "MetaWorldTask",
        (task, goal_observable, seed),
    )
}

/// What kind of behaviour produced an episode of the offline data (docs/algorithm.md §5.5 step 1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DataKind {
    /// The scripted expert on the true task, plus Gaussian noise.
    Expert,
    /// The scripted expert pursuing a different (far) task configuration, plus noise.
    WrongGoal,
    /// The scripted expert of another MetaWorld task, plus noise.
    CrossEnv,
    /// Uniform random actions.
    Random,
}

impl DataKind {
    /// All kinds, in the order the generator emits them.
    pub const ALL: [DataKind; 4] = [
        DataKind::Expert,
        DataKind::WrongGoal,
        DataKind::CrossEnv,
        DataKind::Random,
    ];

    /// The name the Python collector takes.
    pub fn name(self) -> &'static str {
        match self {
            DataKind::Expert => "expert",
            DataKind::WrongGoal => "wrong_goal",
            DataKind::CrossEnv => "cross_env",
            DataKind::Random => "random",
        }
    }
}

/// The generator's parameters (defaults: docs/algorithm.md §5.5).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DatasetConfig {
    /// Episodes of each [`DataKind`].
    pub episodes_per_kind: usize,
    /// Std of the Gaussian action noise added to the experts (`--epsilon`).
    pub epsilon: f32,
    /// Labelled segment pairs (`--capacity`).
    pub pairs: usize,
    /// Steps per segment.
    pub segment_len: usize,
    /// Discount of the labeller's segment returns.
    pub discount: f32,
    /// An episode ends at its n-th successful step (`Some(25)`, the authors' script); `None`
    /// runs every episode to MetaWorld's 500 steps, as the paper's appendix describes its data
    /// (400 episodes, 200,000 steps). docs/RESULTS.md §2 compares the two.
    pub end_after_successes: Option<usize>,
}

impl Default for DatasetConfig {
    fn default() -> Self {
        Self {
            episodes_per_kind: 100,
            epsilon: 1.0,
            pairs: 10_000,
            segment_len: 25,
            discount: 0.99,
            end_after_successes: Some(25),
        }
    }
}

impl DatasetConfig {
    /// Rejects zero counts, a segment shorter than 2, non-finite or negative noise, a discount
    /// outside [0, 1] and an episode end at 0 successes.
    pub fn validate(&self) -> Result<()> {
        if self.end_after_successes == Some(0) {
            return Err(IplError::config(
                "metaworld.dataset.end_after_successes",
                "must be at least 1 when set (None: full 500-step episodes)",
            ));
        }
        if self.episodes_per_kind == 0 || self.pairs == 0 || self.segment_len < 2 {
            return Err(IplError::config(
                "metaworld.dataset",
                "needs episodes_per_kind ≥ 1, pairs ≥ 1 and segment_len ≥ 2",
            ));
        }
        if !(self.epsilon.is_finite() && self.epsilon >= 0.0) {
            return Err(IplError::config(
                "metaworld.dataset.epsilon",
                format!("must be finite and ≥ 0, got {}", self.epsilon),
            ));
        }
        if !(0.0..=1.0).contains(&self.discount) {
            return Err(IplError::config(
                "metaworld.dataset.discount",
                format!("must be in [0, 1], got {}", self.discount),
            ));
        }
        Ok(())
    }
}

/// Per-kind statistics of a generated dataset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct KindStats {
    /// The kind.
    pub kind: DataKind,
    /// Episodes generated.
    pub episodes: usize,
    /// Fraction of episodes with a successful step.
    pub success_rate: f64,
    /// Mean episode length.
    pub mean_length: f64,
    /// Mean undiscounted return.
    pub mean_return: f64,
}

/// What [`generate_dataset`] wrote.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DatasetReport {
    /// The task.
    pub task: String,
    /// The preference file (`<task>_<pairs>.npz`, the reference's naming).
    pub path: PathBuf,
    /// One row per kind.
    pub kinds: Vec<KindStats>,
    /// Wall-clock seconds for the whole dataset: episodes, labelling and writing.
    pub seconds: f64,
}

/// One episode of `kind` from the Python collector, as an [`Episode`].
fn collect(collector: &Bound<'_, PyAny>, kind: DataKind) -> PyResult<Episode> {
    let ep = collector.call_method1("episode", (kind.name(),))?;
    let ep = ep.cast::<PyDict>()?;
    let get = |k: &str| {
        ep.get_item(k)?
            .ok_or_else(|| pyo3::exceptions::PyKeyError::new_err(k.to_string()))
    };
    let obs: PyReadonlyArray2<f32> = get("obs")?.extract()?;
    let action: PyReadonlyArray2<f32> = get("action")?.extract()?;
    let reward: PyReadonlyArray1<f32> = get("reward")?.extract()?;
    let discount: PyReadonlyArray1<f32> = get("discount")?.extract()?;
    let success: Vec<bool> = get("success")?.extract()?;
    let last_discount = discount.as_array().last().copied().unwrap_or(1.0);
    Ok(Episode {
        obs: obs.as_array().to_owned(),
        action: action.as_array().to_owned(),
        reward: reward.as_array().to_owned(),
        terminal: last_discount == 0.0,
        success: success.iter().any(|&s| s),
    })
}

fn stats(kind: DataKind, episodes: &[Episode]) -> KindStats {
    let n = episodes.len().max(1) as f64;
    KindStats {
        kind,
        episodes: episodes.len(),
        success_rate: episodes.iter().filter(|e| e.success).count() as f64 / n,
        mean_length: episodes.iter().map(|e| e.len() as f64).sum::<f64>() / n,
        mean_return: episodes
            .iter()
            .map(|e| e.reward.iter().map(|&r| f64::from(r)).sum::<f64>())
            .sum::<f64>()
            / n,
    }
}

/// Generates the episodes of docs/algorithm.md §5.5 step 1 for `task` (all kinds, `cfg.episodes_per_kind`
/// each), in [`DataKind::ALL`] order, with their per-kind statistics.
pub fn generate_episodes(
    task: &str,
    cfg: &DatasetConfig,
    seed: u64,
) -> Result<(Vec<Episode>, Vec<KindStats>)> {
    cfg.validate()?;
    call_shim(&format!("metaworld {task}"), |_, shim| {
        let collector = shim.getattr("MetaWorldCollector")?.call1((
            task,
            seed,
            cfg.epsilon,
            cfg.end_after_successes,
        ))?;
        let mut all = Vec::new();
        let mut rows = Vec::new();
        for kind in DataKind::ALL {
            let eps = (0..cfg.episodes_per_kind)
                .map(|_| collect(&collector, kind))
                .collect::<PyResult<Vec<_>>>()?;
            rows.push(stats(kind, &eps));
            all.extend(eps);
        }
        Ok((all, rows))
    })
}

/// docs/algorithm.md §5.5 steps 1 and 2 for `task`: the episodes, then `cfg.pairs` pairs of `cfg.segment_len`
/// steps labelled `1[R1 < R2]` on discounted returns, written to `dir/<task>_<pairs>.npz` in the
/// project's preference format.
pub fn generate_dataset(
    task: &str,
    cfg: &DatasetConfig,
    seed: u64,
    dir: &Path,
) -> Result<(DatasetReport, PreferenceDataset)> {
    let start = Instant::now();
    let (episodes, kinds) = generate_episodes(task, cfg, seed)?;
    let pairs = label_pairs(
        &episodes,
        cfg.pairs,
        cfg.segment_len,
        cfg.discount,
        seed ^ 0x5eed,
    )?;
    std::fs::create_dir_all(dir).map_err(|source| IplError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let path = dir.join(format!("{task}_{}.npz", cfg.pairs));
    write_preferences_npz(&path, &pairs)?;
    Ok((
        DatasetReport {
            task: task.to_string(),
            path,
            kinds,
            seconds: start.elapsed().as_secs_f64(),
        },
        pairs,
    ))
}

/// The scripted `Sawyer<Task>V3Policy` of `task`, for evaluating a "policy" that is known to
/// solve it.
#[derive(Debug)]
pub struct ExpertPolicy {
    /// `metaworld <task>`, the name errors carry.
    name: String,
    policy: Py<PyAny>,
}

impl ExpertPolicy {
    /// The expert of `task` (e.g. `drawer-open`).
    pub fn new(task: &str) -> Result<Self> {
        let name = format!("metaworld {task}");
        let policy = call_shim(&name, |_, shim| {
            Ok(shim.getattr("expert_policy")?.call1((task,))?.unbind())
        })?;
        Ok(Self { name, policy })
    }

    /// The expert's action for a goal-observable observation.
    pub fn act(&self, obs: &[f32]) -> Result<Vec<f32>> {
        let obs: Vec<f64> = obs.iter().map(|&v| f64::from(v)).collect();
        // no import happens here, so no import lock: this runs once per environment step
        Python::attach(|py| -> PyResult<Vec<f32>> {
            let a = self
                .policy
                .bind(py)
                .call_method1("get_action", (numpy::PyArray1::from_slice(py, &obs),))?;
            let a: Vec<f64> = a.extract()?;
            Ok(a.into_iter().map(|v| v as f32).collect())
        })
        .map_err(sim_err(&self.name))
    }
}
