//! Every loss formula against values computed independently in numpy
//! (`tests/fixtures/make_loss_fixtures.py` → `loss_fixtures.json`).

use ipl::core::losses::{
    awr_weights, bce_with_logits_mean, clip_next_value, expectile_loss, linex_loss,
};
use ipl::core::nn::dfdx::prelude::*;
use ipl::core::nn::{
    gaussian_nll, t1, t2, Cpu, GradTape, Mlp, OutputActivation, Rng, SquashedActor, T2,
};
use ipl::core::{BradleyTerry, Layout, PreferenceModel, Regularizer, L2};
use rand::SeedableRng;
use serde_json::Value;

fn fixtures() -> Value {
    let text = include_str!("fixtures/loss_fixtures.json");
    serde_json::from_str(text).expect("fixture JSON parses")
}

fn vec1(v: &Value) -> Vec<f32> {
    v.as_array()
        .expect("array")
        .iter()
        .map(|x| x.as_f64().expect("number") as f32)
        .collect()
}

fn vec2(v: &Value) -> Vec<Vec<f32>> {
    v.as_array().expect("array").iter().map(vec1).collect()
}

/// A fixture matrix (rows of equal length) as a taped `[rows, cols]` tensor.
fn taped_matrix(dev: &Cpu, v: &Value) -> T2<GradTape> {
    let rows = vec2(v);
    t2(dev, rows.concat(), rows.len(), rows[0].len())
        .unwrap()
        .retaped::<GradTape>()
}

fn num(v: &Value) -> f32 {
    v.as_f64().expect("number") as f32
}

fn weight(v: &Value) -> Option<f32> {
    v.as_f64().map(|w| w as f32)
}

/// f32 against float64: each formula here is a chain of at most ~100 f32 operations on O(1)
/// values (f32 ε ≈ 1.2e-7, so ≲ 6e-6 relative in any summation order the CPU's kernels take);
/// the fixture's own values have the same bits on every CPU (tests/fixtures/fixture_math.py).
fn close(got: f32, want: f32, what: &str) {
    assert!(
        (got - want).abs() <= 1e-5 * (1.0 + want.abs()),
        "{what}: got {got}, numpy {want}"
    );
}

/// [`close`] for each pair of `got` and `want` (as far as the shorter goes).
fn close_all(got: &[f32], want: &[f32], what: &str) {
    for (g, w) in got.iter().zip(want) {
        close(*g, *w, what);
    }
}

/// The layout of fixture case `c`: its D_p part has exactly `c["n_pref"]` columns (one pair
/// of `n_pref / 2` steps), then `c["n_replay"]` replay columns.
fn layout(c: &Value) -> Layout {
    let count = |key: &str| c[key].as_u64().unwrap() as usize;
    let (n_pref, n_replay) = (count("n_pref"), count("n_replay"));
    assert!(n_pref.is_multiple_of(2), "fixture n_pref must be even");
    Layout::pairs(usize::from(n_pref > 0), n_pref / 2, n_replay)
}

#[test]
fn expectile_matches_numpy() {
    let dev = Cpu::default();
    let f = fixtures();
    // case `c`'s loss with the per-element weights `u`
    let check = |c: &Value, u: &[f32], what: &str| {
        let (pred, target) = (vec1(&c["pred"]), vec1(&c["target"]));
        let loss = expectile_loss(
            t1(&dev, pred).retaped::<GradTape>(),
            &target,
            num(&c["tau"]),
            u,
        )
        .unwrap();
        close(loss.array(), num(&c["loss"]), what);
    };
    for c in f["expectile"].as_array().unwrap() {
        let n = vec1(&c["pred"]).len();
        check(c, &vec![1.0 / n as f32; n], "expectile");
    }
    for c in f["expectile_split"].as_array().unwrap() {
        let u = layout(c).mean_weights(weight(&c["replay_weight"]));
        check(c, &u, "expectile_split");
    }
}

#[test]
fn bce_on_soft_labels_matches_numpy() {
    let dev = Cpu::default();
    for c in fixtures()["bce_soft"].as_array().unwrap() {
        let logits = vec2(&c["logits"]);
        let labels = vec1(&c["labels"]);
        let flat: Vec<f32> = logits.concat();
        let y: Vec<f32> = logits.iter().flat_map(|_| labels.iter().copied()).collect();
        let loss = bce_with_logits_mean(t1(&dev, flat).retaped::<GradTape>(), &y, &dev).unwrap();
        close(loss.array(), num(&c["loss"]), "bce_soft");
    }
}

#[test]
fn bradley_terry_matches_numpy() {
    let dev = Cpu::default();
    for c in fixtures()["bradley_terry"].as_array().unwrap() {
        let parse3 =
            |v: &Value| -> Vec<Vec<Vec<f32>>> { v.as_array().unwrap().iter().map(vec2).collect() };
        let (r1, r2) = (parse3(&c["r1"]), parse3(&c["r2"]));
        let (e, b, t) = (r1.len(), r1[0].len(), r1[0][0].len());
        // columns: segment 1 of every pair (pair-major, step-minor), then segment 2
        let rows: Vec<f32> = (0..e)
            .flat_map(|k| [r1[k].concat(), r2[k].concat()].concat())
            .collect();
        let l = Layout::pairs(b, t, 0);
        let r = t2(&dev, rows, e, 2 * b * t).unwrap().retaped::<GradTape>();
        let (loss, logits) = BradleyTerry.loss(r, &l, &vec1(&c["labels"])).unwrap();
        close(loss.array(), num(&c["loss"]), "bradley_terry loss");
        close_all(&logits, &vec2(&c["logits"]).concat(), "bradley_terry logit");
    }
}

