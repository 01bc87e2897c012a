//! Human preference labels as the Preference Transformer (PT) and Uni-RLHF releases ship them,
//! and their join with the replay data into segment pairs (docs/algorithm.md §5.4).
//!
//! **Preference Transformer** (`human_label/<task>/`): three pickles, `indices_num{N}[_q{L}]`,
//! `indices_2_num{N}[_q{L}]` (numpy int32/int64 arrays of segment starts) and `label_human` (a
//! list of ints: 0 = segment 1 preferred, 1 = segment 2 preferred, −1 = equal).
//!
//! **Uni-RLHF** (`Clean-Offline-RLHF/crowdsource_human_labels/<env>_human_labels/`): three
//! pickles `indices_1_{S}.pkl`, `indices_2_{S}.pkl` and `human_label_{S}.pkl` with
//! `S = domain_{d}_env_{e}_num_{N}_len_{L}_{uuid}`, each a numpy integer array (labels in the
//! same {0, 1, −1} coding), written by that repository's `transform_*_human_labels_to_pkl.py`
//! and read by its `train_reward_model.py`, whose join is the same as PT's.
//!
//! Both address the `qlearning_dataset` view of the replay data (D4RL: timeout rows removed;
//! robomimic: last step of each demo removed), which the HDF5 readers provide.

use crate::preference::{LabelCounts, PreferenceDataset};
use ipl_core::{IplError, Result};
use ndarray::{s, Array1, Array3, ArrayView2};
use std::path::{Path, PathBuf};

/// PT's action clip before slicing segments (`clip_action = 0.999`; Uni-RLHF uses the same).
pub const PT_CLIP_ACTION: f32 = 0.999;

/// PT's default query (segment) length when the file names carry no `_q{L}`: 100 steps, the
/// length of every MuJoCo/antmaze PT segment and of IPL's materialised PT npz files.
pub const PT_DEFAULT_SEGMENT_LEN: usize = 100;

/// Which release a set of label files comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LabelLayout {
    /// Preference Transformer `human_label/` files.
    PreferenceTransformer,
    /// Uni-RLHF / Clean-Offline-RLHF `crowdsource_human_labels/` files.
    UniRlhf,
}

impl std::fmt::Display for LabelLayout {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            LabelLayout::PreferenceTransformer => "Preference Transformer human labels",
            LabelLayout::UniRlhf => "Uni-RLHF human labels",
        })
    }
}

/// The three files of one label set.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LabelFiles {
    /// Starts of the first segments.
    pub indices_1: PathBuf,
    /// Starts of the second segments.
    pub indices_2: PathBuf,
    /// The labels.
    pub labels: PathBuf,
}

/// One label set, read and checked: indices non-negative and as long as each other and at
/// least as long as the labels; labels in {−1, 0, 1}.
#[derive(Debug, Clone, PartialEq)]
pub struct HumanLabels {
    /// Which release.
    pub layout: LabelLayout,
    /// Where the arrays came from.
    pub files: LabelFiles,
    /// Segment-1 starts into the `qlearning_dataset` view.
    pub indices_1: Vec<usize>,
    /// Segment-2 starts.
    pub indices_2: Vec<usize>,
    /// Raw labels: 0 (segment 1 preferred), 1 (segment 2 preferred), −1 (equal).
    pub labels: Vec<i8>,
    /// `N` from the file names (`num{N}` / `num_{N}`).
    pub num: Option<usize>,
    /// `L` from the file names (`_q{L}` / `len_{L}`), if they carry it.
    pub segment_len: Option<usize>,
}

/// How to cut segment pairs from the replay data.
#[derive(Debug, Clone, PartialEq)]
pub struct JoinOptions {
    /// Segment length `L`; `None` takes it from the file names, else (PT only)
    /// [`PT_DEFAULT_SEGMENT_LEN`].
    pub segment_len: Option<usize>,
    /// How many queries to take, from the end of the labels (PT/Uni-RLHF
    /// `query_range = arange(len(labels) − num_query, len(labels))`); `None` takes all.
    pub num_query: Option<usize>,
    /// Actions are clipped to `±clip_action` before slicing.
    pub clip_action: f32,
}

