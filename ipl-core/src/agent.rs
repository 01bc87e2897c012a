//! The agent interface every learner implements, and the backend interface every off-policy
//! algorithm implements to plug into the learners.

use crate::batch::{Batch, PreferenceBatch};
use crate::error::{IplError, Result};
use crate::layout::Layout;
use crate::nn::{Actor, CheckpointReader, CheckpointWriter, Cpu, Mlp, Rng};
use std::collections::BTreeMap;
use std::path::Path;

/// What a learner is built for: the data's observation and action widths, and the seed every
/// initial parameter (and the learner's own random stream) is drawn from. A named struct, so a
/// constructor call reads `AgentInit { obs_dim: 11, act_dim: 3, seed: 0 }`, not `11, 3, 0`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AgentInit {
    /// Observation width.
    pub obs_dim: usize,
    /// Action width.
    pub act_dim: usize,
    /// The seed of the networks and of the learner's RNG.
    pub seed: u64,
}

/// Scalar training metrics of one update, by name (`q_loss`, `chi2_loss`, `actor_loss`, …).
pub type Metrics = BTreeMap<String, f64>;

/// An agent that learns from batches and acts (the interface of every learner in ipl).
///
/// Code that trains and measures an agent needs nothing else: here a generic loop that stops
/// once the agent explains held-out labels (any learner of `ipl-algos` fits; a do-nothing agent
/// stands in for one so the example runs on its own).
///
/// ```
/// use ipl_core::{label_accuracy, Batch, OfflineRL, PreferenceBatch, Result};
/// # use ipl_core::Metrics;
/// # use ndarray::{Array1, Array3};
/// # use std::path::Path;
///
/// /// Updates until the critics rank `held_out` like its labels do (or `max` updates).
/// fn train_until(
///     agent: &mut dyn OfflineRL,
///     batches: &mut dyn FnMut() -> Batch,
///     held_out: &PreferenceBatch,
///     max: u64,
/// ) -> Result<Option<f64>> {
///     let labels = held_out.label.to_vec();
///     let mut accuracy = None;
///     while agent.steps() < max {
///         agent.update(&batches())?;
///         let (_members, logits) = agent.preference_logits(held_out)?;
///         accuracy = label_accuracy(&logits, &labels);
///         if accuracy >= Some(0.9) {
///             break;
///         }
///     }
///     Ok(accuracy)
/// }
/// # /// Scores segment 2 by its first observation; learns nothing.
/// # struct FirstObs(u64);
/// # impl OfflineRL for FirstObs {
/// #     fn update(&mut self, _: &Batch) -> Result<Metrics> { self.0 += 1; Ok(Metrics::new()) }
/// #     fn act(&mut self, obs: &[f32], _: bool) -> Result<Vec<f32>> { Ok(vec![0.0; obs.len()]) }
/// #     fn obs_dim(&self) -> usize { 1 }
/// #     fn act_dim(&self) -> usize { 1 }
/// #     fn num_params(&self) -> usize { 0 }
/// #     fn steps(&self) -> u64 { self.0 }
/// #     fn save(&self, _: &Path) -> Result<()> { Ok(()) }
/// #     fn load(&mut self, _: &Path) -> Result<()> { Ok(()) }
/// #     fn preference_logits(&mut self, p: &PreferenceBatch) -> Result<(usize, Vec<f32>)> {
/// #         Ok((1, (0..p.pairs()).map(|b| p.obs_2[[b, 0, 0]] - p.obs_1[[b, 0, 0]]).collect()))
/// #     }
/// # }
///
/// let held_out = PreferenceBatch {
///     obs_1: Array3::from_elem((2, 2, 1), 0.0),
///     action_1: Array3::zeros((2, 2, 1)),
///     obs_2: Array3::from_shape_vec((2, 2, 1), vec![1.0, 1.0, -1.0, -1.0]).unwrap(),
///     action_2: Array3::zeros((2, 2, 1)),
///     label: Array1::from(vec![1.0, 0.0]),
///     discount: 0.99,
/// };
/// let mut agent = FirstObs(0);
/// let accuracy = train_until(&mut agent, &mut Batch::default, &held_out, 10)?;
/// assert_eq!((accuracy, agent.steps()), (Some(1.0), 1));
/// # Ok::<(), ipl_core::IplError>(())
/// ```
pub trait OfflineRL {
    /// One gradient update on `batch`; errors on malformed or non-finite input.
    fn update(&mut self, batch: &Batch) -> Result<Metrics>;
    /// Actions for observation rows `obs` (`[N, obs_dim]`, row-major) → `[N, act_dim]`: the mean
    /// action when `deterministic`, else a sample from the policy (using the agent's RNG).
    fn act(&mut self, obs: &[f32], deterministic: bool) -> Result<Vec<f32>>;
    /// Observation width.
    fn obs_dim(&self) -> usize;
    /// Action width.
    fn act_dim(&self) -> usize;
    /// Number of trainable scalar parameters (targets excluded).
    fn num_params(&self) -> usize;
    /// Number of updates made so far.
    fn steps(&self) -> u64;
    /// Writes every network, optimiser state, counter and the RNG to a safetensors file.
    fn save(&self, path: &Path) -> Result<()>;
    /// Restores the state written by [`OfflineRL::save`] from an agent of the same shape.
    fn load(&mut self, path: &Path) -> Result<()>;

