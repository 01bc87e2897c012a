//! Minari datasets from the local store, read natively (no Python, no download).
//!
//! Layout (Minari's `HDF5Storage` and `storage/local.py`): the store is `$MINARI_DATASETS_PATH`
//! or `~/.minari/datasets`; dataset `ID` (possibly namespaced, `mujoco/hopper/medium-v0`)
//! lives in `<store>/<ID>/data/`, holding `metadata.json` (`total_episodes`, `data_format`,
//! `dataset_id`, …) and `main_data.hdf5` with one group `episode_{i}` per episode holding
//! `observations [T + 1, …]` (initial and final observation included), `actions [T, …]`,
//! `rewards [T]`, `terminations [T]`, `truncations [T]` (and `infos`, ignored).
//!
//! Only Box observation and action spaces are supported (datasets, not the groups Minari writes
//! for Dict/Tuple spaces), and only the `hdf5` data format (not `arrow`).

use super::util::{self, format_err};
use crate::transitions::{Episode, TransitionDataset};
use ipl_core::{IplError, Result};
use std::path::{Path, PathBuf};

/// The data file name inside a Minari dataset's `data/` folder.
pub const MINARI_DATA_FILE: &str = "main_data.hdf5";

/// The local Minari store: `$MINARI_DATASETS_PATH`, else `~/.minari/datasets` (`None` when
/// neither the variable nor a home directory is set).
pub fn minari_datasets_root() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("MINARI_DATASETS_PATH") {
        return Some(PathBuf::from(p));
    }
    std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".minari").join("datasets"))
}

/// Resolves a Minari dataset to its `main_data.hdf5`: `id_or_path` is that file, a `data/`
/// folder holding it, a dataset folder holding `data/`, or a dataset ID looked up in
/// [`minari_datasets_root`].
///
/// Errors: [`IplError::Format`] (field `-`) naming where it looked.
pub fn minari_data_file(id_or_path: impl AsRef<Path>) -> Result<PathBuf> {
    let p = id_or_path.as_ref();
    if p.is_file() {
        return Ok(p.to_path_buf());
    }
    if p.is_dir() {
        for candidate in [
            p.join(MINARI_DATA_FILE),
            p.join("data").join(MINARI_DATA_FILE),
        ] {
            if candidate.is_file() {
                return Ok(candidate);
            }
        }
        return Err(format_err(
            p,
            "-",
            format!("not a Minari dataset folder: expected `{MINARI_DATA_FILE}` or `data/{MINARI_DATA_FILE}` in it"),
        ));
    }
    let Some(root) = minari_datasets_root() else {
        return Err(format_err(
            p,
            "-",
            "not a file or folder, and no Minari store to look the ID up in (set \
             MINARI_DATASETS_PATH or HOME)",
        ));
    };
    let file = root.join(p).join("data").join(MINARI_DATA_FILE);
    if file.is_file() {
        Ok(file)
    } else {
        Err(format_err(
            p,
            "-",
            format!(
                "no such file or folder, and no Minari dataset with this ID in the store: \
                 expected {} (the store is $MINARI_DATASETS_PATH or ~/.minari/datasets)",
                file.display()
            ),
        ))
    }
}

/// A Minari dataset read into episodes.
#[derive(Debug, Clone, PartialEq)]
pub struct MinariDataset {
    /// The `main_data.hdf5` read.
    pub source: PathBuf,
    /// `dataset_id` from `metadata.json`, when present.
    pub dataset_id: Option<String>,
    /// Episodes `episode_0, episode_1, …`; `terminal` is the last step's `terminations`.
    pub episodes: Vec<Episode>,
    /// The last step's `truncations` of each episode.
    pub truncated: Vec<bool>,
}

impl MinariDataset {
    /// Total steps over all episodes.
    pub fn total_steps(&self) -> usize {
        self.episodes.iter().map(Episode::len).sum()
    }

    /// The transitions of all episodes with discount `γ·(1 − terminal)`; actions as stored.
    ///
    /// Errors: those of [`TransitionDataset::from_episodes`].
    pub fn transitions(&self, gamma: f32) -> Result<TransitionDataset> {
        TransitionDataset::from_episodes(&self.episodes, gamma)
    }
}

/// What `metadata.json` says, if it exists next to the data file.
fn read_metadata(data_file: &Path) -> Result<(Option<u64>, Option<String>)> {
    let Some(meta) = data_file.parent().map(|d| d.join("metadata.json")) else {
        return Ok((None, None));
    };
    if !meta.is_file() {
        return Ok((None, None));
    }
    let text = std::fs::read_to_string(&meta).map_err(|source| IplError::Io {
        path: meta.clone(),
        source,
    })?;
    let v: serde_json::Value = serde_json::from_str(&text)
        .map_err(|e| format_err(&meta, "-", format!("not valid JSON: {e}")))?;
    if let Some(fmt) = v.get("data_format").and_then(|f| f.as_str()) {
        if fmt != "hdf5" {
            return Err(format_err(
                &meta,
                "data_format",
                format!("`{fmt}`; only the `hdf5` Minari data format is supported"),
            ));
        }
    }
    let total = match v.get("total_episodes") {
        None => None,
        Some(t) => Some(t.as_u64().ok_or_else(|| {
            format_err(
                &meta,
                "total_episodes",
                format!("{t}; expected a non-negative integer"),
            )
        })?),
    };
    let id = v
        .get("dataset_id")
        .and_then(|s| s.as_str())
        .map(str::to_string);
    Ok((total, id))
}

