//! Format detection, inspection and conversion behind `ipl data inspect` and
//! `ipl data convert` (the binary only parses arguments and prints).
//!
//! Formats: D4RL HDF5, robomimic HDF5, Minari datasets (HDF5 formats need the `hdf5` feature),
//! Preference Transformer and Uni-RLHF label sets, and the project's own `.npz` files
//! (preference pairs and transitions).

use crate::labels::{locate_labels, read_human_labels, JoinOptions, LabelLayout};
use crate::npz::{
    npz_keys, read_preferences_npz, read_transitions_npz, write_preferences_npz,
    write_transitions_npz, PREFERENCE_KEYS, TRANSITION_KEYS,
};
use crate::preference::PreferenceDataset;
use crate::transitions::TransitionDataset;
use ipl_core::{IplError, Result};
use std::fmt;
use std::io::Read;
use std::path::{Path, PathBuf};

/// A data format this crate reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DataFormat {
    /// D4RL flat HDF5 (`observations`, `actions`, `rewards`, `terminals`, `timeouts`).
    D4rl,
    /// robomimic HDF5 (`data/demo_i/…`).
    Robomimic,
    /// A Minari dataset (folder, `main_data.hdf5` or ID in the local store).
    Minari,
    /// An HDF5 file whose layout could not be determined (or a build without `hdf5`).
    OtherHdf5,
    /// A Preference Transformer label set.
    PtLabels,
    /// A Uni-RLHF label set.
    UniRlhfLabels,
    /// A single pickle of integers that is not part of a recognised label set.
    IntPickle,
    /// The project's preference `.npz` ([`PREFERENCE_KEYS`]).
    PreferenceNpz,
    /// The project's transition `.npz` ([`TRANSITION_KEYS`]).
    TransitionNpz,
}

impl fmt::Display for DataFormat {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            DataFormat::D4rl => "D4RL HDF5",
            DataFormat::Robomimic => "robomimic HDF5",
            DataFormat::Minari => "Minari dataset (HDF5)",
            DataFormat::OtherHdf5 => "HDF5 (unrecognised layout)",
            DataFormat::PtLabels => "Preference Transformer human labels (pickles)",
            DataFormat::UniRlhfLabels => "Uni-RLHF human labels (pickles)",
            DataFormat::IntPickle => "pickle of integers",
            DataFormat::PreferenceNpz => "ipl preference npz",
            DataFormat::TransitionNpz => "ipl transition npz",
        })
    }
}

/// True when the file at `path` starts with `magic`.
pub(crate) fn starts_with(path: &Path, magic: &[u8]) -> bool {
    let mut buf = vec![0u8; magic.len()];
    std::fs::File::open(path)
        .and_then(|mut f| f.read_exact(&mut buf))
        .is_ok()
        && buf == magic
}

const HDF5_MAGIC: [u8; 8] = [0x89, b'H', b'D', b'F', b'\r', b'\n', 0x1a, b'\n'];
const ZIP_MAGIC: [u8; 4] = [b'P', b'K', 3, 4];

#[cfg(not(feature = "hdf5"))]
fn no_hdf5(path: &Path) -> IplError {
    IplError::Format {
        path: path.to_path_buf(),
        field: "-".into(),
        reason: "an HDF5 file, but this build has no HDF5 support; rebuild with the `hdf5` \
                 feature (`cargo build --features hdf5`, needs CMake ≥ 3.26)"
            .into(),
    }
}

fn format_err(path: &Path, field: &str, reason: impl Into<String>) -> IplError {
    IplError::Format {
        path: path.to_path_buf(),
        field: field.to_string(),
        reason: reason.into(),
    }
}

#[cfg(feature = "hdf5")]
fn detect_hdf5(path: &Path) -> Result<DataFormat> {
    let file = crate::h5::util::open(path)?;
    let has = |name: &str| file.link_exists(name);
    Ok(if has("data") && !has("observations") {
        DataFormat::Robomimic
    } else if has("observations") && has("actions") {
        DataFormat::D4rl
    } else if has("episode_0") || path.file_name().is_some_and(|n| n == "main_data.hdf5") {
        DataFormat::Minari
    } else {
        DataFormat::OtherHdf5
    })
}

