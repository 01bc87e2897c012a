//! The paper's convergence claim in the tabular case (Theorem 1 and the L2 proposition of the
//! appendix "Proofs"): on a small random MDP with scripted preferences, tabular IPL — a Q table fit
//! through the library's Bradley-Terry loss and L2 regulariser on the implicit rewards
//! `r = Q − γ·P·V_targ`, with exact policy improvement `V_targ(s) = max_a Q(s, a)` — converges to
//! the optimal policy (and Q-function) of `r* = argmin_r BT-loss(r) + λ·mean_{S×A} r²`.
//!
//! `r*` is found independently, in plain f64 Rust with no library code, by Newton's method on the
//! L2-regularised logistic regression (strictly convex because the whole state-action table is
//! regularised, as the proposition requires), and `Q*_{r*}` / `π*` by value iteration on it. The
//! library path is run in f32 with plain gradient steps on the table, so it checks the preference
//! loss's sign convention, the column layout, the regulariser's averaging and the gradients
//! together: a wrong sign flips the learned policy (the test shows that the flipped-label optimum
//! has a different greedy policy), a wrong layout or averaging moves the fixed point off `r*`.

use ipl::core::nn::dfdx::prelude::*;
use ipl::core::nn::{backend_err, t2, Cpu, GradTape, T2};
use ipl::core::{BradleyTerry, Layout, PreferenceModel, Regularizer, L2};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const S: usize = 6;
const A: usize = 3;
const SA: usize = S * A;
const GAMMA: f64 = 0.9;
const PAIRS: usize = 120;
const K: usize = 4;
const LAMBDA: f64 = 0.5;

/// The random MDP and the scripted preference data.
struct Problem {
    /// `P(s' | s, a)` at `[(s·A + a)·S + s']`.
    p: Vec<f64>,
    /// Segment steps as state-action indices `s·A + a`: `seg[which][pair·K + step]`.
    seg: [Vec<usize>; 2],
    /// Soft labels `y = P(segment 2 preferred) = σ(Σ r_E(seg2) − Σ r_E(seg1))`.
    labels: Vec<f64>,
}

fn sigmoid(z: f64) -> f64 {
    if z >= 0.0 {
        1.0 / (1.0 + (-z).exp())
    } else {
        let e = z.exp();
        e / (1.0 + e)
    }
}

fn softplus(z: f64) -> f64 {
    z.max(0.0) + (-z.abs()).exp().ln_1p()
}

fn problem(seed: u64) -> Problem {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut p = vec![0f64; SA * S];
    for sa in 0..SA {
        let row: Vec<f64> = (0..S).map(|_| rng.gen::<f64>().powi(3)).collect();
        let z: f64 = row.iter().sum();
        for (j, v) in row.iter().enumerate() {
            p[sa * S + j] = v / z;
        }
    }
    let r_true: Vec<f64> = (0..SA).map(|_| rng.gen_range(-1.0..1.0)).collect();
    let mut seg = [Vec::with_capacity(PAIRS * K), Vec::with_capacity(PAIRS * K)];
    let mut labels = Vec::with_capacity(PAIRS);
    for _ in 0..PAIRS {
        let mut ret = [0f64; 2];
        for (which, steps) in seg.iter_mut().enumerate() {
            let mut s = rng.gen_range(0..S);
            for _ in 0..K {
                let a = rng.gen_range(0..A);
                let sa = s * A + a;
                steps.push(sa);
                ret[which] += r_true[sa];
                // Sample s' ~ P(· | s, a).
                let u: f64 = rng.gen();
                let mut acc = 0.0;
                let mut next = S - 1;
                for j in 0..S {
                    acc += p[sa * S + j];
                    if u < acc {
                        next = j;
                        break;
                    }
                }
                s = next;
            }
        }
        labels.push(sigmoid(ret[1] - ret[0]));
    }
    Problem { p, seg, labels }
}

