//! What one update step consumes: a batch of transitions (from D_o) and a batch of segment pairs
//! with preference labels (from D_p).
//!
//! Arrays are `ndarray` in row-major layout; the learners copy them into tensors once per step.

use crate::error::{IplError, Result};
use ndarray::{Array1, Array2, Array3, Array4};

/// A batch of transitions `(s, a, s', γ·(1 − terminal))`, optionally with rewards.
#[derive(Debug, Clone, PartialEq)]
pub struct Transitions {
    /// Observations, `[N, obs_dim]`.
    pub obs: Array2<f32>,
    /// Actions, `[N, act_dim]`.
    pub action: Array2<f32>,
    /// Next observations, `[N, obs_dim]`.
    pub next_obs: Array2<f32>,
    /// Per-transition discount γ·(1 − terminal), `[N]`.
    pub discount: Array1<f32>,
    /// Rewards `[N]`, when the data has them (oracle baselines); IPL never reads them.
    pub reward: Option<Array1<f32>>,
    /// Each transition's history in its trajectory, when the sampler is asked for it
    /// (`sampler.replay_window`): what a sequence reward model reads the transition through.
    pub window: Option<Windows>,
}

/// The `[s, a]` steps of a window of `W` ending at each transition (step `W − 1` is the
/// transition's own `(s, a)`), left-padded with zero rows where its trajectory began less than
/// `W − 1` steps before it (the Preference Transformer code's relabelling windows).
#[derive(Debug, Clone, PartialEq)]
pub struct Windows {
    /// Observations `[N, W, obs_dim]`.
    pub obs: Array3<f32>,
    /// Actions `[N, W, act_dim]`.
    pub action: Array3<f32>,
    /// The trajectory's steps in each window (its last `valid[i]`, the rest padding), `[N]`,
    /// each in `1..=W`.
    pub valid: Vec<usize>,
}

impl Windows {
    /// Window length `W` (steps per window).
    pub fn steps(&self) -> usize {
        self.obs.shape()[1]
    }

    /// Checks `[n, W, obs_dim]` / `[n, W, act_dim]` with `W ≥ 1`, `valid` `[n]` in `1..=W`,
    /// zero padding, and finite values.
    fn validate(&self, n: usize, obs_dim: usize, act_dim: usize) -> Result<()> {
        let w = self.steps();
        for (what, got, want) in [
            ("obs", self.obs.shape(), [n, w, obs_dim]),
            ("action", self.action.shape(), [n, w, act_dim]),
        ] {
            if got != want || w == 0 {
                return Err(IplError::shape(
                    format!("transitions window {what}"),
                    format!("{want:?} with W ≥ 1"),
                    got,
                ));
            }
        }
        if self.valid.len() != n {
            return Err(IplError::shape(
                "transitions window valid",
                format!("[{n}]"),
                self.valid.len(),
            ));
        }
        if let Some(index) = self.valid.iter().position(|v| !(1..=w).contains(v)) {
            return Err(IplError::InvalidValue {
                what: "transitions window valid".into(),
                index,
                reason: format!(
                    "expected a step count in 1..={w}, got {}",
                    self.valid[index]
                ),
            });
        }
        for (i, &v) in self.valid.iter().enumerate() {
            let pad = ndarray::s![i, ..w - v, ..];
            let zero = |a: &Array3<f32>| a.slice(pad).iter().all(|&x| x == 0.0);
            if !zero(&self.obs) || !zero(&self.action) {
                return Err(IplError::InvalidValue {
                    what: "transitions window padding".into(),
                    index: i,
                    reason: format!("expected zeros before the last {v} of {w} steps"),
                });
            }
        }
        check_finite("transitions window obs", &self.obs)?;
        check_finite("transitions window action", &self.action)?;
        Ok(())
    }
}

