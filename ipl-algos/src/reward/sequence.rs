//! What the two sequence reward models (NMR's LSTM and the Preference Transformer) share: their
//! parameters as plain row-major tensors stepped by Adam(W) from hand-written gradients, flax's
//! initialisation, the Bradley-Terry step on segment scores, and their checkpoint layout
//! (the reward source itself: `sequence_model`).

use ipl_core::nn::{sgemm, CheckpointReader, CheckpointWriter, MatRef, Rng};
use ipl_core::{PreferenceBatch, Result};
use rand::Rng as _;
use rand_distr::StandardNormal;

/// flax's `lecun_normal`: a normal truncated to ±2 standard deviations, rescaled so that the
/// variance is `1/fan_in`.
pub(super) fn lecun_normal(fan_in: usize, n: usize, rng: &mut Rng) -> Vec<f32> {
    // the standard deviation of a unit normal truncated to [−2, 2]
    const TRUNCATED_STD: f64 = 0.879_625_661_034_239_8;
    let std = (1.0 / fan_in as f64).sqrt() / TRUNCATED_STD;
    (0..n)
        .map(|_| loop {
            let z: f64 = rng.sample(StandardNormal);
            if z.abs() <= 2.0 {
                break (z * std) as f32;
            }
        })
        .collect()
}

/// Inverted dropout's scales for `n` units at rate `p`, the PT code's (flax's `nn.Dropout`):
/// `1/(1 − p)` where a uniform draw falls below the keep probability `1 − p`, else 0.
pub(super) fn dropout_mask(n: usize, p: f32, rng: &mut Rng) -> Vec<f32> {
    let keep = 1.0 - p;
    (0..n)
        .map(|_| {
            if rng.gen::<f32>() < keep {
                1.0 / keep
            } else {
                0.0
            }
        })
        .collect()
}

/// `x·W + b` for `n` rows (`W` row-major `[i, o]`).
pub(super) fn dense(
    x: &[f32],
    w: &[f32],
    b: &[f32],
    n: usize,
    i: usize,
    o: usize,
) -> Result<Vec<f32>> {
    let mut y = vec![0f32; n * o];
    sgemm(&mut y, MatRef::new(x, n, i), MatRef::new(w, i, o), false)?;
    for row in y.chunks_exact_mut(o) {
        row.iter_mut().zip(b).for_each(|(v, b)| *v += b);
    }
    Ok(y)
}

/// `max(v, 0)`, except that a NaN stays NaN (`f32::max` would turn it into 0 and hide a
/// diverged layer from the finiteness check on the loss).
pub(super) fn relu(v: f32) -> f32 {
    if v.is_nan() {
        v
    } else {
        v.max(0.0)
    }
}

/// Adam(W) on plain tensors: β = (0.9, 0.999), ε = 1e-8, bias-corrected (the formula of
/// [`ipl_core::nn::Adam`]), with optax's decoupled weight decay
/// `p ← p − lr·(m̂/(√v̂ + ε) + wd·p)`.
#[derive(Debug, Clone)]
pub(super) struct TensorAdam {
    step: u64,
    m1: Vec<Vec<f32>>,
    m2: Vec<Vec<f32>>,
}

impl TensorAdam {
    pub(super) fn new(params: &[Vec<f32>]) -> Self {
        let zeros = || params.iter().map(|p| vec![0.0; p.len()]).collect();
        Self {
            step: 0,
            m1: zeros(),
            m2: zeros(),
        }
    }

    /// Steps taken.
    pub(super) fn steps(&self) -> u64 {
        self.step
    }

    pub(super) fn update(
        &mut self,
        params: &mut [Vec<f32>],
        grads: &[Vec<f32>],
        lr: f64,
        weight_decay: f64,
    ) {
        const B1: f64 = 0.9;
        const B2: f64 = 0.999;
        const EPS: f64 = 1e-8;
        self.step += 1;
        let t = self.step as i32;
        let (c1, c2) = (1.0 - B1.powi(t), 1.0 - B2.powi(t));
        let tensors = params
            .iter_mut()
            .zip(grads)
            .zip(&mut self.m1)
            .zip(&mut self.m2);
        for (((p, g), m1), m2) in tensors {
            for k in 0..p.len() {
                let gk = g[k] as f64;
                m1[k] = (B1 * m1[k] as f64 + (1.0 - B1) * gk) as f32;
                m2[k] = (B2 * m2[k] as f64 + (1.0 - B2) * gk * gk) as f32;
                let (mh, vh) = (m1[k] as f64 / c1, m2[k] as f64 / c2);
                p[k] -= (lr * (mh / (vh.sqrt() + EPS) + weight_decay * p[k] as f64)) as f32;
            }
        }
    }
}

