//! D4RL HDF5 files: flat `observations [N, o]`, `actions [N, a]`, `rewards [N]`,
//! `terminals [N]`, `timeouts [N]`, optionally `next_observations [N, o]`; `infos/*`,
//! `metadata/*` and any other member are ignored.
//!
//! Two views (docs/algorithm.md §5.4, §5.3):
//! * the **episode view** of the reference `D4RLDataset`: episodes end at `terminals` or
//!   `timeouts`; every row of a complete episode is a transition with discount
//!   `γ·(1 − terminal)`; the final next observation of an episode is `next_observations[i]`
//!   when the file has it, otherwise the observation repeated; actions are clipped to
//!   `±(1 − 1e-5)`; rewards optionally scaled by `1000 / (max − min episode return)` (IQL);
//!   a trailing episode with neither flag is dropped (and reported, never silently);
//! * the **`qlearning_dataset` view** of `d4rl.qlearning_dataset(env)` (terminate_on_end =
//!   False), which PT/Uni-RLHF indices address: rows `0 .. N − 1` without the rows whose
//!   `timeouts` is set, `next_observations[k] = observations[raw i + 1]`.

use super::util::{self, format_err, CHUNK_ROWS};
use crate::preference::ACTION_CLIP;
use crate::qlearning::QLearningView;
use crate::transitions::{Episode, TransitionDataset};
use hdf5::{Dataset, File};
use ipl_core::batch::check_finite;
use ipl_core::{IplError, Result};
use ndarray::{s, Array1, Array2, Axis};
use std::path::{Path, PathBuf};

/// The datasets a D4RL file must hold.
pub const D4RL_KEYS: [&str; 5] = [
    "observations",
    "actions",
    "rewards",
    "terminals",
    "timeouts",
];

/// Settings of the episode view.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct D4rlOptions {
    /// Discount γ in `[0, 1]`; a transition's discount is `γ·(1 − terminal)`.
    pub gamma: f32,
    /// Scale rewards by `1000 / (max − min episode return)` (the reference's
    /// `normalize_reward`, as IQL does for the locomotion tasks).
    pub normalize_reward: bool,
}

impl Default for D4rlOptions {
    fn default() -> Self {
        Self {
            gamma: 0.99,
            normalize_reward: false,
        }
    }
}

/// Where one episode ends.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EpisodeEnd {
    /// Its last row.
    pub last_row: usize,
    /// Whether it ended in a terminal state (else a timeout, which bootstraps).
    pub terminal: bool,
}

/// Episode boundaries of a flat file, from its `terminals` and `timeouts`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct EpisodeSplit {
    /// Rows in the file.
    pub rows: usize,
    /// Ends of the complete episodes, in row order.
    pub ends: Vec<EpisodeEnd>,
}

impl EpisodeSplit {
    /// An episode ends at every row where `terminals` or `timeouts` is set.
    pub fn from_flags(terminals: &[bool], timeouts: &[bool]) -> Self {
        let ends = terminals
            .iter()
            .zip(timeouts)
            .enumerate()
            .filter(|(_, (&t, &o))| t || o)
            .map(|(last_row, (&terminal, _))| EpisodeEnd { last_row, terminal })
            .collect();
        Self {
            rows: terminals.len(),
            ends,
        }
    }

    /// Number of complete episodes.
    pub fn episodes(&self) -> usize {
        self.ends.len()
    }

    /// Rows belonging to complete episodes (`0 .. complete_rows()`).
    pub fn complete_rows(&self) -> usize {
        self.ends.last().map_or(0, |e| e.last_row + 1)
    }

    /// Rows of the trailing episode that has no end (dropped by the episode view).
    pub fn dropped_rows(&self) -> usize {
        self.rows - self.complete_rows()
    }

    /// Undiscounted return of each complete episode.
    pub fn returns(&self, rewards: &[f32]) -> Vec<f64> {
        let mut start = 0;
        self.ends
            .iter()
            .map(|e| {
                let r = rewards[start..=e.last_row]
                    .iter()
                    .map(|&x| f64::from(x))
                    .sum();
                start = e.last_row + 1;
                r
            })
            .collect()
    }
}

