//! Experiments: run configs, `ipl train` (logs, evaluation, checkpoints, resume), `ipl eval`,
//! `ipl report`, `ipl plot`, `ipl sweep` and the TensorBoard writer. The `ipl` binary's
//! subcommands are thin wrappers around `cli` (feature `cli`, on by default).
//!
//! The rooms of a run, each importing only the rooms below it (no module imports one that
//! imports it back):
//!
//! - [`run`]: the entry points (`train`, `train_with`, `eval_run`), which pick a loop;
//! - `offline`, `online`: the two training loops;
//! - [`data`] (the sampler and evaluation task of a run), [`evaluator`], `metric_window`;
//! - [`run_dir`]: the run directory's files, lock, checkpoints and atomic writes;
//! - [`config`]: what a TOML run config holds; [`source`]: the data sources it names.

#[cfg(feature = "cli")]
pub mod cli;
#[cfg(feature = "cli")]
pub mod command;
pub mod config;
pub mod data;
pub mod evaluator;
#[cfg(all(unix, feature = "hdf5"))]
pub mod isolate;
pub mod lock;
mod log_check;
mod metric_window;
mod metrics_csv;
mod offline;
mod online;
#[cfg(feature = "cli")]
pub mod plot;
pub mod report;
pub mod run;
pub mod run_dir;
pub mod seeds;
pub mod source;
pub mod sweep;
pub mod tensorboard;

pub use config::{DataConfig, RunConfig, TrainConfig};
pub use run::{train, train_with, RunSummary, TrainOptions};
