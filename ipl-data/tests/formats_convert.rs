//! `inspect` and `convert` (what `ipl data inspect|convert` run): format detection, the facts
//! printed, and conversions between the formats and the project's npz files.

mod common;

use ipl_core::IplError;
use ipl_data::{
    convert, detect_format, inspect, read_preferences_npz, read_transitions_npz,
    write_preferences_npz, write_transitions_npz, ConvertOptions, DataFormat, PreferenceDataset,
    TransitionDataset,
};
use ndarray::{Array1, Array2, Array3};

fn prefs() -> PreferenceDataset {
    let obs = Array3::from_shape_fn((3, 4, 2), |(i, t, k)| (i * 10 + t) as f32 + k as f32);
    let act = Array3::from_shape_fn((3, 4, 1), |(i, t, _)| (i + t) as f32 / 10.0);
    PreferenceDataset::new(
        obs.clone(),
        act.clone(),
        obs + 1.0,
        act,
        Array1::from(vec![0.0, 0.5, 1.0]),
    )
    .unwrap()
}

fn transitions() -> TransitionDataset {
    // Two episodes of 3 steps: the first ends terminal, the second by time limit.
    let obs = Array2::from_shape_fn((6, 2), |(r, k)| (r + r / 3) as f32 + k as f32 / 2.0);
    let mut next = obs.mapv(|v| v + 1.0);
    next[[5, 0]] = 100.0;
    let discount = Array1::from(vec![0.9, 0.9, 0.0, 0.9, 0.9, 0.9]);
    TransitionDataset::new(obs, Array2::zeros((6, 1)), next, discount, Array1::ones(6)).unwrap()
}

fn line<'a>(i: &'a ipl_data::Inspection, key: &str) -> &'a str {
    i.lines
        .iter()
        .find(|(k, _)| k == key)
        .map(|(_, v)| v.as_str())
        .unwrap_or_else(|| panic!("no `{key}` line in\n{i}"))
}

#[test]
fn npz_files_are_detected_inspected_and_converted() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("prefs.npz");
    write_preferences_npz(&p, &prefs()).unwrap();
    assert_eq!(detect_format(&p).unwrap(), DataFormat::PreferenceNpz);
    let i = inspect(&p).unwrap();
    assert_eq!(line(&i, "pairs"), "3");
    assert_eq!(line(&i, "segment length"), "4");
    assert_eq!(line(&i, "label counts"), "0: 1, 0.5: 1, 1: 1");
    assert!(i.to_string().contains("ipl preference npz"));

    let out = dir.path().join("copy.npz");
    let summary = convert(&p, &out, &ConvertOptions::default()).unwrap();
    assert!(summary.contains("3 pairs"), "{summary}");
    assert_eq!(read_preferences_npz(&out).unwrap(), prefs());

    let t = dir.path().join("t.npz");
    write_transitions_npz(&t, &transitions()).unwrap();
    assert_eq!(read_transitions_npz(&t).unwrap(), transitions());
    assert_eq!(detect_format(&t).unwrap(), DataFormat::TransitionNpz);
    let i = inspect(&t).unwrap();
    assert_eq!(line(&i, "transitions"), "6");
    assert_eq!(line(&i, "episodes (by discount)"), "2");
    assert_eq!(line(&i, "return range"), "3.000 .. 3.000");

    // Preferences have no HDF5 layout; unknown extensions are refused.
    let err = convert(&p, dir.path().join("x.hdf5"), &ConvertOptions::default()).unwrap_err();
    assert!(matches!(err, IplError::InvalidConfig { .. }), "{err}");
    let err = convert(&p, dir.path().join("x.csv"), &ConvertOptions::default()).unwrap_err();
    assert!(err.to_string().contains("`.csv`"), "{err}");
}