    /// How the agent scores the segment pairs of `pairs` (labels are ignored):
    /// `(E, logits)`, `logits` row-major `[E, B]` with one row per critic or reward-model member,
    /// each the logit of `P(segment 2 ≻ segment 1)`. [`crate::label_accuracy`] turns them into
    /// the accuracy on held-out labels. Nothing is trained; learners that draw `V_targ` from a
    /// policy sample use their RNG. Agents without a preference model (oracle) return
    /// [`IplError::Unsupported`].
    fn preference_logits(&mut self, pairs: &PreferenceBatch) -> Result<(usize, Vec<f32>)> {
        let _ = pairs;
        Err(IplError::Unsupported {
            learner: "this agent".into(),
            what: "scoring preference pairs (it has no preference model)".into(),
        })
    }

    /// Called by the online loop after every feedback round with the whole preference buffer,
    /// every labelled pair so far (PEBBLE trains its reward ensemble here). The default does
    /// nothing: learners that train on preference batches need no hook.
    fn feedback_added(&mut self, feedback: &PreferenceBatch) -> Result<Metrics> {
        let _ = feedback;
        Ok(Metrics::new())
    }
}

/// The networks a learner owns, lent to its backend for one call.
#[derive(Debug, Clone, Copy)]
pub struct Nets<'a> {
    /// The device tensors live on.
    pub dev: &'a Cpu,
    /// The online critic ensemble `Q_e(s, a)`.
    pub critic: &'a Mlp,
    /// The Polyak-averaged target critics `Q̄_e(s, a)`.
    pub target_critic: &'a Mlp,
    /// The policy.
    pub actor: &'a Actor,
}

/// How a value is taken over the members of a critic ensemble.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reduction {
    /// `mean_e Q_e`.
    Mean,
    /// `min_e Q_e` (the pessimistic twin-critic estimate).
    Min,
}

/// Reduces row-major `[E, N]` ensemble values to `[N]`.
pub fn reduce_ensemble(values: &[f32], n: usize, how: Reduction) -> Vec<f32> {
    if n == 0 {
        return Vec::new();
    }
    let e = values.len() / n;
    (0..n)
        .map(|i| {
            let col = values.iter().skip(i).step_by(n).copied();
            match how {
                Reduction::Mean => col.sum::<f32>() / e as f32,
                Reduction::Min => col.fold(f32::INFINITY, f32::min),
            }
        })
        .collect()
}

impl Nets<'_> {
    /// The policy's deterministic action (its tanh mean) for observation rows `obs`
    /// (`[N, obs_dim]`).
    pub fn policy_mean(&self, obs: &[f32]) -> Result<Vec<f32>> {
        let n = rows(obs, self.actor.obs_dim(), "policy_mean obs")?;
        self.actor.mean_action(self.dev, obs, n)
    }

    /// `mean_e Q̄_e(s, a)` of the target critics at `(obs, actions)` rows, without gradient.
    pub fn target_q_mean(&self, obs: &[f32], actions: &[f32]) -> Result<Vec<f32>> {
        q_at(
            self.dev,
            self.target_critic,
            self.actor.obs_dim(),
            obs,
            actions,
            Reduction::Mean,
        )
    }

    /// `min_e Q̄_e(s, a)` of the target critics at `(obs, actions)` rows, without gradient.
    pub fn target_q_min(&self, obs: &[f32], actions: &[f32]) -> Result<Vec<f32>> {
        q_at(
            self.dev,
            self.target_critic,
            self.actor.obs_dim(),
            obs,
            actions,
            Reduction::Min,
        )
    }

    /// `mean_e Q_e(s, a)` of the online critics at `(obs, actions)` rows, without gradient.
    pub fn critic_q_mean(&self, obs: &[f32], actions: &[f32]) -> Result<Vec<f32>> {
        q_at(
            self.dev,
            self.critic,
            self.actor.obs_dim(),
            obs,
            actions,
            Reduction::Mean,
        )
    }
}

/// The number of `width`-wide rows in `values`, or a shape error naming `what`.
fn rows(values: &[f32], width: usize, what: &str) -> Result<usize> {
    if width == 0 || !values.len().is_multiple_of(width) {
        return Err(crate::error::IplError::shape(
            what,
            format!("[N, {width}]"),
            [values.len()],
        ));
    }
    Ok(values.len() / width)
}

