//! The SAC actor of the authors' online configs (docs/algorithm.md §3.4): a tanh-squashed
//! diagonal Gaussian whose mean and log standard deviation both come from the network.
//!
//! The network maps `s` to `[μ(s), ℓ(s)]` (`2·|A|` outputs, no output activation);
//! `log σ(s) = LOG_STD_MIN + ½(LOG_STD_MAX − LOG_STD_MIN)·(tanh ℓ(s) + 1)` keeps it inside the
//! bounds smoothly, and an action is `a = tanh(u)` with `u ~ N(μ(s), σ(s)²)`, so every sample lies
//! in `(−1, 1)`. Its density carries the change of variables:
//! `log π(a|s) = Σ_j [log N(u_j; μ_j, σ_j) − log(1 − tanh² u_j)]`, with
//! `log(1 − tanh² u) = 2·(log 2 − |u| − log(1 + e^{−2|u|}))`, a form that neither overflows nor
//! loses the correction where `tanh u` rounds to ±1.

use super::actor::{check_action_rows, half_log_2pi, LOG_STD_MAX, LOG_STD_MIN};
use super::mlp::{Mlp, OutputActivation};
use super::tensor::{backend_err, t1, t2, Cpu, GradTape, T0, T1, T2};
use crate::error::{IplError, Result};
use dfdx::prelude::*;
use rand::Rng;
use rand_distr::StandardNormal;

/// Tanh-squashed Gaussian policy with a state-dependent log σ (the usual SAC actor).
#[derive(Debug, Clone)]
pub struct SquashedActor {
    /// The network `s → [μ(s), ℓ(s)]` (ensemble 1, `2·act_dim` outputs, identity output).
    pub net: Mlp,
}

/// Half the width of the log-σ range: `log σ = LOG_STD_MIN + HALF_RANGE·(tanh ℓ + 1)`.
const HALF_RANGE: f32 = 0.5 * (LOG_STD_MAX - LOG_STD_MIN);

/// `log σ` from the raw network output `ℓ`.
fn log_std_of(raw: f32) -> f32 {
    LOG_STD_MIN + HALF_RANGE * (raw.tanh() + 1.0)
}

/// `log(1 − tanh² u)` in the stable form of the module docs.
fn log_one_minus_tanh_sq(u: f32) -> f32 {
    2.0 * (std::f32::consts::LN_2 - u.abs() - (-2.0 * u.abs()).exp().ln_1p())
}

impl SquashedActor {
    /// Builds the actor `obs_dim → hidden → 2·act_dim`.
    pub fn new(
        dev: &Cpu,
        obs_dim: usize,
        hidden: &[usize],
        act_dim: usize,
        rng: &mut impl Rng,
    ) -> Result<Self> {
        let dims = super::mlp::layer_dims(obs_dim, hidden, 2 * act_dim);
        Ok(Self {
            net: Mlp::new(dev, 1, &dims, OutputActivation::Identity, rng)?,
        })
    }

    /// Action width.
    pub fn act_dim(&self) -> usize {
        self.net.out_dim() / 2
    }

    /// Number of scalar parameters (the network's).
    pub fn num_params(&self) -> usize {
        self.net.num_params()
    }

    /// `μ(s)` and `log σ(s)` for `obs` rows `[B, obs_dim]`, each row-major `[B, act_dim]`.
    pub fn heads(&self, dev: &Cpu, obs: &[f32], batch: usize) -> Result<(Vec<f32>, Vec<f32>)> {
        let out = self
            .net
            .forward(self.net.shared_input(dev, obs, batch)?)?
            .as_vec();
        let a = self.act_dim();
        let mut mu = Vec::with_capacity(batch * a);
        let mut log_std = Vec::with_capacity(batch * a);
        for row in out.chunks_exact(2 * a) {
            mu.extend_from_slice(&row[..a]);
            log_std.extend(row[a..].iter().map(|&l| log_std_of(l)));
        }
        Ok((mu, log_std))
    }

    /// The deterministic action `tanh(μ(s))` for `obs` rows `[B, obs_dim]` → `[B, act_dim]`.
    pub fn mean_action(&self, dev: &Cpu, obs: &[f32], batch: usize) -> Result<Vec<f32>> {
        let (mu, _) = self.heads(dev, obs, batch)?;
        Ok(mu.into_iter().map(f32::tanh).collect())
    }

