//! Preference models: how per-step rewards of two segments explain a label.

use crate::error::{IplError, Result};
use crate::layout::Layout;
use crate::losses::bce_with_logits_mean;
use crate::nn::{backend_err, t2, GradTape, T0, T1, T2};
use dfdx::prelude::*;

/// A preference model over rankings.
pub trait RankingModel {
    /// Mean negative log-likelihood of the rankings `order` (`[B·K]`, row-major as in
    /// [`RankingBatch::order`]) under per-step rewards `[E, N]` laid out as `layout`.
    fn ranking_loss(
        &self,
        rewards: T2<GradTape>,
        layout: &Layout,
        order: &[usize],
    ) -> Result<T0<GradTape>>;
}

/// What [`PreferenceModel::loss`] returns: the taped mean loss and the per-member logits
/// `[E·B]` (row-major).
pub type PreferenceLoss = Result<(T0<GradTape>, Vec<f32>)>;

/// A preference model turns per-step (implicit) rewards into a loss against the labels.
///
/// Bradley-Terry with a temperature, written on top of [`BradleyTerry`]: the learner hands the
/// taped `[E, N]` rewards in, and the model returns a taped loss (and the logits for metrics).
///
/// ```
/// use ipl_core::nn::dfdx::prelude::*;
/// use ipl_core::nn::{backend_err, t2, GradTape, T0, T2};
/// use ipl_core::{BradleyTerry, Layout, PreferenceLoss, PreferenceModel};
///
/// /// `P(2 ≻ 1) = σ((R₂ − R₁) / T)`.
/// struct Tempered(f32);
///
/// impl PreferenceModel for Tempered {
///     fn loss(&self, rewards: T2<GradTape>, layout: &Layout, labels: &[f32]) -> PreferenceLoss {
///         let scaled = rewards.try_mul(1.0 / self.0).map_err(backend_err)?;
///         BradleyTerry.loss(scaled, layout, labels)
///     }
/// }
///
/// let dev = ipl_core::nn::Cpu::default();
/// // one pair of one-step segments (columns: segment 1, segment 2), one critic
/// let r = t2(&dev, vec![0.0, 2.0], 1, 2)?.retaped::<GradTape>();
/// let (loss, logits) = Tempered(2.0).loss(r, &Layout::pairs(1, 1, 0), &[1.0])?;
/// assert_eq!(logits, vec![1.0]); // (2 − 0) / 2
/// assert!((loss.array() - (1.0 + (-1f32).exp()).ln()).abs() < 1e-6); // −log σ(1)
/// # Ok::<(), ipl_core::IplError>(())
/// ```
pub trait PreferenceModel {
    /// Loss of `rewards` `[E, N]` (one row per critic, columns as in `layout`) against the labels
    /// `y = P(segment 2 preferred)` `[B]`. Returns the taped mean loss and the per-critic logits
    /// `[E·B]` (row-major) for metrics.
    fn loss(&self, rewards: T2<GradTape>, layout: &Layout, labels: &[f32]) -> PreferenceLoss;

    /// The same model over K-way rankings, when it has one ([`crate::PlackettLuce`] does):
    /// learners train on ranking batches only through this.
    fn as_ranking(&self) -> Option<&dyn RankingModel> {
        None
    }
}

impl<P: PreferenceModel + ?Sized> PreferenceModel for Box<P> {
    fn loss(&self, rewards: T2<GradTape>, layout: &Layout, labels: &[f32]) -> PreferenceLoss {
        (**self).loss(rewards, layout, labels)
    }

    fn as_ranking(&self) -> Option<&dyn RankingModel> {
        (**self).as_ranking()
    }
}

/// The fraction of decided pairs (label ≠ 0.5) whose logit `logit(P(2 ≻ 1))` has the label's
/// side, over every row of `logits` (`[E·B]`, row-major, `B = labels.len()`); `None` when no
/// pair is decided. Soft labels count for the side they lean to.
pub fn label_accuracy(logits: &[f32], labels: &[f32]) -> Option<f64> {
    let (correct, decided) = label_counts(logits, labels);
    (decided > 0).then(|| correct as f64 / decided as f64)
}

/// The counts behind [`label_accuracy`]: `(correct, decided)` over the `[E·B]` logits, for
/// callers that pool several batches (a reward model's epoch).
pub fn label_counts(logits: &[f32], labels: &[f32]) -> (usize, usize) {
    let b = labels.len();
    if b == 0 {
        return (0, 0);
    }
    let (mut correct, mut decided) = (0usize, 0usize);
    for (i, l) in logits.iter().enumerate() {
        let y = labels[i % b];
        if y != 0.5 {
            decided += 1;
            correct += usize::from((*l > 0.0) == (y > 0.5));
        }
    }
    (correct, decided)
}