/// A batch of segment pairs with soft labels `y = P(segment 2 preferred)`.
#[derive(Debug, Clone, PartialEq)]
pub struct PreferenceBatch {
    /// Observations of the first segments, `[B, S, obs_dim]`.
    pub obs_1: Array3<f32>,
    /// Actions of the first segments, `[B, S, act_dim]`.
    pub action_1: Array3<f32>,
    /// Observations of the second segments, `[B, S, obs_dim]`.
    pub obs_2: Array3<f32>,
    /// Actions of the second segments, `[B, S, act_dim]`.
    pub action_2: Array3<f32>,
    /// `y = P(segment 2 preferred)` in `[0, 1]`, `[B]`; ties are 0.5.
    pub label: Array1<f32>,
    /// The constant discount γ used inside segments (no terminal masking, docs/algorithm.md D5).
    pub discount: f32,
}

/// One update's input: replay transitions from D_o and/or feedback from D_p, as segment pairs
/// or as K-way rankings (one kind per batch).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Batch {
    /// Transitions from the unlabelled data D_o (may be absent: D_o = D_p).
    pub replay: Option<Transitions>,
    /// Segment pairs from D_p (absent for reward-supervised learners such as oracle IQL).
    pub preference: Option<PreferenceBatch>,
    /// K-way rankings from D_p, for learners whose preference model ranks
    /// ([`crate::PreferenceModel::as_ranking`]); never together with `preference`.
    pub rankings: Option<RankingBatch>,
}

/// `Ok` when every value is finite, else [`IplError::InvalidValue`] for `what` at the first
/// non-finite value's index (in iteration order: row-major for an array).
pub fn check_finite<'a>(what: &str, values: impl IntoIterator<Item = &'a f32>) -> Result<()> {
    match values.into_iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(index) => Err(IplError::InvalidValue {
            what: what.to_string(),
            index,
            reason: "expected a finite number".to_string(),
        }),
    }
}

impl Transitions {
    /// Number of transitions.
    pub fn len(&self) -> usize {
        self.obs.nrows()
    }

    /// True when the batch holds no transition.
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

    /// Checks that every array has `N` rows, widths agree with `obs`/`action`, and all values
    /// are finite.
    pub fn validate(&self) -> Result<()> {
        let n = self.len();
        let rows = |what: &str, got: usize, want: usize| {
            if got == want {
                Ok(())
            } else {
                Err(IplError::shape(
                    format!("transitions {what}"),
                    format!("{want} rows"),
                    got,
                ))
            }
        };
        rows("action", self.action.nrows(), n)?;
        rows("next_obs", self.next_obs.nrows(), n)?;
        rows("discount", self.discount.len(), n)?;
        if self.next_obs.ncols() != self.obs_dim() {
            return Err(IplError::shape(
                "transitions next_obs",
                format!("[{n}, {}]", self.obs_dim()),
                self.next_obs.shape(),
            ));
        }
        check_finite("transitions obs", &self.obs)?;
        check_finite("transitions action", &self.action)?;
        check_finite("transitions next_obs", &self.next_obs)?;
        check_finite("transitions discount", &self.discount)?;
        if let Some(r) = &self.reward {
            rows("reward", r.len(), n)?;
            check_finite("transitions reward", r)?;
        }
        if let Some(w) = &self.window {
            w.validate(n, self.obs_dim(), self.act_dim())?;
        }
        Ok(())
    }
}

impl PreferenceBatch {
    /// Number of pairs `B`.
    pub fn pairs(&self) -> usize {
        self.obs_1.shape()[0]
    }

    /// Segment length `S` (observations per segment).
    pub fn segment_len(&self) -> usize {
        self.obs_1.shape()[1]
    }

    /// Observation width.
    pub fn obs_dim(&self) -> usize {
        self.obs_1.shape()[2]
    }

    /// Action width.
    pub fn act_dim(&self) -> usize {
        self.action_1.shape()[2]
    }