#[cfg(not(feature = "hdf5"))]
fn detect_hdf5(_path: &Path) -> Result<DataFormat> {
    Ok(DataFormat::OtherHdf5)
}

/// Detects the format of a file, folder or Minari dataset ID.
///
/// Errors: [`IplError::Format`] (field `-`) when nothing recognisable is found, naming what was
/// looked at; [`IplError::Io`] when the path cannot be read.
pub fn detect_format(path: impl AsRef<Path>) -> Result<DataFormat> {
    let path = path.as_ref();
    if path.is_dir() {
        if path.join("main_data.hdf5").is_file() || path.join("data/main_data.hdf5").is_file() {
            return Ok(DataFormat::Minari);
        }
        return match locate_labels(path) {
            Ok(l) => Ok(match l.layout {
                LabelLayout::PreferenceTransformer => DataFormat::PtLabels,
                LabelLayout::UniRlhf => DataFormat::UniRlhfLabels,
            }),
            Err(e) => Err(format_err(
                path,
                "-",
                format!("neither a Minari dataset folder nor a label folder: {e}"),
            )),
        };
    }
    if let Err(e) = std::fs::metadata(path) {
        let io = |source| IplError::Io {
            path: path.to_path_buf(),
            source,
        };
        let not_found = |what: String| io(std::io::Error::new(std::io::ErrorKind::NotFound, what));
        if e.kind() != std::io::ErrorKind::NotFound {
            // a symbolic link that loops (ELOOP: "Too many levels of symbolic links"), a
            // folder on the way that may not be read, …: the system's own words say which
            return Err(io(e));
        }
        if let Ok(target) = std::fs::read_link(path) {
            return Err(not_found(format!(
                "a symbolic link to {}, which does not exist",
                target.display()
            )));
        }
        #[cfg(feature = "hdf5")]
        if crate::h5::minari::minari_data_file(path).is_ok() {
            return Ok(DataFormat::Minari);
        }
        return Err(not_found(
            "no such file, folder or Minari dataset ID".to_string(),
        ));
    }
    if starts_with(path, &HDF5_MAGIC) {
        return detect_hdf5(path);
    }
    if starts_with(path, &ZIP_MAGIC) {
        let keys = npz_keys(path)?;
        let has_all = |want: &[&str]| want.iter().all(|k| keys.iter().any(|n| n == k));
        return if has_all(&PREFERENCE_KEYS) {
            Ok(DataFormat::PreferenceNpz)
        } else if has_all(&TRANSITION_KEYS) {
            Ok(DataFormat::TransitionNpz)
        } else {
            Err(format_err(
                path,
                "-",
                format!(
                    "an npz holding {keys:?}; expected the preference keys {PREFERENCE_KEYS:?} \
                     or the transition keys {TRANSITION_KEYS:?}"
                ),
            ))
        };
    }
    if starts_with(path, &[0x80]) {
        return Ok(match locate_labels(path).map(|l| l.layout) {
            Ok(LabelLayout::PreferenceTransformer) => DataFormat::PtLabels,
            Ok(LabelLayout::UniRlhf) => DataFormat::UniRlhfLabels,
            Err(_) => DataFormat::IntPickle,
        });
    }
    Err(format_err(
        path,
        "-",
        "unrecognised file: not HDF5, npz (zip) or a pickle",
    ))
}

/// What `ipl data inspect` prints: the format and `(name, value)` lines.
#[derive(Debug, Clone, PartialEq)]
pub struct Inspection {
    /// What was inspected.
    pub path: PathBuf,
    /// The detected format.
    pub format: DataFormat,
    /// Facts, in print order.
    pub lines: Vec<(String, String)>,
}

impl fmt::Display for Inspection {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "{}", self.path.display())?;
        writeln!(f, "  {:<22} {}", "format", self.format)?;
        for (k, v) in &self.lines {
            writeln!(f, "  {k:<22} {v}")?;
        }
        Ok(())
    }
}

fn counts_line(c: crate::LabelCounts) -> String {
    let mut s = format!("0: {}, 0.5: {}, 1: {}", c.zero, c.half, c.one);
    if c.other > 0 {
        s.push_str(&format!(", other: {}", c.other));
    }
    s
}

fn range_line(r: Option<(f64, f64)>) -> String {
    r.map_or("-".into(), |(lo, hi)| format!("{lo:.3} .. {hi:.3}"))
}

