//! Hyper-parameters as plain, validated data. Defaults and presets follow the paper's tables
//! (docs/algorithm.md D7); every constructor validates before building anything.

use ipl_core::nn::ActorKind;
use ipl_core::{IplError, Result};
use serde::{Deserialize, Serialize};

/// Networks and optimisation shared by every learner (docs/algorithm.md §1.1, §7.1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NetworkConfig {
    /// Hidden layer widths of every network (actor, critics, value, reward).
    pub hidden: Vec<usize>,
    /// Critic ensemble size (2: the twin critics).
    pub critic_ensemble: usize,
    /// Adam learning rate of every module.
    pub lr: f64,
    /// Polyak rate of the target critics.
    pub tau: f64,
    /// Dropout probability after every hidden layer of the actor during its training step
    /// (robomimic: 0.1, the authors' config); never at action selection.
    pub actor_dropout: f32,
    /// The policy: `tanh_mean` (every offline config, weighted-likelihood extraction) or
    /// `squashed` (SAC; docs/algorithm.md §3.4). A learner refuses a backend whose policy
    /// objective does not match.
    pub actor: ActorKind,
}

impl Default for NetworkConfig {
    fn default() -> Self {
        Self {
            hidden: vec![256, 256],
            critic_ensemble: 2,
            lr: 3e-4,
            tau: 0.005,
            actor_dropout: 0.0,
            actor: ActorKind::TanhMean,
        }
    }
}

pub(crate) fn check(ok: bool, field: &str, reason: impl FnOnce() -> String) -> Result<()> {
    if ok {
        Ok(())
    } else {
        Err(IplError::config(field, reason()))
    }
}

pub(crate) fn check_weight(w: Option<f32>, field: &str) -> Result<()> {
    match w {
        Some(w) => check((0.0..=1.0).contains(&w), field, || {
            format!("must be in [0, 1], got {w}")
        }),
        None => Ok(()),
    }
}

impl NetworkConfig {
    /// Rejects empty or zero widths, an empty ensemble, a non-positive learning rate, a Polyak
    /// rate outside (0, 1], a dropout probability outside [0, 1) and dropout on the squashed
    /// actor.
    pub fn validate(&self) -> Result<()> {
        check(
            !self.hidden.is_empty() && !self.hidden.contains(&0),
            "network.hidden",
            || format!("needs at least one positive width, got {:?}", self.hidden),
        )?;
        check(self.critic_ensemble >= 1, "network.critic_ensemble", || {
            "must be at least 1".into()
        })?;
        check(self.lr > 0.0 && self.lr.is_finite(), "network.lr", || {
            format!("must be positive, got {}", self.lr)
        })?;
        check(self.tau > 0.0 && self.tau <= 1.0, "network.tau", || {
            format!("must be in (0, 1], got {}", self.tau)
        })?;
        check(
            (0.0..1.0).contains(&self.actor_dropout),
            "network.actor_dropout",
            || format!("must be in [0, 1), got {}", self.actor_dropout),
        )?;
        // dropout acts in the weighted-likelihood step, which the squashed actor never takes
        check(
            self.actor_dropout == 0.0 || self.actor == ActorKind::TanhMean,
            "network.actor_dropout",
            || {
                format!(
                    "applies to the tanh_mean actor only, got {} with actor = \"squashed\"",
                    self.actor_dropout
                )
            },
        )
    }
}

/// IQL's own hyper-parameters (used by IPL-IQL, MR and oracle IQL alike).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IqlConfig {
    /// Expectile τ of the value loss, in (0, 1).
    pub expectile: f32,
    /// Inverse temperature β of the policy weights `exp(β·A)` (the paper's convention).
    pub beta: f32,
    /// Upper clip of the policy weights.
    pub clip_score: f32,
    /// Weight of D_o in the value loss average (`value_replay_weight`).
    pub value_replay_weight: Option<f32>,
}

impl Default for IqlConfig {
    /// The paper's locomotion values: τ 0.7, β 3.0, clip 100, D_p/D_o weight 0.5.
    fn default() -> Self {
        Self {
            expectile: 0.7,
            beta: 3.0,
            clip_score: 100.0,
            value_replay_weight: Some(0.5),
        }
    }
}

