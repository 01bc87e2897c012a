//! Sampler behaviour: determinism, epoch structure, subsample windows, replay rows and config
//! validation.

use ipl_core::{Batch, IplError};
use ipl_data::{Episode, PreferenceDataset, Sampler, SamplerConfig, TransitionDataset};
use ndarray::{s, Array, Array1};
use std::collections::{BTreeMap, BTreeSet};

/// Observations encode where they came from: `[pair, step, segment]`, so a batch tells which
/// pair and which window it holds.
fn prefs(n: usize, l: usize) -> PreferenceDataset {
    let obs =
        |seg: f32| Array::from_shape_fn((n, l, 3), move |(i, t, k)| [i as f32, t as f32, seg][k]);
    let act = |seg: f32| {
        Array::from_shape_fn((n, l, 2), move |(i, t, k)| {
            seg * 1e-3 * (i * l + t + k) as f32 - 0.5
        })
    };
    let label = Array1::from_shape_fn(n, |i| [0.0, 0.5, 1.0][i % 3]);
    PreferenceDataset::new(obs(1.0), act(1.0), obs(2.0), act(2.0), label).unwrap()
}

/// One episode of `t` steps whose observation row r is `[r, r, r]`, action `[r/1000, −r/1000]`.
fn replay(t: usize) -> TransitionDataset {
    let ep = Episode {
        obs: Array::from_shape_fn((t + 1, 3), |(r, _)| r as f32),
        action: Array::from_shape_fn(
            (t, 2),
            |(r, k)| if k == 0 { 1.0 } else { -1.0 } * r as f32 / 1e3,
        ),
        reward: Array1::from_shape_fn(t, |r| 10.0 * r as f32),
        terminal: true,
        success: false,
    };
    TransitionDataset::from_episodes(&[ep], 0.99).unwrap()
}

fn cfg(pref_batch: usize, replay_batch: usize, subsample: Option<usize>) -> SamplerConfig {
    SamplerConfig {
        pref_batch,
        replay_batch,
        subsample,
        discount: 0.99,
        replay_window: None,
    }
}

fn draw(sampler: &mut Sampler, k: usize) -> Vec<Batch> {
    (0..k).map(|_| sampler.next_batch()).collect()
}

fn pair_ids(b: &Batch) -> Vec<usize> {
    let p = b.preference.as_ref().unwrap();
    (0..p.pairs())
        .map(|j| p.obs_1[[j, 0, 0]] as usize)
        .collect()
}

#[test]
fn same_seed_gives_the_same_batches_and_other_seeds_differ() {
    let make = |seed| {
        Sampler::new(
            Some(prefs(20, 10)),
            Some(replay(50)),
            cfg(4, 16, Some(5)),
            seed,
        )
        .unwrap()
    };
    let a = draw(&mut make(7), 25);
    let b = draw(&mut make(7), 25);
    let c = draw(&mut make(8), 25);
    assert_eq!(a, b);
    assert_ne!(a, c);
    for batch in &a {
        batch.validate().unwrap();
    }
}

#[test]
fn preference_batches_do_not_depend_on_the_replay_source() {
    let with = draw(
        &mut Sampler::new(
            Some(prefs(20, 10)),
            Some(replay(50)),
            cfg(4, 16, Some(5)),
            3,
        )
        .unwrap(),
        12,
    );
    let without = draw(
        &mut Sampler::new(Some(prefs(20, 10)), None, cfg(4, 16, Some(5)), 3).unwrap(),
        12,
    );
    for (w, wo) in with.iter().zip(&without) {
        assert_eq!(w.preference, wo.preference);
        assert!(w.replay.is_some());
        // D_o = D_p: no replay part, the learners use segment transitions only.
        assert!(wo.replay.is_none());
    }
}

