//! numpy arrays in, ndarray arrays out, and back. A float32 array is read in place (any
//! strides) and copied once into the learner's batch; float64, integer and boolean arrays are
//! converted once; anything else is refused naming the key, the dtype and the shape expected.

use crate::errors::{raise, Kind};
use ipl_core::{PreferenceBatch, Transitions, Windows};
use ndarray::{Array, Array1, Array2, Array3, Dimension};
use numpy::prelude::*;
use numpy::{IntoPyArray, PyArrayDescrMethods, PyReadonlyArray, PyUntypedArray};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyDictMethods};

/// `obj` as an f32 array of rank `D`; `what` (`batch['obs_1']`) and `shape` (`[B, S, obs_dim]`)
/// name it in errors.
pub fn float_array<D: Dimension>(
    obj: &Bound<'_, PyAny>,
    what: &str,
    shape: &str,
) -> PyResult<Array<f32, D>> {
    let Ok(arr) = obj.cast::<PyUntypedArray>() else {
        let ty = obj.get_type().name()?;
        return Err(raise(
            Kind::Data,
            format!("{what}: expected a numpy array of shape {shape}, got a {ty}"),
        ));
    };
    let rank = D::NDIM.unwrap_or(arr.ndim());
    if arr.ndim() != rank {
        return Err(raise(
            Kind::Data,
            format!(
                "{what}: expected shape {shape}, got shape {:?}",
                arr.shape()
            ),
        ));
    }
    let dtype = arr.dtype();
    let py = obj.py();
    if dtype.is_equiv_to(&numpy::dtype::<f32>(py)) {
        let a: PyReadonlyArray<f32, D> = obj.extract()?;
        return Ok(a.as_array().to_owned());
    }
    if dtype.is_equiv_to(&numpy::dtype::<f64>(py)) {
        let a: PyReadonlyArray<f64, D> = obj.extract()?;
        return Ok(a.as_array().mapv(|v| v as f32));
    }
    if matches!(dtype.kind(), b'i' | b'u' | b'b') {
        let converted = obj.call_method1("astype", ("float32",))?;
        let a: PyReadonlyArray<f32, D> = converted.extract()?;
        return Ok(a.as_array().to_owned());
    }
    Err(raise(
        Kind::Data,
        format!(
            "{what}: expected a float32 (or float64, integer, bool) array of shape {shape}, got \
             dtype {dtype} of shape {:?}",
            arr.shape()
        ),
    ))
}

/// The required item `key` of `dict` as an f32 array.
pub fn required<D: Dimension>(
    dict: &Bound<'_, PyDict>,
    what: &str,
    key: &str,
    shape: &str,
) -> PyResult<Array<f32, D>> {
    match dict.get_item(key)? {
        Some(v) => float_array(&v, &format!("{what}['{key}']"), shape),
        None => {
            let keys: Vec<String> = dict.keys().iter().map(|k| k.to_string()).collect();
            Err(raise(
                Kind::Data,
                format!("{what}: missing key '{key}' (shape {shape}); it holds {keys:?}"),
            ))
        }
    }
}

/// The keys of a preference part (the Preference Transformer layout).
pub const PAIR_KEYS: [&str; 5] = ["obs_1", "action_1", "obs_2", "action_2", "label"];

/// The segment pairs of `dict` (`obs_1`, `action_1`, `obs_2`, `action_2`: `[B, S, dim]`; `label`
/// `[B]`), with the constant discount `discount` inside segments; `None` when it has none of
/// the keys.
pub fn pairs(
    dict: &Bound<'_, PyDict>,
    what: &str,
    discount: f32,
) -> PyResult<Option<PreferenceBatch>> {
    // any key of the layout makes it a pair batch; `pair_arrays` names the ones missing
    let mut any = false;
    for k in PAIR_KEYS {
        any |= dict.contains(k)?;
    }
    if !any {
        return Ok(None);
    }
    pair_arrays(dict, what, "B, S", discount).map(Some)
}

/// The five arrays of the Preference Transformer layout in `dict`, each required; `axes` names
/// the leading two axes in errors (`B, S` for a batch, `N, L` for a data set).
pub fn pair_arrays(
    dict: &Bound<'_, PyDict>,
    what: &str,
    axes: &str,
    discount: f32,
) -> PyResult<PreferenceBatch> {
    let rows = axes.split(',').next().unwrap_or(axes);
    Ok(PreferenceBatch {
        obs_1: required(dict, what, "obs_1", &format!("[{axes}, obs_dim]"))?,
        action_1: required(dict, what, "action_1", &format!("[{axes}, act_dim]"))?,
        obs_2: required(dict, what, "obs_2", &format!("[{axes}, obs_dim]"))?,
        action_2: required(dict, what, "action_2", &format!("[{axes}, act_dim]"))?,
        label: required(dict, what, "label", &format!("[{rows}]"))?,
        discount,
    })
}