/// The BCE-with-logits loss of `logits` (`[E·B]`, row-major, as [`label_accuracy`] takes
/// them) against `labels`, in f64 for metrics, as the part that decided pairs (label ≠ 0.5)
/// and the part that ties (label = 0.5) contribute: `(decided, ties)`, each the group's sum
/// over all `E·B` entries, so the two add up to the mean loss (0 for a group the batch lacks;
/// a run's log averages them over batches without bias). A tie's loss, ln 2 at logit 0, grows
/// with |logit| even while every decided pair is right.
pub fn bce_by_label_kind(logits: &[f32], labels: &[f32]) -> (f64, f64) {
    let b = labels.len();
    if b == 0 || logits.is_empty() {
        return (0.0, 0.0);
    }
    let mut sums = [0f64; 2];
    for (i, l) in logits.iter().enumerate() {
        let (x, y) = (f64::from(*l), f64::from(labels[i % b]));
        sums[usize::from(y == 0.5)] += x.max(0.0) - x * y + (-x.abs()).exp().ln_1p();
    }
    let n = logits.len() as f64;
    (sums[0] / n, sums[1] / n)
}

/// Bradley-Terry over undiscounted segment sums: `logit = Σ_t r(seg2) − Σ_t r(seg1)`, BCE with
/// logits on soft labels, averaged over critics and pairs (docs/algorithm.md §2.4).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct BradleyTerry;

impl BradleyTerry {
    /// The `[N, B]` matrix `M` with `r·M = Σ r(seg2) − Σ r(seg1)`: one matmul gives every
    /// pair's logit, for every critic at once (replay columns get zero rows).
    fn segment_difference(layout: &Layout) -> Vec<f32> {
        let b = layout.queries;
        let mut m = vec![0f32; layout.len() * b];
        for pair in 0..b {
            for step in 0..layout.steps {
                m[layout.column(pair, 0, step) * b + pair] = -1.0;
                m[layout.column(pair, 1, step) * b + pair] = 1.0;
            }
        }
        m
    }
}

impl BradleyTerry {
    /// The taped logits `[E·B]` (row-major) of `rewards` `[E, N]`, their values, and the
    /// labels repeated once per row.
    fn logits(
        rewards: T2<GradTape>,
        layout: &Layout,
        labels: &[f32],
    ) -> Result<(T1<GradTape>, Vec<f32>, Vec<f32>)> {
        let (e, n) = *rewards.shape();
        if n != layout.len() || labels.len() != layout.queries || layout.segments != 2 {
            return Err(IplError::shape(
                "Bradley-Terry rewards/labels",
                format!(
                    "[E, {}] and [{}] for segment pairs",
                    layout.len(),
                    layout.queries
                ),
                (e, n, labels.len()),
            ));
        }
        let dev = rewards.device().clone();
        let b = layout.queries;
        let m = t2(&dev, Self::segment_difference(layout), n, b)?;
        let logits = rewards.try_matmul(m).map_err(backend_err)?;
        let logit_values = logits.as_vec();
        let y: Vec<f32> = (0..e).flat_map(|_| labels.iter().copied()).collect();
        let flat = logits.try_reshape_like(&(e * b,)).map_err(backend_err)?;
        Ok((flat, logit_values, y))
    }
}

impl PreferenceModel for BradleyTerry {
    fn loss(&self, rewards: T2<GradTape>, layout: &Layout, labels: &[f32]) -> PreferenceLoss {
        let dev = rewards.device().clone();
        let (flat, logits, y) = Self::logits(rewards, layout, labels)?;
        Ok((bce_with_logits_mean(flat, &y, &dev)?, logits))
    }
}

/// Bradley-Terry plus an L2 penalty on the segment-sum logit: `BCE(z, y) + weight · z²`,
/// averaged over critics and pairs (an opt-in against the drift of docs/RESULTS.md §4).
///
/// Why the logit: a tie's BCE grows like |z|/2 once |z| is large, even while every decided pair
/// is right, and nothing but λ·ψ(r) on single steps bounds a sum of S implicit rewards. The
/// penalty's pull `2·weight·z` meets a decided pair's BCE gradient `1 − σ(|z|)` at a finite
/// logit (weight 0.01: |z| ≈ 2.8, P ≈ 0.94), and a tie's at `z = 0`. `weight = 0` is
/// [`BradleyTerry`].
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, try_from = "LogitPenaltyFields")]
pub struct LogitPenalty {
    /// The penalty's weight, ≥ 0 and finite.
    pub weight: f32,
}

