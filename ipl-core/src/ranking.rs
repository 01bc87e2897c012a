//! Rankings over K segments: the Plackett-Luce model of the paper's appendix "IPL with
//! Rankings", and the batch type that carries rankings.

pub use crate::batch::RankingBatch;
use crate::error::{IplError, Result};
use crate::layout::Layout;
use crate::nn::{backend_err, t2, t3, GradTape, T0, T2};
pub use crate::preference::RankingModel;
use crate::preference::{PreferenceLoss, PreferenceModel};
use dfdx::prelude::*;

/// Plackett-Luce over undiscounted segment sums R:
/// `P(τ) = Π_k exp(R_{τ_k}) / Σ_{j ≥ k} exp(R_{τ_j})`. For `K = 2` this is Bradley-Terry.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct PlackettLuce;

impl PlackettLuce {
    /// `Σ_{e,b} w_b · (−log P_e(τ_b)) / E` for per-query weights `w`.
    fn weighted_nll(
        &self,
        rewards: T2<GradTape>,
        layout: &Layout,
        order: &[usize],
        w: &[f32],
    ) -> Result<T0<GradTape>> {
        let (e, n) = *rewards.shape();
        let (b, k) = (layout.queries, layout.segments);
        debug_assert_eq!(
            w.len(),
            b,
            "one weight per query, from this module's callers"
        );
        if n != layout.len() || order.len() != b * k {
            return Err(IplError::shape(
                "Plackett-Luce rewards/order",
                format!("[E, {}] and [{}]", layout.len(), b * k),
                (e, n, order.len()),
            ));
        }
        let dev = rewards.device().clone();
        // R_sorted[e, b, r] = return of the segment ranked r-th in query b, by one matmul
        let mut sel = vec![0f32; n * b * k];
        for q in 0..b {
            for r in 0..k {
                for t in 0..layout.steps {
                    sel[layout.column(q, order[q * k + r], t) * b * k + q * k + r] = 1.0;
                }
            }
        }
        let sorted = rewards
            .try_matmul(t2(&dev, sel, n, b * k)?)
            .and_then(|x| x.try_reshape_like(&(e, b, k)))
            .map_err(backend_err)?;
        // −log P = Σ_r [logsumexp_{j ≥ r} R_j − R_r]; the masks keep only the suffix j ≥ r
        let wq: Vec<f32> = (0..e)
            .flat_map(|_| w.iter().map(|w| w / e as f32))
            .collect();
        // Every use but one is an empty-tape copy; the original, whose tape holds the matmul
        // back to `rewards`, must be consumed too, or its backward op would be dropped.
        let copies: Vec<_> = (0..k).map(|_| sorted.with_empty_tape()).collect();
        let mut total = sorted
            .try_sum::<_, Axis<2>>()
            .and_then(|x| x.try_negate())
            .map_err(backend_err)?;
        for (r, copy) in copies.into_iter().enumerate() {
            let mask: Vec<f32> = (0..e * b)
                .flat_map(|_| (0..k).map(move |j| if j >= r { 0.0 } else { -1e30 }))
                .collect();
            let lse = copy
                .try_add(t3(&dev, mask, (e, b, k))?)
                .and_then(|x| x.try_logsumexp::<_, Axis<2>>())
                .map_err(backend_err)?;
            total = total.try_add(lse).map_err(backend_err)?;
        }
        total
            .try_mul(t2(&dev, wq, e, b)?)
            .and_then(|x| x.try_sum())
            .map_err(backend_err)
    }
}

impl RankingModel for PlackettLuce {
    fn ranking_loss(
        &self,
        rewards: T2<GradTape>,
        layout: &Layout,
        order: &[usize],
    ) -> Result<T0<GradTape>> {
        let w = vec![1.0 / layout.queries as f32; layout.queries];
        self.weighted_nll(rewards, layout, order, &w)
    }
}

impl PreferenceModel for PlackettLuce {
    fn as_ranking(&self) -> Option<&dyn RankingModel> {
        Some(self)
    }

