//! Environments by name, as a run config names them: a registered [`EnvSpec`] in an `[env]`
//! table (`[env] name = "mujoco", task = "hopper"`, or a plugin's own simulator), or one of the
//! shipped tasks by its short name (`[eval] env = "hopper-v5"`, [`parse_task`]), each with the
//! paper's metric (docs/algorithm.md §6): D4RL normalised score for locomotion, success rate
//! for MetaWorld and robosuite, return for the built-in task.
//!
//! A name is checked when a config is loaded: an unknown name lists the known ones, and a
//! simulator that this binary was built without is refused with the cargo feature and the
//! build command that bring it in, never skipped.
//!
//! A plugin crate registers its own simulator with one attribute; `[env] name = "…"` (or
//! `data.env = "…"` for a spec without fields) then selects it for evaluation and online
//! training:
//!
//! ```
//! use ipl_envs::registry::{parse_task, EnvSpec};
//! use ipl_envs::{Env, PointReach, PointReachConfig};
//!
//! /// The built-in task with a shorter horizon, under a name of its own.
//! #[derive(Debug, serde::Serialize, serde::Deserialize)]
//! struct ShortReach {
//!     horizon: usize,
//! }
//!
//! #[typetag::serde(name = "short_reach")]
//! impl EnvSpec for ShortReach {
//!     fn make(&self, _seed: u64) -> ipl_core::Result<Box<dyn Env>> {
//!         let cfg = PointReachConfig { horizon: self.horizon, ..PointReachConfig::default() };
//!         Ok(Box::new(PointReach::new(cfg)?))
//!     }
//! }
//!
//! let task: ipl_core::Plugin<dyn EnvSpec> =
//!     serde_json::from_str(r#"{"name": "short_reach", "horizon": 30}"#)?;
//! assert_eq!(task.make(0)?.max_episode_steps(), 30);
//! assert_eq!(parse_task("hopper-v5", None).map(|t| t.name()).unwrap_or_default().len() > 0, cfg!(feature = "mujoco"));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub use crate::metric::{Metric, D4RL_REFERENCE_RETURNS};
use crate::point_reach::{PointReach, PointReachConfig};
use ipl_core::{Env, IplError, Plugin, Result};
use serde::{Deserialize, Serialize};
use std::fmt;

/// An environment a config can name: a spec that builds fresh copies of it. Implement it on a
/// serde type and register it with `#[typetag::serde(name = "…")]`; the rest of the `[env]`
/// table is the type's fields. Registered here: `builtin` (the fields of
/// [`PointReachConfig`]), `mujoco` (`task`), `metaworld` (`task`), `robosuite` (`task`,
/// `horizon`) and `gym` (`id`).
#[typetag::serde(tag = "name")]
pub trait EnvSpec: fmt::Debug + Send + Sync {
    /// A fresh copy of the environment, seeded with `seed` (episode seeds are given at each
    /// reset).
    fn make(&self, seed: u64) -> Result<Box<dyn Env>>;

    /// The paper's metric for the task (default: the return).
    fn metric(&self) -> Metric {
        Metric::Return
    }

    /// The cargo feature of `ipl-envs` (and of the `ipl` crate) the simulator needs when this
    /// build lacks it, so a config naming it is refused before any work (default: none).
    fn missing_feature(&self) -> Option<&'static str> {
        None
    }
}

ipl_core::registry!(EnvSpec, "name");

/// An environment as a config holds it (a registered [`EnvSpec`]).
pub type EvalTask = Plugin<dyn EnvSpec>;

/// The names [`parse_task`] accepts besides plugins' registered names, for error messages and
/// docs.
pub const TASK_NAMES: &str = "builtin, hopper-v5, walker2d-v5, halfcheetah-v5, \
     metaworld/<task> (e.g. metaworld/drawer-open), robosuite/lift, robosuite/can, gym/<id>";

/// robosuite's default horizon, used when the config gives none (docs/algorithm.md §6).
pub const ROBOSUITE_DEFAULT_HORIZON: usize = 1000;

/// The `missing_feature` of a simulator behind `feature`: `None` when it is compiled in.
fn unless_built(feature: &'static str, built: bool) -> Option<&'static str> {
    (!built).then_some(feature)
}

#[typetag::serde(name = "builtin")]
impl EnvSpec for PointReachConfig {
    fn make(&self, _seed: u64) -> Result<Box<dyn Env>> {
        Ok(Box::new(PointReach::new(self.clone())?))
    }
}

/// Native MuJoCo locomotion (`hopper`, `walker2d`, `halfcheetah`; feature `mujoco`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LocomotionSpec {
    /// `hopper`, `walker2d` or `halfcheetah`.
    pub task: String,
}

