//! The evaluation protocol (docs/algorithm.md §6): run whole episodes with actions clamped to
//! the bounds, and report the mean/std return, the success rate (any successful step in an
//! episode) and the mean length.
//!
//! [`evaluate_lockstep`] steps several copies of an environment together so that a learned
//! policy is queried once per time step for all of them (one batched forward pass instead of one
//! per episode and step); [`evaluate`] is the one-copy case for policies that act on one
//! observation at a time (scripted experts, random actions).

use crate::env::Env;
use crate::error::{IplError, Result};
use serde::{Deserialize, Serialize};

/// Statistics over a set of evaluation episodes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalStats {
    /// Mean of the per-episode (undiscounted) returns.
    pub mean_return: f64,
    /// Population standard deviation of the returns (numpy's default, as logged by the
    /// reference as `reward_std`).
    pub std_return: f64,
    /// Fraction of episodes in which any step was successful.
    pub success_rate: f64,
    /// Mean episode length in steps.
    pub mean_length: f64,
    /// Each episode's return, in episode order.
    pub returns: Vec<f64>,
    /// Whether each episode had a successful step, in episode order.
    pub successes: Vec<bool>,
}

impl EvalStats {
    fn from_episodes(returns: Vec<f64>, successes: Vec<bool>, total_len: usize) -> Self {
        let n = returns.len() as f64;
        let mean_return = returns.iter().sum::<f64>() / n;
        let var = returns
            .iter()
            .map(|r| (r - mean_return).powi(2))
            .sum::<f64>()
            / n;
        Self {
            mean_return,
            std_return: var.sqrt(),
            success_rate: successes.iter().filter(|&&s| s).count() as f64 / n,
            mean_length: total_len as f64 / n,
            returns,
            successes,
        }
    }
}

/// Runs `episodes` episodes of `policy` in `env`, one after the other; episode `i` is reset
/// with `seed + i` (wrapping). `policy` sees one observation and returns one action.
///
/// Each action is clamped to [`Env::action_space`] before stepping. An episode ends when the env
/// reports `terminated` or `truncated`, or, as a guard against an env that never does, after
/// [`Env::max_episode_steps`] steps. Errors from the policy or the env are returned as they are.
pub fn evaluate<E: Env + ?Sized>(
    env: &mut E,
    policy: &mut dyn FnMut(&[f32]) -> Result<Vec<f32>>,
    episodes: usize,
    seed: u64,
) -> Result<EvalStats> {
    evaluate_lockstep(
        std::slice::from_mut(&mut EnvRef(env)),
        policy,
        episodes,
        seed,
    )
}

/// [`evaluate`] with `envs.len()` copies of one environment stepped in lockstep: episodes are
/// handed out in waves of `envs.len()` (copy `j` of wave `w` runs episode `w·L + j`, reset with
/// `seed + w·L + j`), and at every time step `policy` receives the observations of the copies
/// whose episode is still running, as `[n, obs_dim]` row-major rows in copy order, and returns
/// `[n, act_dim]`. Episode seeds and the per-episode statistics are those of [`evaluate`]; a
/// deterministic row-wise policy therefore gives the same returns for any number of copies.
///
/// Errors: no copy, copies of different widths, a policy output of the wrong length, and
/// anything the policy or an env reports.
pub fn evaluate_lockstep<E: Env>(
    envs: &mut [E],
    policy: &mut dyn FnMut(&[f32]) -> Result<Vec<f32>>,
    episodes: usize,
    seed: u64,
) -> Result<EvalStats> {
    if episodes == 0 {
        return Err(IplError::config("evaluate.episodes", "must be >= 1"));
    }
    let Some(first) = envs.first() else {
        return Err(IplError::config(
            "evaluate.envs",
            "need at least one environment",
        ));
    };
    let (obs_dim, act_dim) = (first.obs_dim(), first.act_dim());
    if let Some(e) = envs
        .iter()
        .find(|e| e.obs_dim() != obs_dim || e.act_dim() != act_dim)
    {
        return Err(IplError::shape(
            format!("evaluation copy {}", e.name()),
            format!("obs/act widths {obs_dim}/{act_dim}"),
            (e.obs_dim(), e.act_dim()),
        ));
    }
    if act_dim == 0 {
        return Err(IplError::shape(
            format!("{} action space", first.name()),
            "at least one dimension",
            [0usize],
        ));
    }
    let lanes = envs.len();
    let mut returns = vec![0.0f64; episodes];
    let mut successes = vec![false; episodes];
    let mut total_len = 0usize;
    for wave_start in (0..episodes).step_by(lanes) {
        let wave = (episodes - wave_start).min(lanes);
        let mut lanes_now: Vec<Lane> = Vec::with_capacity(wave);
        for (j, env) in envs.iter_mut().take(wave).enumerate() {
            let episode = wave_start + j;
            let obs = env.reset(seed.wrapping_add(episode as u64))?;
            lanes_now.push(Lane {
                episode,
                len: 0,
                obs,
                done: false,
            });
        }
        let mut rows = Vec::with_capacity(wave * obs_dim);
        loop {
            rows.clear();
            let mut n = 0;
            for lane in lanes_now.iter().filter(|l| !l.done) {
                rows.extend_from_slice(&lane.obs);
                n += 1;
            }
            if n == 0 {
                break;
            }
            let actions = policy(&rows)?;
            if actions.len() != n * act_dim {
                return Err(IplError::shape(
                    "policy actions",
                    format!("[{n}, {act_dim}]"),
                    [actions.len()],
                ));
            }
            let running = lanes_now
                .iter_mut()
                .zip(envs.iter_mut())
                .filter(|(l, _)| !l.done);
            for ((lane, env), action) in running.zip(actions.chunks(act_dim)) {
                let mut action = action.to_vec();
                env.action_space().clamp(&mut action);
                let step = env.step(&action)?;
                returns[lane.episode] += step.reward;
                successes[lane.episode] |= step.success;
                lane.len += 1;
                lane.obs = step.obs;
                if step.terminated || step.truncated || lane.len >= env.max_episode_steps() {
                    total_len += lane.len;
                    lane.done = true;
                }
            }
        }
    }
    Ok(EvalStats::from_episodes(returns, successes, total_len))
}

/// One environment copy's running episode.
struct Lane {
    episode: usize,
    len: usize,
    obs: Vec<f32>,
    done: bool,
}

/// Lets [`evaluate`] lend one `&mut E` (possibly unsized) to [`evaluate_lockstep`].
struct EnvRef<'a, E: Env + ?Sized>(&'a mut E);

impl<E: Env + ?Sized> Env for EnvRef<'_, E> {
    fn name(&self) -> &str {
        self.0.name()
    }
    fn obs_dim(&self) -> usize {
        self.0.obs_dim()
    }
    fn act_dim(&self) -> usize {
        self.0.act_dim()
    }
    fn action_space(&self) -> &crate::env::BoxSpace {
        self.0.action_space()
    }
    fn max_episode_steps(&self) -> usize {
        self.0.max_episode_steps()
    }
    fn reset(&mut self, seed: u64) -> Result<Vec<f32>> {
        self.0.reset(seed)
    }
    fn step(&mut self, action: &[f32]) -> Result<crate::env::Step> {
        self.0.step(action)
    }
}
