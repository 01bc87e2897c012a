//! Environments for ipl: the [`Env`] interface, the built-in pure-Rust continuous-control task
//! [`PointReach`] with its scripted expert, a MetaWorld-style offline dataset generator
//! (reference §7.4), a scripted preference labeller on discounted segment returns, and the
//! evaluation loop of reference §1.4.
#![warn(missing_docs)]

pub mod env;
pub mod evaluate;
pub mod expert;
pub mod generate;
pub mod label;
pub mod point_reach;
pub mod rank;

pub use env::{BoxSpace, Env, Step};
pub use evaluate::{evaluate, EvalStats};
pub use expert::{expert_action, EXPERT_KD, EXPERT_KP};
pub use generate::{generate_episodes, EpisodeKind, GeneratorConfig};
pub use label::{discounted_return, label_pairs};
pub use point_reach::{observed_goal, PointReach, PointReachConfig, ACT_DIM, OBS_DIM};
pub use rank::rank_segments;
