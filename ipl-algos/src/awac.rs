//! The AWAC backend (Nair et al. 2020) of the parameter-efficient IPL variant: no value
//! network. `V_targ(s')` is the target critic at one action sampled from the policy, and the
//! advantage compares the data action with a policy action under the online critic
//! (docs/algorithm.md §3.3).

use crate::config::AwacConfig;
use crate::flatten::concat_rows;
use ipl_core::losses::awr_weights;
use ipl_core::nn::Mlp;
use ipl_core::{
    reduce_ensemble, AdvantageWeighted, Call, Known, Nets, PolicyExtraction, Reduction, Result,
    ValueUpdate,
};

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

    fn target_value(&mut self, call: &mut Call<'_>) -> Result<Vec<f32>> {
        let (step, nets, rng) = (call.step, &call.nets, &mut *call.rng);
        // one stochastic sample a' ~ π(·|s'), not clipped, as the reference
        let n = step.len();
        let obs_dim = step.obs.len() / n;
        let a_next = nets.actor.sample(nets.dev, step.next_obs, n, rng)?;
        let sa = concat_rows(step.next_obs, obs_dim, &a_next, nets.actor.act_dim());
        reduce(nets.target_critic, nets, &sa, n, self.cfg.use_min_target)
    }

    fn policy(&mut self) -> PolicyExtraction<'_> {
        PolicyExtraction::WeightedLikelihood(self)
    }
}

impl AdvantageWeighted for Awac {
    /// `mean_e Q_e(s, a) − mean_e Q_e(s, a_π)` at one sample `a_π ~ π(s)`.
    fn advantage(&mut self, call: &mut Call<'_>, known: Known<'_>) -> Result<Vec<f32>> {
        let (step, nets, rng) = (call.step, &call.nets, &mut *call.rng);
        let n = step.len();
        let (obs_dim, act_dim) = (step.obs.len() / n, nets.actor.act_dim());
        // Q(s, a) with the critics before their step when the learner kept it (docs/algorithm.md §9 Q5)
        let q_data = match known.q {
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

    fn weights(&self, advantages: &[f32]) -> Vec<f32> {
        awr_weights(advantages, self.cfg.beta, self.cfg.clip_score)
    }
}

#[cfg(test)]
mod tests {
    //! AWAC's choices, each against the alternative a bug would make: the target critics (not
    //! the online ones) at s' and a' ~ π(s'); their mean or min as configured; the advantage
    //! Q(s, a_data) − Q(s, a_π) (sign and which action), with the pre-step critic values when
    //! the learner passes them; and weights exp(β·A) clipped above.
    use super::*;
    use ipl_core::nn::{Actor, ActorKind, Cpu, OutputActivation, Rng};
    use ipl_core::Layout;
    use ipl_core::StepData;
    use rand::SeedableRng;

    const OBS: usize = 3;
    const ACT: usize = 2;
    const N: usize = 4;

    struct Fixture {
        dev: Cpu,
        critic: Mlp,
        target: Mlp,
        actor: Actor,
        obs: Vec<f32>,
        action: Vec<f32>,
        next_obs: Vec<f32>,
    }

    fn fixture() -> Fixture {
        let dev = Cpu::default();
        let mut rng = Rng::seed_from_u64(7);
        let dims = [OBS + ACT, 8, 1];
        let critic = Mlp::new(&dev, 2, &dims, OutputActivation::Identity, &mut rng).unwrap();
        let target = Mlp::new(&dev, 2, &dims, OutputActivation::Identity, &mut rng).unwrap();
        let actor = Actor::new(ActorKind::TanhMean, &dev, OBS, &[8], ACT, &mut rng).unwrap();
        let row = |k: usize, scale: f32| -> Vec<f32> {
            (0..k)
                .map(|i| ((i * 7 % 11) as f32 - 5.0) * scale)
                .collect()
        };
        Fixture {
            dev,
            critic,
            target,
            actor,
            obs: row(N * OBS, 0.3),
            action: row(N * ACT, -0.15),
            next_obs: row(N * OBS, -0.4),
        }
    }

    /// Each member's Q at `[obs, action]` rows, as `[E][N]`, through one member at a time.
    fn members(net: &Mlp, dev: &Cpu, obs: &[f32], action: &[f32]) -> Vec<Vec<f32>> {
        let sa = concat_rows(obs, OBS, action, ACT);
        let q = net
            .forward(net.shared_input(dev, &sa, N).unwrap())
            .unwrap()
            .as_vec();
        q.chunks(N).map(<[f32]>::to_vec).collect()
    }

    fn step(f: &Fixture) -> StepData<'_> {
        StepData {
            obs: &f.obs,
            action: &f.action,
            next_obs: &f.next_obs,
            discount: &[0.99; N],
            layout: Layout::pairs(0, 0, N),
            q_target: &[0.0; N],
        }
    }

    fn call<'a>(f: &'a Fixture, step: &'a StepData<'a>, rng: &'a mut Rng) -> Call<'a> {
        Call {
            step,
            nets: nets(f),
            rng,
        }
    }

    fn nets(f: &Fixture) -> Nets<'_> {
        Nets {
            dev: &f.dev,
            critic: &f.critic,
            target_critic: &f.target,
            actor: &f.actor,
        }
    }

