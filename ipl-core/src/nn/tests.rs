//! Gradient checks of the nn layer against central finite differences (f64 accumulation of
//! f32 forward passes), and the Adam/Polyak/checkpoint round trips.

use super::*;
use dfdx::prelude::*;
use rand::{Rng as _, SeedableRng};

pub(super) fn rng() -> Rng {
    Rng::seed_from_u64(7)
}

/// A network with an identity output and [`rng`]'s initial weights.
fn identity_net(dev: &Cpu, ensemble: usize, dims: &[usize]) -> Mlp {
    Mlp::new(dev, ensemble, dims, OutputActivation::Identity, &mut rng()).unwrap()
}

/// Loss used for the MLP check: Σ c ⊙ f(x) with a fixed random `c`, so every output matters.
fn mlp_loss<T: dfdx::tensor::Tape<f32, Cpu>>(net: &Mlp, x: T3<T>, c: &T3) -> T0<T> {
    net.forward(x).unwrap().try_mul(c.clone()).unwrap().sum()
}

#[test]
fn ensemble_mlp_gradients_match_finite_differences() {
    let dev = Cpu::default();
    let mut r = rng();
    let mut net = Mlp::new(&dev, 2, &[3, 5, 4, 2], OutputActivation::Tanh, &mut r).unwrap();
    // Non-zero biases: with the zero init a row whose hidden units are all off puts the next
    // layer exactly on the ReLU kink, where a central difference averages the one-sided slopes.
    for (i, p) in net.params_mut().into_iter().enumerate() {
        let n = p.as_vec().len();
        let v: Vec<f32> = (0..n)
            .map(|k| ((k * 7 + i * 3) as f32 * 0.13).sin() * 0.5)
            .collect();
        p.copy_from(&v);
    }
    let rows: Vec<f32> = (0..3 * 3).map(|i| (i as f32 * 0.37).sin()).collect();
    let x = net.shared_input(&dev, &rows, 3).unwrap();
    let c = t3(
        &dev,
        (0..2 * 3 * 2).map(|i| (i as f32 * 0.91).cos()).collect(),
        (2, 3, 2),
    )
    .unwrap();
    let grads = mlp_loss(&net, x.retaped::<GradTape>(), &c).backward();
    for pi in 0..net.params().len() {
        let analytic = grads.get(&net.params()[pi]).as_vec();
        let base = net.params()[pi].as_vec();
        assert_central_differences(
            &format!("param {pi}"),
            &base,
            &analytic,
            base.len(),
            1e-3,
            |v| {
                let mut n2 = net.clone();
                n2.params_mut()[pi].copy_from(v);
                mlp_loss(&n2, x.clone(), &c).array() as f64
            },
        );
    }
}

/// Checks the first `entries` of `analytic`, the gradient of parameter `what` (values `base`),
/// against central differences with step `h` of `loss`, the loss at given parameter values.
pub(super) fn assert_central_differences(
    what: &str,
    base: &[f32],
    analytic: &[f32],
    entries: usize,
    h: f32,
    loss: impl Fn(&[f32]) -> f64,
) {
    for k in 0..entries {
        let eval = |delta: f32| {
            let mut v = base.to_vec();
            v[k] += delta;
            loss(&v)
        };
        let fd = (eval(h) - eval(-h)) / (2.0 * h as f64);
        assert!(
            (fd - analytic[k] as f64).abs() < 2e-3 * (1.0 + fd.abs()),
            "{what}[{k}]: fd {fd} vs analytic {}",
            analytic[k]
        );
    }
}

