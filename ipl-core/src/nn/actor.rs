//! The Gaussian actor of the reference: `N(tanh(MLP(s)), exp(log_std))` with a learned,
//! state-independent `log_std` (initialised to 0) clamped to `[LOG_STD_MIN, LOG_STD_MAX]`.

use super::mlp::{Mlp, OutputActivation};
use super::tensor::{backend_err, t2, zeros3, Cpu, GradTape, T0, T1, T2, T3};
use crate::error::{IplError, Result};
use dfdx::prelude::*;
use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;

/// Lower clamp of the actor's log standard deviation.
pub const LOG_STD_MIN: f32 = -5.0;
/// Upper clamp of the actor's log standard deviation.
pub const LOG_STD_MAX: f32 = 2.0;

/// Diagonal Gaussian policy with a tanh mean and a state-independent log-std vector.
#[derive(Debug, Clone)]
pub struct GaussianActor {
    /// The mean network (ensemble 1, tanh output).
    pub mean: Mlp,
    /// `log_std`, stored as `[1, 1, act_dim]` so every parameter has the same rank.
    pub log_std: T3,
}

impl GaussianActor {
    /// Builds the actor `obs_dim → hidden → act_dim`.
    pub fn new(
        dev: &Cpu,
        obs_dim: usize,
        hidden: &[usize],
        act_dim: usize,
        rng: &mut impl Rng,
    ) -> Result<Self> {
        let dims: Vec<usize> = std::iter::once(obs_dim)
            .chain(hidden.iter().copied())
            .chain(std::iter::once(act_dim))
            .collect();
        Ok(Self {
            mean: Mlp::new(dev, 1, &dims, OutputActivation::Tanh, rng)?,
            log_std: zeros3(dev, (1, 1, act_dim)),
        })
    }

    /// Action width.
    pub fn act_dim(&self) -> usize {
        self.mean.out_dim()
    }

    /// Number of scalar parameters (mean network + log-std vector).
    pub fn num_params(&self) -> usize {
        self.mean.num_params() + self.act_dim()
    }

    /// Mutable parameters: the mean network's, then `log_std`.
    pub fn params_mut(&mut self) -> Vec<&mut T3> {
        let mut p = self.mean.params_mut();
        p.push(&mut self.log_std);
        p
    }

    /// The mean action `tanh(MLP(s))` for `obs` rows `[B, obs_dim]` → row-major `[B, act_dim]`.
    pub fn mean_action(&self, dev: &Cpu, obs: &[f32], batch: usize) -> Result<Vec<f32>> {
        let x = self.mean.shared_input(dev, obs, batch)?;
        Ok(self.mean.forward(x)?.as_vec())
    }

    /// The clamped standard deviations, one per action dimension.
    pub fn std(&self) -> Vec<f32> {
        self.log_std
            .as_vec()
            .into_iter()
            .map(|l| l.clamp(LOG_STD_MIN, LOG_STD_MAX).exp())
            .collect()
    }

    /// Samples `a = μ(s) + σ·ε` with ε drawn from `rng` (not clipped, as in the reference).
    pub fn sample(
        &self,
        dev: &Cpu,
        obs: &[f32],
        batch: usize,
        rng: &mut impl Rng,
    ) -> Result<Vec<f32>> {
        let mut a = self.mean_action(dev, obs, batch)?;
        let std = self.std();
        let k = std.len();
        for (i, v) in a.iter_mut().enumerate() {
            let eps: f32 = rng.sample(StandardNormal);
            *v += std[i % k] * eps;
        }
        Ok(a)
    }

    /// Samples `a = μ(s) + σ·ε` as [`GaussianActor::sample`] does (the same draws from `rng`, in
    /// the same order) and also returns `log π(a|s) = Σ_j (−½ε_j² − log σ_j − ½ log 2π)`, the
    /// log-density of the plain (non-squashed) Gaussian.
    pub fn sample_with_log_prob(
        &self,
        dev: &Cpu,
        obs: &[f32],
        batch: usize,
        rng: &mut impl Rng,
    ) -> Result<(Vec<f32>, Vec<f32>)> {
        let mut a = self.mean_action(dev, obs, batch)?;
        let log_std: Vec<f32> = self
            .log_std
            .as_vec()
            .into_iter()
            .map(|l| l.clamp(LOG_STD_MIN, LOG_STD_MAX))
            .collect();
        let k = log_std.len();
        let base = -log_std.iter().sum::<f32>() - k as f32 * half_log_2pi();
        let mut log_prob = vec![base; batch];
        for (i, v) in a.iter_mut().enumerate() {
            let eps: f32 = rng.sample(StandardNormal);
            *v += log_std[i % k].exp() * eps;
            log_prob[i / k] -= 0.5 * eps * eps;
        }
        Ok((a, log_prob))
    }