/// The episode view of a D4RL file and what building it did.
#[derive(Debug, Clone, PartialEq)]
pub struct D4rlEpisodeView {
    /// The transitions (D_o).
    pub transitions: TransitionDataset,
    /// Number of complete episodes.
    pub episodes: usize,
    /// How many of them end in a terminal state (the rest end at a timeout).
    pub terminal_episodes: usize,
    /// Rows of the trailing unfinished episode that were left out.
    pub dropped_rows: usize,
    /// Smallest and largest undiscounted episode return, before any scaling.
    pub return_range: (f64, f64),
    /// The factor rewards were multiplied by (1 without normalisation).
    pub reward_scale: f32,
}

/// The arrays of a D4RL file, held in memory and checked: `N ≥ 1` rows everywhere, finite
/// values, flags 0/1.
#[derive(Debug, Clone, PartialEq)]
pub struct D4rlArrays {
    observations: Array2<f32>,
    actions: Array2<f32>,
    rewards: Array1<f32>,
    terminals: Vec<bool>,
    timeouts: Vec<bool>,
    next_observations: Option<Array2<f32>>,
}

fn check_options(opts: &D4rlOptions) -> Result<()> {
    if !(0.0..=1.0).contains(&opts.gamma) {
        return Err(IplError::config(
            "gamma",
            format!("must be in [0, 1], got {}", opts.gamma),
        ));
    }
    Ok(())
}

fn no_episode(path: &Path, rows: usize) -> IplError {
    format_err(
        path,
        "terminals",
        format!(
            "no complete episode: neither `terminals` nor `timeouts` is set in any of the {rows} \
             rows; expected at least one episode end"
        ),
    )
}

/// Builds the episode view from the rows of complete episodes.
///
/// `obs`, `actions`, `rewards` hold rows `0 .. split.complete_rows()`; `end_next` holds, per
/// episode, its final next observation when the file has `next_observations`.
fn assemble(
    obs: Array2<f32>,
    mut actions: Array2<f32>,
    mut rewards: Array1<f32>,
    split: &EpisodeSplit,
    end_next: Option<Array2<f32>>,
    opts: &D4rlOptions,
) -> Result<D4rlEpisodeView> {
    let n = split.complete_rows();
    debug_assert_eq!(obs.nrows(), n);
    let owned;
    let slice = match rewards.as_slice() {
        Some(s) => s,
        None => {
            owned = rewards.to_vec();
            &owned
        }
    };
    let returns = split.returns(slice);
    let lo = returns.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = returns.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let reward_scale = if opts.normalize_reward {
        if hi - lo <= 0.0 {
            return Err(IplError::config(
                "normalize_reward",
                format!(
                    "all {} episode returns equal {lo}: 1000 / (max − min) is undefined",
                    returns.len()
                ),
            ));
        }
        (1000.0 / (hi - lo)) as f32
    } else {
        1.0
    };
    if reward_scale != 1.0 {
        rewards.mapv_inplace(|r| r * reward_scale);
    }
    actions.mapv_inplace(|a| a.clamp(-ACTION_CLIP, ACTION_CLIP));

    let mut next_obs = Array2::zeros(obs.raw_dim());
    if n > 1 {
        next_obs
            .slice_mut(s![..n - 1, ..])
            .assign(&obs.slice(s![1.., ..]));
    }
    let mut discount = Array1::from_elem(n, opts.gamma);
    for (e, end) in split.ends.iter().enumerate() {
        let r = end.last_row;
        match &end_next {
            Some(m) => next_obs.row_mut(r).assign(&m.row(e)),
            None => {
                let (mut dst, src) = (next_obs.row_mut(r), obs.row(r));
                dst.assign(&src);
            }
        }
        if end.terminal {
            discount[r] = 0.0;
        }
    }
    let terminal_episodes = split.ends.iter().filter(|e| e.terminal).count();
    if !rewards.iter().all(|r| r.is_finite()) {
        // Finite rewards times a finite scale can still overflow to ±inf.
        return Err(IplError::config(
            "normalize_reward",
            format!("scaling by {reward_scale} overflows the rewards to ±inf"),
        ));
    }
    Ok(D4rlEpisodeView {
        // Every array was checked as it was read (finite, row counts) and the discounts are
        // γ or 0 with γ checked: no second pass over the data.
        transitions: TransitionDataset::from_checked(obs, actions, next_obs, discount, rewards),
        episodes: split.episodes(),
        terminal_episodes,
        dropped_rows: split.dropped_rows(),
        return_range: (lo, hi),
        reward_scale,
    })
}

