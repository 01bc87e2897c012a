//! IPL learns the built-in task from preferences alone: small networks, a few thousand updates,
//! fast enough for the dev profile. Two controls make the margin meaningful: uniform random
//! actions, and the same learner on the same data with every label flipped (so it is told to
//! prefer the worse segment) — a loss that ignored or inverted the preferences could not beat it.

use ipl::algos::config::{IplConfig, IqlConfig, NetworkConfig};
use ipl::algos::methods::ipl_iql;
use ipl::builtin::{evaluate_agent, sampler, train, BuiltinData};
use ipl::core::AgentInit;
use ipl::data::{PreferenceDataset, SamplerConfig};
use ipl::envs::{evaluate, BoxSpace, PointReach};
use rand::SeedableRng;

const STEPS: u64 = 3000;
const EPISODES: usize = 30;

fn flipped(p: &PreferenceDataset) -> PreferenceDataset {
    let label = p.label().mapv(|y| 1.0 - y);
    PreferenceDataset::new(
        p.obs_1().clone(),
        p.action_1().clone(),
        p.obs_2().clone(),
        p.action_2().clone(),
        label,
    )
    .unwrap()
}

#[test]
fn ipl_learns_point_reach_from_preferences() {
    let recipe = BuiltinData::default();
    let data = recipe.generate(0).unwrap();
    let cfg = SamplerConfig {
        pref_batch: 16,
        replay_batch: 256,
        subsample: Some(16),
        discount: recipe.gamma,
        replay_window: None,
    };
    let network = NetworkConfig {
        hidden: vec![64, 64],
        ..NetworkConfig::default()
    };
    let ipl_cfg = IplConfig {
        network,
        ..IplConfig::default()
    };
    let learn = |data: &ipl::builtin::TaskData| {
        let (o, a) = (data.transitions.obs_dim(), data.transitions.act_dim());
        let mut agent = ipl_iql(
            ipl_cfg.clone(),
            IqlConfig::default(),
            ipl::core::L2 {
                replay_weight: Some(0.5),
            },
            AgentInit {
                obs_dim: o,
                act_dim: a,
                seed: 0,
            },
        )
        .unwrap();
        let mut s = sampler(data, cfg.clone(), true, 0).unwrap();
        train(&mut agent, &mut s, STEPS, |_, _| {}).unwrap();
        evaluate_agent(&mut agent, &recipe.env, EPISODES, 500).unwrap()
    };
    // The two learners are independent: train them side by side on the test's two threads.
    let mut inverted_data = data.clone();
    inverted_data.preferences = flipped(&data.preferences);
    let (ipl, inverted) = std::thread::scope(|scope| {
        let inverted = scope.spawn(|| learn(&inverted_data));
        let ipl = learn(&data);
        (
            ipl,
            inverted.join().expect("the flipped-label learner panicked"),
        )
    });
    let mut env = PointReach::new(recipe.env.clone()).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let space = BoxSpace::symmetric_unit(2);
    let random = evaluate(&mut env, &mut |_| Ok(space.sample(&mut rng)), EPISODES, 500).unwrap();
    eprintln!(
        "return: IPL {:.2} (success {:.2}), flipped labels {:.2} (success {:.2}), random {:.2}",
        ipl.mean_return,
        ipl.success_rate,
        inverted.mean_return,
        inverted.success_rate,
        random.mean_return
    );
    // The expert scores about −12 and random about −56 on this task (ipl-envs tests). Measured
    // here (seed 0, dev profile): IPL −22.96 with 67% success, flipped labels −72.33 with 0%,
    // random −57.16 with ~4%. The bars sit between IPL and the controls, not at IPL's value.
    assert!(
        ipl.mean_return > random.mean_return + 25.0,
        "IPL {} vs random {}",
        ipl.mean_return,
        random.mean_return
    );
    assert!(
        ipl.mean_return > inverted.mean_return + 10.0,
        "IPL {} vs flipped labels {}",
        ipl.mean_return,
        inverted.mean_return
    );
    assert!(
        ipl.success_rate >= 0.5,
        "IPL success rate {} (random ≈ 0.04)",
        ipl.success_rate
    );
}