/// A critic ensemble at `[s, a]` rows (observations `obs_dim` wide), reduced over its members.
fn q_at(
    dev: &Cpu,
    critic: &Mlp,
    obs_dim: usize,
    obs: &[f32],
    actions: &[f32],
    how: Reduction,
) -> Result<Vec<f32>> {
    let n = rows(obs, obs_dim, "critic obs")?;
    let act_dim = critic.in_dim().saturating_sub(obs_dim);
    if actions.len() != n * act_dim || obs_dim + act_dim != critic.in_dim() {
        return Err(crate::error::IplError::shape(
            "critic actions",
            format!("[{n}, {act_dim}]"),
            [actions.len()],
        ));
    }
    let mut sa = Vec::with_capacity(obs.len() + actions.len());
    for (o, a) in obs
        .chunks_exact(obs_dim)
        .zip(actions.chunks_exact(act_dim.max(1)))
    {
        sa.extend_from_slice(o);
        sa.extend_from_slice(a);
    }
    let q = critic.forward(critic.shared_input(dev, &sa, n)?)?.as_vec();
    Ok(reduce_ensemble(&q, n, how))
}

/// One update's transitions, as a backend sees them (row-major host arrays, `layout` order).
#[derive(Debug, Clone, Copy)]
pub struct StepData<'a> {
    /// Observations `[N, obs_dim]`.
    pub obs: &'a [f32],
    /// Actions `[N, act_dim]`.
    pub action: &'a [f32],
    /// Next observations `[N, obs_dim]`.
    pub next_obs: &'a [f32],
    /// Per-transition discounts `[N]`.
    pub discount: &'a [f32],
    /// Where the D_p and D_o transitions sit.
    pub layout: Layout,
    /// `min_e Q̄_e(s, a)` from the target critics, computed once per update `[N]`.
    pub q_target: &'a [f32],
    /// `mean_e Q_e(s, a)` from the online critics before their step, when the learner has it
    /// (set for the advantage call of inverse preference learning).
    pub q_online: Option<&'a [f32]>,
}

impl StepData<'_> {
    /// Number of transitions.
    pub fn len(&self) -> usize {
        self.layout.len()
    }

    /// True when there is no transition.
    pub fn is_empty(&self) -> bool {
        self.layout.is_empty()
    }
}

/// What a value step reports back.
#[derive(Debug, Clone, Default)]
pub struct ValueStep {
    /// `V(s)` computed before the step, for learners whose actor uses the pre-update value
    /// (reward-supervised IQL, docs/algorithm.md §4.1); `None` for backends without a V network.
    pub v_before: Option<Vec<f32>>,
    /// Metrics of the step (e.g. `value_loss`).
    pub metrics: Metrics,
}

/// How a learner extracts the policy from its critics (what [`ValueUpdate::policy_objective`]
/// asks for).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PolicyObjective {
    /// Weighted log-likelihood of the data actions, `Σ_i c_i·w_i·(−log π(a_i|s_i))` with the
    /// backend's [`ValueUpdate::policy_weights`] (IQL, XQL, AWAC).
    WeightedLikelihood,
    /// SAC's reparameterised objective `Σ_i c_i·[α·log π(ã_i|s_i) − mean_e Q_e(s_i, ã_i)]` (or
    /// `min_e`, see `min_over_critics`) with `ã = tanh(μ(s) + σ(s)·ε)` from the squashed actor
    /// (one sample per state, ε from the learner's RNG; a learner refuses this objective with
    /// any other actor). The gradient reaches the actor only: the critics are not stepped. The
    /// learner then hands `log π(ã)` to [`ValueUpdate::update_temperature`].
    Reparameterized {
        /// The entropy temperature α of this step.
        alpha: f32,
        /// The critic term is `min_e Q_e(s, ã)` instead of `mean_e` (PEBBLE as its authors ran
        /// it; online IPL-SAC takes the mean).
        min_over_critics: bool,
    },
}

