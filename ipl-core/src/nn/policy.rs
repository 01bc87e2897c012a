//! The policy a learner owns: the offline actor of the reference ([`GaussianActor`]) or the
//! squashed SAC actor of its online configs ([`SquashedActor`]), chosen by [`ActorKind`].

use super::actor::GaussianActor;
use super::checkpoint::{CheckpointReader, CheckpointWriter};
use super::squashed::SquashedActor;
use super::tensor::{Cpu, GradTape, T0, T3};
use crate::error::{IplError, Result};
use rand::Rng;
use serde::{Deserialize, Serialize};

/// Which actor a learner builds (`network.actor` in a config).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ActorKind {
    /// `N(tanh(MLP(s)), σ)` with a state-independent σ: every offline config of the reference
    /// (weighted-likelihood policy extraction: IQL, XQL, AWAC).
    #[default]
    TanhMean,
    /// `tanh(u)`, `u ~ N(μ(s), σ(s))`: the reference's online configs (SAC's reparameterised
    /// objective).
    Squashed,
}

impl ActorKind {
    /// The name a config uses.
    pub fn name(self) -> &'static str {
        match self {
            Self::TanhMean => "tanh_mean",
            Self::Squashed => "squashed",
        }
    }
}

/// A learner's policy.
#[derive(Debug, Clone)]
pub enum Actor {
    /// The offline actor.
    TanhMean(GaussianActor),
    /// The SAC actor.
    Squashed(SquashedActor),
}

impl Actor {
    /// Builds the actor of `kind` for `obs_dim → hidden → act_dim`.
    pub fn new(
        kind: ActorKind,
        dev: &Cpu,
        obs_dim: usize,
        hidden: &[usize],
        act_dim: usize,
        rng: &mut impl Rng,
    ) -> Result<Self> {
        Ok(match kind {
            ActorKind::TanhMean => {
                Self::TanhMean(GaussianActor::new(dev, obs_dim, hidden, act_dim, rng)?)
            }
            ActorKind::Squashed => {
                Self::Squashed(SquashedActor::new(dev, obs_dim, hidden, act_dim, rng)?)
            }
        })
    }

    /// Which actor this is.
    pub fn kind(&self) -> ActorKind {
        match self {
            Self::TanhMean(_) => ActorKind::TanhMean,
            Self::Squashed(_) => ActorKind::Squashed,
        }
    }

    /// Observation width.
    pub fn obs_dim(&self) -> usize {
        match self {
            Self::TanhMean(a) => a.mean.in_dim(),
            Self::Squashed(a) => a.net.in_dim(),
        }
    }

    /// Action width.
    pub fn act_dim(&self) -> usize {
        match self {
            Self::TanhMean(a) => a.act_dim(),
            Self::Squashed(a) => a.act_dim(),
        }
    }

    /// Number of scalar parameters.
    pub fn num_params(&self) -> usize {
        match self {
            Self::TanhMean(a) => a.num_params(),
            Self::Squashed(a) => a.num_params(),
        }
    }

    /// The parameter tensors, in the order of [`Actor::params_mut`] (an optimiser's order).
    pub fn params(&self) -> Vec<&T3> {
        match self {
            Self::TanhMean(a) => {
                let mut p: Vec<&T3> = a.mean.params().iter().collect();
                p.push(&a.log_std);
                p
            }
            Self::Squashed(a) => a.net.params().iter().collect(),
        }
    }

    /// Mutable parameter tensors.
    pub fn params_mut(&mut self) -> Vec<&mut T3> {
        match self {
            Self::TanhMean(a) => a.params_mut(),
            Self::Squashed(a) => a.net.params_mut(),
        }
    }

    /// The deterministic action for `obs` rows `[B, obs_dim]` → `[B, act_dim]`: the tanh mean
    /// of either actor.
    pub fn mean_action(&self, dev: &Cpu, obs: &[f32], batch: usize) -> Result<Vec<f32>> {
        match self {
            Self::TanhMean(a) => a.mean_action(dev, obs, batch),
            Self::Squashed(a) => a.mean_action(dev, obs, batch),
        }
    }

    /// One sampled action per row, one standard-normal draw from `rng` per entry, row-major.
    pub fn sample(
        &self,
        dev: &Cpu,
        obs: &[f32],
        batch: usize,
        rng: &mut impl Rng,
    ) -> Result<Vec<f32>> {
        match self {
            Self::TanhMean(a) => a.sample(dev, obs, batch, rng),
            Self::Squashed(a) => a.sample(dev, obs, batch, rng),
        }
    }

    /// The squashed actor (what SAC's soft value and reparameterised objective need), or an
    /// error naming `what` for the tanh-mean actor.
    pub fn squashed(&self, what: &str) -> Result<&SquashedActor> {
        match self {
            Self::Squashed(a) => Ok(a),
            Self::TanhMean(_) => Err(IplError::config(
                "network.actor",
                format!(
                    "{what} needs actor = \"squashed\" (the SAC actor, docs/algorithm.md §3.4), \
                     got \"tanh_mean\""
                ),
            )),
        }
    }

    /// Weighted negative log-likelihood `Σ_i c_i·(−log π(a_i|s_i))` with dropout `p` on the
    /// hidden layers (masks from `rng`), recorded on a fresh tape: the weighted-likelihood
    /// step, which only the tanh-mean actor takes (data actions at ±1 have no density under the
    /// squashed one).
    pub fn weighted_nll_dropout(
        &self,
        dev: &Cpu,
        obs: &[f32],
        actions: &[f32],
        coeffs: Vec<f32>,
        p: f32,
        rng: &mut impl Rng,
    ) -> Result<T0<GradTape>> {
        match self {
            Self::TanhMean(a) => a.weighted_nll_dropout(dev, obs, actions, coeffs, p, rng),
            Self::Squashed(_) => Err(IplError::config(
                "network.actor",
                "weighted-likelihood policy extraction (IQL, XQL, AWAC) needs actor = \
                 \"tanh_mean\", got \"squashed\"",
            )),
        }
    }

    /// Adds the actor's parameters to `w`: `actor.mean.*` and `actor.log_std` for the tanh-mean
    /// actor, `actor.net.*` for the squashed one.
    pub fn save(&self, w: &mut CheckpointWriter) {
        match self {
            Self::TanhMean(a) => {
                w.mlp("actor.mean", &a.mean);
                w.param("actor.log_std", &a.log_std);
            }
            Self::Squashed(a) => w.mlp("actor.net", &a.net),
        }
    }

    /// Restores what [`Actor::save`] wrote (a checkpoint of the other kind lacks its tensors and
    /// is an error naming the first missing one).
    pub fn load(&mut self, r: &CheckpointReader) -> Result<()> {
        match self {
            Self::TanhMean(a) => {
                r.mlp("actor.mean", &mut a.mean)?;
                r.param("actor.log_std", &mut a.log_std)
            }
            Self::Squashed(a) => r.mlp("actor.net", &mut a.net),
        }
    }
}
