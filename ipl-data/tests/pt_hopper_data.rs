//! The shipped Preference Transformer labels for hopper-medium-expert load with the counts and
//! shapes documented in shared/data/README.md.

use ipl_data::{read_preferences_npz, write_preferences_npz, LabelCounts};
use ndarray::s;
use std::path::PathBuf;

/// The shared `data` folder: `$IPL_SHARED_DATA`, or `shared/data` next to the workspace.
fn shared_data() -> PathBuf {
    std::env::var_os("IPL_SHARED_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../shared/data")))
}

fn hopper_file(name: &str) -> PathBuf {
    let path = shared_data()
        .join("preference_transformer/hopper-medium-expert-v2")
        .join(name);
    assert!(
        path.is_file(),
        "test data not found at {} (set IPL_SHARED_DATA to the shared `data` folder)",
        path.display()
    );
    path
}

#[test]
fn hopper_medium_expert_human_train_has_documented_shape_and_labels() {
    let d = read_preferences_npz(hopper_file("num100_human_train.npz")).unwrap();
    assert_eq!(
        (d.len(), d.segment_len(), d.obs_dim(), d.act_dim()),
        (100, 100, 11, 3)
    );
    assert_eq!(d.obs_2().shape(), &[100, 100, 11]);
    assert_eq!(d.action_2().shape(), &[100, 100, 3]);
    assert_eq!(
        d.label_counts(),
        LabelCounts {
            zero: 32,
            half: 28,
            one: 40,
            other: 0
        }
    );
    let max_abs = d
        .action_1()
        .iter()
        .chain(d.action_2().iter())
        .fold(0.0f32, |m, a| m.max(a.abs()));
    // The PT files were clipped to ±0.999 before saving; our ±(1 − 1e-5) clip leaves them alone.
    assert!(max_abs <= 0.999 + 1e-6, "max |action| = {max_abs}");
    assert!(
        max_abs > 0.99,
        "actions should reach the PT clip, max = {max_abs}"
    );
}

#[test]
fn hopper_eval_file_is_the_last_tenth_of_train() {
    // docs/algorithm.md §5.4: the eval split is train[90:100], labels identical.
    let train = read_preferences_npz(hopper_file("num100_human_train.npz")).unwrap();
    let eval = read_preferences_npz(hopper_file("num100_human_eval.npz")).unwrap();
    assert_eq!(eval.len(), 10);
    assert_eq!(eval.obs_1(), &train.obs_1().slice(s![90.., .., ..]));
    assert_eq!(eval.action_2(), &train.action_2().slice(s![90.., .., ..]));
    assert_eq!(eval.label(), &train.label().slice(s![90..]));
}

#[test]
fn hopper_data_survives_a_float32_round_trip() {
    let d = read_preferences_npz(hopper_file("num100_human_train.npz")).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("hopper_f32.npz");
    write_preferences_npz(&path, &d).unwrap();
    assert_eq!(read_preferences_npz(&path).unwrap(), d);
}