#[test]
fn actor_nll_gradients_reach_mean_and_log_std() {
    let dev = Cpu::default();
    let mut r = rng();
    let mut actor = GaussianActor::new(&dev, 3, &[6], 2, &mut r).unwrap();
    // a log-std inside the clamp range, so its gradient is not cut
    actor.log_std.copy_from(&[0.3, -0.4]);
    let obs: Vec<f32> = (0..5 * 3).map(|i| (i as f32 * 0.21).cos()).collect();
    let act: Vec<f32> = (0..5 * 2).map(|i| (i as f32 * 0.53).sin() * 0.8).collect();
    let coeffs = vec![0.1, 0.3, 0.2, 0.25, 0.15];
    let loss = actor
        .weighted_nll(&dev, &obs, &act, coeffs.clone())
        .unwrap();
    let grads = loss.backward();
    let mut params: Vec<T3> = actor.mean.params().to_vec();
    params.push(actor.log_std.clone());
    for (pi, p) in params.iter().enumerate() {
        let analytic = grads.get(p).as_vec();
        let base = p.as_vec();
        assert_central_differences(
            &format!("param {pi}"),
            &base,
            &analytic,
            base.len().min(8),
            1e-2,
            |v| {
                let mut a2 = actor.clone();
                a2.params_mut()[pi].copy_from(v);
                a2.weighted_nll(&dev, &obs, &act, coeffs.clone())
                    .unwrap()
                    .array() as f64
            },
        );
    }
}

#[test]
fn a_tensor_used_twice_gets_both_gradients() {
    // d/dx [Σ x² + Σ 3x] = 2x + 3: the second use goes through `with_empty_tape`.
    let dev = Cpu::default();
    let x = t1(&dev, vec![1.0, -2.0, 0.5]);
    let y = x.retaped::<GradTape>() * 1.0;
    let y2 = y.with_empty_tape();
    let loss = y.square().sum() + (y2 * 3.0).sum();
    let g = loss.backward().get(&x).as_vec();
    assert_eq!(g, vec![5.0, -1.0, 4.0]);
}

#[test]
fn adam_fits_a_regression_and_polyak_moves_targets() {
    let dev = Cpu::default();
    let mut r = rng();
    let mut net = Mlp::new(&dev, 2, &[1, 16, 1], OutputActivation::Identity, &mut r).unwrap();
    let mut target = net.clone();
    let xs: Vec<f32> = (0..32).map(|i| i as f32 / 16.0 - 1.0).collect();
    let ys: Vec<f32> = xs.iter().map(|x| x * x).collect();
    let y_all: Vec<f32> = ys.iter().chain(&ys).copied().collect();
    let mut opt = Adam::new(&dev, 1e-2, &net.params().iter().collect::<Vec<_>>()).unwrap();
    let mse = |net: &Mlp| {
        let x = net.shared_input(&dev, &xs, 32).unwrap();
        let y = t3(&dev, y_all.clone(), (2, 32, 1)).unwrap();
        net.forward(x.retaped::<GradTape>())
            .unwrap()
            .try_sub(y)
            .unwrap()
            .square()
            .mean()
    };
    let first = mse(&net).array();
    for _ in 0..300 {
        let mut g = mse(&net).backward();
        opt.update(net.params_mut(), &mut g).unwrap();
    }
    let last = mse(&net).array();
    assert!(last < 0.05 * first, "loss {first} → {last}");
    let before = target.params()[0].as_vec();
    polyak(&mut target, &net, 0.5);
    let (after, online) = (target.params()[0].as_vec(), net.params()[0].as_vec());
    for k in 0..before.len() {
        assert!((after[k] - 0.5 * (before[k] + online[k])).abs() < 1e-6);
    }
}

