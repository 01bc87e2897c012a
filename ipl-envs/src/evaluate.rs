//! The evaluation loop of reference §1.4: run whole episodes, clamp actions to the bounds, and
//! report the mean/std return, the success rate (max over each episode) and the mean length.

use crate::env::Env;
use ipl_core::{IplError, Result};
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
    /// Each episode's return, in order.
    pub returns: Vec<f64>,
}

/// Runs `episodes` episodes of `policy` in `env`; episode `i` is reset with `seed + i`
/// (wrapping).
///
/// Each action is clamped to [`Env::action_space`] before stepping. An episode ends when the env
/// reports `terminated` or `truncated`, or, as a guard against an env that never does, after
/// [`Env::max_episode_steps`] steps. Errors from the policy or the env are returned as they are.
pub fn evaluate(
    env: &mut dyn Env,
    policy: &mut dyn FnMut(&[f32]) -> Result<Vec<f32>>,
    episodes: usize,
    seed: u64,
) -> Result<EvalStats> {
    if episodes == 0 {
        return Err(IplError::config("evaluate.episodes", "must be >= 1"));
    }
    let mut returns = Vec::with_capacity(episodes);
    let mut successes = 0usize;
    let mut total_len = 0usize;
    for i in 0..episodes {
        let mut obs = env.reset(seed.wrapping_add(i as u64))?;
        let (mut ret, mut len, mut success) = (0.0f64, 0usize, false);
        loop {
            let mut action = policy(&obs)?;
            env.action_space().clamp(&mut action);
            let step = env.step(&action)?;
            ret += step.reward;
            len += 1;
            success |= step.success;
            obs = step.obs;
            if step.terminated || step.truncated || len >= env.max_episode_steps() {
                break;
            }
        }
        returns.push(ret);
        successes += usize::from(success);
        total_len += len;
    }
    let n = episodes as f64;
    let mean_return = returns.iter().sum::<f64>() / n;
    let var = returns
        .iter()
        .map(|r| (r - mean_return).powi(2))
        .sum::<f64>()
        / n;
    Ok(EvalStats {
        mean_return,
        std_return: var.sqrt(),
        success_rate: successes as f64 / n,
        mean_length: total_len as f64 / n,
        returns,
    })
}
