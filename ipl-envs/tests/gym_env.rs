//! Gymnasium through pyo3 (feature `gym`): spaces, seeded resets, steps, errors. Skipped with a
//! message when `IPL_SIM_VENV` is unset.
#![cfg(feature = "gym")]

mod common;

use ipl_core::IplError;
use ipl_envs::{evaluate, Env};

#[test]
fn hopper_v5_through_pyo3() {
    if common::venv("IPL_SIM_VENV", "hopper_v5_through_pyo3").is_none() {
        return;
    }
    let mut env = ipl_envs::gym::make("Hopper-v5", 0).unwrap();
    assert_eq!((env.obs_dim(), env.act_dim()), (11, 3));
    assert_eq!(env.max_episode_steps(), 1000);
    assert_eq!(env.action_space().low, vec![-1.0; 3]);
    let first = env.reset(3).unwrap();
    assert_eq!(first.len(), 11);
    assert_ne!(env.reset(4).unwrap(), first, "the seed reaches Gymnasium");
    assert_eq!(
        env.reset(3).unwrap(),
        first,
        "same seed, same initial state"
    );
    let s = env.step(&[0.1, -0.2, 0.3]).unwrap();
    assert_eq!(s.obs.len(), 11);
    assert!(s.reward.is_finite() && !s.success);
    // wrong length and NaN are rejected before Python sees them
    assert!(matches!(env.step(&[0.0; 2]), Err(IplError::Shape { .. })));
    assert!(matches!(
        env.step(&[f32::NAN; 3]),
        Err(IplError::InvalidValue { .. })
    ));
    // the evaluation loop drives it to termination
    let stats = evaluate(&mut env, &mut |_| Ok(vec![0.0; 3]), 2, 0).unwrap();
    assert!(stats.mean_length > 10.0 && stats.mean_length < 1000.0);
}

#[test]
fn unknown_ids_are_simulator_errors_naming_the_id() {
    if common::venv(
        "IPL_SIM_VENV",
        "unknown_ids_are_simulator_errors_naming_the_id",
    )
    .is_none()
    {
        return;
    }
    let err = ipl_envs::gym::make("NoSuchEnv-v0", 0).unwrap_err();
    let msg = err.to_string();
    assert!(matches!(err, IplError::Simulator { .. }), "{msg}");
    assert!(msg.contains("NoSuchEnv-v0"), "{msg}");
}