#[test]
fn adam_steps_by_the_learning_rate_it_was_last_set_to() {
    // Adam's first step is lr·g/(|g| + ε) per entry: a change of lr in magnitude wherever the
    // gradient is far above ε, so the step shows which learning rate the optimiser used.
    let dev = Cpu::default();
    let mut net = identity_net(&dev, 1, &[2, 3, 1]);
    let mut opt = Adam::new(&dev, 0.1, &net.params().iter().collect::<Vec<_>>()).unwrap();
    assert_eq!((opt.lr(), opt.steps()), (0.1, 0));
    opt.set_lr(0.003);
    assert_eq!(opt.lr(), 0.003);
    let before: Vec<Vec<f32>> = net.params().iter().map(|p| p.as_vec()).collect();
    let x = net.shared_input(&dev, &[0.5, -1.0], 1).unwrap();
    let mut g = net
        .forward(x.retaped::<GradTape>())
        .unwrap()
        .sum()
        .backward();
    let grads: Vec<Vec<f32>> = net.params().iter().map(|p| g.get(p).as_vec()).collect();
    opt.update(net.params_mut(), &mut g).unwrap();
    assert_eq!(opt.steps(), 1);
    let mut checked = 0;
    for ((p, b), gr) in net.params().iter().zip(&before).zip(&grads) {
        for ((a, b), gr) in p.as_vec().iter().zip(b).zip(gr) {
            if gr.abs() > 1e-3 {
                let want = -0.003 * gr.signum();
                assert!((a - b - want).abs() < 1e-6, "step {} vs {want}", a - b);
                checked += 1;
            }
        }
    }
    assert!(checked > 0);
}

#[test]
fn adam_state_that_does_not_fit_is_refused() {
    let dev = Cpu::default();
    let net = identity_net(&dev, 1, &[2, 3, 1]);
    let mut opt = Adam::new(&dev, 0.1, &net.params().iter().collect::<Vec<_>>()).unwrap();
    let fit: Vec<Vec<f32>> = net
        .params()
        .iter()
        .map(|p| vec![0.5; p.as_vec().len()])
        .collect();
    let (short, mut long) = (fit[1..].to_vec(), fit.clone());
    long[0].push(0.0);
    // each moment list alone of the wrong tensor count, then one tensor of the wrong length
    for (m1, m2) in [(&short, &fit), (&fit, &short)] {
        let err = opt.set_state(3, m1, m2).unwrap_err().to_string();
        assert!(err.contains("wrong tensor count"), "{err}");
    }
    let err = opt.set_state(3, &fit, &long).unwrap_err().to_string();
    assert!(err.contains("wrong length"), "{err}");
    opt.set_state(3, &fit, &fit).unwrap();
    assert_eq!(opt.steps(), 3);
}

