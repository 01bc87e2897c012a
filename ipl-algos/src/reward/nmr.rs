//! NMR, the non-Markovian reward of Early et al. 2022 as the Preference Transformer code builds
//! it (docs/nmr_pt_spec.md §1; docs/algorithm.md §4.6): an LSTM over the segment's embedded
//! `[s, a]` rows with a per-step reward head, fit by Bradley-Terry on the summed segment
//! rewards during the first `reward_steps` updates (as MR is), read by the TD step through the
//! segment prefix of each transition.

mod net;

pub use net::{Dims, LstmNet};

use super::sequence_model::{SequenceReward, SequenceSpec};
use super::{BoxedReward, RewardSpec};
use crate::config::check;
use ipl_core::nn::Rng;
use ipl_core::Result;
use serde::{Deserialize, Serialize};

/// NMR's hyper-parameters; the defaults are the Preference Transformer code's (`NMR.py`,
/// `lstm.py`), whose reward network has 230 209 parameters for hopper.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NmrConfig {
    /// The embedding MLP's widths (ReLU, dropout after each); the last is the LSTM's input.
    pub embed: Vec<usize>,
    /// The LSTM's width.
    pub hidden: usize,
    /// The reward head's hidden widths (ReLU, dropout after each) on `[x_t, h_t]`.
    pub head: Vec<usize>,
    /// Dropout rate of the training passes (0: none).
    pub dropout: f32,
    /// Adam learning rate.
    pub lr: f64,
    /// The network trains during the first `reward_steps` updates only.
    pub reward_steps: u64,
}

impl Default for NmrConfig {
    fn default() -> Self {
        Self {
            embed: vec![256, 128, 128],
            hidden: 128,
            head: vec![128, 64, 64],
            dropout: 0.1,
            lr: 1e-3,
            reward_steps: 20_000,
        }
    }
}

impl NmrConfig {
    /// Rejects empty or zero widths, a dropout rate outside `[0, 1)` and a non-positive
    /// learning rate.
    pub fn validate(&self) -> Result<()> {
        let widths = |w: &[usize]| !w.is_empty() && !w.contains(&0);
        check(widths(&self.embed), "reward.embed", || {
            format!("needs at least one positive width, got {:?}", self.embed)
        })?;
        check(!self.head.contains(&0), "reward.head", || {
            format!("widths must be positive, got {:?}", self.head)
        })?;
        check(self.hidden > 0, "reward.hidden", || {
            "the LSTM needs a positive width, got 0".into()
        })?;
        check((0.0..1.0).contains(&self.dropout), "reward.dropout", || {
            format!("must be in [0, 1), got {}", self.dropout)
        })?;
        check(self.lr > 0.0 && self.lr.is_finite(), "reward.lr", || {
            format!("must be positive, got {}", self.lr)
        })
    }
}

#[typetag::serde(name = "nmr")]
impl RewardSpec for NmrConfig {
    fn label(&self) -> String {
        Self::LABEL.into()
    }

    fn build(&self, obs_dim: usize, act_dim: usize, rng: &mut Rng) -> Result<BoxedReward> {
        Ok(Box::new(NmrReward::new(
            self.clone(),
            obs_dim,
            act_dim,
            rng,
        )?))
    }
}

/// The LSTM over the whole segment, scored by the sum of its per-step rewards (NMR's
/// `train_type = 'sum'`) and trained by plain Adam at a constant rate.
impl SequenceSpec for NmrConfig {
    type Net = LstmNet;
    const NAME: &'static str = "nmr";
    const LABEL: &'static str = "NMR";
    const MASKS_PADDING: bool = false;

    fn validate(&self) -> Result<()> {
        NmrConfig::validate(self)
    }

    fn network(&self, obs_dim: usize, act_dim: usize, rng: &mut Rng) -> LstmNet {
        let dims = Dims {
            input: obs_dim + act_dim,
            embed: self.embed.clone(),
            hidden: self.hidden,
            head: self.head.clone(),
        };
        LstmNet::new(dims, rng)
    }

    fn score_scale(&self, _steps: usize) -> f32 {
        1.0
    }

    fn lr_at(&self, _t: u64) -> f64 {
        self.lr
    }

    fn weight_decay(&self) -> f64 {
        0.0
    }

    fn dropout(&self) -> f32 {
        self.dropout
    }

    fn reward_steps(&self) -> u64 {
        self.reward_steps
    }
}

/// The NMR reward source: an LSTM over each segment from its start (the window the Preference
/// Transformer code relabels with, cut at the segment's start).
pub type NmrReward = SequenceReward<NmrConfig>;

#[cfg(test)]
pub(super) mod tests;
