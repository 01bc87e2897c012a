//! `ipl.data`: the seeded sampler of `ipl train` over numpy data, and the file readers
//! returning dicts of numpy arrays.

use crate::arrays::{pair_arrays, pairs_dict, put_pairs, put_transitions};
use crate::config;
use crate::errors::{chain_err, raise, Kind, OrRaise};
use ipl::experiment::data::load_sampler;
use ipl::experiment::run::checkpoint_meta;
use ipl_core::PreferenceBatch;
use ipl_data::{
    read_preferences_npz, read_transitions_npz, Feedback, PreferenceDataset, SamplerConfig,
    SamplerState, TransitionDataset, ACTION_CLIP,
};
use ndarray::Array1;
use numpy::IntoPyArray;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;
use std::sync::{Mutex, MutexGuard};

/// The sampler of `ipl train`: feedback batches in epochs with subsample augmentation, replay
/// batches with replacement, from one seed (docs/algorithm.md §5).
#[pyclass(module = "ipl._ipl")]
pub struct Sampler {
    inner: Mutex<ipl_data::Sampler>,
}

impl Sampler {
    pub fn inner(&self) -> PyResult<MutexGuard<'_, ipl_data::Sampler>> {
        self.inner
            .lock()
            .map_err(|_| raise(Kind::Backend, "a thread panicked inside this sampler"))
    }

    /// The position of the streams as the checkpoint metadata `run.sampler` holds it.
    pub fn state_json(&self) -> PyResult<String> {
        serde_json::to_string(&self.inner()?.state())
            .map_err(|e| raise(Kind::Backend, format!("sampler state: {e}")))
    }
}

#[pymethods]
impl Sampler {
    /// A sampler over segment pairs `prefs` (the Preference Transformer layout) and/or replay
    /// transitions `replay` (`obs`, `action`, `next_obs`, `done` or `discount`).
    #[new]
    #[pyo3(signature = (prefs, replay=None, *, pref_batch=8, replay_batch=256, subsample=None, discount=0.99, seed=0, replay_window=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        prefs: Option<&Bound<'_, PyDict>>,
        replay: Option<&Bound<'_, PyDict>>,
        pref_batch: usize,
        replay_batch: usize,
        subsample: Option<usize>,
        discount: f32,
        seed: u64,
        replay_window: Option<usize>,
    ) -> PyResult<Self> {
        let prefs = prefs.map(preference_dataset).transpose()?;
        let replay = replay
            .map(|r| transition_dataset(r, discount))
            .transpose()?;
        let cfg = SamplerConfig {
            pref_batch,
            replay_batch,
            subsample,
            discount,
            replay_window,
        };
        let s = ipl_data::Sampler::new(prefs, replay, cfg, seed).or_raise()?;
        Ok(Self {
            inner: Mutex::new(s),
        })
    }

    /// The sampler `ipl train` builds for a run config (its data and `[sampler]` table) and
    /// seed (default: `train.seed`).
    #[staticmethod]
    #[pyo3(signature = (config, *, seed=None, overrides=Vec::new()))]
    fn from_config(
        config: &Bound<'_, PyAny>,
        seed: Option<u64>,
        overrides: Vec<String>,
    ) -> PyResult<Self> {
        let cfg = match config.cast::<PyDict>() {
            Ok(d) => config::from_dict(d, &overrides)?,
            Err(_) => config::from_toml(config, &overrides)?,
        };
        let seed = seed.unwrap_or(cfg.train.seed);
        let (sampler, _, _) = load_sampler(&cfg, seed).map_err(|e| chain_err(e, Kind::Data))?;
        Ok(Self {
            inner: Mutex::new(sampler),
        })
    }

    /// The next batch as a dict of numpy arrays (what `Learner.update` takes).
    fn next<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let batch = py.detach(|| -> PyResult<_> {
            let mut s = self.inner()?;
            // refused before drawing, so the streams stay where they were
            if matches!(s.feedback(), Some(Feedback::Rankings(_))) {
                return Err(raise(
                    Kind::Unsupported,
                    "Sampler.next: ranking batches are not exposed to Python yet",
                ));
            }
            Ok(s.next_batch())
        })?;
        let d = match &batch.preference {
            Some(p) => pairs_dict(py, p)?,
            None => PyDict::new(py),
        };
        if let Some(t) = &batch.replay {
            put_transitions(&d, t)?;
        }
        Ok(d)
    }

    /// Moves the streams to where the checkpoint `path` (of `ipl train`, or `Learner.save`
    /// with a sampler) left them.
    fn restore(&self, path: PathBuf) -> PyResult<()> {
        let meta = checkpoint_meta(&path).map_err(|e| chain_err(e, Kind::Checkpoint))?;
        let text = meta.get("sampler").ok_or_else(|| {
            raise(
                Kind::Checkpoint,
                format!(
                    "{}: no run.sampler metadata (saved without a sampler)",
                    path.display()
                ),
            )
        })?;
        let st: SamplerState = serde_json::from_str(text).map_err(|e| {
            raise(
                Kind::Checkpoint,
                format!("{}: run.sampler: {e}", path.display()),
            )
        })?;
        self.inner()?.restore(&st).or_raise()
    }
}