/// The mean BCE of the pairs' logits `z` against their soft labels, and the slope of each
/// per-step reward: `score(seg) = scale·Σ_t r_t` (scale 1: NMR's sum, 1/S: PT's mean), rows as
/// `segment_steps` lays them out (`[seg 1 of every pair, seg 2 of every pair]`, `s` each).
pub(super) fn bradley_terry(
    r: &[f32],
    pairs: &PreferenceBatch,
    s: usize,
    scale: f32,
) -> (f64, Vec<f32>) {
    let b = pairs.pairs();
    let score = |seg: usize| -> f32 { scale * r[seg * s..(seg + 1) * s].iter().sum::<f32>() };
    let mut dr = vec![0f32; r.len()];
    let mut loss = 0f64;
    for (q, &y) in pairs.label.iter().enumerate() {
        let z = score(b + q) - score(q);
        // BCE(z, y) = softplus(z) − y·z, its slope σ(z) − y
        loss += (z.max(0.0) + (-z.abs()).exp().ln_1p() - y * z) as f64;
        let dz = scale * (1.0 / (1.0 + (-z).exp()) - y) / b as f32;
        dr[(b + q) * s..(b + q + 1) * s].fill(dz);
        dr[q * s..(q + 1) * s].fill(-dz);
    }
    (loss / b as f64, dr)
}

/// Each pair's logit `scale·(Σ_t r(seg 2) − Σ_t r(seg 1))` (rows as [`bradley_terry`]'s).
pub(super) fn pair_scores(r: &[f32], pairs: usize, s: usize, scale: f32) -> Vec<f32> {
    let score = |seg: usize| -> f32 { scale * r[seg * s..(seg + 1) * s].iter().sum::<f32>() };
    (0..pairs).map(|b| score(pairs + b) - score(b)).collect()
}

/// Writes the tensors as `reward.{i}`, Adam's moments as `optim.reward.m{1,2}.{i}` (the names
/// the conformance harness reads a step's gradient from), its step count and the dropout RNG.
pub(super) fn save(
    w: &mut CheckpointWriter,
    params: &[Vec<f32>],
    shapes: &[Vec<usize>],
    opt: &TensorAdam,
    rng: &Rng,
) {
    for (i, (p, shape)) in params.iter().zip(shapes).enumerate() {
        w.tensor(format!("reward.{i}"), shape, p);
    }
    for (i, m) in opt.m1.iter().enumerate() {
        w.tensor(format!("optim.reward.m1.{i}"), &[m.len()], m);
    }
    for (i, m) in opt.m2.iter().enumerate() {
        w.tensor(format!("optim.reward.m2.{i}"), &[m.len()], m);
    }
    w.meta("optim.reward.step", opt.step);
    w.rng("reward.rng", rng);
}

/// Reads what [`save`] wrote for tensors of `shapes`: (tensors, optimiser, RNG); nothing is
/// replaced unless everything reads.
pub(super) fn load(
    r: &CheckpointReader,
    shapes: &[Vec<usize>],
) -> Result<(Vec<Vec<f32>>, TensorAdam, Rng)> {
    let read = |prefix: &str, flat: bool| -> Result<Vec<Vec<f32>>> {
        shapes
            .iter()
            .enumerate()
            .map(|(i, s)| {
                let n: usize = s.iter().product();
                let shape = if flat { vec![n] } else { s.clone() };
                Ok(r.tensor(&format!("{prefix}.{i}"), &shape)?.to_vec())
            })
            .collect()
    };
    let params = read("reward", false)?;
    let opt = TensorAdam {
        m1: read("optim.reward.m1", true)?,
        m2: read("optim.reward.m2", true)?,
        step: r.meta_parse("optim.reward.step")?,
    };
    Ok((params, opt, r.rng("reward.rng")?))
}

