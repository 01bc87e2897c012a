//! The evaluator on a tiny environment whose statistics can be computed by hand.

use ipl_core::{IplError, Result};
use ipl_envs::{evaluate, BoxSpace, Env, Step};

/// Episode length is `1 + seed % 3`; reward is the action received (so an unclamped action
/// shows up in the return); success only at the second step.
struct Toy {
    space: BoxSpace,
    len: usize,
    t: usize,
}

impl Env for Toy {
    fn name(&self) -> &str {
        "toy"
    }
    fn obs_dim(&self) -> usize {
        1
    }
    fn act_dim(&self) -> usize {
        1
    }
    fn action_space(&self) -> &BoxSpace {
        &self.space
    }
    fn max_episode_steps(&self) -> usize {
        10
    }
    fn reset(&mut self, seed: u64) -> Result<Vec<f32>> {
        self.len = 1 + (seed % 3) as usize;
        self.t = 0;
        Ok(vec![0.0])
    }
    fn step(&mut self, action: &[f32]) -> Result<Step> {
        self.t += 1;
        Ok(Step {
            obs: vec![self.t as f32],
            reward: f64::from(action[0]),
            terminated: self.t == self.len,
            truncated: false,
            success: self.t == 2,
        })
    }
}

fn toy() -> Toy {
    Toy {
        space: BoxSpace::new(vec![-1.0], vec![1.0]).unwrap(),
        len: 0,
        t: 0,
    }
}

#[test]
fn stats_match_hand_computation() {
    // Seeds 10, 11, 12 → lengths 2, 3, 1; the action 5 is clamped to 1, so returns are 2, 3, 1.
    let mut policy = |_: &[f32]| -> Result<Vec<f32>> { Ok(vec![5.0]) };
    let stats = evaluate(&mut toy(), &mut policy, 3, 10).unwrap();
    assert_eq!(stats.returns, vec![2.0, 3.0, 1.0]);
    assert!((stats.mean_return - 2.0).abs() < 1e-12);
    // Population std: sqrt((0 + 1 + 1) / 3).
    assert!((stats.std_return - (2.0f64 / 3.0).sqrt()).abs() < 1e-12);
    assert!((stats.mean_length - 2.0).abs() < 1e-12);
    // Success is the max over steps: the length-3 episode succeeded at step 2 and then did
    // not, and still counts (a last-step rule would give 1/3).
    assert!((stats.success_rate - 2.0 / 3.0).abs() < 1e-12);
}

#[test]
fn policy_sees_each_observation_and_errors_propagate() {
    let mut seen = Vec::new();
    let mut policy = |obs: &[f32]| -> Result<Vec<f32>> {
        seen.push(obs[0]);
        Ok(vec![0.0])
    };
    evaluate(&mut toy(), &mut policy, 1, 2).unwrap();
    assert_eq!(seen, vec![0.0, 1.0, 2.0]);

    let mut failing = |_: &[f32]| -> Result<Vec<f32>> { Err(IplError::Backend("boom".into())) };
    assert!(matches!(
        evaluate(&mut toy(), &mut failing, 1, 0),
        Err(IplError::Backend(_))
    ));
    let mut ok = |_: &[f32]| -> Result<Vec<f32>> { Ok(vec![0.0]) };
    assert!(evaluate(&mut toy(), &mut ok, 0, 0).is_err());
}
