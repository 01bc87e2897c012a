//! Evaluation tasks by name, as a run config names them (`[eval] env = "hopper-v5"`), with the
//! paper's metric for each (docs/algorithm.md §6): D4RL normalised score for locomotion, success
//! rate for MetaWorld and robosuite, return for the built-in task.
//!
//! A name is checked when a config is loaded ([`EvalTask::parse`]): an unknown name lists the
//! known ones, and a simulator that this binary was built without is refused with the cargo
//! feature and the build command that bring it in, never skipped.

use crate::point_reach::{PointReach, PointReachConfig};
use ipl_core::{Env, IplError, Result};
use serde::{Deserialize, Serialize};

/// How an evaluation episode is scored in the paper's tables.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Metric {
    /// The undiscounted return (the built-in task, Gymnasium environments).
    Return,
    /// D4RL's normalised score ×100: `100 · (return − random) / (expert − random)`.
    D4rlScore {
        /// D4RL's random-policy return (`REF_MIN_SCORE`).
        random: f64,
        /// D4RL's expert return (`REF_MAX_SCORE`).
        expert: f64,
    },
    /// 100 if any step of the episode succeeded, else 0 (the mean is the success rate in %).
    SuccessRate,
}

impl Metric {
    /// The column name reports use for it.
    pub fn name(self) -> &'static str {
        match self {
            Metric::Return => "return",
            Metric::D4rlScore { .. } => "d4rl_score",
            Metric::SuccessRate => "success_%",
        }
    }

    /// One episode's score.
    pub fn episode_score(self, ret: f64, success: bool) -> f64 {
        match self {
            Metric::Return => ret,
            Metric::D4rlScore { random, expert } => 100.0 * (ret - random) / (expert - random),
            Metric::SuccessRate => 100.0 * f64::from(u8::from(success)),
        }
    }
}

/// D4RL's reference returns `[random, expert]` (`REF_MIN_SCORE`, `REF_MAX_SCORE` in
/// `d4rl/infos.py`; the same for the v0, v1 and v2 datasets of a task).
pub const D4RL_REFERENCE_RETURNS: [(&str, [f64; 2]); 3] = [
    ("hopper", [-20.272305, 3234.3]),
    ("walker2d", [1.629008, 4592.3]),
    ("halfcheetah", [-280.178953, 12135.0]),
];

/// An evaluation task.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum EvalTask {
    /// The built-in PointReach task.
    Builtin(PointReachConfig),
    /// Native MuJoCo locomotion (`hopper-v5`, `walker2d-v5`, `halfcheetah-v5`; feature `mujoco`).
    Locomotion(String),
    /// A MetaWorld MT1 v3 task, goal observable (`metaworld/drawer-open`; feature `metaworld`).
    MetaWorld(String),
    /// robosuite Lift or PickPlaceCan with the Panda arm (`robosuite/lift`, `robosuite/can`;
    /// feature `robosuite`), ending at success or after `horizon` steps.
    Robosuite {
        /// `lift` or `can`.
        task: String,
        /// Steps before the episode is cut off.
        horizon: usize,
    },
    /// Any Gymnasium environment with Box spaces (`gym/Pendulum-v1`; feature `gym`).
    Gym(String),
}

/// The names [`EvalTask::parse`] accepts, for error messages and docs.
pub const TASK_NAMES: &str = "builtin, hopper-v5, walker2d-v5, halfcheetah-v5, \
     metaworld/<task> (e.g. metaworld/drawer-open), robosuite/lift, robosuite/can, gym/<id>";

/// robosuite's default horizon, used when the config gives none (docs/algorithm.md §6).
pub const ROBOSUITE_DEFAULT_HORIZON: usize = 1000;

impl EvalTask {
    /// Parses a task name and checks that this build can simulate it; `horizon` applies to
    /// robosuite only.
    ///
    /// Errors: an unknown name (listing [`TASK_NAMES`]), and a task whose simulator feature is
    /// not compiled in (naming the feature and the build command).
    pub fn parse(name: &str, horizon: Option<usize>) -> Result<Self> {
        let unknown = || {
            IplError::config(
                "eval.env",
                format!("unknown evaluation task {name:?}; known: {TASK_NAMES}"),
            )
        };
        let task = match name {
            "builtin" => EvalTask::Builtin(PointReachConfig::default()),
            "hopper-v5" | "walker2d-v5" | "halfcheetah-v5" => {
                EvalTask::Locomotion(name.trim_end_matches("-v5").to_string())
            }
            _ => match name.split_once('/') {
                Some(("metaworld", task)) if !task.is_empty() => {
                    EvalTask::MetaWorld(task.trim_end_matches("-v3").to_string())
                }
                Some(("robosuite", task @ ("lift" | "can"))) => EvalTask::Robosuite {
                    task: task.to_string(),
                    horizon: horizon.unwrap_or(ROBOSUITE_DEFAULT_HORIZON),
                },
                Some(("gym", id)) if !id.is_empty() => EvalTask::Gym(id.to_string()),
                _ => return Err(unknown()),
            },
        };
        if horizon == Some(0) {
            return Err(IplError::config("eval.horizon", "must be at least 1"));
        }
        if let Some(feature) = task.required_feature() {
            if !task.available() {
                return Err(IplError::config(
                    "eval.env",
                    format!(
                        "evaluating in {name:?} needs the `{feature}` feature, which this \
                         binary was built without; build with `cargo build --release \
                         --features {feature}` after `scripts/setup-python.sh` and \
                         `source .sim/env.sh` (see the README's simulators section)"
                    ),
                ));
            }
        }
        Ok(task)
    }