/// The open file with its datasets located and their shapes checked, nothing big read yet.
struct D4rlFile {
    path: PathBuf,
    file: File,
    observations: Dataset,
    actions: Dataset,
    rewards: Dataset,
    terminals: Dataset,
    timeouts: Dataset,
    next_observations: Option<Dataset>,
    rows: usize,
    obs_dim: usize,
    act_dim: usize,
}

impl D4rlFile {
    fn open(path: &Path) -> Result<Self> {
        let file = util::open(path)?;
        let get = |name: &str| util::dataset(&file, path, "", name);
        let observations = get("observations")?;
        let actions = get("actions")?;
        let rewards = get("rewards")?;
        let terminals = get("terminals")?;
        let timeouts = get("timeouts")?;
        let next_observations = match util::kind(&file, "next_observations") {
            None => None,
            Some(_) => Some(get("next_observations")?),
        };
        util::check_numeric(&observations, path, "observations")?;
        let (rows, obs_dim) = util::matrix_shape(&observations, path, "observations", false)?;
        if rows == 0 || obs_dim == 0 {
            return Err(format_err(
                path,
                "observations",
                format!(
                    "empty dataset of shape [{rows}, {obs_dim}]; expected at least one row and \
                     one column"
                ),
            ));
        }
        let why = "one row per transition, as observations";
        util::check_numeric(&actions, path, "actions")?;
        let (a_rows, act_dim) = util::matrix_shape(&actions, path, "actions", false)?;
        util::expect_rows(path, "actions", a_rows, rows, why)?;
        if act_dim == 0 {
            return Err(format_err(
                path,
                "actions",
                "0 columns; expected at least one action dimension",
            ));
        }
        for (name, ds) in [
            ("rewards", &rewards),
            ("terminals", &terminals),
            ("timeouts", &timeouts),
        ] {
            let n = util::vector_len(ds, path, name)?;
            util::expect_rows(path, name, n, rows, why)?;
        }
        if let Some(ds) = &next_observations {
            util::check_numeric(ds, path, "next_observations")?;
            let (n, k) = util::matrix_shape(ds, path, "next_observations", false)?;
            util::expect_rows(path, "next_observations", n, rows, why)?;
            if k != obs_dim {
                return Err(format_err(
                    path,
                    "next_observations",
                    format!("{k} columns; expected {obs_dim} (as observations)"),
                ));
            }
        }
        Ok(Self {
            path: path.to_path_buf(),
            file,
            observations,
            actions,
            rewards,
            terminals,
            timeouts,
            next_observations,
            rows,
            obs_dim,
            act_dim,
        })
    }

    fn flags(&self) -> Result<(Vec<bool>, Vec<bool>)> {
        Ok((
            util::read_flags(&self.terminals, &self.path, "terminals")?,
            util::read_flags(&self.timeouts, &self.path, "timeouts")?,
        ))
    }

