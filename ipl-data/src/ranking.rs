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
        let cut = |a: &Array4<f32>| {
            a.select(Axis(0), indices)
                .slice(s![.., .., start..start + len, ..])
                .to_owned()
        };
        Ok(RankingBatch {
            obs: cut(&self.obs),
            action: cut(&self.action),
            order: self.order.select(Axis(0), indices),
            discount,
        })
    }
}
