//! The networks and optimisers every learner owns: twin critics, their Polyak targets and the
//! actor, with the pieces of an update that do not depend on the algorithm.

use crate::config::NetworkConfig;
use dfdx::prelude::*;
use ipl_core::nn::{
    backend_err, polyak, Actor, Adam, CheckpointReader, CheckpointWriter, Cpu, GradTape, Mlp,
    OutputActivation, Rng, T2,
};
use ipl_core::{
    reduce_ensemble, AgentInit, Call, IplError, Known, Metrics, Nets, PolicyExtraction, Reduction,
    Result, StepData, ValueUpdate,
};
use rand::{Rng as _, SeedableRng};
use rand_distr::StandardNormal;

/// Critics, targets, actor, their optimisers, the learner's RNG and its update counter.
#[derive(Debug, Clone)]
pub struct ActorCritic {
    /// The device.
    pub dev: Cpu,
    /// Online critics `Q_e(s, a)`, ensemble-leading.
    pub critic: Mlp,
    /// Target critics `Q̄_e(s, a)` (Polyak averages of `critic`).
    pub target_critic: Mlp,
    /// The policy.
    pub actor: Actor,
    /// Adam of the critics.
    pub critic_opt: Adam,
    /// Adam of the actor.
    pub actor_opt: Adam,
    /// Every random draw of the learner (policy samples, backends) comes from here.
    pub rng: Rng,
    /// Updates made.
    pub steps: u64,
    obs_dim: usize,
    /// Dropout on the actor's hidden layers in its weighted-likelihood step.
    actor_dropout: f32,
}

impl ActorCritic {
    /// Builds actor then critics from `seed` (orthogonal init), targets as copies.
    pub fn new(cfg: &NetworkConfig, obs_dim: usize, act_dim: usize, seed: u64) -> Result<Self> {
        cfg.validate()?;
        if obs_dim == 0 || act_dim == 0 {
            return Err(IplError::config(
                "spaces",
                format!(
                    "obs_dim and act_dim must be positive (no learner takes 0-wide \
                     observations or actions), got {obs_dim}/{act_dim}"
                ),
            ));
        }
        let dev = Cpu::default();
        let mut rng = Rng::seed_from_u64(seed);
        let actor = Actor::new(cfg.actor, &dev, obs_dim, &cfg.hidden, act_dim, &mut rng)?;
        let dims = ipl_core::nn::layer_dims(obs_dim + act_dim, &cfg.hidden, 1);
        let critic = Mlp::new(
            &dev,
            cfg.critic_ensemble,
            &dims,
            OutputActivation::Identity,
            &mut rng,
        )?;
        let critic_opt = Adam::new(&dev, cfg.lr, &critic.params().iter().collect::<Vec<_>>())?;
        let actor_opt = Adam::new(&dev, cfg.lr, &actor.params())?;
        Ok(Self {
            target_critic: critic.clone(),
            dev,
            critic,
            actor,
            critic_opt,
            actor_opt,
            rng,
            steps: 0,
            obs_dim,
            actor_dropout: cfg.actor_dropout,
        })
    }

    /// The networks for `init` and the backend `make` builds from the observation width and
    /// the learner's RNG (after the actor and critics, so one seed fixes every initial
    /// parameter), checked against the actor ([`ActorCritic::check_policy`]).
    pub fn with_backend<V: ValueUpdate>(
        cfg: &NetworkConfig,
        init: AgentInit,
        make: impl FnOnce(usize, &mut Rng) -> Result<V>,
    ) -> Result<(Self, V)> {
        let mut ac = Self::new(cfg, init.obs_dim, init.act_dim, init.seed)?;
        let mut backend = make(init.obs_dim, &mut ac.rng)?;
        let name = backend.name();
        ac.check_policy(&backend.policy(), name)?;
        Ok((ac, backend))
    }

    /// Refuses a backend whose policy extraction the actor cannot serve: SAC's reparameterised
    /// objective needs the squashed actor, weighted likelihood the tanh-mean one
    /// (docs/algorithm.md §3.4). Learners call it once, at construction.
    pub fn check_policy(&self, policy: &PolicyExtraction<'_>, backend: &str) -> Result<()> {
        let (want, got) = (policy.actor_kind(), self.actor.kind());
        if got == want {
            return Ok(());
        }
        Err(IplError::config(
            "network.actor",
            format!(
                "backend \"{backend}\" extracts its policy by {} and needs actor = \"{}\", got \"{}\"",
                policy.describe(),
                want.name(),
                got.name()
            ),
        ))
    }

