//! Environments for ipl: implementations of `ipl-core`'s [`Env`] interface (re-exported here
//! with its evaluator), the built-in pure-Rust continuous-control task
//! [`PointReach`] with its scripted expert, a MetaWorld-style offline dataset generator
//! (docs/algorithm.md §5), and the scripted teacher that labels segment pairs (offline
//! datasets and the online loop alike).
//!
//! Real simulators sit behind features (none is on by default): `mujoco` (native Hopper,
//! Walker2d, HalfCheetah on MuJoCo 3.17.0), `gym` (any Gymnasium environment through an embedded
//! Python), `metaworld` (MT1 v3 tasks, scripted experts, the data-scaling dataset generator) and
//! `robosuite` (Lift and PickPlaceCan). `scripts/setup-python.sh` installs what they need.
#![warn(missing_docs)]

pub mod expert;
pub mod generate;
#[cfg(feature = "gym")]
pub mod gym;
pub mod label;
#[cfg(feature = "metaworld")]
pub mod metaworld;
pub mod metric;
#[cfg(feature = "mujoco")]
pub mod mujoco;
pub mod point_reach;
#[cfg(feature = "python")]
pub mod python;
pub mod rank;
pub mod registry;
#[cfg(feature = "robosuite")]
pub mod robosuite;

pub use expert::{expert_action, EXPERT_KD, EXPERT_KP};
pub use generate::{generate_episodes, EpisodeKind, GeneratorConfig};
pub use ipl_core::env::{self, BoxSpace, Env, Step};
pub use ipl_core::evaluate::{self, evaluate, evaluate_lockstep, EvalStats};
pub use label::{discounted_return, label_pairs, teacher_label};
pub use point_reach::{observed_goal, PointReach, PointReachConfig, ACT_DIM, OBS_DIM};
pub use rank::rank_segments;
pub use registry::{parse_task, EnvSpec, EvalTask, Metric};
