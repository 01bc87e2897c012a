//! robosuite through pyo3 (feature `robosuite`): the reference's 49-d Lift and 53-d Can
//! observations, seeded resets, sparse reward. Skipped with a message when `IPL_SIM_VENV` is
//! unset.
#![cfg(feature = "robosuite")]

mod common;

use ipl_envs::robosuite::{self, RobosuiteTask};
use ipl_envs::Env;

#[test]
fn lift_and_can_observations_and_seeding() {
    if common::venv("IPL_SIM_VENV", "lift_and_can_observations_and_seeding").is_none() {
        return;
    }
    for task in [RobosuiteTask::Lift, RobosuiteTask::PickPlaceCan] {
        let mut env = robosuite::make(task, 20, 0).unwrap();
        assert_eq!(env.obs_dim(), task.obs_dim(), "{task:?}");
        assert_eq!(env.act_dim(), 7, "{task:?}: OSC_POSE arm + gripper");
        assert_eq!(env.max_episode_steps(), 20);
        let a = env.reset(1).unwrap();
        assert_eq!(
            env.reset(1).unwrap(),
            a,
            "{task:?}: reset(seed) is reproducible"
        );
        assert_ne!(
            env.reset(2).unwrap(),
            a,
            "{task:?}: the seed moves the object"
        );
        env.reset(1).unwrap();
        let mut steps = 0;
        loop {
            let s = env.step(&[0.0; 7]).unwrap();
            steps += 1;
            assert_eq!(s.obs.len(), task.obs_dim());
            assert!(
                s.reward == 0.0 && !s.success,
                "{task:?}: doing nothing never succeeds"
            );
            if s.truncated || s.terminated {
                break;
            }
        }
        assert_eq!(steps, 20, "{task:?}: the horizon ends the episode");
    }
}
