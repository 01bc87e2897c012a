//! A crate depending on `ipl` with the `mujoco` feature evaluates in native Hopper-v5 without
//! `LD_LIBRARY_PATH`: its build script takes the rpath `ipl` exports. CI runs this file with
//! `LD_LIBRARY_PATH` unset (`.ci/run`); without the feature it is empty.
#![cfg(feature = "mujoco")]

use ipl::envs::{parse_task, Metric};

#[test]
fn hopper_evaluates_with_the_d4rl_score_through_the_exported_rpath() {
    let task = parse_task("hopper-v5", None).unwrap();
    assert!(matches!(task.metric(), Metric::D4rlScore { .. }));
    let mut env = task.make(0).unwrap();
    let stats = ipl::core::evaluate(&mut env, &mut |_| Ok(vec![0.0; 3]), 2, 0).unwrap();
    assert_eq!(stats.returns.len(), 2);
    assert!(stats.mean_length > 0.0);
}