fn episode_returns(t: &TransitionDataset) -> (usize, Option<(f64, f64)>) {
    // An episode ends where the discount is 0 or s' is not the next row's s.
    let (mut eps, mut ret, mut lo, mut hi) = (0usize, 0.0f64, f64::INFINITY, f64::NEG_INFINITY);
    let n = t.len();
    for i in 0..n {
        ret += f64::from(t.reward()[i]);
        if t.discount()[i] == 0.0 || i + 1 == n || t.next_obs().row(i) != t.obs().row(i + 1) {
            eps += 1;
            lo = lo.min(ret);
            hi = hi.max(ret);
            ret = 0.0;
        }
    }
    (eps, (eps > 0).then_some((lo, hi)))
}

/// Transition facts; episodes are counted where the discount is 0 or `s'` is not the next
/// row's `s` (a robomimic demo with a mid-demo `done` counts twice).
fn transition_lines(t: &TransitionDataset, lines: &mut Vec<(String, String)>) {
    let (eps, range) = episode_returns(t);
    lines.push(("transitions".into(), t.len().to_string()));
    lines.push((
        "obs_dim / act_dim".into(),
        format!("{} / {}", t.obs_dim(), t.act_dim()),
    ));
    lines.push(("episodes (by discount)".into(), eps.to_string()));
    lines.push(("return range".into(), range_line(range)));
    let terminal = t.discount().iter().filter(|&&d| d == 0.0).count();
    lines.push(("terminal transitions".into(), terminal.to_string()));
}

fn preference_lines(p: &PreferenceDataset, lines: &mut Vec<(String, String)>) {
    lines.push(("pairs".into(), p.len().to_string()));
    lines.push(("segment length".into(), p.segment_len().to_string()));
    lines.push((
        "obs_dim / act_dim".into(),
        format!("{} / {}", p.obs_dim(), p.act_dim()),
    ));
    lines.push(("label counts".into(), counts_line(p.label_counts())));
}

/// Reads enough of `path` to describe it: format, sizes, label counts, episode count, return
/// range. D4RL files are summarised without loading their observations.
///
/// Errors: those of [`detect_format`] and of the format's reader.
pub fn inspect(path: impl AsRef<Path>) -> Result<Inspection> {
    inspect_with(path, &ConvertOptions::default())
}

/// [`inspect`] with the settings a conversion would use (robomimic `obs_keys`, `gamma`).
///
/// Errors: as [`inspect`].
pub fn inspect_with(path: impl AsRef<Path>, opts: &ConvertOptions) -> Result<Inspection> {
    let path = path.as_ref();
    let format = detect_format(path)?;
    let mut lines = Vec::new();
    match format {
        DataFormat::PreferenceNpz => preference_lines(&read_preferences_npz(path)?, &mut lines),
        DataFormat::TransitionNpz => transition_lines(&read_transitions_npz(path)?, &mut lines),
        DataFormat::PtLabels | DataFormat::UniRlhfLabels => {
            let l = read_human_labels(path)?;
            let name = |p: &Path| {
                p.file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_default()
            };
            lines.push((
                "files".into(),
                format!(
                    "{}, {}, {}",
                    name(&l.files.indices_1),
                    name(&l.files.indices_2),
                    name(&l.files.labels)
                ),
            ));
            lines.push(("labels".into(), l.len().to_string()));
            lines.push(("indices per file".into(), l.indices_1.len().to_string()));
            lines.push((
                "segment length".into(),
                l.segment_len
                    .map_or("not in the names (PT default 100)".into(), |s| {
                        s.to_string()
                    }),
            ));
            let c = l.counts();
            lines.push((
                "label counts".into(),
                format!("0: {}, 1: {}, −1 (equal): {}", c.zero, c.one, c.half),
            ));
            let max = l.indices_1.iter().chain(&l.indices_2).max().copied();
            lines.push((
                "largest start index".into(),
                max.map_or("-".into(), |m| m.to_string()),
            ));
        }
        DataFormat::IntPickle => {
            let v = crate::pickle::read_int_pickle(path)?;
            lines.push(("values".into(), v.len().to_string()));
            let (lo, hi) = (v.iter().min(), v.iter().max());
            if let (Some(lo), Some(hi)) = (lo, hi) {
                lines.push(("range".into(), format!("{lo} .. {hi}")));
            }
        }
        DataFormat::OtherHdf5 => {
            #[cfg(not(feature = "hdf5"))]
            return Err(no_hdf5(path));
            #[cfg(feature = "hdf5")]
            {
                let file = crate::h5::util::open(path)?;
                let members = crate::h5::util::members(&file, path, "")?;
                lines.push(("top-level members".into(), format!("{members:?}")));
            }
        }
        DataFormat::D4rl | DataFormat::Robomimic | DataFormat::Minari => {
            inspect_hdf5(path, format, opts, &mut lines)?;
        }
    }
    Ok(Inspection {
        path: path.to_path_buf(),
        format,
        lines,
    })
}

