//! Turns a [`Batch`](ipl_core::Batch) into the flat, row-major transition arrays one update works on.

use ipl_core::{IplError, Layout, PreferenceBatch, RankingBatch, Result, StepData, Transitions};
use ndarray::{s, Array3, Array4};

/// One update's transitions in [`Layout`] order: segment 1 of every pair, segment 2 of every
/// pair (pair-major, step-minor), then replay.
#[derive(Debug, Clone, Default)]
pub struct Flat {
    /// Observations `[N, obs_dim]`.
    pub obs: Vec<f32>,
    /// Actions `[N, act_dim]`.
    pub action: Vec<f32>,
    /// Next observations `[N, obs_dim]`.
    pub next_obs: Vec<f32>,
    /// Discounts `[N]`.
    pub discount: Vec<f32>,
    /// Rewards of the replay transitions `[R]`, when they carry them.
    pub replay_reward: Option<Vec<f32>>,
    /// The replay transitions' windows, when they carry them ([`ipl_core::Windows`]).
    pub replay_window: Option<WindowRows>,
    /// Column layout.
    pub layout: Layout,
    /// Observation width.
    pub obs_dim: usize,
    /// Action width.
    pub act_dim: usize,
}

/// The windows of the replay transitions as `[s, a]` rows.
#[derive(Debug, Clone, Default)]
pub struct WindowRows {
    /// `[R·W, obs_dim + act_dim]`, window-major; each window's last row is its transition.
    pub sa: Vec<f32>,
    /// Steps per window `W`.
    pub steps: usize,
    /// The trajectory's steps in each window (its last ones; the rest zero padding), `[R]`.
    pub valid: Vec<usize>,
}

impl Flat {
    /// `[s, a]` rows `[N, obs_dim + act_dim]`: the critics' input.
    pub fn obs_action(&self) -> Vec<f32> {
        concat_rows(&self.obs, self.obs_dim, &self.action, self.act_dim)
    }

    /// A shape error naming `what` unless the rows have the widths `(obs_dim, act_dim)`.
    pub fn check_widths(&self, what: &str, obs_dim: usize, act_dim: usize) -> Result<()> {
        if (self.obs_dim, self.act_dim) != (obs_dim, act_dim) {
            return Err(IplError::shape(
                what,
                format!("obs/act widths {obs_dim}/{act_dim}"),
                (self.obs_dim, self.act_dim),
            ));
        }
        Ok(())
    }

    /// What a backend sees of these transitions, with the target-critic minimum `q_target`.
    pub fn step_data<'a>(&'a self, q_target: &'a [f32]) -> StepData<'a> {
        StepData {
            obs: &self.obs,
            action: &self.action,
            next_obs: &self.next_obs,
            discount: &self.discount,
            layout: self.layout,
            q_target,
        }
    }
}

/// Row-wise concatenation of two row-major matrices with the same number of rows.
pub fn concat_rows(a: &[f32], a_dim: usize, b: &[f32], b_dim: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(a.len() + b.len());
    for (ra, rb) in a.chunks_exact(a_dim).zip(b.chunks_exact(b_dim)) {
        out.extend_from_slice(ra);
        out.extend_from_slice(rb);
    }
    out
}

fn push_steps(dst: &mut Vec<f32>, seg: &Array3<f32>, from: usize, to: usize) {
    // rows are (pair, step) with step in from..to; `iter` walks the slice in logical order
    dst.extend(seg.slice(s![.., from..to, ..]).iter().copied());
}

fn push_ranked_steps(dst: &mut Vec<f32>, seg: &Array4<f32>, k: usize, from: usize, to: usize) {
    dst.extend(seg.slice(s![.., k, from..to, ..]).iter().copied());
}

/// The ranking counterpart of [`flatten`]: the S − 1 transitions of segment 1 of every query,
/// then segment 2 of every query, …, segment K, then the replay transitions.
pub fn flatten_rankings(r: &RankingBatch, replay: Option<&Transitions>) -> Flat {
    let [b, k, s, obs_dim] = *r.obs.shape() else {
        unreachable!("Array4 has four axes")
    };
    let mut f = Flat {
        obs_dim,
        act_dim: r.action.shape()[3],
        ..Flat::default()
    };
    for seg in 0..k {
        push_ranked_steps(&mut f.obs, &r.obs, seg, 0, s - 1);
        push_ranked_steps(&mut f.next_obs, &r.obs, seg, 1, s);
        push_ranked_steps(&mut f.action, &r.action, seg, 0, s - 1);
    }
    f.discount = vec![r.discount; k * b * (s - 1)];
    f.layout = Layout {
        queries: b,
        segments: k,
        steps: s - 1,
        replay: 0,
    };
    append_replay(&mut f, replay);
    f
}