/// [`LogitPenalty`] as written, before its check.
#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct LogitPenaltyFields {
    weight: f32,
}

impl TryFrom<LogitPenaltyFields> for LogitPenalty {
    type Error = IplError;

    fn try_from(f: LogitPenaltyFields) -> Result<Self> {
        LogitPenalty::new(f.weight)
    }
}

impl LogitPenalty {
    /// The model with `weight` (≥ 0 and finite, else [`IplError::InvalidConfig`] naming
    /// `preference.weight`).
    pub fn new(weight: f32) -> Result<Self> {
        if !(weight >= 0.0 && weight.is_finite()) {
            return Err(IplError::config(
                "preference.weight",
                format!("must be finite and at least 0, got {weight}"),
            ));
        }
        Ok(Self { weight })
    }
}

impl PreferenceModel for LogitPenalty {
    fn loss(&self, rewards: T2<GradTape>, layout: &Layout, labels: &[f32]) -> PreferenceLoss {
        let dev = rewards.device().clone();
        let (flat, logits, y) = BradleyTerry::logits(rewards, layout, labels)?;
        let penalty = flat
            .with_empty_tape()
            .try_square()
            .and_then(|z2| z2.try_mean())
            .and_then(|m| m.try_mul(self.weight))
            .map_err(backend_err)?;
        let bce = bce_with_logits_mean(flat, &y, &dev)?;
        Ok((bce.try_add(penalty).map_err(backend_err)?, logits))
    }
}

#[cfg(test)]
mod tests {
    use super::{bce_by_label_kind, label_accuracy, BradleyTerry, LogitPenalty, PreferenceModel};
    use crate::layout::Layout;
    use crate::nn::{t2, Cpu, GradTape};
    use dfdx::prelude::*;

    /// Rewards `[2, N]` for two pairs of 2-step segments, placed by `Layout::column`: critic 0
    /// has segment sums (1, 3) → z = 2 on pair 0 and (0, −1) → z = −1 on pair 1; critic 1 is
    /// all zeros (z = 0, 0).
    fn two_critics() -> (Vec<f32>, Layout) {
        let layout = Layout::pairs(2, 2, 0);
        let n = layout.len();
        let mut r = vec![0f32; 2 * n];
        for (pair, seg, step, v) in [
            (0, 0, 0, 0.5),
            (0, 0, 1, 0.5),
            (0, 1, 0, 1.0),
            (0, 1, 1, 2.0),
            (1, 1, 1, -1.0),
        ] {
            r[layout.column(pair, seg, step)] = v;
        }
        (r, layout)
    }

    #[test]
    fn logit_penalty_is_bce_plus_weight_times_the_mean_squared_logit() {
        let dev = Cpu::default();
        let (r, layout) = two_critics();
        let n = layout.len();
        let labels = [1.0, 0.5];
        let rewards = t2(&dev, r, 2, n).unwrap();
        let (loss, logits) = LogitPenalty::new(0.1)
            .unwrap()
            .loss(rewards.retaped::<GradTape>(), &layout, &labels)
            .unwrap();
        assert_eq!(logits, vec![2.0, -1.0, 0.0, 0.0]);
        // by hand: BCE(z, y) = log(1 + e^z) − z·y per entry, the mean over the 4 entries
        let bce = |z: f64, y: f64| (1.0 + z.exp()).ln() - z * y;
        let mean_bce = (bce(2.0, 1.0) + bce(-1.0, 0.5) + bce(0.0, 1.0) + bce(0.0, 0.5)) / 4.0;
        let want = mean_bce + 0.1 * (4.0 + 1.0) / 4.0;
        assert!(
            (f64::from(loss.array()) - want).abs() < 1e-6,
            "{} vs {want}",
            loss.array()
        );
        // the gradient at critic 0's first step of pair 0, segment 2 (∂z/∂r = 1):
        // (σ(z) − y)/4 + 0.1·2z/4; at critic 1's (z = 0): (½ − 1)/4
        let g = loss.backward().get(&rewards).as_vec();
        let sigma = |z: f64| 1.0 / (1.0 + (-z).exp());
        let at = layout.column(0, 1, 0);
        let want0 = (sigma(2.0) - 1.0) / 4.0 + 0.1 * 2.0 * 2.0 / 4.0;
        assert!(
            (f64::from(g[at]) - want0).abs() < 1e-6,
            "{} vs {want0}",
            g[at]
        );
        assert!((f64::from(g[n + at]) + 0.125).abs() < 1e-6, "{}", g[n + at]);
    }

