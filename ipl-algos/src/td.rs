//! The two-phase path: TD learning on a known (oracle) or learned (MR) reward, with the same
//! backends as inverse preference learning (docs/algorithm.md §4.1, §4.2).

use crate::actor_critic::{ActorCritic, RowWeights};
use crate::config::TdConfig;
use crate::flatten::{flatten, Flat};
use crate::reward::RewardSource;
use dfdx::prelude::*;
use ipl_core::nn::{backend_err, t2, CheckpointReader, CheckpointWriter, Rng};
use ipl_core::{
    check_finite, AgentInit, Batch, IplError, Known, Metrics, OfflineRL, PreferenceBatch, Result,
    StepData, ValueUpdate,
};
use std::path::Path;

/// Reward-supervised off-policy learning: `min_Q Σ_e mean (Q_e(s,a) − r − γ·V_targ(s'))²`.
///
/// The TD batch is the replay batch when there is one, else the preference segments' transitions
/// (MetaWorld without D_o).
#[derive(Debug, Clone)]
pub struct TwoPhase<V, S> {
    cfg: TdConfig,
    ac: ActorCritic,
    backend: V,
    reward: S,
}

impl<V: ValueUpdate, S: RewardSource> TwoPhase<V, S> {
    /// Builds the learner; backend then reward source draw their networks from the learner's RNG.
    pub fn new(
        cfg: TdConfig,
        init: AgentInit,
        make_backend: impl FnOnce(&TdConfig, usize, &mut Rng) -> Result<V>,
        make_reward: impl FnOnce(&mut Rng) -> Result<S>,
    ) -> Result<Self> {
        cfg.validate()?;
        let (mut ac, backend) =
            ActorCritic::with_backend(&cfg.network, init, |obs, rng| make_backend(&cfg, obs, rng))?;
        let reward = make_reward(&mut ac.rng)?;
        Ok(Self {
            cfg,
            ac,
            backend,
            reward,
        })
    }

    /// The reward source.
    pub fn reward_source(&self) -> &S {
        &self.reward
    }

    /// The reward source, mutably (to train a learned reward outside the update loop, as
    /// PEBBLE does after each feedback round).
    pub fn reward_source_mut(&mut self) -> &mut S {
        &mut self.reward
    }

    /// The networks.
    pub fn actor_critic(&self) -> &ActorCritic {
        &self.ac
    }

    /// The learner's hyper-parameters.
    pub fn config(&self) -> &TdConfig {
        &self.cfg
    }

    /// The backend.
    pub fn backend(&self) -> &V {
        &self.backend
    }

    /// A shape error naming `what` unless `pairs` has the learner's widths (checked before any
    /// reward model reads them).
    fn check_pair_widths(&self, what: &str, pairs: &PreferenceBatch) -> Result<()> {
        if (pairs.obs_dim(), pairs.act_dim()) != (self.ac.obs_dim(), self.ac.act_dim()) {
            return Err(IplError::shape(
                what,
                format!("obs/act widths {}/{}", self.ac.obs_dim(), self.ac.act_dim()),
                (pairs.obs_dim(), pairs.act_dim()),
            ));
        }
        Ok(())
    }

    /// Cosine annealing of the actor learning rate to 0 over `T` updates (stepped per update).
    fn actor_lr(&self) -> f64 {
        let lr = self.cfg.network.lr;
        match self.cfg.actor_cosine_steps {
            Some(t) => {
                let frac = (self.ac.steps.min(t)) as f64 / t as f64;
                0.5 * lr * (1.0 + (std::f64::consts::PI * frac).cos())
            }
            None => lr,
        }
    }

    /// The actor step with a cosine-scheduled learning rate, from `v_before` when the backend
    /// has a V (weighted likelihood) or on the current critics (reparameterised objective).
    /// Returns (loss, temperature metrics, lr).
    fn actor_step(
        &mut self,
        step: &StepData<'_>,
        v_before: Option<&[f32]>,
    ) -> Result<(f64, Metrics, f64)> {
        let lr = self.actor_lr();
        self.ac.actor_opt.set_lr(lr);
        let known = Known {
            v: v_before,
            q: None,
        };
        let rows = RowWeights::Mean(step.len());
        let (loss, temperature) = self
            .ac
            .policy_step(self.backend.policy(), step, known, rows)?;
        Ok((loss, temperature, lr))
    }

    /// TD regression of every critic on `r + γ·V_targ(s')` with the backend's current V.
    /// Returns (loss, mean Q before the step).
    fn critic_step(
        &mut self,
        flat: &Flat,
        step: &StepData<'_>,
        sa: &[f32],
        reward: &[f32],
    ) -> Result<(f64, f64)> {
        let (n, e) = (flat.layout.len(), self.ac.critic.ensemble());
        let v_next = self.backend.target_value(&mut self.ac.call(step))?;
        let y: Vec<f32> = (0..e)
            .flat_map(|_| (0..n).map(|i| reward[i] + flat.discount[i] * v_next[i]))
            .collect();
        let q = self.ac.critic_taped(sa, n)?;
        let q_mean = q.as_vec().iter().map(|v| *v as f64).sum::<f64>() / (e * n) as f64;
        let td = q
            .try_sub(t2(&self.ac.dev, y, e, n)?)
            .and_then(|d| d.try_square())
            .and_then(|d| d.try_mean())
            .map_err(backend_err)?;
        Ok((self.ac.critic_step(td)?, q_mean))
    }
}