/// What an off-policy backend contributes to a learner: how `V_targ(s')` is estimated, how its
/// value network (if any) is trained, and how the policy is extracted.
///
/// The learners ([`crate`]'s users in `ipl-algos`) call these in their own order; a backend
/// never sees a tape, so no gradient can reach its networks through the implicit reward.
///
/// A stateless backend needs four methods; [`Nets`] has the critic and policy evaluations a
/// backend usually wants. "Mean-Q", a TD3-style bootstrap at the policy's mean action:
///
/// ```
/// use ipl_core::losses::awr_weights;
/// use ipl_core::nn::Rng;
/// use ipl_core::{Nets, Result, StepData, ValueUpdate};
///
/// #[derive(Debug, Clone)]
/// struct MeanQ {
///     beta: f32,
/// }
///
/// impl ValueUpdate for MeanQ {
///     fn name(&self) -> &'static str {
///         "meanq"
///     }
///     // V_targ(s') = mean_e Q̄_e(s', μ(s'))
///     fn target_value(&mut self, s: &StepData<'_>, nets: &Nets<'_>, _: &mut Rng) -> Result<Vec<f32>> {
///         nets.target_q_mean(s.next_obs, &nets.policy_mean(s.next_obs)?)
///     }
///     // A(s, a) = q̂(s, a) − mean_e Q̄_e(s, μ(s))
///     fn advantage(
///         &mut self,
///         s: &StepData<'_>,
///         nets: &Nets<'_>,
///         _: Option<&[f32]>,
///         _: &mut Rng,
///     ) -> Result<Vec<f32>> {
///         let v = nets.target_q_mean(s.obs, &nets.policy_mean(s.obs)?)?;
///         Ok(s.q_target.iter().zip(&v).map(|(q, v)| q - v).collect())
///     }
///     fn policy_weights(&self, advantages: &[f32]) -> Vec<f32> {
///         awr_weights(advantages, self.beta, 100.0)
///     }
/// }
/// assert_eq!(MeanQ { beta: 3.0 }.num_params(), 0);
/// ```
pub trait ValueUpdate {
    /// Short name for tables and logs (`iql`, `xql`, …).
    fn name(&self) -> &'static str;
    /// Trainable parameters the backend owns (default: none).
    fn num_params(&self) -> usize {
        0
    }
    /// Trains the backend's value function on this step's transitions. The default, for
    /// backends without one (AWAC, SAC, a bootstrap from the target critics), does nothing.
    fn update_value(
        &mut self,
        step: &StepData<'_>,
        nets: &Nets<'_>,
        rng: &mut Rng,
    ) -> Result<ValueStep> {
        let _ = (step, nets, rng);
        Ok(ValueStep::default())
    }
    /// `V_targ(s')` for every transition, without gradient.
    fn target_value(
        &mut self,
        step: &StepData<'_>,
        nets: &Nets<'_>,
        rng: &mut Rng,
    ) -> Result<Vec<f32>>;
    /// [`ValueUpdate::target_value`] and, when the backend gets it from the same pass, its
    /// current `V(s)` at the transitions' observations: the estimate [`ValueUpdate::advantage`]
    /// would compute next, which a learner that leaves the backend unchanged in between hands
    /// back to it. A backend with one value network overrides this to evaluate it once on the
    /// distinct rows (inside a segment `s'` of one step is `s` of the next). The default calls
    /// `target_value` and returns no `V(s)`.
    fn target_and_current_value(
        &mut self,
        step: &StepData<'_>,
        nets: &Nets<'_>,
        rng: &mut Rng,
    ) -> Result<(Vec<f32>, Option<Vec<f32>>)> {
        Ok((self.target_value(step, nets, rng)?, None))
    }
    /// Advantages `A(s, a)` for policy extraction. `v` is a `V(s)` the learner already has
    /// (reward-supervised IQL: the pre-update one from the value step; inverse preference
    /// learning: the current one from [`ValueUpdate::target_and_current_value`]); with `None`
    /// the backend uses its current estimate.
    fn advantage(
        &mut self,
        step: &StepData<'_>,
        nets: &Nets<'_>,
        v: Option<&[f32]>,
        rng: &mut Rng,
    ) -> Result<Vec<f32>>;
    /// Per-transition weights of the weighted log-likelihood that extracts the policy.
    fn policy_weights(&self, advantages: &[f32]) -> Vec<f32>;
    /// Which actor objective the learner runs. The default, [`PolicyObjective::WeightedLikelihood`],
    /// calls [`ValueUpdate::advantage`] and [`ValueUpdate::policy_weights`]; with
    /// [`PolicyObjective::Reparameterized`] the learner calls neither.
    fn policy_objective(&self) -> PolicyObjective {
        PolicyObjective::WeightedLikelihood
    }
    /// Called after a [`PolicyObjective::Reparameterized`] actor step with `log π(ã_i|s_i)` of
    /// the step's policy samples (no gradient), so the backend can adapt its temperature. The
    /// default does nothing.
    fn update_temperature(&mut self, log_probs: &[f32]) -> Result<Metrics> {
        let _ = log_probs;
        Ok(Metrics::new())
    }
    /// Adds the backend's networks and optimiser state to a checkpoint under `prefix`. The
    /// default, for a backend whose state is its config alone, writes nothing.
    fn save(&self, prefix: &str, w: &mut CheckpointWriter) {
        let _ = (prefix, w);
    }
    /// Restores what [`ValueUpdate::save`] wrote (default: nothing to restore).
    fn load(&mut self, prefix: &str, r: &CheckpointReader) -> Result<()> {
        let _ = (prefix, r);
        Ok(())
    }
}
