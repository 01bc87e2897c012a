//! Native MuJoCo locomotion tasks (feature `mujoco`): Gymnasium 1.4.0's `Hopper-v5`,
//! `Walker2d-v5` and `HalfCheetah-v5`, simulated through `mujoco-rs` 7.0.0 (MuJoCo 3.17.0).
//!
//! [`Locomotion`] follows Gymnasium's code step for step. With the default
//! [`LocomotionConfig`] and the same MuJoCo library, it gives the same observations, rewards and
//! termination flags as `gymnasium.make(task.gym_id())` for the same `(qpos, qvel)` and actions.
//! The only thing that differs is the random number generator used at reset (see below).
//!
//! | task          | nq | nv | obs | act | timestep | frame_skip | dt    |
//! |---------------|----|----|-----|-----|----------|------------|-------|
//! | `Hopper`      | 6  | 6  | 11  | 3   | 0.002    | 4          | 0.008 |
//! | `Walker2d`    | 9  | 9  | 17  | 6   | 0.002    | 4          | 0.008 |
//! | `HalfCheetah` | 9  | 9  | 17  | 6   | 0.01     | 5          | 0.05  |
//!
//! * **Observation** (f64 inside, `f32` through [`Env`](crate::Env)): `qpos[1..]` followed by
//!   `qvel`. `qpos[0]` (the root's x) is left out while
//!   `exclude_current_positions_from_observation` is set, which is the default. Hopper and
//!   Walker2d clip `qvel` to `[-10, 10]` in the observation, HalfCheetah does not.
//! * **Step**: `ctrl = action` (not clipped; MuJoCo clamps it to `ctrlrange = [-1, 1]` because
//!   every actuator is `ctrllimited`), then `frame_skip` calls to `mj_step`.
//! * **Reward**: `x_velocity = (qpos[0]_after − qpos[0]_before) / dt` with
//!   `dt = timestep · frame_skip`, `forward = forward_reward_weight · x_velocity`,
//!   `ctrl_cost = ctrl_cost_weight · Σ action²`, `healthy = healthy_reward` if the new state is
//!   healthy, else 0. The reward is `(forward + healthy) − ctrl_cost`; HalfCheetah has no healthy
//!   term. The control cost is computed in `f32` from the unclipped action, because that is what
//!   Gymnasium does with its `float32` actions under NumPy 2.
//! * **Healthy** (strict inequalities, on the state after the step): Hopper needs
//!   `0.7 < qpos[1]`, `−0.2 < qpos[2] < 0.2` and every entry of `concat(qpos, qvel)[2..]`
//!   inside `(−100, 100)`. Walker2d needs `0.8 < qpos[1] < 2.0` and `−1 < qpos[2] < 1`.
//!   `terminated = !healthy && terminate_when_unhealthy` (default `true`). HalfCheetah never
//!   terminates.
//! * **Time limit**: `truncated` once 1000 steps have been taken since the reset.
//! * **Reset**: `mj_resetData`, then `qpos = qpos0 + U(−s, s)` for every entry. Hopper and
//!   Walker2d use `qvel = U(−s, s)` with `s = 5e-3`. HalfCheetah uses `qvel = s · N(0, 1)` with
//!   `s = 0.1`. Last comes `mj_forward`. The draws use [`rand_chacha::ChaCha8Rng`] seeded with
//!   `seed` rather than NumPy's PCG64, so a given seed does not give Gymnasium's initial state.
//!   [`Locomotion::set_state`] puts both simulators in the same state for a comparison.
//! * `success` is always `false`.
//!
//! The models are Gymnasium's XML files, compiled into the binary (see
//! `ipl-envs/assets/mujoco/README.md` for their origin and license).
//!
//! MuJoCo's default log handler prints warnings and also appends them to `MUJOCO_LOG.TXT` in the
//! working directory. Compiling the HalfCheetah model triggers one: the `settotalmass` compiler
//! attribute is deprecated. This module leaves MuJoCo's process-wide logging configuration alone.
//! A program that does not want the file can call `mujoco_rs::prelude::set_log_config` (or
//! `install_logging_hook`) once at start-up, before any thread uses MuJoCo.

mod locomotion;

pub use locomotion::{
    HealthyRanges, Locomotion, LocomotionConfig, LocomotionInfo, LocomotionTask, OBS_VELOCITY_CLIP,
};

/// D4RL's reference returns `[random, expert]` for `task`: `REF_MIN_SCORE` and `REF_MAX_SCORE`
/// in `d4rl/infos.py`. The same values cover the v0, v1 and v2 datasets of each task.
pub fn d4rl_reference_returns(task: LocomotionTask) -> [f64; 2] {
    crate::metric::D4RL_REFERENCE_RETURNS
        .iter()
        .find(|(name, _)| *name == task.name())
        .map(|(_, r)| *r)
        .expect("every locomotion task has D4RL reference returns")
}

/// D4RL's normalised score of an undiscounted episode return, on the scale **×100**:
/// `100 · (ret − random) / (expert − random)`. 0 is D4RL's random policy and 100 its expert.
/// The values are not clamped, so a score can be negative or above 100.
///
/// D4RL's `get_normalized_score` leaves out the factor 100. Papers report the ×100 value, and so
/// does this function.
pub fn d4rl_normalized_score(task: LocomotionTask, ret: f64) -> f64 {
    let [random, expert] = d4rl_reference_returns(task);
    100.0 * (ret - random) / (expert - random)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn d4rl_score_is_0_at_random_and_100_at_expert() {
        for task in LocomotionTask::ALL {
            let [random, expert] = d4rl_reference_returns(task);
            assert!(d4rl_normalized_score(task, random).abs() < 1e-12);
            assert!((d4rl_normalized_score(task, expert) - 100.0).abs() < 1e-9);
        }
        // Hopper: (1627.0 + 20.272305) / (3234.3 + 20.272305) · 100 ≈ 50.61
        let s = d4rl_normalized_score(LocomotionTask::Hopper, 1627.0);
        assert!((s - 50.6140).abs() < 1e-3, "{s}");
    }
}
