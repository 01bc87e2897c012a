//! The extension module `ipl._ipl` behind the Python package `ipl` (python/ipl): learners,
//! the sampler and readers of `ipl-data`, whole `ipl train` runs, and the D4RL score. The
//! Python-facing documentation is the stub python/ipl/_ipl.pyi.

mod arrays;
mod config;
mod data;
mod errors;
mod learner;

use errors::{chain_err, raise, Kind};
use ipl::experiment::{train as train_run, TrainOptions};
use ipl_envs::metric::D4RL_REFERENCE_RETURNS;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;

/// `ipl train` as a call: runs (or resumes) a config into the run directory `out` (logs,
/// evaluations, checkpoints), and returns the run's summary.
#[pyfunction]
#[pyo3(signature = (config, out, *, seed=None, overrides=Vec::new(), resume=false, stop_after=None, checkpoint_every=None))]
#[allow(clippy::too_many_arguments)] // the keyword arguments of `ipl train`
fn train<'py>(
    py: Python<'py>,
    config: &Bound<'py, PyAny>,
    out: PathBuf,
    seed: Option<u64>,
    overrides: Vec<String>,
    resume: bool,
    stop_after: Option<u64>,
    checkpoint_every: Option<u64>,
) -> PyResult<Bound<'py, PyDict>> {
    let mut cfg = match config.cast::<PyDict>() {
        Ok(d) => config::from_dict(d, &overrides)?,
        Err(_) => config::from_toml(config, &overrides)?,
    };
    if let Some(s) = seed {
        cfg.train.seed = s;
    }
    let opts = TrainOptions {
        out,
        resume,
        stop_after,
        checkpoint_every,
        progress: false,
    };
    let s = py
        .detach(|| train_run(&cfg, &opts))
        .map_err(|e| chain_err(e, Kind::Config))?;
    let d = PyDict::new(py);
    d.set_item("updates", s.updates)?;
    d.set_item("finished", s.finished)?;
    d.set_item("best_score", s.best_score)?;
    d.set_item("last_score", s.last_eval.map(|e| e.score_mean))?;
    Ok(d)
}

/// D4RL's normalised score of an undiscounted return: `100 · (ret − random) / (expert −
/// random)` with D4RL's reference returns of `task` (`hopper`, `walker2d`, `halfcheetah`).
#[pyfunction]
fn d4rl_score(task: &str, ret: f64) -> PyResult<f64> {
    let base = task.split(['-', '/']).next().unwrap_or(task).to_lowercase();
    match D4RL_REFERENCE_RETURNS.iter().find(|(t, _)| *t == base) {
        Some((_, [random, expert])) => Ok(100.0 * (ret - random) / (expert - random)),
        None => {
            let known: Vec<&str> = D4RL_REFERENCE_RETURNS.iter().map(|(t, _)| *t).collect();
            Err(raise(
                Kind::Config,
                format!("d4rl_score: unknown task {task:?}; known: {known:?}"),
            ))
        }
    }
}

#[pymodule]
fn _ipl(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<learner::Learner>()?;
    m.add_class::<data::Sampler>()?;
    m.add_function(wrap_pyfunction!(train, m)?)?;
    m.add_function(wrap_pyfunction!(d4rl_score, m)?)?;
    m.add_function(wrap_pyfunction!(data::read_preferences, m)?)?;
    m.add_function(wrap_pyfunction!(data::read_transitions, m)?)?;
    m.add_function(wrap_pyfunction!(data::read_d4rl, m)?)?;
    m.add_function(wrap_pyfunction!(data::read_robomimic, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