/// Reference objective `mean_i BCE(x_i·r, y_i) + λ·mean_{S×A} r²` with its gradient and Hessian.
fn objective(pr: &Problem, labels: &[f64], r: &[f64]) -> (f64, Vec<f64>, Vec<f64>) {
    let mut f = 0.0;
    let mut g = vec![0f64; SA];
    let mut h = vec![0f64; SA * SA];
    for (i, y) in labels.iter().enumerate() {
        let mut x = [0f64; SA];
        for t in 0..K {
            x[pr.seg[1][i * K + t]] += 1.0;
            x[pr.seg[0][i * K + t]] -= 1.0;
        }
        let z: f64 = x.iter().zip(r).map(|(x, r)| x * r).sum();
        let sz = sigmoid(z);
        f += (softplus(z) - y * z) / PAIRS as f64;
        for a in 0..SA {
            g[a] += (sz - y) * x[a] / PAIRS as f64;
            for b in 0..SA {
                h[a * SA + b] += sz * (1.0 - sz) * x[a] * x[b] / PAIRS as f64;
            }
        }
    }
    for a in 0..SA {
        f += LAMBDA * r[a] * r[a] / SA as f64;
        g[a] += 2.0 * LAMBDA * r[a] / SA as f64;
        h[a * SA + a] += 2.0 * LAMBDA / SA as f64;
    }
    (f, g, h)
}

/// Solves `H·x = b` for a symmetric positive definite `H` (Cholesky).
fn cholesky_solve(h: &[f64], b: &[f64]) -> Vec<f64> {
    let n = b.len();
    let mut l = vec![0f64; n * n];
    for i in 0..n {
        for j in 0..=i {
            let s: f64 = h[i * n + j] - (0..j).map(|k| l[i * n + k] * l[j * n + k]).sum::<f64>();
            l[i * n + j] = if i == j { s.sqrt() } else { s / l[j * n + j] };
        }
    }
    let mut y = vec![0f64; n];
    for i in 0..n {
        y[i] = (b[i] - (0..i).map(|k| l[i * n + k] * y[k]).sum::<f64>()) / l[i * n + i];
    }
    let mut x = vec![0f64; n];
    for i in (0..n).rev() {
        x[i] = (y[i] - (i + 1..n).map(|k| l[k * n + i] * x[k]).sum::<f64>()) / l[i * n + i];
    }
    x
}

/// `r* = argmin` of the reference objective by Newton's method; returns `r*` and `‖∇‖_∞` there.
fn fit_reward(pr: &Problem, labels: &[f64]) -> (Vec<f64>, f64) {
    let mut r = vec![0f64; SA];
    for _ in 0..50 {
        let (_, g, h) = objective(pr, labels, &r);
        let d = cholesky_solve(&h, &g);
        for (r, d) in r.iter_mut().zip(&d) {
            *r -= d;
        }
        if g.iter().all(|g| g.abs() < 1e-14) {
            break;
        }
    }
    let (_, g, _) = objective(pr, labels, &r);
    (r, g.iter().fold(0.0, |m, g| m.max(g.abs())))
}

/// `γ·Σ_{s'} P(s'|s,a)·V(s')` for every `(s, a)`, with `V(s) = max_a Q(s, a)`.
fn discounted_next_value(pr: &Problem, q: &[f64]) -> Vec<f64> {
    let v: Vec<f64> = (0..S)
        .map(|s| {
            q[s * A..(s + 1) * A]
                .iter()
                .copied()
                .fold(f64::NEG_INFINITY, f64::max)
        })
        .collect();
    (0..SA)
        .map(|sa| GAMMA * (0..S).map(|j| pr.p[sa * S + j] * v[j]).sum::<f64>())
        .collect()
}

/// `Q*_r` by value iteration.
fn value_iteration(pr: &Problem, r: &[f64]) -> Vec<f64> {
    let mut q = vec![0f64; SA];
    for _ in 0..2000 {
        let gv = discounted_next_value(pr, &q);
        q = r.iter().zip(&gv).map(|(r, g)| r + g).collect();
    }
    q
}

fn greedy(q: &[f64]) -> Vec<usize> {
    (0..S)
        .map(|s| {
            (0..A)
                .max_by(|a, b| q[s * A + a].total_cmp(&q[s * A + b]))
                .unwrap_or(0)
        })
        .collect()
}