/// Reads a Minari dataset (see [`minari_data_file`] for what `id_or_path` may be).
///
/// Episodes are `episode_0 .. episode_{total_episodes − 1}` (from `metadata.json`, else every
/// `episode_{i}` group in index order).
///
/// Errors: [`IplError::Format`] naming the file and the dataset path (`episode_3/observations`)
/// for a missing group or dataset, observations that are not `T + 1` rows, other arrays that
/// are not `T` rows, an empty episode, a non-finite value (row and column), a bad flag, a
/// termination before the last step, a Dict/Tuple space, widths that differ between episodes,
/// a non-`hdf5` data format, or no episode at all.
pub fn read_minari(id_or_path: impl AsRef<Path>) -> Result<MinariDataset> {
    let path = minari_data_file(id_or_path)?;
    let path = path.as_path();
    let (total, dataset_id) = read_metadata(path)?;
    let file = util::open(path)?;
    let mut found: Vec<u64> = util::members(&file, path, "")?
        .iter()
        .filter_map(|m| m.strip_prefix("episode_")?.parse().ok())
        .collect();
    found.sort_unstable();
    let ids: Vec<u64> = match total {
        Some(t) => {
            // Never drop episodes silently: the file must not hold more than metadata says.
            if let Some(extra) = found.iter().find(|&&i| i >= t) {
                return Err(format_err(
                    path,
                    &format!("episode_{extra}"),
                    format!(
                        "the file holds {} episode groups but metadata.json says                          total_episodes = {t}; expected episode_0 .. episode_{}",
                        found.len(),
                        t.saturating_sub(1)
                    ),
                ));
            }
            (0..t).collect()
        }
        None => found,
    };
    if ids.is_empty() {
        return Err(format_err(
            path,
            "-",
            "no episodes (total_episodes = 0 or no `episode_{i}` group); expected at least one",
        ));
    }
    let mut episodes: Vec<Episode> = Vec::with_capacity(ids.len());
    let mut truncated = Vec::with_capacity(ids.len());
    for i in ids {
        let name = format!("episode_{i}");
        let g = util::group(&file, path, "", &name)?;
        let field = |k: &str| util::join(&name, k);
        let get = |k: &str| util::dataset(&g, path, &name, k);
        let action = util::read_matrix(&get("actions")?, path, &field("actions"), true)?;
        let t = action.nrows();
        if t == 0 {
            return Err(format_err(
                path,
                &field("actions"),
                "empty episode (0 steps); expected at least one step",
            ));
        }
        let obs = util::read_matrix(&get("observations")?, path, &field("observations"), true)?;
        util::expect_rows(
            path,
            &field("observations"),
            obs.nrows(),
            t + 1,
            "T + 1: the initial and final observations are included",
        )?;
        let why = "one per step, as actions";
        let reward = util::read_vector(&get("rewards")?, path, &field("rewards"))?;
        util::expect_rows(path, &field("rewards"), reward.len(), t, why)?;
        let term = util::read_flags(&get("terminations")?, path, &field("terminations"))?;
        util::expect_rows(path, &field("terminations"), term.len(), t, why)?;
        let trunc = util::read_flags(&get("truncations")?, path, &field("truncations"))?;
        util::expect_rows(path, &field("truncations"), trunc.len(), t, why)?;
        if let Some(k) = term[..t - 1].iter().position(|&x| x) {
            return Err(format_err(
                path,
                &field("terminations"),
                format!("true at step {k} of {t}; an episode can only terminate at its last step"),
            ));
        }
        if let Some(first) = episodes.first() {
            if obs.ncols() != first.obs_dim() || action.ncols() != first.act_dim() {
                return Err(format_err(
                    path,
                    &name,
                    format!(
                        "obs/action widths {}/{}; expected {}/{} (as the first episode)",
                        obs.ncols(),
                        action.ncols(),
                        first.obs_dim(),
                        first.act_dim()
                    ),
                ));
            }
        }
        truncated.push(trunc[t - 1]);
        episodes.push(Episode {
            obs,
            action,
            reward,
            terminal: term[t - 1],
            success: false,
        });
    }
    Ok(MinariDataset {
        source: path.to_path_buf(),
        dataset_id,
        episodes,
        truncated,
    })
}