    #[test]
    fn logit_penalty_of_weight_zero_is_bradley_terry_and_a_negative_weight_is_refused() {
        let dev = Cpu::default();
        let (r, layout) = two_critics();
        let n = layout.len();
        let labels = [0.0, 1.0];
        let bt = BradleyTerry
            .loss(
                t2(&dev, r.clone(), 2, n).unwrap().retaped::<GradTape>(),
                &layout,
                &labels,
            )
            .unwrap();
        let zero = LogitPenalty::new(0.0)
            .unwrap()
            .loss(
                t2(&dev, r, 2, n).unwrap().retaped::<GradTape>(),
                &layout,
                &labels,
            )
            .unwrap();
        assert_eq!((bt.0.array(), bt.1), (zero.0.array(), zero.1));
        let e = serde_json::from_str::<LogitPenalty>(r#"{"weight": -0.5}"#).unwrap_err();
        assert!(
            e.to_string()
                .contains("`preference.weight` must be finite and at least 0, got -0.5"),
            "{e}"
        );
        assert!(LogitPenalty::new(f32::INFINITY).is_err());
    }

    #[test]
    fn bce_splits_decided_pairs_from_ties() {
        // two rows over a decided pair (y = 1) and a tie: row 0 logits 0, 2; row 1 logits -1, 0
        let (decided, ties) = bce_by_label_kind(&[0.0, 2.0, -1.0, 0.0], &[1.0, 0.5]);
        let ln2 = std::f64::consts::LN_2;
        // decided: −log σ(0) = ln 2 and −log σ(−1) = ln(1 + e), over all 4 entries
        let want_decided = (ln2 + (1.0 + 1f64.exp()).ln()) / 4.0;
        // ties: ln 2 at 0; at 2: log(1 + e^2) − 2·0.5 = ln(1 + e²) − 1
        let want_ties = (ln2 + (1.0 + 2f64.exp()).ln() - 1.0) / 4.0;
        assert!((decided - want_decided).abs() < 1e-12);
        assert!((ties - want_ties).abs() < 1e-12);
        assert_eq!(bce_by_label_kind(&[1.0], &[0.0]).1, 0.0);
        assert_eq!(bce_by_label_kind(&[1.0], &[0.5]).0, 0.0);
        assert_eq!(bce_by_label_kind(&[], &[]), (0.0, 0.0));
    }

    #[test]
    fn label_accuracy_counts_decided_pairs_of_every_row() {
        // two rows (critics) over three pairs; the tie (0.5) is not counted
        let labels = [1.0, 0.0, 0.5];
        let logits = [2.0, 1.0, 9.0, 0.5, -1.0, -9.0];
        // row 0: right, wrong; row 1: right, right → 3 of 4
        assert_eq!(label_accuracy(&logits, &labels), Some(0.75));
        // a logit of exactly 0 does not say "segment 2"
        assert_eq!(label_accuracy(&[0.0], &[1.0]), Some(0.0));
        assert_eq!(label_accuracy(&[1.0], &[0.5]), None);
        assert_eq!(label_accuracy(&[], &[]), None);
    }

    #[test]
    fn bradley_terry_refuses_each_mismatch_on_its_own() {
        use super::{BradleyTerry, PreferenceModel};
        use crate::layout::Layout;
        use crate::nn::{t2, Cpu, GradTape};
        let dev = Cpu::default();
        let rewards = |n: usize| {
            t2(&dev, vec![0.0; 2 * n], 2, n)
                .unwrap()
                .retaped::<GradTape>()
        };
        let pairs = Layout::pairs(2, 3, 0); // 2 pairs of 3 steps: 12 columns, 2 labels
        assert!(BradleyTerry.loss(rewards(12), &pairs, &[1.0, 0.0]).is_ok());
        assert!(
            BradleyTerry.loss(rewards(11), &pairs, &[1.0, 0.0]).is_err(),
            "columns"
        );
        assert!(
            BradleyTerry.loss(rewards(12), &pairs, &[1.0]).is_err(),
            "labels"
        );
        // three segments of two steps: the same 12 columns, only K differs
        let triples = Layout {
            segments: 3,
            steps: 2,
            ..pairs
        };
        assert!(
            BradleyTerry
                .loss(rewards(12), &triples, &[1.0, 0.0])
                .is_err(),
            "segments"
        );
    }
}
