//! `PointReach`: a 2-D point mass that must be driven to a goal, the built-in continuous-control
//! task that stands in for MetaWorld in tests and examples (no simulator dependency).
//!
//! State: position `p` and velocity `v` in the plane, goal `g`. Observation
//! `[px, py, vx, vy, gx, gy]`; action: a force in `[-1, 1]^2`. Damped double integrator,
//! semi-implicit Euler:
//!
//! ```text
//! v ← v + dt · (max_accel · a − damping · v)
//! p ← p + dt · v          (walls at ±arena_half_width stop the point)
//! r = −‖p − g‖            (after the move), success ⇔ ‖p − g‖ < success_radius
//! ```
//!
//! The defaults were calibrated (see `tests/point_reach.rs`) so that the scripted expert
//! settles on the goal in about 20 of the 50 steps while uniform-random forcing barely moves the
//! point, which makes the ground-truth return a sharp signal for preference labels.

use crate::env::{check_action, BoxSpace, Env, Step};
use ipl_core::{IplError, Result};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Observation length of [`PointReach`]: `[px, py, vx, vy, gx, gy]`.
pub const OBS_DIM: usize = 6;
/// Action length of [`PointReach`].
pub const ACT_DIM: usize = 2;

/// Rejection-sampling budget for a goal far enough from a reference point; past it a
/// deterministic fallback (the opposite corner) is used so that reset can never spin.
const MAX_GOAL_TRIES: usize = 1000;

/// Parameters of [`PointReach`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PointReachConfig {
    /// Time limit in steps; there is no early termination.
    pub horizon: usize,
    /// Integration step in seconds.
    pub dt: f32,
    /// Acceleration produced by a unit action.
    pub max_accel: f32,
    /// Linear velocity damping coefficient (1/s).
    pub damping: f32,
    /// Start and goal are drawn uniformly from `[-spawn_half_width, spawn_half_width]^2`.
    pub spawn_half_width: f32,
    /// Walls at `±arena_half_width` in each coordinate keep the point (and observations) bounded.
    pub arena_half_width: f32,
    /// Minimum start-to-goal distance at reset (at most `spawn_half_width`).
    pub min_goal_distance: f32,
    /// The task counts as solved while the point is closer than this to the goal.
    pub success_radius: f32,
}

impl Default for PointReachConfig {
    fn default() -> Self {
        Self {
            horizon: 50,
            dt: 0.1,
            max_accel: 1.5,
            damping: 1.0,
            spawn_half_width: 1.0,
            arena_half_width: 1.5,
            min_goal_distance: 0.5,
            success_radius: 0.1,
        }
    }
}

fn positive(field: &str, value: f32) -> Result<()> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(IplError::config(
            format!("point_reach.{field}"),
            format!("must be finite and > 0, got {value}"),
        ))
    }
}

impl PointReachConfig {
    /// Checks every field; called by [`PointReach::new`].
    pub fn validate(&self) -> Result<()> {
        if self.horizon == 0 {
            return Err(IplError::config("point_reach.horizon", "must be >= 1"));
        }
        positive("dt", self.dt)?;
        positive("max_accel", self.max_accel)?;
        positive("spawn_half_width", self.spawn_half_width)?;
        positive("success_radius", self.success_radius)?;
        if !(self.damping.is_finite() && self.damping >= 0.0) {
            return Err(IplError::config(
                "point_reach.damping",
                format!("must be finite and >= 0, got {}", self.damping),
            ));
        }
        // Explicit damping with dt·damping > 1 would flip the velocity's sign every step.
        if self.dt * self.damping > 1.0 {
            return Err(IplError::config(
                "point_reach.damping",
                format!(
                    "dt * damping must be <= 1 for stable integration, got {}",
                    self.dt * self.damping
                ),
            ));
        }
        if !(self.arena_half_width.is_finite() && self.arena_half_width >= self.spawn_half_width) {
            return Err(IplError::config(
                "point_reach.arena_half_width",
                format!(
                    "must be finite and >= spawn_half_width ({}), got {}",
                    self.spawn_half_width, self.arena_half_width
                ),
            ));
        }
        // The bound keeps rejection sampling cheap and the corner fallback valid.
        if !(self.min_goal_distance >= 0.0 && self.min_goal_distance <= self.spawn_half_width) {
            return Err(IplError::config(
                "point_reach.min_goal_distance",
                format!(
                    "must be in [0, spawn_half_width = {}], got {}",
                    self.spawn_half_width, self.min_goal_distance
                ),
            ));
        }
        Ok(())
    }
}

