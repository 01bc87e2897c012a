//! The scripted ranker orders each query's segments by discounted ground-truth return.

use ipl_envs::{
    discounted_return, generate_episodes, rank_segments, GeneratorConfig, PointReachConfig,
};
use ndarray::s;

#[test]
fn rankings_are_sorted_by_discounted_return_and_deterministic() {
    let gen = GeneratorConfig::each_kind(3);
    let episodes = generate_episodes(&PointReachConfig::default(), &gen, 4).unwrap();
    let data = rank_segments(&episodes, 20, 4, 10, 0.99, 7).unwrap();
    assert_eq!(
        (data.len(), data.segments(), data.segment_len()),
        (20, 4, 10)
    );
    // recover each segment's rewards from the episode it came from, then check the order
    for q in 0..20 {
        let returns: Vec<f64> = (0..4)
            .map(|j| {
                let seg = data.obs().slice(s![q, j, .., ..]).to_owned();
                let (e, t) = episodes
                    .iter()
                    .enumerate()
                    .find_map(|(e, ep)| {
                        (0..=ep.len() - 10)
                            .find(|&t| ep.obs.slice(s![t..t + 10, ..]) == seg)
                            .map(|t| (e, t))
                    })
                    .expect("every segment is a window of an episode");
                discounted_return(
                    episodes[e].reward.slice(s![t..t + 10]).iter().copied(),
                    0.99,
                )
            })
            .collect();
        let order = data.order().row(q);
        for k in 1..4 {
            assert!(
                returns[order[k - 1]] >= returns[order[k]],
                "query {q}: order {order} vs returns {returns:?}"
            );
        }
    }
    assert_eq!(data, rank_segments(&episodes, 20, 4, 10, 0.99, 7).unwrap());
    assert!(
        rank_segments(&episodes, 20, 1, 10, 0.99, 7).is_err(),
        "K = 1 is not a ranking"
    );
}
