//! Regularisers ψ over implicit rewards, which make the preference loss's optimum unique.

use crate::error::Result;
use crate::layout::Layout;
use crate::nn::{backend_err, t2, GradTape, T0, T2};
use dfdx::prelude::*;

/// ψ(r): a convex penalty on the implicit rewards of one update. The learner multiplies it by λ.
///
/// A plain mean of `|r|` (no D_p/D_o weighting), written against the taped tensors the learner
/// passes:
///
/// ```
/// use ipl_core::nn::dfdx::prelude::*;
/// use ipl_core::nn::{backend_err, GradTape, T0, T2};
/// use ipl_core::{Layout, Regularizer, Result};
///
/// struct MeanAbs;
///
/// impl Regularizer for MeanAbs {
///     fn penalty(&self, rewards: T2<GradTape>, _: &Layout) -> Result<T0<GradTape>> {
///         rewards.try_abs().and_then(|a| a.try_mean()).map_err(backend_err)
///     }
/// }
///
/// let dev = ipl_core::nn::Cpu::default();
/// let r = ipl_core::nn::t2(&dev, vec![1.0, -3.0], 1, 2)?.retaped::<GradTape>();
/// let layout = Layout::pairs(1, 1, 0); // one pair of one-step segments
/// assert_eq!(MeanAbs.penalty(r, &layout)?.array(), 2.0);
/// # Ok::<(), ipl_core::IplError>(())
/// ```
pub trait Regularizer {
    /// ψ of `rewards` `[E, N]` laid out as `layout` (D_p columns first, then D_o).
    fn penalty(&self, rewards: T2<GradTape>, layout: &Layout) -> Result<T0<GradTape>>;
}

impl<R: Regularizer + ?Sized> Regularizer for Box<R> {
    fn penalty(&self, rewards: T2<GradTape>, layout: &Layout) -> Result<T0<GradTape>> {
        (**self).penalty(rewards, layout)
    }
}

/// The L2 (χ²) regulariser `ψ(r) = (1 − w)·mean_{D_p}(r²) + w·mean_{D_o}(r²)`, means taken over the
/// critic ensemble too; without a replay weight (or replay data) the plain mean of `r²`
/// (docs/algorithm.md §2.5).
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct L2 {
    /// The weight `w` of D_o in the average (the reference's `chi2_replay_weight`).
    pub replay_weight: Option<f32>,
}

impl Regularizer for L2 {
    fn penalty(&self, rewards: T2<GradTape>, layout: &Layout) -> Result<T0<GradTape>> {
        let (e, n) = *rewards.shape();
        let dev = rewards.device().clone();
        let u = layout.mean_weights(self.replay_weight);
        let coeff: Vec<f32> = (0..e)
            .flat_map(|_| u.iter().map(|v| v / e as f32))
            .collect();
        let coeff = t2(&dev, coeff, e, n)?;
        rewards
            .try_square()
            .and_then(|r| r.try_mul(coeff))
            .and_then(|r| r.try_sum())
            .map_err(backend_err)
    }
}
