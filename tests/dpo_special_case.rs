//! The DPO special case (appendix "Connections to DPO"): in a one-step contextual bandit with
//! segment length 1 and the same context in both segments of a pair, the IPL preference loss
//! equals the DPO loss.
//!
//! In a bandit there is no next state (discount 0), so the implicit reward is `r = Q`. With the
//! Q-function of the policy `π` under reference `μ`, `Q(s, a) = β·log(π(a|s)/μ(a|s)) + c(s)` (the
//! per-context offset `c(s)` plays the partition function's role), the library's Bradley-Terry
//! loss on `Q` must equal `−mean log σ(β·(log π/μ(a_w) − log π/μ(a_l)))` computed independently
//! in f64 — for hard labels, and in its soft-label form for ties. The test also checks that the
//! equality needs the shared context: when the two segments of a pair come from different
//! contexts with different offsets, `c(s)` no longer cancels and the two losses differ.

use ipl::core::nn::dfdx::prelude::*;
use ipl::core::nn::{t2, Cpu, GradTape};
use ipl::core::{BradleyTerry, Layout, PreferenceModel};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const CONTEXTS: usize = 5;
const ACTIONS: usize = 4;
const PAIRS: usize = 40;
const BETA: f64 = 0.7;

/// One comparison: segment 1 is `(s1, a1)`, segment 2 is `(s2, a2)`, `y = P(segment 2 preferred)`.
#[derive(Clone, Copy)]
struct Pair {
    s1: usize,
    a1: usize,
    s2: usize,
    a2: usize,
    y: f64,
}

/// Log-probabilities of a random softmax table `[CONTEXTS, ACTIONS]`.
fn log_softmax_table(rng: &mut ChaCha8Rng) -> Vec<f64> {
    let mut t = Vec::with_capacity(CONTEXTS * ACTIONS);
    for _ in 0..CONTEXTS {
        let logits: Vec<f64> = (0..ACTIONS).map(|_| rng.gen_range(-2.0..2.0)).collect();
        let lse = logits.iter().map(|l| l.exp()).sum::<f64>().ln();
        t.extend(logits.iter().map(|l| l - lse));
    }
    t
}

fn log_sigmoid(x: f64) -> f64 {
    -(x.max(0.0) - x + (-x.abs()).exp().ln_1p())
}

/// The IPL preference loss through the library: Bradley-Terry on the rewards `r = Q` of the two
/// segments' single steps (layout `steps = 1`, no replay). Returns the loss and the per-pair
/// logits `r(seg2) − r(seg1)`.
fn ipl_loss(q: &[f64], pairs: &[Pair]) -> ipl::core::Result<(f64, Vec<f64>)> {
    let dev = Cpu::default();
    let b = pairs.len();
    let layout = Layout::pairs(b, 1, 0);
    let rewards: Vec<f32> = pairs
        .iter()
        .map(|p| q[p.s1 * ACTIONS + p.a1])
        .chain(pairs.iter().map(|p| q[p.s2 * ACTIONS + p.a2]))
        .map(|v| v as f32)
        .collect();
    let labels: Vec<f32> = pairs.iter().map(|p| p.y as f32).collect();
    let r = t2(&dev, rewards, 1, 2 * b)?.retaped::<GradTape>();
    let (loss, logits) = BradleyTerry.loss(r, &layout, &labels)?;
    Ok((
        loss.array() as f64,
        logits.iter().map(|l| *l as f64).collect(),
    ))
}

/// The DPO loss in f64: `x = β·(log π/μ(a_2|s_2) − log π/μ(a_1|s_1))`; `−log σ(x)` when segment
/// 2 wins, `−log σ(−x)` when segment 1 wins, `−[y log σ(x) + (1 − y) log σ(−x)]` for ties.
fn dpo_loss(log_pi: &[f64], log_mu: &[f64], pairs: &[Pair]) -> f64 {
    let ratio = |s: usize, a: usize| log_pi[s * ACTIONS + a] - log_mu[s * ACTIONS + a];
    let total: f64 = pairs
        .iter()
        .map(|p| {
            let x = BETA * (ratio(p.s2, p.a2) - ratio(p.s1, p.a1));
            if p.y == 1.0 {
                -log_sigmoid(x)
            } else if p.y == 0.0 {
                -log_sigmoid(-x)
            } else {
                -(p.y * log_sigmoid(x) + (1.0 - p.y) * log_sigmoid(-x))
            }
        })
        .sum();
    total / pairs.len() as f64
}

