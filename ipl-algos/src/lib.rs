//! IPL's learners and backends.
//!
//! - [`InversePreference`]: the generic inverse preference learner (no reward network).
//! - [`TwoPhase`]: TD on a known or learned reward, the baselines of the paper's Table 1:
//!   oracle IQL ([`OracleReward`]) and MR ([`MarkovianReward`]).
//! - backends: [`Iql`] and [`Xql`] (a learned `V`, [`ValueNet`]) and [`Awac`] (no `V`).
//! - [`methods`]: one-call constructors for every method.
//! - [`Sac`] (soft values, reparameterised actor, learned temperature) and [`online`]: online
//!   preference learning, IPL-SAC ([`ipl_sac`]) and the PEBBLE baseline ([`pebble`]).
#![warn(missing_docs)]

pub mod actor_critic;
pub mod awac;
pub mod config;
pub mod flatten;
pub mod ipl;
pub mod methods;
pub mod online;
pub mod reward;
pub mod sac;
pub mod td;
pub mod value_net;

pub use actor_critic::ActorCritic;
pub use awac::Awac;
pub use config::{
    AwacConfig, IplConfig, IqlConfig, NetworkConfig, OnlineConfig, RewardEnsembleConfig,
    RewardModelConfig, SacConfig, TdConfig, XqlConfig,
};
pub use ipl::InversePreference;
pub use methods::{BackendConfig, LearnerConfig, MethodConfig};
pub use online::{ipl_sac, pebble, run_online, IplSac, OnlineRun, Pebble, QueryScorer};
pub use reward::{MarkovianReward, OracleReward, RewardEnsemble, RewardSource};
pub use sac::Sac;
pub use td::TwoPhase;
pub use value_net::{Iql, ValueLoss, ValueNet, Xql};