    /// Samples `a = tanh(μ(s) + σ(s)·ε)` with ε drawn from `rng`, one per entry, row-major.
    pub fn sample(
        &self,
        dev: &Cpu,
        obs: &[f32],
        batch: usize,
        rng: &mut impl Rng,
    ) -> Result<Vec<f32>> {
        Ok(self.sample_with_log_prob(dev, obs, batch, rng)?.0)
    }

    /// Samples as [`SquashedActor::sample`] does (the same draws, in the same order) and also
    /// returns `log π(a_i|s_i)`, computed from the pre-squash sample `u` (exact even where
    /// `tanh u` rounds to ±1).
    pub fn sample_with_log_prob(
        &self,
        dev: &Cpu,
        obs: &[f32],
        batch: usize,
        rng: &mut impl Rng,
    ) -> Result<(Vec<f32>, Vec<f32>)> {
        let (mu, log_std) = self.heads(dev, obs, batch)?;
        let a = self.act_dim();
        let mut log_prob = vec![0.0f32; batch];
        let actions = (0..batch * a)
            .map(|k| {
                let eps: f32 = rng.sample(StandardNormal);
                let u = mu[k] + log_std[k].exp() * eps;
                log_prob[k / a] +=
                    -0.5 * eps * eps - log_std[k] - half_log_2pi() - log_one_minus_tanh_sq(u);
                u.tanh()
            })
            .collect();
        Ok((actions, log_prob))
    }

    /// `log π(a_i|s_i)` of given actions `[B, act_dim]`, without gradient. The actions must lie
    /// strictly inside `(−1, 1)`, the support of the squashed density.
    pub fn log_prob(
        &self,
        dev: &Cpu,
        obs: &[f32],
        actions: &[f32],
        batch: usize,
    ) -> Result<Vec<f32>> {
        let a = self.act_dim();
        check_action_rows(actions, batch, a)?;
        // NaN is outside too
        if let Some(i) = actions.iter().position(|v| v.is_nan() || v.abs() >= 1.0) {
            return Err(IplError::InvalidValue {
                what: "log_prob actions".into(),
                index: i,
                reason: format!(
                    "{} is outside (−1, 1), the support of the squashed actor",
                    actions[i]
                ),
            });
        }
        let (mu, log_std) = self.heads(dev, obs, batch)?;
        let mut log_prob = vec![0.0f32; batch];
        for (k, &act) in actions.iter().enumerate() {
            let u = act.atanh();
            let z = (u - mu[k]) / log_std[k].exp();
            log_prob[k / a] +=
                -0.5 * z * z - log_std[k] - half_log_2pi() - log_one_minus_tanh_sq(u);
        }
        Ok(log_prob)
    }