    /// The evaluation task of a data set named `data_env` in a preset (`hopper-medium-expert-v2`
    /// → `hopper-v5`, `metaworld-drawer-open-v3` → `metaworld/drawer-open`, `robomimic-lift-mh`
    /// → `robosuite/lift`); `None` for a name it does not know.
    pub fn default_name_for_data(data_env: &str) -> Option<String> {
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

    /// The cargo feature of `ipl-envs` (and of the `ipl` crate) the task's simulator needs.
    pub fn required_feature(&self) -> Option<&'static str> {
        match self {
            EvalTask::Builtin(_) => None,
            EvalTask::Locomotion(_) => Some("mujoco"),
            EvalTask::MetaWorld(_) => Some("metaworld"),
            EvalTask::Robosuite { .. } => Some("robosuite"),
            EvalTask::Gym(_) => Some("gym"),
        }
    }

    /// Whether this build can simulate the task.
    pub fn available(&self) -> bool {
        match self {
            EvalTask::Builtin(_) => true,
            EvalTask::Locomotion(_) => cfg!(feature = "mujoco"),
            EvalTask::MetaWorld(_) => cfg!(feature = "metaworld"),
            EvalTask::Robosuite { .. } => cfg!(feature = "robosuite"),
            EvalTask::Gym(_) => cfg!(feature = "gym"),
        }
    }

    /// The paper's metric for the task.
    pub fn metric(&self) -> Metric {
        match self {
            EvalTask::Builtin(_) | EvalTask::Gym(_) => Metric::Return,
            EvalTask::Locomotion(task) => D4RL_REFERENCE_RETURNS
                .iter()
                .find(|(t, _)| t == task)
                .map_or(Metric::Return, |(_, [random, expert])| Metric::D4rlScore {
                    random: *random,
                    expert: *expert,
                }),
            EvalTask::MetaWorld(_) | EvalTask::Robosuite { .. } => Metric::SuccessRate,
        }
    }

    /// A fresh copy of the task's environment, seeded with `seed` (episode seeds are given at
    /// each reset).
    pub fn make(&self, seed: u64) -> Result<Box<dyn Env>> {
        let _ = seed;
        match self {
            EvalTask::Builtin(cfg) => Ok(Box::new(PointReach::new(cfg.clone())?)),
            #[cfg(feature = "mujoco")]
            EvalTask::Locomotion(task) => {
                use crate::mujoco::{Locomotion, LocomotionTask};
                let t = LocomotionTask::ALL
                    .into_iter()
                    .find(|t| t.name() == task)
                    .ok_or_else(|| IplError::config("eval.env", format!("no task {task:?}")))?;
                Ok(Box::new(Locomotion::new(t)?))
            }
            #[cfg(feature = "metaworld")]
            EvalTask::MetaWorld(task) => Ok(Box::new(crate::metaworld::make(task, true, seed)?)),
            #[cfg(feature = "robosuite")]
            EvalTask::Robosuite { task, horizon } => {
                use crate::robosuite::RobosuiteTask;
                let t = if task == "lift" {
                    RobosuiteTask::Lift
                } else {
                    RobosuiteTask::PickPlaceCan
                };
                Ok(Box::new(crate::robosuite::make(t, *horizon, seed)?))
            }
            #[cfg(feature = "gym")]
            EvalTask::Gym(id) => Ok(Box::new(crate::gym::make(id, seed)?)),
            #[allow(unreachable_patterns)]
            other => Err(IplError::config(
                "eval.env",
                format!(
                    "{other:?} needs the `{}` feature, which this binary was built without",
                    other.required_feature().unwrap_or("?")
                ),
            )),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn d4rl_score_by_hand() {
        let m = EvalTask::Locomotion("hopper".into()).metric();
        // (1627.0 + 20.272305) / (3234.3 + 20.272305) · 100 = 50.6140…
        assert!((m.episode_score(1627.0, false) - 50.6140).abs() < 1e-3);
        assert!(m.episode_score(-20.272305, true).abs() < 1e-9);
        let w = EvalTask::Locomotion("walker2d".into()).metric();
        assert!((w.episode_score(4592.3, false) - 100.0).abs() < 1e-9);
        assert_eq!(Metric::SuccessRate.episode_score(-3.0, true), 100.0);
        assert_eq!(Metric::SuccessRate.episode_score(7.0, false), 0.0);
        assert_eq!(Metric::Return.episode_score(-3.5, true), -3.5);
    }

    #[test]
    fn data_names_map_to_their_simulator() {
        let d = EvalTask::default_name_for_data;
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
        let e = EvalTask::parse("hoper-v5", None).unwrap_err().to_string();
        assert!(e.contains("hopper-v5") && e.contains("metaworld/"), "{e}");
        assert!(EvalTask::parse("robosuite/square", None).is_err());
        assert!(matches!(
            EvalTask::parse("builtin", None),
            Ok(EvalTask::Builtin(_))
        ));
        for (name, feature) in [
            ("hopper-v5", "mujoco"),
            ("metaworld/drawer-open", "metaworld"),
            ("robosuite/lift", "robosuite"),
            ("gym/Pendulum-v1", "gym"),
        ] {
            match EvalTask::parse(name, None) {
                Ok(t) => assert!(t.available(), "{name}"),
                Err(e) => {
                    let e = e.to_string();
                    assert!(e.contains(&format!("--features {feature}")), "{e}");
                }
            }
        }
    }
}