/// Reads the goal `[gx, gy]` out of a [`PointReach`] observation.
pub fn observed_goal(obs: &[f32]) -> Result<[f32; 2]> {
    if obs.len() != OBS_DIM {
        return Err(IplError::shape(
            "PointReach observation",
            format!("[{OBS_DIM}]"),
            [obs.len()],
        ));
    }
    Ok([obs[4], obs[5]])
}

/// Draws a point uniformly in `[-half, half]^2` at least `min_dist` from `from`.
///
/// `min_dist <= half` (checked by [`PointReachConfig::validate`]) makes the opposite-corner
/// fallback at least `half·√2` away, so the guarantee holds even if rejection runs out.
pub(crate) fn sample_far_point(
    rng: &mut impl Rng,
    from: [f64; 2],
    half: f64,
    min_dist: f64,
) -> [f64; 2] {
    for _ in 0..MAX_GOAL_TRIES {
        let g = [rng.gen_range(-half..=half), rng.gen_range(-half..=half)];
        if dist(g, from) >= min_dist {
            return g;
        }
    }
    let corner = |x: f64| if x >= 0.0 { -half } else { half };
    [corner(from[0]), corner(from[1])]
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// The point-mass reaching task; see the module docs for the dynamics.
#[derive(Debug, Clone)]
pub struct PointReach {
    config: PointReachConfig,
    space: BoxSpace,
    // f64 state so that integration error does not depend on the f32 observation rounding.
    pos: [f64; 2],
    vel: [f64; 2],
    goal: [f64; 2],
    t: usize,
}

impl PointReach {
    /// Validates `config` and builds the env, already reset with seed 0.
    pub fn new(config: PointReachConfig) -> Result<Self> {
        config.validate()?;
        let mut env = Self {
            config,
            space: BoxSpace::symmetric_unit(ACT_DIM),
            pos: [0.0; 2],
            vel: [0.0; 2],
            goal: [0.0; 2],
            t: 0,
        };
        env.reset(0)?;
        Ok(env)
    }

    /// The configuration.
    pub fn config(&self) -> &PointReachConfig {
        &self.config
    }

    /// The current goal.
    pub fn goal(&self) -> [f32; 2] {
        [self.goal[0] as f32, self.goal[1] as f32]
    }

    /// Distance from the point to the goal.
    pub fn distance_to_goal(&self) -> f64 {
        dist(self.pos, self.goal)
    }

    /// Steps taken since the last reset.
    pub fn elapsed_steps(&self) -> usize {
        self.t
    }

    fn observation(&self) -> Vec<f32> {
        [
            self.pos[0],
            self.pos[1],
            self.vel[0],
            self.vel[1],
            self.goal[0],
            self.goal[1],
        ]
        .iter()
        .map(|&x| x as f32)
        .collect()
    }
}

impl Env for PointReach {
    fn name(&self) -> &str {
        "point_reach"
    }

    fn obs_dim(&self) -> usize {
        OBS_DIM
    }

    fn act_dim(&self) -> usize {
        ACT_DIM
    }

    fn action_space(&self) -> &BoxSpace {
        &self.space
    }

    fn max_episode_steps(&self) -> usize {
        self.config.horizon
    }

    fn reset(&mut self, seed: u64) -> Result<Vec<f32>> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let half = f64::from(self.config.spawn_half_width);
        self.pos = [rng.gen_range(-half..=half), rng.gen_range(-half..=half)];
        self.goal = sample_far_point(
            &mut rng,
            self.pos,
            half,
            f64::from(self.config.min_goal_distance),
        );
        self.vel = [0.0; 2];
        self.t = 0;
        Ok(self.observation())
    }

    /// Out-of-range actions are clipped to `[-1, 1]` (the actuator limit); wrong-length or
    /// non-finite actions, and steps past the horizon, are errors.
    fn step(&mut self, action: &[f32]) -> Result<Step> {
        check_action("PointReach", action, ACT_DIM)?;
        if self.t >= self.config.horizon {
            return Err(IplError::InvalidValue {
                what: "PointReach step".to_string(),
                index: self.t,
                reason: format!(
                    "the episode ended at the horizon ({}); call reset first",
                    self.config.horizon
                ),
            });
        }
        let c = &self.config;
        let (dt, accel, damping) = (
            f64::from(c.dt),
            f64::from(c.max_accel),
            f64::from(c.damping),
        );
        let wall = f64::from(c.arena_half_width);
        for (i, &a) in action.iter().enumerate() {
            let a = f64::from(a.clamp(-1.0, 1.0));
            self.vel[i] += dt * (accel * a - damping * self.vel[i]);
            self.pos[i] += dt * self.vel[i];
            // Inelastic wall: keeps random rollouts inside a bounded region.
            if self.pos[i].abs() > wall {
                self.pos[i] = wall.copysign(self.pos[i]);
                self.vel[i] = 0.0;
            }
        }
        self.t += 1;
        let d = self.distance_to_goal();
        Ok(Step {
            obs: self.observation(),
            reward: -d,
            terminated: false,
            truncated: self.t >= c.horizon,
            success: d < f64::from(c.success_radius),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_config_is_valid_and_bad_ones_are_not() {
        PointReachConfig::default().validate().unwrap();
        let bad = [
            PointReachConfig {
                horizon: 0,
                ..Default::default()
            },
            PointReachConfig {
                dt: f32::NAN,
                ..Default::default()
            },
            PointReachConfig {
                arena_half_width: 0.5,
                ..Default::default()
            },
            PointReachConfig {
                min_goal_distance: 2.0,
                ..Default::default()
            },
            PointReachConfig {
                damping: 20.0,
                ..Default::default()
            },
        ];
        for cfg in bad {
            assert!(PointReach::new(cfg).is_err());
        }
    }

    #[test]
    fn reset_respects_spawn_box_and_min_distance() {
        let mut env = PointReach::new(PointReachConfig::default()).unwrap();
        for seed in 0..200 {
            let obs = env.reset(seed).unwrap();
            assert!(obs.iter().all(|x| x.abs() <= 1.0));
            assert_eq!(&obs[2..4], &[0.0, 0.0]);
            assert!(env.distance_to_goal() >= 0.5);
        }
    }

    #[test]
    fn zero_action_keeps_the_point_still_and_reward_is_minus_distance() {
        let mut env = PointReach::new(PointReachConfig::default()).unwrap();
        let obs = env.reset(3).unwrap();
        let step = env.step(&[0.0, 0.0]).unwrap();
        assert_eq!(&step.obs[..], &obs[..]);
        let d = f64::from(obs[0] - obs[4]).hypot(f64::from(obs[1] - obs[5]));
        assert!((step.reward + d).abs() < 1e-6);
    }

    #[test]
    fn horizon_truncates_and_stepping_past_it_errors() {
        let cfg = PointReachConfig {
            horizon: 3,
            ..Default::default()
        };
        let mut env = PointReach::new(cfg).unwrap();
        env.reset(0).unwrap();
        let flags: Vec<_> = (0..3)
            .map(|_| env.step(&[1.0, 1.0]).unwrap())
            .map(|s| (s.terminated, s.truncated))
            .collect();
        assert_eq!(flags, [(false, false), (false, false), (false, true)]);
        assert!(env.step(&[0.0, 0.0]).is_err());
    }

    #[test]
    fn walls_stop_the_point() {
        let mut env = PointReach::new(PointReachConfig {
            horizon: 500,
            ..Default::default()
        })
        .unwrap();
        env.reset(0).unwrap();
        let mut last = Vec::new();
        for _ in 0..500 {
            last = env.step(&[1.0, -1.0]).unwrap().obs;
        }
        assert_eq!(&last[..4], &[1.5, -1.5, 0.0, 0.0]);
    }
}