    /// SAC's reparameterised actor loss `Σ_i c_i·[α·log π(ã_i|s_i) − R_e Q_e(s_i, ã_i)]` with
    /// `ã = tanh(μ(s) + σ(s)·ε)`, recorded on a fresh tape; also returns `log π(ã_i|s_i)` `[B]`.
    ///
    /// `obs` is `[B, obs_dim]`, `eps` the standard-normal draws `[B, act_dim]`, `coeffs` the
    /// averaging coefficients `[B]` (e.g. `1/B`, or the D_p/D_o weights). The critic sees
    /// `concat(s, ã)` replicated across its ensemble, with `s` a constant and `ã` taped, so the
    /// loss reaches the network through `ã` and through `log π`. `R_e` is the mean over the
    /// critics, or the minimum with `min_over_critics` (its gradient reaches the smallest member
    /// only). The critic's parameters get gradients too; the caller steps only the actor.
    #[allow(clippy::too_many_arguments)]
    pub fn reparameterized_loss(
        &self,
        dev: &Cpu,
        obs: &[f32],
        eps: &[f32],
        critic: &Mlp,
        alpha: f32,
        min_over_critics: bool,
        coeffs: &[f32],
    ) -> Result<(T0<GradTape>, Vec<f32>)> {
        let b = coeffs.len();
        let (obs_dim, a_dim) = (self.net.in_dim(), self.act_dim());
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
        let x = self.net.shared_input(dev, obs, b)?.retaped::<GradTape>();
        let out: T2<GradTape> = self
            .net
            .forward(x)?
            .try_reshape_like(&(b, 2 * a_dim))
            .map_err(backend_err)?;
        let mu = out
            .with_empty_tape()
            .try_slice((.., 0..a_dim))
            .map_err(backend_err)?;
        // log σ = MIN + HALF_RANGE·(tanh ℓ + 1)
        let log_std = out
            .try_slice((.., a_dim..2 * a_dim))
            .and_then(|l| l.try_tanh())
            .and_then(|l| l.try_add(1.0))
            .and_then(|l| l.try_mul(HALF_RANGE))
            .and_then(|l| l.try_add(LOG_STD_MIN))
            .map_err(backend_err)?;
        let eps_t = t2(dev, eps.to_vec(), b, a_dim)?;
        let noise = log_std
            .with_empty_tape()
            .try_exp()
            .and_then(|s| s.try_mul(eps_t))
            .map_err(backend_err)?;
        let u = mu.try_add(noise).map_err(backend_err)?;
        // log(1 − tanh² u) = 2·(log 2 − |u| − log(1 + e^{−2|u|}))
        let abs_u = u.with_empty_tape().try_abs().map_err(backend_err)?;
        let softplus = abs_u
            .with_empty_tape()
            .try_mul(-2.0)
            .and_then(|t| t.try_exp())
            .and_then(|t| t.try_add(1.0))
            .and_then(|t| t.try_ln())
            .map_err(backend_err)?;
        let log_jacobian = abs_u
            .try_add(softplus)
            .and_then(|t| t.try_negate())
            .and_then(|t| t.try_add(std::f32::consts::LN_2))
            .and_then(|t| t.try_mul(2.0))
            .map_err(backend_err)?;
        let a_tilde = u.try_tanh().map_err(backend_err)?;
        // log π(ã) = Σ_j (−½ε_j² − ½ log 2π) − Σ_j log σ_j − Σ_j log(1 − tanh² u_j):
        // (u − μ)/σ = ε exactly
        let consts: Vec<f32> = eps
            .chunks_exact(a_dim)
            .map(|e| e.iter().map(|v| -0.5 * v * v - half_log_2pi()).sum())
            .collect();
        let log_prob: T1<GradTape> = log_std
            .try_add(log_jacobian)
            .and_then(|l| l.try_sum::<_, Axis<1>>())
            .and_then(|l| l.try_negate())
            .and_then(|l| l.try_add(t1(dev, consts)))
            .map_err(backend_err)?;
        let log_prob_values = log_prob.as_vec();
        let q = critic_at(dev, critic, obs, a_tilde, min_over_critics)?;
        let loss = log_prob
            .try_mul(alpha)
            .and_then(|l| l.try_sub(q))
            .and_then(|l| l.try_mul(t1(dev, coeffs.to_vec())))
            .and_then(|l| l.try_sum())
            .map_err(backend_err)?;
        Ok((loss, log_prob_values))
    }
}

/// `R_e Q_e(s_i, a_i)` `[B]` (mean, or min with `min`) for constant `obs` and taped `actions`
/// `[B, act_dim]`, one copy of `concat(s, a)` per ensemble member.
fn critic_at(
    dev: &Cpu,
    critic: &Mlp,
    obs: &[f32],
    actions: T2<GradTape>,
    min: bool,
) -> Result<T1<GradTape>> {
    let (b, a_dim) = *actions.shape();
    let obs_dim = critic.in_dim() - a_dim;
    let e = critic.ensemble();
    let s = t2(dev, obs.to_vec(), b, obs_dim)?.retaped::<GradTape>();
    let sa = (s, actions)
        .try_concat_along(Axis::<1>)
        .and_then(|sa| sa.try_broadcast_like::<_, Axis<0>>(&(e, b, obs_dim + a_dim)))
        .map_err(backend_err)?;
    let q = critic
        .forward(sa)?
        .try_reshape_like(&(e, b))
        .map_err(backend_err)?;
    if min {
        q.try_min::<_, Axis<0>>()
    } else {
        q.try_mean::<_, Axis<0>>()
    }
    .map_err(backend_err)
}