#[test]
fn epochs_visit_every_pair_once_and_end_with_a_short_batch() {
    let mut sampler = Sampler::new(Some(prefs(100, 4)), None, cfg(8, 1, None), 11).unwrap();
    assert_eq!(sampler.epochs(), 0);
    let mut orders = Vec::new();
    for epoch in 1..=3u64 {
        let batches = draw(&mut sampler, 13);
        assert_eq!(sampler.epochs(), epoch);
        let sizes: Vec<usize> = batches.iter().map(|b| pair_ids(b).len()).collect();
        assert_eq!(
            sizes,
            [vec![8; 12], vec![4]].concat(),
            "100 pairs / 8 → 12 × 8 + 4"
        );
        let order: Vec<usize> = batches.iter().flat_map(pair_ids).collect();
        let seen: BTreeSet<usize> = order.iter().copied().collect();
        assert_eq!(
            seen,
            (0..100).collect(),
            "each pair exactly once in epoch {epoch}"
        );
        assert_eq!(order.len(), 100);
        // Labels travel with their pairs.
        for b in &batches {
            let p = b.preference.as_ref().unwrap();
            for (j, &i) in pair_ids(b).iter().enumerate() {
                assert_eq!(p.label[j], [0.0, 0.5, 1.0][i % 3]);
            }
        }
        orders.push(order);
    }
    assert_ne!(orders[0], orders[1], "each epoch reshuffles");
    assert_ne!(
        orders[0],
        (0..100).collect::<Vec<_>>(),
        "the first epoch is shuffled too"
    );
}

#[test]
fn windows_cover_every_start_and_are_shared_within_a_batch() {
    let (n, l, sub) = (12, 10, 4);
    let data = prefs(n, l);
    let mut sampler = Sampler::new(Some(data.clone()), None, cfg(5, 1, Some(sub)), 5).unwrap();
    let mut starts = BTreeMap::<usize, usize>::new();
    for b in draw(&mut sampler, 600) {
        let p = b.preference.unwrap();
        assert_eq!(p.segment_len(), sub);
        assert_eq!(p.discount, 0.99);
        let start = p.obs_1[[0, 0, 1]] as usize;
        *starts.entry(start).or_default() += 1;
        for j in 0..p.pairs() {
            let i = p.obs_1[[j, 0, 0]] as usize;
            let window = s![i, start..start + sub, ..];
            // Same start for every pair and for both segments of a pair.
            assert_eq!(p.obs_1.slice(s![j, .., ..]), data.obs_1().slice(window));
            assert_eq!(p.obs_2.slice(s![j, .., ..]), data.obs_2().slice(window));
            assert_eq!(
                p.action_1.slice(s![j, .., ..]),
                data.action_1().slice(window)
            );
            assert_eq!(
                p.action_2.slice(s![j, .., ..]),
                data.action_2().slice(window)
            );
        }
    }
    // docs/algorithm.md D4: all L − s + 1 = 7 windows, including the last (start 6).
    assert_eq!(
        starts.keys().copied().collect::<Vec<_>>(),
        (0..=l - sub).collect::<Vec<_>>()
    );
    assert!(
        starts.values().all(|&c| c > 50),
        "roughly uniform: {starts:?}"
    );
}

#[test]
fn no_subsample_and_full_length_subsample_keep_whole_segments() {
    let data = prefs(6, 5);
    for sub in [None, Some(5)] {
        let mut sampler = Sampler::new(Some(data.clone()), None, cfg(6, 1, sub), 1).unwrap();
        for b in draw(&mut sampler, 5) {
            let p = b.preference.unwrap();
            assert_eq!(p.segment_len(), 5);
            for j in 0..p.pairs() {
                let i = p.obs_1[[j, 0, 0]] as usize;
                assert_eq!(
                    p.obs_2.slice(s![j, .., ..]),
                    data.obs_2().slice(s![i, .., ..])
                );
            }
        }
    }
}