impl IqlConfig {
    /// Rejects an expectile outside (0, 1), a non-positive β or clip, and weights outside [0, 1].
    pub fn validate(&self) -> Result<()> {
        check(
            self.expectile > 0.0 && self.expectile < 1.0,
            "iql.expectile",
            || format!("must be in (0, 1), got {}", self.expectile),
        )?;
        check(self.beta > 0.0 && self.beta.is_finite(), "iql.beta", || {
            format!("must be positive, got {}", self.beta)
        })?;
        check(self.clip_score > 0.0, "iql.clip_score", || {
            format!("must be positive, got {}", self.clip_score)
        })?;
        check_weight(self.value_replay_weight, "iql.value_replay_weight")
    }
}

/// The inverse preference learner's own hyper-parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IplConfig {
    /// Networks and optimisation.
    pub network: NetworkConfig,
    /// Regularisation strength λ: critic loss = preference loss + λ·ψ(r) (docs/algorithm.md D2).
    pub lambda: f32,
    /// Clamp `V(s')` to `±1/(λ(1 − γ))` before forming implicit rewards.
    pub target_clipping: bool,
    /// Weight of D_o in the actor loss average (`policy_replay_weight`).
    pub policy_replay_weight: Option<f32>,
}

impl Default for IplConfig {
    /// The paper's D4RL locomotion values: [256, 256], λ 0.5, target clipping, weights 0.5.
    fn default() -> Self {
        Self {
            network: NetworkConfig::default(),
            lambda: 0.5,
            target_clipping: true,
            policy_replay_weight: Some(0.5),
        }
    }
}

impl IplConfig {
    /// Rejects a negative or non-finite λ, target clipping with λ = 0, and bad network params.
    pub fn validate(&self) -> Result<()> {
        self.network.validate()?;
        check(
            self.lambda >= 0.0 && self.lambda.is_finite(),
            "ipl.lambda",
            || format!("must be ≥ 0, got {}", self.lambda),
        )?;
        check(
            !self.target_clipping || self.lambda > 0.0,
            "ipl.target_clipping",
            || "needs λ > 0 (the bound is 1/(λ(1 − γ)))".into(),
        )?;
        check_weight(self.policy_replay_weight, "ipl.policy_replay_weight")
    }

    /// MetaWorld preset (paper Table 5): `[256]×3`, λ 0.5, no target clipping.
    pub fn metaworld() -> Self {
        Self {
            network: NetworkConfig {
                hidden: vec![256; 3],
                ..NetworkConfig::default()
            },
            target_clipping: false,
            ..Self::default()
        }
    }
}

/// The reward-supervised (two-phase) learner's hyper-parameters: TD on a known or learned reward.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TdConfig {
    /// Networks and optimisation.
    pub network: NetworkConfig,
    /// Cosine-anneal the actor's learning rate to 0 over this many updates (the reference's
    /// MR and oracle schedule); `None` keeps it constant.
    pub actor_cosine_steps: Option<u64>,
    /// Step the critics before the actor (PEBBLE's SAC order; the actor then reads the
    /// just-updated critics). Off: value, actor (with the pre-update V), critic, as the
    /// reference's MR and oracle IQL.
    pub critic_first: bool,
    /// Polyak-update the target critics every this many updates (PEBBLE: 2; else 1).
    pub target_every: u64,
}

impl Default for TdConfig {
    fn default() -> Self {
        Self {
            network: NetworkConfig::default(),
            actor_cosine_steps: None,
            critic_first: false,
            target_every: 1,
        }
    }
}

impl TdConfig {
    /// Validates the network and the schedule length.
    pub fn validate(&self) -> Result<()> {
        self.network.validate()?;
        check(
            self.actor_cosine_steps != Some(0),
            "td.actor_cosine_steps",
            || "must be positive when set".into(),
        )?;
        check(self.target_every >= 1, "td.target_every", || {
            "must be at least 1".into()
        })
    }

    /// The TD learner as PEBBLE's authors run it (docs/algorithm.md §4.4, D11d): critics
    /// before the actor, targets every 2 updates, no actor schedule.
    pub fn pebble(network: NetworkConfig) -> Self {
        Self {
            network,
            critic_first: true,
            target_every: 2,
            ..Self::default()
        }
    }
}

