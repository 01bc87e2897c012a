//! PT and Uni-RLHF label sets: located by their file names, read without Python, checked, and
//! joined with a qlearning view index by index (no HDF5 needed: the view is built in memory).

mod common;

use common::{int_list_pickle, numpy_int_pickle, write_pt_labels};
use ipl_core::IplError;
use ipl_data::{
    locate_labels, read_human_labels, read_int_pickle, JoinOptions, LabelCounts, LabelLayout,
    QLearningView,
};
use ndarray::{Array1, Array2};
use std::path::{Path, PathBuf};
use std::process::Command;

/// A view whose observation row r is [r, r + 0.5] and action row r is [r / 100 − 1, 1 − r / 100]
/// (so the clip at 0.999 bites at both ends).
fn view(n: usize) -> QLearningView {
    QLearningView {
        source: PathBuf::from("synthetic.hdf5"),
        observations: Array2::from_shape_fn((n, 2), |(r, k)| r as f32 + 0.5 * k as f32),
        actions: Array2::from_shape_fn((n, 2), |(r, k)| {
            let a = r as f32 / 100.0 - 1.0;
            if k == 0 {
                a
            } else {
                -a
            }
        }),
        next_observations: Array2::zeros((n, 2)),
        rewards: Array1::zeros(n),
        terminals: vec![false; n],
        source_rows: (0..n).collect(),
    }
}

fn format_field(err: &IplError) -> (&Path, &str, &str) {
    match err {
        IplError::Format {
            path,
            field,
            reason,
        } => (path.as_path(), field.as_str(), reason.as_str()),
        other => panic!("expected a Format error, got {other:?}"),
    }
}

#[test]
fn pt_set_is_located_read_and_joined_index_by_index() {
    let dir = tempfile::tempdir().unwrap();
    // Like hopper-medium-expert: more indices (6) than labels (4); segment length from `_q5`.
    let i1 = [0, 195, 10, 7, 99, 3];
    let i2 = [190, 1, 2, 40, 98, 4];
    write_pt_labels(dir.path(), "4_q5", &i1, &i2, &[1, -1, 0, 1]);
    let loc = locate_labels(dir.path()).unwrap();
    assert_eq!(loc.layout, LabelLayout::PreferenceTransformer);
    assert_eq!((loc.num, loc.segment_len), (Some(4), Some(5)));

    let labels = read_human_labels(dir.path()).unwrap();
    assert_eq!(labels.indices_1, vec![0, 195, 10, 7, 99, 3]);
    assert_eq!(labels.labels, vec![1, -1, 0, 1]);
    assert_eq!(
        labels.counts(),
        LabelCounts {
            zero: 1,
            half: 1,
            one: 2,
            other: 0
        }
    );

    let v = view(200);
    let d = v.join(&labels, &JoinOptions::default()).unwrap();
    assert_eq!(
        (d.len(), d.segment_len(), d.obs_dim(), d.act_dim()),
        (4, 5, 2, 2)
    );
    assert_eq!(d.label().to_vec(), vec![1.0, 0.5, 0.0, 1.0]);
    for q in 0..4 {
        for t in 0..5 {
            for (seg, starts) in [(1, &i1), (2, &i2)] {
                let r = starts[q] as usize + t;
                let (obs, act) = if seg == 1 {
                    (d.obs_1(), d.action_1())
                } else {
                    (d.obs_2(), d.action_2())
                };
                assert_eq!(obs[[q, t, 0]], r as f32, "query {q} step {t} segment {seg}");
                assert_eq!(obs[[q, t, 1]], r as f32 + 0.5);
                let a = (r as f32 / 100.0 - 1.0).clamp(-0.999, 0.999);
                assert_eq!(act[[q, t, 0]], a);
                assert_eq!(
                    act[[q, t, 1]],
                    (-(r as f32 / 100.0 - 1.0)).clamp(-0.999, 0.999)
                );
            }
        }
    }
    // Row 0's action is −1 → clipped to −0.999 (segment 1 of query 0 starts at row 0).
    assert_eq!(d.action_1()[[0, 0, 0]], -0.999);

    // num_query = 2 takes the last two labelled queries (2 and 3), as PT's eval split does.
    let opts = JoinOptions {
        num_query: Some(2),
        ..Default::default()
    };
    let eval = v.join(&labels, &opts).unwrap();
    assert_eq!(eval.label().to_vec(), vec![0.0, 1.0]);
    assert_eq!(eval.obs_1()[[0, 0, 0]], 10.0);
    assert_eq!(eval.obs_2()[[1, 4, 0]], 44.0);
}

