//! robomimic HDF5 files: `data/demo_i/{obs/<key>, next_obs/<key>, actions, rewards, dones}`
//! (the `mask/` filter keys and any other member are ignored: all demos are used, as the
//! reference does with `separate_validation = False`).
//!
//! Demos are taken in the order h5py lists `f["data"].keys()` for these files — bytewise name
//! order, `demo_0, demo_1, demo_10, demo_100, …` — and the low-dimensional observation keys are
//! concatenated in a configurable order ([`ROBOMIMIC_OBS_KEYS`] by default, docs/algorithm.md §5.3).
//!
//! Two views:
//! * **episodes** (the reference `RobomimicDataset`, docs/algorithm.md §5.3): observations `obs[0..T]` then the
//!   final `next_obs[T − 1]`; actions clipped to `±(1 − 1e-5)`; the sparse reward as stored;
//!   `done = dones` with `done[T − 1]` forced true; discount `γ·(1 − done)`;
//! * the **`qlearning_robosuite_dataset` view** PT's robomimic indices address: the demos
//!   concatenated, the last step of each dropped (`range(T − 1)`), `s' = obs[t + 1]`.

use super::util::{self, format_err};
use crate::preference::ACTION_CLIP;
use crate::qlearning::QLearningView;
use crate::transitions::{Episode, TransitionDataset};
use hdf5::Group;
use ipl_core::{IplError, Result};
use ndarray::{concatenate, s, Array1, Array2, ArrayView2, Axis};
use std::path::{Path, PathBuf};

/// The low-dimensional observation keys in the order PT and IPL concatenate them (obs dim 49
/// for Lift, 53 for Can).
pub const ROBOMIMIC_OBS_KEYS: [&str; 9] = [
    "object",
    "robot0_joint_pos",
    "robot0_joint_pos_cos",
    "robot0_joint_pos_sin",
    "robot0_joint_vel",
    "robot0_eef_pos",
    "robot0_eef_quat",
    "robot0_gripper_qpos",
    "robot0_gripper_qvel",
];

/// Settings of the robomimic readers.
#[derive(Debug, Clone, PartialEq)]
pub struct RobomimicOptions {
    /// Observation keys, concatenated in this order.
    pub obs_keys: Vec<String>,
    /// Discount γ in `[0, 1]`.
    pub gamma: f32,
}

impl Default for RobomimicOptions {
    fn default() -> Self {
        Self {
            obs_keys: ROBOMIMIC_OBS_KEYS.iter().map(|k| k.to_string()).collect(),
            gamma: 0.99,
        }
    }
}

/// One demo as stored, observation keys concatenated.
#[derive(Debug, Clone, PartialEq)]
pub struct RobomimicDemo {
    /// The group name (`demo_7`).
    pub name: String,
    /// `obs` keys concatenated, `[T, obs_dim]`.
    pub obs: Array2<f32>,
    /// `next_obs` keys concatenated at the last step, `[obs_dim]`.
    pub final_obs: Array1<f32>,
    /// `actions` as stored, `[T, act_dim]`.
    pub actions: Array2<f32>,
    /// `rewards`, `[T]`.
    pub rewards: Array1<f32>,
    /// `dones` as stored, `[T]`.
    pub dones: Vec<bool>,
}

impl RobomimicDemo {
    /// Steps `T`.
    pub fn len(&self) -> usize {
        self.actions.nrows()
    }

    /// Always false: a read demo has at least one step.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The demo as an [`Episode`] ending in a terminal state (docs/algorithm.md §5.3: the last step of every demo
    /// is terminal); actions unclipped. An [`Episode`] cannot mark a `done` before its last
    /// step: use [`read_robomimic`] when mid-demo `dones` must give discount 0.
    pub fn to_episode(&self) -> Episode {
        let mut obs = Array2::zeros((self.len() + 1, self.obs.ncols()));
        obs.slice_mut(s![..self.len(), ..]).assign(&self.obs);
        obs.row_mut(self.len()).assign(&self.final_obs);
        Episode {
            obs,
            action: self.actions.clone(),
            reward: self.rewards.clone(),
            terminal: true,
            success: self.rewards.iter().any(|&r| r > 0.0),
        }
    }
}

/// The episode view of a robomimic file.
#[derive(Debug, Clone, PartialEq)]
pub struct RobomimicView {
    /// The transitions (D_o).
    pub transitions: TransitionDataset,
    /// Demo names and lengths, in the order used.
    pub demos: Vec<(String, usize)>,
}

fn concat_keys(
    grp: &Group,
    path: &Path,
    prefix: &str,
    keys: &[String],
    rows: Option<usize>,
) -> Result<Array2<f32>> {
    let mut parts = Vec::with_capacity(keys.len());
    for key in keys {
        let field = util::join(prefix, key);
        let ds = util::dataset(grp, path, prefix, key).map_err(|e| match e {
            IplError::Format {
                path,
                field,
                reason,
            } => IplError::Format {
                path,
                field,
                reason: format!(
                    "{reason}; expected the obs keys {keys:?} (set obs_keys to choose)"
                ),
            },
            other => other,
        })?;
        let a = util::read_matrix(&ds, path, &field, true)?;
        if let Some(n) = rows {
            util::expect_rows(path, &field, a.nrows(), n, "one row per step, as actions")?;
        }
        parts.push(a);
    }
    let views: Vec<ArrayView2<f32>> = parts.iter().map(|p| p.view()).collect();
    concatenate(Axis(1), &views).map_err(|e| format_err(path, prefix, e.to_string()))
}

