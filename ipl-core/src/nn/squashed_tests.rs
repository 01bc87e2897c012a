//! The squashed SAC actor: its reparameterised loss against the formula written out from the
//! no-gradient forward pass, its gradient into every actor and critic parameter against central
//! differences, sampling, the saturated tail of `log π`, and shape errors. (Values and gradients
//! against numpy's float64: `tests/loss_fixtures.rs`.)

use super::tests::{assert_central_differences, fill, rng};
use super::*;
use dfdx::prelude::*;
use rand::SeedableRng;

/// `obs_dim` 3, hidden [5], `a_dim` 2, `B` 4, a twin critic, parameters set by [`fill`], `ε` over
/// about ±1.3; the last state is far out, with `σ ≈ 4.8` in its first dimension, where a draw
/// of −2.2 saturates `tanh` (`u ≈ −9.9`).
struct Case {
    dev: Cpu,
    actor: SquashedActor,
    critic: Mlp,
    obs: Vec<f32>,
    eps: Vec<f32>,
    coeffs: [f32; 4],
}

fn case() -> Case {
    let dev = Cpu::default();
    let mut r = rng();
    let (obs_dim, a_dim, b) = (3, 2, 4);
    let mut actor = SquashedActor::new(&dev, obs_dim, &[5], a_dim, &mut r).unwrap();
    let mut critic = Mlp::new(
        &dev,
        2,
        &[obs_dim + a_dim, 6, 1],
        OutputActivation::Identity,
        &mut r,
    )
    .unwrap();
    fill(&mut actor.net, 1);
    fill(&mut critic, 5);
    let mut obs: Vec<f32> = (0..b * obs_dim).map(|i| (i as f32 * 0.29).cos()).collect();
    obs[9..].iter_mut().for_each(|v| *v *= 12.0);
    let mut eps: Vec<f32> = (0..b * a_dim)
        .map(|i| (i as f32 * 0.71).sin() * 1.3)
        .collect();
    eps[6] = -2.2;
    Case {
        dev,
        actor,
        critic,
        obs,
        eps,
        coeffs: [0.1, 0.4, 0.3, 0.2],
    }
}

/// `u = μ + σ ε` of the case, from the no-gradient heads.
fn pre_squash(c: &Case) -> Vec<f32> {
    let (mu, log_std) = c.actor.heads(&c.dev, &c.obs, 4).unwrap();
    (0..mu.len())
        .map(|k| mu[k] + log_std[k].exp() * c.eps[k])
        .collect()
}

/// `Σ c_i [α log π(ã_i) − R_e Q_e(s_i, ã_i)]` written out from the heads: `log π` as the
/// Gaussian density of `u` minus `Σ log(1 − tanh² u)` (f64, with `tanh` evaluated directly).
fn loss_by_hand(c: &Case, alpha: f32, min: bool) -> (f64, Vec<f64>) {
    let (obs_dim, a_dim, b) = (3, 2, 4);
    let (_, log_std) = c.actor.heads(&c.dev, &c.obs, b).unwrap();
    let u = pre_squash(c);
    let log_pi: Vec<f64> = (0..b)
        .map(|i| {
            (0..a_dim)
                .map(|j| {
                    let k = i * a_dim + j;
                    let (e, ls, u) = (c.eps[k] as f64, log_std[k] as f64, u[k] as f64);
                    let log_sech_sq = -2.0 * u.cosh().ln();
                    -0.5 * e * e - ls - 0.5 * (2.0 * std::f64::consts::PI).ln() - log_sech_sq
                })
                .sum()
        })
        .collect();
    let mut sa = Vec::new();
    for i in 0..b {
        sa.extend_from_slice(&c.obs[i * obs_dim..(i + 1) * obs_dim]);
        sa.extend(u[i * a_dim..(i + 1) * a_dim].iter().map(|v| v.tanh()));
    }
    let q = c
        .critic
        .forward(c.critic.shared_input(&c.dev, &sa, b).unwrap())
        .unwrap()
        .as_vec();
    let loss = (0..b)
        .map(|i| {
            let (q0, q1) = (q[i] as f64, q[b + i] as f64);
            let q_i = if min { q0.min(q1) } else { 0.5 * (q0 + q1) };
            c.coeffs[i] as f64 * (alpha as f64 * log_pi[i] - q_i)
        })
        .sum();
    (loss, log_pi)
}