/// Smallest gap between the best and the second-best action value over states.
fn action_gap(q: &[f64]) -> f64 {
    (0..S)
        .map(|s| {
            let mut row: Vec<f64> = q[s * A..(s + 1) * A].to_vec();
            row.sort_by(|a, b| b.total_cmp(a));
            row[0] - row[1]
        })
        .fold(f64::INFINITY, f64::min)
}

fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).fold(0.0, |m, (a, b)| m.max((a - b).abs()))
}

/// The library side of one IPL critic step: the reward matrix `[1, N]` is laid out as the
/// learner lays it out — segment 1 of every pair, segment 2 of every pair, then the whole
/// state-action table as the "replay" part — so that Bradley-Terry sees the segment steps and
/// `L2 { replay_weight: Some(1.0) }` averages `r²` over the table only.
struct Library {
    dev: Cpu,
    /// Constant 0/1 selection `[S·A, N]`: `Q·sel` gathers the columns' `Q(s, a)`.
    sel: T2,
    /// The state-action index of each column.
    col_sa: Vec<usize>,
    layout: Layout,
    labels: Vec<f32>,
}

impl Library {
    fn new(pr: &Problem) -> ipl::core::Result<Self> {
        let dev = Cpu::default();
        let layout = Layout::pairs(PAIRS, K, SA);
        let col_sa: Vec<usize> = pr.seg[0]
            .iter()
            .chain(&pr.seg[1])
            .copied()
            .chain(0..SA)
            .collect();
        let n = col_sa.len();
        let mut sel = vec![0f32; SA * n];
        for (j, sa) in col_sa.iter().enumerate() {
            sel[sa * n + j] = 1.0;
        }
        let sel = t2(&dev, sel, SA, n)?;
        let labels = pr.labels.iter().map(|y| *y as f32).collect();
        Ok(Library {
            dev,
            sel,
            col_sa,
            layout,
            labels,
        })
    }

    /// Loss `BT(r) + λ·ψ(r)` with `r = Q − γ·P·V_targ` (`gv` per state-action, held constant)
    /// and its gradient with respect to the Q table, by back-propagation through the library.
    fn loss_and_grad(&self, q: &[f32], gv: &[f32]) -> ipl::core::Result<(f32, Vec<f32>)> {
        let n = self.col_sa.len();
        let q0 = t2(&self.dev, q.to_vec(), 1, SA)?;
        let gv_cols = t2(
            &self.dev,
            self.col_sa.iter().map(|sa| gv[*sa]).collect(),
            1,
            n,
        )?;
        let r = q0
            .retaped::<GradTape>()
            .try_matmul(self.sel.clone())
            .and_then(|qc| qc.try_sub(gv_cols))
            .map_err(backend_err)?;
        let (pref, _) = BradleyTerry.loss(r.with_empty_tape(), &self.layout, &self.labels)?;
        let reg = L2 {
            replay_weight: Some(1.0),
        }
        .penalty(r, &self.layout)?;
        let loss = reg
            .try_mul(LAMBDA as f32)
            .and_then(|reg| pref.try_add(reg))
            .map_err(backend_err)?;
        let value = loss.array();
        let grads = loss.try_backward().map_err(backend_err)?;
        Ok((value, grads.get(&q0).as_vec()))
    }
}