/// The replay part of `dict` (`obs`, `action`, `next_obs`: `[N, dim]`; `discount` `[N]`, or
/// `done` `[N]` with `discount = gamma · (1 − done)`; optional `reward` `[N]` and windows, as
/// [`put_transitions`] writes them); `None` when it has no `obs`.
pub fn transitions(
    dict: &Bound<'_, PyDict>,
    what: &str,
    gamma: f32,
) -> PyResult<Option<Transitions>> {
    if dict.get_item("obs")?.is_none() {
        return Ok(None);
    }
    let obs: Array2<f32> = required(dict, what, "obs", "[N, obs_dim]")?;
    let discount: Array1<f32> = match (dict.get_item("discount")?, dict.get_item("done")?) {
        (Some(d), None) => float_array(&d, &format!("{what}['discount']"), "[N]")?,
        (None, Some(d)) => float_array::<ndarray::Ix1>(&d, &format!("{what}['done']"), "[N]")?
            .mapv(|done| gamma * (1.0 - done)),
        (Some(_), Some(_)) => {
            return Err(raise(
                Kind::Data,
                format!("{what}: give 'discount' or 'done', not both"),
            ))
        }
        (None, None) => {
            return Err(raise(
                Kind::Data,
                format!(
                    "{what}: the replay part needs 'done' [N] (or 'discount' [N] = γ·(1 − done))"
                ),
            ))
        }
    };
    let reward = match dict.get_item("reward")? {
        Some(r) => Some(float_array(&r, &format!("{what}['reward']"), "[N]")?),
        None => None,
    };
    Ok(Some(Transitions {
        obs,
        action: required(dict, what, "action", "[N, act_dim]")?,
        next_obs: required(dict, what, "next_obs", "[N, obs_dim]")?,
        discount,
        reward,
        window: windows(dict, what)?,
    }))
}

/// `pairs` as a dict of numpy arrays (the layout [`pairs`] reads).
pub fn pairs_dict<'py>(py: Python<'py>, p: &PreferenceBatch) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    put_pairs(&d, [&p.obs_1, &p.action_1, &p.obs_2, &p.action_2], &p.label)?;
    d.set_item("segment_discount", p.discount)?;
    Ok(d)
}

/// `obs_1`, `action_1`, `obs_2`, `action_2` (in that order) and `label` into `d`.
pub fn put_pairs(
    d: &Bound<'_, PyDict>,
    segments: [&Array3<f32>; 4],
    label: &Array1<f32>,
) -> PyResult<()> {
    let py = d.py();
    for (k, a) in ["obs_1", "action_1", "obs_2", "action_2"]
        .into_iter()
        .zip(segments)
    {
        d.set_item(k, a.clone().into_pyarray(py))?;
    }
    d.set_item("label", label.clone().into_pyarray(py))
}

/// `t` into `d` (the layout [`transitions`] reads).
pub fn put_transitions(d: &Bound<'_, PyDict>, t: &Transitions) -> PyResult<()> {
    let py = d.py();
    d.set_item("obs", t.obs.clone().into_pyarray(py))?;
    d.set_item("action", t.action.clone().into_pyarray(py))?;
    d.set_item("next_obs", t.next_obs.clone().into_pyarray(py))?;
    d.set_item("discount", t.discount.clone().into_pyarray(py))?;
    if let Some(r) = &t.reward {
        d.set_item("reward", r.clone().into_pyarray(py))?;
    }
    if let Some(w) = &t.window {
        d.set_item("window_obs", w.obs.clone().into_pyarray(py))?;
        d.set_item("window_action", w.action.clone().into_pyarray(py))?;
        let valid: Vec<i64> = w.valid.iter().map(|&v| v as i64).collect();
        d.set_item("window_valid", valid.into_pyarray(py))?;
    }
    Ok(())
}

/// The replay windows of `dict` (`window_obs` `[N, W, obs_dim]`, `window_action`
/// `[N, W, act_dim]`, `window_valid` `[N]` integers in 1..=W), when it has `window_obs`.
fn windows(dict: &Bound<'_, PyDict>, what: &str) -> PyResult<Option<Windows>> {
    if dict.get_item("window_obs")?.is_none() {
        return Ok(None);
    }
    let valid: Array1<f32> = required(dict, what, "window_valid", "[N] (steps in 1..=W)")?;
    let valid = valid
        .iter()
        .map(|&v| match v >= 0.0 && v.fract() == 0.0 {
            true => Ok(v as usize),
            false => Err(raise(
                Kind::Data,
                format!("{what}['window_valid']: expected step counts in 1..=W, got {v}"),
            )),
        })
        .collect::<PyResult<_>>()?;
    Ok(Some(Windows {
        obs: required(dict, what, "window_obs", "[N, W, obs_dim]")?,
        action: required(dict, what, "window_action", "[N, W, act_dim]")?,
        valid,
    }))
}