    /// Checks that both segments share `[B, S, ·]`, the labels are `[B]` in `[0, 1]`, the
    /// discount is in `[0, 1]`, and every value is finite.
    pub fn validate(&self) -> Result<()> {
        let (b, s, o, a) = (
            self.pairs(),
            self.segment_len(),
            self.obs_dim(),
            self.act_dim(),
        );
        let want_obs = [b, s, o];
        let want_act = [b, s, a];
        for (what, got, want) in [
            ("obs_2", self.obs_2.shape(), &want_obs),
            ("action_1", self.action_1.shape(), &want_act),
            ("action_2", self.action_2.shape(), &want_act),
        ] {
            if got != want {
                return Err(IplError::shape(
                    format!("preference batch {what}"),
                    format!("{want:?}"),
                    got,
                ));
            }
        }
        if self.label.len() != b {
            return Err(IplError::shape(
                "preference batch label",
                format!("[{b}]"),
                self.label.shape(),
            ));
        }
        if s < 2 {
            return Err(IplError::shape(
                "preference batch segments",
                "at least 2 steps (one transition)",
                s,
            ));
        }
        check_finite("preference batch obs_1", &self.obs_1)?;
        check_finite("preference batch obs_2", &self.obs_2)?;
        check_finite("preference batch action_1", &self.action_1)?;
        check_finite("preference batch action_2", &self.action_2)?;
        if let Some(index) = self.label.iter().position(|y| !(0.0..=1.0).contains(y)) {
            return Err(IplError::InvalidValue {
                what: "preference batch label".into(),
                index,
                reason: format!(
                    "expected a probability in [0, 1], got {}",
                    self.label[index]
                ),
            });
        }
        if !(0.0..=1.0).contains(&self.discount) {
            return Err(IplError::InvalidValue {
                what: "preference batch discount".into(),
                index: 0,
                reason: format!("expected γ in [0, 1], got {}", self.discount),
            });
        }
        Ok(())
    }
}

impl Batch {
    /// Validates every part and checks that they agree on observation and action widths.
    pub fn validate(&self) -> Result<()> {
        if let Some(r) = &self.replay {
            r.validate()?;
        }
        if let Some(p) = &self.preference {
            p.validate()?;
        }
        if let Some(k) = &self.rankings {
            k.validate()?;
        }
        let feedback = match (&self.preference, &self.rankings) {
            (Some(_), Some(_)) => {
                return Err(IplError::shape(
                    "batch feedback",
                    "segment pairs or rankings, not both",
                    "both",
                ))
            }
            (Some(p), None) => Some(("preference", p.obs_dim(), p.act_dim())),
            (None, Some(k)) => Some(("ranking", k.obs.shape()[3], k.action.shape()[3])),
            (None, None) => None,
        };
        if let (Some(r), Some((what, o, a))) = (&self.replay, feedback) {
            if r.obs_dim() != o || r.act_dim() != a {
                return Err(IplError::shape(
                    format!("replay vs {what} batch"),
                    format!("obs/act widths {o}/{a}"),
                    (r.obs_dim(), r.act_dim()),
                ));
            }
        }
        Ok(())
    }
}

/// A batch of K-way rankings: `B` queries of `K` segments each, with the order a teacher gave.
#[derive(Debug, Clone, PartialEq)]
pub struct RankingBatch {
    /// Observations `[B, K, S, obs_dim]`.
    pub obs: Array4<f32>,
    /// Actions `[B, K, S, act_dim]`.
    pub action: Array4<f32>,
    /// `order[[b, k]]` = index of the segment of query `b` ranked `k`-th, best first `[B, K]`.
    pub order: Array2<usize>,
    /// The constant discount inside segments.
    pub discount: f32,
}