    /// Observation width.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// Action width.
    pub fn act_dim(&self) -> usize {
        self.actor.act_dim()
    }

    /// A view of the networks for a backend call.
    pub fn nets(&self) -> Nets<'_> {
        Nets {
            dev: &self.dev,
            critic: &self.critic,
            target_critic: &self.target_critic,
            actor: &self.actor,
        }
    }

    /// A backend call on `step`: the networks and the learner's RNG (disjoint borrows).
    pub fn call<'a>(&'a mut self, step: &'a StepData<'a>) -> Call<'a> {
        Call {
            step,
            nets: Nets {
                dev: &self.dev,
                critic: &self.critic,
                target_critic: &self.target_critic,
                actor: &self.actor,
            },
            rng: &mut self.rng,
        }
    }

    /// Trainable parameters of critics and actor (targets excluded).
    pub fn num_params(&self) -> usize {
        self.critic.num_params() + self.actor.num_params()
    }

    /// `min_e Q̄_e(s, a)` for `[s, a]` rows, without gradient.
    pub fn target_min(&self, sa: &[f32], n: usize) -> Result<Vec<f32>> {
        let x = self.target_critic.shared_input(&self.dev, sa, n)?;
        let q = self.target_critic.forward(x)?.as_vec();
        Ok(reduce_ensemble(&q, n, Reduction::Min))
    }

    /// The online critics `[E, N]` on `[s, a]` rows, recorded on a fresh tape.
    pub fn critic_taped(&self, sa: &[f32], n: usize) -> Result<T2<GradTape>> {
        let x = self
            .critic
            .shared_input(&self.dev, sa, n)?
            .retaped::<GradTape>();
        let e = self.critic.ensemble();
        self.critic
            .forward(x)?
            .try_reshape_like(&(e, n))
            .map_err(backend_err)
    }

    /// One Adam step of the critics on a loss recorded from [`ActorCritic::critic_taped`].
    pub fn critic_step(&mut self, loss: ipl_core::nn::T0<GradTape>) -> Result<f64> {
        let value = loss.array() as f64;
        let mut grads = loss.backward();
        self.critic_opt
            .update(self.critic.params_mut(), &mut grads)?;
        Ok(value)
    }

    /// The actor step of every learner: extracts the policy from the critics by the backend's
    /// `policy` on the transitions `step` (data actions `action`), each row weighted by
    /// `rows`. Weighted likelihood asks the backend for advantages (with the estimates in
    /// `known`) and weights; the reparameterised objective samples from the squashed actor and
    /// then lets the backend adapt its temperature. Returns the loss and the backend's metrics.
    pub fn policy_step(
        &mut self,
        policy: PolicyExtraction<'_>,
        step: &StepData<'_>,
        known: Known<'_>,
        rows: RowWeights<'_>,
    ) -> Result<(f64, Metrics)> {
        match policy {
            PolicyExtraction::WeightedLikelihood(backend) => {
                let adv = backend.advantage(&mut self.call(step), known)?;
                let coeffs = rows.scale(&backend.weights(&adv));
                let loss = self.actor_step(step.obs, step.action, coeffs)?;
                Ok((loss, Metrics::new()))
            }
            PolicyExtraction::Reparameterized(backend) => {
                let coeffs = rows.scale(&vec![1.0; step.len()]);
                let (alpha, min) = (backend.alpha(), backend.min_over_critics());
                let (loss, log_prob) = self.reparameterized_step(step.obs, &coeffs, alpha, min)?;
                Ok((loss, backend.update_temperature(&log_prob)?))
            }
        }
    }

    /// One Adam step of the actor on `Σ_i c_i·(−log π(a_i|s_i))`; returns the loss.
    fn actor_step(&mut self, obs: &[f32], action: &[f32], coeffs: Vec<f32>) -> Result<f64> {
        let loss = self.actor.weighted_nll_dropout(
            &self.dev,
            obs,
            action,
            coeffs,
            self.actor_dropout,
            &mut self.rng,
        )?;
        let value = loss.array() as f64;
        let mut grads = loss.backward();
        self.actor_opt.update(self.actor.params_mut(), &mut grads)?;
        Ok(value)
    }

    /// One Adam step of the squashed actor on SAC's reparameterised loss
    /// `Σ_i c_i·[α·log π(ã_i|s_i) − mean_e Q_e(s_i, ã_i)]` with `ã = tanh(μ(s) + σ(s)·ε)`, ε
    /// drawn from the learner's RNG (row-major, one per action entry). The critics receive
    /// gradients but are not stepped. Returns the loss and `log π(ã_i|s_i)`.
    pub fn reparameterized_step(
        &mut self,
        obs: &[f32],
        coeffs: &[f32],
        alpha: f32,
        min_over_critics: bool,
    ) -> Result<(f64, Vec<f32>)> {
        let eps: Vec<f32> = (0..coeffs.len() * self.act_dim())
            .map(|_| self.rng.sample(StandardNormal))
            .collect();
        let (loss, log_prob) = self
            .actor
            .squashed("the reparameterised objective")?
            .reparameterized_loss(
                &self.dev,
                obs,
                &eps,
                &self.critic,
                alpha,
                min_over_critics,
                coeffs,
            )?;
        let value = loss.array() as f64;
        let mut grads = loss.backward();
        self.actor_opt.update(self.actor.params_mut(), &mut grads)?;
        Ok((value, log_prob))
    }

    /// Polyak update of the target critics (the only target the algorithms read).
    pub fn update_targets(&mut self, tau: f64) {
        polyak(&mut self.target_critic, &self.critic, tau);
    }

    /// Mean or sampled actions for observation rows.
    pub fn act(&mut self, obs: &[f32], deterministic: bool) -> Result<Vec<f32>> {
        if obs.is_empty() || !obs.len().is_multiple_of(self.obs_dim) {
            return Err(IplError::shape(
                "act observations",
                format!("[N, {}] with N ≥ 1", self.obs_dim),
                obs.len(),
            ));
        }
        if let Some(i) = obs.iter().position(|v| !v.is_finite()) {
            return Err(IplError::InvalidValue {
                what: "act observations".into(),
                index: i,
                reason: "expected a finite number".into(),
            });
        }
        let n = obs.len() / self.obs_dim;
        let mut a = if deterministic {
            self.actor.mean_action(&self.dev, obs, n)?
        } else {
            self.actor.sample(&self.dev, obs, n, &mut self.rng)?
        };
        if deterministic {
            // the reference clamps evaluation actions to the action space [-1, 1]
            a.iter_mut().for_each(|v| *v = v.clamp(-1.0, 1.0));
        }
        Ok(a)
    }

    /// Adds every network, optimiser, the RNG and the counter to `w`.
    pub fn save(&self, w: &mut CheckpointWriter) {
        w.mlp("critic", &self.critic);
        w.mlp("critic_target", &self.target_critic);
        self.actor.save(w);
        w.adam("optim.critic", &self.critic_opt);
        w.adam("optim.actor", &self.actor_opt);
        w.rng("rng", &self.rng);
        w.meta("steps", self.steps);
    }

    /// Restores what [`ActorCritic::save`] wrote.
    pub fn load(&mut self, r: &CheckpointReader) -> Result<()> {
        r.mlp("critic", &mut self.critic)?;
        r.mlp("critic_target", &mut self.target_critic)?;
        self.actor.load(r)?;
        r.adam("optim.critic", &mut self.critic_opt)?;
        r.adam("optim.actor", &mut self.actor_opt)?;
        self.rng = r.rng("rng")?;
        self.steps = r.meta_parse("steps")?;
        Ok(())
    }
}