fn check(min: bool) {
    let c = case();
    let alpha = 0.3f32;
    // one sample saturates tanh in f32, which the naive log(1 − a²) could not survive
    assert!(pre_squash(&c)
        .iter()
        .any(|u| u.abs() > 9.0 && u.tanh().abs() == 1.0));
    let eval = |a: &SquashedActor, cr: &Mlp| {
        a.reparameterized_loss(&c.dev, &c.obs, &c.eps, cr, alpha, min, &c.coeffs)
            .unwrap()
    };
    let (loss, log_prob) = eval(&c.actor, &c.critic);
    let (want, want_log_pi) = loss_by_hand(&c, alpha, min);
    for (got, want) in log_prob.iter().zip(&want_log_pi) {
        assert!(
            (*got as f64 - want).abs() < 1e-5 * (1.0 + want.abs()),
            "log π(ã): {got} vs {want}"
        );
    }
    assert!(
        (loss.array() as f64 - want).abs() < 1e-5 * (1.0 + want.abs()),
        "{} vs {want}",
        loss.array()
    );
    let grads = loss.backward();
    let h = 1e-3f32;
    for (pi, p) in c.actor.net.params().iter().enumerate() {
        let (base, analytic) = (p.as_vec(), grads.get(p).as_vec());
        let what = format!("actor param {pi}");
        assert_central_differences(&what, &base, &analytic, base.len(), h, |v| {
            let mut a2 = c.actor.clone();
            a2.net.params_mut()[pi].copy_from(v);
            eval(&a2, &c.critic).0.array() as f64
        });
    }
    for (pi, p) in c.critic.params().iter().enumerate() {
        let (base, analytic) = (p.as_vec(), grads.get(p).as_vec());
        let what = format!("critic param {pi}");
        assert_central_differences(&what, &base, &analytic, base.len(), h, |v| {
            let mut c2 = c.critic.clone();
            c2.params_mut()[pi].copy_from(v);
            eval(&c.actor, &c2).0.array() as f64
        });
    }
}

#[test]
fn squashed_reparameterized_loss_matches_its_formula_and_finite_differences() {
    check(false);
}

#[test]
fn squashed_reparameterized_loss_with_min_over_critics_matches_its_formula_and_finite_differences()
{
    check(true);
}

#[test]
fn the_taped_loss_splits_the_heads_right_for_every_action_width() {
    // The case above has |A| = 2, where 2·|A| = 2 + |A|; 1 and 3 tell the two apart.
    let dev = Cpu::default();
    for a_dim in [1, 3] {
        let mut actor = SquashedActor::new(&dev, 3, &[4], a_dim, &mut rng()).unwrap();
        let mut critic = Mlp::new(
            &dev,
            2,
            &[3 + a_dim, 5, 1],
            OutputActivation::Identity,
            &mut rng(),
        )
        .unwrap();
        fill(&mut actor.net, 2);
        fill(&mut critic, 3);
        let b = 3;
        let obs: Vec<f32> = (0..b * 3).map(|i| (i as f32 * 0.43).sin()).collect();
        let eps: Vec<f32> = (0..b * a_dim).map(|i| (i as f32 * 0.61).cos()).collect();
        let (_, log_prob) = actor
            .reparameterized_loss(&dev, &obs, &eps, &critic, 0.3, false, &[0.5; 3])
            .unwrap();
        let (mu, log_std) = actor.heads(&dev, &obs, b).unwrap();
        for (i, lp) in log_prob.iter().enumerate() {
            let want: f64 = (0..a_dim)
                .map(|j| {
                    let k = i * a_dim + j;
                    let (e, ls) = (eps[k] as f64, log_std[k] as f64);
                    let u = mu[k] as f64 + ls.exp() * e;
                    -0.5 * e * e - ls - 0.5 * (2.0 * std::f64::consts::PI).ln()
                        + 2.0 * u.cosh().ln()
                })
                .sum();
            assert!(
                (*lp as f64 - want).abs() < 1e-5 * (1.0 + want.abs()),
                "|A| {a_dim}, row {i}: {lp} vs {want}"
            );
        }
    }
}

#[test]
fn samples_lie_in_the_open_box_and_carry_the_density_of_their_pre_squash_values() {
    let c = case();
    let (r1, r2) = (rng(), rng());
    let a = c.actor.sample(&c.dev, &c.obs, 4, &mut r1.clone()).unwrap();
    let (a2, lp) = c
        .actor
        .sample_with_log_prob(&c.dev, &c.obs, 4, &mut r2.clone())
        .unwrap();
    assert_eq!(a, a2, "sample and sample_with_log_prob draw alike");
    assert!(a.iter().all(|v| v.abs() <= 1.0));
    // the same draws as ε give the reparameterised loss's log π
    let eps: Vec<f32> = {
        use rand::Rng as _;
        let mut r = r1;
        (0..8)
            .map(|_| r.sample(rand_distr::StandardNormal))
            .collect()
    };
    let (_, lp_loss) = c
        .actor
        .reparameterized_loss(&c.dev, &c.obs, &eps, &c.critic, 0.3, false, &c.coeffs)
        .unwrap();
    for (x, y) in lp.iter().zip(&lp_loss) {
        assert!((x - y).abs() < 1e-5 * (1.0 + y.abs()), "{x} vs {y}");
    }
    // log_prob of the samples agrees where tanh has not saturated (rows 0–2)
    let inside = c.actor.log_prob(&c.dev, &c.obs[..9], &a[..6], 3).unwrap();
    for (x, y) in inside.iter().zip(&lp) {
        assert!((x - y).abs() < 1e-3 * (1.0 + y.abs()), "{x} vs {y}");
    }
}