#[test]
fn replay_batches_are_dataset_rows_drawn_with_replacement() {
    let data = replay(30);
    let mut sampler = Sampler::new(None, Some(data.clone()), cfg(1, 64, None), 9).unwrap();
    let mut seen = BTreeSet::new();
    let mut repeated = false;
    for b in draw(&mut sampler, 20) {
        assert!(b.preference.is_none());
        let t = b.replay.unwrap();
        t.validate().unwrap();
        assert_eq!(t.len(), 64);
        let mut in_batch = BTreeSet::new();
        for j in 0..t.len() {
            let r = t.obs[[j, 0]] as usize;
            assert!(r < data.len());
            assert_eq!(t.obs.row(j), data.obs().row(r));
            assert_eq!(t.action.row(j), data.action().row(r));
            assert_eq!(t.next_obs.row(j), data.next_obs().row(r));
            assert_eq!(t.discount[j], data.discount()[r]);
            assert_eq!(t.reward.as_ref().unwrap()[j], data.reward()[r]);
            repeated |= !in_batch.insert(r);
            seen.insert(r);
        }
    }
    assert!(
        repeated,
        "64 draws from 30 rows must repeat (with replacement)"
    );
    assert_eq!(seen.len(), 30, "every row is reachable");
}

#[test]
fn capacity_limits_the_pairs_the_sampler_sees() {
    let data = prefs(50, 4).with_capacity(10).unwrap();
    let mut sampler = Sampler::new(Some(data), None, cfg(4, 1, None), 2).unwrap();
    let ids: BTreeSet<usize> = draw(&mut sampler, 30).iter().flat_map(pair_ids).collect();
    assert_eq!(ids, (0..10).collect());
}

fn config_error(
    prefs_: Option<PreferenceDataset>,
    replay_: Option<TransitionDataset>,
    c: SamplerConfig,
) -> IplError {
    Sampler::new(prefs_, replay_, c, 0).expect_err("invalid config must be rejected")
}

fn assert_field(err: IplError, want: &str) {
    match &err {
        IplError::InvalidConfig { field, .. } => assert_eq!(field, want, "{err}"),
        other => panic!("expected InvalidConfig on {want}, got {other:?}"),
    }
}

#[test]
fn invalid_configs_are_rejected_naming_the_field() {
    let p = || Some(prefs(4, 6));
    let r = || Some(replay(10));
    assert_field(
        config_error(p(), None, cfg(0, 1, None)),
        "sampler.pref_batch",
    );
    assert_field(
        config_error(None, r(), cfg(1, 0, None)),
        "sampler.replay_batch",
    );
    assert_field(
        config_error(p(), None, cfg(1, 1, Some(1))),
        "sampler.subsample",
    );
    let err = config_error(p(), None, cfg(1, 1, Some(7)));
    assert!(
        err.to_string().contains("2..=6") && err.to_string().contains("got 7"),
        "{err}"
    );
    assert_field(err, "sampler.subsample");
    for bad in [1.5, -0.1, f32::NAN] {
        let c = SamplerConfig {
            discount: bad,
            ..cfg(1, 1, None)
        };
        assert_field(config_error(p(), r(), c), "sampler.discount");
    }
    assert_field(config_error(None, None, cfg(1, 1, None)), "sampler");

    // Widths that disagree between D_p and D_o.
    let other = TransitionDataset::from_episodes(
        &[Episode {
            obs: Array::zeros((3, 5)),
            action: Array::zeros((2, 2)),
            reward: Array1::zeros(2),
            terminal: false,
            success: false,
        }],
        0.9,
    )
    .unwrap();
    let err = config_error(p(), Some(other), cfg(1, 1, None));
    assert!(matches!(err, IplError::Shape { .. }), "{err:?}");

    // A batch size of zero for a source that is absent is irrelevant.
    assert!(Sampler::new(None, r(), cfg(0, 4, None), 0).is_ok());
    assert!(Sampler::new(p(), None, cfg(4, 0, Some(2)), 0).is_ok());
}