#[test]
fn join_errors_name_the_file_the_entry_and_the_valid_range() {
    let dir = tempfile::tempdir().unwrap();
    write_pt_labels(dir.path(), "2", &[0, 96], &[1, 2], &[0, 1]);
    let labels = read_human_labels(dir.path()).unwrap();
    assert_eq!(labels.segment_len, None);
    // Default PT segment length 100 does not fit a 100-row view from start 96 — nor from 1.
    let err = view(100)
        .join(
            &labels,
            &JoinOptions {
                segment_len: Some(5),
                ..Default::default()
            },
        )
        .unwrap_err();
    let (path, field, reason) = format_field(&err);
    assert!(path.ends_with("indices_num2"), "{err}");
    assert_eq!(field, "entry 1");
    assert!(
        reason.contains("[96, 101)") && reason.contains("0..=95") && reason.contains("synthetic"),
        "{err}"
    );
    let err = view(100)
        .join(&labels, &JoinOptions::default())
        .unwrap_err();
    assert!(err.to_string().contains("[96, 196)"), "{err}");

    for (opts, field) in [
        (
            JoinOptions {
                num_query: Some(3),
                ..Default::default()
            },
            "num_query",
        ),
        (
            JoinOptions {
                segment_len: Some(1),
                ..Default::default()
            },
            "segment_len",
        ),
        (
            JoinOptions {
                clip_action: 0.0,
                ..Default::default()
            },
            "clip_action",
        ),
    ] {
        let err = view(300).join(&labels, &opts).unwrap_err();
        assert!(
            matches!(&err, IplError::InvalidConfig { field: f, .. } if f == field),
            "{err}"
        );
    }
}

#[test]
fn bad_label_sets_give_specific_errors() {
    /// (what, indices_1, indices_2, labels, file named in the error, field)
    type Case<'a> = (&'a str, &'a [i64], &'a [i64], &'a [i64], &'a str, &'a str);
    let cases: [Case; 4] = [
        (
            "label 2",
            &[0, 1],
            &[0, 1],
            &[0, 2],
            "label_human",
            "entry 1",
        ),
        (
            "negative start",
            &[0, -3],
            &[0, 1],
            &[0, 1],
            "indices_num2",
            "entry 1",
        ),
        (
            "short indices_2",
            &[0, 1],
            &[0],
            &[0, 1],
            "indices_2_num2",
            "-",
        ),
        (
            "indices shorter than labels",
            &[0],
            &[0],
            &[0, 1],
            "indices_num2",
            "-",
        ),
    ];
    for (what, i1, i2, labels, file, field) in cases {
        let dir = tempfile::tempdir().unwrap();
        write_pt_labels(dir.path(), "2", i1, i2, labels);
        let err = read_human_labels(dir.path()).unwrap_err();
        let (p, f, _) = format_field(&err);
        assert!(p.ends_with(file), "{what}: {err}");
        assert_eq!(f, field, "{what}: {err}");
    }

    // Empty labels.
    let dir = tempfile::tempdir().unwrap();
    write_pt_labels(dir.path(), "0", &[], &[], &[]);
    let err = read_human_labels(dir.path()).unwrap_err();
    assert!(err.to_string().contains("empty label list"), "{err}");

    // A truncated pickle.
    let dir = tempfile::tempdir().unwrap();
    write_pt_labels(dir.path(), "2", &[0, 1], &[0, 1], &[0, 1]);
    let p = dir.path().join("indices_num2");
    let bytes = std::fs::read(&p).unwrap();
    std::fs::write(&p, &bytes[..bytes.len() - 10]).unwrap();
    let err = read_human_labels(dir.path()).unwrap_err();
    let (path, _, reason) = format_field(&err);
    assert!(
        path.ends_with("indices_num2") && reason.contains("truncated"),
        "{err}"
    );

    // A folder without labels, and one with two sets.
    let empty = tempfile::tempdir().unwrap();
    let err = locate_labels(empty.path()).unwrap_err();
    assert!(
        err.to_string().contains("no preference label files"),
        "{err}"
    );
    let two = tempfile::tempdir().unwrap();
    write_pt_labels(two.path(), "2", &[0, 1], &[0, 1], &[0, 1]);
    write_pt_labels(two.path(), "3", &[0, 1, 2], &[0, 1, 2], &[0, 1]);
    let err = locate_labels(two.path()).unwrap_err();
    assert!(err.to_string().contains("several"), "{err}");
    // Naming one file picks its set.
    let l = locate_labels(two.path().join("indices_2_num3")).unwrap();
    assert_eq!(l.num, Some(3));
    // A missing third file.
    let missing = tempfile::tempdir().unwrap();
    write_pt_labels(missing.path(), "2", &[0, 1], &[0, 1], &[0, 1]);
    std::fs::remove_file(missing.path().join("label_human")).unwrap();
    let err = locate_labels(missing.path()).unwrap_err();
    assert!(
        err.to_string().contains("missing label file `label_human`"),
        "{err}"
    );
}

