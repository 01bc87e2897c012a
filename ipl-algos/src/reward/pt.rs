//! The Preference Transformer (Kim et al. 2023) as its code builds it by default
//! (docs/nmr_pt_spec.md §2; docs/algorithm.md §4.7): a causal transformer over the segment's
//! action and state tokens with a reward head on the state tokens, the segment scored by the
//! mean of its per-step rewards, fit by Bradley-Terry with AdamW on a warm-up-cosine schedule
//! during the first `reward_steps` updates, read by the TD step through each transition's
//! segment prefix (as NMR is).

mod net;

pub use net::{Dims, PtNet};

use super::sequence_model::{SequenceReward, SequenceSpec};
use super::{BoxedReward, RewardSpec};
use crate::config::check;
use ipl_core::nn::Rng;
use ipl_core::Result;
use serde::{Deserialize, Serialize};

/// The Preference Transformer's hyper-parameters; the defaults are its code's
/// (`PrefTransformer.get_default_config`, GPT2Config), 2 663 681 parameters for hopper.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PtConfig {
    /// Token width.
    pub width: usize,
    /// Transformer blocks.
    pub layers: usize,
    /// Attention heads (dividing `width`).
    pub heads: usize,
    /// The blocks' MLP width.
    pub inner: usize,
    /// The reward head's hidden width.
    pub head_hidden: usize,
    /// Longest segment (rows of the timestep embedding − 1; their `max_episode_steps`).
    pub max_steps: usize,
    /// Dropout rate of embeddings, attention and residual branches in training (0: none).
    pub dropout: f32,
    /// Base learning rate: the schedule warms up from it to 10× over the first tenth of
    /// `reward_steps`, then decays by a cosine back to it (optax's warmup_cosine_decay).
    pub lr: f64,
    /// AdamW's decoupled weight decay, on every tensor.
    pub weight_decay: f64,
    /// The network trains during the first `reward_steps` updates only.
    pub reward_steps: u64,
}

impl Default for PtConfig {
    fn default() -> Self {
        Self {
            width: 256,
            layers: 3,
            heads: 1,
            inner: 1024,
            head_hidden: 128,
            max_steps: 1000,
            dropout: 0.1,
            lr: 1e-4,
            weight_decay: 1e-4,
            reward_steps: 20_000,
        }
    }
}

impl PtConfig {
    /// Rejects zero widths, heads that do not divide the width, a dropout rate outside
    /// `[0, 1)`, and non-positive rates.
    pub fn validate(&self) -> Result<()> {
        let w = [self.width, self.inner, self.head_hidden, self.max_steps];
        check(w.iter().all(|v| *v > 0), "reward.width", || {
            format!("width, inner, head_hidden and max_steps must be positive, got {w:?}")
        })?;
        // only 0 is a multiple of 0 heads, and the width is positive: 0 heads is refused too
        check(
            self.width.is_multiple_of(self.heads),
            "reward.heads",
            || format!("must divide the width {}, got {}", self.width, self.heads),
        )?;
        check((0.0..1.0).contains(&self.dropout), "reward.dropout", || {
            format!("must be in [0, 1), got {}", self.dropout)
        })?;
        check(self.lr > 0.0 && self.lr.is_finite(), "reward.lr", || {
            format!("must be positive, got {}", self.lr)
        })?;
        check(
            self.weight_decay >= 0.0 && self.weight_decay.is_finite(),
            "reward.weight_decay",
            || format!("must be non-negative, got {}", self.weight_decay),
        )
    }

    /// The learning rate of step `t` (from 0): linear from `lr` to `10·lr` over the first
    /// `W = ⌊reward_steps/10⌋` steps, then `lr + 4.5·lr·(1 + cos(π·(t − W)/(N − W)))`.
    pub fn lr_at(&self, t: u64) -> f64 {
        let (n, peak) = (self.reward_steps.max(1), 10.0 * self.lr);
        let w = n / 10;
        if t < w {
            return self.lr + (peak - self.lr) * t as f64 / w as f64;
        }
        let frac = ((t - w) as f64 / (n - w).max(1) as f64).min(1.0);
        self.lr + (peak - self.lr) * 0.5 * (1.0 + (std::f64::consts::PI * frac).cos())
    }
}

#[typetag::serde(name = "pt")]
impl RewardSpec for PtConfig {
    fn label(&self) -> String {
        Self::LABEL.into()
    }

    fn build(&self, obs_dim: usize, act_dim: usize, rng: &mut Rng) -> Result<BoxedReward> {
        Ok(Box::new(PtReward::new(
            self.clone(),
            obs_dim,
            act_dim,
            rng,
        )?))
    }
}

/// The transformer over the segment's tokens, scored by the mean of its per-step rewards
/// (`train_type = 'mean'`) and trained by AdamW on the warm-up-cosine schedule.
impl SequenceSpec for PtConfig {
    type Net = PtNet;
    const NAME: &'static str = "pt";
    const LABEL: &'static str = "PT";
    const MASKS_PADDING: bool = true;

    fn validate(&self) -> Result<()> {
        PtConfig::validate(self)
    }

    fn network(&self, obs_dim: usize, act_dim: usize, rng: &mut Rng) -> PtNet {
        let dims = Dims {
            obs: obs_dim,
            act: act_dim,
            width: self.width,
            layers: self.layers,
            heads: self.heads,
            inner: self.inner,
            head_hidden: self.head_hidden,
            max_steps: self.max_steps,
        };
        PtNet::new(dims, rng)
    }

    fn score_scale(&self, steps: usize) -> f32 {
        1.0 / steps as f32
    }

    fn lr_at(&self, t: u64) -> f64 {
        PtConfig::lr_at(self, t)
    }

    fn weight_decay(&self) -> f64 {
        self.weight_decay
    }

    fn dropout(&self) -> f32 {
        self.dropout
    }

    fn reward_steps(&self) -> u64 {
        self.reward_steps
    }

    fn max_steps(&self) -> Option<usize> {
        Some(self.max_steps)
    }
}

/// The Preference Transformer reward source.
pub type PtReward = SequenceReward<PtConfig>;

#[cfg(test)]
pub(super) mod tests;