#[cfg(not(feature = "hdf5"))]
fn inspect_hdf5(
    path: &Path,
    _: DataFormat,
    _: &ConvertOptions,
    _: &mut Vec<(String, String)>,
) -> Result<()> {
    Err(no_hdf5(path))
}

#[cfg(feature = "hdf5")]
fn inspect_hdf5(
    path: &Path,
    format: DataFormat,
    opts: &ConvertOptions,
    lines: &mut Vec<(String, String)>,
) -> Result<()> {
    use crate::h5::{d4rl, minari, robomimic};
    match format {
        DataFormat::D4rl => {
            let s = d4rl::summarize_d4rl(path)?;
            lines.push(("rows".into(), s.rows.to_string()));
            lines.push((
                "obs_dim / act_dim".into(),
                format!("{} / {}", s.obs_dim, s.act_dim),
            ));
            lines.push((
                "next_observations".into(),
                if s.has_next_observations { "yes" } else { "no" }.into(),
            ));
            let terminal = s.split.ends.iter().filter(|e| e.terminal).count();
            lines.push((
                "episodes".into(),
                format!(
                    "{} ({terminal} terminal, {} timeout)",
                    s.split.episodes(),
                    s.split.episodes() - terminal
                ),
            ));
            lines.push((
                "trailing rows dropped".into(),
                s.split.dropped_rows().to_string(),
            ));
            lines.push(("return range".into(), range_line(s.return_range)));
            lines.push(("qlearning view rows".into(), s.qlearning_rows.to_string()));
            if !s.other_members.is_empty() {
                lines.push(("ignored members".into(), format!("{:?}", s.other_members)));
            }
        }
        DataFormat::Robomimic => {
            let s = robomimic::summarize_robomimic(path)?;
            let lens: Vec<usize> = s.demos.iter().map(|d| d.1).collect();
            lines.push(("demos".into(), s.demos.len().to_string()));
            lines.push((
                "demo lengths".into(),
                format!(
                    "{} .. {} ({} steps)",
                    lens.iter().min().unwrap_or(&0),
                    lens.iter().max().unwrap_or(&0),
                    lens.iter().sum::<usize>()
                ),
            ));
            let keys: Vec<String> = s.obs_keys.iter().map(|(k, w)| format!("{k}:{w}")).collect();
            lines.push(("obs keys (first demo)".into(), keys.join(", ")));
            if !s.masks.is_empty() {
                lines.push(("masks (ignored)".into(), s.masks.join(", ")));
            }
            let ropts = robomimic_options(opts);
            match robomimic::read_robomimic(path, &ropts) {
                Ok(v) => {
                    lines.push(("obs keys used".into(), ropts.obs_keys.join(", ")));
                    transition_lines(&v.transitions, lines);
                }
                Err(e) => lines.push((
                    "episode view".into(),
                    format!("not built with keys {:?}: {e}", ropts.obs_keys),
                )),
            }
        }
        DataFormat::Minari => {
            let m = minari::read_minari(path)?;
            if let Some(id) = &m.dataset_id {
                lines.push(("dataset_id".into(), id.clone()));
            }
            lines.push(("source".into(), m.source.display().to_string()));
            lines.push(("episodes".into(), m.episodes.len().to_string()));
            let terminal = m.episodes.iter().filter(|e| e.terminal).count();
            let truncated = m.truncated.iter().filter(|&&t| t).count();
            lines.push((
                "ends".into(),
                format!("{terminal} terminated, {truncated} truncated"),
            ));
            lines.push(("steps".into(), m.total_steps().to_string()));
            let e0 = &m.episodes[0];
            lines.push((
                "obs_dim / act_dim".into(),
                format!("{} / {}", e0.obs_dim(), e0.act_dim()),
            ));
            let rets: Vec<f64> = m
                .episodes
                .iter()
                .map(|e| e.reward.iter().map(|&r| f64::from(r)).sum())
                .collect();
            let lo = rets.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = rets.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            lines.push(("return range".into(), range_line(Some((lo, hi)))));
        }
        _ => unreachable!("inspect_hdf5 is called for HDF5 formats only"),
    }
    Ok(())
}

