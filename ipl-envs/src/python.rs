//! Environments that live in Python (Gymnasium, MetaWorld, robosuite), driven from Rust through an
//! embedded interpreter (pyo3). The Python side is the small committed module
//! `ipl-envs/python/ipl_sim.py`, compiled into this crate; each adapter here wraps one of its task
//! classes behind [`Env`].
//!
//! The interpreter is the one pyo3 linked (the `python3` the build found, or `PYO3_PYTHON`). The
//! packages come from a virtual environment: the one passed to [`use_venv`] before the first
//! environment is built, else `IPL_SIM_VENV`, else `VIRTUAL_ENV` (what `scripts/setup-python.sh`
//! creates and its `env.sh` exports).

use crate::env::{check_action, BoxSpace, Env, Step};
use ipl_core::{IplError, Result};
use numpy::{PyArray1, PyReadonlyArray1};
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use std::ffi::CString;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// The Python half of the adapters.
const SHIM: &str = include_str!("../python/ipl_sim.py");

static SHIM_MODULE: PyOnceLock<Py<PyModule>> = PyOnceLock::new();
static VENV: Mutex<Option<PathBuf>> = Mutex::new(None);
/// Serialises the calls that import packages (building tasks, shim functions): Python releases
/// the GIL inside an import, and two threads importing `metaworld` at once see it half
/// initialised. Taken *before* attaching to the interpreter, never while holding the GIL.
static IMPORTS: Mutex<()> = Mutex::new(());

fn import_lock() -> std::sync::MutexGuard<'static, ()> {
    IMPORTS
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// Selects the virtual environment whose packages the embedded interpreter imports. Must be
/// called before the first Python environment is built; later calls have no effect on what is
/// already imported.
pub fn use_venv(path: impl AsRef<Path>) {
    if let Ok(mut v) = VENV.lock() {
        *v = Some(path.as_ref().to_path_buf());
    }
}

fn venv() -> Option<PathBuf> {
    let chosen = VENV.lock().ok().and_then(|v| v.clone());
    chosen
        .or_else(|| std::env::var_os("IPL_SIM_VENV").map(PathBuf::from))
        .or_else(|| std::env::var_os("VIRTUAL_ENV").map(PathBuf::from))
}

/// `PyErr` → [`IplError::Simulator`] naming `env`, with the exception's type and message.
pub(crate) fn sim_err(env: &str) -> impl Fn(PyErr) -> IplError + '_ {
    move |e: PyErr| {
        let reason = Python::attach(|py| {
            let tb = e
                .traceback(py)
                .and_then(|t| t.format().ok())
                .unwrap_or_default();
            format!("{e}\n{tb}")
        });
        IplError::Simulator {
            env: env.to_string(),
            reason: reason.trim_end().to_string(),
        }
    }
}

/// The shim module, loaded once per process after the venv's site-packages joined `sys.path`.
fn shim<'py>(py: Python<'py>) -> PyResult<&'py Bound<'py, PyModule>> {
    let m = SHIM_MODULE.get_or_try_init(py, || -> PyResult<Py<PyModule>> {
        if let Some(v) = venv() {
            let version = py.version_info();
            let site_packages = v
                .join("lib")
                .join(format!("python{}.{}", version.major, version.minor))
                .join("site-packages");
            if !site_packages.is_dir() {
                return Err(pyo3::exceptions::PyImportError::new_err(format!(
                    "the venv {} has no {} for this interpreter (Python {}.{}): run \
                     scripts/setup-python.sh, or point IPL_SIM_VENV at a venv made by it",
                    v.display(),
                    site_packages.display(),
                    version.major,
                    version.minor
                )));
            }
            // `site.addsitedir` also runs the venv's .pth files (editable installs, namespaces)
            py.import("site")?
                .call_method1("addsitedir", (site_packages.to_string_lossy().to_string(),))?;
        }
        check_one_mujoco(py)?;
        let code = CString::new(SHIM)?;
        Ok(PyModule::from_code(py, &code, c"ipl_sim.py", c"ipl_sim")?.unbind())
    })?;
    Ok(m.bind(py))
}

/// MuJoCo's C symbols are global and unversioned: once this process runs native MuJoCo 3.17.0
/// (feature `mujoco`), a Python `mujoco` of another version would bind to those functions with
/// its own struct layouts. Refuse that combination up front instead of simulating garbage.
fn check_one_mujoco(py: Python<'_>) -> PyResult<()> {
    let maps = std::fs::read_to_string("/proc/self/maps").unwrap_or_default();
    if !maps.contains("libmujoco.so.3.17.0") {
        return Ok(());
    }
    let metadata = py.import("importlib.metadata")?;
    let version: Option<String> = metadata
        .call_method1("version", ("mujoco",))
        .and_then(|v| v.extract())
        .ok();
    match version.as_deref() {
        None | Some("3.17.0") => Ok(()),
        Some(v) => Err(pyo3::exceptions::PyImportError::new_err(format!(
            "this process runs native MuJoCo 3.17.0 and the venv's Python mujoco is {v}; one \
             process can hold one MuJoCo: use a venv with mujoco==3.17.0 (IPL_MJ317_VENV) or \
             run the Python simulators in a process without the native ones"
        ))),
    }
}

