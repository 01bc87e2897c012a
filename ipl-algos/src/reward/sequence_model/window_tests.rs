//! Replay transitions read through their windows (`sampler.replay_window`): PT masks a
//! window's padding out (the output of the trajectory's steps alone), NMR reads the zeros as
//! steps, as the Preference Transformer code's relabelling does; a trained network's window
//! rewards come from a pass over each window alone, cached.

use super::*;
use crate::flatten::flatten;
use crate::reward::sequence::test_pairs as pairs;
use crate::reward::{NmrConfig, NmrReward, PtConfig, PtReward};
use ipl_core::{Transitions, Windows};
use ndarray::{s, Array1, Array2, Array3};

/// One trajectory of 6 `[s (2), a (1)]` steps: segment 1 of the first test pair.
fn trajectory() -> Vec<f32> {
    segment_steps(&pairs(6, &[1.0], 0.2)).0[..6 * 3].to_vec()
}

/// The replay transitions at every step of [`trajectory`], each with its window of `w` steps
/// (left-padded with zero rows near the start), flattened as a TD batch.
fn windows(w: usize) -> Flat {
    let rows = trajectory();
    let n = rows.len() / 3;
    let mut obs = Array3::zeros((n, w, 2));
    let mut action = Array3::zeros((n, w, 1));
    let mut valid = Vec::new();
    for i in 0..n {
        let v = (i + 1).min(w);
        for (t, row) in rows[(i + 1 - v) * 3..(i + 1) * 3].chunks(3).enumerate() {
            let at = w - v + t;
            obs.slice_mut(s![i, at, ..])
                .assign(&ndarray::arr1(&row[..2]));
            action[[i, at, 0]] = row[2];
        }
        valid.push(v);
    }
    let at = |k: usize| Array2::from_shape_fn((n, 2), |(i, j)| rows[i * 3 + j] + k as f32);
    let t = Transitions {
        obs: at(0),
        action: Array2::from_shape_fn((n, 1), |(i, _)| rows[i * 3 + 2]),
        next_obs: at(1),
        discount: Array1::from_elem(n, 0.99),
        reward: None,
        window: Some(Windows { obs, action, valid }),
    };
    t.validate().unwrap();
    flatten(None, Some(&t))
}

/// The matmul kernel sums in another order for another number of rows.
fn assert_close(a: &[f32], b: &[f32]) {
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(b) {
        assert!((x - y).abs() <= 1e-5 * (1.0 + y.abs()), "{x} against {y}");
    }
}

/// `cfg`'s model for 2-wide observations and 1-wide actions, trained for two steps (so that
/// its biases are not zero and a zero row moves NMR's LSTM).
fn trained<C: SequenceSpec>(cfg: C) -> SequenceReward<C> {
    let mut model = SequenceReward::new(cfg, 2, 1, &mut Rng::seed_from_u64(7)).unwrap();
    for _ in 0..2 {
        model.train_step(&pairs(5, &[1.0, 0.0], 0.0)).unwrap();
    }
    model
}

fn nmr(reward_steps: u64) -> NmrReward {
    trained(NmrConfig {
        reward_steps,
        ..crate::reward::nmr::tests::small()
    })
}

fn pt(reward_steps: u64) -> PtReward {
    trained(PtConfig {
        reward_steps,
        ..crate::reward::pt::tests::tiny()
    })
}

/// Rewards of the transitions of [`windows`]`(w)`, and the last output of a pass over each
/// window's `rows(window, valid)`.
fn read<C: SequenceSpec>(
    model: &SequenceReward<C>,
    w: usize,
    rows: impl Fn(&[f32], usize) -> Vec<f32>,
) -> (Vec<f32>, Vec<f32>) {
    let flat = windows(w);
    let got = model.rewards(&flat, &flat.obs_action()).unwrap();
    let win = flat.replay_window.as_ref().unwrap();
    let alone = win
        .sa
        .chunks_exact(w * 3)
        .zip(&win.valid)
        .map(|(window, &v)| model.last(&rows(window, v), 3).unwrap())
        .collect();
    (got, alone)
}