    /// Reads, chunk by chunk, the `next_observations` rows at the episode ends.
    fn end_next(&self, ds: &Dataset, split: &EpisodeSplit) -> Result<Array2<f32>> {
        let n = split.complete_rows();
        let mut out = Array2::zeros((split.episodes(), self.obs_dim));
        let mut e = 0;
        let mut start = 0;
        while start < n {
            let stop = (start + CHUNK_ROWS).min(n);
            let block = util::read_rows(ds, &self.path, "next_observations", start..stop, false)?;
            while e < split.ends.len() && split.ends[e].last_row < stop {
                out.row_mut(e)
                    .assign(&block.row(split.ends[e].last_row - start));
                e += 1;
            }
            start = stop;
        }
        Ok(out)
    }
}

/// Summary of a D4RL file for `ipl data inspect`, read without loading the observations.
#[derive(Debug, Clone, PartialEq)]
pub struct D4rlSummary {
    /// Rows `N`.
    pub rows: usize,
    /// Observation width.
    pub obs_dim: usize,
    /// Action width.
    pub act_dim: usize,
    /// Whether the file has `next_observations`.
    pub has_next_observations: bool,
    /// The episode split.
    pub split: EpisodeSplit,
    /// Undiscounted return range of the complete episodes.
    pub return_range: Option<(f64, f64)>,
    /// Rows of the `qlearning_dataset` view.
    pub qlearning_rows: usize,
    /// Members of the file other than the D4RL datasets (e.g. `infos`, `metadata`).
    pub other_members: Vec<String>,
}

/// Reads the shapes, flags and rewards of a D4RL file (not its observations).
///
/// Errors: as [`read_d4rl_episodes`].
pub fn summarize_d4rl(path: impl AsRef<Path>) -> Result<D4rlSummary> {
    let path = path.as_ref();
    let f = D4rlFile::open(path)?;
    let (terminals, timeouts) = f.flags()?;
    let rewards = util::read_vector(&f.rewards, path, "rewards")?;
    let split = EpisodeSplit::from_flags(&terminals, &timeouts);
    let returns = split.returns(&rewards.to_vec());
    let return_range = (!returns.is_empty()).then(|| {
        (
            returns.iter().copied().fold(f64::INFINITY, f64::min),
            returns.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        )
    });
    let qlearning_rows = timeouts[..f.rows.saturating_sub(1)]
        .iter()
        .filter(|&&t| !t)
        .count();
    let other_members = util::members(&f.file, path, "")?
        .into_iter()
        .filter(|m| !D4RL_KEYS.contains(&m.as_str()) && m != "next_observations")
        .collect();
    Ok(D4rlSummary {
        rows: f.rows,
        obs_dim: f.obs_dim,
        act_dim: f.act_dim,
        has_next_observations: f.next_observations.is_some(),
        split,
        return_range,
        qlearning_rows,
        other_members,
    })
}

/// Loads the episode view of a D4RL file with bounded extra memory: observations, actions and
/// rewards of the complete episodes are read straight into the arrays the dataset keeps, and
/// `next_observations` (if present) is streamed in chunks of 65,536 rows, so the peak
/// is the dataset itself plus one chunk. Rows of the dropped trailing episode are not read.
///
/// Errors: [`IplError::Io`] when the file cannot be opened; [`IplError::Format`] naming the
/// file and the dataset for a non-HDF5 or truncated file, a missing dataset (with the members
/// found), a wrong rank, row count or element type, an empty dataset, a non-finite value (with
/// its row and column), a flag other than 0/1, or a file with no episode end;
/// [`IplError::InvalidConfig`] for `gamma` outside `[0, 1]` or a normalisation over equal
/// returns.
pub fn read_d4rl_episodes(path: impl AsRef<Path>, opts: &D4rlOptions) -> Result<D4rlEpisodeView> {
    let path = path.as_ref();
    check_options(opts)?;
    let f = D4rlFile::open(path)?;
    let (terminals, timeouts) = f.flags()?;
    let split = EpisodeSplit::from_flags(&terminals, &timeouts);
    drop((terminals, timeouts));
    let n = split.complete_rows();
    if n == 0 {
        return Err(no_episode(path, f.rows));
    }
    let obs = util::read_rows(&f.observations, path, "observations", 0..n, false)?;
    let actions = util::read_rows(&f.actions, path, "actions", 0..n, false)?;
    let rewards = util::read_vector_rows(&f.rewards, path, "rewards", 0..n)?;
    let end_next = match &f.next_observations {
        Some(ds) => Some(f.end_next(ds, &split)?),
        None => None,
    };
    assemble(obs, actions, rewards, &split, end_next, opts)
}

