//! The scripted expert for [`PointReach`](crate::PointReach): a PD controller on position.

use crate::point_reach::OBS_DIM;
use ipl_core::{IplError, Result};

/// Proportional gain on the position error.
pub const EXPERT_KP: f32 = 3.0;
/// Derivative gain on the velocity (together with the env's damping this makes the approach
/// close to critically damped, so the point settles on the goal instead of orbiting it).
pub const EXPERT_KD: f32 = 2.0;

/// The expert's action `clip(KP·(goal − p) − KD·v, −1, 1)` for a [`PointReach`] observation.
///
/// `goal` is an argument rather than read from `obs` so that the same controller can be pointed
/// at a wrong goal (the "wrong-goal expert" of docs/algorithm.md §5.5); use
/// [`observed_goal`](crate::point_reach::observed_goal) for the true one.
///
/// [`PointReach`]: crate::PointReach
pub fn expert_action(obs: &[f32], goal: [f32; 2]) -> Result<[f32; 2]> {
    if obs.len() != OBS_DIM {
        return Err(IplError::shape(
            "expert_action observation",
            format!("[{OBS_DIM}]"),
            [obs.len()],
        ));
    }
    let axis =
        |i: usize| (EXPERT_KP * (goal[i] - obs[i]) - EXPERT_KD * obs[2 + i]).clamp(-1.0, 1.0);
    Ok([axis(0), axis(1)])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pushes_toward_the_goal_and_saturates() {
        let obs = [0.0, 0.0, 0.0, 0.0, 9.0, 9.0];
        let a = expert_action(&obs, [1.0, -0.1]).unwrap();
        assert_eq!(a[0], 1.0, "3·1.0 saturates at 1");
        assert!((a[1] + 0.3).abs() < 1e-6, "3·(−0.1) = −0.3, got {}", a[1]);
        // Velocity toward the goal is braked.
        let moving = [0.0, 0.0, 1.0, 0.0, 0.0, 0.0];
        assert_eq!(expert_action(&moving, [0.1, 0.0]).unwrap()[0], -1.0);
        assert!(expert_action(&obs[..5], [0.0, 0.0]).is_err());
    }
}
