//! Compares the native MuJoCo locomotion envs (`ipl_envs::mujoco::Locomotion`, feature `mujoco`)
//! with Gymnasium 1.4.0's `Hopper-v5`, `Walker2d-v5` and `HalfCheetah-v5`, run through pyo3
//! (`ipl_envs::gym::GymEnv`, feature `gym`), both on MuJoCo 3.17.0.
//!
//! ```text
//! scripts/setup-python.sh && source .sim/env.sh     # IPL_MJ317_VENV, MUJOCO_DYNAMIC_LINK_DIR, ...
//! cargo test -p ipl-envs --features mujoco,gym --test mujoco_vs_gymnasium -- --nocapture
//! ```
//!
//! Each test skips, with a message on stderr, when `IPL_MJ317_VENV` is unset. The variable names
//! a virtual environment with `mujoco==3.17.0` and `gymnasium==1.4.0`.
//!
//! **The method.** Reset both envs, then call `set_state` on both with the same `(qpos, qvel)`.
//! The state is drawn in Rust from Gymnasium's reset distribution, because NumPy's and our RNG
//! streams differ. Then take up to 200 identical uniform random actions in `[-1, 1]`, comparing
//! every observation, reward and termination flag. When an episode ends (Hopper and Walker2d
//! fall within tens of steps under random actions), both envs restart from a fresh shared state
//! and the count continues, so 200 steps are compared in total.
//!
//! Resetting before `set_state` matters. `mj_resetData` clears the solver warm start
//! (`qacc_warmstart`) on both sides, and the warm start changes the constraint solution at the
//! level of the solver tolerance.
//!
//! **One libmujoco.** This process loads `libmujoco.so.3.17.0` once. The test binary links it,
//! and the `mujoco` 3.17.0 Python extension modules need the same soname, so they bind to the
//! copy already loaded. Both sides therefore run the same machine code, and the physics should
//! agree bit for bit. The Python side must **not** import another mujoco version in this
//! process. MuJoCo's C symbols are global and unversioned, so `mujoco` 3.3.0's bindings (the
//! main `IPL_SIM_VENV`) would bind to 3.17.0's functions. That is why the test selects the
//! 3.17.0 venv before it builds the first `GymEnv`.
//!
//! **Tolerance**: `|native − gym| ≤ 1e-6 + 1e-6 · max(|native|, |gym|)`. A relative bound alone
//! cannot hold for values at or near zero (joint velocities crossing zero, HalfCheetah rewards
//! near 0), so there is a small absolute floor. The known differences are far below it:
//! * Observations reach Rust as `f32` on both sides, rounded from the same f64 (error 0).
//! * Gymnasium computes the control cost in float32 when it gets a float32 action. The Rust
//!   wrapper may pass float64 actions, in which case Gymnasium computes in float64. The two differ
//!   by at most a few float32 ulps of the cost, about 1e-7 at HalfCheetah's largest cost of 0.6.
//! * If the two sides ever ran different builds of MuJoCo 3.17.0, the results would differ at the
//!   1e-15 level at first. Contacts and the chaotic dynamics then grow such differences. The
//!   restarts from fresh states keep episodes short, which bounds that growth.

#![cfg(all(feature = "mujoco", feature = "gym"))]

mod common;

use ipl_envs::gym::GymEnv;
use ipl_envs::mujoco::{Locomotion, LocomotionTask};
use ipl_envs::Env;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Names a venv with `mujoco==3.17.0` and `gymnasium==1.4.0`.
const VENV_VAR: &str = "IPL_MJ317_VENV";
/// Steps compared per task, over as many episodes as it takes.
const STEPS: usize = 200;
const REL_TOL: f64 = 1e-6;
const ABS_TOL: f64 = 1e-6;

fn assert_close(what: &str, native: f64, gym: f64) {
    let tol = ABS_TOL + REL_TOL * native.abs().max(gym.abs());
    let diff = (native - gym).abs();
    // Written so that a NaN on either side fails.
    assert!(
        diff <= tol,
        "{what}: native {native} vs gymnasium {gym} (|diff| {diff:e} > tol {tol:e})"
    );
}

fn assert_obs_close(what: &str, native: &[f32], gym: &[f32]) {
    assert_eq!(native.len(), gym.len(), "{what}: observation lengths");
    for (i, (&n, &g)) in native.iter().zip(gym).enumerate() {
        assert_close(&format!("{what}: obs[{i}]"), f64::from(n), f64::from(g));
    }
}

/// Resets both envs and puts them into one state drawn from Gymnasium's reset distribution.
fn restart(native: &mut Locomotion, gym: &mut GymEnv, rng: &mut ChaCha8Rng, episode: u64) {
    let id = native.task().gym_id();
    native.reset(episode).unwrap();
    gym.reset(episode)
        .unwrap_or_else(|e| panic!("Gymnasium {id} reset: {e}"));
    let (qpos, qvel) = native.sample_initial_state(rng);
    let n = native.set_state(&qpos, &qvel).unwrap();
    let g = gym
        .set_state(&qpos, &qvel)
        .unwrap_or_else(|e| panic!("Gymnasium {id} set_state: {e}"));
    assert_obs_close(&format!("{id} episode {episode} after set_state"), &n, &g);
}

fn cross_check(task: LocomotionTask, seed: u64) {
    let id = task.gym_id();
    // Selected before the first Python env is built: the interpreter must import mujoco 3.17.0
    // (see the module docs).
    let Some(venv) = common::venv(VENV_VAR, id) else {
        return;
    };
    let mut native = Locomotion::new(task).unwrap();
    let mut gym =
        ipl_envs::gym::make(id, seed).unwrap_or_else(|e| panic!("Gymnasium {id} from {venv}: {e}"));
    assert_eq!(gym.obs_dim(), native.obs_dim(), "{id} obs_dim");
    assert_eq!(gym.act_dim(), native.act_dim(), "{id} act_dim");
    assert_eq!(
        gym.action_space(),
        native.action_space(),
        "{id} action space"
    );
    assert_eq!(
        gym.max_episode_steps(),
        native.max_episode_steps(),
        "{id} time limit"
    );

    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut episode = 0;
    restart(&mut native, &mut gym, &mut rng, episode);
    for t in 0..STEPS {
        let action = native.action_space().sample(&mut rng);
        let n = native.step(&action).unwrap();
        let g = gym
            .step(&action)
            .unwrap_or_else(|e| panic!("Gymnasium {id} step: {e}"));
        let what = format!("{id} step {t} (episode {episode})");
        assert_obs_close(&what, &n.obs, &g.obs);
        assert_close(&format!("{what}: reward"), n.reward, g.reward);
        assert_eq!(
            (n.terminated, n.truncated),
            (g.terminated, g.truncated),
            "{what}: (terminated, truncated)"
        );
        assert!(!n.success, "{what}: success");
        if n.terminated || n.truncated {
            episode += 1;
            restart(&mut native, &mut gym, &mut rng, episode);
        }
    }
    eprintln!("{id}: {STEPS} steps over {} episode(s) agree", episode + 1);
}

#[test]
fn hopper_matches_gymnasium() {
    cross_check(LocomotionTask::Hopper, 1);
}

#[test]
fn walker2d_matches_gymnasium() {
    cross_check(LocomotionTask::Walker2d, 2);
}

#[test]
fn half_cheetah_matches_gymnasium() {
    cross_check(LocomotionTask::HalfCheetah, 3);
}