    fn close(a: &[f32], b: &[f32]) -> bool {
        a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-5)
    }

    #[test]
    fn the_target_value_is_the_target_critics_at_a_policy_sample_of_the_next_state() {
        let f = fixture();
        for use_min_target in [false, true] {
            let cfg = AwacConfig {
                use_min_target,
                ..AwacConfig::default()
            };
            let mut awac = Awac::new(cfg).unwrap();
            let mut rng = Rng::seed_from_u64(3);
            let mut same_draws = rng.clone();
            let v = awac
                .target_value(&mut call(&f, &step(&f), &mut rng))
                .unwrap();
            let a_next = f
                .actor
                .sample(&f.dev, &f.next_obs, N, &mut same_draws)
                .unwrap();
            let q = members(&f.target, &f.dev, &f.next_obs, &a_next);
            let want: Vec<f32> = (0..N)
                .map(|i| match use_min_target {
                    true => q[0][i].min(q[1][i]),
                    false => (q[0][i] + q[1][i]) / 2.0,
                })
                .collect();
            assert!(close(&v, &want), "min {use_min_target}: {v:?} vs {want:?}");
            // The alternatives a bug would take give other numbers on this fixture.
            let online = members(&f.critic, &f.dev, &f.next_obs, &a_next);
            let at_s = members(&f.target, &f.dev, &f.obs, &a_next);
            for other in [&online, &at_s] {
                let mean: Vec<f32> = (0..N).map(|i| (other[0][i] + other[1][i]) / 2.0).collect();
                assert!(!close(&v, &mean));
            }
            assert_eq!(same_draws, rng, "one action per row drawn, no more");
        }
        let (q0, q1) = {
            let a = f
                .actor
                .sample(&f.dev, &f.next_obs, N, &mut Rng::seed_from_u64(3));
            let q = members(&f.target, &f.dev, &f.next_obs, &a.unwrap());
            (q[0].clone(), q[1].clone())
        };
        assert!(
            q0.iter().zip(&q1).any(|(a, b)| (a - b).abs() > 1e-3),
            "members differ"
        );
    }

    #[test]
    fn the_advantage_is_the_data_action_minus_a_policy_action_under_the_online_critics() {
        let f = fixture();
        let mut awac = Awac::new(AwacConfig::default()).unwrap();
        let mean =
            |q: Vec<Vec<f32>>| -> Vec<f32> { (0..N).map(|i| (q[0][i] + q[1][i]) / 2.0).collect() };
        let q_data = mean(members(&f.critic, &f.dev, &f.obs, &f.action));

        let mut rng = Rng::seed_from_u64(5);
        let mut same_draws = rng.clone();
        let adv = awac
            .advantage(&mut call(&f, &step(&f), &mut rng), Known::default())
            .unwrap();
        let a_pi = f.actor.sample(&f.dev, &f.obs, N, &mut same_draws).unwrap();
        let q_pi = mean(members(&f.critic, &f.dev, &f.obs, &a_pi));
        let want: Vec<f32> = q_data.iter().zip(&q_pi).map(|(a, b)| a - b).collect();
        assert!(close(&adv, &want), "{adv:?} vs {want:?}");
        assert!(
            want.iter().any(|a| a.abs() > 1e-3),
            "the fixture has non-zero advantages"
        );

        // The learner's pre-step values replace Q(s, a_data); Q(s, a_π) is still the critic's.
        let kept = [1.0, -2.0, 0.5, 3.0];
        let known = Known {
            v: None,
            q: Some(&kept),
        };
        let mut rng = Rng::seed_from_u64(5);
        let adv = awac
            .advantage(&mut call(&f, &step(&f), &mut rng), known)
            .unwrap();
        let want: Vec<f32> = kept.iter().zip(&q_pi).map(|(a, b)| a - b).collect();
        assert!(close(&adv, &want), "{adv:?} vs {want:?}");
    }

    #[test]
    fn the_policy_weights_are_exp_beta_advantage_clipped_above() {
        let awac = Awac::new(AwacConfig {
            beta: 2.0,
            clip_score: 10.0,
            use_min_target: false,
        })
        .unwrap();
        // by hand: e^0 = 1, e^1 = 2.718282, e^-2 = 0.135335, e^4 = 54.6 → clipped to 10
        let w = awac.weights(&[0.0, 0.5, -1.0, 2.0]);
        assert!(
            close(&w, &[1.0, std::f32::consts::E, 0.135_335_28, 10.0]),
            "{w:?}"
        );
    }

    #[test]
    fn the_backend_is_named_as_checkpoints_record_it() {
        // an IPL-AWAC checkpoint's `algorithm` metadata is "ipl-" + this name
        let awac = Awac::new(AwacConfig::default()).unwrap();
        assert_eq!(awac.name(), "awac");
    }

    #[test]
    fn awac_has_no_value_network() {
        let f = fixture();
        let mut awac = Awac::new(AwacConfig::default()).unwrap();
        assert_eq!(awac.num_params(), 0);
        let mut rng = Rng::seed_from_u64(1);
        let before = rng.clone();
        let s = awac
            .update_value(&mut call(&f, &step(&f), &mut rng))
            .unwrap();
        assert!(s.v_before.is_none() && s.metrics.is_empty());
        assert_eq!(rng, before);
    }
}
