//! The offline-episode generator: counts, kinds, determinism and per-kind behaviour.

use ipl_data::{Episode, ACTION_CLIP};
use ipl_envs::{generate_episodes, EpisodeKind, GeneratorConfig, PointReachConfig};

fn small() -> GeneratorConfig {
    GeneratorConfig {
        expert: 3,
        noisy_expert: 2,
        wrong_goal: 4,
        random: 1,
        ..Default::default()
    }
}

fn bits(eps: &[Episode]) -> Vec<u32> {
    eps.iter()
        .flat_map(|e| e.obs.iter().chain(e.action.iter()).chain(e.reward.iter()))
        .map(|x| x.to_bits())
        .collect()
}

#[test]
fn counts_kinds_and_shapes() {
    let cfg = small();
    let eps = generate_episodes(&PointReachConfig::default(), &cfg, 0).unwrap();
    assert_eq!(eps.len(), 10);
    use EpisodeKind::*;
    let kinds = cfg.kinds();
    assert_eq!(
        kinds,
        [
            Expert,
            Expert,
            Expert,
            NoisyExpert,
            NoisyExpert,
            WrongGoal,
            WrongGoal,
            WrongGoal,
            WrongGoal,
            Random
        ]
    );
    for e in &eps {
        assert_eq!(e.obs.shape(), [51, 6]);
        assert_eq!(e.action.shape(), [50, 2]);
        assert_eq!(e.reward.len(), 50);
        assert!(!e.terminal);
        assert!(e.action.iter().all(|a| a.abs() <= ACTION_CLIP));
        // The goal is part of the observation and never moves within an episode.
        assert!(e
            .obs
            .rows()
            .into_iter()
            .all(|r| r[4] == e.obs[[0, 4]] && r[5] == e.obs[[0, 5]]));
        // Rewards are −‖p − g‖ of the next observation.
        for t in 0..50 {
            let o = e.obs.row(t + 1);
            let d = (o[0] - o[4]).hypot(o[1] - o[5]);
            assert!((e.reward[t] + d).abs() < 1e-5);
        }
    }
    assert!(generate_episodes(
        &PointReachConfig::default(),
        &GeneratorConfig::each_kind(0),
        0
    )
    .is_err());
    let bad_noise = GeneratorConfig {
        noisy_noise: -1.0,
        ..small()
    };
    assert!(generate_episodes(&PointReachConfig::default(), &bad_noise, 0).is_err());
}

#[test]
fn deterministic_per_seed_and_independent_of_other_kinds_counts() {
    let env = PointReachConfig::default();
    let a = generate_episodes(&env, &small(), 11).unwrap();
    let b = generate_episodes(&env, &small(), 11).unwrap();
    let c = generate_episodes(&env, &small(), 12).unwrap();
    assert_eq!(bits(&a), bits(&b));
    assert_ne!(bits(&a), bits(&c));
    // Episodes within one call differ from each other.
    assert_ne!(bits(&a[0..1]), bits(&a[1..2]));
    // Adding random episodes does not change the expert ones.
    let more = GeneratorConfig {
        random: 5,
        ..small()
    };
    let d = generate_episodes(&env, &more, 11).unwrap();
    assert_eq!(bits(&a[..9]), bits(&d[..9]));
}

fn stats(eps: &[Episode]) -> (f64, f64) {
    let n = eps.len() as f64;
    let ret = eps.iter().map(|e| f64::from(e.reward.sum())).sum::<f64>() / n;
    let succ = eps.iter().filter(|e| e.success).count() as f64 / n;
    (ret, succ)
}

/// Default config, 100 episodes per kind, seed 0 (own run):
/// expert −12.62 / 1.00, noisy expert −14.98 / 1.00, wrong goal −58.02 / 0.02, random −60.43 /
/// 0.00 (mean return / success rate).
#[test]
fn per_kind_returns_and_success_rates_are_ordered() {
    let cfg = GeneratorConfig::each_kind(100);
    let eps = generate_episodes(&PointReachConfig::default(), &cfg, 0).unwrap();
    let per_kind: Vec<(f64, f64)> = eps.chunks(100).map(stats).collect();
    for (kind, (ret, succ)) in EpisodeKind::ALL.iter().zip(&per_kind) {
        eprintln!(
            "{:>12}: mean return {ret:8.2}, success {succ:.2}",
            kind.name()
        );
    }
    let [expert, noisy, wrong, random] = [per_kind[0], per_kind[1], per_kind[2], per_kind[3]];
    assert!(expert.1 >= 0.95, "expert success {}", expert.1);
    assert!(wrong.1 <= 0.25, "wrong-goal success {}", wrong.1);
    assert!(wrong.1 + 0.5 <= expert.1);
    assert!(random.1 <= 0.10);
    // Returns (negative): expert best, then noisy, then wrong goal / random far behind.
    assert!(expert.0 > noisy.0 && noisy.0 > wrong.0);
    assert!(wrong.0 < 2.0 * expert.0 && random.0 < 3.0 * expert.0);
}
