//! The IQL backend (Kostrikov et al. 2021) behind IPL-IQL, MR and oracle IQL: an expectile value
//! network gives `V_targ(s')` and the advantages `Q̄ − V` of advantage-weighted regression.

use crate::config::IqlConfig;
use dfdx::prelude::*;
use ipl_core::losses::{awr_weights, expectile_loss};
use ipl_core::nn::{
    backend_err, Adam, CheckpointReader, CheckpointWriter, Cpu, GradTape, Mlp, OutputActivation,
    Rng,
};
use ipl_core::{Metrics, Nets, Result, StepData, ValueStep, ValueUpdate};

/// IQL: `V` fit by expectile regression to `min_e Q̄_e(s, a)`; `V_targ(s') = V(s')`.
#[derive(Debug, Clone)]
pub struct Iql {
    cfg: IqlConfig,
    value: Mlp,
    opt: Adam,
    dev: Cpu,
}

impl Iql {
    /// A value network `obs_dim → hidden → 1` and its Adam, drawn from `rng`.
    pub fn new(
        cfg: IqlConfig,
        obs_dim: usize,
        hidden: &[usize],
        lr: f64,
        rng: &mut Rng,
    ) -> Result<Self> {
        cfg.validate()?;
        let dev = Cpu::default();
        let dims: Vec<usize> = std::iter::once(obs_dim)
            .chain(hidden.iter().copied())
            .chain(std::iter::once(1))
            .collect();
        let value = Mlp::new(&dev, 1, &dims, OutputActivation::Identity, rng)?;
        let opt = Adam::new(&dev, lr, &value.params().iter().collect::<Vec<_>>())?;
        Ok(Self {
            cfg,
            value,
            opt,
            dev,
        })
    }

    /// The value network.
    pub fn value(&self) -> &Mlp {
        &self.value
    }

    /// Mutable value network (surgery and tests).
    pub fn value_mut(&mut self) -> &mut Mlp {
        &mut self.value
    }

    /// `V(s)` for observation rows, without gradient (mean over the V ensemble, which is 1).
    fn values(&self, obs: &[f32], n: usize) -> Result<Vec<f32>> {
        let x = self.value.shared_input(&self.dev, obs, n)?;
        Ok(self.value.forward(x)?.as_vec())
    }
}

impl ValueUpdate for Iql {
    fn name(&self) -> &'static str {
        "iql"
    }

    fn num_params(&self) -> usize {
        self.value.num_params()
    }

    fn update_value(
        &mut self,
        step: &StepData<'_>,
        _nets: &Nets<'_>,
        _rng: &mut Rng,
    ) -> Result<ValueStep> {
        let n = step.len();
        let x = self
            .value
            .shared_input(&self.dev, step.obs, n)?
            .retaped::<GradTape>();
        let v = self
            .value
            .forward(x)?
            .try_reshape_like(&(n,))
            .map_err(backend_err)?;
        let v_before = v.as_vec();
        let u = step.layout.mean_weights(self.cfg.value_replay_weight);
        let loss = expectile_loss(v, step.q_target, self.cfg.expectile, &u)?;
        let value_loss = loss.array() as f64;
        let mut grads = loss.backward();
        self.opt.update(self.value.params_mut(), &mut grads)?;
        let mut metrics = Metrics::new();
        metrics.insert("value_loss".into(), value_loss);
        metrics.insert(
            "v".into(),
            v_before.iter().map(|v| *v as f64).sum::<f64>() / n as f64,
        );
        Ok(ValueStep {
            v_before: Some(v_before),
            metrics,
        })
    }

    fn target_value(
        &mut self,
        step: &StepData<'_>,
        _nets: &Nets<'_>,
        _rng: &mut Rng,
    ) -> Result<Vec<f32>> {
        self.values(step.next_obs, step.len())
    }

    fn advantage(
        &mut self,
        step: &StepData<'_>,
        _nets: &Nets<'_>,
        v_before: Option<&[f32]>,
        _rng: &mut Rng,
    ) -> Result<Vec<f32>> {
        let v = match v_before {
            Some(v) => v.to_vec(),
            None => self.values(step.obs, step.len())?,
        };
        Ok(step.q_target.iter().zip(&v).map(|(q, v)| q - v).collect())
    }

    fn policy_weights(&self, advantages: &[f32]) -> Vec<f32> {
        awr_weights(advantages, self.cfg.beta, self.cfg.clip_score)
    }

    fn save(&self, prefix: &str, w: &mut CheckpointWriter) {
        w.mlp(&format!("{prefix}.value"), &self.value);
        w.adam(&format!("optim.{prefix}.value"), &self.opt);
    }

    fn load(&mut self, prefix: &str, r: &CheckpointReader) -> Result<()> {
        r.mlp(&format!("{prefix}.value"), &mut self.value)?;
        r.adam(&format!("optim.{prefix}.value"), &mut self.opt)
    }
}
