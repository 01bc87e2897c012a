//! Any Gymnasium environment with Box observation and action spaces, through the embedded
//! interpreter (feature `gym`).

use crate::python::PyTask;
use ipl_core::Result;

/// A Gymnasium environment as an [`Env`](crate::Env): `reset(seed)` passes the seed to
/// Gymnasium's `reset`, and the episode limit is the env's `TimeLimit`.
pub type GymEnv = PyTask;

/// `gymnasium.make(env_id)`; errors when Gymnasium or the id is missing, or a space is not a
/// one-dimensional Box. `seed` seeds the action space.
pub fn make(env_id: &str, seed: u64) -> Result<GymEnv> {
    PyTask::build(env_id.to_string(), "GymTask", (env_id, seed))
}
