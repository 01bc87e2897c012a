//! MetaWorld-style offline episodes for [`PointReach`] (docs/algorithm.md §5.5): expert, noisy expert,
//! wrong-goal expert and uniform-random rollouts.

use crate::env::Env;
use crate::expert::expert_action;
use crate::point_reach::{observed_goal, sample_far_point, PointReach, PointReachConfig};
use ipl_core::{IplError, Result};
use ipl_data::{Episode, ACTION_CLIP};
use ndarray::{Array1, Array2};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

/// Which behaviour produced an episode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EpisodeKind {
    /// The scripted expert plus small Gaussian noise.
    Expert,
    /// The scripted expert plus large Gaussian noise.
    NoisyExpert,
    /// The expert steering to a different random goal than the observed one, plus noise.
    WrongGoal,
    /// Uniform-random actions.
    Random,
}

impl EpisodeKind {
    /// All kinds, in the order [`generate_episodes`] emits them.
    pub const ALL: [EpisodeKind; 4] = [
        EpisodeKind::Expert,
        EpisodeKind::NoisyExpert,
        EpisodeKind::WrongGoal,
        EpisodeKind::Random,
    ];

    /// Short snake-case name for reports.
    pub fn name(self) -> &'static str {
        match self {
            EpisodeKind::Expert => "expert",
            EpisodeKind::NoisyExpert => "noisy_expert",
            EpisodeKind::WrongGoal => "wrong_goal",
            EpisodeKind::Random => "random",
        }
    }

    /// Index of the kind in [`EpisodeKind::ALL`]; also names its RNG stream.
    fn id(self) -> u64 {
        match self {
            EpisodeKind::Expert => 0,
            EpisodeKind::NoisyExpert => 1,
            EpisodeKind::WrongGoal => 2,
            EpisodeKind::Random => 3,
        }
    }
}

/// How many episodes of each kind to generate and how much action noise each gets.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GeneratorConfig {
    /// Number of expert episodes.
    pub expert: usize,
    /// Number of noisy-expert episodes.
    pub noisy_expert: usize,
    /// Number of wrong-goal episodes.
    pub wrong_goal: usize,
    /// Number of uniform-random episodes.
    pub random: usize,
    /// Std of the Gaussian action noise of the expert.
    pub expert_noise: f32,
    /// Std of the Gaussian action noise of the noisy expert.
    pub noisy_noise: f32,
    /// Std of the Gaussian action noise of the wrong-goal expert.
    pub wrong_goal_noise: f32,
}

impl Default for GeneratorConfig {
    fn default() -> Self {
        Self {
            expert: 50,
            noisy_expert: 50,
            wrong_goal: 50,
            random: 50,
            expert_noise: 0.1,
            noisy_noise: 0.5,
            wrong_goal_noise: 0.3,
        }
    }
}

impl GeneratorConfig {
    /// `n` episodes of every kind, the noise levels as [`GeneratorConfig::default`] has them.
    pub fn each_kind(n: usize) -> Self {
        Self {
            expert: n,
            noisy_expert: n,
            wrong_goal: n,
            random: n,
            ..Self::default()
        }
    }

    /// Checks that the noise levels are finite and non-negative and that at least one episode
    /// is requested.
    pub fn validate(&self) -> Result<()> {
        for (field, std) in [
            ("expert_noise", self.expert_noise),
            ("noisy_noise", self.noisy_noise),
            ("wrong_goal_noise", self.wrong_goal_noise),
        ] {
            if !(std.is_finite() && std >= 0.0) {
                return Err(IplError::config(
                    format!("generator.{field}"),
                    format!("must be finite and >= 0, got {std}"),
                ));
            }
        }
        if self.total() == 0 {
            return Err(IplError::config(
                "generator",
                "asks for 0 episodes in total; set at least one count >= 1",
            ));
        }
        Ok(())
    }

    /// Number of episodes of `kind`.
    pub fn count(&self, kind: EpisodeKind) -> usize {
        match kind {
            EpisodeKind::Expert => self.expert,
            EpisodeKind::NoisyExpert => self.noisy_expert,
            EpisodeKind::WrongGoal => self.wrong_goal,
            EpisodeKind::Random => self.random,
        }
    }

    /// Gaussian action-noise std of `kind` (0 for random episodes).
    pub fn noise(&self, kind: EpisodeKind) -> f32 {
        match kind {
            EpisodeKind::Expert => self.expert_noise,
            EpisodeKind::NoisyExpert => self.noisy_noise,
            EpisodeKind::WrongGoal => self.wrong_goal_noise,
            EpisodeKind::Random => 0.0,
        }
    }

