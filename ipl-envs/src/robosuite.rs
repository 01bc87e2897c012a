//! robosuite tasks with the Panda arm (feature `robosuite`): Lift and PickPlaceCan, the tasks of
//! the paper's robomimic experiments, with the low-dimensional observation the robomimic data
//! uses (docs/algorithm.md §5.3): `object-state`, then the robot's joint positions, their cos and
//! sin, joint velocities, end-effector position and quaternion, gripper positions and
//! velocities. Sparse reward; an episode ends at success or at the horizon (docs/algorithm.md §6.1).

use crate::python::PyTask;
use ipl_core::Result;
use serde::{Deserialize, Serialize};

/// The robosuite tasks of the paper.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum RobosuiteTask {
    /// Lift a cube (robomimic `lift`).
    Lift,
    /// Pick a can and place it in its bin (robomimic `can`).
    PickPlaceCan,
}

impl RobosuiteTask {
    /// robosuite's environment name.
    pub fn env_name(self) -> &'static str {
        match self {
            RobosuiteTask::Lift => "Lift",
            RobosuiteTask::PickPlaceCan => "PickPlaceCan",
        }
    }

    /// The observation width of docs/algorithm.md §5.3 (49 for Lift, 53 for Can).
    pub fn obs_dim(self) -> usize {
        match self {
            RobosuiteTask::Lift => 49,
            RobosuiteTask::PickPlaceCan => 53,
        }
    }
}

/// A robosuite task as an [`Env`](crate::Env).
pub type RobosuiteEnv = PyTask;

/// `task` with the Panda arm, `horizon` steps (robosuite's default is 1000; the robomimic data
/// sets its own), seeded with `seed`.
pub fn make(task: RobosuiteTask, horizon: usize, seed: u64) -> Result<RobosuiteEnv> {
    PyTask::build(
        format!("robosuite {}", task.env_name()),
        "RobosuiteTask",
        (task.env_name(), horizon, seed),
    )
}