impl Default for JoinOptions {
    fn default() -> Self {
        Self {
            segment_len: None,
            num_query: None,
            clip_action: PT_CLIP_ACTION,
        }
    }
}

fn format_err(path: &Path, field: impl Into<String>, reason: impl Into<String>) -> IplError {
    IplError::Format {
        path: path.to_path_buf(),
        field: field.into(),
        reason: reason.into(),
    }
}

fn file_name(p: &Path) -> String {
    p.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// Parses the `{N}[_q{L}]` tail of a PT indices file name.
fn parse_pt_tail(tail: &str) -> Option<(usize, Option<usize>)> {
    match tail.split_once("_q") {
        Some((n, l)) => Some((n.parse().ok()?, Some(l.parse().ok()?))),
        None => Some((tail.parse().ok()?, None)),
    }
}

/// Parses `N` and `L` from a Uni-RLHF suffix `domain_…_env_…_num_{N}_len_{L}_{uuid}`.
fn parse_uni_suffix(suffix: &str) -> (Option<usize>, Option<usize>) {
    let after = |key: &str| -> Option<usize> {
        let at = suffix.rfind(key)? + key.len();
        suffix[at..].split('_').next()?.parse().ok()
    };
    (after("_num_"), after("_len_"))
}

fn list_dir(dir: &Path) -> Result<Vec<String>> {
    let entries = std::fs::read_dir(dir).map_err(|source| IplError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let mut names = Vec::new();
    for e in entries {
        let e = e.map_err(|source| IplError::Io {
            path: dir.to_path_buf(),
            source,
        })?;
        if e.path().is_file() {
            names.push(e.file_name().to_string_lossy().into_owned());
        }
    }
    names.sort();
    Ok(names)
}

/// A label set located on disk, before its arrays are read.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LocatedLabels {
    /// Which release.
    pub layout: LabelLayout,
    /// The three files.
    pub files: LabelFiles,
    /// `N` from the names.
    pub num: Option<usize>,
    /// `L` from the names.
    pub segment_len: Option<usize>,
}

/// Finds a label set: `path` is a directory holding one set, or one of a set's files (which
/// picks the set when the directory holds several).
///
/// Errors: [`IplError::Io`] when the directory cannot be listed; [`IplError::Format`] (field
/// `-`) when no set is found, a set misses one of its three files, or the directory holds
/// several sets and `path` does not say which (the sets are listed).
pub fn locate_labels(path: impl AsRef<Path>) -> Result<LocatedLabels> {
    let path = path.as_ref();
    let (dir, chosen) = if path.is_dir() {
        (path.to_path_buf(), None)
    } else {
        let dir = path
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."))
            .to_path_buf();
        (dir, Some(file_name(path)))
    };
    let names = list_dir(&dir)?;

    let uni_suffix = |n: &str| -> Option<String> {
        let stem = n.strip_suffix(".pkl")?;
        stem.strip_prefix("human_label_")
            .or_else(|| stem.strip_prefix("indices_1_"))
            .or_else(|| stem.strip_prefix("indices_2_"))
            .map(str::to_string)
    };
    let pt_tail = |n: &str| -> Option<String> {
        n.strip_prefix("indices_2_num")
            .or_else(|| n.strip_prefix("indices_num"))
            .filter(|t| parse_pt_tail(t).is_some())
            .map(str::to_string)
    };
    let sets = |f: &dyn Fn(&str) -> Option<String>| -> Vec<String> {
        let mut v: Vec<String> = names.iter().filter_map(|n| f(n)).collect();
        v.sort();
        v.dedup();
        v
    };
    let (uni, pt) = (sets(&uni_suffix), sets(&pt_tail));
    let only = |kind: &str, sets: &[String]| -> Result<String> {
        match sets {
            [one] => Ok(one.clone()),
            many => Err(format_err(
                path,
                "-",
                format!(
                    "the folder holds several {kind} label sets {many:?}; pass one of a set's \
                     files to choose"
                ),
            )),
        }
    };

    enum Choice {
        Uni(String),
        Pt(String),
    }
    let choice = match chosen.as_deref() {
        Some(c) => {
            if let Some(s) = uni_suffix(c) {
                Choice::Uni(s)
            } else if let Some(t) = pt_tail(c) {
                Choice::Pt(t)
            } else if c == "label_human" && !pt.is_empty() {
                Choice::Pt(only("PT", &pt)?)
            } else {
                return Err(format_err(
                    path,
                    "-",
                    "not a preference label file; expected PT `indices_num{N}[_q{L}]`, \
                     `indices_2_num…`, `label_human` or Uni-RLHF `indices_1_….pkl`, \
                     `indices_2_….pkl`, `human_label_….pkl`",
                ));
            }
        }
        None => match (uni.is_empty(), pt.is_empty()) {
            (false, true) => Choice::Uni(only("Uni-RLHF", &uni)?),
            (true, false) => Choice::Pt(only("PT", &pt)?),
            (false, false) => {
                return Err(format_err(
                    path,
                    "-",
                    format!(
                        "the folder holds both PT {pt:?} and Uni-RLHF {uni:?} label files; pass \
                         one file to choose"
                    ),
                ))
            }
            (true, true) => {
                return Err(format_err(
                    path,
                    "-",
                    format!(
                        "no preference label files found; expected PT `indices_num{{N}}[_q{{L}}]`, \
                         `indices_2_num…`, `label_human` or Uni-RLHF `indices_1_….pkl`, \
                         `indices_2_….pkl`, `human_label_….pkl`; the folder holds {names:?}"
                    ),
                ))
            }
        },
    };
    let need = |name: String| -> Result<PathBuf> {
        let p = dir.join(&name);
        if p.is_file() {
            Ok(p)
        } else {
            Err(format_err(
                &p,
                "-",
                format!("missing label file `{name}`; the folder holds {names:?}"),
            ))
        }
    };
    Ok(match choice {
        Choice::Uni(suffix) => {
            let (num, segment_len) = parse_uni_suffix(&suffix);
            LocatedLabels {
                layout: LabelLayout::UniRlhf,
                files: LabelFiles {
                    indices_1: need(format!("indices_1_{suffix}.pkl"))?,
                    indices_2: need(format!("indices_2_{suffix}.pkl"))?,
                    labels: need(format!("human_label_{suffix}.pkl"))?,
                },
                num,
                segment_len,
            }
        }
        Choice::Pt(tail) => {
            let (num, segment_len) =
                parse_pt_tail(&tail).map_or((None, None), |(n, l)| (Some(n), l));
            LocatedLabels {
                layout: LabelLayout::PreferenceTransformer,
                files: LabelFiles {
                    indices_1: need(format!("indices_num{tail}"))?,
                    indices_2: need(format!("indices_2_num{tail}"))?,
                    labels: need("label_human".to_string())?,
                },
                num,
                segment_len,
            }
        }
    })
}

fn to_indices(path: &Path, values: Vec<i64>) -> Result<Vec<usize>> {
    values
        .into_iter()
        .enumerate()
        .map(|(i, v)| {
            usize::try_from(v).map_err(|_| {
                format_err(
                    path,
                    format!("entry {i}"),
                    format!("segment start {v}; expected a non-negative row index"),
                )
            })
        })
        .collect()
}

/// Reads and checks a label set located by [`locate_labels`] (no Python involved: see
/// [`crate::pickle`]).
///
/// Errors: those of [`locate_labels`] and [`crate::pickle::read_int_pickle`];
/// [`IplError::Format`] naming the file and the entry for a negative index, a label outside
/// {−1, 0, 1}, index files of different lengths, or index files shorter than the labels (query
/// `i` uses `indices[i]`).
pub fn read_human_labels(path: impl AsRef<Path>) -> Result<HumanLabels> {
    let located = locate_labels(path)?;
    let LocatedLabels {
        layout,
        files,
        num,
        segment_len,
    } = located;
    let indices_1 = to_indices(
        &files.indices_1,
        crate::pickle::read_int_pickle(&files.indices_1)?,
    )?;
    let indices_2 = to_indices(
        &files.indices_2,
        crate::pickle::read_int_pickle(&files.indices_2)?,
    )?;
    let raw = crate::pickle::read_int_pickle(&files.labels)?;
    let labels = raw
        .iter()
        .enumerate()
        .map(|(i, &v)| match v {
            -1..=1 => Ok(v as i8),
            _ => Err(format_err(
                &files.labels,
                format!("entry {i}"),
                format!("label {v}; expected 0 (segment 1 preferred), 1 (segment 2) or −1 (equal)"),
            )),
        })
        .collect::<Result<Vec<i8>>>()?;
    if labels.is_empty() {
        return Err(format_err(
            &files.labels,
            "-",
            "empty label list; expected at least one label",
        ));
    }
    if indices_1.len() != indices_2.len() {
        return Err(format_err(
            &files.indices_2,
            "-",
            format!(
                "{} segment starts; expected {} (as many as {})",
                indices_2.len(),
                indices_1.len(),
                file_name(&files.indices_1)
            ),
        ));
    }
    if indices_1.len() < labels.len() {
        return Err(format_err(
            &files.indices_1,
            "-",
            format!(
                "{} segment starts; expected at least {} (one per label in {}; query i uses \
                 indices[i])",
                indices_1.len(),
                labels.len(),
                file_name(&files.labels)
            ),
        ));
    }
    Ok(HumanLabels {
        layout,
        files,
        indices_1,
        indices_2,
        labels,
        num,
        segment_len,
    })
}

impl HumanLabels {
    /// Number of labels.
    pub fn len(&self) -> usize {
        self.labels.len()
    }

    /// Always false: a checked set holds at least one label.
    pub fn is_empty(&self) -> bool {
        self.labels.is_empty()
    }

    /// Counts in the library's soft-label terms: `zero` = label 0, `one` = label 1, `half` =
    /// label −1 (equal).
    pub fn counts(&self) -> LabelCounts {
        let mut c = LabelCounts::default();
        for &y in &self.labels {
            match y {
                0 => c.zero += 1,
                1 => c.one += 1,
                _ => c.half += 1,
            }
        }
        c
    }

    /// The segment length a join would use with `opts` (explicit, else from the names, else
    /// the PT default).
    ///
    /// Errors: [`IplError::InvalidConfig`] on `segment_len` when a Uni-RLHF set's names carry
    /// no length and none is given, or the length is below 2.
    pub fn resolved_segment_len(&self, opts: &JoinOptions) -> Result<usize> {
        let l = match (opts.segment_len, self.segment_len, self.layout) {
            (Some(l), _, _) | (None, Some(l), _) => l,
            (None, None, LabelLayout::PreferenceTransformer) => PT_DEFAULT_SEGMENT_LEN,
            (None, None, LabelLayout::UniRlhf) => {
                return Err(IplError::config(
                    "segment_len",
                    "the Uni-RLHF file names carry no `len_{L}`; give the segment length",
                ))
            }
        };
        if l < 2 {
            return Err(IplError::config(
                "segment_len",
                format!("must be at least 2 (a segment needs one transition), got {l}"),
            ));
        }
        Ok(l)
    }

    /// Cuts the labelled segment pairs out of the `qlearning_dataset` view (`obs`, `actions`,
    /// row-aligned; `data_path` names it in errors), exactly as PT's
    /// `load_queries_with_indices` does: queries `len − num_query .. len`, segment `i` covers
    /// rows `indices[i] .. indices[i] + L`, actions clipped to `±clip_action`, labels −1 → 0.5,
    /// 0 → 0, 1 → 1 (`label = P(segment 2 preferred)`).
    ///
    /// Errors: [`IplError::InvalidConfig`] for `num_query` outside `1..=len`, a bad segment
    /// length (see [`Self::resolved_segment_len`]) or `clip_action` not in `(0, 1]`;
    /// [`IplError::Shape`] when `obs` and `actions` have different row counts;
    /// [`IplError::Format`] naming the indices file and the entry whose segment runs past the
    /// end of the view (with the valid start range). Nothing is truncated or padded.
    pub fn join(
        &self,
        obs: ArrayView2<f32>,
        actions: ArrayView2<f32>,
        data_path: &Path,
        opts: &JoinOptions,
    ) -> Result<PreferenceDataset> {
        let l = self.resolved_segment_len(opts)?;
        let m = self.labels.len();
        let num_query = opts.num_query.unwrap_or(m);
        if num_query == 0 || num_query > m {
            return Err(IplError::config(
                "num_query",
                format!("must be in 1..={m} (the number of labels), got {num_query}"),
            ));
        }
        if !(opts.clip_action > 0.0 && opts.clip_action <= 1.0) {
            return Err(IplError::config(
                "clip_action",
                format!("must be in (0, 1], got {}", opts.clip_action),
            ));
        }
        let n = obs.nrows();
        if actions.nrows() != n {
            return Err(IplError::shape(
                format!("qlearning view of {} actions", data_path.display()),
                format!("{n} rows (as observations)"),
                actions.shape(),
            ));
        }
        let first = m - num_query;
        for (file, idx) in [
            (&self.files.indices_1, &self.indices_1),
            (&self.files.indices_2, &self.indices_2),
        ] {
            for (i, &start) in idx.iter().enumerate().take(m).skip(first) {
                if start.checked_add(l).is_none_or(|end| end > n) {
                    let valid = if n >= l {
                        format!("a start in 0..={}", n - l)
                    } else {
                        format!("at least {l} rows in the view")
                    };
                    return Err(format_err(
                        file,
                        format!("entry {i}"),
                        format!(
                            "segment [{start}, {}) runs past the end of the {n}-row \
                             qlearning_dataset view of {}; expected {valid}",
                            start.saturating_add(l),
                            data_path.display()
                        ),
                    ));
                }
            }
        }
        let (o, a) = (obs.ncols(), actions.ncols());
        let clip = opts.clip_action;
        let mut obs_1 = Array3::zeros((num_query, l, o));
        let mut obs_2 = Array3::zeros((num_query, l, o));
        let mut act_1 = Array3::zeros((num_query, l, a));
        let mut act_2 = Array3::zeros((num_query, l, a));
        let mut label = Array1::zeros(num_query);
        for q in 0..num_query {
            let i = first + q;
            let (s1, s2) = (self.indices_1[i], self.indices_2[i]);
            for (segments, rows, start) in [
                (&mut obs_1, obs, s1),
                (&mut obs_2, obs, s2),
                (&mut act_1, actions, s1),
                (&mut act_2, actions, s2),
            ] {
                segments
                    .slice_mut(s![q, .., ..])
                    .assign(&rows.slice(s![start..start + l, ..]));
            }
            label[q] = match self.labels[i] {
                0 => 0.0,
                1 => 1.0,
                _ => 0.5,
            };
        }
        for arr in [&mut act_1, &mut act_2] {
            arr.mapv_inplace(|v| v.clamp(-clip, clip));
        }
        PreferenceDataset::new(obs_1, act_1, obs_2, act_2, label)
    }
}