/// Reads every demo of a robomimic file, checked: the keys present, one row per step in every
/// array, finite values, 0/1 dones, equal widths across demos.
///
/// Errors: [`IplError::Io`] / [`IplError::Format`] naming the file and the dataset path
/// (`data/demo_3/obs/robot0_eef_pos`) for a missing group or key (with what was found), a wrong
/// shape or row count, an empty demo, a non-finite value (row and column), a bad flag, or a
/// width different from the first demo's; [`IplError::InvalidConfig`] for no obs keys.
pub fn read_robomimic_demos(
    path: impl AsRef<Path>,
    opts: &RobomimicOptions,
) -> Result<Vec<RobomimicDemo>> {
    let path = path.as_ref();
    if opts.obs_keys.is_empty() {
        return Err(IplError::config("obs_keys", "must name at least one key"));
    }
    let file = util::open(path)?;
    let data = util::group(&file, path, "", "data")?;
    let names = util::members(&data, path, "data")?;
    let mut demos: Vec<RobomimicDemo> = Vec::with_capacity(names.len());
    for name in names {
        let prefix = format!("data/{name}");
        let demo = util::group(&data, path, "data", &name)?;
        let actions_ds = util::dataset(&demo, path, &prefix, "actions")?;
        let actions = util::read_matrix(&actions_ds, path, &util::join(&prefix, "actions"), true)?;
        let t = actions.nrows();
        if t == 0 {
            return Err(format_err(
                path,
                &util::join(&prefix, "actions"),
                "empty demo (0 steps); expected at least one step",
            ));
        }
        let why = "one row per step, as actions";
        let rewards_field = util::join(&prefix, "rewards");
        let rewards = util::read_vector(
            &util::dataset(&demo, path, &prefix, "rewards")?,
            path,
            &rewards_field,
        )?;
        util::expect_rows(path, &rewards_field, rewards.len(), t, why)?;
        let dones_field = util::join(&prefix, "dones");
        let dones = util::read_flags(
            &util::dataset(&demo, path, &prefix, "dones")?,
            path,
            &dones_field,
        )?;
        util::expect_rows(path, &dones_field, dones.len(), t, why)?;
        let obs_prefix = util::join(&prefix, "obs");
        let obs_grp = util::group(&demo, path, &prefix, "obs")?;
        let obs = concat_keys(&obs_grp, path, &obs_prefix, &opts.obs_keys, Some(t))?;
        let next_prefix = util::join(&prefix, "next_obs");
        let next_grp = util::group(&demo, path, &prefix, "next_obs")?;
        let next = concat_keys(&next_grp, path, &next_prefix, &opts.obs_keys, Some(t))?;
        if let Some(first) = demos.first() {
            if obs.ncols() != first.obs.ncols() || actions.ncols() != first.actions.ncols() {
                return Err(format_err(
                    path,
                    &prefix,
                    format!(
                        "obs/action widths {}/{}; expected {}/{} (as {})",
                        obs.ncols(),
                        actions.ncols(),
                        first.obs.ncols(),
                        first.actions.ncols(),
                        first.name
                    ),
                ));
            }
        }
        demos.push(RobomimicDemo {
            name,
            final_obs: next.row(t - 1).to_owned(),
            obs,
            actions,
            rewards,
            dones,
        });
    }
    if demos.is_empty() {
        return Err(format_err(
            path,
            "data",
            "no demo groups; expected data/demo_0, data/demo_1, …",
        ));
    }
    Ok(demos)
}

/// Loads the episode view of a robomimic file (module docs).
///
/// Errors: those of [`read_robomimic_demos`]; [`IplError::InvalidConfig`] for `gamma`
/// outside `[0, 1]`.
pub fn read_robomimic(path: impl AsRef<Path>, opts: &RobomimicOptions) -> Result<RobomimicView> {
    if !(0.0..=1.0).contains(&opts.gamma) {
        return Err(IplError::config(
            "gamma",
            format!("must be in [0, 1], got {}", opts.gamma),
        ));
    }
    let demos = read_robomimic_demos(path, opts)?;
    let n: usize = demos.iter().map(RobomimicDemo::len).sum();
    let (o, a) = (demos[0].obs.ncols(), demos[0].actions.ncols());
    let mut obs = Array2::zeros((n, o));
    let mut next = Array2::zeros((n, o));
    let mut actions = Array2::zeros((n, a));
    let mut rewards = Array1::zeros(n);
    let mut discount = Array1::zeros(n);
    let mut row = 0;
    for d in &demos {
        let t = d.len();
        obs.slice_mut(s![row..row + t, ..]).assign(&d.obs);
        if t > 1 {
            next.slice_mut(s![row..row + t - 1, ..])
                .assign(&d.obs.slice(s![1.., ..]));
        }
        next.row_mut(row + t - 1).assign(&d.final_obs);
        actions.slice_mut(s![row..row + t, ..]).assign(&d.actions);
        rewards.slice_mut(s![row..row + t]).assign(&d.rewards);
        for (k, &done) in d.dones.iter().enumerate() {
            let done = done || k + 1 == t;
            discount[row + k] = if done { 0.0 } else { opts.gamma };
        }
        row += t;
    }
    actions.mapv_inplace(|v| v.clamp(-ACTION_CLIP, ACTION_CLIP));
    Ok(RobomimicView {
        transitions: TransitionDataset::new(obs, actions, next, discount, rewards)?,
        demos: demos
            .into_iter()
            .map(|d| (d.name.clone(), d.len()))
            .collect(),
    })
}