#[test]
fn checkpoint_round_trip_restores_params_moments_and_rng() {
    use rand::RngCore;
    let dev = Cpu::default();
    let mut r = rng();
    let net = Mlp::new(&dev, 2, &[3, 4, 1], OutputActivation::Identity, &mut r).unwrap();
    let opt = Adam::new(&dev, 3e-4, &net.params().iter().collect::<Vec<_>>()).unwrap();
    let mut w = CheckpointWriter::new();
    w.mlp("critic", &net);
    w.adam("optim.critic", &opt);
    w.rng("rng", &r);
    let dir = std::env::temp_dir().join(format!("ipl-ckpt-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("a.safetensors");
    w.write(&path).unwrap();
    let rd = CheckpointReader::open(&path).unwrap();
    let mut other = identity_net(&dev, 2, &[3, 4, 1]);
    rd.mlp("critic", &mut other).unwrap();
    for (a, b) in net.params().iter().zip(other.params()) {
        assert_eq!(a.as_vec(), b.as_vec());
    }
    let mut restored = rd.rng("rng").unwrap();
    assert_eq!(restored.next_u64(), r.next_u64());
    // a net of another shape is refused with the tensor named
    let mut wrong = identity_net(&dev, 2, &[3, 5, 1]);
    let err = rd.mlp("critic", &mut wrong).unwrap_err().to_string();
    assert!(err.contains("critic.0") && err.contains("shape"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

/// Overwrites every parameter of `net` with a deterministic pattern (non-zero biases keep the
/// ReLUs off their kinks for a central difference).
pub(super) fn fill(net: &mut Mlp, salt: usize) {
    for (i, p) in net.params_mut().into_iter().enumerate() {
        let n = p.as_vec().len();
        let v: Vec<f32> = (0..n)
            .map(|k| ((k * 7 + i * 3 + salt) as f32 * 0.13).sin() * 0.6)
            .collect();
        p.copy_from(&v);
    }
}

#[test]
fn actor_counts_its_parameters() {
    let dev = Cpu::default();
    let actor = GaussianActor::new(&dev, 3, &[5, 4], 2, &mut rng()).unwrap();
    // mean network (3·5 + 5) + (5·4 + 4) + (4·2 + 2), and one log σ per action dimension
    assert_eq!(actor.num_params(), 20 + 24 + 10 + 2);
    assert_eq!(actor.act_dim(), 2);
}

#[test]
fn inverted_dropout_is_unbiased_seeded_and_off_at_zero() {
    let dev = Cpu::default();
    let net = identity_net(&dev, 1, &[3, 64, 2]);
    let x = net.shared_input(&dev, &[0.3, -0.7, 1.1], 1).unwrap();
    let plain = net.forward(x.clone()).unwrap().as_vec();
    let zero = net
        .forward_dropout(x.clone(), 0.0, &mut rng())
        .unwrap()
        .as_vec();
    assert_eq!(zero, plain, "p = 0 is the plain forward pass");
    let once = |seed: u64| {
        net.forward_dropout(x.clone(), 0.1, &mut Rng::seed_from_u64(seed))
            .unwrap()
            .as_vec()
    };
    assert_eq!(once(1), once(1), "masks come from the RNG");
    assert_ne!(once(1), once(2));
    assert_ne!(once(1), plain);
    // One hidden layer: the output W2·(m ⊙ h) + b2 is linear in the mask m, so its expectation
    // over masks is the plain output exactly when survivors are scaled by 1/(1 − p); the mean of
    // 4000 draws lands within a few standard errors of it (without the rescaling it would sit
    // 10% of the hidden contribution away).
    let draws = 4000;
    let mut mean = [0.0f64; 2];
    for s in 0..draws {
        for (m, v) in mean.iter_mut().zip(once(100 + s)) {
            *m += f64::from(v) / draws as f64;
        }
    }
    let scale = plain.iter().map(|v| v.abs()).fold(0.0f32, f32::max) as f64;
    for (m, p) in mean.iter().zip(&plain) {
        assert!(
            (m - f64::from(*p)).abs() < 0.05 * scale,
            "{mean:?} vs {plain:?}"
        );
    }
    assert!(net.forward_dropout(x, 1.0, &mut rng()).is_err());
}

#[test]
fn dropout_draws_one_uniform_per_hidden_unit_and_no_more() {
    // The RNG moves on by exactly E·B·(hidden widths) draws, layer by layer: the output layer has
    // no mask, and a run's later draws from the same RNG (the next batch's masks) must not shift.
    let dev = Cpu::default();
    let net = identity_net(&dev, 2, &[3, 4, 5, 2]);
    let x = net
        .shared_input(&dev, &[0.3, -0.7, 1.1, 0.2, 0.4, -0.1], 2)
        .unwrap();
    let mut used = Rng::seed_from_u64(11);
    net.forward_dropout(x, 0.2, &mut used).unwrap();
    let mut want = Rng::seed_from_u64(11);
    for _ in 0..2 * 2 * (4 + 5) {
        want.gen::<f32>();
    }
    assert_eq!(used.gen::<u64>(), want.gen::<u64>());
}

#[test]
fn an_input_of_the_wrong_ensemble_or_width_is_rejected() {
    let dev = Cpu::default();
    let net = identity_net(&dev, 2, &[3, 4, 1]);
    assert!(net
        .forward(t3(&dev, vec![0.0; 2 * 3], (2, 1, 3)).unwrap())
        .is_ok());
    // each mismatch alone, the other axis right
    for shape in [(3, 1, 3), (2, 1, 4)] {
        let x = t3(&dev, vec![0.0; shape.0 * shape.1 * shape.2], shape).unwrap();
        let err = net.forward(x).unwrap_err().to_string();
        assert!(err.contains("network input"), "{shape:?}: {err}");
    }
}

#[test]
fn leaky_relu_hidden_layers_pass_negative_inputs_scaled() {
    let dev = Cpu::default();
    let relu = identity_net(&dev, 1, &[1, 8, 1]);
    let leaky = relu
        .clone()
        .with_hidden_activation(HiddenActivation::LeakyRelu(0.01));
    // Biases start at 0, so the hidden pre-activation at −x is minus the one at x, and with a
    // linear last layer leaky(h) = relu(h) − 0.01·relu(−h) gives
    // out(x) = relu_out(x) − 0.01·relu_out(−x).
    let out = |net: &Mlp, v: f32| {
        net.forward(net.shared_input(&dev, &[v], 1).unwrap())
            .unwrap()
            .as_vec()[0]
    };
    let (lp, ln) = (out(&leaky, 1.5), out(&leaky, -1.5));
    let (rp, rn) = (out(&relu, 1.5), out(&relu, -1.5));
    assert!((lp - (rp - 0.01 * rn)).abs() < 1e-5, "{lp} {rp} {rn}");
    assert!((ln - (rn - 0.01 * rp)).abs() < 1e-5, "{ln} {rn} {rp}");
}

#[test]
fn checkpoints_are_checksummed_and_finite() {
    let dir = std::env::temp_dir().join(format!("ipl-ckpt-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("a.safetensors");
    let mut w = CheckpointWriter::new();
    w.tensor("x", &[3], &[1.0, 2.0, 3.0]);
    w.meta("k", "v");
    w.write(&path).unwrap();
    assert_eq!(
        CheckpointReader::open(&path)
            .unwrap()
            .tensor("x", &[3])
            .unwrap(),
        [1.0, 2.0, 3.0]
    );
    // One flipped bit in the last tensor byte (the data sits at the end of the file).
    let mut bytes = std::fs::read(&path).unwrap();
    let last = bytes.len() - 1;
    bytes[last] ^= 0x01;
    std::fs::write(&path, &bytes).unwrap();
    let err = CheckpointReader::open(&path).unwrap_err().to_string();
    assert!(
        err.contains("checksum") && err.contains("a.safetensors"),
        "{err}"
    );
    // A non-finite parameter is refused when writing, naming the tensor, and nothing is left.
    let mut w = CheckpointWriter::new();
    w.tensor("critic.0.weight", &[2], &[0.5, f32::NAN]);
    let bad = dir.join("b.safetensors");
    let err = w.write(&bad).unwrap_err().to_string();
    assert!(
        err.contains("critic.0.weight") && err.contains("index 1"),
        "{err}"
    );
    assert!(!bad.exists());
    // ... and when reading a file written by another tool without a checksum.
    let inf = f32::INFINITY.to_le_bytes();
    let view = safetensors::tensor::TensorView::new(safetensors::tensor::Dtype::F32, vec![1], &inf)
        .unwrap();
    let raw = safetensors::serialize([("v", view)], None).unwrap();
    std::fs::write(&bad, raw).unwrap();
    let err = CheckpointReader::open(&bad).unwrap_err().to_string();
    assert!(err.contains("tensor v") && err.contains("inf"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn an_absurd_network_is_refused_with_its_size_before_allocating() {
    let dev = Cpu::default();
    let err = Mlp::new(
        &dev,
        2,
        &[17, 100_000, 100_000, 1],
        OutputActivation::Identity,
        &mut rng(),
    )
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("20004000002 parameters") && err.contains("bytes"),
        "{err}"
    );
}

/// The network layer by layer through dfdx's own ops: the reference the fused op must match,
/// with each hidden layer's output multiplied by its dropout mask when `masks` are given.
fn mlp_reference<T: dfdx::tensor::Tape<f32, Cpu>>(
    net: &Mlp,
    x: T3<T>,
    masks: Option<&[Vec<f32>]>,
) -> T3<T> {
    let (e, rows, _) = *x.shape();
    let layers = net.params().len() / 2;
    let mut h = x;
    for l in 0..layers {
        let (w, b) = (&net.params()[2 * l], &net.params()[2 * l + 1]);
        let n = w.shape().2;
        let bias = b
            .retaped::<T>()
            .reshape_like(&(e, n))
            .broadcast_like::<_, Axis<1>>(&(e, rows, n));
        h = h.matmul(w.retaped::<T>()) + bias;
        if l + 1 < layers {
            h = match net.hidden() {
                HiddenActivation::Relu => h.relu(),
                HiddenActivation::LeakyRelu(slope) => h.prelu(slope),
            };
            if let Some(masks) = masks {
                let dev = h.device().clone();
                h = h * t3(&dev, masks[l].clone(), (e, rows, n)).unwrap();
            }
        }
    }
    match net.output() {
        OutputActivation::Identity => h,
        OutputActivation::Tanh => h.tanh(),
    }
}

#[test]
fn fused_mlp_matches_dfdx_layer_by_layer_in_output_and_every_gradient() {
    let dev = Cpu::default();
    // widths off every kernel block, two members, inputs and biases of both signs
    let (e, rows) = (2, 37);
    let vals = |len: usize, s: f32| (0..len).map(|i| (i as f32 * s).sin()).collect::<Vec<_>>();
    let leaky = HiddenActivation::LeakyRelu(0.01);
    for (hidden, output, dropout) in [
        (HiddenActivation::Relu, OutputActivation::Identity, None),
        (HiddenActivation::Relu, OutputActivation::Tanh, None),
        (leaky, OutputActivation::Identity, None),
        (HiddenActivation::Relu, OutputActivation::Tanh, Some(0.25)),
        (leaky, OutputActivation::Identity, Some(0.3)),
    ] {
        let mut net = Mlp::new(&dev, e, &[19, 23, 17, 3], output, &mut rng())
            .unwrap()
            .with_hidden_activation(hidden);
        for (i, p) in net.params_mut().into_iter().enumerate() {
            let n = p.as_vec().len();
            p.copy_from(&vals(n, 0.13 + i as f32 * 0.07));
        }
        let x = t3(&dev, vals(e * rows * 19, 0.31), (e, rows, 19)).unwrap();
        let c = t3(&dev, vals(e * rows * 3, 0.71), (e, rows, 3)).unwrap();
        // the masks the fused op draws: per hidden layer in order, 0 or 1/(1 − p) per unit
        let masks: Option<Vec<Vec<f32>>> = dropout.map(|p: f32| {
            let mut draws = Rng::seed_from_u64(5);
            [23, 17]
                .iter()
                .map(|width| {
                    (0..e * rows * width)
                        .map(|_| {
                            if draws.gen::<f32>() < p {
                                0.0
                            } else {
                                1.0 / (1.0 - p)
                            }
                        })
                        .collect()
                })
                .collect()
        });
        let run = |fused: bool| {
            let xt = x.retaped::<GradTape>();
            let y = match (fused, dropout) {
                (true, None) => net.forward(xt).unwrap(),
                (true, Some(p)) => net
                    .forward_dropout(xt, p, &mut Rng::seed_from_u64(5))
                    .unwrap(),
                (false, _) => mlp_reference(&net, xt, masks.as_deref()),
            };
            let out = y.as_vec();
            let g = (y * c.clone()).sum().backward();
            let mut all = vec![out, g.get(&x).as_vec()];
            all.extend(net.params().iter().map(|p| g.get(p).as_vec()));
            all
        };
        let (fused, reference) = (run(true), run(false));
        // the check means something only if gradient reaches the first layer
        assert!(reference[2].iter().any(|v| v.abs() > 1e-3));
        for (t, (a, r)) in fused.iter().zip(&reference).enumerate() {
            assert_eq!(a.len(), r.len());
            for (i, (a, r)) in a.iter().zip(r).enumerate() {
                assert!(
                    (a - r).abs() <= 1e-5 * (1.0 + r.abs()),
                    "{hidden:?}/{output:?}/{dropout:?} tensor {t}[{i}]: fused {a} vs dfdx {r}"
                );
            }
        }
    }
}

#[test]
fn sgemm_counts_flops_and_refuses_operands_that_do_not_fit() {
    let a = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]; // 2×3
    let b = [1.0, 0.0, 0.0, 1.0, 1.0, 1.0]; // 3×2
    let mut c = [0.0; 4];
    let before = matmul_flops();
    sgemm(&mut c, MatRef::new(&a, 2, 3), MatRef::new(&b, 3, 2), false).unwrap();
    assert_eq!(c, [4.0, 5.0, 10.0, 11.0]);
    assert!(matmul_flops() - before >= 24);
    // aᵀ·a through the transposed view, accumulated onto c = 1
    let mut c = [1.0; 9];
    sgemm(
        &mut c,
        MatRef::new(&a, 2, 3).t(),
        MatRef::new(&a, 2, 3),
        true,
    )
    .unwrap();
    assert_eq!(c, [18.0, 23.0, 28.0, 23.0, 30.0, 37.0, 28.0, 37.0, 46.0]);
    let mut small = [0.0; 3];
    assert!(sgemm(
        &mut small,
        MatRef::new(&a, 2, 3),
        MatRef::new(&b, 3, 2),
        false
    )
    .is_err());
    assert!(sgemm(
        &mut c,
        MatRef::new(&a[..5], 2, 3),
        MatRef::new(&b, 3, 2),
        false
    )
    .is_err());
}

#[test]
fn buffer_pool_stays_bounded_when_batch_sizes_keep_changing_and_is_reused_when_they_do_not() {
    let dev = Cpu::default();
    let net = identity_net(&dev, 2, &[5, 64, 64, 1]);
    // one forward and backward on `rows` rows; the values the pool holds afterwards
    let step = |rows: usize| {
        let x = net.shared_input(&dev, &vec![0.5; rows * 5], rows).unwrap();
        let _ = mlp_loss(&net, x.retaped::<GradTape>(), &zeros3(&dev, (2, rows, 1))).backward();
        super::scratch::pooled_values()
    };
    // every row count a new size, as evaluation with a shrinking number of live episodes
    for rows in 1..400 {
        assert!(step(rows) <= super::scratch::KEEP_VALUES);
    }
    // the same size again and again: after the first round nothing new is kept
    let after_first = step(1000);
    for _ in 0..5 {
        assert_eq!(step(1000), after_first);
    }
}

#[test]
fn the_same_checkpoint_state_gives_the_same_bytes() {
    // safetensors writes metadata from a HashMap, whose order differs between maps: without the
    // sorted header, two writes of the same state differ (a resumed run's checkpoint would not
    // equal the uninterrupted run's byte for byte).
    let dir = std::env::temp_dir().join(format!("ipl-ckpt-bytes-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let write = |name: &str| {
        let mut w = CheckpointWriter::new();
        w.tensor("b", &[2], &[1.0, 2.0]);
        w.tensor("a", &[1], &[3.0]);
        for k in 0..32 {
            w.meta(format!("run.key{k}"), k);
        }
        let path = dir.join(name);
        w.write(&path).unwrap();
        std::fs::read(path).unwrap()
    };
    let first = write("1.safetensors");
    for i in 2..6 {
        assert!(
            first == write(&format!("{i}.safetensors")),
            "write {i} differs"
        );
    }
    let r = CheckpointReader::open(&dir.join("1.safetensors")).unwrap();
    assert_eq!(r.tensor("b", &[2]).unwrap(), [1.0, 2.0]);
    std::fs::remove_dir_all(&dir).unwrap();
}
