//! The `qlearning_dataset` view of replay data: flat, row-aligned `(s, a, r, s', terminal)`
//! arrays that the Preference Transformer and Uni-RLHF segment indices address
//! (docs/algorithm.md §5.4). The HDF5 readers build it from D4RL files (timeout rows removed) and
//! robomimic files (last step of every demo removed).

use crate::labels::{HumanLabels, JoinOptions};
use crate::preference::PreferenceDataset;
use ipl_core::{IplError, Result};
use ndarray::{Array1, Array2};
use std::path::PathBuf;

/// Row-aligned transitions in the order the label indices count them.
#[derive(Debug, Clone, PartialEq)]
pub struct QLearningView {
    /// The file the view was built from (named in join errors).
    pub source: PathBuf,
    /// `s`, `[N, obs_dim]`.
    pub observations: Array2<f32>,
    /// `a` as stored (not clipped), `[N, act_dim]`.
    pub actions: Array2<f32>,
    /// `s'`, `[N, obs_dim]`.
    pub next_observations: Array2<f32>,
    /// `r`, `[N]`.
    pub rewards: Array1<f32>,
    /// The stored terminal (D4RL `terminals`, robomimic `dones`) of each row.
    pub terminals: Vec<bool>,
    /// For each row, its row in the source before rows were removed (D4RL: the raw HDF5 row;
    /// robomimic: the step's position in the concatenation of all demos' steps).
    pub source_rows: Vec<usize>,
}

impl QLearningView {
    /// Number of rows `N`.
    pub fn len(&self) -> usize {
        self.observations.nrows()
    }

    /// True when the view has no row.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Checks that every array has `N` rows and the two observation arrays the same width.
    ///
    /// Errors: [`IplError::Shape`] naming the array.
    pub fn validate(&self) -> Result<()> {
        let n = self.len();
        let what = |f: &str| format!("qlearning view of {} {f}", self.source.display());
        for (f, rows) in [
            ("actions", self.actions.nrows()),
            ("next_observations", self.next_observations.nrows()),
            ("rewards", self.rewards.len()),
            ("terminals", self.terminals.len()),
            ("source_rows", self.source_rows.len()),
        ] {
            if rows != n {
                return Err(IplError::shape(what(f), format!("{n} rows"), rows));
            }
        }
        if self.next_observations.ncols() != self.observations.ncols() {
            return Err(IplError::shape(
                what("next_observations"),
                format!("{} columns (as observations)", self.observations.ncols()),
                self.next_observations.shape(),
            ));
        }
        Ok(())
    }

    /// Cuts the labelled segment pairs out of this view ([`HumanLabels::join`]).
    ///
    /// Errors: those of [`Self::validate`] and [`HumanLabels::join`].
    pub fn join(&self, labels: &HumanLabels, opts: &JoinOptions) -> Result<PreferenceDataset> {
        self.validate()?;
        labels.join(
            self.observations.view(),
            self.actions.view(),
            &self.source,
            opts,
        )
    }
}