/// Segment pairs from a dict, checked like a preference file and with actions clipped to
/// ±`ACTION_CLIP` as `ipl train`'s reader does.
fn preference_dataset(d: &Bound<'_, PyDict>) -> PyResult<PreferenceDataset> {
    let PreferenceBatch {
        obs_1,
        mut action_1,
        obs_2,
        mut action_2,
        label,
        ..
    } = pair_arrays(d, "prefs", "N, L", 0.0)?;
    // the finiteness check first: clipping would hide an infinite action
    ipl_core::batch::check_finite("prefs action_1", &action_1).or_raise()?;
    ipl_core::batch::check_finite("prefs action_2", &action_2).or_raise()?;
    for a in [&mut action_1, &mut action_2] {
        a.mapv_inplace(|v| v.clamp(-ACTION_CLIP, ACTION_CLIP));
    }
    PreferenceDataset::new(obs_1, action_1, obs_2, action_2, label).or_raise()
}

/// Replay transitions from a dict: `discount`, or `done` with `discount = gamma · (1 − done)`.
fn transition_dataset(d: &Bound<'_, PyDict>, gamma: f32) -> PyResult<TransitionDataset> {
    let t = crate::arrays::transitions(d, "replay", gamma)?
        .ok_or_else(|| raise(Kind::Data, "replay: missing key 'obs' (shape [N, obs_dim])"))?;
    let n = t.obs.nrows();
    let reward = t.reward.unwrap_or_else(|| Array1::zeros(n));
    TransitionDataset::new(t.obs, t.action, t.next_obs, t.discount, reward).or_raise()
}

/// A preference file (`.npz`: `obs_1`, `action_1`, `obs_2`, `action_2`, `label`) as float32
/// arrays, checked and clipped as `ipl train` reads it.
#[pyfunction]
pub fn read_preferences<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyDict>> {
    let p = py.detach(|| read_preferences_npz(&path)).or_raise()?;
    let d = PyDict::new(py);
    put_pairs(
        &d,
        [p.obs_1(), p.action_1(), p.obs_2(), p.action_2()],
        p.label(),
    )?;
    Ok(d)
}

/// A transition file (`.npz`: `obs`, `action`, `next_obs`, `reward`, `discount`) as float32
/// arrays.
#[pyfunction]
pub fn read_transitions<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyDict>> {
    let t = py.detach(|| read_transitions_npz(&path)).or_raise()?;
    let d = PyDict::new(py);
    d.set_item("obs", t.obs().clone().into_pyarray(py))?;
    d.set_item("action", t.action().clone().into_pyarray(py))?;
    d.set_item("next_obs", t.next_obs().clone().into_pyarray(py))?;
    d.set_item("reward", t.reward().clone().into_pyarray(py))?;
    d.set_item("discount", t.discount().clone().into_pyarray(py))?;
    Ok(d)
}

/// D4RL's `qlearning_dataset` view of an HDF5 file: `observations`, `actions`,
/// `next_observations`, `rewards`, `terminals` (needs a wheel built with `hdf5`).
#[pyfunction]
pub fn read_d4rl<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyDict>> {
    #[cfg(feature = "hdf5")]
    {
        let v = py
            .detach(|| ipl_data::read_d4rl_qlearning(&path))
            .or_raise()?;
        qlearning_dict(py, v)
    }
    #[cfg(not(feature = "hdf5"))]
    {
        let _ = (py, path);
        Err(no_hdf5("read_d4rl"))
    }
}

/// robomimic's low-dimensional demos as one `qlearning` view (observation keys in the order
/// of the Preference Transformer labels; needs a wheel built with `hdf5`).
#[pyfunction]
pub fn read_robomimic<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyDict>> {
    #[cfg(feature = "hdf5")]
    {
        let opts = ipl_data::RobomimicOptions::default();
        let v = py
            .detach(|| ipl_data::read_robomimic_qlearning(&path, &opts))
            .or_raise()?;
        qlearning_dict(py, v)
    }
    #[cfg(not(feature = "hdf5"))]
    {
        let _ = (py, path);
        Err(no_hdf5("read_robomimic"))
    }
}

#[cfg(not(feature = "hdf5"))]
fn no_hdf5(what: &str) -> PyErr {
    raise(
        Kind::Unsupported,
        format!(
            "{what}: this wheel was built without HDF5; rebuild it with \
             MATURIN_PEP517_ARGS=\"--features hdf5\" pip install ./ipl-py"
        ),
    )
}

#[cfg(feature = "hdf5")]
fn qlearning_dict(py: Python<'_>, v: ipl_data::QLearningView) -> PyResult<Bound<'_, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("observations", v.observations.into_pyarray(py))?;
    d.set_item("actions", v.actions.into_pyarray(py))?;
    d.set_item("next_observations", v.next_observations.into_pyarray(py))?;
    d.set_item("rewards", v.rewards.into_pyarray(py))?;
    let terminals: Vec<bool> = v.terminals;
    d.set_item("terminals", numpy::PyArray1::from_vec(py, terminals))?;
    Ok(d)
}
