//! A backend defined outside the library, plugged into the generic inverse preference learner
//! through the public traits only.
//!
//! "Mean-Q" is a TD3-style deterministic bootstrap: no value network;
//! `V_targ(s') = mean_e Q̄_e(s', μ(s'))` with μ the policy's mean action, the advantage is
//! `q̂(s, a) − mean_e Q̄_e(s, μ(s))`, and the policy weights are `min(exp(β·A), 100)`.
//!
//! ```text
//! cargo run --release --example custom_backend [-- --steps N]
//! ```

use anyhow::{Context, Result};
use ipl::algos::config::{IplConfig, NetworkConfig};
use ipl::algos::flatten::concat_rows;
use ipl::algos::InversePreference;
use ipl::builtin::{evaluate_agent, sampler, train, BuiltinData};
use ipl::core::losses::awr_weights;
use ipl::core::nn::{CheckpointReader, CheckpointWriter, Mlp, Rng};
use ipl::core::{BradleyTerry, Nets, OfflineRL, StepData, ValueStep, ValueUpdate, L2};
use ipl::data::SamplerConfig;

/// The custom backend: everything it needs comes through [`Nets`] and [`StepData`].
#[derive(Debug, Clone)]
struct MeanQ {
    beta: f32,
}

/// `mean_e Q̄_e(s, μ(s))` for observation rows.
fn target_at_policy_mean(nets: &Nets<'_>, obs: &[f32], n: usize) -> ipl::core::Result<Vec<f32>> {
    let obs_dim = obs.len() / n;
    let mu = nets.actor.mean_action(nets.dev, obs, n)?;
    let sa = concat_rows(obs, obs_dim, &mu, nets.actor.act_dim());
    let target: &Mlp = nets.target_critic;
    let q = target
        .forward(target.shared_input(nets.dev, &sa, n)?)?
        .as_vec();
    let e = target.ensemble() as f32;
    Ok((0..n)
        .map(|i| q.iter().skip(i).step_by(n).sum::<f32>() / e)
        .collect())
}

impl ValueUpdate for MeanQ {
    fn name(&self) -> &'static str {
        "mean-q"
    }

    fn num_params(&self) -> usize {
        0
    }

    fn update_value(
        &mut self,
        _: &StepData<'_>,
        _: &Nets<'_>,
        _: &mut Rng,
    ) -> ipl::core::Result<ValueStep> {
        Ok(ValueStep::default()) // nothing to train: the targets are the value function
    }

    fn target_value(
        &mut self,
        step: &StepData<'_>,
        nets: &Nets<'_>,
        _: &mut Rng,
    ) -> ipl::core::Result<Vec<f32>> {
        target_at_policy_mean(nets, step.next_obs, step.len())
    }

    fn advantage(
        &mut self,
        step: &StepData<'_>,
        nets: &Nets<'_>,
        _: Option<&[f32]>,
        _: &mut Rng,
    ) -> ipl::core::Result<Vec<f32>> {
        let v = target_at_policy_mean(nets, step.obs, step.len())?;
        Ok(step.q_target.iter().zip(&v).map(|(q, v)| q - v).collect())
    }

    fn policy_weights(&self, advantages: &[f32]) -> Vec<f32> {
        awr_weights(advantages, self.beta, 100.0)
    }

    fn save(&self, prefix: &str, w: &mut CheckpointWriter) {
        w.meta(format!("{prefix}.beta"), self.beta);
    }

    fn load(&mut self, prefix: &str, r: &CheckpointReader) -> ipl::core::Result<()> {
        self.beta = r.meta_parse(&format!("{prefix}.beta"))?;
        Ok(())
    }
}

fn main() -> Result<()> {
    let steps: u64 = match std::env::args().skip_while(|a| a != "--steps").nth(1) {
        Some(s) => s.parse().context("--steps")?,
        None => 3000,
    };
    let recipe = BuiltinData::default();
    let data = recipe.generate(0)?;
    let (o, a) = (data.transitions.obs_dim(), data.transitions.act_dim());
    let cfg = IplConfig {
        network: NetworkConfig {
            hidden: vec![128, 128],
            ..NetworkConfig::default()
        },
        ..IplConfig::default()
    };
    let mut agent = InversePreference::new(
        cfg,
        o,
        a,
        0,
        |_, _, _| Ok(MeanQ { beta: 3.0 }),
        BradleyTerry,
        L2 {
            replay_weight: Some(0.5),
        },
    )?;
    let batches = SamplerConfig {
        pref_batch: 16,
        replay_batch: 256,
        subsample: Some(16),
        discount: recipe.gamma,
    };
    let mut s = sampler(&data, batches, true, 0)?;
    train(&mut agent, &mut s, steps, |step, m| {
        if step % 500 == 0 {
            println!(
                "update {step:>5}: q_loss {:.4}, chi2 {:.4}",
                m["q_loss"], m["chi2_loss"]
            );
        }
    })?;
    let eval = evaluate_agent(&mut agent, &recipe.env, 50, 10_000)?;
    println!(
        "IPL with the custom mean-Q backend, {steps} updates, {} parameters: return {:.2} ± {:.2}, success {:.0}%",
        agent.num_params(),
        eval.mean_return,
        eval.std_return,
        100.0 * eval.success_rate
    );
    Ok(())
}