    /// Pairs as 2-way rankings: a soft label `y` mixes the two orders,
    /// `y·(−log P(2 ≻ 1)) + (1 − y)·(−log P(1 ≻ 2))`.
    fn loss(&self, rewards: T2<GradTape>, layout: &Layout, labels: &[f32]) -> PreferenceLoss {
        let b = layout.queries;
        if layout.segments != 2 || labels.len() != b {
            return Err(IplError::shape(
                "Plackett-Luce pairs",
                format!("2 segments and {b} labels"),
                (layout.segments, labels.len()),
            ));
        }
        let two_first: Vec<usize> = (0..b).flat_map(|_| [1, 0]).collect();
        let one_first: Vec<usize> = (0..b).flat_map(|_| [0, 1]).collect();
        let w2: Vec<f32> = labels.iter().map(|y| y / b as f32).collect();
        let w1: Vec<f32> = labels.iter().map(|y| (1.0 - y) / b as f32).collect();
        let (e, r) = (rewards.shape().0, rewards.as_vec());
        // the likelihoods check the rewards' shape against the layout before `r` is indexed
        let l2 = self.weighted_nll(rewards.with_empty_tape(), layout, &two_first, &w2)?;
        let l1 = self.weighted_nll(rewards, layout, &one_first, &w1)?;
        // per-critic logits R2 − R1 for metrics, from the values
        let ret = |row, q, seg| layout.segment_return(&r, row, q, seg);
        let logits = (0..e)
            .flat_map(|row| (0..b).map(move |q| ret(row, q, 1) - ret(row, q, 0)))
            .collect();
        Ok((l2.try_add(l1).map_err(backend_err)?, logits))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::Cpu;
    use crate::BradleyTerry;
    use ndarray::{Array2, Array4};
    use rand::{Rng, SeedableRng};

    fn rewards(e: usize, n: usize, seed: u64) -> Vec<f32> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        (0..e * n).map(|_| rng.gen_range(-1.5..1.5)).collect()
    }

    /// Bradley-Terry's and Plackett-Luce's losses of the same pairs agree.
    fn assert_same_loss(bt: f32, pl: f32) {
        assert!((bt - pl).abs() < 1e-6, "BT {bt} vs PL {pl}");
    }

    /// Two queries of three segments of `steps` steps each, then `replay` replay columns.
    fn two_three_way_queries(steps: usize, replay: usize) -> Layout {
        Layout {
            queries: 2,
            segments: 3,
            steps,
            replay,
        }
    }

    #[test]
    fn pairs_equal_bradley_terry_in_loss_logits_and_gradient() {
        let dev = Cpu::default();
        let l = Layout::pairs(5, 3, 4);
        let r = t2(&dev, rewards(2, l.len(), 1), 2, l.len()).unwrap();
        let labels = [0.0, 1.0, 0.5, 0.3, 1.0];
        let (bt, bt_logits) = BradleyTerry
            .loss(r.retaped::<GradTape>(), &l, &labels)
            .unwrap();
        let (pl, pl_logits) = PlackettLuce
            .loss(r.retaped::<GradTape>(), &l, &labels)
            .unwrap();
        assert_same_loss(bt.array(), pl.array());
        for (a, b) in bt_logits.iter().zip(&pl_logits) {
            assert!((a - b).abs() < 1e-5);
        }
        let (gb, gp) = (
            bt.backward().get(&r).as_vec(),
            pl.backward().get(&r).as_vec(),
        );
        for (a, b) in gb.iter().zip(&gp) {
            assert!((a - b).abs() < 1e-6, "gradient {a} vs {b}");
        }
    }

    #[test]
    fn two_way_rankings_equal_bradley_terry_with_hard_labels() {
        let dev = Cpu::default();
        let l = Layout::pairs(4, 2, 0);
        let r = t2(&dev, rewards(1, l.len(), 2), 1, l.len()).unwrap();
        let labels = [1.0, 0.0, 0.0, 1.0];
        // label 1 = segment 2 preferred = order [1, 0]
        let order: Vec<usize> = labels
            .iter()
            .flat_map(|y| if *y > 0.5 { [1, 0] } else { [0, 1] })
            .collect();
        let (bt, _) = BradleyTerry
            .loss(r.retaped::<GradTape>(), &l, &labels)
            .unwrap();
        let pl = PlackettLuce
            .ranking_loss(r.retaped::<GradTape>(), &l, &order)
            .unwrap();
        assert_same_loss(bt.array(), pl.array());
    }