impl<V: ValueUpdate + Clone, S: RewardSource + Clone> OfflineRL for TwoPhase<V, S> {
    fn update(&mut self, batch: &Batch) -> Result<Metrics> {
        batch.validate()?;
        if batch.rankings.is_some() {
            return Err(IplError::Unsupported {
                learner: format!("the {} learner", self.reward.name()),
                what: "K-way rankings (its reward model learns from pairs; use IPL with \
                       `preference = \"plackett_luce\"`)"
                    .into(),
            });
        }
        let flat = match (&batch.replay, &batch.preference) {
            (Some(r), _) => flatten(None, Some(r)),
            (None, Some(p)) => flatten(Some(p), None),
            (None, None) => {
                return Err(IplError::config("batch", "needs replay or preference data"))
            }
        };
        flat.check_widths("batch", self.ac.obs_dim(), self.ac.act_dim())?;
        if let Some(p) = &batch.preference {
            self.check_pair_widths("batch.preference", p)?;
        }
        // The reward model trains first, on the preference batch (MR); the TD step then reads
        // the live reward.
        let mut m = self.reward.update(batch, self.ac.steps)?;
        let n = flat.layout.len();
        let sa = flat.obs_action();
        let reward = self.reward.rewards(&flat, &sa)?;

        // 1. Value step against the target-critic minimum.
        let q_target = self.ac.target_min(&sa, n)?;
        let step = flat.step_data(&q_target);
        let value = self.backend.update_value(&mut self.ac.call(&step))?;

        // 2–3. Actor and critic: by default the actor first, with the pre-update V
        //      (docs/algorithm.md Q8), then TD on the updated V; PEBBLE steps the critics first.
        let ((actor_loss, temperature, lr), (q_loss, q_mean)) = if self.cfg.critic_first {
            let critic = self.critic_step(&flat, &step, &sa, &reward)?;
            (self.actor_step(&step, value.v_before.as_deref())?, critic)
        } else {
            let actor = self.actor_step(&step, value.v_before.as_deref())?;
            (actor, self.critic_step(&flat, &step, &sa, &reward)?)
        };

        // 4. Polyak target critics, every `target_every` updates.
        if self.ac.steps.is_multiple_of(self.cfg.target_every) {
            self.ac.update_targets(self.cfg.network.tau);
        }
        self.ac.steps += 1;

        m.extend(value.metrics);
        m.extend(temperature);
        m.insert("td_loss".into(), q_loss);
        m.insert("actor_loss".into(), actor_loss);
        m.insert("actor_lr".into(), lr);
        m.insert("q".into(), q_mean);
        m.insert(
            "reward".into(),
            reward.iter().map(|v| *v as f64).sum::<f64>() / n as f64,
        );
        check_finite(&m, self.ac.steps)?;
        Ok(m)
    }

    crate::actor_critic::forward_to_actor_critic!();

    fn num_params(&self) -> usize {
        self.ac.num_params() + self.backend.num_params() + self.reward.num_params()
    }

    fn save(&self, path: &Path) -> Result<()> {
        let mut w = CheckpointWriter::new();
        self.ac.save(&mut w);
        self.backend.save("backend", &mut w);
        self.reward.save(&mut w);
        w.meta(
            "algorithm",
            format!("{}-{}", self.reward.name(), self.backend.name()),
        );
        w.write(path)
    }

    fn load(&mut self, path: &Path) -> Result<()> {
        let r = CheckpointReader::open(path)?;
        let (mut ac, mut backend, mut reward) =
            (self.ac.clone(), self.backend.clone(), self.reward.clone());
        ac.load(&r)?;
        backend.load("backend", &r)?;
        reward.load(&r)?;
        (self.ac, self.backend, self.reward) = (ac, backend, reward);
        Ok(())
    }

    /// Trains the reward source on the whole buffer ([`RewardSource::fit_feedback`]).
    fn feedback_added(&mut self, feedback: &PreferenceBatch) -> Result<Metrics> {
        feedback.validate()?;
        self.check_pair_widths("feedback pairs", feedback)?;
        self.reward.fit_feedback(feedback)
    }

    /// The reward model's members' logits ([`RewardSource::pair_logits`]).
    fn preference_logits(&mut self, pairs: &PreferenceBatch) -> Result<(usize, Vec<f32>)> {
        self.check_pair_widths("preference pairs", pairs)?;
        self.reward.pair_logits(pairs)
    }
}