#[test]
fn chi2_with_replay_weighting_matches_numpy() {
    let dev = Cpu::default();
    for c in fixtures()["chi2"].as_array().unwrap() {
        let l = layout(c);
        let reg = L2 {
            replay_weight: weight(&c["replay_weight"]),
        };
        let psi = reg.penalty(taped_matrix(&dev, &c["r"]), &l).unwrap();
        close(num(&c["coeff"]) * psi.array(), num(&c["loss"]), "chi2");
    }
}

#[test]
fn awr_weights_match_numpy() {
    for c in fixtures()["awr"].as_array().unwrap() {
        let w = awr_weights(&vec1(&c["adv"]), num(&c["beta"]), num(&c["clip"]));
        close_all(&w, &vec1(&c["weights"]), "awr weight");
    }
}

#[test]
fn gaussian_bc_matches_numpy() {
    let dev = Cpu::default();
    for c in fixtures()["gaussian_bc"].as_array().unwrap() {
        let l = layout(c);
        let u = l.mean_weights(weight(&c["replay_weight"]));
        let coeffs: Vec<f32> = vec1(&c["weights"])
            .iter()
            .zip(&u)
            .map(|(w, u)| w * u)
            .collect();
        let mu = taped_matrix(&dev, &c["mean"]);
        let log_std = t1(&dev, vec1(&c["log_std"])).retaped::<GradTape>();
        let loss = gaussian_nll(mu, log_std, &vec2(&c["actions"]).concat(), coeffs).unwrap();
        close(loss.array(), num(&c["loss"]), "gaussian_bc");
    }
}

#[test]
fn target_clipping_and_implicit_reward_match_numpy() {
    for c in fixtures()["target_clip"].as_array().unwrap() {
        let mut v = vec1(&c["v_next"]);
        let discount = vec1(&c["discount"]);
        if c["clip"].as_bool().unwrap() {
            clip_next_value(&mut v, &discount, num(&c["coeff"]));
        }
        close_all(&v, &vec1(&c["v_used"]), "clipped V(s')");
        // r = Q − γ·V(s'), per critic
        for (q_row, r_row) in vec2(&c["q"]).iter().zip(vec2(&c["reward"])) {
            for i in 0..q_row.len() {
                close(q_row[i] - discount[i] * v[i], r_row[i], "implicit reward");
            }
        }
    }
}

#[test]
fn linex_matches_numpy() {
    let dev = Cpu::default();
    for c in fixtures()["linex"].as_array().unwrap() {
        let (pred, target) = (vec1(&c["pred"]), vec1(&c["target"]));
        let u = vec![1.0 / pred.len() as f32; pred.len()];
        let v = t1(&dev, pred);
        let loss = linex_loss(
            v.retaped::<GradTape>(),
            &target,
            num(&c["alpha"]),
            num(&c["max_z"]),
            &u,
        )
        .unwrap();
        close(loss.array(), num(&c["loss"]), "linex");
        let g = loss.backward();
        let analytic = g.get(&v).as_vec();
        close_all(&analytic, &vec1(&c["grad_pred"]), "linex gradient");
    }
}

/// SAC's reparameterised loss with the squashed actor (docs/algorithm.md §3.4): heads, actions,
/// `log π` (one state saturates `tanh`) and the loss against numpy, and the gradient into every
/// actor parameter against numpy's float64 central differences.
#[test]
fn squashed_sac_actor_loss_and_gradient_match_numpy() {
    let dev = Cpu::default();
    let mut rng = Rng::seed_from_u64(0);
    for c in fixtures()["squashed_sac"].as_array().unwrap() {
        assert!(num(&c["max_abs_u"]) > 9.0, "the fixture saturates tanh");
        let mut actor = SquashedActor::new(&dev, 3, &[5], 2, &mut rng).unwrap();
        let mut critic =
            Mlp::new(&dev, 2, &[5, 6, 1], OutputActivation::Identity, &mut rng).unwrap();
        for (p, v) in actor.net.params_mut().into_iter().zip(vec2(&c["actor"])) {
            p.copy_from(&v);
        }
        for (p, v) in critic.params_mut().into_iter().zip(vec2(&c["critic"])) {
            p.copy_from(&v);
        }
        let (obs, eps) = (vec2(&c["obs"]).concat(), vec2(&c["eps"]).concat());
        let b = obs.len() / 3;
        let mean = actor.mean_action(&dev, &obs, b).unwrap();
        let (_, log_std) = actor.heads(&dev, &obs, b).unwrap();
        close_all(&mean, &vec2(&c["mean_action"]).concat(), "mean action");
        close_all(&log_std, &vec2(&c["log_std"]).concat(), "log σ");
        let (loss, log_prob) = actor
            .reparameterized_loss(
                &dev,
                &obs,
                &eps,
                &critic,
                num(&c["alpha"]),
                c["min_over_critics"].as_bool().unwrap(),
                &vec1(&c["coeffs"]),
            )
            .unwrap();
        close_all(&log_prob, &vec1(&c["log_prob"]), "log π");
        close(loss.array(), num(&c["loss"]), "squashed SAC loss");
        let grads = loss.backward();
        let want = vec2(&c["actor_grads"]);
        for (k, p) in actor.net.params().iter().enumerate() {
            close_all(
                &grads.get(p).as_vec(),
                &want[k],
                &format!("actor gradient {k}"),
            );
        }
        // numpy's actions: the saturated entry is exactly ±1, outside log_prob's support
        let actions = vec2(&c["actions"]).concat();
        assert!(actions.iter().any(|a| a.abs() == 1.0));
        assert!(actor.log_prob(&dev, &obs, &actions, b).is_err());
    }
}