#[typetag::serde(name = "mujoco")]
impl EnvSpec for LocomotionSpec {
    fn make(&self, _seed: u64) -> Result<Box<dyn Env>> {
        #[cfg(feature = "mujoco")]
        {
            use crate::mujoco::{Locomotion, LocomotionTask};
            let t = LocomotionTask::ALL
                .into_iter()
                .find(|t| t.name() == self.task)
                .ok_or_else(|| IplError::config("env.task", format!("no task {:?}", self.task)))?;
            Ok(Box::new(Locomotion::new(t)?))
        }
        #[cfg(not(feature = "mujoco"))]
        Err(not_built("mujoco"))
    }

    fn metric(&self) -> Metric {
        D4RL_REFERENCE_RETURNS
            .iter()
            .find(|(t, _)| *t == self.task)
            .map_or(Metric::Return, |(_, [random, expert])| Metric::D4rlScore {
                random: *random,
                expert: *expert,
            })
    }

    fn missing_feature(&self) -> Option<&'static str> {
        unless_built("mujoco", cfg!(feature = "mujoco"))
    }
}

/// A MetaWorld MT1 v3 task, goal observable (`drawer-open`; feature `metaworld`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MetaWorldSpec {
    /// The task's name without `-v3`.
    pub task: String,
}

#[typetag::serde(name = "metaworld")]
impl EnvSpec for MetaWorldSpec {
    fn make(&self, seed: u64) -> Result<Box<dyn Env>> {
        #[cfg(feature = "metaworld")]
        return Ok(Box::new(crate::metaworld::make(&self.task, true, seed)?));
        #[cfg(not(feature = "metaworld"))]
        {
            let _ = seed;
            Err(not_built("metaworld"))
        }
    }

    fn metric(&self) -> Metric {
        Metric::SuccessRate
    }

    fn missing_feature(&self) -> Option<&'static str> {
        unless_built("metaworld", cfg!(feature = "metaworld"))
    }
}

/// robosuite Lift or PickPlaceCan with the Panda arm (feature `robosuite`), ending at success
/// or after `horizon` steps.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobosuiteSpec {
    /// `lift` or `can`.
    pub task: String,
    /// Steps before the episode is cut off.
    #[serde(default = "robosuite_horizon")]
    pub horizon: usize,
}

fn robosuite_horizon() -> usize {
    ROBOSUITE_DEFAULT_HORIZON
}

#[typetag::serde(name = "robosuite")]
impl EnvSpec for RobosuiteSpec {
    fn make(&self, seed: u64) -> Result<Box<dyn Env>> {
        #[cfg(feature = "robosuite")]
        {
            use crate::robosuite::RobosuiteTask;
            let task = match self.task.as_str() {
                "lift" => RobosuiteTask::Lift,
                "can" => RobosuiteTask::PickPlaceCan,
                other => {
                    return Err(IplError::config(
                        "env.task",
                        format!("robosuite task {other:?}: expected \"lift\" or \"can\""),
                    ))
                }
            };
            Ok(Box::new(crate::robosuite::make(task, self.horizon, seed)?))
        }
        #[cfg(not(feature = "robosuite"))]
        {
            let _ = seed;
            Err(not_built("robosuite"))
        }
    }

    fn metric(&self) -> Metric {
        Metric::SuccessRate
    }

    fn missing_feature(&self) -> Option<&'static str> {
        unless_built("robosuite", cfg!(feature = "robosuite"))
    }
}

/// Any Gymnasium environment with Box spaces (`Pendulum-v1`; feature `gym`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GymSpec {
    /// The Gymnasium id.
    pub id: String,
}

#[typetag::serde(name = "gym")]
impl EnvSpec for GymSpec {
    fn make(&self, seed: u64) -> Result<Box<dyn Env>> {
        #[cfg(feature = "gym")]
        return Ok(Box::new(crate::gym::make(&self.id, seed)?));
        #[cfg(not(feature = "gym"))]
        {
            let _ = seed;
            Err(not_built("gym"))
        }
    }

    fn missing_feature(&self) -> Option<&'static str> {
        unless_built("gym", cfg!(feature = "gym"))
    }
}

/// The error of a simulator this binary was built without (`make` of a spec whose feature is
/// off).
#[allow(dead_code)] // unused when every simulator feature is on
fn not_built(feature: &str) -> IplError {
    feature_missing("this environment", feature)
}

/// `subject` needs `feature`, which this binary lacks: the error, with the build command.
fn feature_missing(subject: &str, feature: &str) -> IplError {
    IplError::config(
        "eval.env",
        format!(
            "{subject} needs the `{feature}` feature, which this binary was built without; \
             build with `cargo build --release --features {feature}` after \
             `scripts/setup-python.sh` and `source .sim/env.sh` (see the README's simulators \
             section)"
        ),
    )
}

