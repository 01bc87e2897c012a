//! The unlabelled transition dataset D_o, built from whole episodes.

use ipl_core::batch::check_finite;
use ipl_core::{IplError, Result, Transitions, Windows};
use ndarray::{s, Array1, Array2, Array3};

/// One recorded episode of `T ≥ 1` steps.
#[derive(Debug, Clone, PartialEq)]
pub struct Episode {
    /// Observations `s_0 … s_T`, `[T + 1, obs_dim]` (the last is the final next observation).
    pub obs: Array2<f32>,
    /// Actions `a_0 … a_{T−1}`, `[T, act_dim]`.
    pub action: Array2<f32>,
    /// Rewards `r_0 … r_{T−1}`, `[T]`.
    pub reward: Array1<f32>,
    /// True if the last step ended in a terminal state (no bootstrap from `s_T`); false for a
    /// time-limit truncation, which bootstraps.
    pub terminal: bool,
    /// Whether the episode reached the task's success condition (for reporting only).
    pub success: bool,
}

impl Episode {
    /// Number of steps `T`.
    pub fn len(&self) -> usize {
        self.action.nrows()
    }

    /// True when the episode has no step.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Observation width.
    pub fn obs_dim(&self) -> usize {
        self.obs.ncols()
    }

    /// Action width.
    pub fn act_dim(&self) -> usize {
        self.action.ncols()
    }

    /// Checks `T ≥ 1`, `obs` `[T + 1, ·]`, `reward` `[T]`, and that every value is finite.
    pub fn validate(&self) -> Result<()> {
        self.validate_as("episode")
    }

    /// [`Self::validate`] with the episode named in the error (e.g. `episode 3`).
    fn validate_as(&self, name: &str) -> Result<()> {
        let t = self.len();
        if t == 0 {
            return Err(IplError::shape(
                format!("{name} action"),
                "[T, act_dim] with T ≥ 1 steps",
                self.action.shape(),
            ));
        }
        if self.obs.nrows() != t + 1 {
            return Err(IplError::shape(
                format!("{name} obs"),
                format!("[T + 1, obs_dim] = [{}, obs_dim] (T from action)", t + 1),
                self.obs.shape(),
            ));
        }
        if self.reward.len() != t {
            return Err(IplError::shape(
                format!("{name} reward"),
                format!("[T] = [{t}] (T from action)"),
                self.reward.shape(),
            ));
        }
        check_finite(&format!("{name} obs"), &self.obs)?;
        check_finite(&format!("{name} action"), &self.action)?;
        check_finite(&format!("{name} reward"), &self.reward)?;
        Ok(())
    }
}

/// Transitions `(s, a, s', γ·(1 − terminal), r)` stacked over episodes, validated on
/// construction: all arrays have `N ≥ 1` rows, widths agree, discounts lie in `[0, 1]` and every
/// value is finite.
#[derive(Debug, Clone, PartialEq)]
pub struct TransitionDataset {
    obs: Array2<f32>,
    action: Array2<f32>,
    next_obs: Array2<f32>,
    discount: Array1<f32>,
    reward: Array1<f32>,
}

