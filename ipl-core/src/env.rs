//! The environment interface every evaluator, generator and online loop in ipl drives.
//!
//! It lives in `ipl-core` because it is an interface: simulators implement it in `ipl-envs`
//! (or in a user's crate), and the learners and the online loop only see the trait.

use crate::error::{IplError, Result};
use rand::Rng;
use serde::{Deserialize, Serialize};

/// A box-shaped continuous space `{a : low[i] ≤ a[i] ≤ high[i]}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BoxSpace {
    /// Lower bounds, one per dimension.
    pub low: Vec<f32>,
    /// Upper bounds, one per dimension.
    pub high: Vec<f32>,
}

impl BoxSpace {
    /// Builds a box, checking that the bounds have one length, are finite and `low ≤ high`.
    pub fn new(low: Vec<f32>, high: Vec<f32>) -> Result<Self> {
        if low.len() != high.len() {
            return Err(IplError::shape(
                "BoxSpace high",
                format!("[{}] (the length of low)", low.len()),
                [high.len()],
            ));
        }
        for (i, (&l, &h)) in low.iter().zip(&high).enumerate() {
            if !(l.is_finite() && h.is_finite() && l <= h) {
                return Err(IplError::InvalidValue {
                    what: "BoxSpace bounds".to_string(),
                    index: i,
                    reason: format!("need finite low <= high, got low {l}, high {h}"),
                });
            }
        }
        Ok(Self { low, high })
    }

    /// The box `[-1, 1]^dim`.
    pub fn symmetric_unit(dim: usize) -> Self {
        Self {
            low: vec![-1.0; dim],
            high: vec![1.0; dim],
        }
    }

    /// Number of dimensions.
    pub fn dim(&self) -> usize {
        self.low.len()
    }

    /// Clamps `a` into the box in place.
    ///
    /// Only the first `min(a.len(), dim)` entries are touched: a wrong-length action is left for
    /// [`Env::step`] to reject with a proper error, rather than being silently padded here.
    /// NaN stays NaN for the same reason.
    pub fn clamp(&self, a: &mut [f32]) {
        for ((x, &l), &h) in a.iter_mut().zip(&self.low).zip(&self.high) {
            // `f32::clamp` panics when l > h; `max`/`min` cannot, and `new` rules that out anyway.
            *x = x.max(l).min(h);
        }
    }

    /// Whether `a` has the box's length and every entry lies inside its bounds.
    pub fn contains(&self, a: &[f32]) -> bool {
        a.len() == self.dim()
            && a.iter()
                .zip(self.low.iter().zip(&self.high))
                .all(|(&x, (&l, &h))| l <= x && x <= h)
    }

    /// Draws a point uniformly from the box.
    pub fn sample(&self, rng: &mut impl Rng) -> Vec<f32> {
        self.low
            .iter()
            .zip(&self.high)
            .map(|(&l, &h)| if l < h { rng.gen_range(l..h) } else { l })
            .collect()
    }
}

/// What one environment step returns.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    /// The next observation.
    pub obs: Vec<f32>,
    /// The ground-truth reward (what the scripted labeller and the oracle see; IPL never does).
    pub reward: f64,
    /// The episode ended in a terminal state (no bootstrapping past it).
    pub terminated: bool,
    /// The episode was cut off by the time limit (bootstrapping past it is still valid).
    pub truncated: bool,
    /// The task is solved at this step.
    pub success: bool,
}

/// A reset-able, seeded, continuous-action environment.
///
/// Implementations apply their own time limit: the step that reaches
/// [`max_episode_steps`](Env::max_episode_steps) returns `truncated = true`.
pub trait Env {
    /// Short name used in logs.
    fn name(&self) -> &str;
    /// Length of an observation vector.
    fn obs_dim(&self) -> usize;
    /// Length of an action vector.
    fn act_dim(&self) -> usize;
    /// The valid actions.
    fn action_space(&self) -> &BoxSpace;
    /// The time limit in steps.
    fn max_episode_steps(&self) -> usize;
    /// Starts a new episode whose initial state is a pure function of `seed`; returns the first
    /// observation. Errors when the simulator behind the environment fails.
    fn reset(&mut self, seed: u64) -> Result<Vec<f32>>;
    /// Advances one step.
    ///
    /// Errors with [`IplError::Shape`] on an action of the wrong length and with
    /// [`IplError::InvalidValue`] on a non-finite entry.
    fn step(&mut self, action: &[f32]) -> Result<Step>;
}

/// A boxed environment is an environment, so `Vec<Box<dyn Env>>` can be evaluated in lockstep.
impl<E: Env + ?Sized> Env for Box<E> {
    fn name(&self) -> &str {
        (**self).name()
    }
    fn obs_dim(&self) -> usize {
        (**self).obs_dim()
    }
    fn act_dim(&self) -> usize {
        (**self).act_dim()
    }
    fn action_space(&self) -> &BoxSpace {
        (**self).action_space()
    }
    fn max_episode_steps(&self) -> usize {
        (**self).max_episode_steps()
    }
    fn reset(&mut self, seed: u64) -> Result<Vec<f32>> {
        (**self).reset(seed)
    }
    fn step(&mut self, action: &[f32]) -> Result<Step> {
        (**self).step(action)
    }
}

/// Checks an action's length and finiteness: what every [`Env::step`] must do before stepping.
pub fn check_action(env: &str, action: &[f32], act_dim: usize) -> Result<()> {
    check_vector(&format!("{env} action"), action, act_dim)
}

/// Checks that `values` (named `what` in the error) has `len` entries, all finite.
pub fn check_vector<T>(what: &str, values: &[T], len: usize) -> Result<()>
where
    T: Copy + Into<f64> + std::fmt::Display,
{
    if values.len() != len {
        return Err(IplError::shape(what, format!("[{len}]"), [values.len()]));
    }
    if let Some(index) = values.iter().position(|&v| !v.into().is_finite()) {
        return Err(IplError::InvalidValue {
            what: what.to_string(),
            index,
            reason: format!("expected a finite number, got {}", values[index]),
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clamp_and_contains() {
        let space = BoxSpace::new(vec![-1.0, 0.0], vec![1.0, 2.0]).unwrap();
        let mut a = [3.0, -5.0];
        assert!(!space.contains(&a));
        space.clamp(&mut a);
        assert_eq!(a, [1.0, 0.0]);
        assert!(space.contains(&a));
        assert!(!space.contains(&[0.0]));
    }

    #[test]
    fn new_rejects_bad_bounds() {
        assert!(BoxSpace::new(vec![0.0], vec![]).is_err());
        assert!(BoxSpace::new(vec![1.0], vec![0.0]).is_err());
        assert!(BoxSpace::new(vec![f32::NAN], vec![0.0]).is_err());
    }
}