    #[test]
    fn three_way_rankings_match_the_formula() {
        let dev = Cpu::default();
        let l = two_three_way_queries(2, 1);
        let values = rewards(1, l.len(), 3);
        let order = [2usize, 0, 1, 1, 2, 0];
        let r = t2(&dev, values.clone(), 1, l.len())
            .unwrap()
            .retaped::<GradTape>();
        let got = PlackettLuce.ranking_loss(r, &l, &order).unwrap().array() as f64;
        // independent f64: −log P(τ) = Σ_k [log Σ_{j ≥ k} exp(R_{τ_j}) − R_{τ_k}], mean over queries
        let ret =
            |q: usize, s: usize| -> f64 { (0..2).map(|t| values[l.column(q, s, t)] as f64).sum() };
        let mut want = 0.0;
        for q in 0..2 {
            let rs: Vec<f64> = (0..3).map(|k| ret(q, order[q * 3 + k])).collect();
            for k in 0..3 {
                want += rs[k..].iter().map(|x| x.exp()).sum::<f64>().ln() - rs[k];
            }
        }
        want /= 2.0;
        assert!((got - want).abs() < 1e-5, "PL {got} vs formula {want}");
    }

    #[test]
    fn a_ranking_that_is_not_a_permutation_is_rejected() {
        let b = RankingBatch {
            obs: Array4::zeros((1, 3, 2, 1)),
            action: Array4::zeros((1, 3, 2, 1)),
            order: Array2::from_shape_vec((1, 3), vec![0, 0, 2]).unwrap(),
            discount: 0.99,
        };
        let err = b.validate().unwrap_err().to_string();
        assert!(err.contains("permutation"), "{err}");
    }

    #[test]
    fn a_ranking_of_one_segment_or_of_one_step_segments_is_rejected() {
        let batch = |k: usize, s: usize| RankingBatch {
            obs: Array4::zeros((1, k, s, 1)),
            action: Array4::zeros((1, k, s, 1)),
            order: Array2::from_shape_vec((1, k), (0..k).collect()).unwrap(),
            discount: 0.99,
        };
        assert!(batch(2, 2).validate().is_ok());
        // each bound alone, the other one met, so that neither check can hide behind the other
        for (k, s) in [(1, 2), (2, 1)] {
            let err = batch(k, s).validate().unwrap_err().to_string();
            assert!(err.contains("K ≥ 2 and S ≥ 2"), "K {k}, S {s}: {err}");
        }
    }

    #[test]
    fn rewards_or_an_order_that_do_not_fit_the_layout_are_rejected() {
        let dev = Cpu::default();
        let l = two_three_way_queries(4, 0);
        let order: Vec<usize> = (0..2).flat_map(|_| [2, 0, 1]).collect();
        let loss = |width: usize, order: &[usize]| {
            let r = t2(&dev, rewards(1, width, 3), 1, width).unwrap();
            PlackettLuce.ranking_loss(r.retaped::<GradTape>(), &l, order)
        };
        assert!(loss(l.len(), &order).is_ok());
        // each mismatch alone, the other operand fitting
        for (width, order) in [(l.len() + 1, &order[..]), (l.len(), &order[..5])] {
            let err = loss(width, order).unwrap_err().to_string();
            assert!(err.contains("Plackett-Luce rewards/order"), "{err}");
        }
    }

    #[test]
    fn pairs_need_two_segments_and_a_label_per_query() {
        let dev = Cpu::default();
        let loss = |l: Layout, labels: &[f32]| {
            let r = t2(&dev, rewards(1, l.len(), 5), 1, l.len()).unwrap();
            PlackettLuce
                .loss(r.retaped::<GradTape>(), &l, labels)
                .map(|_| ())
        };
        let pairs = Layout::pairs(2, 3, 0);
        let triples = Layout {
            segments: 3,
            ..pairs
        };
        assert!(loss(pairs, &[0.0, 1.0]).is_ok());
        for (l, labels) in [(triples, &[0.0, 1.0][..]), (pairs, &[0.0][..])] {
            let err = loss(l, labels).unwrap_err().to_string();
            assert!(err.contains("Plackett-Luce pairs"), "{err}");
        }
    }
}
