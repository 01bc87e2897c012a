//! IPL's learners and backends.
//!
//! - [`InversePreference`]: the generic inverse preference learner (no reward network).
//! - [`TwoPhase`]: TD on a known or learned reward, the baselines of the paper's Table 1:
//!   oracle IQL ([`OracleReward`]) and MR ([`MarkovianReward`]).
//! - [`Iql`]: the IQL backend both use.
//! - [`methods`]: one-call constructors for IPL-IQL, MR-IQL and oracle IQL.
#![warn(missing_docs)]

pub mod actor_critic;
pub mod config;
pub mod flatten;
pub mod ipl;
pub mod iql;
pub mod methods;
pub mod reward;
pub mod td;

pub use actor_critic::ActorCritic;
pub use config::{IplConfig, IqlConfig, NetworkConfig, RewardModelConfig, TdConfig};
pub use ipl::InversePreference;
pub use iql::Iql;
pub use reward::{MarkovianReward, OracleReward, RewardSource};
pub use td::TwoPhase;
