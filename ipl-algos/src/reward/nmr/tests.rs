//! NMR against the paper's parameter count, central differences (with and without dropout),
//! the forward pass of a numpy script written out plainly (tests/fixtures/make_nmr_fixture.py),
//! causality (what the TD step's prefix reading relies on), and training.

use super::*;
use crate::flatten::segment_steps;
use crate::reward::sequence::{self, test_pairs as pairs};
use crate::reward::{RewardSource, SequenceNet};
use ndarray::Array1;
use rand::SeedableRng;

/// A small NMR (also the config tests' model).
pub(in crate::reward) fn small() -> NmrConfig {
    NmrConfig {
        embed: vec![5, 4],
        hidden: 3,
        head: vec![4],
        dropout: 0.0,
        lr: 1e-2,
        reward_steps: 100,
    }
}

#[test]
fn the_hopper_network_has_the_papers_230_209_parameters() {
    let model = NmrReward::new(NmrConfig::default(), 11, 3, &mut Rng::seed_from_u64(0)).unwrap();
    // 508 746 (the paper's NMR) − 278 537 (IQL's networks, tests/presets.rs)
    assert_eq!(
        (model.num_params(), model.net().num_params()),
        (230_209, 230_209)
    );
}

#[test]
fn without_head_layers_the_reward_is_linear_in_the_embedding_and_the_lstm_state() {
    let cfg = NmrConfig {
        head: vec![],
        ..small()
    };
    let model = NmrReward::new(cfg, 2, 1, &mut Rng::seed_from_u64(1)).unwrap();
    // embedding 3→5→4: 20 + 24; LSTM on 4 inputs, width 3: 4·12 + 3·12 + 12; [x_t, h_t] → 1: 7 + 1
    assert_eq!(model.num_params(), 44 + 96 + 8);
    let shapes = model.net().shapes();
    assert_eq!(shapes[shapes.len() - 2..], [vec![7, 1], vec![1]]);
    let (r, _) = model.net().forward(&[0.5; 2 * 4 * 3], 2, 4, None).unwrap();
    assert!(r.len() == 8 && r.iter().all(|v| v.is_finite()));
}

/// `Σ_k c_k·r_k` over every step of every segment, and its gradient by the backward pass.
fn weighted_sum_and_grads(
    net: &LstmNet,
    x: &[f32],
    segs: usize,
    steps: usize,
    c: &[f32],
    dropout: Option<(f32, u64)>,
) -> (f64, Vec<Vec<f32>>) {
    let mut rng = dropout.map(|(_, seed)| Rng::seed_from_u64(seed));
    let d = dropout.zip(rng.as_mut()).map(|((p, _), r)| (p, r));
    let (r, trace) = net.forward(x, segs, steps, d).unwrap();
    let value = r.iter().zip(c).map(|(r, c)| (r * c) as f64).sum();
    (value, net.backward(&trace, c).unwrap())
}

fn central_differences_agree(embed: Vec<usize>, head: Vec<usize>, dropout: Option<(f32, u64)>) {
    let dims = Dims {
        input: 3,
        embed,
        hidden: 3,
        head,
    };
    let mut net = LstmNet::new(dims, &mut Rng::seed_from_u64(1));
    // non-zero biases (a row whose inputs are all dropped then sits off the kink at 0), so
    // that every tensor's gradient is exercised away from zero
    for p in net.params.iter_mut() {
        for (k, v) in p.iter_mut().enumerate() {
            *v += 0.05 * ((k as f32) * 1.3 + 0.7).sin();
        }
    }
    let (segs, steps) = (3, 5);
    let x: Vec<f32> = (0..segs * steps * 3)
        .map(|k| (k as f32 * 0.37).cos())
        .collect();
    let c: Vec<f32> = (0..segs * steps).map(|k| (k as f32 * 0.91).sin()).collect();
    let (_, grads) = weighted_sum_and_grads(&net, &x, segs, steps, &c, dropout);
    sequence::assert_central_differences(&net.params, &grads, |params| {
        let moved = LstmNet {
            dims: net.dims.clone(),
            params: params.to_vec(),
        };
        weighted_sum_and_grads(&moved, &x, segs, steps, &c, dropout).0
    });
}

#[test]
fn the_backward_pass_is_the_central_difference_of_every_parameter() {
    central_differences_agree(vec![5, 4], vec![4], None);
}

#[test]
fn so_it_is_for_one_embedding_layer_and_two_head_layers() {
    // the head's tensors start after 2 per embedding layer and the LSTM's 3: a depth other
    // than 2 tells 2·layers from 2 + layers
    central_differences_agree(vec![4], vec![3, 2], None);
}

#[test]
fn with_dropout_the_backward_pass_follows_the_masks_of_its_forward_pass() {
    central_differences_agree(vec![5, 4], vec![4], Some((0.3, 9)));
}

#[test]
fn a_reward_reads_only_its_step_and_the_steps_before_it() {
    let model = NmrReward::new(small(), 2, 1, &mut Rng::seed_from_u64(2)).unwrap();
    sequence::assert_causal(|x, segs, steps| model.net().forward(x, segs, steps, None).unwrap().0);
}

/// The numbers of tests/fixtures/nmr_forward.json, written by make_nmr_fixture.py.
#[derive(serde::Deserialize)]
struct Fixture {
    dims: (usize, Vec<usize>, usize, Vec<usize>),
    segments: usize,
    steps: usize,
    params: Vec<Vec<f32>>,
    x: Vec<f32>,
    rewards: Vec<f64>,
    hidden: Vec<f64>,
}