#[test]
fn uni_rlhf_set_is_located_by_its_suffix() {
    let dir = tempfile::tempdir().unwrap();
    let suffix = "_domain_mujoco_env_hopper-medium-v2_num_3_len_4_abcdef";
    for (prefix, values) in [
        ("indices_1", [5i64, 6, 7]),
        ("indices_2", [0, 1, 2]),
        ("human_label", [-1, 0, 1]),
    ] {
        std::fs::write(
            dir.path().join(format!("{prefix}{suffix}.pkl")),
            numpy_int_pickle(&values, true),
        )
        .unwrap();
    }
    let labels = read_human_labels(dir.path()).unwrap();
    assert_eq!(labels.layout, LabelLayout::UniRlhf);
    assert_eq!((labels.num, labels.segment_len), (Some(3), Some(4)));
    let d = view(20).join(&labels, &JoinOptions::default()).unwrap();
    assert_eq!(d.segment_len(), 4);
    assert_eq!(d.label().to_vec(), vec![0.5, 0.0, 1.0]);
    assert_eq!(d.obs_1()[[2, 3, 0]], 10.0);
    assert_eq!(d.obs_2()[[0, 0, 0]], 0.0);
}

#[test]
fn python_reads_the_test_pickles_as_numpy_arrays_and_lists() {
    // Cross-checks the byte writers the other tests use against Python's own unpickler.
    let Some(py) = common::python("python_reads_the_test_pickles_as_numpy_arrays_and_lists") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("a.pkl");
    let b = dir.path().join("b.pkl");
    std::fs::write(&a, numpy_int_pickle(&[3, -1, 70000], false)).unwrap();
    std::fs::write(&b, int_list_pickle(&[0, 1, -1])).unwrap();
    let code = "import pickle, sys, numpy as np\n\
                a = pickle.load(open(sys.argv[1], 'rb')); b = pickle.load(open(sys.argv[2], 'rb'))\n\
                assert isinstance(a, np.ndarray) and a.dtype == np.int32, a.dtype\n\
                assert a.tolist() == [3, -1, 70000] and b == [0, 1, -1], (a, b)\n";
    let o = Command::new(py)
        .args(["-c", code])
        .arg(&a)
        .arg(&b)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(read_int_pickle(&a).unwrap(), vec![3, -1, 70000]);
    assert_eq!(read_int_pickle(&b).unwrap(), vec![0, 1, -1]);
}