/// The Markovian reward model (MR baseline, docs/algorithm.md §4.1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RewardModelConfig {
    /// Hidden widths of the reward network (the reference uses the shared widths).
    pub hidden: Vec<usize>,
    /// Adam learning rate.
    pub lr: f64,
    /// The reward network trains during the first `reward_steps` updates only.
    pub reward_steps: u64,
}

impl Default for RewardModelConfig {
    fn default() -> Self {
        Self {
            hidden: vec![256, 256],
            lr: 3e-4,
            reward_steps: 20_000,
        }
    }
}

impl RewardModelConfig {
    /// Validates widths and learning rate.
    pub fn validate(&self) -> Result<()> {
        check(
            !self.hidden.is_empty() && !self.hidden.contains(&0),
            "reward.hidden",
            || format!("needs at least one positive width, got {:?}", self.hidden),
        )?;
        check(self.lr > 0.0 && self.lr.is_finite(), "reward.lr", || {
            format!("must be positive, got {}", self.lr)
        })
    }
}

/// XQL's hyper-parameters (paper Table 4 caption: α = 2 for locomotion, 5 for robomimic).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct XqlConfig {
    /// Temperature α of the Gumbel regression and of the policy weights `exp(A/α)`.
    pub alpha: f32,
    /// Upper clip of `z = (q̂ − V)/α` inside the exponential (the XQL authors' `max_clip`, 7).
    pub max_z: f32,
    /// Upper clip of the policy weights.
    pub clip_score: f32,
    /// Weight of D_o in the value loss average.
    pub value_replay_weight: Option<f32>,
}

impl Default for XqlConfig {
    fn default() -> Self {
        Self {
            alpha: 2.0,
            max_z: 7.0,
            clip_score: 100.0,
            value_replay_weight: Some(0.5),
        }
    }
}

impl XqlConfig {
    /// Rejects a non-positive α, max_z or clip, and weights outside [0, 1].
    pub fn validate(&self) -> Result<()> {
        check(
            self.alpha > 0.0 && self.alpha.is_finite(),
            "xql.alpha",
            || format!("must be positive, got {}", self.alpha),
        )?;
        check(self.max_z > 0.0, "xql.max_z", || {
            format!("must be positive, got {}", self.max_z)
        })?;
        check(self.clip_score > 0.0, "xql.clip_score", || {
            format!("must be positive, got {}", self.clip_score)
        })?;
        check_weight(self.value_replay_weight, "xql.value_replay_weight")
    }
}

/// AWAC's hyper-parameters (docs/algorithm.md §3.3).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AwacConfig {
    /// Inverse temperature β of the policy weights `exp(β·A)`.
    pub beta: f32,
    /// Upper clip of the policy weights.
    pub clip_score: f32,
    /// `V(s')` from the minimum over the target critics (else their mean, the reference default).
    pub use_min_target: bool,
}

impl Default for AwacConfig {
    /// The MetaWorld config: β 3.0 (β_code 0.3333), clip 100, mean over targets.
    fn default() -> Self {
        Self {
            beta: 3.0,
            clip_score: 100.0,
            use_min_target: false,
        }
    }
}

impl AwacConfig {
    /// Rejects a non-positive β or clip.
    pub fn validate(&self) -> Result<()> {
        check(
            self.beta > 0.0 && self.beta.is_finite(),
            "awac.beta",
            || format!("must be positive, got {}", self.beta),
        )?;
        check(self.clip_score > 0.0, "awac.clip_score", || {
            format!("must be positive, got {}", self.clip_score)
        })
    }
}

/// SAC's hyper-parameters (IPL-SAC, docs/algorithm.md §3.4; and the PEBBLE baseline's TD backend).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SacConfig {
    /// Initial entropy temperature α (the reference: 0.1).
    pub init_alpha: f32,
    /// Learn α by its own Adam (at the network learning rate) toward the target entropy; if
    /// false α stays at `init_alpha`.
    pub learn_alpha: bool,
    /// Target entropy of the policy; `None` is the usual `−|A|`.
    pub target_entropy: Option<f32>,
    /// `V_targ(s')` from the minimum over the target critics (else their mean, the reference's
    /// IPL-SAC setting `use_min_target: False`).
    pub use_min_target: bool,
    /// The actor maximises `min_e Q_e(s, ã)` (else the mean; PEBBLE's authors take the min).
    pub use_min_actor: bool,
    /// Subtract `α·log π(a'|s')` in `V_targ(s')` (the soft value of the formula); the
    /// reference's online config turned it off.
    pub use_soft_target: bool,
}

