//! Calibration, determinism and input checks of the built-in PointReach task.

use ipl_core::{IplError, Result};
use ipl_envs::point_reach::observed_goal;
use ipl_envs::{evaluate, expert_action, Env, EvalStats, PointReach, PointReachConfig};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn env() -> PointReach {
    PointReach::new(PointReachConfig::default()).unwrap()
}

fn expert_stats(seeds: usize) -> EvalStats {
    let mut policy =
        |obs: &[f32]| -> Result<Vec<f32>> { Ok(expert_action(obs, observed_goal(obs)?)?.to_vec()) };
    evaluate(&mut env(), &mut policy, seeds, 0).unwrap()
}

fn random_stats(seeds: usize) -> EvalStats {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut policy = |_: &[f32]| -> Result<Vec<f32>> {
        Ok(vec![rng.gen_range(-1.0..=1.0), rng.gen_range(-1.0..=1.0)])
    };
    evaluate(&mut env(), &mut policy, seeds, 0).unwrap()
}

/// Measured over seeds 0..100 with the default config (own run):
/// expert mean return −11.75 (std 5.22), success 1.00; uniform random −55.73 (std 21.57),
/// success 0.04 — random is 4.7× more negative.
#[test]
fn expert_succeeds_and_beats_random_by_far() {
    let expert = expert_stats(100);
    let random = random_stats(100);
    eprintln!(
        "expert: return {:.2} ± {:.2}, success {:.2}; random: return {:.2} ± {:.2}, success {:.2}; ratio {:.2}",
        expert.mean_return,
        expert.std_return,
        expert.success_rate,
        random.mean_return,
        random.std_return,
        random.success_rate,
        random.mean_return / expert.mean_return
    );
    assert!(expert.success_rate >= 0.95, "{expert:?}");
    assert!(random.success_rate <= 0.10, "{random:?}");
    // Both are negative (r = −distance); random must be at least 3× more negative.
    assert!(expert.mean_return < 0.0);
    assert!(
        random.mean_return <= 3.0 * expert.mean_return,
        "{expert:?} vs {random:?}"
    );
    assert_eq!(expert.mean_length, 50.0);
}

/// The expert settles well inside the horizon: by step 35 it is at the goal in ≥ 95% of seeds.
/// Own run: first success at step 20.4 on average, 28 at the latest (seeds 0..100).
#[test]
fn expert_reaches_the_goal_well_within_the_horizon() {
    let mut env = env();
    let (mut reached, mut first_hits) = (0, Vec::new());
    for seed in 0..100 {
        let mut obs = env.reset(seed).unwrap();
        let mut first = None;
        for t in 1..=35 {
            let a = expert_action(&obs, observed_goal(&obs).unwrap()).unwrap();
            let step = env.step(&a).unwrap();
            if step.success && first.is_none() {
                first = Some(t);
            }
            obs = step.obs;
        }
        first_hits.extend(first);
        reached += usize::from(env.distance_to_goal() < 0.1);
    }
    let mean = first_hits.iter().sum::<usize>() as f64 / first_hits.len() as f64;
    eprintln!(
        "first success: mean step {mean:.1}, max {:?}",
        first_hits.iter().max()
    );
    assert!(reached >= 95, "reached {reached}/100 by step 35");
}

fn rollout(seed: u64) -> Vec<Vec<f32>> {
    let mut env = env();
    let mut obs = vec![env.reset(seed).unwrap()];
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    for _ in 0..50 {
        let a = [rng.gen_range(-1.0..=1.0), rng.gen_range(-1.0..=1.0)];
        obs.push(env.step(&a).unwrap().obs);
    }
    obs
}

#[test]
fn same_seed_same_trajectory_bit_for_bit_and_different_seed_differs() {
    let bits = |o: Vec<Vec<f32>>| -> Vec<u32> { o.iter().flatten().map(|x| x.to_bits()).collect() };
    assert_eq!(bits(rollout(42)), bits(rollout(42)));
    assert_ne!(bits(rollout(42)), bits(rollout(43)));
    // Reset is a pure function of the seed, whatever happened before.
    let mut env = env();
    let first = env.reset(5).unwrap();
    env.reset(6).unwrap();
    env.step(&[1.0, 1.0]).unwrap();
    assert_eq!(env.reset(5).unwrap(), first);
}

#[test]
fn step_rejects_wrong_length_and_non_finite_actions() {
    let mut env = env();
    env.reset(0).unwrap();
    assert!(matches!(env.step(&[0.0]), Err(IplError::Shape { .. })));
    assert!(matches!(
        env.step(&[0.0, 0.0, 0.0]),
        Err(IplError::Shape { .. })
    ));
    assert!(matches!(
        env.step(&[0.0, f32::NAN]),
        Err(IplError::InvalidValue { index: 1, .. })
    ));
    // The rejected calls did not advance time.
    assert_eq!(env.elapsed_steps(), 0);
    assert!(env.step(&[0.0, 0.0]).is_ok());
}

#[test]
fn config_rejects_unknown_fields() {
    let cfg: PointReachConfig = serde_json::from_str(r#"{"horizon": 20}"#).unwrap();
    assert_eq!(cfg.horizon, 20);
    assert_eq!(cfg.dt, PointReachConfig::default().dt);
    assert!(serde_json::from_str::<PointReachConfig>(r#"{"horizn": 20}"#).is_err());
}
