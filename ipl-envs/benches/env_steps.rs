//! Environment steps per second through this crate's adapters, one JSON line per environment
//! (`{"env": …, "via": …, "steps_per_s": …}`), for `scripts/bench-envs.sh` to set beside the
//! same loop in pure Python. Uniform random actions from a fixed seed; a reset whenever an
//! episode ends, counted in the time as Python's loop counts it.
//!
//! One MuJoCo version per process: with `mujoco` (libmujoco 3.17.0 linked) the Gymnasium side
//! runs from `IPL_MJ317_VENV`; MetaWorld needs mujoco 3.3.0 and runs in a build without `mujoco`.

// Without a simulator feature there is nothing to measure, and the helpers go unused.
#![cfg_attr(
    not(any(feature = "mujoco", feature = "gym", feature = "metaworld")),
    allow(dead_code)
)]

use ipl_envs::{BoxSpace, Env};
use rand::SeedableRng;
use std::time::Instant;

const STEPS: usize = 20_000;

fn steps_per_s(env: &mut dyn Env, steps: usize) -> ipl_core::Result<f64> {
    let space: BoxSpace = env.action_space().clone();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let mut episode = 0u64;
    env.reset(episode)?;
    let start = Instant::now();
    for _ in 0..steps {
        let s = env.step(&space.sample(&mut rng))?;
        if s.terminated || s.truncated {
            episode += 1;
            env.reset(episode)?;
        }
    }
    Ok(steps as f64 / start.elapsed().as_secs_f64())
}

fn report(env: &str, via: &str, rate: f64) {
    println!("{{\"env\": \"{env}\", \"via\": \"{via}\", \"steps_per_s\": {rate:.1}}}");
}

fn main() -> ipl_core::Result<()> {
    // `cargo bench` passes `--bench`; a filter argument is not supported here.
    #[cfg(feature = "mujoco")]
    {
        let mut env = ipl_envs::mujoco::Locomotion::new(ipl_envs::mujoco::LocomotionTask::Hopper)?;
        report("Hopper-v5", "native", steps_per_s(&mut env, STEPS)?);
    }
    #[cfg(feature = "gym")]
    {
        #[cfg(feature = "mujoco")]
        match std::env::var("IPL_MJ317_VENV") {
            Ok(v) => ipl_envs::python::use_venv(v),
            Err(_) => {
                eprintln!("IPL_MJ317_VENV is unset: skipping Gymnasium next to native MuJoCo");
                return Ok(());
            }
        }
        let mut env = ipl_envs::gym::make("Hopper-v5", 0)?;
        report("Hopper-v5", "pyo3", steps_per_s(&mut env, STEPS)?);
    }
    #[cfg(feature = "metaworld")]
    {
        let mut env = ipl_envs::metaworld::make("drawer-open", false, 0)?;
        report("drawer-open-v3", "pyo3", steps_per_s(&mut env, STEPS / 4)?);
    }
    Ok(())
}
