//! The SAC backend (Haarnoja et al. 2018) of online IPL-SAC and of the PEBBLE baseline: no value
//! network, a soft value `V_targ(s') = mean_e (or min_e) Q̄_e(s', a') − α·log π(a'|s')` at one
//! policy sample `a' ~ π(s')`, policy extraction by the reparameterised objective, and a learned
//! entropy temperature α (docs/algorithm.md §3.4).
//!
//! The policy is the squashed actor of the authors' online configs, `a = tanh(u)` with
//! `u ~ N(μ(s), σ(s))` (docs/algorithm.md §3.4), so `log π` carries the tanh correction and every
//! sample the critics see lies in `(−1, 1)`.

use crate::config::SacConfig;
use crate::flatten::concat_rows;
use dfdx::prelude::*;
use ipl_core::nn::{
    backend_err, t3, Adam, CheckpointReader, CheckpointWriter, Cpu, GradTape, Rng, T3,
};
use ipl_core::{
    reduce_ensemble, Call, IplError, Metrics, Nets, PolicyExtraction, Reduction, Reparameterized,
    Result, ValueUpdate,
};

/// SAC: soft policy evaluation, reparameterised policy improvement, learned temperature.
#[derive(Debug, Clone)]
pub struct Sac {
    cfg: SacConfig,
    /// `log α`, stored `[1, 1, 1]` like every parameter.
    log_alpha: T3,
    opt: Adam,
    target_entropy: f32,
}

/// `[E, N]` critic values on `[s, a]` rows reduced over the ensemble by mean or min.
fn reduce(net: &ipl_core::nn::Mlp, dev: &Cpu, sa: &[f32], n: usize, min: bool) -> Result<Vec<f32>> {
    let q = net.forward(net.shared_input(dev, sa, n)?)?.as_vec();
    let how = if min { Reduction::Min } else { Reduction::Mean };
    Ok(reduce_ensemble(&q, n, how))
}

impl Sac {
    /// SAC for `act_dim` actions; α's Adam runs at `lr` (the network learning rate).
    pub fn new(cfg: SacConfig, act_dim: usize, lr: f64) -> Result<Self> {
        cfg.validate()?;
        if act_dim == 0 {
            return Err(IplError::config("sac.act_dim", "must be positive"));
        }
        let dev = Cpu::default();
        let log_alpha = t3(&dev, vec![cfg.init_alpha.ln()], (1, 1, 1))?;
        let opt = Adam::new(&dev, lr, &[&log_alpha])?;
        Ok(Self {
            target_entropy: cfg.target_entropy.unwrap_or(-(act_dim as f32)),
            cfg,
            log_alpha,
            opt,
        })
    }

    /// The current temperature α.
    pub fn alpha(&self) -> f32 {
        Reparameterized::alpha(self)
    }

    /// The entropy α is tuned toward.
    pub fn target_entropy(&self) -> f32 {
        self.target_entropy
    }

    /// The configuration.
    pub fn config(&self) -> &SacConfig {
        &self.cfg
    }

    /// Sets α (surgery and tests); errors on a non-positive or non-finite value.
    pub fn set_alpha(&mut self, alpha: f32) -> Result<()> {
        if !(alpha > 0.0 && alpha.is_finite()) {
            return Err(IplError::config(
                "sac.alpha",
                format!("must be positive, got {alpha}"),
            ));
        }
        self.log_alpha.copy_from(&[alpha.ln()]);
        Ok(())
    }

    /// The soft value `Q̄(s, a) − α·log π(a|s)` at one sample `a ~ π(s)` for observation rows
    /// `obs` (mean or min over `net`'s ensemble, as configured).
    fn soft_value(
        &self,
        net: &ipl_core::nn::Mlp,
        obs: &[f32],
        n: usize,
        nets: &Nets<'_>,
        rng: &mut Rng,
    ) -> Result<Vec<f32>> {
        let obs_dim = obs.len() / n;
        let (a, log_prob) = nets
            .actor
            .squashed("the SAC backend's soft value")?
            .sample_with_log_prob(nets.dev, obs, n, rng)?;
        let sa = concat_rows(obs, obs_dim, &a, nets.actor.act_dim());
        let q = reduce(net, nets.dev, &sa, n, self.cfg.use_min_target)?;
        if !self.cfg.use_soft_target {
            return Ok(q);
        }
        let alpha = self.alpha();
        Ok(q.iter()
            .zip(&log_prob)
            .map(|(q, l)| q - alpha * l)
            .collect())
    }
}

impl ValueUpdate for Sac {
    fn name(&self) -> &'static str {
        "sac"
    }

    /// `log α` when it is learned.
    fn num_params(&self) -> usize {
        usize::from(self.cfg.learn_alpha)
    }

    fn target_value(&mut self, call: &mut Call<'_>) -> Result<Vec<f32>> {
        let (step, nets, rng) = (call.step, &call.nets, &mut *call.rng);
        let n = step.len();
        if n == 0 {
            return Ok(Vec::new());
        }
        self.soft_value(nets.target_critic, step.next_obs, n, nets, rng)
    }

    fn policy(&mut self) -> PolicyExtraction<'_> {
        PolicyExtraction::Reparameterized(self)
    }

    fn save(&self, prefix: &str, w: &mut CheckpointWriter) {
        w.param(&format!("{prefix}.log_alpha"), &self.log_alpha);
        w.adam(&format!("optim.{prefix}.log_alpha"), &self.opt);
    }

    fn load(&mut self, prefix: &str, r: &CheckpointReader) -> Result<()> {
        r.param(&format!("{prefix}.log_alpha"), &mut self.log_alpha)?;
        r.adam(&format!("optim.{prefix}.log_alpha"), &mut self.opt)
    }
}

impl Reparameterized for Sac {
    fn alpha(&self) -> f32 {
        self.log_alpha.as_vec()[0].exp()
    }

    fn min_over_critics(&self) -> bool {
        self.cfg.use_min_actor
    }

    /// One Adam step on `−log α · mean(log π(ã) + H̄)` (H̄ the target entropy), which raises α
    /// while the policy's entropy `−mean log π` is below H̄ and lowers it above.
    fn update_temperature(&mut self, log_probs: &[f32]) -> Result<Metrics> {
        let mut m = Metrics::new();
        if log_probs.is_empty() {
            return Ok(m);
        }
        let mean_log_prob =
            log_probs.iter().map(|v| *v as f64).sum::<f64>() / log_probs.len() as f64;
        let gap = (mean_log_prob + self.target_entropy as f64) as f32;
        if self.cfg.learn_alpha {
            let loss = self
                .log_alpha
                .retaped::<GradTape>()
                .try_sum::<(), _>()
                .and_then(|l| l.try_mul(-gap))
                .map_err(backend_err)?;
            m.insert("alpha_loss".into(), loss.array() as f64);
            let mut grads = loss.backward();
            self.opt.update(vec![&mut self.log_alpha], &mut grads)?;
        }
        m.insert("alpha".into(), self.alpha() as f64);
        m.insert("entropy".into(), -mean_log_prob);
        Ok(m)
    }
}
