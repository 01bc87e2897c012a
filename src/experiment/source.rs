//! Where a run's data comes from: a registered [`DataSource`] (`[data] source = "…"`) and the
//! feedback and replay data it yields, read and checked.
//!
//! Sources are one registry like every other pluggable part (`ipl_core::Plugin`): the shipped
//! `builtin`, `files`, `rankings` and `online`, and any type a crate linked into the program
//! registers with `#[typetag::serde(name = "…")] impl DataSource for …`; the rest of the `[data]`
//! table is its fields.

use crate::builtin::BuiltinData;
use crate::online::OnlineSchedule;
use anyhow::{bail, Result};
use ipl_core::Plugin;
use ipl_data::{
    read_preferences_npz, read_rankings_npz, read_transitions_npz, Feedback, TransitionDataset,
};
use ipl_envs::EvalTask;
use serde::{Deserialize, Serialize};
use std::fmt;
use std::path::{Path, PathBuf};

/// Where a run's data comes from: the `[data]` table, tagged by `source`.
#[typetag::serde(tag = "source")]
pub trait DataSource: fmt::Debug + Send + Sync {
    /// The feedback (pairs or rankings) and the replay data D_o of a run with `seed`.
    fn load(&self, seed: u64) -> Result<Loaded>;

    /// The data set's name (`data.env`, e.g. `hopper-medium-expert-v2`): it picks the
    /// evaluation task when `eval.env` and `[env]` are unset (default: none).
    fn env_name(&self) -> Option<&str> {
        None
    }

    /// The evaluation task the data comes with (the built-in task's own configuration), which
    /// `eval.env = "builtin"` also means (default: none).
    fn own_task(&self) -> Option<EvalTask> {
        None
    }

    /// An online source's schedule: the run collects its own data in its environment instead
    /// of loading any (default: none, an offline source).
    fn online(&self) -> Option<&OnlineSchedule> {
        None
    }
}

ipl_core::registry!(DataSource, "source");

/// A run's data source as its config holds it.
pub type DataConfig = Plugin<dyn DataSource>;

/// What a source yields: feedback, replay data, or both.
#[derive(Debug, Clone)]
pub struct Loaded {
    /// Segment pairs or rankings (D_p).
    pub feedback: Option<Feedback>,
    /// Unlabelled transitions (D_o).
    pub replay: Option<TransitionDataset>,
}

impl Loaded {
    /// The observation and action widths of the data (of the feedback where there is some).
    pub fn dims(&self) -> Option<(usize, usize)> {
        match (&self.feedback, &self.replay) {
            (Some(f), _) => Some(f.dims()),
            (None, Some(r)) => Some((r.obs_dim(), r.act_dim())),
            (None, None) => None,
        }
    }
}

fn yes() -> bool {
    true
}

/// The built-in PointReach task, generated and labelled from the run's seed; evaluated on the
/// same task.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BuiltinSource {
    /// The task recipe.
    #[serde(default)]
    pub task: BuiltinData,
    /// Sample D_o (all generated transitions) besides D_p.
    #[serde(default = "yes")]
    pub replay: bool,
}

#[typetag::serde(name = "builtin")]
impl DataSource for BuiltinSource {
    fn load(&self, seed: u64) -> Result<Loaded> {
        let data = self.task.generate(seed)?;
        Ok(Loaded {
            feedback: Some(Feedback::Pairs(data.preferences)),
            replay: self.replay.then_some(data.transitions),
        })
    }

    fn own_task(&self) -> Option<EvalTask> {
        Some(Plugin::of(self.task.env.clone()))
    }
}

/// Files: a preference npz (`ipl data convert` writes them) and an optional transition npz.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FilesSource {
    /// The preference pairs (`.npz`).
    pub preferences: PathBuf,
    /// The unlabelled replay data D_o (`.npz`); none: D_o = D_p.
    #[serde(default)]
    pub replay: Option<PathBuf>,
    /// Keep only the first N pairs (the MetaWorld data-scaling experiment).
    #[serde(default)]
    pub capacity: Option<usize>,
    /// The data set's name (e.g. `hopper-medium-expert-v2`); it picks the evaluation task
    /// when `eval.env` is unset ([`ipl_envs::registry::default_task_for_data`]).
    #[serde(default)]
    pub env: Option<String>,
}