/// Reads a D4RL file and builds its `qlearning_dataset` view (see the module docs).
///
/// Errors: as [`D4rlArrays::read`], and [`IplError::Format`] when the view is empty.
pub fn read_d4rl_qlearning(path: impl AsRef<Path>) -> Result<QLearningView> {
    let path = path.as_ref();
    D4rlArrays::read(path)?.qlearning(path)
}

impl D4rlArrays {
    /// Checks arrays given in memory.
    ///
    /// Errors: [`IplError::Shape`] naming the array when row counts or widths disagree or there
    /// is no row; [`IplError::InvalidValue`] on a non-finite value.
    pub fn new(
        observations: Array2<f32>,
        actions: Array2<f32>,
        rewards: Array1<f32>,
        terminals: Vec<bool>,
        timeouts: Vec<bool>,
        next_observations: Option<Array2<f32>>,
    ) -> Result<Self> {
        let n = observations.nrows();
        if n == 0 || observations.ncols() == 0 {
            return Err(IplError::shape(
                "d4rl observations",
                "[N, obs_dim] with N ≥ 1 and obs_dim ≥ 1",
                observations.shape(),
            ));
        }
        for (what, rows) in [
            ("actions", actions.nrows()),
            ("rewards", rewards.len()),
            ("terminals", terminals.len()),
            ("timeouts", timeouts.len()),
        ] {
            if rows != n {
                return Err(IplError::shape(
                    format!("d4rl {what}"),
                    format!("{n} rows (as observations)"),
                    rows,
                ));
            }
        }
        if let Some(next) = &next_observations {
            if next.shape() != observations.shape() {
                return Err(IplError::shape(
                    "d4rl next_observations",
                    format!("{:?} (as observations)", observations.shape()),
                    next.shape(),
                ));
            }
        }
        check_finite("d4rl observations", &observations)?;
        check_finite("d4rl actions", &actions)?;
        check_finite("d4rl rewards", &rewards)?;
        if let Some(next) = &next_observations {
            check_finite("d4rl next_observations", next)?;
        }
        Ok(Self {
            observations,
            actions,
            rewards,
            terminals,
            timeouts,
            next_observations,
        })
    }

    /// Reads every D4RL dataset of a file into memory, checked.
    ///
    /// Errors: as [`read_d4rl_episodes`] (except the episode checks).
    pub fn read(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let f = D4rlFile::open(path)?;
        let (terminals, timeouts) = f.flags()?;
        let observations = util::read_matrix(&f.observations, path, "observations", false)?;
        let actions = util::read_matrix(&f.actions, path, "actions", false)?;
        let rewards = util::read_vector(&f.rewards, path, "rewards")?;
        let next_observations = match &f.next_observations {
            Some(ds) => Some(util::read_matrix(ds, path, "next_observations", false)?),
            None => None,
        };
        Ok(Self {
            observations,
            actions,
            rewards,
            terminals,
            timeouts,
            next_observations,
        })
    }

    /// Writes the arrays in the D4RL layout: float32 `observations`, `actions`, `rewards`
    /// (and `next_observations` when held), bool `terminals`, `timeouts` — readable by h5py
    /// and by [`Self::read`]. An existing file is replaced, atomically.
    ///
    /// Errors: [`IplError::Format`] naming the dataset that could not be written;
    /// [`IplError::Io`] when the finished file cannot be synced or renamed into place.
    pub fn write(&self, path: impl AsRef<Path>) -> Result<()> {
        let path = path.as_ref();
        // A failure (a full disk) leaves neither a partial file nor the temporary one, and an
        // existing `path` keeps its content.
        ipl_core::fs::write_atomic_with(path, |tmp| self.write_into(tmp, path))
    }