impl RankingBatch {
    /// Checks shapes, that each row of `order` is a permutation of `0..K`, and finiteness.
    pub fn validate(&self) -> Result<()> {
        let [b, k, s, _] = *self.obs.shape() else {
            unreachable!("Array4 has four axes")
        };
        if self.action.shape()[..3] != [b, k, s] {
            return Err(IplError::shape(
                "ranking batch action",
                format!("[{b}, {k}, {s}, act_dim]"),
                self.action.shape(),
            ));
        }
        if self.order.shape() != [b, k] || k < 2 || s < 2 {
            return Err(IplError::shape(
                "ranking batch order",
                format!("[{b}, {k}] with K ≥ 2 and S ≥ 2"),
                self.order.shape(),
            ));
        }
        for (q, row) in self.order.rows().into_iter().enumerate() {
            let mut seen = vec![false; k];
            for &i in row {
                if i >= k || std::mem::replace(&mut seen[i], true) {
                    return Err(IplError::InvalidValue {
                        what: "ranking batch order".into(),
                        index: q,
                        reason: format!("row {q} is not a permutation of 0..{k}: {row}"),
                    });
                }
            }
        }
        for (what, a) in [("obs", &self.obs), ("action", &self.action)] {
            check_finite(&format!("ranking batch {what}"), a)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::s;

    /// `n` transitions (obs width 2, action width 1) with windows of `w` steps, `valid[i]` of
    /// them the trajectory's (numbered from 1) and the rest zero.
    fn with_windows(n: usize, w: usize, valid: Vec<usize>) -> Transitions {
        let mut obs = Array3::from_shape_fn((n, w, 2), |(i, t, k)| (10 * i + t + k + 1) as f32);
        let mut action = Array3::from_shape_fn((n, w, 1), |(i, t, _)| -((10 * i + t + 1) as f32));
        for (i, &v) in valid.iter().enumerate() {
            obs.slice_mut(s![i, ..w - v, ..]).fill(0.0);
            action.slice_mut(s![i, ..w - v, ..]).fill(0.0);
        }
        Transitions {
            obs: Array2::zeros((n, 2)),
            action: Array2::zeros((n, 1)),
            next_obs: Array2::zeros((n, 2)),
            discount: Array1::zeros(n),
            reward: None,
            window: Some(Windows { obs, action, valid }),
        }
    }

    fn what(t: &Transitions) -> String {
        match t.validate() {
            Err(IplError::Shape { what, .. }) | Err(IplError::InvalidValue { what, .. }) => what,
            other => panic!("expected a shape or value error, got {other:?}"),
        }
    }

    #[test]
    fn windows_are_checked_against_their_transitions() {
        assert!(with_windows(2, 3, vec![3, 1]).validate().is_ok());
        let mut t = with_windows(2, 3, vec![3, 1]);
        t.window.as_mut().unwrap().valid = vec![0, 1];
        assert_eq!(what(&t), "transitions window valid");
        t.window.as_mut().unwrap().valid = vec![3, 4];
        assert_eq!(what(&t), "transitions window valid");
        t.window.as_mut().unwrap().valid = vec![3];
        assert_eq!(what(&t), "transitions window valid");
        // the second window's padding (its first two steps) must be zero
        let mut t = with_windows(2, 3, vec![3, 1]);
        t.window.as_mut().unwrap().action[[1, 1, 0]] = 0.5;
        assert_eq!(what(&t), "transitions window padding");
        let mut t = with_windows(2, 3, vec![3, 1]);
        t.window.as_mut().unwrap().action = Array3::zeros((2, 3, 2));
        assert_eq!(what(&t), "transitions window action");
        let mut t = with_windows(2, 3, vec![3, 1]);
        t.window.as_mut().unwrap().obs = Array3::zeros((3, 3, 2));
        assert_eq!(what(&t), "transitions window obs");
        let mut t = with_windows(2, 3, vec![3, 1]);
        t.window.as_mut().unwrap().obs[[0, 2, 1]] = f32::NAN;
        assert_eq!(what(&t), "transitions window obs");
    }
}
