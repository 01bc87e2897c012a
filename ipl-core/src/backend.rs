//! The backend interface: what an off-policy algorithm (IQL, XQL, AWAC, SAC, a user's own)
//! contributes to the learners of `ipl-algos`, in two parts.
//!
//! - [`ValueUpdate`], the value part: `V_targ(s')` for the implicit reward (or the TD target),
//!   and the backend's own value-network step, if it has one.
//! - [`PolicyExtraction`], the policy part, one of two kinds: weighted log-likelihood of the
//!   data actions with weights from an advantage ([`AdvantageWeighted`]: IQL, XQL, AWAC), or
//!   SAC's reparameterised maximisation ([`Reparameterized`]). A backend implements only the
//!   kind it uses; the learner's `ActorCritic` runs the actor step for either.
//!
//! A backend never sees a tape, so no gradient can reach its networks through the implicit
//! reward; [`Nets`] lends it the learner's networks for evaluations.

use crate::error::Result;
use crate::layout::Layout;
use crate::nn::{Actor, ActorKind, CheckpointReader, CheckpointWriter, Cpu, Mlp, Rng};
use crate::Metrics;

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

    /// The target critics `Q̄_e(s, a)` at `(obs, actions)` rows reduced over the ensemble
    /// (`Reduction::Mean` or `Min`), without gradient.
    pub fn target_q(&self, obs: &[f32], actions: &[f32], how: Reduction) -> Result<Vec<f32>> {
        q_at(
            self.dev,
            self.target_critic,
            self.actor.obs_dim(),
            obs,
            actions,
            how,
        )
    }

    /// The online critics `Q_e(s, a)` at `(obs, actions)` rows reduced over the ensemble,
    /// without gradient.
    pub fn critic_q(&self, obs: &[f32], actions: &[f32], how: Reduction) -> Result<Vec<f32>> {
        q_at(
            self.dev,
            self.critic,
            self.actor.obs_dim(),
            obs,
            actions,
            how,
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

/// One backend call: this step's transitions, the learner's networks, and the learner's RNG
/// (every random draw of a backend comes from it, so a run stays a pure function of its seed).
pub struct Call<'a> {
    /// The transitions.
    pub step: &'a StepData<'a>,
    /// The networks, for evaluations without gradient.
    pub nets: Nets<'a>,
    /// The learner's random stream.
    pub rng: &'a mut Rng,
}

/// What [`ValueUpdate::target_and_current_value`] returns: `V_targ(s')` and, when the backend
/// has it from the same pass, `V(s)`.
pub type TargetAndCurrent = (Vec<f32>, Option<Vec<f32>>);

/// What a value step reports back.
#[derive(Debug, Clone, Default)]
pub struct ValueStep {
    /// `V(s)` computed before the step, for learners whose actor uses the pre-update value
    /// (reward-supervised IQL, docs/algorithm.md §4.1); `None` for backends without a V network.
    pub v_before: Option<Vec<f32>>,
    /// Metrics of the step (e.g. `value_loss`).
    pub metrics: Metrics,
}

/// Estimates the learner already holds when it asks for advantages, so the backend need not
/// compute them again; each `None` means "use your current estimate".
#[derive(Debug, Clone, Copy, Default)]
pub struct Known<'a> {
    /// `V(s)` `[N]`: reward-supervised IQL hands the pre-update one from the value step,
    /// inverse preference learning the current one from
    /// [`ValueUpdate::target_and_current_value`].
    pub v: Option<&'a [f32]>,
    /// `mean_e Q_e(s, a)` `[N]` of the online critics before their step (inverse preference
    /// learning hands it; AWAC's advantage reads it, docs/algorithm.md §9 Q5).
    pub q: Option<&'a [f32]>,
}

/// Policy extraction by weighted log-likelihood, `Σ_i c_i·w_i·(−log π(a_i|s_i))` over the data
/// actions, with weights `w` from advantages (IQL, XQL, AWAC).
pub trait AdvantageWeighted {
    /// Advantages `A(s, a)` of the step's transitions, from the estimates in `known` where
    /// given.
    fn advantage(&mut self, call: &mut Call<'_>, known: Known<'_>) -> Result<Vec<f32>>;
    /// Per-transition weights of the log-likelihood for `advantages`.
    fn weights(&self, advantages: &[f32]) -> Vec<f32>;
}

