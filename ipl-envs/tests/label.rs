//! The scripted labeller: segments are real windows, labels are 1[R1 < R2] on discounted
//! returns, and both classes occur.

use ipl_data::Episode;
use ipl_envs::{generate_episodes, label_pairs, GeneratorConfig, PointReachConfig};
use ndarray::{s, Array2, ArrayView2};

fn episodes() -> Vec<Episode> {
    let cfg = GeneratorConfig::each_kind(10);
    generate_episodes(&PointReachConfig::default(), &cfg, 3).unwrap()
}

/// Finds `(episode, start)` whose obs and action windows equal the segment bit for bit.
fn locate(eps: &[Episode], obs: ArrayView2<f32>, act: ArrayView2<f32>) -> Option<(usize, usize)> {
    let l = obs.nrows();
    for (i, e) in eps.iter().enumerate() {
        let Some(t_max) = e.action.nrows().checked_sub(l) else {
            continue;
        };
        for t in 0..=t_max {
            if e.obs.slice(s![t..t + l, ..]) == obs && e.action.slice(s![t..t + l, ..]) == act {
                return Some((i, t));
            }
        }
    }
    None
}

/// Σ_k γ^k r_{t+k}, written independently of the library (explicit powers).
fn discounted(e: &Episode, t: usize, l: usize, gamma: f32) -> f64 {
    (0..l)
        .map(|k| f64::from(gamma).powi(k as i32) * f64::from(e.reward[t + k]))
        .sum()
}

#[test]
fn segments_are_episode_windows_and_labels_are_recomputable() {
    let eps = episodes();
    let (pairs, l, gamma) = (400, 25, 0.99);
    let data = label_pairs(&eps, pairs, l, gamma, 9).unwrap();
    assert_eq!(data.len(), pairs);
    assert_eq!(data.segment_len(), l);
    assert_eq!(data.obs_1().shape(), [pairs, l, 6]);
    assert_eq!(data.action_2().shape(), [pairs, l, 2]);
    let mut starts = Vec::new();
    for i in 0..pairs {
        let seg = |obs: &ndarray::Array3<f32>, act: &ndarray::Array3<f32>| {
            locate(&eps, obs.slice(s![i, .., ..]), act.slice(s![i, .., ..]))
                .unwrap_or_else(|| panic!("pair {i}: segment is not a window of any episode"))
        };
        let (e1, t1) = seg(data.obs_1(), data.action_1());
        let (e2, t2) = seg(data.obs_2(), data.action_2());
        starts.extend([t1, t2]);
        let (r1, r2) = (
            discounted(&eps[e1], t1, l, gamma),
            discounted(&eps[e2], t2, l, gamma),
        );
        let expected = if r1 < r2 { 1.0 } else { 0.0 };
        assert_eq!(data.label()[i], expected, "pair {i}: R1 {r1}, R2 {r2}");
    }
    // Windows reach both ends: t = 0 and t = T − L (= 25) are sampled.
    assert!(starts.contains(&0) && starts.contains(&25));
    assert!(starts.iter().all(|&t| t <= 25));
    let counts = data.label_counts();
    eprintln!("label counts: {counts:?}");
    assert_eq!(counts.zero + counts.one, pairs);
    assert!(
        counts.zero >= pairs / 5 && counts.one >= pairs / 5,
        "{counts:?}"
    );
}

#[test]
fn deterministic_per_seed() {
    let eps = episodes();
    let a = label_pairs(&eps, 50, 10, 0.99, 1).unwrap();
    let b = label_pairs(&eps, 50, 10, 0.99, 1).unwrap();
    let c = label_pairs(&eps, 50, 10, 0.99, 2).unwrap();
    assert_eq!(a, b);
    assert_ne!(a.obs_1(), c.obs_1());
}

#[test]
fn whole_episode_segment_and_rejections() {
    let eps = episodes();
    // L = T: the only window is the whole episode minus its final observation.
    let data = label_pairs(&eps[..1], 2, 50, 1.0, 0).unwrap();
    assert_eq!(
        data.obs_1().slice(s![0, .., ..]),
        eps[0].obs.slice(s![..50, ..])
    );
    assert_eq!(
        data.label()[0],
        0.0,
        "identical segments tie, and ties go to 0"
    );

    assert!(label_pairs(&eps, 10, 1, 0.99, 0).is_err());
    assert!(label_pairs(&eps, 10, 51, 0.99, 0).is_err());
    assert!(label_pairs(&eps, 0, 10, 0.99, 0).is_err());
    assert!(label_pairs(&eps, 10, 10, 1.5, 0).is_err());
    assert!(label_pairs(&[], 10, 10, 0.99, 0).is_err());
    let broken = Episode {
        obs: Array2::zeros((5, 6)),
        ..eps[0].clone()
    };
    assert!(label_pairs(&[eps[0].clone(), broken], 10, 10, 0.99, 0).is_err());
}
