//! The Preference Transformer against the paper's parameter count, central differences of
//! every parameter (with and without dropout), causality, its schedule worked out by hand,
//! and training.

use super::*;
use crate::flatten::segment_steps;
use crate::reward::sequence::{self, test_pairs as pairs};
use crate::reward::{RewardSource, SequenceNet};
use ipl_core::IplError;
use rand::SeedableRng;

/// A tiny transformer (also the config tests' model).
pub(in crate::reward) fn tiny() -> PtConfig {
    PtConfig {
        width: 4,
        layers: 2,
        heads: 2,
        inner: 6,
        head_hidden: 3,
        max_steps: 8,
        dropout: 0.0,
        lr: 1e-2,
        weight_decay: 1e-4,
        reward_steps: 100,
    }
}

#[test]
fn the_hopper_network_has_the_papers_2_663_681_parameters() {
    let model = PtReward::new(PtConfig::default(), 11, 3, &mut Rng::seed_from_u64(0)).unwrap();
    // 2 942 218 (the paper's PT) − 278 537 (IQL's networks, tests/presets.rs)
    assert_eq!(
        (model.num_params(), model.net().num_params()),
        (2_663_681, 2_663_681)
    );
}

fn central_differences_agree(dropout: Option<(f32, u64)>) {
    let cfg = tiny();
    let model = PtReward::new(cfg, 2, 1, &mut Rng::seed_from_u64(1)).unwrap();
    let mut net = model.net().clone();
    // off the defaults (γ = 1, biases 0), so every tensor's gradient is exercised
    for (t, p) in net.params.iter_mut().enumerate() {
        for (k, v) in p.iter_mut().enumerate() {
            *v += 0.1 * ((k as f32) * 1.3 + t as f32 * 0.7 + 0.4).sin();
        }
    }
    let (segs, steps) = (2, 4);
    let x: Vec<f32> = (0..segs * steps * 3)
        .map(|k| (k as f32 * 0.37).cos())
        .collect();
    let c: Vec<f32> = (0..segs * steps).map(|k| (k as f32 * 0.91).sin()).collect();
    let value = |net: &PtNet| -> (f64, Vec<Vec<f32>>) {
        let mut rng = dropout.map(|(_, seed)| Rng::seed_from_u64(seed));
        let d = dropout.zip(rng.as_mut()).map(|((p, _), r)| (p, r));
        let (r, trace) = net.forward(&x, segs, steps, d).unwrap();
        let v = r.iter().zip(&c).map(|(r, c)| (r * c) as f64).sum();
        (v, net.backward(&trace, &c).unwrap())
    };
    let (_, grads) = value(&net);
    sequence::assert_central_differences(&net.params, &grads, |params| {
        let moved = PtNet {
            dims: net.dims.clone(),
            params: params.to_vec(),
        };
        value(&moved).0
    });
}

#[test]
fn the_backward_pass_is_the_central_difference_of_every_parameter() {
    central_differences_agree(None);
}

#[test]
fn with_dropout_the_backward_pass_follows_the_masks_of_its_forward_pass() {
    central_differences_agree(Some((0.3, 5)));
}

#[test]
fn a_reward_reads_only_its_step_and_the_steps_before_it() {
    let model = PtReward::new(tiny(), 2, 1, &mut Rng::seed_from_u64(2)).unwrap();
    sequence::assert_causal(|x, segs, steps| model.net().forward(x, segs, steps, None).unwrap().0);
    // and the TD rewards of a segment's transitions are its prefix's last outputs
    let data = pairs(5, &[1.0, 0.0], 0.3);
    let flat = crate::flatten::flatten(Some(&data), None);
    let td = model.rewards(&flat, &flat.obs_action()).unwrap();
    let (all, _) = segment_steps(&data);
    for seg in 0..4 {
        for t in 0..4 {
            let rows = &all[seg * 5 * 3..(seg * 5 + t + 1) * 3];
            let (prefix, _) = model.net().forward(rows, 1, t + 1, None).unwrap();
            assert!(
                (td[seg * 4 + t] - prefix[t]).abs() < 1e-5,
                "segment {seg} step {t}"
            );
        }
    }
}

#[test]
fn the_softmax_is_shifted_by_its_rows_maximum_so_huge_scores_stay_finite() {
    let mut net = tiny().network(2, 1, &mut Rng::seed_from_u64(6));
    let x: Vec<f32> = (0..2 * 5 * 3).map(|k| (k as f32 * 0.37).sin()).collect();
    let (before, _) = net.forward(&x, 2, 5, None).unwrap();
    // the first block's query/key/value kernel ×1 000: attention scores in the thousands,
    // whose exp overflows f32 unless the row's maximum is taken off first
    net.params[9].iter_mut().for_each(|w| *w *= 1e3);
    let (after, _) = net.forward(&x, 2, 5, None).unwrap();
    // finite and still a function of the steps: a NaN from an overflowed softmax would reach
    // the head, whose ReLU (f32::max) turns it into 0, leaving every reward the output bias
    assert!(after.iter().all(|r| r.is_finite()), "{after:?}");
    assert!(
        after.iter().any(|r| (r - after[0]).abs() > 1e-4),
        "{after:?}"
    );
    assert_ne!(before, after);
}