impl TransitionDataset {
    /// Builds a dataset from arrays already in transition form (e.g. a D4RL file).
    ///
    /// Errors: [`IplError::Shape`] / [`IplError::InvalidValue`] naming the array.
    pub fn new(
        obs: Array2<f32>,
        action: Array2<f32>,
        next_obs: Array2<f32>,
        discount: Array1<f32>,
        reward: Array1<f32>,
    ) -> Result<Self> {
        if obs.nrows() == 0 {
            return Err(IplError::shape(
                "transition dataset obs",
                "[N, obs_dim] with N ≥ 1",
                obs.shape(),
            ));
        }
        for (what, width, shape) in [
            ("obs", obs.ncols(), obs.shape()),
            ("action", action.ncols(), action.shape()),
        ] {
            if width == 0 {
                return Err(IplError::shape(
                    format!("transition dataset {what}"),
                    crate::preference::ZERO_WIDTH,
                    shape,
                ));
            }
        }
        // Reuse the batch checks (rows, widths, finiteness) rather than restating them.
        let t = Transitions {
            obs,
            action,
            next_obs,
            discount,
            reward: Some(reward),
            window: None,
        };
        t.validate()?;
        if let Some(index) = t.discount.iter().position(|d| !(0.0..=1.0).contains(d)) {
            return Err(IplError::InvalidValue {
                what: "transition dataset discount".into(),
                index,
                reason: format!(
                    "expected γ·(1 − terminal) in [0, 1], got {}",
                    t.discount[index]
                ),
            });
        }
        let Transitions {
            obs,
            action,
            next_obs,
            discount,
            reward,
            ..
        } = t;
        Ok(Self {
            obs,
            action,
            next_obs,
            discount,
            reward: reward.unwrap_or_default(),
        })
    }

    /// Builds a dataset from arrays the caller has already checked (rows, widths, finiteness,
    /// discounts in `[0, 1]`), skipping the second pass over large files.
    #[cfg(feature = "hdf5")]
    pub(crate) fn from_checked(
        obs: Array2<f32>,
        action: Array2<f32>,
        next_obs: Array2<f32>,
        discount: Array1<f32>,
        reward: Array1<f32>,
    ) -> Self {
        debug_assert!(
            obs.nrows() > 0
                && [
                    action.nrows(),
                    next_obs.nrows(),
                    discount.len(),
                    reward.len()
                ]
                .iter()
                .all(|&r| r == obs.nrows())
                && next_obs.ncols() == obs.ncols()
        );
        Self {
            obs,
            action,
            next_obs,
            discount,
            reward,
        }
    }

    /// Stacks the steps of `episodes`: `obs`/`next_obs` are consecutive rows of each episode's
    /// observations, and the discount is `gamma` for every step except a terminal last step,
    /// which gets 0 (a time-limit end bootstraps, as in the reference D4RL loader).
    ///
    /// Errors: [`IplError::InvalidConfig`] on `gamma` outside `[0, 1]`; [`IplError::Shape`]
    /// when there is no episode, an episode is malformed (named by its index) or widths differ
    /// between episodes; [`IplError::InvalidValue`] on a non-finite value.
    pub fn from_episodes(episodes: &[Episode], gamma: f32) -> Result<Self> {
        if !(0.0..=1.0).contains(&gamma) {
            return Err(IplError::config(
                "gamma",
                format!("must be in [0, 1], got {gamma}"),
            ));
        }
        let Some(first) = episodes.first() else {
            return Err(IplError::shape("episodes", "at least one episode", 0));
        };
        let (obs_dim, act_dim) = (first.obs_dim(), first.act_dim());
        for (i, ep) in episodes.iter().enumerate() {
            ep.validate_as(&format!("episode {i}"))?;
            if ep.obs_dim() != obs_dim || ep.act_dim() != act_dim {
                return Err(IplError::shape(
                    format!("episode {i} obs/action widths"),
                    format!("{obs_dim}/{act_dim} (as episode 0)"),
                    (ep.obs_dim(), ep.act_dim()),
                ));
            }
        }
        let n: usize = episodes.iter().map(Episode::len).sum();
        let mut obs = Array2::zeros((n, obs_dim));
        let mut next_obs = Array2::zeros((n, obs_dim));
        let mut action = Array2::zeros((n, act_dim));
        let mut reward = Array1::zeros(n);
        let mut discount = Array1::from_elem(n, gamma);
        let mut row = 0;
        for ep in episodes {
            let t = ep.len();
            let rows = s![row..row + t, ..];
            obs.slice_mut(rows).assign(&ep.obs.slice(s![..t, ..]));
            next_obs.slice_mut(rows).assign(&ep.obs.slice(s![1.., ..]));
            action.slice_mut(rows).assign(&ep.action);
            reward.slice_mut(s![row..row + t]).assign(&ep.reward);
            if ep.terminal {
                discount[row + t - 1] = 0.0;
            }
            row += t;
        }
        Ok(Self {
            obs,
            action,
            next_obs,
            discount,
            reward,
        })
    }

