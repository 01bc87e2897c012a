//! The scripted teacher: preference labels on discounted segment returns (docs/algorithm.md
//! §5). The offline labeller ([`label_pairs`]) and the online loop (`ipl::online`, undiscounted,
//! γ = 1) both answer with [`teacher_label`].

use ipl_core::{IplError, Result};
use ipl_data::{Episode, PreferenceDataset};
use ndarray::{s, Array1, Array3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// `Σ_t γ^t r_t` over `rewards`, accumulated in f64.
pub fn discounted_return(rewards: impl IntoIterator<Item = f32>, gamma: f32) -> f64 {
    let gamma = f64::from(gamma);
    let mut weight = 1.0;
    let mut total = 0.0;
    for r in rewards {
        total += weight * f64::from(r);
        weight *= gamma;
    }
    total
}

/// The scripted teacher's answer for segments with returns `return_1` and `return_2`:
/// `1[R1 < R2]` (segment 2 preferred), ties → 0, as the reference's comparison script.
pub fn teacher_label(return_1: f64, return_2: f64) -> f32 {
    if return_1 < return_2 {
        1.0
    } else {
        0.0
    }
}

/// Checks one episode's internal shapes and its dims against the first episode's.
fn check_episode(i: usize, ep: &Episode, dims: (usize, usize)) -> Result<()> {
    let t = ep.reward.len();
    let what = |field: &str| format!("episode {i} {field}");
    if ep.obs.shape() != [t + 1, dims.0] {
        return Err(IplError::shape(
            what("obs"),
            format!("[T + 1, obs_dim] = [{}, {}]", t + 1, dims.0),
            ep.obs.shape(),
        ));
    }
    if ep.action.shape() != [t, dims.1] {
        return Err(IplError::shape(
            what("action"),
            format!("[T, act_dim] = [{t}, {}]", dims.1),
            ep.action.shape(),
        ));
    }
    Ok(())
}

/// Samples `pairs` segment pairs of `segment_len` steps from `episodes` and labels them
/// `1[R1 < R2]` with `R = Σ_{t<L} γ^t r_t` (ties → 0), as the reference's comparison script does.
///
/// A segment starting at step `t` of an episode with `T` actions is `obs[t..t+L]`,
/// `action[t..t+L]` and `reward[t..t+L]`; it must satisfy `t + L ≤ T`, so every observation has
/// its action and no segment crosses an episode boundary. Segments are drawn uniformly over all
/// such windows of all episodes (so longer episodes contribute proportionally more);
/// `2·pairs` are drawn, the first half become segment 1 and the second half segment 2.
///
/// Errors if `pairs == 0`, `segment_len < 2`, `gamma` is not in `[0, 1]`, the episodes'
/// shapes disagree, or no episode has at least `segment_len` steps.
pub fn label_pairs(
    episodes: &[Episode],
    pairs: usize,
    segment_len: usize,
    gamma: f32,
    seed: u64,
) -> Result<PreferenceDataset> {
    if pairs == 0 {
        return Err(IplError::config("label.pairs", "must be >= 1"));
    }
    if segment_len < 2 {
        return Err(IplError::config(
            "label.segment_len",
            format!("must be >= 2, got {segment_len}"),
        ));
    }
    if !(0.0..=1.0).contains(&gamma) {
        return Err(IplError::config(
            "label.gamma",
            format!("must be in [0, 1], got {gamma}"),
        ));
    }
    let first = episodes
        .first()
        .ok_or_else(|| IplError::config("label.episodes", "is empty"))?;
    let dims = (first.obs.ncols(), first.action.ncols());
    // cumulative[i] = number of windows in episodes[..=i]; a flat draw in 0..total maps to one
    // (episode, start) by binary search, which makes the draw uniform over windows.
    let mut cumulative = Vec::with_capacity(episodes.len());
    let mut total = 0usize;
    for (i, ep) in episodes.iter().enumerate() {
        check_episode(i, ep, dims)?;
        total += (ep.reward.len() + 1).saturating_sub(segment_len);
        cumulative.push(total);
    }
    if total == 0 {
        let longest = episodes.iter().map(|e| e.reward.len()).max().unwrap_or(0);
        return Err(IplError::config(
            "label.segment_len",
            format!("{segment_len} is longer than every episode (longest has {longest} steps)"),
        ));
    }

    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let n = 2 * pairs;
    let mut obs = Array3::<f32>::zeros((n, segment_len, dims.0));
    let mut action = Array3::<f32>::zeros((n, segment_len, dims.1));
    let mut returns = Vec::with_capacity(n);
    for k in 0..n {
        let flat = rng.gen_range(0..total);
        let ep_idx = cumulative.partition_point(|&c| c <= flat);
        let before = if ep_idx == 0 {
            0
        } else {
            cumulative[ep_idx - 1]
        };
        let t = flat - before;
        let ep = &episodes[ep_idx];
        let window = s![t..t + segment_len, ..];
        obs.slice_mut(s![k, .., ..]).assign(&ep.obs.slice(window));
        action
            .slice_mut(s![k, .., ..])
            .assign(&ep.action.slice(window));
        returns.push(discounted_return(
            ep.reward.slice(s![t..t + segment_len]).iter().copied(),
            gamma,
        ));
    }
    let label: Array1<f32> = (0..pairs)
        .map(|i| teacher_label(returns[i], returns[pairs + i]))
        .collect();
    let (obs_1, obs_2) = split_halves(obs, pairs);
    let (action_1, action_2) = split_halves(action, pairs);
    PreferenceDataset::new(obs_1, action_1, obs_2, action_2, label)
}

/// Splits `[2·pairs, L, d]` into its first and second `pairs` rows.
fn split_halves(a: Array3<f32>, pairs: usize) -> (Array3<f32>, Array3<f32>) {
    (
        a.slice(s![..pairs, .., ..]).to_owned(),
        a.slice(s![pairs.., .., ..]).to_owned(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn discounted_return_weights_by_gamma_power() {
        let r = discounted_return([1.0, 2.0, 4.0], 0.5);
        assert!((r - (1.0 + 1.0 + 1.0)).abs() < 1e-12);
        assert_eq!(discounted_return([3.0, 5.0], 0.0), 3.0);
    }

    #[test]
    fn teacher_prefers_the_higher_return_and_breaks_ties_to_segment_one() {
        assert_eq!(teacher_label(1.0, 2.0), 1.0);
        assert_eq!(teacher_label(2.0, 1.0), 0.0);
        assert_eq!(teacher_label(1.5, 1.5), 0.0);
    }
}