#[test]
fn log_std_stays_in_its_bounds_and_the_deterministic_action_is_tanh_of_the_mean() {
    let mut c = case();
    let (mu, _) = c.actor.heads(&c.dev, &c.obs, 4).unwrap();
    let mean = c.actor.mean_action(&c.dev, &c.obs, 4).unwrap();
    assert_eq!(mean, mu.iter().map(|m| m.tanh()).collect::<Vec<_>>());
    // raw log-σ outputs far beyond either side land on the bounds, not past them
    let bias = c.actor.net.params_mut().pop().unwrap();
    bias.copy_from(&[0.0, 0.0, 60.0, -60.0]);
    let (_, log_std) = c.actor.heads(&c.dev, &c.obs, 4).unwrap();
    for row in log_std.chunks(2) {
        assert!((row[0] - LOG_STD_MAX).abs() < 1e-4, "{row:?}");
        assert!((row[1] - LOG_STD_MIN).abs() < 1e-4, "{row:?}");
    }
}

#[test]
fn squashed_actor_counts_its_parameters_and_refuses_bad_inputs() {
    let dev = Cpu::default();
    let actor = SquashedActor::new(&dev, 3, &[5, 4], 2, &mut rng()).unwrap();
    // (3·5 + 5) + (5·4 + 4) + (4·4 + 4): the last layer gives μ and ℓ, no separate log σ
    assert_eq!(actor.num_params(), 20 + 24 + 20);
    assert_eq!(actor.act_dim(), 2);
    let c = case();
    let err = c
        .actor
        .log_prob(&c.dev, &c.obs, &[0.0; 7], 4)
        .unwrap_err()
        .to_string();
    assert!(err.contains("log_prob actions"), "{err}");
    let err = c
        .actor
        .log_prob(&c.dev, &c.obs[..3], &[0.5, 1.0], 1)
        .unwrap_err()
        .to_string();
    assert!(err.contains("outside (−1, 1)"), "{err}");
    let loss = |obs: &[f32], eps: &[f32], critic: &Mlp, coeffs: &[f32]| {
        c.actor
            .reparameterized_loss(&c.dev, obs, eps, critic, 0.3, false, coeffs)
            .map(|_| ())
            .unwrap_err()
            .to_string()
    };
    let k = &c.coeffs[..];
    for err in [
        loss(&c.obs[..9], &c.eps, &c.critic, k),
        loss(&c.obs, &c.eps[..6], &c.critic, k),
        loss(&[], &[], &c.critic, &[]),
    ] {
        assert!(err.contains("reparameterized_loss obs/eps"), "{err}");
    }
    let mut r = rng();
    let wide = Mlp::new(&dev, 2, &[6, 6, 1], OutputActivation::Identity, &mut r).unwrap();
    let two_out = Mlp::new(&dev, 2, &[5, 6, 2], OutputActivation::Identity, &mut r).unwrap();
    for critic in [&wide, &two_out] {
        let err = loss(&c.obs, &c.eps, critic, k);
        assert!(err.contains("reparameterized_loss critic"), "{err}");
    }
}

#[test]
fn each_actor_kind_refuses_the_other_kinds_step_and_checkpoint() {
    let dev = Cpu::default();
    let tanh_mean = Actor::new(ActorKind::TanhMean, &dev, 3, &[4], 2, &mut rng()).unwrap();
    let squashed = Actor::new(ActorKind::Squashed, &dev, 3, &[4], 2, &mut rng()).unwrap();
    assert!(tanh_mean.squashed("SAC").is_err());
    assert!(squashed.squashed("SAC").is_ok());
    let obs = [0.1f32, 0.2, 0.3];
    let err = squashed
        .weighted_nll_dropout(&dev, &obs, &[0.0, 0.0], vec![1.0], 0.0, &mut rng())
        .unwrap_err()
        .to_string();
    assert!(err.contains("tanh_mean"), "{err}");
    // a squashed checkpoint has no actor.mean.* tensors
    let dir = std::env::temp_dir().join(format!("ipl-squashed-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("a.safetensors");
    let mut w = CheckpointWriter::new();
    squashed.save(&mut w);
    w.write(&path).unwrap();
    let r = CheckpointReader::open(&path).unwrap();
    let mut other = tanh_mean.clone();
    let err = other.load(&r).unwrap_err().to_string();
    assert!(err.contains("actor.mean.0"), "{err}");
    let mut same = Actor::new(
        ActorKind::Squashed,
        &dev,
        3,
        &[4],
        2,
        &mut Rng::seed_from_u64(9),
    )
    .unwrap();
    same.load(&r).unwrap();
    assert_eq!(
        same.mean_action(&dev, &obs, 1).unwrap(),
        squashed.mean_action(&dev, &obs, 1).unwrap()
    );
    std::fs::remove_dir_all(&dir).ok();
}
