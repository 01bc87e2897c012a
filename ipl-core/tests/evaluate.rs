//! The evaluator on a tiny environment whose statistics can be computed by hand.

use ipl_core::{evaluate, evaluate_lockstep, BoxSpace, Env, Step};
use ipl_core::{IplError, Result};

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

#[test]
fn lockstep_gives_the_sequential_statistics_with_one_batched_call_per_step() {
    // A row-wise policy whose action depends on the observation: a = 0.1 · (obs + 1).
    let row_policy = |obs: &[f32]| -> Vec<f32> { obs.iter().map(|o| 0.1 * (o + 1.0)).collect() };
    let mut one = |obs: &[f32]| -> Result<Vec<f32>> { Ok(row_policy(obs)) };
    let sequential = evaluate(&mut toy(), &mut one, 7, 4).unwrap();
    for lanes in [1, 3, 7, 10] {
        let mut envs: Vec<Toy> = (0..lanes).map(|_| toy()).collect();
        let mut calls = 0usize;
        let mut batch_sizes = Vec::new();
        let mut batched = |obs: &[f32]| -> Result<Vec<f32>> {
            calls += 1;
            batch_sizes.push(obs.len());
            Ok(row_policy(obs))
        };
        let stats = evaluate_lockstep(&mut envs, &mut batched, 7, 4).unwrap();
        assert_eq!(stats, sequential, "lanes {lanes}");
        // Episodes last at most 3 steps: each wave takes at most 3 calls, and the first call
        // of a wave sees every copy of it.
        let waves = 7usize.div_ceil(lanes.min(7));
        assert!(calls <= 3 * waves, "lanes {lanes}: {calls} calls");
        assert_eq!(batch_sizes[0], lanes.min(7), "lanes {lanes}");
    }
}

#[test]
fn lockstep_refuses_no_copy_and_a_wrong_length_action() {
    let mut ok = |obs: &[f32]| -> Result<Vec<f32>> { Ok(vec![0.0; obs.len()]) };
    let mut none: Vec<Toy> = Vec::new();
    assert!(evaluate_lockstep(&mut none, &mut ok, 2, 0).is_err());
    let mut short = |_: &[f32]| -> Result<Vec<f32>> { Ok(vec![0.0]) };
    let mut envs = vec![toy(), toy()];
    assert!(matches!(
        evaluate_lockstep(&mut envs, &mut short, 2, 0),
        Err(IplError::Shape { .. })
    ));
}