    /// Number of transitions `N` (≥ 1).
    pub fn len(&self) -> usize {
        self.obs.nrows()
    }

    /// Always false: a dataset holds at least one transition.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Observation width.
    pub fn obs_dim(&self) -> usize {
        self.obs.ncols()
    }

    /// Action width.
    pub fn act_dim(&self) -> usize {
        self.action.ncols()
    }

    /// Observations, `[N, obs_dim]`.
    pub fn obs(&self) -> &Array2<f32> {
        &self.obs
    }

    /// Actions, `[N, act_dim]`.
    pub fn action(&self) -> &Array2<f32> {
        &self.action
    }

    /// Next observations, `[N, obs_dim]`.
    pub fn next_obs(&self) -> &Array2<f32> {
        &self.next_obs
    }

    /// Discounts γ·(1 − terminal), `[N]`.
    pub fn discount(&self) -> &Array1<f32> {
        &self.discount
    }

    /// Rewards, `[N]`.
    pub fn reward(&self) -> &Array1<f32> {
        &self.reward
    }

    /// Copies the rows `indices` (repeats allowed) into a [`Transitions`] batch with rewards.
    ///
    /// Errors with [`IplError::InvalidValue`] when an index is out of range.
    pub fn gather(&self, indices: &[usize]) -> Result<Transitions> {
        if let Some((pos, &i)) = indices.iter().enumerate().find(|(_, &i)| i >= self.len()) {
            return Err(IplError::InvalidValue {
                what: "transition dataset indices".into(),
                index: pos,
                reason: format!("row {i} out of range 0..{}", self.len()),
            });
        }
        Ok(self.gather_unchecked(indices))
    }

    /// For each row, the rows of its trajectory before it. As the Preference Transformer
    /// code's `split_into_trajectories`, a trajectory ends at a terminal row (discount 0) and
    /// where a row's next observation is not the next row's observation (an L2 distance over
    /// 1e-6: a time-limit end, or another episode's start).
    pub fn steps_into_trajectory(&self) -> Vec<usize> {
        let mut k = vec![0; self.len()];
        for i in 1..self.len() {
            let pairs = self.obs.row(i).into_iter().zip(self.next_obs.row(i - 1));
            let gap: f32 = pairs.map(|(a, b)| (a - b) * (a - b)).sum();
            if self.discount[i - 1] > 0.0 && gap.sqrt() <= 1e-6 {
                k[i] = k[i - 1] + 1;
            }
        }
        k
    }

    /// The windows of `w` steps ending at the rows `indices` (left-padded with zeros where a
    /// trajectory began later), given each row's [`Self::steps_into_trajectory`] `before`.
    pub(crate) fn windows_unchecked(
        &self,
        indices: &[usize],
        before: &[usize],
        w: usize,
    ) -> Windows {
        let n = indices.len();
        let mut obs = Array3::zeros((n, w, self.obs_dim()));
        let mut action = Array3::zeros((n, w, self.act_dim()));
        let mut valid = Vec::with_capacity(n);
        for (r, &i) in indices.iter().enumerate() {
            let v = (before[i] + 1).min(w);
            let rows = i + 1 - v..=i;
            obs.slice_mut(s![r, w - v.., ..])
                .assign(&self.obs.slice(s![rows.clone(), ..]));
            action
                .slice_mut(s![r, w - v.., ..])
                .assign(&self.action.slice(s![rows, ..]));
            valid.push(v);
        }
        Windows { obs, action, valid }
    }