/// The numbers of tests/fixtures/transformer_forward.json, written by
/// make_transformer_fixture.py.
#[derive(serde::Deserialize)]
struct Fixture {
    dims: [usize; 8],
    segments: usize,
    steps: usize,
    params: Vec<Vec<f32>>,
    sa: Vec<f32>,
    rewards: Vec<f64>,
}

#[test]
fn the_forward_pass_is_the_numpy_scripts_transformer_written_out_plainly() {
    let text = include_str!(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../tests/fixtures/transformer_forward.json"
    ));
    let f: Fixture = serde_json::from_str(text).unwrap();
    let [obs, act, width, layers, heads, inner, head_hidden, max_steps] = f.dims;
    let dims = Dims {
        obs,
        act,
        width,
        layers,
        heads,
        inner,
        head_hidden,
        max_steps,
    };
    let shapes = dims.shapes();
    let mut net = PtNet::new(dims, &mut Rng::seed_from_u64(0));
    assert_eq!(f.params.len(), shapes.len());
    for (p, s) in f.params.iter().zip(&shapes) {
        assert_eq!(p.len(), s.iter().product::<usize>());
    }
    net.params = f.params;
    let (r, _) = net.forward(&f.sa, f.segments, f.steps, None).unwrap();
    assert_eq!(r.len(), f.rewards.len());
    for (k, (got, want)) in r.iter().zip(&f.rewards).enumerate() {
        assert!(
            (*got as f64 - want).abs() < 1e-5,
            "reward {k}: {got} against {want}"
        );
    }
}

#[test]
fn the_schedule_warms_up_to_ten_times_the_rate_then_decays_by_a_cosine() {
    let cfg = PtConfig {
        lr: 1e-4,
        reward_steps: 100,
        ..PtConfig::default()
    };
    // W = 10: 1e-4 + 9e-4·t/10 for t < 10; then 1e-4 + 4.5e-4·(1 + cos(π(t − 10)/90))
    let want = |t: u64| match t {
        0..=9 => 1e-4 + 9e-4 * t as f64 / 10.0,
        _ => 1e-4 + 4.5e-4 * (1.0 + (std::f64::consts::PI * (t - 10) as f64 / 90.0).cos()),
    };
    for t in [0, 5, 9, 10, 55, 99, 100, 1_000] {
        assert!((cfg.lr_at(t) - want(t.min(100))).abs() < 1e-12, "step {t}");
    }
    assert!((cfg.lr_at(10) - 1e-3).abs() < 1e-15 && (cfg.lr_at(100) - 1e-4).abs() < 1e-15);
}

#[test]
fn bradley_terry_steps_raise_the_preferred_segments_mean_reward() {
    let mut model = PtReward::new(tiny(), 2, 1, &mut Rng::seed_from_u64(3)).unwrap();
    let data = pairs(6, &[1.0, 0.0, 1.0, 0.5], 0.0);
    let first = model.train_step(&data).unwrap();
    let mut last = first;
    for _ in 0..150 {
        last = model.train_step(&data).unwrap();
    }
    assert!(last < 0.6 * first, "loss {first} → {last}");
    let (_, z) = model.pair_logits(&data).unwrap();
    assert!(z[0] > 0.5 && z[1] < -0.5 && z[2] > 0.5, "{z:?}");
    // max_steps = 8: segments of 8 steps are read, of 9 refused (the timestep table's end)
    assert!(model.pair_logits(&pairs(8, &[1.0], 0.0)).is_ok());
    let long = pairs(9, &[1.0], 0.0);
    assert!(matches!(
        model.pair_logits(&long),
        Err(IplError::Shape { .. })
    ));
}

#[test]
fn a_config_with_zero_widths_or_indivisible_heads_is_refused_by_field() {
    let refused = |cfg: PtConfig, field: &str| {
        let err = cfg.validate().unwrap_err().to_string();
        assert!(err.contains(field), "{err}");
    };
    let base = PtConfig::default;
    refused(PtConfig { inner: 0, ..base() }, "reward.width");
    refused(PtConfig { heads: 3, ..base() }, "reward.heads");
    refused(
        PtConfig {
            dropout: -0.1,
            ..base()
        },
        "reward.dropout",
    );
    refused(PtConfig { lr: 0.0, ..base() }, "reward.lr");
    // a rate must pass both tests: positive (or non-negative) and finite
    for weight_decay in [f64::NAN, -1e-4, f64::INFINITY] {
        refused(
            PtConfig {
                weight_decay,
                ..base()
            },
            "reward.weight_decay",
        );
    }
    for lr in [-1e-4, f64::INFINITY] {
        refused(PtConfig { lr, ..base() }, "reward.lr");
    }
    refused(PtConfig { heads: 0, ..base() }, "reward.heads");
}