/// Builds the `qlearning_robosuite_dataset` view PT's robomimic label indices address (module
/// docs).
///
/// Errors: those of [`read_robomimic_demos`]; [`IplError::Format`] when every demo has a single
/// step (the view would be empty).
pub fn read_robomimic_qlearning(
    path: impl AsRef<Path>,
    opts: &RobomimicOptions,
) -> Result<QLearningView> {
    let path = path.as_ref();
    let demos = read_robomimic_demos(path, opts)?;
    let n: usize = demos.iter().map(|d| d.len() - 1).sum();
    if n == 0 {
        return Err(format_err(
            path,
            "data",
            "every demo has one step: the qlearning view (last step of each dropped) is empty",
        ));
    }
    let (o, a) = (demos[0].obs.ncols(), demos[0].actions.ncols());
    let mut view = QLearningView {
        source: PathBuf::from(path),
        observations: Array2::zeros((n, o)),
        actions: Array2::zeros((n, a)),
        next_observations: Array2::zeros((n, o)),
        rewards: Array1::zeros(n),
        terminals: Vec::with_capacity(n),
        source_rows: Vec::with_capacity(n),
    };
    let (mut row, mut flat) = (0, 0);
    for d in &demos {
        let k = d.len() - 1;
        view.observations
            .slice_mut(s![row..row + k, ..])
            .assign(&d.obs.slice(s![..k, ..]));
        view.next_observations
            .slice_mut(s![row..row + k, ..])
            .assign(&d.obs.slice(s![1.., ..]));
        view.actions
            .slice_mut(s![row..row + k, ..])
            .assign(&d.actions.slice(s![..k, ..]));
        view.rewards
            .slice_mut(s![row..row + k])
            .assign(&d.rewards.slice(s![..k]));
        view.terminals.extend_from_slice(&d.dones[..k]);
        view.source_rows.extend(flat..flat + k);
        row += k;
        flat += d.len();
    }
    Ok(view)
}

/// What a robomimic file holds, read without concatenating observations (for inspection).
#[derive(Debug, Clone, PartialEq)]
pub struct RobomimicSummary {
    /// Demo names (h5py order) and their step counts (`actions` rows).
    pub demos: Vec<(String, usize)>,
    /// The `obs` keys of the first demo with their widths (columns; 0 for images and other
    /// arrays of rank above 2).
    pub obs_keys: Vec<(String, usize)>,
    /// The filter keys under `mask/` (ignored by the readers).
    pub masks: Vec<String>,
}

/// Lists the demos, their lengths and the first demo's observation keys.
///
/// Errors: [`IplError::Format`] for a missing `data` group or demo `actions`, or no demo.
pub fn summarize_robomimic(path: impl AsRef<Path>) -> Result<RobomimicSummary> {
    let path = path.as_ref();
    let file = util::open(path)?;
    let data = util::group(&file, path, "", "data")?;
    let mut demos = Vec::new();
    for name in util::members(&data, path, "data")? {
        let prefix = format!("data/{name}");
        let demo = util::group(&data, path, "data", &name)?;
        let actions = util::dataset(&demo, path, &prefix, "actions")?;
        demos.push((name, actions.shape().first().copied().unwrap_or(0)));
    }
    let Some((first, _)) = demos.first() else {
        return Err(format_err(
            path,
            "data",
            "no demo groups; expected data/demo_0, data/demo_1, …",
        ));
    };
    let prefix = format!("data/{first}");
    let obs = util::group(
        &util::group(&data, path, "data", first)?,
        path,
        &prefix,
        "obs",
    )?;
    let obs_prefix = util::join(&prefix, "obs");
    let mut obs_keys = Vec::new();
    for key in util::members(&obs, path, &obs_prefix)? {
        let ds = util::dataset(&obs, path, &obs_prefix, &key)?;
        let width = match ds.shape().as_slice() {
            [_] => 1,
            [_, k] => *k,
            _ => 0,
        };
        obs_keys.push((key, width));
    }
    let masks = match util::kind(&file, "mask") {
        Some(hdf5::LocationType::Group) => {
            util::members(&util::group(&file, path, "", "mask")?, path, "mask")?
        }
        _ => Vec::new(),
    };
    Ok(RobomimicSummary {
        demos,
        obs_keys,
        masks,
    })
}
