//! The scripted ranker: K segments per query ordered by their discounted ground-truth return.

use crate::label::discounted_return;
use ipl_core::{IplError, Result};
use ipl_data::{Episode, RankingDataset};
use ndarray::{s, Array2, Array4};
use rand::{Rng, SeedableRng};

/// Samples `queries` × `k` segments of `segment_len` steps uniformly over all windows inside one
/// episode and ranks each query's segments by `Σ_t γ^t r_t`, best first (ties keep the lower
/// index first, like the pairwise labeller's ties → segment 1).
pub fn rank_segments(
    episodes: &[Episode],
    queries: usize,
    k: usize,
    segment_len: usize,
    gamma: f32,
    seed: u64,
) -> Result<RankingDataset> {
    if queries == 0 || k < 2 || segment_len < 2 {
        return Err(IplError::config(
            "ranker",
            format!("needs queries ≥ 1, K ≥ 2, segment_len ≥ 2; got {queries}, {k}, {segment_len}"),
        ));
    }
    let windows: Vec<(usize, usize)> = episodes
        .iter()
        .enumerate()
        .flat_map(|(e, ep)| {
            (0..=ep.len().saturating_sub(segment_len))
                .filter(move |_| ep.len() >= segment_len)
                .map(move |t| (e, t))
        })
        .collect();
    let first = episodes
        .first()
        .ok_or_else(|| IplError::config("ranker.episodes", "no episodes"))?;
    if windows.is_empty() {
        return Err(IplError::config(
            "ranker.segment_len",
            format!("no episode has {segment_len} steps"),
        ));
    }
    let (o, a) = (first.obs_dim(), first.act_dim());
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut obs = Array4::zeros((queries, k, segment_len, o));
    let mut action = Array4::zeros((queries, k, segment_len, a));
    let mut order = Array2::zeros((queries, k));
    for q in 0..queries {
        let mut returns = Vec::with_capacity(k);
        for j in 0..k {
            let (e, t) = windows[rng.gen_range(0..windows.len())];
            let ep = &episodes[e];
            obs.slice_mut(s![q, j, .., ..])
                .assign(&ep.obs.slice(s![t..t + segment_len, ..]));
            action
                .slice_mut(s![q, j, .., ..])
                .assign(&ep.action.slice(s![t..t + segment_len, ..]));
            returns.push(discounted_return(
                ep.reward.slice(s![t..t + segment_len]).iter().copied(),
                gamma,
            ));
        }
        let mut idx: Vec<usize> = (0..k).collect();
        idx.sort_by(|&x, &y| returns[y].total_cmp(&returns[x]));
        for (r, i) in idx.into_iter().enumerate() {
            order[[q, r]] = i;
        }
    }
    RankingDataset::new(obs, action, order)
}