/// Settings of [`convert`].
#[derive(Debug, Clone, PartialEq)]
pub struct ConvertOptions {
    /// Discount γ for the transition views.
    pub gamma: f32,
    /// D4RL: scale rewards by `1000 / (max − min episode return)`.
    pub normalize_reward: bool,
    /// For label sets: the replay file (D4RL or robomimic HDF5) the indices address.
    pub replay: Option<PathBuf>,
    /// For label sets: how to cut the segments.
    pub join: JoinOptions,
    /// robomimic: observation keys to concatenate, in order (`None`: the docs/algorithm.md §5.3
    /// order, `ROBOMIMIC_OBS_KEYS` of the `hdf5` feature).
    pub obs_keys: Option<Vec<String>>,
}

impl Default for ConvertOptions {
    fn default() -> Self {
        Self {
            gamma: 0.99,
            normalize_reward: false,
            replay: None,
            join: JoinOptions::default(),
            obs_keys: None,
        }
    }
}

/// What an input turns into.
enum Loaded {
    Preferences(PreferenceDataset),
    Transitions(TransitionDataset),
    #[cfg(feature = "hdf5")]
    D4rl(crate::h5::d4rl::D4rlArrays),
}

#[cfg(feature = "hdf5")]
fn robomimic_options(opts: &ConvertOptions) -> crate::h5::robomimic::RobomimicOptions {
    let mut r = crate::h5::robomimic::RobomimicOptions {
        gamma: opts.gamma,
        ..Default::default()
    };
    if let Some(keys) = &opts.obs_keys {
        r.obs_keys = keys.clone();
    }
    r
}

#[cfg(feature = "hdf5")]
fn load_hdf5(
    input: &Path,
    format: DataFormat,
    to_hdf5: bool,
    opts: &ConvertOptions,
) -> Result<Loaded> {
    use crate::h5::{d4rl, minari, robomimic};
    let ropts = robomimic_options(opts);
    Ok(match (format, to_hdf5) {
        (DataFormat::D4rl, true) => Loaded::D4rl(d4rl::D4rlArrays::read(input)?),
        (DataFormat::D4rl, false) => {
            let o = d4rl::D4rlOptions {
                gamma: opts.gamma,
                normalize_reward: opts.normalize_reward,
            };
            Loaded::Transitions(d4rl::read_d4rl_episodes(input, &o)?.transitions)
        }
        (DataFormat::Robomimic, true) => {
            let demos = robomimic::read_robomimic_demos(input, &ropts)?;
            let eps: Vec<_> = demos
                .iter()
                .map(robomimic::RobomimicDemo::to_episode)
                .collect();
            Loaded::D4rl(d4rl::D4rlArrays::from_episodes(&eps)?)
        }
        (DataFormat::Robomimic, false) => {
            Loaded::Transitions(robomimic::read_robomimic(input, &ropts)?.transitions)
        }
        (DataFormat::Minari, true) => Loaded::D4rl(d4rl::D4rlArrays::from_episodes(
            &minari::read_minari(input)?.episodes,
        )?),
        (DataFormat::Minari, false) => {
            Loaded::Transitions(minari::read_minari(input)?.transitions(opts.gamma)?)
        }
        _ => unreachable!("load_hdf5 is called for HDF5 formats only"),
    })
}

#[cfg(not(feature = "hdf5"))]
fn load_hdf5(input: &Path, _: DataFormat, _: bool, _: &ConvertOptions) -> Result<Loaded> {
    Err(no_hdf5(input))
}

