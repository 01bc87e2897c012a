//! Core of ipl: batch types, the traits that let backends plug into the generic inverse
//! preference learner, and the neural-network layer ([`nn`], on dfdx, whose taped tensors
//! preference models and regularisers take: [`nn`] says where dfdx is part of the API).
//!
//! - [`OfflineRL`]: the agent interface (update, act, save/load).
//! - [`ValueUpdate`] and [`PolicyExtraction`]: what an off-policy backend (IQL, …) contributes:
//!   `V_targ`, and how the policy is extracted ([`backend`]).
//! - [`PreferenceModel`]: how rewards explain preference labels ([`BradleyTerry`]).
//! - [`Regularizer`]: ψ over implicit rewards ([`L2`]).
//! - [`Env`]: the environment interface, and the evaluation protocol ([`evaluate`],
//!   [`evaluate_lockstep`]) that every learner is measured with.
#![warn(missing_docs)]

pub mod agent;
pub mod backend;
pub mod batch;
pub mod env;
pub mod error;
pub mod evaluate;
pub mod fs;
pub mod layout;
pub mod losses;
pub mod nn;
pub mod plugin;
pub mod preference;
pub mod ranking;
pub mod regularizer;

pub use agent::{check_finite, AgentInit, Metrics, OfflineRL};
pub use backend::{
    reduce_ensemble, AdvantageWeighted, Call, Known, Nets, PolicyExtraction, Reduction,
    Reparameterized, StepData, TargetAndCurrent, ValueStep, ValueUpdate,
};
pub use batch::{Batch, PreferenceBatch, Transitions, Windows};
pub use env::{BoxSpace, Env, Step};
pub use error::{IplError, Result};
pub use evaluate::{evaluate, evaluate_lockstep, EvalStats};
pub use layout::Layout;
pub use plugin::{Accepts, Plugin, Registry};
pub use preference::{
    bce_by_label_kind, label_accuracy, label_counts, BradleyTerry, LogitPenalty, PreferenceLoss,
    PreferenceModel,
};
pub use ranking::{PlackettLuce, RankingBatch, RankingModel};
pub use regularizer::{Regularizer, L2};
