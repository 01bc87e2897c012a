//! A simulator written outside ipl and registered by name: the built-in reaching task under a
//! constant wind, which a config selects for evaluation (and an online run for training) with
//! `[env] name = "windy_reach"` and `wind = [wx, wy]`.

use ipl::core::{BoxSpace, Env, IplError, Result, Step};
use ipl::envs::{EnvSpec, PointReach, PointReachConfig};
use serde::{Deserialize, Serialize};

/// The built-in task's point mass with `wind` added to every action before the task clips it
/// to its action box: the same observations, a different dynamics.
pub struct WindyReach {
    task: PointReach,
    wind: [f32; 2],
}

impl Env for WindyReach {
    fn name(&self) -> &str {
        "windy_reach"
    }

    fn obs_dim(&self) -> usize {
        self.task.obs_dim()
    }

    fn act_dim(&self) -> usize {
        self.task.act_dim()
    }

    fn action_space(&self) -> &BoxSpace {
        self.task.action_space()
    }

    fn max_episode_steps(&self) -> usize {
        self.task.max_episode_steps()
    }

    fn reset(&mut self, seed: u64) -> Result<Vec<f32>> {
        self.task.reset(seed)
    }

    fn step(&mut self, action: &[f32]) -> Result<Step> {
        ipl::core::env::check_action("windy_reach", action, self.act_dim())?;
        let pushed: Vec<f32> = action.iter().zip(self.wind).map(|(a, w)| a + w).collect();
        self.task.step(&pushed)
    }
}

/// Its config: `[env] name = "windy_reach"`, `wind = [wx, wy]` (each in `[-1, 1]`).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WindyReachConfig {
    /// The push added to every action.
    pub wind: [f32; 2],
}

#[typetag::serde(name = "windy_reach")]
impl EnvSpec for WindyReachConfig {
    fn make(&self, _seed: u64) -> Result<Box<dyn Env>> {
        if let Some(w) = self.wind.iter().find(|w| !(-1.0..=1.0).contains(*w)) {
            return Err(IplError::config(
                "env.wind",
                format!("each component must be in [-1, 1], got {w}"),
            ));
        }
        let task = PointReach::new(PointReachConfig::default())?;
        Ok(Box::new(WindyReach {
            task,
            wind: self.wind,
        }))
    }
}