#[test]
fn the_forward_pass_is_the_numpy_scripts_lstm_written_out_plainly() {
    let text = include_str!(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../tests/fixtures/nmr_forward.json"
    ));
    let f: Fixture = serde_json::from_str(text).unwrap();
    let (input, embed, hidden, head) = f.dims;
    let dims = Dims {
        input,
        embed,
        hidden,
        head,
    };
    let shapes = dims.shapes();
    let mut net = LstmNet::new(dims, &mut Rng::seed_from_u64(0));
    assert_eq!(f.params.len(), shapes.len());
    for (p, s) in f.params.iter().zip(&shapes) {
        assert_eq!(p.len(), s.iter().product::<usize>());
    }
    net.params = f.params;
    let (r, trace) = net.forward(&f.x, f.segments, f.steps, None).unwrap();
    for (k, (got, want)) in r.iter().zip(&f.rewards).enumerate() {
        assert!(
            (*got as f64 - want).abs() < 1e-5,
            "reward {k}: {got} against {want}"
        );
    }
    for (k, (got, want)) in trace.hiddens.iter().zip(&f.hidden).enumerate() {
        assert!(
            (*got as f64 - want).abs() < 1e-6,
            "h {k}: {got} against {want}"
        );
    }
}

#[test]
fn bradley_terry_steps_raise_the_preferred_segments_return() {
    let mut model = NmrReward::new(small(), 2, 1, &mut Rng::seed_from_u64(3)).unwrap();
    let data = pairs(6, &[1.0, 0.0, 1.0, 0.5], 0.0);
    let first = model.train_step(&data).unwrap();
    let mut last = first;
    for _ in 0..200 {
        last = model.train_step(&data).unwrap();
    }
    assert!(last < 0.5 * first, "loss {first} → {last}");
    let (e, z) = model.pair_logits(&data).unwrap();
    assert_eq!((e, z.len()), (1, 4));
    assert!(
        z[0] > 1.0 && z[1] < -1.0 && z[2] > 1.0 && z[3].abs() < 1.0,
        "{z:?}"
    );
    // the reported loss is the mean BCE of these logits (before the step it reports)
    let bce: f64 = z
        .iter()
        .zip(data.label.iter())
        .map(|(z, y)| (z.max(0.0) + (-z.abs()).exp().ln_1p() - y * z) as f64)
        .sum::<f64>()
        / 4.0;
    let next = model.train_step(&data).unwrap();
    assert!((next - bce).abs() < 1e-6, "{next} against {bce}");
}

#[test]
fn td_rewards_read_segment_prefixes_and_replay_rows_alone() {
    let model = NmrReward::new(small(), 2, 1, &mut Rng::seed_from_u64(4)).unwrap();
    let data = pairs(5, &[1.0, 0.0], 0.3);
    let flat = crate::flatten::flatten(Some(&data), None);
    let sa = flat.obs_action();
    let r = model.rewards(&flat, &sa).unwrap();
    // the S − 1 = 4 transitions of each segment get the rewards of the segment's first 4 steps
    let (all, _) = segment_steps(&data);
    let (full, _) = model.net().forward(&all, 4, 5, None).unwrap();
    for seg in 0..4 {
        for t in 0..4 {
            assert!((r[seg * 4 + t] - full[seg * 5 + t]).abs() < 1e-6);
        }
    }
    let replay = ipl_core::Transitions {
        obs: ndarray::Array2::zeros((3, 2)),
        action: ndarray::Array2::zeros((3, 1)),
        next_obs: ndarray::Array2::zeros((3, 2)),
        discount: Array1::from_elem(3, 0.99),
        reward: None,
        window: None,
    };
    // replay rows after the segments' rows: each the network on its one step alone
    let mixed = crate::flatten::flatten(Some(&data), Some(&replay));
    let r = model.rewards(&mixed, &mixed.obs_action()).unwrap();
    let (alone, _) = model.net().forward(&[0.0; 3], 1, 1, None).unwrap();
    assert_eq!(r.len(), 16 + 3);
    assert!(r[16..].iter().all(|v| (v - alone[0]).abs() < 1e-7));
    assert_eq!(r[..16], model.rewards(&flat, &sa).unwrap()[..]);
}

#[test]
fn a_config_without_widths_or_with_a_bad_rate_is_refused_by_field() {
    let refused = |cfg: NmrConfig, field: &str| {
        let err = cfg.validate().unwrap_err().to_string();
        assert!(err.contains(field), "{err}");
    };
    let base = NmrConfig::default;
    refused(
        NmrConfig {
            embed: vec![],
            ..base()
        },
        "reward.embed",
    );
    refused(
        NmrConfig {
            hidden: 0,
            ..base()
        },
        "reward.hidden",
    );
    refused(
        NmrConfig {
            head: vec![0],
            ..base()
        },
        "reward.head",
    );
    refused(
        NmrConfig {
            dropout: 1.0,
            ..base()
        },
        "reward.dropout",
    );
    // positive and finite: 0 and ∞ fail one test each
    for lr in [-1.0, 0.0, f64::INFINITY] {
        refused(NmrConfig { lr, ..base() }, "reward.lr");
    }
}