#[test]
fn tabular_ipl_converges_to_the_optimal_policy_of_the_regularised_reward(
) -> Result<(), Box<dyn std::error::Error>> {
    let pr = problem(7);

    // Independent reference: r*, Q*_{r*}, π*.
    let (r_star, grad_star) = fit_reward(&pr, &pr.labels);
    assert!(
        grad_star < 1e-12,
        "Newton did not converge: ‖∇‖∞ = {grad_star:e}"
    );
    let q_star = value_iteration(&pr, &r_star);
    let pi_star = greedy(&q_star);
    let gap = action_gap(&q_star);
    // The greedy comparison is only meaningful if no state is (nearly) tied under Q*_{r*}.
    assert!(
        gap > 1e-2,
        "reference Q*_{{r*}} has a near tie: action gap {gap:e}"
    );

    // Sensitivity: the optimum for flipped labels (a sign error in the loss) picks other actions.
    let flipped: Vec<f64> = pr.labels.iter().map(|y| 1.0 - y).collect();
    let (r_flip, _) = fit_reward(&pr, &flipped);
    let pi_flip = greedy(&value_iteration(&pr, &r_flip));
    let differing = pi_star.iter().zip(&pi_flip).filter(|(a, b)| a != b).count();
    assert!(
        differing > 0,
        "the flipped-label reward has the same greedy policy {pi_flip:?} as r* {pi_star:?}: \
         the test could not tell a sign error"
    );

    // Tabular IPL through the library: exact policy improvement (V_targ = max_a Q, no
    // gradient), then one gradient step on Q per improvement step.
    // The error contracts by about 1 − STEP·(2λ/|S×A|)·(1 − γ) ≈ 0.989 per iteration (measured:
    // max |r − r*| < 1e-3 after ~500 iterations, at the f32 floor ~1e-6 after ~1250).
    const ITERS: usize = 2000;
    const STEP: f32 = 2.0;
    const R_TOL: f64 = 1e-3;
    let lib = Library::new(&pr)?;
    let mut q = vec![0f32; SA];
    let mut first_policy_match = None;
    let mut last_loss = f32::NAN;
    let mut first_within_tol = None;
    for it in 0..ITERS {
        let q64: Vec<f64> = q.iter().map(|v| *v as f64).collect();
        let gv64 = discounted_next_value(&pr, &q64);
        let r64: Vec<f64> = q64.iter().zip(&gv64).map(|(q, g)| q - g).collect();
        if first_within_tol.is_none() && max_abs_diff(&r64, &r_star) < R_TOL {
            first_within_tol = Some(it);
        }
        let gv: Vec<f32> = gv64.iter().map(|v| *v as f32).collect();
        let (loss, grad) = lib.loss_and_grad(&q, &gv)?;
        last_loss = loss;
        for (q, g) in q.iter_mut().zip(&grad) {
            *q -= STEP * g;
        }
        if first_policy_match.is_none() && greedy(&q64) == pi_star {
            first_policy_match = Some(it);
        }
    }

    let q_ipl: Vec<f64> = q.iter().map(|v| *v as f64).collect();
    let r_ipl: Vec<f64> = q_ipl
        .iter()
        .zip(discounted_next_value(&pr, &q_ipl))
        .map(|(q, gv)| q - gv)
        .collect();
    let (f_star, _, _) = objective(&pr, &pr.labels, &r_star);
    let r_err = max_abs_diff(&r_ipl, &r_star);
    let q_err = max_abs_diff(&q_ipl, &q_star);
    let pi_ipl = greedy(&q_ipl);
    println!(
        "tabular IPL: {ITERS} iterations (step {STEP}, λ {LAMBDA}); greedy policy first equal to π* \
         at iteration {first_policy_match:?}, max |r − r*| first < {R_TOL:e} at iteration \
         {first_within_tol:?}; final max |r − r*| = {r_err:.3e}, max |Q − Q*| = \
         {q_err:.3e}, loss {last_loss:.7} vs reference objective {f_star:.7}; action gap {gap:.3e}; \
         flipped labels change {differing}/{S} greedy actions"
    );

    assert_eq!(
        pi_ipl, pi_star,
        "greedy policy of the IPL Q table {pi_ipl:?} differs from π* {pi_star:?} (Q = {q_ipl:?}, \
         Q* = {q_star:?})"
    );
    // f32 arithmetic: the gradient at the fixed point is zero to ~1e-7, and the flattest
    // direction (a constant shift, invisible to Bradley-Terry) has curvature 2λ/|S×A| = 1/18, so
    // r is pinned to ~1e-5 (measured ~1e-6); Q = (I − γP^π)⁻¹ r amplifies that by up to
    // 1/(1 − γ) = 10. The bounds leave a 1000× margin over the measured errors.
    assert!(
        r_err < R_TOL,
        "implicit reward off r* by {r_err:e} (r = {r_ipl:?}, r* = {r_star:?})"
    );
    assert!(
        q_err < 1e-2,
        "Q off Q*_{{r*}} by {q_err:e} (Q = {q_ipl:?}, Q* = {q_star:?})"
    );
    assert!(
        ((last_loss as f64) - f_star).abs() < 1e-5,
        "library loss {last_loss} at convergence differs from the reference minimum {f_star}"
    );
    Ok(())
}