    /// `log π(a_i|s_i)` of given actions `[B, act_dim]` under the plain Gaussian, without gradient.
    pub fn log_prob(
        &self,
        dev: &Cpu,
        obs: &[f32],
        actions: &[f32],
        batch: usize,
    ) -> Result<Vec<f32>> {
        let a_dim = self.act_dim();
        if actions.len() != batch * a_dim {
            return Err(IplError::shape(
                "log_prob actions",
                format!("[{batch}, {a_dim}]"),
                actions.len(),
            ));
        }
        let mu = self.mean_action(dev, obs, batch)?;
        let log_std: Vec<f32> = self
            .log_std
            .as_vec()
            .into_iter()
            .map(|l| l.clamp(LOG_STD_MIN, LOG_STD_MAX))
            .collect();
        Ok((0..batch)
            .map(|i| {
                (0..a_dim)
                    .map(|j| {
                        let z = (actions[i * a_dim + j] - mu[i * a_dim + j]) / log_std[j].exp();
                        -0.5 * z * z - log_std[j] - half_log_2pi()
                    })
                    .sum()
            })
            .collect())
    }

    /// SAC's reparameterised actor loss `Σ_i c_i·[α·log π(ã_i|s_i) − mean_e Q_e(s_i, ã_i)]`
    /// with `ã = μ(s) + σ·ε`, recorded on a fresh tape; also returns `log π(ã_i|s_i)` `[B]`.
    ///
    /// `obs` is `[B, obs_dim]`, `eps` the standard-normal draws `[B, act_dim]`, `coeffs` the
    /// averaging coefficients `[B]` (e.g. `1/B`, or the D_p/D_o weights). The critic sees
    /// `concat(s, ã)` along the feature axis, replicated across its ensemble, with `s` a
    /// constant and `ã` taped, so the loss reaches the actor's mean network and `log_std`
    /// through `ã` (and `log_std` through `log π` as well). With `action_bound = Some(b)` the
    /// critic sees `clamp(ã, −b, b)` instead (zero gradient where the clamp is active);
    /// `log π(ã)` is always of the unclamped sample. The critic's parameters get gradients
    /// too; the caller steps only the actor. With `min_over_critics` the critic term is
    /// `min_e Q_e(s_i, ã_i)` (its gradient reaches the smallest member only).
    #[allow(clippy::too_many_arguments)]
    pub fn reparameterized_loss(
        &self,
        dev: &Cpu,
        obs: &[f32],
        eps: &[f32],
        critic: &Mlp,
        alpha: f32,
        action_bound: Option<f32>,
        min_over_critics: bool,
        coeffs: &[f32],
    ) -> Result<(T0<GradTape>, Vec<f32>)> {
        let b = coeffs.len();
        let (obs_dim, a_dim) = (self.mean.in_dim(), self.act_dim());
        if obs.len() != b * obs_dim || eps.len() != b * a_dim || b == 0 {
            return Err(IplError::shape(
                "reparameterized_loss obs/eps",
                format!("[{b}, {obs_dim}] and [{b}, {a_dim}] with B ≥ 1"),
                (obs.len(), eps.len()),
            ));
        }
        if critic.in_dim() != obs_dim + a_dim || critic.out_dim() != 1 {
            return Err(IplError::shape(
                "reparameterized_loss critic",
                format!("{} inputs, 1 output", obs_dim + a_dim),
                (critic.in_dim(), critic.out_dim()),
            ));
        }
        let x = self.mean.shared_input(dev, obs, b)?.retaped::<GradTape>();
        let mu = self
            .mean
            .forward(x)?
            .try_reshape_like(&(b, a_dim))
            .map_err(backend_err)?;
        let ls = self
            .log_std
            .retaped::<GradTape>()
            .try_reshape_like(&(a_dim,))
            .and_then(|l| l.try_clamp(LOG_STD_MIN, LOG_STD_MAX))
            .map_err(backend_err)?;
        let ls_logp = ls.with_empty_tape();
        let std_b = ls
            .try_exp()
            .and_then(|s| s.try_broadcast_like::<_, Axis<0>>(&(b, a_dim)))
            .map_err(backend_err)?;
        let noise = std_b
            .try_mul(t2(dev, eps.to_vec(), b, a_dim)?)
            .map_err(backend_err)?;
        let a_tilde = mu.try_add(noise).map_err(backend_err)?;
        let a_critic = match action_bound {
            Some(bound) => a_tilde.try_clamp(-bound, bound).map_err(backend_err)?,
            None => a_tilde,
        };
        // log π(ã) = Σ_j (−½ε_j² − ½ log 2π) − Σ_j log σ_j: (ã − μ)/σ = ε exactly
        let consts: Vec<f32> = eps
            .chunks_exact(a_dim)
            .map(|e| e.iter().map(|v| -0.5 * v * v - half_log_2pi()).sum())
            .collect();
        let log_prob: T1<GradTape> = ls_logp
            .try_broadcast_like::<_, Axis<0>>(&(b, a_dim))
            .and_then(|l| l.try_sum::<_, Axis<1>>())
            .and_then(|l| l.try_negate())
            .and_then(|l| l.try_add(super::tensor::t1(dev, consts)))
            .map_err(backend_err)?;
        let log_prob_values = log_prob.as_vec();
        // Q_e(s, ã): constant s, taped ã, one copy per ensemble member
        let e = critic.ensemble();
        let s = t2(dev, obs.to_vec(), b, obs_dim)?.retaped::<GradTape>();
        let sa = (s, a_critic)
            .try_concat_along(Axis::<1>)
            .map_err(backend_err)?;
        let d = obs_dim + a_dim;
        let sa = sa
            .try_broadcast_like::<_, Axis<0>>(&(e, b, d))
            .map_err(backend_err)?;
        let q = critic
            .forward(sa)?
            .try_reshape_like(&(e, b))
            .map_err(backend_err)?;
        let q_reduced: T1<GradTape> = if min_over_critics {
            q.try_min::<_, Axis<0>>()
        } else {
            q.try_mean::<_, Axis<0>>()
        }
        .map_err(backend_err)?;
        let loss = log_prob
            .try_mul(alpha)
            .and_then(|l| l.try_sub(q_reduced))
            .and_then(|l| l.try_mul(super::tensor::t1(dev, coeffs.to_vec())))
            .and_then(|l| l.try_sum())
            .map_err(backend_err)?;
        Ok((loss, log_prob_values))
    }