#[cfg(feature = "hdf5")]
fn join_labels(input: &Path, replay: &Path, opts: &ConvertOptions) -> Result<PreferenceDataset> {
    use crate::h5::{d4rl, robomimic};
    let labels = read_human_labels(input)?;
    let view = match detect_format(replay)? {
        DataFormat::D4rl => d4rl::read_d4rl_qlearning(replay)?,
        DataFormat::Robomimic => {
            robomimic::read_robomimic_qlearning(replay, &robomimic_options(opts))?
        }
        other => {
            return Err(format_err(
                replay,
                "-",
                format!("{other}; the label indices address a D4RL or robomimic HDF5 file"),
            ))
        }
    };
    view.join(&labels, &opts.join)
}

#[cfg(not(feature = "hdf5"))]
fn join_labels(_input: &Path, replay: &Path, _opts: &ConvertOptions) -> Result<PreferenceDataset> {
    Err(no_hdf5(replay))
}

/// Converts `input` into `output`, whose extension picks the format: `.npz` → the project's
/// preference npz (from a preference npz or a label set joined with `opts.replay`) or
/// transition npz (from D4RL, robomimic, Minari or a transition npz); `.hdf5`/`.h5` → the
/// D4RL layout (from D4RL, robomimic, Minari or a transition npz). Returns a one-line summary.
///
/// Errors: [`IplError::InvalidConfig`] for an output extension or a pairing that does not
/// exist (e.g. preferences → HDF5, a label set without `replay`); the readers' and writers'
/// errors otherwise.
pub fn convert(
    input: impl AsRef<Path>,
    output: impl AsRef<Path>,
    opts: &ConvertOptions,
) -> Result<String> {
    let (input, output) = (input.as_ref(), output.as_ref());
    let ext = output
        .extension()
        .map(|e| e.to_string_lossy().to_lowercase())
        .unwrap_or_default();
    let to_hdf5 = match ext.as_str() {
        "npz" => false,
        "hdf5" | "h5" => true,
        other => {
            return Err(IplError::config(
                "output",
                format!(
                "extension `.{other}`; expected `.npz` (ipl format) or `.hdf5`/`.h5` (D4RL layout)"
            ),
            ))
        }
    };
    let format = detect_format(input)?;
    let loaded = match format {
        DataFormat::PreferenceNpz => Loaded::Preferences(read_preferences_npz(input)?),
        DataFormat::TransitionNpz => Loaded::Transitions(read_transitions_npz(input)?),
        DataFormat::PtLabels | DataFormat::UniRlhfLabels => {
            let Some(replay) = &opts.replay else {
                return Err(IplError::config(
                    "replay",
                    "a label set holds only indices: give the D4RL/robomimic file they address",
                ));
            };
            Loaded::Preferences(join_labels(input, replay, opts)?)
        }
        DataFormat::D4rl | DataFormat::Robomimic | DataFormat::Minari => {
            load_hdf5(input, format, to_hdf5, opts)?
        }
        DataFormat::IntPickle | DataFormat::OtherHdf5 => {
            return Err(format_err(
                input,
                "-",
                format!("{format}: nothing to convert"),
            ))
        }
    };
    match (loaded, to_hdf5) {
        (Loaded::Preferences(p), false) => {
            write_preferences_npz(output, &p)?;
            Ok(format!(
                "{format} → ipl preference npz: {} pairs of {} steps ({})",
                p.len(),
                p.segment_len(),
                counts_line(p.label_counts())
            ))
        }
        (Loaded::Preferences(_), true) => Err(IplError::config(
            "output",
            "preference pairs have no HDF5 layout; write `.npz`",
        )),
        (Loaded::Transitions(t), false) => {
            write_transitions_npz(output, &t)?;
            Ok(format!(
                "{format} → ipl transition npz: {} transitions",
                t.len()
            ))
        }
        #[cfg(feature = "hdf5")]
        (Loaded::Transitions(t), true) => {
            let d = crate::h5::d4rl::D4rlArrays::from_transitions(&t);
            d.write(output)?;
            Ok(format!("{format} → D4RL HDF5: {} rows", d.len()))
        }
        #[cfg(not(feature = "hdf5"))]
        (Loaded::Transitions(_), true) => Err(no_hdf5(output)),
        #[cfg(feature = "hdf5")]
        (Loaded::D4rl(d), _) => {
            d.write(output)?;
            Ok(format!(
                "{format} → D4RL HDF5: {} rows, {} episodes",
                d.len(),
                d.split().episodes()
            ))
        }
    }
}
