//! How an evaluation episode is scored in the paper's tables (docs/algorithm.md §6), and D4RL's
//! reference returns for the normalised score.

use serde::{Deserialize, Serialize};

/// How an evaluation episode is scored in the paper's tables.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Metric {
    /// The undiscounted return (the built-in task, Gymnasium environments).
    Return,
    /// D4RL's normalised score ×100: `100 · (return − random) / (expert − random)`.
    D4rlScore {
        /// D4RL's random-policy return (`REF_MIN_SCORE`).
        random: f64,
        /// D4RL's expert return (`REF_MAX_SCORE`).
        expert: f64,
    },
    /// 100 if any step of the episode succeeded, else 0 (the mean is the success rate in %).
    SuccessRate,
}

impl Metric {
    /// The column name reports use for it.
    pub fn name(self) -> &'static str {
        match self {
            Metric::Return => "return",
            Metric::D4rlScore { .. } => "d4rl_score",
            Metric::SuccessRate => "success_%",
        }
    }

    /// One episode's score.
    pub fn episode_score(self, ret: f64, success: bool) -> f64 {
        match self {
            Metric::Return => ret,
            Metric::D4rlScore { random, expert } => 100.0 * (ret - random) / (expert - random),
            Metric::SuccessRate => 100.0 * f64::from(u8::from(success)),
        }
    }
}

/// D4RL's reference returns `[random, expert]` (`REF_MIN_SCORE`, `REF_MAX_SCORE` in
/// `d4rl/infos.py`; the same for the v0, v1 and v2 datasets of a task).
pub const D4RL_REFERENCE_RETURNS: [(&str, [f64; 2]); 3] = [
    ("hopper", [-20.272305, 3234.3]),
    ("walker2d", [1.629008, 4592.3]),
    ("halfcheetah", [-280.178953, 12135.0]),
];