/// Central differences of every parameter of a hand-differentiated network, for the models'
/// tests: `value(params)` is the function, `grads` its gradient by the backward pass.
#[cfg(test)]
pub(super) fn assert_central_differences(
    params: &[Vec<f32>],
    grads: &[Vec<f32>],
    value: impl Fn(&[Vec<f32>]) -> f64,
) {
    let mut checked = 0;
    for (t, tensor_grads) in grads.iter().enumerate() {
        for (k, &g) in tensor_grads.iter().enumerate() {
            let at = |delta: f32| {
                let mut moved = params.to_vec();
                moved[t][k] += delta;
                value(&moved)
            };
            let g = g as f64;
            // a ReLU whose input sits within ±h of its kink bends the quotient of one step
            // size; a smaller step leaves it (f32: the smaller the step, the larger the
            // rounding in the quotient, hence the tolerance)
            let quotients: Vec<f64> = [1e-3f32, 2e-4]
                .iter()
                .map(|&h| (at(h) - at(-h)) / (2.0 * h as f64))
                .collect();
            assert!(
                quotients
                    .iter()
                    .any(|fd| (fd - g).abs() <= 3e-3 + 2e-2 * fd.abs().max(g.abs())),
                "tensor {t} entry {k}: backward {g}, central differences {quotients:?}"
            );
            checked += 1;
        }
    }
    assert_eq!(checked, params.iter().map(Vec::len).sum::<usize>());
}

/// `b` pairs of `s` steps, obs width 2, action width 1, with labels `labels`: the models'
/// test pairs.
#[cfg(test)]
pub(super) fn test_pairs(s: usize, labels: &[f32], phase: f32) -> PreferenceBatch {
    let b = labels.len();
    let seg = |d: usize, k: f32| {
        ndarray::Array3::from_shape_fn((b, s, d), |(i, t, j)| {
            (((i * s + t) * d + j) as f32 * 0.61 + k + phase).sin()
        })
    };
    PreferenceBatch {
        obs_1: seg(2, 0.0),
        action_1: seg(1, 1.0),
        obs_2: seg(2, 2.0),
        action_2: seg(1, 3.0),
        label: ndarray::Array1::from(labels.to_vec()),
        discount: 0.99,
    }
}

