//! Run configs from Python: a TOML file, a TOML string or a dict, through the same parser,
//! overrides and validation as `ipl train` (`ipl::experiment::config`).

use crate::errors::{chain_err, raise, Kind};
use ipl::experiment::{config, RunConfig};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};
use std::path::PathBuf;

/// `source` as a run config: a path (`str` or `os.PathLike`) to a TOML file, or TOML text (a
/// `str` holding a newline or an `=`), with `--set`-style `overrides`.
pub fn from_toml(source: &Bound<'_, PyAny>, overrides: &[String]) -> PyResult<RunConfig> {
    if let Ok(text) = source.cast::<PyString>() {
        let text: String = text.extract()?;
        if text.contains('\n') || text.contains('=') {
            return config::parse(&text, overrides).map_err(|e| chain_err(e, Kind::Config));
        }
    }
    let path: PathBuf = source.extract().map_err(|_| {
        raise(
            Kind::Config,
            "config: expected a path to a TOML file, TOML text, or (Learner.from_config) a dict",
        )
    })?;
    if !path.exists() {
        return Err(raise(
            Kind::MissingFile,
            format!("config file {} does not exist", path.display()),
        ));
    }
    config::load(&path, overrides).map_err(|e| chain_err(e, Kind::Config))
}

/// A dict (nested dicts, lists, str, int, float, bool; `None` leaves a key out) as a run
/// config, parsed like the same tables written in TOML.
pub fn from_dict(dict: &Bound<'_, PyDict>, overrides: &[String]) -> PyResult<RunConfig> {
    let table = to_table(dict, "config")?;
    let text = toml::to_string(&table).map_err(|e| {
        raise(
            Kind::Config,
            format!("config: not expressible as TOML: {e}"),
        )
    })?;
    config::parse(&text, overrides).map_err(|e| chain_err(e, Kind::Config))
}

/// A Python value as TOML (`None` for `None`); `at` is its key path, named in errors.
fn to_toml(v: &Bound<'_, PyAny>, at: &str) -> PyResult<Option<toml::Value>> {
    if v.is_none() {
        return Ok(None);
    }
    // bool before int: a Python bool is an int
    if let Ok(b) = v.cast::<PyBool>() {
        return Ok(Some(b.is_true().into()));
    }
    if v.cast::<PyInt>().is_ok() {
        let i: i64 = v
            .extract()
            .map_err(|_| raise(Kind::Config, format!("{at}: integer out of range")))?;
        return Ok(Some(i.into()));
    }
    if let Ok(f) = v.cast::<PyFloat>() {
        return Ok(Some(f.value().into()));
    }
    if let Ok(s) = v.cast::<PyString>() {
        return Ok(Some(s.extract::<String>()?.into()));
    }
    if let Ok(d) = v.cast::<PyDict>() {
        return Ok(Some(to_table(d, at)?.into()));
    }
    if v.cast::<PyList>().is_ok() || v.cast::<PyTuple>().is_ok() {
        let mut items = Vec::new();
        for (i, item) in v.try_iter()?.enumerate() {
            let item = item?;
            items
                .push(to_toml(&item, &format!("{at}[{i}]"))?.ok_or_else(|| {
                    raise(Kind::Config, format!("{at}[{i}]: None inside a list"))
                })?);
        }
        return Ok(Some(items.into()));
    }
    let ty = v.get_type().name()?;
    Err(raise(
        Kind::Config,
        format!("{at}: a {ty} has no TOML form (use dict, list, str, int, float or bool)"),
    ))
}

/// A dict as a TOML table.
fn to_table(d: &Bound<'_, PyDict>, at: &str) -> PyResult<toml::Table> {
    let mut t = toml::Table::new();
    for (k, item) in d.iter() {
        let k: String = k
            .extract()
            .map_err(|_| raise(Kind::Config, format!("{at}: keys must be strings")))?;
        if let Some(x) = to_toml(&item, &format!("{at}.{k}"))? {
            t.insert(k, x);
        }
    }
    Ok(t)
}