    /// Total number of episodes.
    pub fn total(&self) -> usize {
        EpisodeKind::ALL.iter().map(|&k| self.count(k)).sum()
    }

    /// The kind of every episode [`generate_episodes`] returns, index for index.
    pub fn kinds(&self) -> Vec<EpisodeKind> {
        EpisodeKind::ALL
            .iter()
            .flat_map(|&k| std::iter::repeat_n(k, self.count(k)))
            .collect()
    }
}

/// Generates `gen_cfg.total()` episodes: all expert episodes first, then noisy-expert,
/// wrong-goal and random ones (see [`GeneratorConfig::kinds`]).
///
/// Episode `j` of a kind draws everything (reset seed, wrong goal, noise) from ChaCha8 seeded
/// with `seed` on a stream made of the kind and `j`, so it does not change when the counts of
/// other kinds change. Actions are clipped to `±(1 − 1e-5)` after the noise, as in reference
/// (docs/algorithm.md §5.5), and stored as clipped. Every episode runs to the horizon (`terminal = false`);
/// `success` is whether any step succeeded.
pub fn generate_episodes(
    env_cfg: &PointReachConfig,
    gen_cfg: &GeneratorConfig,
    seed: u64,
) -> Result<Vec<Episode>> {
    gen_cfg.validate()?;
    let mut env = PointReach::new(env_cfg.clone())?;
    let mut episodes = Vec::with_capacity(gen_cfg.total());
    for kind in EpisodeKind::ALL {
        for j in 0..gen_cfg.count(kind) {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            // Streams are 2^64 apart in ChaCha's keystream: no overlap between episodes.
            rng.set_stream((kind.id() << 48) | j as u64);
            episodes.push(rollout(&mut env, kind, gen_cfg.noise(kind), &mut rng)?);
        }
    }
    Ok(episodes)
}

/// Runs one episode of `kind` in `env`, drawing its randomness from `rng`.
fn rollout(
    env: &mut PointReach,
    kind: EpisodeKind,
    noise_std: f32,
    rng: &mut ChaCha8Rng,
) -> Result<Episode> {
    let noise = Normal::new(0.0f32, noise_std)
        .map_err(|e| IplError::config("generator noise", e.to_string()))?;
    let mut obs = env.reset(rng.gen())?;
    let cfg = env.config();
    let true_goal = observed_goal(&obs)?;
    let goal = match kind {
        EpisodeKind::WrongGoal => {
            // At least min_goal_distance from the true goal, so the decoy is really wrong.
            let g = sample_far_point(
                rng,
                [f64::from(true_goal[0]), f64::from(true_goal[1])],
                f64::from(cfg.spawn_half_width),
                f64::from(cfg.min_goal_distance),
            );
            [g[0] as f32, g[1] as f32]
        }
        _ => true_goal,
    };
    let horizon = cfg.horizon;
    let (obs_dim, act_dim) = (env.obs_dim(), env.act_dim());
    let mut all_obs = Vec::with_capacity((horizon + 1) * obs_dim);
    let mut actions = Vec::with_capacity(horizon * act_dim);
    let mut rewards = Vec::with_capacity(horizon);
    let mut success = false;
    all_obs.extend_from_slice(&obs);
    let terminal = loop {
        let mut a = match kind {
            EpisodeKind::Random => [rng.gen_range(-1.0..=1.0), rng.gen_range(-1.0..=1.0)],
            _ => {
                let [a0, a1] = expert_action(&obs, goal)?;
                [a0 + noise.sample(rng), a1 + noise.sample(rng)]
            }
        };
        for x in &mut a {
            *x = x.clamp(-ACTION_CLIP, ACTION_CLIP);
        }
        let step = env.step(&a)?;
        actions.extend_from_slice(&a);
        rewards.push(step.reward as f32);
        success |= step.success;
        obs = step.obs;
        all_obs.extend_from_slice(&obs);
        if step.terminated || step.truncated {
            break step.terminated;
        }
    };
    let t = rewards.len();
    let shape_err = |e: ndarray::ShapeError| IplError::shape("generated episode", "[T, dim]", e);
    Ok(Episode {
        obs: Array2::from_shape_vec((t + 1, obs_dim), all_obs).map_err(shape_err)?,
        action: Array2::from_shape_vec((t, act_dim), actions).map_err(shape_err)?,
        reward: Array1::from(rewards),
        terminal,
        success,
    })
}
