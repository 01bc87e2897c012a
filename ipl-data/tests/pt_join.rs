//! The Preference Transformer and Uni-RLHF joins agree, value for value, with what Python
//! computes from the same files (`scripts/make_pt_fixture.py` implements d4rl's
//! `qlearning_dataset` and PT's `load_queries_with_indices`), and robomimic's episode view with
//! the reference's. The fixtures are generated in a temporary folder; without a Python that has
//! numpy and h5py the tests print why and skip.
#![cfg(feature = "hdf5")]

mod common;

use ipl_data::{
    read_d4rl_qlearning, read_human_labels, read_preferences_npz, read_robomimic,
    read_robomimic_demos, read_transitions_npz, JoinOptions, PreferenceDataset, RobomimicOptions,
};

const SEGMENT: usize = 8;

fn fixtures(test: &str) -> Option<tempfile::TempDir> {
    let py = common::python(test)?;
    let dir = tempfile::tempdir().unwrap();
    common::make_fixtures(&py, dir.path(), SEGMENT);
    Some(dir)
}

fn assert_same(got: &PreferenceDataset, want: &PreferenceDataset) {
    assert_eq!(got.obs_1().shape(), want.obs_1().shape());
    assert_eq!(got.action_1().shape(), want.action_1().shape());
    assert_eq!(got.label(), want.label());
    assert_eq!(got.obs_1(), want.obs_1());
    assert_eq!(got.obs_2(), want.obs_2());
    assert_eq!(got.action_1(), want.action_1());
    assert_eq!(got.action_2(), want.action_2());
}

#[test]
fn pt_join_matches_python_and_the_raw_rows_index_by_index() {
    let _children = common::spawning();
    let Some(dir) = fixtures("pt_join_matches_python_and_the_raw_rows_index_by_index") else {
        return;
    };
    let d4rl = dir.path().join("d4rl.hdf5");
    let view = read_d4rl_qlearning(&d4rl).unwrap();
    // 400 raw rows, 6 timeouts among rows 0..399, row 399 never included: 393 rows.
    assert_eq!(view.len(), 393);
    let labels = read_human_labels(dir.path().join("pt")).unwrap();
    assert_eq!((labels.len(), labels.indices_1.len()), (40, 60));
    assert_eq!(labels.segment_len, Some(SEGMENT));

    let train = view.join(&labels, &JoinOptions::default()).unwrap();
    assert_same(
        &train,
        &read_preferences_npz(dir.path().join("expected_pt_train.npz")).unwrap(),
    );
    let eval = view
        .join(
            &labels,
            &JoinOptions {
                num_query: Some(4),
                ..Default::default()
            },
        )
        .unwrap();
    assert_same(
        &eval,
        &read_preferences_npz(dir.path().join("expected_pt_eval.npz")).unwrap(),
    );

    // Independently of Python: the script's observation pattern is obs[raw, k] = 4·raw + k/4,
    // so each segment step must hold the raw row the qlearning index maps to, and that raw row
    // must be the k-th row that is not a timeout.
    let timeouts = [49usize, 99, 173, 223, 321, 371];
    let raw_of = |q: usize| {
        let mut seen = 0;
        (0..399)
            .find(|r| {
                if timeouts.contains(r) {
                    return false;
                }
                seen += 1;
                seen == q + 1
            })
            .unwrap()
    };
    for q in 0..train.len() {
        for t in 0..SEGMENT {
            for (obs, starts) in [
                (train.obs_1(), &labels.indices_1),
                (train.obs_2(), &labels.indices_2),
            ] {
                let raw = raw_of(starts[q] + t);
                assert_eq!(view.source_rows[starts[q] + t], raw);
                for k in 0..3 {
                    assert_eq!(
                        obs[[q, t, k]],
                        4.0 * raw as f32 + 0.25 * k as f32,
                        "query {q} step {t} column {k}"
                    );
                }
            }
        }
    }
    let max = train
        .action_1()
        .iter()
        .chain(train.action_2().iter())
        .fold(0.0f32, |m, a| m.max(a.abs()));
    assert_eq!(max, 0.999, "the ±1.2 actions are clipped to PT's 0.999");
}

#[test]
fn uni_rlhf_join_matches_python() {
    let _children = common::spawning();
    let Some(dir) = fixtures("uni_rlhf_join_matches_python") else {
        return;
    };
    let view = read_d4rl_qlearning(dir.path().join("d4rl.hdf5")).unwrap();
    let labels = read_human_labels(dir.path().join("uni")).unwrap();
    assert_eq!((labels.len(), labels.segment_len), (30, Some(SEGMENT)));
    let got = view.join(&labels, &JoinOptions::default()).unwrap();
    assert_same(
        &got,
        &read_preferences_npz(dir.path().join("expected_uni.npz")).unwrap(),
    );
}

#[test]
fn robomimic_follows_h5py_key_order_and_the_reference_episode_view() {
    let _children = common::spawning();
    let Some(dir) = fixtures("robomimic_follows_h5py_key_order_and_the_reference_episode_view")
    else {
        return;
    };
    let file = dir.path().join("robomimic.hdf5");
    let opts = RobomimicOptions {
        obs_keys: ["object", "robot0_joint_pos", "robot0_eef_pos"]
            .map(String::from)
            .to_vec(),
        gamma: 0.99,
    };
    let order = std::fs::read_to_string(dir.path().join("expected_robomimic_order.txt")).unwrap();
    let demos = read_robomimic_demos(&file, &opts).unwrap();
    let names: Vec<&str> = demos.iter().map(|d| d.name.as_str()).collect();
    assert_eq!(names, order.lines().collect::<Vec<_>>());
    assert_eq!(&names[..4], ["demo_0", "demo_1", "demo_10", "demo_11"]);

    let view = read_robomimic(&file, &opts).unwrap();
    let want = read_transitions_npz(dir.path().join("expected_robomimic.npz")).unwrap();
    let t = &view.transitions;
    assert_eq!(t.obs(), want.obs());
    assert_eq!(t.next_obs(), want.next_obs());
    assert_eq!(t.action(), want.action());
    assert_eq!(t.reward(), want.reward());
    assert_eq!(t.discount(), want.discount());
    assert_eq!(t.obs_dim(), 9);
    // The default key order names keys this file lacks: the error says which and where.
    let err = read_robomimic(&file, &RobomimicOptions::default()).unwrap_err();
    let msg = err.to_string();
    assert!(
        msg.contains("data/demo_0/obs/robot0_joint_pos_cos") && msg.contains("missing"),
        "{msg}"
    );
}