#[test]
fn pt_reads_a_window_through_its_trajectory_steps_alone() {
    let model = pt(100);
    let (got, alone) = read(&model, 4, |window, v| window[(4 - v) * 3..].to_vec());
    assert_close(&got, &alone);
    // the first four windows are the trajectory's prefixes: the pass over the trajectory
    let whole = model.pass(&trajectory(), 1, 6).unwrap();
    assert_close(&got[..4], &whole[..4]);
    // the later ones start inside it, and read another context
    assert!((got[5] - whole[5]).abs() > 1e-4, "{} {}", got[5], whole[5]);
    // the padded rows themselves, read as steps, give other rewards
    let (_, padded) = read(&model, 4, |window, _| window.to_vec());
    assert!(
        (got[0] - padded[0]).abs() > 1e-4,
        "{} {}",
        got[0],
        padded[0]
    );
}

#[test]
fn nmr_reads_a_windows_zero_padding_as_steps() {
    let model = nmr(100);
    let (got, padded) = read(&model, 4, |window, _| window.to_vec());
    assert_close(&got, &padded);
    let whole = model.pass(&trajectory(), 1, 6).unwrap();
    // the full windows from the trajectory's start agree with the pass over it; the padded
    // ones do not, since the zero rows move the LSTM first
    assert_close(&got[3..4], &whole[3..4]);
    assert!((got[0] - whole[0]).abs() > 1e-5, "{} {}", got[0], whole[0]);
}

#[test]
fn a_trained_network_caches_each_windows_own_pass() {
    for trained in [true, false] {
        let steps = if trained { 2 } else { 100 };
        let model = pt(steps);
        assert_eq!(model.trained(), trained);
        let (got, alone) = read(&model, 4, |window, v| window[(4 - v) * 3..].to_vec());
        let cached = model.frozen.windows.lock().unwrap().len();
        if trained {
            // bit for bit: the same pass over the same rows
            assert_eq!(got, alone);
            assert_eq!(cached, 6);
            assert_eq!(read(&model, 4, |w, _| w.to_vec()).0, got);
            assert_eq!(model.frozen.windows.lock().unwrap().len(), 6);
        } else {
            assert_close(&got, &alone);
            assert_eq!(cached, 0);
        }
    }
    // windows of three steps are new entries
    let model = nmr(2);
    read(&model, 4, |window, _| window.to_vec());
    read(&model, 3, |window, _| window.to_vec());
    assert_eq!(model.frozen.windows.lock().unwrap().len(), 12);
}

#[test]
fn a_window_past_the_longest_segment_pt_reads_is_refused() {
    let model = pt(100);
    // tiny() reads at most 8 steps
    let flat = windows(9);
    let err = model.rewards(&flat, &flat.obs_action()).unwrap_err();
    assert!(matches!(err, IplError::Shape { .. }), "{err}");
}

#[test]
fn a_full_window_cache_computes_new_windows_without_keeping_them() {
    let mut model = pt(2);
    // 5 floats an entry: room for three of the six windows
    model.frozen.capacity = 15;
    let (got, alone) = read(&model, 4, |window, v| window[(4 - v) * 3..].to_vec());
    assert_eq!(got, alone);
    assert_eq!(model.frozen.windows.lock().unwrap().len(), 3);
    assert_eq!(read(&model, 4, |w, _| w.to_vec()).0, got);
    assert_eq!(model.frozen.windows.lock().unwrap().len(), 3);
}

#[test]
fn windows_of_one_length_are_read_in_one_pass_while_the_network_trains() {
    // NMR reads every window whole: one pass over all six, bit for bit
    let model = nmr(100);
    let flat = windows(4);
    let win = flat.replay_window.as_ref().unwrap();
    let batch = model.pass(&win.sa, 6, 4).unwrap();
    let last: Vec<f32> = batch.chunks_exact(4).map(|r| r[3]).collect();
    assert_eq!(model.rewards(&flat, &flat.obs_action()).unwrap(), last);
    // PT's full windows (the last three) in one pass too, the shorter ones each in its own
    let model = pt(100);
    let got = model.rewards(&flat, &flat.obs_action()).unwrap();
    let full = model.pass(&win.sa[3 * 12..], 3, 4).unwrap();
    let last: Vec<f32> = full.chunks_exact(4).map(|r| r[3]).collect();
    assert_eq!(got[3..], last[..]);
}