#[test]
fn config_deserialises_strictly() {
    let c: SamplerConfig =
        serde_json::from_str(r#"{"pref_batch": 8, "replay_batch": 256, "discount": 0.99}"#)
            .unwrap();
    assert_eq!(
        c,
        SamplerConfig {
            subsample: None,
            ..cfg(8, 256, None)
        }
    );
    let back: SamplerConfig =
        serde_json::from_str(&serde_json::to_string(&cfg(8, 256, Some(64))).unwrap()).unwrap();
    assert_eq!(back.subsample, Some(64));
    let err = serde_json::from_str::<SamplerConfig>(
        r#"{"pref_batch": 8, "replay_batch": 256, "discount": 0.99, "subsample_size": 64}"#,
    )
    .unwrap_err();
    assert!(err.to_string().contains("subsample_size"), "{err}");
}

#[test]
fn restored_state_continues_the_exact_batch_sequence() {
    // Mid-epoch, with subsampling and replay: the restored sampler must match bit for bit.
    let mut a = Sampler::new(Some(prefs(10, 6)), Some(replay(30)), cfg(3, 5, Some(4)), 7).unwrap();
    draw(&mut a, 5);
    let st = a.state();
    let json = serde_json::to_string(&st).unwrap();
    let want = draw(&mut a, 9);
    let mut b = Sampler::new(Some(prefs(10, 6)), Some(replay(30)), cfg(3, 5, Some(4)), 7).unwrap();
    b.restore(&serde_json::from_str(&json).unwrap()).unwrap();
    assert_eq!(b.epochs(), 2);
    let got = draw(&mut b, 9);
    assert_eq!(want, got);

    // A state from a differently shaped sampler is refused and leaves it unchanged.
    let mut c = Sampler::new(Some(prefs(8, 6)), Some(replay(30)), cfg(3, 5, Some(4)), 7).unwrap();
    let err = c.restore(&st).unwrap_err();
    assert!(matches!(err, IplError::InvalidConfig { .. }), "{err:?}");
    let mut d = Sampler::new(Some(prefs(10, 6)), None, cfg(3, 5, Some(4)), 7).unwrap();
    assert!(d.restore(&st).is_err());
}

#[test]
fn replay_windows_end_at_each_sampled_transition() {
    let c = SamplerConfig {
        replay_window: Some(4),
        ..cfg(2, 16, None)
    };
    let mut sampler = Sampler::new(Some(prefs(6, 5)), Some(replay(10)), c, 3).unwrap();
    for b in draw(&mut sampler, 5) {
        let r = b.replay.as_ref().unwrap();
        r.validate().unwrap();
        let w = r.window.as_ref().unwrap();
        for i in 0..r.len() {
            // row r of the one episode: obs [r, r, r]; its window holds rows r − v + 1 ..= r
            let row = r.obs[[i, 0]] as usize;
            assert_eq!(w.valid[i], (row + 1).min(4));
            assert_eq!(w.obs.slice(s![i, 3, ..]), r.obs.row(i));
            assert_eq!(w.action.slice(s![i, 3, ..]), r.action.row(i));
            for t in 4 - w.valid[i]..4 {
                assert_eq!(w.obs[[i, t, 0]] as usize, row + t - 3);
            }
        }
    }
    // the same seed gives the same windows; without the field, none
    let c = SamplerConfig {
        replay_window: Some(4),
        ..cfg(2, 16, None)
    };
    let again = draw(
        &mut Sampler::new(Some(prefs(6, 5)), Some(replay(10)), c, 3).unwrap(),
        5,
    );
    let plain = draw(
        &mut Sampler::new(Some(prefs(6, 5)), Some(replay(10)), cfg(2, 16, None), 3).unwrap(),
        5,
    );
    for (a, p) in again.iter().zip(&plain) {
        let (ra, rp) = (a.replay.as_ref().unwrap(), p.replay.as_ref().unwrap());
        assert_eq!(ra.obs, rp.obs);
        assert!(ra.window.is_some() && rp.window.is_none());
    }
}

#[test]
fn a_replay_window_of_zero_steps_or_without_replay_data_is_refused() {
    for (replay_data, window) in [(Some(replay(10)), 0), (None, 4)] {
        let c = SamplerConfig {
            replay_window: Some(window),
            ..cfg(2, 16, None)
        };
        let err = Sampler::new(Some(prefs(6, 5)), replay_data, c, 3).unwrap_err();
        assert!(
            matches!(&err, IplError::InvalidConfig { field, .. } if field == "sampler.replay_window"),
            "{err}"
        );
    }
}