    /// Writes the datasets into a new file `file`; messages name `path`, the file it becomes.
    fn write_into(&self, file: &Path, path: &Path) -> Result<()> {
        let file = util::create(file)?;
        util::write_matrix(&file, path, "observations", &self.observations)?;
        util::write_matrix(&file, path, "actions", &self.actions)?;
        util::write_vector(&file, path, "rewards", &self.rewards)?;
        util::write_flags(&file, path, "terminals", &self.terminals)?;
        util::write_flags(&file, path, "timeouts", &self.timeouts)?;
        if let Some(next) = &self.next_observations {
            util::write_matrix(&file, path, "next_observations", next)?;
        }
        file.close()
            .map_err(|e| format_err(path, "-", format!("cannot close the file: {e}")))
    }

    /// Flattens episodes into the D4RL layout: each episode's steps in order, `terminals` set
    /// on the last step of a terminal episode, `timeouts` on the last step of any other, and
    /// `next_observations` = the following observation (so the final one is kept).
    ///
    /// Errors: those of [`TransitionDataset::from_episodes`] for malformed episodes.
    pub fn from_episodes(episodes: &[Episode]) -> Result<Self> {
        // Validates every episode and their widths.
        TransitionDataset::from_episodes(episodes, 1.0)?;
        let n: usize = episodes.iter().map(Episode::len).sum();
        let (o, a) = (episodes[0].obs_dim(), episodes[0].act_dim());
        let mut observations = Array2::zeros((n, o));
        let mut next = Array2::zeros((n, o));
        let mut actions = Array2::zeros((n, a));
        let mut rewards = Array1::zeros(n);
        let mut terminals = vec![false; n];
        let mut timeouts = vec![false; n];
        let mut row = 0;
        for ep in episodes {
            let t = ep.len();
            observations
                .slice_mut(s![row..row + t, ..])
                .assign(&ep.obs.slice(s![..t, ..]));
            next.slice_mut(s![row..row + t, ..])
                .assign(&ep.obs.slice(s![1.., ..]));
            actions.slice_mut(s![row..row + t, ..]).assign(&ep.action);
            rewards.slice_mut(s![row..row + t]).assign(&ep.reward);
            if ep.terminal {
                terminals[row + t - 1] = true;
            } else {
                timeouts[row + t - 1] = true;
            }
            row += t;
        }
        Self::new(
            observations,
            actions,
            rewards,
            terminals,
            timeouts,
            Some(next),
        )
    }

    /// Recovers the D4RL layout from transitions: an episode ends where the discount is 0
    /// (terminal), where `next_obs[i] ≠ obs[i + 1]` (timeout), and at the last row (timeout
    /// unless terminal). With γ = 0 every row reads as terminal.
    pub fn from_transitions(t: &TransitionDataset) -> Self {
        let n = t.len();
        let mut terminals = vec![false; n];
        let mut timeouts = vec![false; n];
        for i in 0..n {
            if t.discount()[i] == 0.0 {
                terminals[i] = true;
            } else if i + 1 == n || t.next_obs().row(i) != t.obs().row(i + 1) {
                timeouts[i] = true;
            }
        }
        Self {
            observations: t.obs().clone(),
            actions: t.action().clone(),
            rewards: t.reward().clone(),
            terminals,
            timeouts,
            next_observations: Some(t.next_obs().clone()),
        }
    }

    /// Rows `N`.
    pub fn len(&self) -> usize {
        self.observations.nrows()
    }

    /// Always false: the arrays hold at least one row.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// `observations`, `[N, obs_dim]`.
    pub fn observations(&self) -> &Array2<f32> {
        &self.observations
    }

    /// `actions` as stored (not clipped), `[N, act_dim]`.
    pub fn actions(&self) -> &Array2<f32> {
        &self.actions
    }