#[test]
fn ipl_preference_loss_on_a_bandit_with_shared_contexts_is_the_dpo_loss(
) -> Result<(), Box<dyn std::error::Error>> {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let log_mu = log_softmax_table(&mut rng);
    let log_pi = log_softmax_table(&mut rng);
    // Offsets far from zero and different per context: they must cancel within a pair.
    let offset: Vec<f64> = (0..CONTEXTS).map(|_| rng.gen_range(-5.0..5.0)).collect();
    let q: Vec<f64> = (0..CONTEXTS * ACTIONS)
        .map(|i| BETA * (log_pi[i] - log_mu[i]) + offset[i / ACTIONS])
        .collect();

    let shared: Vec<Pair> = (0..PAIRS)
        .map(|i| {
            let s = rng.gen_range(0..CONTEXTS);
            let a1 = rng.gen_range(0..ACTIONS);
            let a2 = (a1 + rng.gen_range(1..ACTIONS)) % ACTIONS;
            // Every 8th pair is a tie (soft label 0.5), the rest hard 0/1 labels.
            let y = if i % 8 == 7 {
                0.5
            } else if rng.gen_bool(0.5) {
                1.0
            } else {
                0.0
            };
            Pair {
                s1: s,
                a1,
                s2: s,
                a2,
                y,
            }
        })
        .collect();
    let ties = shared.iter().filter(|p| p.y == 0.5).count();
    let wins2 = shared.iter().filter(|p| p.y == 1.0).count();

    let (ipl, logits) = ipl_loss(&q, &shared)?;
    let dpo = dpo_loss(&log_pi, &log_mu, &shared);
    let diff = (ipl - dpo).abs();
    // Pair by pair, the IPL logit is DPO's β-scaled log-ratio difference.
    let logit_err = shared
        .iter()
        .zip(&logits)
        .map(|(p, l)| {
            let ratio = |s: usize, a: usize| log_pi[s * ACTIONS + a] - log_mu[s * ACTIONS + a];
            (l - BETA * (ratio(p.s2, p.a2) - ratio(p.s1, p.a1))).abs()
        })
        .fold(0.0, f64::max);
    println!(
        "shared contexts ({PAIRS} pairs: {wins2} y=1, {} y=0, {ties} ties): IPL {ipl:.7} vs DPO \
         {dpo:.7}, |diff| = {diff:.3e}; max logit error {logit_err:.3e}",
        PAIRS - wins2 - ties
    );
    assert!(
        diff < 1e-5,
        "IPL loss {ipl} ≠ DPO loss {dpo} (|diff| = {diff:e}) with shared contexts"
    );

    assert!(
        logit_err < 1e-5,
        "IPL logits differ from DPO's β·Δlog(π/μ) by up to {logit_err:e}"
    );

    // Different contexts in the two segments, with different offsets: the partition function
    // (here c(s)) no longer cancels, so the IPL loss is not the DPO loss any more.
    let crossed: Vec<Pair> = shared
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let mut s2 = (p.s1 + 1 + i % (CONTEXTS - 1)) % CONTEXTS;
            if (offset[s2] - offset[p.s1]).abs() < 0.5 {
                s2 = (s2 + 1) % CONTEXTS;
            }
            Pair { s2, ..*p }
        })
        .collect();
    assert!(
        crossed.iter().all(|p| p.s1 != p.s2),
        "setup: every crossed pair must use two contexts"
    );
    let (ipl_x, _) = ipl_loss(&q, &crossed)?;
    let dpo_x = dpo_loss(&log_pi, &log_mu, &crossed);
    let diff_x = (ipl_x - dpo_x).abs();
    println!("different contexts: IPL {ipl_x:.7} vs DPO {dpo_x:.7}, |diff| = {diff_x:.3e}");
    assert!(
        diff_x > 1e-3,
        "IPL loss {ipl_x} still equals the DPO loss {dpo_x} (|diff| = {diff_x:e}) across contexts \
         with offsets {offset:?}: the shared-context condition would not matter"
    );
    Ok(())
}