impl Default for SacConfig {
    /// α 0.1, learned, target entropy −|A|, mean over targets, soft target.
    fn default() -> Self {
        Self {
            init_alpha: 0.1,
            learn_alpha: true,
            target_entropy: None,
            use_min_target: false,
            use_min_actor: false,
            use_soft_target: true,
        }
    }
}

impl SacConfig {
    /// SAC as the PEBBLE baseline's authors run it (docs/algorithm.md §4.4, D11d): the minimum
    /// over critics in the actor objective and in `V_targ(s')`, the rest as [`Default`].
    pub fn pebble() -> Self {
        Self {
            use_min_target: true,
            use_min_actor: true,
            ..Self::default()
        }
    }

    /// Rejects a non-positive or non-finite initial α and a non-finite target entropy.
    pub fn validate(&self) -> Result<()> {
        check(
            self.init_alpha > 0.0 && self.init_alpha.is_finite(),
            "sac.init_alpha",
            || format!("must be positive and finite, got {}", self.init_alpha),
        )?;
        check(
            self.target_entropy.is_none_or(f32::is_finite),
            "sac.target_entropy",
            || format!("must be finite when set, got {:?}", self.target_entropy),
        )
    }
}

/// PEBBLE's reward ensemble (docs/algorithm.md §4.4): trained on the whole preference buffer after
/// every feedback round.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RewardEnsembleConfig {
    /// Ensemble members (the reference: 3).
    pub members: usize,
    /// Hidden widths of every member.
    pub hidden: Vec<usize>,
    /// Adam learning rate.
    pub lr: f64,
    /// Segment pairs per reward minibatch (the reference's `reward_batch_size`: 64).
    pub batch: usize,
    /// Most epochs over the preference buffer per feedback round.
    pub max_epochs: usize,
    /// Stop a round's training once an epoch's accuracy reaches this (PEBBLE's authors: 0.95).
    pub target_accuracy: f32,
    /// Leaky-ReLU slope of the hidden layers (PEBBLE's authors: LeakyReLU, PyTorch's 0.01);
    /// `None`: ReLU.
    pub leaky_slope: Option<f32>,
    /// Bound the reward with a tanh output (the reference's PEBBLE config).
    pub tanh_output: bool,
}

impl Default for RewardEnsembleConfig {
    fn default() -> Self {
        Self {
            members: 3,
            hidden: vec![256, 256],
            lr: 3e-4,
            batch: 64,
            max_epochs: 50,
            target_accuracy: 0.95,
            leaky_slope: Some(0.01),
            tanh_output: true,
        }
    }
}

impl RewardEnsembleConfig {
    /// Rejects an empty ensemble, bad widths, a non-positive learning rate, batch or epoch
    /// count, and an accuracy threshold outside (0, 1].
    pub fn validate(&self) -> Result<()> {
        check(self.members >= 1, "reward_ensemble.members", || {
            "must be at least 1".into()
        })?;
        check(
            !self.hidden.is_empty() && !self.hidden.contains(&0),
            "reward_ensemble.hidden",
            || format!("needs at least one positive width, got {:?}", self.hidden),
        )?;
        check(
            self.lr > 0.0 && self.lr.is_finite(),
            "reward_ensemble.lr",
            || format!("must be positive, got {}", self.lr),
        )?;
        check(self.batch >= 1, "reward_ensemble.batch", || {
            "must be at least 1".into()
        })?;
        check(self.max_epochs >= 1, "reward_ensemble.max_epochs", || {
            "must be at least 1".into()
        })?;
        check(
            self.target_accuracy > 0.0 && self.target_accuracy <= 1.0,
            "reward_ensemble.target_accuracy",
            || format!("must be in (0, 1], got {}", self.target_accuracy),
        )?;
        match self.leaky_slope {
            Some(a) => check(
                a.is_finite() && a >= 0.0,
                "reward_ensemble.leaky_slope",
                || format!("must be finite and non-negative, got {a}"),
            ),
            None => Ok(()),
        }
    }
}