#[typetag::serde(name = "files")]
impl DataSource for FilesSource {
    fn load(&self, _seed: u64) -> Result<Loaded> {
        need_file(&self.preferences, "data.preferences")?;
        let mut p = read_preferences_npz(&self.preferences)?;
        if let Some(k) = self.capacity {
            p = p.with_capacity(k)?;
        }
        Ok(Loaded {
            feedback: Some(Feedback::Pairs(p)),
            replay: read_replay(&self.replay)?,
        })
    }

    fn env_name(&self) -> Option<&str> {
        self.env.as_deref()
    }
}

/// Files: a K-way ranking npz (`ipl_data::write_rankings_npz` writes them; keys `obs`,
/// `action`, `order`) and an optional transition npz. Learned by a preference model with a
/// ranking form (`[method.learner] preference = "plackett_luce"`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RankingsSource {
    /// The rankings (`.npz`).
    pub rankings: PathBuf,
    /// The unlabelled replay data D_o (`.npz`); none: D_o = D_p.
    #[serde(default)]
    pub replay: Option<PathBuf>,
    /// Keep only the first N queries.
    #[serde(default)]
    pub capacity: Option<usize>,
    /// The data set's name; it picks the evaluation task when `eval.env` is unset.
    #[serde(default)]
    pub env: Option<String>,
}

#[typetag::serde(name = "rankings")]
impl DataSource for RankingsSource {
    fn load(&self, _seed: u64) -> Result<Loaded> {
        need_file(&self.rankings, "data.rankings")?;
        let mut r = read_rankings_npz(&self.rankings)?;
        if let Some(k) = self.capacity {
            r = r.with_capacity(k)?;
        }
        Ok(Loaded {
            feedback: Some(Feedback::Rankings(r)),
            replay: read_replay(&self.replay)?,
        })
    }

    fn env_name(&self) -> Option<&str> {
        self.env.as_deref()
    }
}

/// No data: the agent collects its own in the environment (docs/algorithm.md §4.3) while a
/// scripted teacher labels segment pairs of its replay buffer. `train.steps` counts environment
/// steps, `train.eval_every` / `train.log_every` too; `sampler` gives the replay and preference
/// batch sizes, the subsample window and γ.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OnlineSource {
    /// The task trained on by short name ([`ipl_envs::registry::TASK_NAMES`]), unless an
    /// `[env]` table gives it; evaluated on too unless `eval.env` says otherwise.
    #[serde(default)]
    pub env: Option<String>,
    /// The loop's schedule: random steps, feedback rounds, the query budget.
    #[serde(default)]
    pub online: OnlineSchedule,
}

#[typetag::serde(name = "online")]
impl DataSource for OnlineSource {
    fn load(&self, _seed: u64) -> Result<Loaded> {
        bail!(
            "an online run collects its own data; `ipl train` runs it, there is nothing to prepare"
        )
    }

    fn env_name(&self) -> Option<&str> {
        self.env.as_deref()
    }

    fn online(&self) -> Option<&OnlineSchedule> {
        Some(&self.online)
    }
}

fn need_file(p: &Path, key: &str) -> Result<()> {
    match std::fs::metadata(p) {
        Ok(_) => Ok(()),
        // an I/O error of kind NotFound, so callers (the Python bindings) can tell it apart
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Err(std::io::Error::new(
            e.kind(),
            format!(
                "missing data file {} ({key}); download or convert it first (`ipl data \
                 convert`), or point {key} at it with --set {key}=PATH",
                p.display()
            ),
        )
        .into()),
        // a symlink loop, a permission: not "missing"
        Err(e) => bail!("data file {} ({key}) cannot be read: {e}", p.display()),
    }
}

/// The optional replay file `data.replay`, read and checked.
fn read_replay(replay: &Option<PathBuf>) -> Result<Option<TransitionDataset>> {
    if let Some(r) = replay {
        need_file(r, "data.replay")?;
    }
    Ok(replay.as_ref().map(read_transitions_npz).transpose()?)
}