/// How the actor step weighs its rows, on top of the backend's weights.
#[derive(Debug, Clone, Copy)]
pub enum RowWeights<'a> {
    /// The plain mean over `n` rows: coefficient `w_i / n`.
    Mean(usize),
    /// Given per-row weights `u_i` (D_p and D_o weighted apart): coefficient `w_i · u_i`.
    Given(&'a [f32]),
}

impl RowWeights<'_> {
    /// The coefficients `c_i` for backend weights `w` (all ones for the reparameterised
    /// objective). Division and multiplication are kept apart, as each learner computed them,
    /// so the coefficients are bit for bit what they were.
    fn scale(&self, w: &[f32]) -> Vec<f32> {
        match self {
            Self::Mean(n) => w.iter().map(|w| w / *n as f32).collect(),
            Self::Given(u) => w.iter().zip(*u).map(|(w, u)| w * u).collect(),
        }
    }
}

/// The [`ipl_core::OfflineRL`] methods a learner answers from its `ActorCritic` field `ac`
/// (acting, widths, update count): written once for both learners.
macro_rules! forward_to_actor_critic {
    () => {
        fn act(&mut self, obs: &[f32], deterministic: bool) -> Result<Vec<f32>> {
            self.ac.act(obs, deterministic)
        }

        fn obs_dim(&self) -> usize {
            self.ac.obs_dim()
        }

        fn act_dim(&self) -> usize {
            self.ac.act_dim()
        }

        fn steps(&self) -> u64 {
            self.ac.steps
        }
    };
}
pub(crate) use forward_to_actor_critic;
