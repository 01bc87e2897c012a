//! Experiments: run configs, `ipl train` (logs, evaluation, checkpoints, resume), `ipl eval`,
//! `ipl report`, `ipl plot`, `ipl sweep` and the TensorBoard writer. The `ipl` binary's subcommands are thin wrappers
//! around `cli` (feature `cli`, on by default).

#[cfg(feature = "cli")]
pub mod cli;
#[cfg(feature = "cli")]
pub mod command;
pub mod config;
#[cfg(all(unix, feature = "hdf5"))]
pub mod isolate;
pub mod lock;
mod log_check;
mod metrics_csv;
mod online;
#[cfg(feature = "cli")]
pub mod plot;
pub mod report;
pub mod run;
pub mod seeds;
pub mod sweep;
pub mod tensorboard;

pub use config::{DataConfig, RunConfig, TrainConfig};
pub use run::{train, train_with, RunSummary, TrainOptions};