    /// `rewards`, `[N]`.
    pub fn rewards(&self) -> &Array1<f32> {
        &self.rewards
    }

    /// `terminals`, `[N]`.
    pub fn terminals(&self) -> &[bool] {
        &self.terminals
    }

    /// `timeouts`, `[N]`.
    pub fn timeouts(&self) -> &[bool] {
        &self.timeouts
    }

    /// `next_observations`, when the file has it.
    pub fn next_observations(&self) -> Option<&Array2<f32>> {
        self.next_observations.as_ref()
    }

    /// The episode split of these rows.
    pub fn split(&self) -> EpisodeSplit {
        EpisodeSplit::from_flags(&self.terminals, &self.timeouts)
    }

    /// The episode view (module docs); copies the arrays. `source` names the data in errors.
    ///
    /// Errors: [`IplError::InvalidConfig`] for a bad `gamma` or a normalisation over equal
    /// returns; [`IplError::Format`] when no episode ends.
    pub fn episode_view(&self, source: &Path, opts: &D4rlOptions) -> Result<D4rlEpisodeView> {
        check_options(opts)?;
        let split = self.split();
        let n = split.complete_rows();
        if n == 0 {
            return Err(no_episode(source, self.len()));
        }
        let end_next = self.next_observations.as_ref().map(|next| {
            let rows: Vec<usize> = split.ends.iter().map(|e| e.last_row).collect();
            next.select(Axis(0), &rows)
        });
        assemble(
            self.observations.slice(s![..n, ..]).to_owned(),
            self.actions.slice(s![..n, ..]).to_owned(),
            self.rewards.slice(s![..n]).to_owned(),
            &split,
            end_next,
            opts,
        )
    }

    /// The episodes of the episode view as [`Episode`]s (actions not clipped, rewards not
    /// scaled; the trailing unfinished episode left out).
    pub fn episodes(&self) -> Vec<Episode> {
        let split = self.split();
        let mut start = 0;
        split
            .ends
            .iter()
            .map(|e| {
                let rows = start..e.last_row + 1;
                let t = rows.len();
                let mut obs = Array2::zeros((t + 1, self.observations.ncols()));
                obs.slice_mut(s![..t, ..])
                    .assign(&self.observations.slice(s![rows.clone(), ..]));
                let last = match &self.next_observations {
                    Some(next) => next.row(e.last_row),
                    None => self.observations.row(e.last_row),
                };
                obs.row_mut(t).assign(&last);
                start = e.last_row + 1;
                Episode {
                    obs,
                    action: self.actions.slice(s![rows.clone(), ..]).to_owned(),
                    reward: self.rewards.slice(s![rows]).to_owned(),
                    terminal: e.terminal,
                    success: false,
                }
            })
            .collect()
    }

    /// The `qlearning_dataset` view (module docs). `source` names the data in the view.
    ///
    /// Errors: [`IplError::Format`] when the view has no row (N < 2 or only timeouts).
    pub fn qlearning(&self, source: &Path) -> Result<QLearningView> {
        let n = self.len();
        let keep: Vec<usize> = (0..n.saturating_sub(1))
            .filter(|&i| !self.timeouts[i])
            .collect();
        if keep.is_empty() {
            return Err(format_err(
                source,
                "timeouts",
                format!(
                    "the qlearning_dataset view is empty ({n} rows, every row but the last a \
                     timeout); expected at least one transition"
                ),
            ));
        }
        let next_rows: Vec<usize> = keep.iter().map(|&i| i + 1).collect();
        Ok(QLearningView {
            source: source.to_path_buf(),
            observations: self.observations.select(Axis(0), &keep),
            actions: self.actions.select(Axis(0), &keep),
            next_observations: self.observations.select(Axis(0), &next_rows),
            rewards: self.rewards.select(Axis(0), &keep),
            terminals: keep.iter().map(|&i| self.terminals[i]).collect(),
            source_rows: keep,
        })
    }
}