/// Policy extraction by SAC's reparameterised objective
/// `Σ_i c_i·[α·log π(ã_i|s_i) − mean_e Q_e(s_i, ã_i)]` (or `min_e`, see
/// [`Reparameterized::min_over_critics`]) with `ã = tanh(μ(s) + σ(s)·ε)` from the squashed
/// actor (one sample per state, ε from the learner's RNG). The gradient reaches the actor only.
pub trait Reparameterized {
    /// The entropy temperature α of this step.
    fn alpha(&self) -> f32;
    /// The critic term is `min_e Q_e(s, ã)` instead of `mean_e` (PEBBLE as its authors ran it;
    /// online IPL-SAC takes the mean). Default: the mean.
    fn min_over_critics(&self) -> bool {
        false
    }
    /// Called after each actor step with `log π(ã_i|s_i)` of its samples (no gradient), so the
    /// backend can adapt α. The default does nothing.
    fn update_temperature(&mut self, log_probs: &[f32]) -> Result<Metrics> {
        let _ = log_probs;
        Ok(Metrics::new())
    }
}

/// How a backend extracts the policy from the critics: the part of the backend the learner's
/// actor step calls ([`ValueUpdate::policy`]).
pub enum PolicyExtraction<'a> {
    /// Weighted log-likelihood of the data actions (needs the tanh-mean actor).
    WeightedLikelihood(&'a mut dyn AdvantageWeighted),
    /// The reparameterised objective (needs the squashed actor).
    Reparameterized(&'a mut dyn Reparameterized),
}

impl PolicyExtraction<'_> {
    /// The actor this kind of extraction needs (docs/algorithm.md §3.4).
    pub fn actor_kind(&self) -> ActorKind {
        match self {
            Self::WeightedLikelihood(_) => ActorKind::TanhMean,
            Self::Reparameterized(_) => ActorKind::Squashed,
        }
    }

    /// How a message names this kind.
    pub fn describe(&self) -> &'static str {
        match self {
            Self::WeightedLikelihood(_) => "weighted likelihood",
            Self::Reparameterized(_) => "the reparameterised objective",
        }
    }
}

/// The value part of an off-policy backend: how `V_targ(s')` is estimated and how the
/// backend's value network (if any) is trained; [`ValueUpdate::policy`] hands the learner the
/// policy part.
///
/// The learners (in `ipl-algos`) call these in their own order. A stateless backend is one
/// type with three methods here and the two of its [`PolicyExtraction`]; [`Nets`] has the
/// critic and policy evaluations a backend usually wants. "Mean-Q", a TD3-style bootstrap at
/// the policy's mean action:
///
/// ```
/// use ipl_core::losses::awr_weights;
/// use ipl_core::{AdvantageWeighted, Call, Known, PolicyExtraction, Reduction, Result, ValueUpdate};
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
///     fn target_value(&mut self, call: &mut Call<'_>) -> Result<Vec<f32>> {
///         let (s, nets) = (call.step, call.nets);
///         nets.target_q(s.next_obs, &nets.policy_mean(s.next_obs)?, Reduction::Mean)
///     }
///     fn policy(&mut self) -> PolicyExtraction<'_> {
///         PolicyExtraction::WeightedLikelihood(self)
///     }
/// }
///
/// impl AdvantageWeighted for MeanQ {
///     // A(s, a) = q̂(s, a) − mean_e Q̄_e(s, μ(s))
///     fn advantage(&mut self, call: &mut Call<'_>, _: Known<'_>) -> Result<Vec<f32>> {
///         let (s, nets) = (call.step, call.nets);
///         let v = nets.target_q(s.obs, &nets.policy_mean(s.obs)?, Reduction::Mean)?;
///         Ok(s.q_target.iter().zip(&v).map(|(q, v)| q - v).collect())
///     }
///     fn weights(&self, advantages: &[f32]) -> Vec<f32> {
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
    fn update_value(&mut self, call: &mut Call<'_>) -> Result<ValueStep> {
        let _ = call;
        Ok(ValueStep::default())
    }
    /// `V_targ(s')` for every transition, without gradient.
    fn target_value(&mut self, call: &mut Call<'_>) -> Result<Vec<f32>>;
    /// [`ValueUpdate::target_value`] and, optionally, the backend's current `V(s)` at the
    /// transitions' observations from the same pass, which inverse preference learning hands
    /// back as [`Known::v`] to the advantage. Only a backend with a value network gains from
    /// overriding it (one pass on the distinct rows of `s` and `s'`: inside a segment `s'` of
    /// one step is `s` of the next). The default calls `target_value` and returns no `V(s)`.
    fn target_and_current_value(&mut self, call: &mut Call<'_>) -> Result<TargetAndCurrent> {
        Ok((self.target_value(call)?, None))
    }
    /// The policy part of the backend (usually `PolicyExtraction::WeightedLikelihood(self)`).
    fn policy(&mut self) -> PolicyExtraction<'_>;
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
