//! K-way ranking datasets: queries of K segments with the order a teacher gave them.

use ipl_core::{IplError, RankingBatch, Result};
use ndarray::{s, Array2, Array4, Axis};

/// `N` queries of `K` segments of `L` steps, with `order[[n, k]]` = the segment ranked `k`-th
/// (best first).
#[derive(Debug, Clone, PartialEq)]
pub struct RankingDataset {
    obs: Array4<f32>,
    action: Array4<f32>,
    order: Array2<usize>,
}

impl RankingDataset {
    /// Validates shapes (`[N, K, L, ·]`, `order [N, K]`, N ≥ 1, K ≥ 2, L ≥ 2), that every order row
    /// is a permutation, and finiteness.
    pub fn new(obs: Array4<f32>, action: Array4<f32>, order: Array2<usize>) -> Result<Self> {
        if obs.shape()[0] == 0 {
            return Err(IplError::shape("ranking dataset", "at least one query", 0));
        }
        for (what, a) in [("obs", &obs), ("action", &action)] {
            if a.shape()[3] == 0 {
                return Err(IplError::shape(
                    format!("ranking dataset {what}"),
                    crate::preference::ZERO_WIDTH,
                    a.shape(),
                ));
            }
        }
        RankingBatch {
            obs: obs.clone(),
            action: action.clone(),
            order: order.clone(),
            discount: 1.0,
        }
        .validate()?;
        Ok(Self { obs, action, order })
    }

    /// Number of queries `N`.
    pub fn len(&self) -> usize {
        self.obs.shape()[0]
    }

    /// True when empty (never, after validation).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Segments per query `K`.
    pub fn segments(&self) -> usize {
        self.obs.shape()[1]
    }

    /// Steps per segment `L`.
    pub fn segment_len(&self) -> usize {
        self.obs.shape()[2]
    }

    /// The orders `[N, K]`.
    pub fn order(&self) -> &Array2<usize> {
        &self.order
    }

    /// Observations `[N, K, L, obs_dim]`.
    pub fn obs(&self) -> &Array4<f32> {
        &self.obs
    }

    /// Actions `[N, K, L, act_dim]`.
    pub fn action(&self) -> &Array4<f32> {
        &self.action
    }

    /// Observation width.
    pub fn obs_dim(&self) -> usize {
        self.obs.shape()[3]
    }

    /// Action width.
    pub fn act_dim(&self) -> usize {
        self.action.shape()[3]
    }

    /// The first `k` queries (the data-scaling experiments); errors when `k` is 0 or above
    /// [`RankingDataset::len`].
    pub fn with_capacity(self, k: usize) -> Result<Self> {
        if k == 0 || k > self.len() {
            return Err(IplError::config(
                "data.capacity",
                format!(
                    "must be in 1..={} (the queries in the file), got {k}",
                    self.len()
                ),
            ));
        }
        Ok(Self {
            obs: self.obs.slice(s![..k, .., .., ..]).to_owned(),
            action: self.action.slice(s![..k, .., .., ..]).to_owned(),
            order: self.order.slice(s![..k, ..]).to_owned(),
        })
    }

    /// Actions clamped to `±bound` (what loaders do after validation, as for pairs).
    pub(crate) fn with_clipped_actions(mut self, bound: f32) -> Self {
        self.action.mapv_inplace(|v| v.clamp(-bound, bound));
        self
    }

    /// The queries `indices`, cut to the window `[start, start + len)`, as a batch.
    pub fn batch(
        &self,
        indices: &[usize],
        start: usize,
        len: usize,
        discount: f32,
    ) -> Result<RankingBatch> {
        if len < 2 || start + len > self.segment_len() {
            return Err(IplError::config(
                "ranking.window",
                format!(
                    "[{start}, {}) must lie in [0, {}) with length ≥ 2",
                    start + len,
                    self.segment_len()
                ),
            ));
        }
        if let Some(&i) = indices.iter().find(|&&i| i >= self.len()) {
            return Err(IplError::InvalidValue {
                what: "ranking query index".into(),
                index: i,
                reason: format!("only {} queries", self.len()),
            });
        }
        Ok(self.batch_unchecked(indices, start, len, discount))
    }

    /// [`RankingDataset::batch`] for indices and a window the caller has checked (the sampler).
    pub(crate) fn batch_unchecked(
        &self,
        indices: &[usize],
        start: usize,
        len: usize,
        discount: f32,
    ) -> RankingBatch {
        let cut = |a: &Array4<f32>| {
            a.select(Axis(0), indices)
                .slice(s![.., .., start..start + len, ..])
                .to_owned()
        };
        RankingBatch {
            obs: cut(&self.obs),
            action: cut(&self.action),
            order: self.order.select(Axis(0), indices),
            discount,
        }
    }
}
