//! The AWAC backend (Nair et al. 2020) of the parameter-efficient IPL variant: no value
//! network. `V_targ(s')` is the target critic at one action sampled from the policy, and the
//! advantage compares the data action with a policy action under the online critic
//! (docs/algorithm.md §3.3).

use crate::config::AwacConfig;
use crate::flatten::concat_rows;
use ipl_core::losses::awr_weights;
use ipl_core::nn::{CheckpointReader, CheckpointWriter, Mlp, Rng};
use ipl_core::{reduce_ensemble, Nets, Reduction, Result, StepData, ValueStep, ValueUpdate};

/// AWAC: policy evaluation with `V(s) = Q(s, a ~ π(s))`, advantage-weighted policy improvement.
#[derive(Debug, Clone)]
pub struct Awac {
    cfg: AwacConfig,
}

impl Awac {
    /// AWAC with validated hyper-parameters.
    pub fn new(cfg: AwacConfig) -> Result<Self> {
        cfg.validate()?;
        Ok(Self { cfg })
    }
}

/// `[E, N]` critic values on `[s, a]` rows reduced over the ensemble by mean or min.
fn reduce(net: &Mlp, nets: &Nets<'_>, sa: &[f32], n: usize, min: bool) -> Result<Vec<f32>> {
    let q = net.forward(net.shared_input(nets.dev, sa, n)?)?.as_vec();
    let how = if min { Reduction::Min } else { Reduction::Mean };
    Ok(reduce_ensemble(&q, n, how))
}

impl ValueUpdate for Awac {
    fn name(&self) -> &'static str {
        "awac"
    }

    fn num_params(&self) -> usize {
        0
    }

    fn update_value(
        &mut self,
        _step: &StepData<'_>,
        _nets: &Nets<'_>,
        _rng: &mut Rng,
    ) -> Result<ValueStep> {
        Ok(ValueStep::default())
    }

    fn target_value(
        &mut self,
        step: &StepData<'_>,
        nets: &Nets<'_>,
        rng: &mut Rng,
    ) -> Result<Vec<f32>> {
        // one stochastic sample a' ~ π(·|s'), not clipped, as the reference
        let n = step.len();
        let obs_dim = step.obs.len() / n;
        let a_next = nets.actor.sample(nets.dev, step.next_obs, n, rng)?;
        let sa = concat_rows(step.next_obs, obs_dim, &a_next, nets.actor.act_dim());
        reduce(nets.target_critic, nets, &sa, n, self.cfg.use_min_target)
    }

    fn advantage(
        &mut self,
        step: &StepData<'_>,
        nets: &Nets<'_>,
        _v_before: Option<&[f32]>,
        rng: &mut Rng,
    ) -> Result<Vec<f32>> {
        let n = step.len();
        let (obs_dim, act_dim) = (step.obs.len() / n, nets.actor.act_dim());
        // Q(s, a) with the critics before their step when the learner kept it (docs/algorithm.md §9 Q5)
        let q_data = match step.q_online {
            Some(q) => q.to_vec(),
            None => reduce(
                nets.critic,
                nets,
                &concat_rows(step.obs, obs_dim, step.action, act_dim),
                n,
                false,
            )?,
        };
        let a_pi = nets.actor.sample(nets.dev, step.obs, n, rng)?;
        let q_pi = reduce(
            nets.critic,
            nets,
            &concat_rows(step.obs, obs_dim, &a_pi, act_dim),
            n,
            false,
        )?;
        Ok(q_data.iter().zip(&q_pi).map(|(a, b)| a - b).collect())
    }

    fn policy_weights(&self, advantages: &[f32]) -> Vec<f32> {
        awr_weights(advantages, self.cfg.beta, self.cfg.clip_score)
    }

    fn save(&self, _prefix: &str, _w: &mut CheckpointWriter) {}

    fn load(&mut self, _prefix: &str, _r: &CheckpointReader) -> Result<()> {
        Ok(())
    }
}