#[cfg(test)]
mod tests {
    //! The actor's cosine schedule against values worked out by hand, and the config the
    //! learner reports (its `actor_cosine_steps` is what the schedule reads).
    use super::*;
    use crate::config::{IqlConfig, NetworkConfig};
    use crate::methods::oracle_iql;

    fn oracle(actor_cosine_steps: Option<u64>) -> (TdConfig, crate::methods::OracleIql) {
        let cfg = TdConfig {
            network: NetworkConfig {
                hidden: vec![8, 8],
                lr: 1e-3,
                ..NetworkConfig::default()
            },
            actor_cosine_steps,
            ..TdConfig::default()
        };
        let init = AgentInit {
            obs_dim: 3,
            act_dim: 2,
            seed: 1,
        };
        let learner = oracle_iql(cfg.clone(), IqlConfig::default(), init).unwrap();
        (cfg, learner)
    }

    #[test]
    fn the_actor_learning_rate_follows_a_cosine_to_zero_over_its_steps_then_stays_there() {
        let (cfg, mut learner) = oracle(Some(4));
        assert_eq!(learner.config(), &cfg);
        // 0.5 · 1e-3 · (1 + cos(π·k/4)) for k = 0…4: cos = 1, 1/√2, 0, −1/√2, −1; then held at 0.
        let expected = [
            1e-3,
            0.5e-3 * (1.0 + std::f64::consts::FRAC_1_SQRT_2),
            0.5e-3,
            0.5e-3 * (1.0 - std::f64::consts::FRAC_1_SQRT_2),
            0.0,
            0.0,
        ];
        for (k, want) in expected.into_iter().enumerate() {
            learner.ac.steps = k as u64;
            let lr = learner.actor_lr();
            assert!((lr - want).abs() < 1e-15, "step {k}: {lr} against {want}");
        }
    }

    /// The TD step's target `y = r + γ(1 − d)·V(s')` and loss `mean_{e,i} (Q_e(s_i, a_i) − y_i)²`
    /// recomputed from the networks: Q before the update (the actor's step, which comes first,
    /// leaves the critics alone), V after it (the value step comes first and the critic step
    /// reads the updated V; IQL's V_targ(s') is V(s')).
    #[test]
    fn the_td_loss_regresses_every_critic_on_reward_plus_discounted_next_value() {
        use ipl_core::Transitions;
        use ndarray::{array, Array2};
        let (_, mut learner) = oracle(None);
        let n = 5;
        let rows = |cols: usize, phase: f32| {
            Array2::from_shape_fn((n, cols), |(i, k)| {
                ((i * cols + k) as f32 * 0.7 + phase).sin()
            })
        };
        let (obs, action, next_obs) = (rows(3, 0.0), rows(2, 1.0), rows(3, 2.0));
        let discount = array![0.99f32, 0.0, 0.9, 0.99, 0.5];
        let reward = array![1.0f32, -2.0, 0.5, 3.0, 0.0];
        let sa: Vec<f32> = (0..n)
            .flat_map(|i| {
                obs.row(i)
                    .to_vec()
                    .into_iter()
                    .chain(action.row(i).to_vec())
            })
            .collect();
        let dev = learner.ac.dev.clone();
        let critic = &learner.ac.critic;
        let q = critic
            .forward(critic.shared_input(&dev, &sa, n).unwrap())
            .unwrap()
            .as_vec();
        let batch = Batch {
            replay: Some(Transitions {
                obs,
                action,
                next_obs: next_obs.clone(),
                discount: discount.clone(),
                reward: Some(reward.clone()),
                window: None,
            }),
            ..Batch::default()
        };
        let m = learner.update(&batch).unwrap();
        let value = learner.backend.value();
        let flat_next: Vec<f32> = next_obs.iter().copied().collect();
        let v_next = value
            .forward(value.shared_input(&dev, &flat_next, n).unwrap())
            .unwrap()
            .as_vec();
        let e = q.len() / n;
        assert_eq!(e, 2, "both critics");
        let loss = (0..e * n)
            .map(|k| {
                let i = k % n;
                let y = f64::from(reward[i]) + f64::from(discount[i]) * f64::from(v_next[i]);
                (f64::from(q[k]) - y).powi(2)
            })
            .sum::<f64>()
            / (e * n) as f64;
        let q_mean = q.iter().map(|v| f64::from(*v)).sum::<f64>() / (e * n) as f64;
        let r_mean = reward.iter().map(|v| f64::from(*v)).sum::<f64>() / n as f64;
        for (name, want) in [("td_loss", loss), ("q", q_mean), ("reward", r_mean)] {
            let got = m[name];
            assert!(
                (got - want).abs() <= 1e-5 * want.abs().max(1e-3),
                "{name}: {got} against {want}"
            );
        }
    }

    #[test]
    fn without_a_schedule_the_actor_learning_rate_is_the_configured_one() {
        let (cfg, mut learner) = oracle(None);
        assert_eq!(learner.config(), &cfg);
        for k in [0, 1, 1_000_000] {
            learner.ac.steps = k;
            assert_eq!(learner.actor_lr(), 1e-3);
        }
    }
}
