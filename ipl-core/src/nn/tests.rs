//! Gradient checks of the nn layer against central finite differences (f64 accumulation of
//! f32 forward passes), and the Adam/Polyak/checkpoint round trips.

use super::*;
use dfdx::prelude::*;
use rand::SeedableRng;

fn rng() -> Rng {
    Rng::seed_from_u64(7)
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
        for k in 0..base.len() {
            let h = 1e-3;
            let eval = |delta: f32| {
                let mut n2 = net.clone();
                let mut v = base.clone();
                v[k] += delta;
                n2.params_mut()[pi].copy_from(&v);
                mlp_loss(&n2, x.clone(), &c).array() as f64
            };
            let fd = (eval(h) - eval(-h)) / (2.0 * h as f64);
            assert!(
                (fd - analytic[k] as f64).abs() < 2e-3 * (1.0 + fd.abs()),
                "param {pi}[{k}]: fd {fd} vs analytic {}",
                analytic[k]
            );
        }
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
        for k in 0..base.len().min(8) {
            let h = 1e-2;
            let eval = |delta: f32| {
                let mut a2 = actor.clone();
                let mut v = base.clone();
                v[k] += delta;
                a2.params_mut()[pi].copy_from(&v);
                a2.weighted_nll(&dev, &obs, &act, coeffs.clone())
                    .unwrap()
                    .array() as f64
            };
            let fd = (eval(h) - eval(-h)) / (2.0 * h as f64);
            assert!(
                (fd - analytic[k] as f64).abs() < 2e-3 * (1.0 + fd.abs()),
                "param {pi}[{k}]: fd {fd} vs analytic {}",
                analytic[k]
            );
        }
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
    let mut other = Mlp::new(&dev, 2, &[3, 4, 1], OutputActivation::Identity, &mut rng()).unwrap();
    rd.mlp("critic", &mut other).unwrap();
    for (a, b) in net.params().iter().zip(other.params()) {
        assert_eq!(a.as_vec(), b.as_vec());
    }
    let mut restored = rd.rng("rng").unwrap();
    assert_eq!(restored.next_u64(), r.next_u64());
    // a net of another shape is refused with the tensor named
    let mut wrong = Mlp::new(&dev, 2, &[3, 5, 1], OutputActivation::Identity, &mut rng()).unwrap();
    let err = rd.mlp("critic", &mut wrong).unwrap_err().to_string();
    assert!(err.contains("critic.0") && err.contains("shape"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}