    /// Weighted negative log-likelihood `Σ_i c_i · (−log π(a_i | s_i))`, recorded on a fresh tape.
    ///
    /// `coeffs` folds the advantage weights and the D_p/D_o averaging into one vector, so the
    /// caller decides what kind of mean this is.
    pub fn weighted_nll(
        &self,
        dev: &Cpu,
        obs: &[f32],
        actions: &[f32],
        coeffs: Vec<f32>,
    ) -> Result<T0<GradTape>> {
        // p = 0 draws nothing from the RNG
        let mut unused = super::checkpoint::Rng::seed_from_u64(0);
        self.weighted_nll_dropout(dev, obs, actions, coeffs, 0.0, &mut unused)
    }

    /// [`GaussianActor::weighted_nll`] with dropout `p` on the mean network's hidden layers
    /// ([`Mlp::forward_dropout`], masks from `rng`): the actor's training step.
    pub fn weighted_nll_dropout(
        &self,
        dev: &Cpu,
        obs: &[f32],
        actions: &[f32],
        coeffs: Vec<f32>,
        p: f32,
        rng: &mut impl Rng,
    ) -> Result<T0<GradTape>> {
        let b = coeffs.len();
        let a_dim = self.act_dim();
        let x = self.mean.shared_input(dev, obs, b)?.retaped::<GradTape>();
        let mu = self
            .mean
            .forward_dropout(x, p, rng)?
            .try_reshape_like(&(b, a_dim))
            .map_err(backend_err)?;
        let log_std = self
            .log_std
            .retaped::<GradTape>()
            .try_reshape_like(&(a_dim,))
            .map_err(backend_err)?;
        gaussian_nll(mu, log_std, actions, coeffs)
    }
}

/// `½ log 2π`, the constant of the Gaussian log-density.
fn half_log_2pi() -> f32 {
    0.5 * (2.0 * std::f32::consts::PI).ln()
}

/// `Σ_i c_i · (−Σ_j log N(a_ij; μ_ij, σ_j))` with `σ = exp(clamp(log_std, LOG_STD_MIN,
/// LOG_STD_MAX))`: the behaviour-cloning term of advantage-weighted regression.
pub fn gaussian_nll(
    mu: T2<GradTape>,
    log_std: T1<GradTape>,
    actions: &[f32],
    coeffs: Vec<f32>,
) -> Result<T0<GradTape>> {
    let dev = mu.device().clone();
    let (b, a_dim) = *mu.shape();
    let ls = log_std
        .try_clamp(LOG_STD_MIN, LOG_STD_MAX)
        .map_err(backend_err)?;
    let ls_b = ls
        .with_empty_tape()
        .try_broadcast_like::<_, Axis<0>>(&(b, a_dim))
        .map_err(backend_err)?;
    let inv_std = ls
        .try_negate()
        .and_then(|t| t.try_exp())
        .and_then(|t| t.try_broadcast_like::<_, Axis<0>>(&(b, a_dim)))
        .map_err(backend_err)?;
    let z = mu
        .try_sub(t2(&dev, actions.to_vec(), b, a_dim)?)
        .and_then(|d| d.try_mul(inv_std))
        .map_err(backend_err)?;
    // −log N(a; μ, σ) per dimension = ½z² + log σ + ½ log 2π
    let nll_dims = z
        .try_square()
        .and_then(|t| t.try_mul(0.5))
        .and_then(|t| t.try_add(ls_b))
        .and_then(|t| t.try_add(half_log_2pi()))
        .map_err(backend_err)?;
    let nll: T1<GradTape> = nll_dims.try_sum::<_, Axis<1>>().map_err(backend_err)?;
    let c = super::tensor::t1(&dev, coeffs);
    nll.try_mul(c)
        .and_then(|t| t.try_sum())
        .map_err(backend_err)
}