fn append_replay(f: &mut Flat, replay: Option<&Transitions>) {
    if let Some(r) = replay {
        f.obs_dim = r.obs_dim();
        f.act_dim = r.act_dim();
        f.obs.extend(r.obs.iter().copied());
        f.action.extend(r.action.iter().copied());
        f.next_obs.extend(r.next_obs.iter().copied());
        f.discount.extend(r.discount.iter().copied());
        f.replay_reward = r.reward.as_ref().map(|v| v.to_vec());
        f.replay_window = r.window.as_ref().map(|w| {
            // `iter` walks the arrays in logical (window, step, column) order
            let obs: Vec<f32> = w.obs.iter().copied().collect();
            let action: Vec<f32> = w.action.iter().copied().collect();
            WindowRows {
                sa: concat_rows(&obs, r.obs_dim(), &action, r.act_dim()),
                steps: w.steps(),
                valid: w.valid.clone(),
            }
        });
        f.layout.replay = r.len();
    }
}

/// Flattens the S − 1 transitions of each segment (obs = seg[:, :-1], next = seg[:, 1:]; the last
/// action is never used, docs/algorithm.md §2.1) followed by the replay transitions.
pub fn flatten(pref: Option<&PreferenceBatch>, replay: Option<&Transitions>) -> Flat {
    let mut f = Flat::default();
    if let Some(p) = pref {
        let (b, s) = (p.pairs(), p.segment_len());
        f.obs_dim = p.obs_dim();
        f.act_dim = p.act_dim();
        for (obs, act) in [(&p.obs_1, &p.action_1), (&p.obs_2, &p.action_2)] {
            push_steps(&mut f.obs, obs, 0, s - 1);
            push_steps(&mut f.next_obs, obs, 1, s);
            push_steps(&mut f.action, act, 0, s - 1);
        }
        f.discount = vec![p.discount; 2 * b * (s - 1)];
        f.layout = Layout::pairs(b, s - 1, 0);
    }
    append_replay(&mut f, replay);
    f
}

/// All S steps of both segments (`[seg1 (B·S), seg2 (B·S)]`) as `[s, a]` rows, with their layout:
/// what a reward model sees (the reference's MR sums over S steps, docs/algorithm.md §9 Q3).
pub fn segment_steps(p: &PreferenceBatch) -> (Vec<f32>, Layout) {
    let (b, s) = (p.pairs(), p.segment_len());
    let mut sa = Vec::new();
    for (obs, act) in [(&p.obs_1, &p.action_1), (&p.obs_2, &p.action_2)] {
        let (mut o, mut a) = (Vec::new(), Vec::new());
        push_steps(&mut o, obs, 0, s);
        push_steps(&mut a, act, 0, s);
        sa.extend(concat_rows(&o, p.obs_dim(), &a, p.act_dim()));
    }
    (sa, Layout::pairs(b, s, 0))
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::{Array1, Array2};

    #[test]
    fn flatten_orders_seg1_seg2_replay_and_shifts_next_obs() {
        // obs value encodes (segment, pair, step) so every row can be checked
        let seg = |k: f32| {
            Array3::from_shape_fn((2, 3, 1), |(b, t, _)| {
                k * 100.0 + b as f32 * 10.0 + t as f32
            })
        };
        let p = PreferenceBatch {
            obs_1: seg(1.0),
            action_1: seg(1.0),
            obs_2: seg(2.0),
            action_2: seg(2.0),
            label: Array1::from(vec![0.0, 1.0]),
            discount: 0.9,
        };
        let r = Transitions {
            obs: Array2::from_elem((1, 1), 7.0),
            action: Array2::from_elem((1, 1), 7.0),
            next_obs: Array2::from_elem((1, 1), 8.0),
            discount: Array1::from(vec![0.0]),
            reward: Some(Array1::from(vec![1.5])),
            window: None,
        };
        let f = flatten(Some(&p), Some(&r));
        assert_eq!(
            f.obs,
            vec![100., 101., 110., 111., 200., 201., 210., 211., 7.]
        );
        assert_eq!(
            f.next_obs,
            vec![101., 102., 111., 112., 201., 202., 211., 212., 8.]
        );
        assert_eq!(
            f.discount,
            vec![0.9, 0.9, 0.9, 0.9, 0.9, 0.9, 0.9, 0.9, 0.0]
        );
        assert_eq!(f.layout, Layout::pairs(2, 2, 1));
        assert_eq!(f.replay_reward, Some(vec![1.5]));
        let ranked = RankingBatch {
            obs: ndarray::stack![ndarray::Axis(1), p.obs_1, p.obs_2],
            action: ndarray::stack![ndarray::Axis(1), p.action_1, p.action_2],
            order: ndarray::Array2::from_shape_vec((2, 2), vec![1, 0, 0, 1]).unwrap(),
            discount: 0.9,
        };
        let g = flatten_rankings(&ranked, Some(&r));
        assert_eq!((g.obs, g.next_obs, g.action), (f.obs, f.next_obs, f.action));
        assert_eq!((g.discount, g.layout), (f.discount, f.layout));
        let (sa, l) = segment_steps(&p);
        assert_eq!(l.len(), 12);
        assert_eq!(&sa[..4], &[100., 100., 101., 101.]);
    }
}
