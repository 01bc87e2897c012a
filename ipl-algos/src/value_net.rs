//! Backends with a learned state value `V(s)`: IQL (expectile regression) and XQL (Gumbel /
//! linex regression). They differ only in the value loss and in the temperature of the
//! policy weights, so one implementation serves both, parameterised by a [`ValueLoss`].

use dfdx::prelude::*;
use ipl_core::losses::awr_weights;
use ipl_core::nn::{
    backend_err, Adam, CheckpointReader, CheckpointWriter, Cpu, GradTape, Mlp, OutputActivation,
    Rng, T0, T1,
};
use ipl_core::{Metrics, Nets, Result, StepData, ValueStep, ValueUpdate};

/// How `V` is regressed onto `q̂ = min_e Q̄_e(s, a)` and how advantages become policy weights.
pub trait ValueLoss: Clone {
    /// Short name (`iql`, `xql`).
    fn name(&self) -> &'static str;
    /// `Σ_i u_i · ℓ(q̂_i − V_i)` for a taped `V` `[N]`.
    fn loss(&self, v: T1<GradTape>, q_target: &[f32], u: &[f32]) -> Result<T0<GradTape>>;
    /// Policy-extraction weights for advantages `q̂ − V`.
    fn weights(&self, advantages: &[f32]) -> Vec<f32>;
    /// D_o's weight in the value-loss average.
    fn replay_weight(&self) -> Option<f32>;
}

/// A value network `V(s)` trained by a [`ValueLoss`], with `V_targ(s') = V(s')`.
#[derive(Debug, Clone)]
pub struct ValueNet<L> {
    loss: L,
    value: Mlp,
    opt: Adam,
    dev: Cpu,
}

impl<L: ValueLoss> ValueNet<L> {
    /// A value network `obs_dim → hidden → 1` and its Adam, drawn from `rng`.
    pub fn new(loss: L, obs_dim: usize, hidden: &[usize], lr: f64, rng: &mut Rng) -> Result<Self> {
        let dev = Cpu::default();
        let dims: Vec<usize> = std::iter::once(obs_dim)
            .chain(hidden.iter().copied())
            .chain(std::iter::once(1))
            .collect();
        let value = Mlp::new(&dev, 1, &dims, OutputActivation::Identity, rng)?;
        let opt = Adam::new(&dev, lr, &value.params().iter().collect::<Vec<_>>())?;
        Ok(Self {
            loss,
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

    /// `V(s)` for observation rows, without gradient (the V ensemble has one member).
    fn values(&self, obs: &[f32], n: usize) -> Result<Vec<f32>> {
        let x = self.value.shared_input(&self.dev, obs, n)?;
        Ok(self.value.forward(x)?.as_vec())
    }
}

impl<L: ValueLoss> ValueUpdate for ValueNet<L> {
    fn name(&self) -> &'static str {
        self.loss.name()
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
        let u = step.layout.mean_weights(self.loss.replay_weight());
        let loss = self.loss.loss(v, step.q_target, &u)?;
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
        self.loss.weights(advantages)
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

/// IQL's expectile loss `|τ − 1[q̂ − V < 0]|·(q̂ − V)²`, weights `min(exp(β·A), clip)`.
#[derive(Debug, Clone, PartialEq)]
pub struct Expectile(pub crate::config::IqlConfig);

impl ValueLoss for Expectile {
    fn name(&self) -> &'static str {
        "iql"
    }

    fn loss(&self, v: T1<GradTape>, q_target: &[f32], u: &[f32]) -> Result<T0<GradTape>> {
        ipl_core::losses::expectile_loss(v, q_target, self.0.expectile, u)
    }

    fn weights(&self, advantages: &[f32]) -> Vec<f32> {
        awr_weights(advantages, self.0.beta, self.0.clip_score)
    }

    fn replay_weight(&self) -> Option<f32> {
        self.0.value_replay_weight
    }
}

/// XQL's Gumbel (linex) loss `(e^z − z − 1)·e^{−max(max z, −1)}`, `z = min((q̂ − V)/α, max_z)`
/// (the XQL authors' batch-rescaled form), weights `min(exp(A/α), clip)` (Garg et al. 2023; the
/// paper's Algorithm 1).
#[derive(Debug, Clone, PartialEq)]
pub struct Gumbel(pub crate::config::XqlConfig);

impl ValueLoss for Gumbel {
    fn name(&self) -> &'static str {
        "xql"
    }

    fn loss(&self, v: T1<GradTape>, q_target: &[f32], u: &[f32]) -> Result<T0<GradTape>> {
        ipl_core::losses::linex_loss(v, q_target, self.0.alpha, self.0.max_z, u)
    }

    fn weights(&self, advantages: &[f32]) -> Vec<f32> {
        awr_weights(advantages, 1.0 / self.0.alpha, self.0.clip_score)
    }

    fn replay_weight(&self) -> Option<f32> {
        self.0.value_replay_weight
    }
}

/// The IQL backend.
pub type Iql = ValueNet<Expectile>;
/// The XQL backend.
pub type Xql = ValueNet<Gumbel>;

impl Iql {
    /// IQL with validated hyper-parameters.
    pub fn iql(
        cfg: crate::config::IqlConfig,
        obs_dim: usize,
        hidden: &[usize],
        lr: f64,
        rng: &mut Rng,
    ) -> Result<Self> {
        cfg.validate()?;
        Self::new(Expectile(cfg), obs_dim, hidden, lr, rng)
    }
}

impl Xql {
    /// XQL with validated hyper-parameters.
    pub fn xql(
        cfg: crate::config::XqlConfig,
        obs_dim: usize,
        hidden: &[usize],
        lr: f64,
        rng: &mut Rng,
    ) -> Result<Self> {
        cfg.validate()?;
        Self::new(Gumbel(cfg), obs_dim, hidden, lr, rng)
    }
}
