//! A preference model and a regulariser written outside ipl and registered by name, so that a
//! config selects them like the shipped ones: `preference = { name = "tempered_bradley_terry",
//! temperature = 2.0 }`, `regularizer = "mean_abs"`.

use ipl::algos::{PreferenceSpec, RegularizerSpec};
use ipl::core::nn::dfdx::prelude::*;
use ipl::core::nn::{backend_err, GradTape, T0, T2};
use ipl::core::{
    BradleyTerry, IplError, Layout, PreferenceLoss, PreferenceModel, Regularizer, Result,
};
use serde::{Deserialize, Serialize};

/// Bradley-Terry with a temperature: `P(2 ≻ 1) = σ((R₂ − R₁) / T)`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TemperedBradleyTerry {
    /// `T > 0`; 1 is plain Bradley-Terry.
    pub temperature: f32,
}

impl PreferenceModel for TemperedBradleyTerry {
    fn loss(&self, rewards: T2<GradTape>, layout: &Layout, labels: &[f32]) -> PreferenceLoss {
        if !(self.temperature > 0.0 && self.temperature.is_finite()) {
            return Err(IplError::config(
                "method.learner.preference.temperature",
                format!("must be a positive number, got {}", self.temperature),
            ));
        }
        let scaled = rewards
            .try_mul(1.0 / self.temperature)
            .map_err(backend_err)?;
        BradleyTerry.loss(scaled, layout, labels)
    }
}

#[typetag::serde(name = "tempered_bradley_terry")]
impl PreferenceSpec for TemperedBradleyTerry {}

/// `ψ(r) = mean |r|` over critics and rows (an L1 penalty in place of IPL's χ²).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct MeanAbs;

impl Regularizer for MeanAbs {
    fn penalty(&self, rewards: T2<GradTape>, _: &Layout) -> Result<T0<GradTape>> {
        rewards
            .try_abs()
            .and_then(|a| a.try_mean())
            .map_err(backend_err)
    }
}

#[typetag::serde(name = "mean_abs")]
impl RegularizerSpec for MeanAbs {}
