//! Preference models: how per-step rewards of two segments explain a label.

use crate::error::{IplError, Result};
use crate::layout::Layout;
use crate::losses::bce_with_logits_mean;
use crate::nn::{backend_err, t2, GradTape, T0, T2};
use dfdx::prelude::*;

/// A preference model turns per-step (implicit) rewards into a loss against the labels.
pub trait PreferenceModel {
    /// Loss of `rewards` `[E, N]` (one row per critic, columns as in `layout`) against the labels
    /// `y = P(segment 2 preferred)` `[B]`. Returns the taped mean loss and the per-critic logits
    /// `[E·B]` (row-major) for metrics.
    fn loss(
        &self,
        rewards: T2<GradTape>,
        layout: &Layout,
        labels: &[f32],
    ) -> Result<(T0<GradTape>, Vec<f32>)>;
}

/// Bradley-Terry over undiscounted segment sums: `logit = Σ_t r(seg2) − Σ_t r(seg1)`, BCE with
/// logits on soft labels, averaged over critics and pairs (docs/algorithm.md §2.4).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct BradleyTerry;

impl BradleyTerry {
    /// The `[N, B]` matrix `M` with `r·M = Σ r(seg2) − Σ r(seg1)`: one matmul gives every
    /// pair's logit, for every critic at once (replay columns get zero rows).
    fn segment_difference(layout: &Layout) -> Vec<f32> {
        let b = layout.queries;
        let mut m = vec![0f32; layout.len() * b];
        for pair in 0..b {
            for step in 0..layout.steps {
                m[layout.column(pair, 0, step) * b + pair] = -1.0;
                m[layout.column(pair, 1, step) * b + pair] = 1.0;
            }
        }
        m
    }
}

impl PreferenceModel for BradleyTerry {
    fn loss(
        &self,
        rewards: T2<GradTape>,
        layout: &Layout,
        labels: &[f32],
    ) -> Result<(T0<GradTape>, Vec<f32>)> {
        let (e, n) = *rewards.shape();
        if n != layout.len() || labels.len() != layout.queries || layout.segments != 2 {
            return Err(IplError::shape(
                "Bradley-Terry rewards/labels",
                format!(
                    "[E, {}] and [{}] for segment pairs",
                    layout.len(),
                    layout.queries
                ),
                (e, n, labels.len()),
            ));
        }
        let dev = rewards.device().clone();
        let b = layout.queries;
        let m = t2(&dev, Self::segment_difference(layout), n, b)?;
        let logits = rewards.try_matmul(m).map_err(backend_err)?;
        let logit_values = logits.as_vec();
        let y: Vec<f32> = (0..e).flat_map(|_| labels.iter().copied()).collect();
        let flat = logits.try_reshape_like(&(e * b,)).map_err(backend_err)?;
        Ok((bce_with_logits_mean(flat, &y, &dev)?, logit_values))
    }
}
