//! Loss pieces shared by the backends and learners. Each is checked against numpy fixtures in
//! `tests/loss_fixtures.rs`.

use crate::error::Result;
use crate::nn::{backend_err, t1, Cpu, GradTape, T0, T1};
use dfdx::prelude::*;

/// Expectile weights `|τ − 1[target − pred < 0]|` (IQL's asymmetric L2).
pub fn expectile_weights(pred: &[f32], target: &[f32], tau: f32) -> Vec<f32> {
    pred.iter()
        .zip(target)
        .map(|(p, t)| if t - p < 0.0 { 1.0 - tau } else { tau })
        .collect()
}

/// `Σ_i u_i · |τ − 1[t_i − v_i < 0]| · (t_i − v_i)²` for a taped prediction `v` `[N]`, where `u`
/// holds the averaging coefficients ([`crate::Layout::mean_weights`]).
pub fn expectile_loss(
    pred: T1<GradTape>,
    target: &[f32],
    tau: f32,
    u: &[f32],
) -> Result<T0<GradTape>> {
    let dev = pred.device().clone();
    let values = pred.as_vec();
    let coeff: Vec<f32> = expectile_weights(&values, target, tau)
        .iter()
        .zip(u)
        .map(|(w, u)| w * u)
        .collect();
    pred.try_sub(t1(&dev, target.to_vec()))
        .and_then(|d| d.try_square())
        .and_then(|d| d.try_mul(t1(&dev, coeff)))
        .and_then(|d| d.try_sum())
        .map_err(backend_err)
}

/// Advantage-weighted-regression weights `min(exp(β·A), clip)` (β the paper's inverse
/// temperature, docs/algorithm.md D7).
pub fn awr_weights(advantages: &[f32], beta: f32, clip: f32) -> Vec<f32> {
    advantages
        .iter()
        .map(|a| (beta * a).exp().min(clip))
        .collect()
}

/// Clamps `V(s')` to `±1/(c·(1 − γ_i))` element-wise (the reference's target clipping; `c` is the
/// regulariser weight λ). A zero discount gives the bound `1/c`.
pub fn clip_next_value(v_next: &mut [f32], discount: &[f32], coeff: f32) {
    for (v, g) in v_next.iter_mut().zip(discount) {
        let lim = 1.0 / (coeff * (1.0 - g));
        *v = v.clamp(-lim, lim);
    }
}

/// Binary cross-entropy with logits against soft labels, averaged over every element.
pub fn bce_with_logits_mean(
    logits: T1<GradTape>,
    labels: &[f32],
    dev: &Cpu,
) -> Result<T0<GradTape>> {
    logits
        .try_bce_with_logits(t1(dev, labels.to_vec()))
        .and_then(|l| l.try_mean())
        .map_err(backend_err)
}

/// XQL's Gumbel regression with the XQL authors' batch rescaling (docs/algorithm.md §3.2):
/// `Σ_i u_i·(e^{z_i} − z_i − 1)·e^{−m}` with `z = min((t − v)/α, max_z)` for a taped
/// prediction `v` `[N]` and `m = max(max_i z_i, −1)` held constant (no gradient through the
/// scale). The rescaling keeps the loss and its gradient of order one however large the batch's
/// largest `z`; clipping `z` from above keeps the exponential finite (gradient 0 where the clip is active,
/// as `torch.clamp`).
pub fn linex_loss(
    pred: T1<GradTape>,
    target: &[f32],
    alpha: f32,
    max_z: f32,
    u: &[f32],
) -> Result<T0<GradTape>> {
    let dev = pred.device().clone();
    let z = pred
        .try_negate()
        .and_then(|v| v.try_add(t1(&dev, target.to_vec())))
        .and_then(|d| d.try_div(alpha))
        .and_then(|z| z.try_clamp(f32::NEG_INFINITY, max_z))
        .map_err(backend_err)?;
    let z_max = z.as_vec().into_iter().fold(f32::NEG_INFINITY, f32::max);
    let scale = (-z_max.max(-1.0)).exp();
    let coeff: Vec<f32> = u.iter().map(|u| u * scale).collect();
    // `z` feeds two terms; the second takes an empty tape of its own so the tape is not
    // duplicated, and dfdx still sums both terms' gradients into `z`'s id.
    let z2 = z.with_empty_tape();
    z.try_exp()
        .and_then(|e| e.try_sub(z2))
        .and_then(|d| d.try_sub(1.0))
        .and_then(|d| d.try_mul(t1(&dev, coeff)))
        .and_then(|d| d.try_sum())
        .map_err(backend_err)
}