/// That `forward(rows, segments, steps)`'s reward at a step reads only that step and the steps
/// before it in its segment (what the TD step's one pass per segment relies on): a change to
/// step 3 of segment 2 moves its rewards from step 3 on and nothing else.
#[cfg(test)]
pub(super) fn assert_causal(forward: impl Fn(&[f32], usize, usize) -> Vec<f32>) {
    let (segs, steps, w) = (2, 6, 3);
    let x: Vec<f32> = (0..segs * steps * w)
        .map(|k| (k as f32 * 0.29).sin())
        .collect();
    let r = forward(&x, segs, steps);
    let mut y = x.clone();
    for j in 0..w {
        y[(steps + 3) * w + j] += 0.5;
    }
    let r2 = forward(&y, segs, steps);
    for k in 0..segs * steps {
        let later = k >= steps + 3;
        assert_eq!(r[k] != r2[k], later, "row {k}: {} vs {}", r[k], r2[k]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn dropout_drops_the_rate_of_units_and_scales_the_rest_by_the_keep_probability() {
        let mut rng = Rng::seed_from_u64(9);
        let mask = dropout_mask(20_000, 0.25, &mut rng);
        let dropped = mask.iter().filter(|&&m| m == 0.0).count() as f64 / 20_000.0;
        // the dropped share's standard deviation is √(0.25·0.75/20 000) ≈ 0.003: 5 of them
        assert!((dropped - 0.25).abs() < 0.015, "dropped {dropped}");
        assert!(mask.iter().all(|&m| m == 0.0 || m == 1.0 / 0.75));
        assert!(dropout_mask(100, 0.0, &mut rng).iter().all(|&m| m == 1.0));
    }

    #[test]
    fn lecun_normal_has_variance_one_over_fan_in_and_stays_within_two_of_its_std() {
        let mut rng = Rng::seed_from_u64(3);
        for fan_in in [1usize, 16] {
            let w = lecun_normal(fan_in, 40_000, &mut rng);
            let n = w.len() as f64;
            let mean = w.iter().map(|&x| x as f64).sum::<f64>() / n;
            let var = w.iter().map(|&x| (x as f64 - mean).powi(2)).sum::<f64>() / n;
            let want = 1.0 / fan_in as f64;
            // the sample variance's relative standard error is about √(2/n) ≈ 0.007 here
            assert!(
                (var / want - 1.0).abs() < 0.03,
                "fan_in {fan_in}: variance {var}"
            );
            assert!(
                mean.abs() < 0.02 * want.sqrt(),
                "fan_in {fan_in}: mean {mean}"
            );
            // truncated at ±2 of the underlying normal's std, √(1/fan_in)/0.8796
            let bound = 2.0 * want.sqrt() / 0.879_625_661_034_239_8;
            let max = w.iter().fold(0f64, |m, &x| m.max((x as f64).abs()));
            assert!(
                max <= bound * (1.0 + 1e-6) && max > 0.97 * bound,
                "max |w| {max}"
            );
        }
    }

    #[test]
    fn tensor_adam_takes_bias_corrected_steps_with_decoupled_weight_decay() {
        // the formula in f64, lr 0.1, wd 0.01, written out in Python (after `import math`):
        //   p, m, v = [1.0, -2.0, 0.5], [0.0] * 3, [0.0] * 3
        //   for t, g in enumerate([[0.5, -0.2, 1e-8], [-0.3, 0.4, 1e-8]], 1):
        //       for k in range(3):
        //           m[k] = 0.9 * m[k] + 0.1 * g[k]; v[k] = 0.999 * v[k] + 0.001 * g[k] ** 2
        //           mh, vh = m[k] / (1 - 0.9 ** t), v[k] / (1 - 0.999 ** t)
        //           p[k] -= 0.1 * (mh / (math.sqrt(vh) + 1e-8) + 0.01 * p[k])
        //       print(p)
        // Step 1 by hand: m̂ = g, v̂ = g², so 1 − 0.1·(g/(|g| + ε) + 0.01) = 0.899 for p = 1,
        // g = 0.5, and 0.5 − 0.1·(½ + 0.005) = 0.4495 for p = 0.5, g = 1e-8, where ε is half
        // the denominator
        let mut params = vec![vec![1.0f32, -2.0], vec![0.5]];
        let mut adam = TensorAdam::new(&params);
        let steps = [
            (
                vec![vec![0.5f32, -0.2], vec![1e-8]],
                [0.899, -1.898_000_005, 0.4495],
            ),
            (
                vec![vec![-0.3f32, 0.4], vec![1e-8]],
                [0.878_951_198_9, -1.932_712_356_5, 0.399_050_5],
            ),
        ];
        for (grads, want) in steps {
            adam.update(&mut params, &grads, 0.1, 0.01);
            let got = [params[0][0], params[0][1], params[1][0]];
            for (g, w) in got.iter().zip(want) {
                assert!((*g as f64 - w).abs() < 1e-6, "{got:?} against {want:?}");
            }
        }
        assert_eq!(adam.steps(), 2);
    }

    #[test]
    fn bradley_terry_is_the_mean_bce_of_the_scaled_segment_sums_and_its_slope() {
        let (s, labels) = (4, [1.0f32, 0.0, 0.5]);
        let pairs = test_pairs(s, &labels, 0.0);
        let r: Vec<f32> = (0..2 * labels.len() * s)
            .map(|k| (k as f32 * 0.73).cos() * 0.8)
            .collect();
        for scale in [1.0f32, 0.25] {
            // −(y·ln σ(z) + (1 − y)·ln(1 − σ(z))), z = scale·(Σ seg 2 − Σ seg 1), in f64
            let loss_of = |r: &[f32]| -> f64 {
                let sum = |seg: usize| {
                    r[seg * s..(seg + 1) * s]
                        .iter()
                        .map(|&v| v as f64)
                        .sum::<f64>()
                };
                let b = labels.len();
                let bce = |q: usize| {
                    let z = scale as f64 * (sum(b + q) - sum(q));
                    let p = 1.0 / (1.0 + (-z).exp());
                    let y = labels[q] as f64;
                    -(y * p.ln() + (1.0 - y) * (1.0 - p).ln())
                };
                (0..b).map(bce).sum::<f64>() / b as f64
            };
            let (loss, dr) = bradley_terry(&r, &pairs, s, scale);
            assert!((loss - loss_of(&r)).abs() < 1e-5, "scale {scale}: {loss}");
            for k in 0..r.len() {
                let at = |d: f32| {
                    let mut moved = r.clone();
                    moved[k] += d;
                    loss_of(&moved)
                };
                let fd = (at(1e-3) - at(-1e-3)) / 2e-3;
                assert!(
                    (fd - dr[k] as f64).abs() < 1e-4,
                    "scale {scale}, row {k}: {} vs {fd}",
                    dr[k]
                );
            }
        }
    }

    #[test]
    fn relu_keeps_positives_zeroes_negatives_and_passes_nan_on() {
        assert_eq!((relu(2.5), relu(-1.5), relu(0.0)), (2.5, 0.0, 0.0));
        assert!(relu(f32::NAN).is_nan());
    }
}