#[test]
fn label_folders_are_inspected_without_the_replay_file() {
    let dir = tempfile::tempdir().unwrap();
    common::write_pt_labels(
        dir.path(),
        "4",
        &[0, 5, 9, 2, 7],
        &[1, 1, 1, 1, 1],
        &[1, -1, 0, 1],
    );
    assert_eq!(detect_format(dir.path()).unwrap(), DataFormat::PtLabels);
    let i = inspect(dir.path()).unwrap();
    assert_eq!(line(&i, "labels"), "4");
    assert_eq!(line(&i, "indices per file"), "5");
    assert_eq!(line(&i, "label counts"), "0: 1, 1: 2, −1 (equal): 1");
    assert_eq!(line(&i, "largest start index"), "9");
    // One file of the set is recognised as the set.
    assert_eq!(
        detect_format(dir.path().join("label_human")).unwrap(),
        DataFormat::PtLabels
    );
    // Converting a label set needs the replay file.
    let err = convert(
        dir.path(),
        dir.path().join("p.npz"),
        &ConvertOptions::default(),
    )
    .unwrap_err();
    assert!(
        matches!(&err, IplError::InvalidConfig { field, .. } if field == "replay"),
        "{err}"
    );
    let err = detect_format(dir.path().join("nope")).unwrap_err();
    assert!(matches!(err, IplError::Io { .. }), "{err}");
}

#[cfg(feature = "hdf5")]
mod hdf5_formats {
    use super::*;
    use ipl_data::{D4rlArrays, D4rlOptions};

    fn d4rl(path: &std::path::Path) -> D4rlArrays {
        let n = 30;
        let obs = Array2::from_shape_fn((n, 2), |(r, k)| r as f32 + k as f32 / 4.0);
        let act = Array2::from_shape_fn((n, 1), |(r, _)| if r % 3 == 0 { 1.0 } else { 0.5 });
        let rew = Array1::from_shape_fn(n, |r| (r % 5) as f32);
        let mut term = vec![false; n];
        let mut tout = vec![false; n];
        term[9] = true;
        tout[19] = true;
        tout[27] = true;
        let d = D4rlArrays::new(obs, act, rew, term, tout, None).unwrap();
        d.write(path).unwrap();
        d
    }

    #[test]
    fn d4rl_is_inspected_and_converted_both_ways() {
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("hopper.hdf5");
        let d = d4rl(&f);
        assert_eq!(detect_format(&f).unwrap(), DataFormat::D4rl);
        let i = inspect(&f).unwrap();
        assert_eq!(line(&i, "rows"), "30");
        assert_eq!(line(&i, "episodes"), "3 (1 terminal, 2 timeout)");
        assert_eq!(line(&i, "trailing rows dropped"), "2");
        assert_eq!(line(&i, "qlearning view rows"), "27");
        assert_eq!(line(&i, "return range"), "13.000 .. 20.000");

        // D4RL → transition npz (the episode view) → D4RL layout.
        let npz = dir.path().join("hopper.npz");
        let s = convert(&f, &npz, &ConvertOptions::default()).unwrap();
        assert!(s.contains("28 transitions"), "{s}");
        let t = read_transitions_npz(&npz).unwrap();
        let view = d.episode_view(&f, &D4rlOptions::default()).unwrap();
        assert_eq!(t, view.transitions);
        let back = dir.path().join("back.h5");
        convert(&npz, &back, &ConvertOptions::default()).unwrap();
        let b = D4rlArrays::read(&back).unwrap();
        assert_eq!(b.split().ends, d.split().ends);
        assert_eq!(
            b.observations(),
            &d.observations().slice(ndarray::s![..28, ..])
        );

        // D4RL → D4RL keeps every row, trailing episode included.
        let copy = dir.path().join("copy.hdf5");
        convert(&f, &copy, &ConvertOptions::default()).unwrap();
        assert_eq!(D4rlArrays::read(&copy).unwrap(), d);
    }

    #[test]
    fn label_sets_join_with_the_replay_file_on_convert() {
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("walker.hdf5");
        d4rl(&f);
        let labels = dir.path().join("labels");
        common::write_pt_labels(&labels, "3_q4", &[0, 10, 23], &[5, 6, 7], &[0, 1, -1]);
        let out = dir.path().join("p.npz");
        let opts = ConvertOptions {
            replay: Some(f.clone()),
            ..Default::default()
        };
        let s = convert(&labels, &out, &opts).unwrap();
        assert!(s.contains("3 pairs of 4 steps"), "{s}");
        let p = read_preferences_npz(&out).unwrap();
        assert_eq!(p.label().to_vec(), vec![0.0, 1.0, 0.5]);
        // qlearning index 23 → raw row 24 (row 19 is a timeout, removed).
        assert_eq!(p.obs_1()[[2, 0, 0]], 24.0);
        assert_eq!(p.action_1()[[0, 0, 0]], 0.999);
    }
}
