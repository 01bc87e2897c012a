//! ipl: Inverse Preference Learning (Hejna & Sadigh, NeurIPS 2023) in Rust.
//!
//! A facade over the workspace crates, plus [`builtin`]: the end-to-end pipeline on the
//! built-in task that the quickstart example and the integration tests share.
//!
//! | crate | owns |
//! |---|---|
//! | [`core`] | batch types, `OfflineRL` / `ValueUpdate` / `PreferenceModel` / `Regularizer`, the nn layer (dfdx) |
//! | [`algos`] | `InversePreference`, `TwoPhase` (MR, oracle), the IQL backend, configs |
//! | [`data`] | preference and transition datasets, the `.npz` reader, the batch sampler |
//! | [`envs`] | the `Env` trait, `PointReach`, its expert, data generator, labeller, evaluator |
#![warn(missing_docs)]

pub mod builtin;
pub mod experiment;
pub mod online;

pub use ipl_algos as algos;
pub use ipl_core as core;
pub use ipl_data as data;
pub use ipl_envs as envs;

/// The README's code blocks, compiled as doctests so they stay true.
#[doc = include_str!("../README.md")]
#[cfg(doctest)]
pub struct ReadmeDoctests;