/// The environment a short name stands for (`builtin`, `hopper-v5`, `metaworld/drawer-open`,
/// `robosuite/lift`, `gym/Pendulum-v1`), or else a registered spec of that name without
/// fields (a plugin's); `horizon` applies to robosuite only.
///
/// Errors: an unknown name (listing [`TASK_NAMES`] and the registered names), and a task whose
/// simulator feature is not compiled in (naming the feature and the build command).
pub fn parse_task(name: &str, horizon: Option<usize>) -> Result<EvalTask> {
    if horizon == Some(0) {
        return Err(IplError::config("eval.horizon", "must be at least 1"));
    }
    let task: EvalTask = match name {
        "builtin" => Plugin::of(PointReachConfig::default()),
        "hopper-v5" | "walker2d-v5" | "halfcheetah-v5" => Plugin::of(LocomotionSpec {
            task: name.trim_end_matches("-v5").to_string(),
        }),
        _ => match name.split_once('/') {
            Some(("metaworld", task)) if !task.is_empty() => Plugin::of(MetaWorldSpec {
                task: task.trim_end_matches("-v3").to_string(),
            }),
            Some(("robosuite", task @ ("lift" | "can"))) => Plugin::of(RobosuiteSpec {
                task: task.to_string(),
                horizon: horizon.unwrap_or(ROBOSUITE_DEFAULT_HORIZON),
            }),
            Some(("gym", id)) if !id.is_empty() => Plugin::of(GymSpec { id: id.to_string() }),
            _ => serde_json::from_value(serde_json::json!({ "name": name })).map_err(|e| {
                IplError::config(
                    "eval.env",
                    format!("unknown evaluation task {name:?}; known: {TASK_NAMES} ({e})"),
                )
            })?,
        },
    };
    check_built(&task, name)?;
    Ok(task)
}

/// Refuses a task whose simulator this build lacks, naming `name`, the feature and the build
/// command.
pub fn check_built(task: &EvalTask, name: &str) -> Result<()> {
    match task.missing_feature() {
        None => Ok(()),
        Some(feature) => Err(feature_missing(&format!("evaluating in {name:?}"), feature)),
    }
}

/// The evaluation task name of a data set named `data_env` in a preset
/// (`hopper-medium-expert-v2` → `hopper-v5`, `metaworld-drawer-open-v3` →
/// `metaworld/drawer-open`, `robomimic-lift-mh` → `robosuite/lift`); `None` for a name it does
/// not know.
pub fn default_task_for_data(data_env: &str) -> Option<String> {
    if let Some(rest) = data_env.strip_prefix("metaworld-") {
        return Some(format!("metaworld/{}", rest.trim_end_matches("-v3")));
    }
    if let Some(rest) = data_env.strip_prefix("robomimic-") {
        let task = rest.split('-').next()?;
        return matches!(task, "lift" | "can").then(|| format!("robosuite/{task}"));
    }
    let body = data_env.split('-').next()?;
    D4RL_REFERENCE_RETURNS
        .iter()
        .any(|(t, _)| *t == body)
        .then(|| format!("{body}-v5"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn d4rl_score_by_hand() {
        let m = LocomotionSpec {
            task: "hopper".into(),
        }
        .metric();
        // (1627.0 + 20.272305) / (3234.3 + 20.272305) · 100 = 50.6140…
        assert!((m.episode_score(1627.0, false) - 50.6140).abs() < 1e-3);
        assert!(m.episode_score(-20.272305, true).abs() < 1e-9);
        let w = LocomotionSpec {
            task: "walker2d".into(),
        }
        .metric();
        assert!((w.episode_score(4592.3, false) - 100.0).abs() < 1e-9);
        assert_eq!(Metric::SuccessRate.episode_score(-3.0, true), 100.0);
        assert_eq!(Metric::SuccessRate.episode_score(7.0, false), 0.0);
        assert_eq!(Metric::Return.episode_score(-3.5, true), -3.5);
    }

    #[test]
    fn data_names_map_to_their_simulator() {
        let d = default_task_for_data;
        assert_eq!(d("hopper-medium-expert-v2").as_deref(), Some("hopper-v5"));
        assert_eq!(
            d("walker2d-medium-replay-v2").as_deref(),
            Some("walker2d-v5")
        );
        assert_eq!(
            d("metaworld-drawer-open-v3").as_deref(),
            Some("metaworld/drawer-open")
        );
        assert_eq!(d("robomimic-can-mh").as_deref(), Some("robosuite/can"));
        assert_eq!(d("robomimic-square-ph"), None);
        assert_eq!(d("antmaze-large-v2"), None);
    }

    #[test]
    fn unknown_names_list_the_known_ones_and_missing_features_name_the_feature() {
        let e = parse_task("hoper-v5", None).unwrap_err().to_string();
        assert!(e.contains("hopper-v5") && e.contains("metaworld/"), "{e}");
        assert!(parse_task("robosuite/square", None).is_err());
        assert_eq!(parse_task("builtin", None).unwrap().name(), "builtin");
        for (name, feature) in [
            ("hopper-v5", "mujoco"),
            ("metaworld/drawer-open", "metaworld"),
            ("robosuite/lift", "robosuite"),
            ("gym/Pendulum-v1", "gym"),
        ] {
            match parse_task(name, None) {
                Ok(t) => assert!(t.missing_feature().is_none(), "{name}"),
                Err(e) => {
                    let e = e.to_string();
                    assert!(e.contains(&format!("--features {feature}")), "{e}");
                }
            }
        }
    }
}