/// One task object of the shim (`GymTask`, `MetaWorldTask`, `RobosuiteTask`) as an [`Env`].
#[derive(Debug)]
pub struct PyTask {
    name: String,
    task: Py<PyAny>,
    obs_dim: usize,
    act_dim: usize,
    space: BoxSpace,
    max_steps: usize,
}

impl PyTask {
    /// Builds `class(*args)` from the shim and reads its spaces.
    pub(crate) fn build<A>(name: String, class: &str, args: A) -> Result<Self>
    where
        A: for<'py> pyo3::call::PyCallArgs<'py>,
    {
        let err = sim_err(&name);
        let _imports = import_lock();
        Python::attach(|py| -> PyResult<Result<Self>> {
            let task = shim(py)?.getattr(class)?.call1(args)?;
            let obs_dim: usize = task.getattr("obs_dim")?.extract()?;
            let act_dim: usize = task.getattr("act_dim")?.extract()?;
            let low: Vec<f32> = task.getattr("act_low")?.extract()?;
            let high: Vec<f32> = task.getattr("act_high")?.extract()?;
            let max_steps: usize = task.getattr("max_episode_steps")?.extract()?;
            Ok(BoxSpace::new(low, high).map(|space| Self {
                name: name.clone(),
                task: task.unbind(),
                obs_dim,
                act_dim,
                space,
                max_steps,
            }))
        })
        .map_err(err)?
    }

    /// Calls `method(*args)` on the task and returns the observation it gives back.
    fn call_obs<'py, A>(&self, py: Python<'py>, method: &str, args: A) -> PyResult<Vec<f32>>
    where
        A: pyo3::call::PyCallArgs<'py>,
    {
        let obs = self.task.bind(py).call_method1(method, args)?;
        self.to_obs(&obs)
    }

    fn to_obs(&self, obs: &Bound<'_, PyAny>) -> PyResult<Vec<f32>> {
        let obs: PyReadonlyArray1<f64> = obs.extract()?;
        let obs = obs.as_slice()?;
        if obs.len() != self.obs_dim {
            return Err(pyo3::exceptions::PyValueError::new_err(format!(
                "observation of length {} where obs_dim is {}",
                obs.len(),
                self.obs_dim
            )));
        }
        Ok(obs.iter().map(|&v| v as f32).collect())
    }

    /// Sets a MuJoCo environment's `qpos`/`qvel` (Gymnasium's `set_state`) and returns the
    /// observation of that state; an error for tasks without it.
    pub fn set_state(&mut self, qpos: &[f64], qvel: &[f64]) -> Result<Vec<f32>> {
        Python::attach(|py| {
            let (p, v) = (
                PyArray1::from_slice(py, qpos),
                PyArray1::from_slice(py, qvel),
            );
            self.call_obs(py, "set_state", (p, v))
        })
        .map_err(sim_err(&self.name))
    }
}

impl Env for PyTask {
    fn name(&self) -> &str {
        &self.name
    }

    fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    fn act_dim(&self) -> usize {
        self.act_dim
    }

    fn action_space(&self) -> &BoxSpace {
        &self.space
    }

    fn max_episode_steps(&self) -> usize {
        self.max_steps
    }

    fn reset(&mut self, seed: u64) -> Result<Vec<f32>> {
        Python::attach(|py| self.call_obs(py, "reset", (seed,))).map_err(sim_err(&self.name))
    }

    fn step(&mut self, action: &[f32]) -> Result<Step> {
        check_action(&self.name, action, self.act_dim)?;
        let a: Vec<f64> = action.iter().map(|&v| v as f64).collect();
        Python::attach(|py| -> PyResult<Step> {
            let out = self
                .task
                .bind(py)
                .call_method1("step", (PyArray1::from_slice(py, &a),))?;
            let (obs, reward, terminated, truncated, success): (
                Bound<'_, PyAny>,
                f64,
                bool,
                bool,
                bool,
            ) = out.extract()?;
            Ok(Step {
                obs: self.to_obs(&obs)?,
                reward,
                terminated,
                truncated,
                success,
            })
        })
        .map_err(sim_err(&self.name))
    }
}

/// Calls a shim function with the shim module at hand (the MetaWorld generator and expert).
#[cfg(feature = "metaworld")]
pub(crate) fn call_shim<T>(
    env: &str,
    f: impl for<'py> FnOnce(Python<'py>, &Bound<'py, PyModule>) -> PyResult<T>,
) -> Result<T> {
    let _imports = import_lock();
    Python::attach(|py| f(py, shim(py)?)).map_err(sim_err(env))
}
