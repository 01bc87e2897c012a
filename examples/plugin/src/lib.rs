//! "Mean-Q", a backend written outside ipl and registered by name, so that `ipl train` (the
//! program in `src/main.rs`) trains it from a TOML file like the shipped backends
//! (`configs/meanq.toml`: `[method.backend] name = "meanq"`); [`models`] registers a
//! preference model and a regulariser the same way, and [`env`] a simulator
//! (`[env] name = "windy_reach"`).
//!
//! Mean-Q is a TD3-style deterministic bootstrap with no value network:
//! `V_targ(s') = mean_e Q̄_e(s', μ(s'))` with μ the policy's mean action, the advantage is
//! `q̂(s, a) − mean_e Q̄_e(s, μ(s))`, and the policy weights are `min(exp(β·A), 100)`.

pub mod env;
pub mod models;

use ipl::algos::{BackendSpec, LearnerConfig};
use ipl::core::losses::awr_weights;
use ipl::core::{
    AdvantageWeighted, AgentInit, Call, Known, OfflineRL, PolicyExtraction, Reduction, Result,
    ValueUpdate,
};
use serde::{Deserialize, Serialize};

/// The backend: stateless, everything it needs comes through the [`Call`] (transitions and
/// networks).
#[derive(Debug, Clone)]
pub struct MeanQ {
    beta: f32,
}

impl ValueUpdate for MeanQ {
    fn name(&self) -> &'static str {
        "meanq"
    }

    fn target_value(&mut self, call: &mut Call<'_>) -> Result<Vec<f32>> {
        let (step, nets) = (call.step, &call.nets);
        let mu = nets.policy_mean(step.next_obs)?;
        nets.target_q(step.next_obs, &mu, Reduction::Mean)
    }

    fn policy(&mut self) -> PolicyExtraction<'_> {
        PolicyExtraction::WeightedLikelihood(self)
    }
}

impl AdvantageWeighted for MeanQ {
    fn advantage(&mut self, call: &mut Call<'_>, _: Known<'_>) -> Result<Vec<f32>> {
        let (step, nets) = (call.step, &call.nets);
        let v = nets.target_q(step.obs, &nets.policy_mean(step.obs)?, Reduction::Mean)?;
        Ok(step.q_target.iter().zip(&v).map(|(q, v)| q - v).collect())
    }

    fn weights(&self, advantages: &[f32]) -> Vec<f32> {
        awr_weights(advantages, self.beta, 100.0)
    }
}

/// Its config, selected in TOML by `name = "meanq"`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MeanQConfig {
    /// Inverse temperature of the policy weights.
    pub beta: f32,
}

#[typetag::serde(name = "meanq")]
impl BackendSpec for MeanQConfig {
    fn build(&self, learner: &LearnerConfig, init: AgentInit) -> Result<Box<dyn OfflineRL + Send>> {
        let beta = self.beta;
        learner.build_with(init, |_, _, _| Ok(MeanQ { beta }))
    }
}