    /// [`Self::gather`] for indices the caller knows are in range.
    pub(crate) fn gather_unchecked(&self, indices: &[usize]) -> Transitions {
        let rows = |a: &Array2<f32>| {
            let mut out = Array2::zeros((indices.len(), a.ncols()));
            for (r, &i) in indices.iter().enumerate() {
                out.row_mut(r).assign(&a.row(i));
            }
            out
        };
        Transitions {
            obs: rows(&self.obs),
            action: rows(&self.action),
            next_obs: rows(&self.next_obs),
            discount: indices.iter().map(|&i| self.discount[i]).collect(),
            reward: Some(indices.iter().map(|&i| self.reward[i]).collect()),
            window: None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::{array, Array};

    fn episode(t: usize, offset: f32, terminal: bool) -> Episode {
        Episode {
            obs: Array::from_shape_fn((t + 1, 2), |(i, k)| offset + i as f32 + 0.1 * k as f32),
            action: Array::from_shape_fn((t, 1), |(i, _)| -(offset + i as f32)),
            reward: Array::from_shape_fn(t, |i| offset + 10.0 * i as f32),
            terminal,
            success: false,
        }
    }

    #[test]
    fn from_episodes_stacks_steps_and_masks_only_terminal_ends() {
        let eps = [episode(3, 0.0, true), episode(2, 100.0, false)];
        let d = TransitionDataset::from_episodes(&eps, 0.99).unwrap();
        assert_eq!((d.len(), d.obs_dim(), d.act_dim()), (5, 2, 1));
        assert_eq!(d.discount(), &array![0.99, 0.99, 0.0, 0.99, 0.99]);
        // Row 2 is the last step of episode 0: s_2 → s_3; row 3 is the first step of episode 1.
        assert_eq!(d.obs().row(2), eps[0].obs.row(2));
        assert_eq!(d.next_obs().row(2), eps[0].obs.row(3));
        assert_eq!(d.obs().row(3), eps[1].obs.row(0));
        assert_eq!(d.next_obs().row(4), eps[1].obs.row(2));
        assert_eq!(d.reward(), &array![0.0, 10.0, 20.0, 100.0, 110.0]);
        assert_eq!(d.action()[[3, 0]], -100.0);
    }

    #[test]
    fn trajectories_end_at_terminals_and_where_the_next_row_does_not_continue() {
        // a truncated episode, a terminal one, one that starts where that one ended
        let eps = [
            episode(3, 0.0, false),
            episode(2, 100.0, true),
            episode(2, 102.0, false),
        ];
        let d = TransitionDataset::from_episodes(&eps, 0.99).unwrap();
        assert_eq!(d.steps_into_trajectory(), [0, 1, 2, 0, 1, 0, 1]);
        // without the terminal the third episode continues the second
        let eps = [eps[0].clone(), episode(2, 100.0, false), eps[2].clone()];
        let d = TransitionDataset::from_episodes(&eps, 0.99).unwrap();
        assert_eq!(d.steps_into_trajectory(), [0, 1, 2, 0, 1, 2, 3]);
        // a time-limit end whose next row starts elsewhere by more than 1e-6
        let mut nudged = eps.clone();
        nudged[2].obs[[0, 1]] += 1e-5;
        let d = TransitionDataset::from_episodes(&nudged, 0.99).unwrap();
        assert_eq!(d.steps_into_trajectory(), [0, 1, 2, 0, 1, 0, 1]);
        // a distance, not a sum of differences: +½ and −½ do not cancel
        let mut moved = eps;
        moved[2].obs[[0, 0]] += 0.5;
        moved[2].obs[[0, 1]] -= 0.5;
        let d = TransitionDataset::from_episodes(&moved, 0.99).unwrap();
        assert_eq!(d.steps_into_trajectory(), [0, 1, 2, 0, 1, 0, 1]);
    }

    #[test]
    fn windows_end_at_their_row_and_are_left_padded_at_a_trajectory_start() {
        let eps = [episode(3, 0.0, true), episode(2, 100.0, true)];
        let d = TransitionDataset::from_episodes(&eps, 0.99).unwrap();
        let before = d.steps_into_trajectory();
        let w = d.windows_unchecked(&[0, 2, 4, 2], &before, 3);
        assert_eq!(w.valid, [1, 3, 2, 3]);
        assert_eq!(w.steps(), 3);
        // row 4 (the second step of episode 1): a zero row, then rows 3 and 4
        assert_eq!(w.obs.slice(s![2, .., 0]), array![0.0, 100.0, 101.0]);
        assert_eq!(w.action.slice(s![2, .., 0]), array![0.0, -100.0, -101.0]);
        assert_eq!(w.obs.slice(s![0, .., 1]), array![0.0, 0.0, 0.1]);
        assert_eq!(w.obs.slice(s![1, .., 0]), array![0.0, 1.0, 2.0]);
        assert_eq!(w.obs.slice(s![3, .., ..]), w.obs.slice(s![1, .., ..]));
        // a window of one step is the row itself
        let one = d.windows_unchecked(&[4], &before, 1);
        assert_eq!((one.valid[0], one.obs[[0, 0, 0]]), (1, 101.0));
    }

    #[test]
    fn from_episodes_rejects_bad_input_naming_the_episode() {
        let mut bad = episode(3, 0.0, false);
        bad.reward = array![1.0, 2.0];
        let err =
            TransitionDataset::from_episodes(&[episode(2, 0.0, false), bad], 0.9).unwrap_err();
        assert!(
            matches!(&err, IplError::Shape { what, .. } if what == "episode 1 reward"),
            "{err}"
        );

        let mut nan = episode(3, 0.0, false);
        nan.obs[[2, 1]] = f32::INFINITY;
        let err = TransitionDataset::from_episodes(&[nan], 0.9).unwrap_err();
        assert!(
            matches!(&err, IplError::InvalidValue { what, index: 5, .. } if what == "episode 0 obs"),
            "{err}"
        );

        let err = TransitionDataset::from_episodes(&[episode(2, 0.0, false)], 1.5).unwrap_err();
        assert!(matches!(&err, IplError::InvalidConfig { field, .. } if field == "gamma"));
        assert!(TransitionDataset::from_episodes(&[], 0.9).is_err());
        assert!(TransitionDataset::from_episodes(&[episode(0, 0.0, false)], 0.9).is_err());
    }

    #[test]
    fn gather_copies_rows_and_checks_range() {
        let d = TransitionDataset::from_episodes(&[episode(4, 0.0, true)], 0.5).unwrap();
        let t = d.gather(&[3, 0, 3]).unwrap();
        t.validate().unwrap();
        assert_eq!(t.obs.row(0), d.obs().row(3));
        assert_eq!(t.next_obs.row(1), d.next_obs().row(0));
        assert_eq!(t.discount, array![0.0, 0.5, 0.0]);
        assert_eq!(t.reward, Some(array![30.0, 0.0, 30.0]));
        assert!(d.gather(&[4]).is_err());
    }

    #[test]
    fn new_validates_rows_and_discount_range() {
        let obs = Array2::zeros((2, 3));
        let act = Array2::zeros((2, 1));
        assert!(TransitionDataset::new(
            obs.clone(),
            act.clone(),
            obs.clone(),
            array![1.0, 0.0],
            array![0.0, 0.0]
        )
        .is_ok());
        assert!(TransitionDataset::new(
            obs.clone(),
            act.clone(),
            obs.clone(),
            array![1.0, 2.0],
            array![0.0, 0.0]
        )
        .is_err());
        assert!(
            TransitionDataset::new(obs.clone(), act, obs, array![1.0], array![0.0, 0.0]).is_err()
        );
    }
}
