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
        let dims = super::mlp::layer_dims(obs_dim, hidden, act_dim);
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

    /// `log π(a_i|s_i)` of given actions `[B, act_dim]` under the plain Gaussian, without gradient.
    pub fn log_prob(
        &self,
        dev: &Cpu,
        obs: &[f32],
        actions: &[f32],
        batch: usize,
    ) -> Result<Vec<f32>> {
        let a_dim = self.act_dim();
        check_action_rows(actions, batch, a_dim)?;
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
pub(super) fn half_log_2pi() -> f32 {
    0.5 * (2.0 * std::f32::consts::PI).ln()
}

/// The shape check of either actor's `log_prob`: `actions` must be `[batch, a_dim]`.
pub(super) fn check_action_rows(actions: &[f32], batch: usize, a_dim: usize) -> Result<()> {
    if actions.len() == batch * a_dim {
        return Ok(());
    }
    Err(IplError::shape(
        "log_prob actions",
        format!("[{batch}, {a_dim}]"),
        actions.len(),
    ))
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
