//! ipl: Inverse Preference Learning (Hejna & Sadigh, NeurIPS 2023) in Rust.
//!
//! A facade over the workspace crates, plus [`builtin`] (the end-to-end pipeline on the built-in
//! task that the quickstart example and the integration tests share), [`bench`] (the paper's
//! update shapes as benchmark workloads), [`online`] (the online
//! preference-learning loop) and [`experiment`] (run configs, `ipl train`, evaluation in the
//! data's simulator, sweeps, reports). The `ipl` binary and `ipl plot` need the default feature
//! `cli`; a library user can take `default-features = false`.
//!
//! | crate | owns |
//! |---|---|
//! | [`core`] | batch types, `OfflineRL` / `ValueUpdate` / `PreferenceModel` / `Regularizer`, the `Env` interface and evaluator, the nn layer (dfdx) |
//! | [`algos`] | `InversePreference`, `TwoPhase` (MR, oracle, PEBBLE), the IQL, XQL, AWAC and SAC backends, configs |
//! | [`data`] | preference, ranking and transition datasets, the `.npz`, HDF5 and label-pickle readers, the batch sampler |
//! | [`envs`] | `PointReach`, its expert, data generator, scripted teacher, evaluation tasks by name, the simulators behind features |
#![warn(missing_docs)]

pub mod bench;
pub mod builtin;
pub mod experiment;
pub mod online;
pub mod testing;

pub use ipl_algos as algos;
pub use ipl_core as core;
pub use ipl_data as data;
pub use ipl_envs as envs;

/// The README's code blocks, compiled as doctests so they stay true.
#[doc = include_str!("../README.md")]
#[cfg(doctest)]
pub struct ReadmeDoctests;
