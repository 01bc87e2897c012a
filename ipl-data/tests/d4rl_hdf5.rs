//! D4RL HDF5: the episode view and the qlearning view follow docs/algorithm.md §5.4/§5.3, what we
//! write reads back identically, and Python's h5py reads what we write.
#![cfg(feature = "hdf5")]

mod common;

use ipl_core::IplError;
use ipl_data::{
    read_d4rl_episodes, read_d4rl_qlearning, summarize_d4rl, D4rlArrays, D4rlOptions, ACTION_CLIP,
};
use ndarray::{array, Array1, Array2};
use std::path::{Path, PathBuf};
use std::process::Command;

/// 10 rows, obs [r, −r], actions ±1.5·… ; episodes: rows 0..=2 end by terminal, 3..=6 by
/// timeout, 7..=9 unfinished (dropped).
fn arrays(with_next: bool) -> D4rlArrays {
    let n = 10;
    let obs = Array2::from_shape_fn((n, 2), |(r, k)| if k == 0 { r as f32 } else { -(r as f32) });
    let act = Array2::from_shape_fn((n, 1), |(r, _)| if r % 2 == 0 { 1.5 } else { -0.25 });
    let rew = Array1::from_shape_fn(n, |r| r as f32);
    let mut terminals = vec![false; n];
    let mut timeouts = vec![false; n];
    terminals[2] = true;
    timeouts[6] = true;
    let next = with_next.then(|| obs.mapv(|v| v + 100.0));
    D4rlArrays::new(obs, act, rew, terminals, timeouts, next).unwrap()
}

/// [`arrays`] written to `name` in a fresh directory, returned with it (which must outlive
/// the file's use).
fn written_arrays(with_next: bool, name: &str) -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join(name);
    arrays(with_next).write(&path).unwrap();
    (dir, path)
}

/// The message of the error that reading `path`'s episodes (default options) must give.
fn episodes_error(path: &Path) -> String {
    read_d4rl_episodes(path, &D4rlOptions::default())
        .unwrap_err()
        .to_string()
}

#[test]
fn episode_view_splits_masks_clips_and_drops_the_trailing_episode() {
    let _children = common::hdf5_io();
    let dir = tempfile::tempdir().unwrap();
    for with_next in [true, false] {
        let path = dir.path().join(format!("d4rl_{with_next}.hdf5"));
        arrays(with_next).write(&path).unwrap();
        let v = read_d4rl_episodes(&path, &D4rlOptions::default()).unwrap();
        assert_eq!((v.episodes, v.terminal_episodes, v.dropped_rows), (2, 1, 3));
        let t = &v.transitions;
        assert_eq!(t.len(), 7);
        assert_eq!(
            t.discount(),
            &array![0.99, 0.99, 0.0, 0.99, 0.99, 0.99, 0.99]
        );
        // Within an episode s' is the next row; at an end it is next_observations or repeated.
        assert_eq!(t.next_obs().row(0), array![1.0, -1.0]);
        let end_next = |r: f32| {
            if with_next {
                array![r + 100.0, -r + 100.0]
            } else {
                array![r, -r]
            }
        };
        assert_eq!(t.next_obs().row(2), end_next(2.0));
        assert_eq!(t.next_obs().row(6), end_next(6.0));
        assert_eq!(t.obs().row(3), array![3.0, -3.0]);
        assert_eq!(t.action()[[0, 0]], ACTION_CLIP);
        assert_eq!(t.action()[[1, 0]], -0.25);
        assert_eq!(v.return_range, (3.0, 18.0));
        assert_eq!(v.reward_scale, 1.0);

        // The in-memory path gives the same view.
        let mem = D4rlArrays::read(&path)
            .unwrap()
            .episode_view(&path, &D4rlOptions::default())
            .unwrap();
        assert_eq!(mem, v);

        // IQL normalisation: × 1000 / (18 − 3).
        let opts = D4rlOptions {
            gamma: 0.9,
            normalize_reward: true,
        };
        let n = read_d4rl_episodes(&path, &opts).unwrap();
        assert!((n.reward_scale - 1000.0 / 15.0).abs() < 1e-4);
        assert_eq!(n.transitions.reward()[4], 4.0 * n.reward_scale);
        assert_eq!(n.transitions.discount()[0], 0.9);
    }
}

#[test]
fn episode_view_rejects_bad_options_and_files_without_episodes() {
    let _children = common::hdf5_io();
    let (dir, path) = written_arrays(true, "d.hdf5");
    let err = read_d4rl_episodes(
        &path,
        &D4rlOptions {
            gamma: 1.5,
            ..Default::default()
        },
    )
    .unwrap_err();
    assert!(
        matches!(&err, IplError::InvalidConfig { field, .. } if field == "gamma"),
        "{err}"
    );

    // Two rows, ending one episode (a terminal last row) or none.
    let two_rows = |terminals: Vec<bool>| {
        D4rlArrays::new(
            array![[0.0], [1.0]],
            array![[0.0], [0.0]],
            array![1.0, 2.0],
            terminals,
            vec![false, false],
            None,
        )
        .unwrap()
    };
    // One episode only: max − min = 0.
    let p1 = dir.path().join("one.hdf5");
    two_rows(vec![false, true]).write(&p1).unwrap();
    let err = read_d4rl_episodes(
        &p1,
        &D4rlOptions {
            normalize_reward: true,
            ..Default::default()
        },
    )
    .unwrap_err();
    assert!(
        matches!(&err, IplError::InvalidConfig { field, .. } if field == "normalize_reward"),
        "{err}"
    );

    let p2 = dir.path().join("none.hdf5");
    two_rows(vec![false, false]).write(&p2).unwrap();
    let err = episodes_error(&p2);
    assert!(err.contains("no complete episode"), "{err}");
}

#[test]
fn qlearning_view_skips_timeout_rows_and_the_last_row() {
    let _children = common::hdf5_io();
    let (_dir, path) = written_arrays(true, "d.hdf5");
    let q = read_d4rl_qlearning(&path).unwrap();
    // range(N − 1) = 0..9 without the timeout row 6: 8 rows.
    assert_eq!(q.source_rows, vec![0, 1, 2, 3, 4, 5, 7, 8]);
    assert_eq!(q.observations.row(6), array![7.0, -7.0]);
    // next_observations[k] = observations[raw i + 1], not the file's next_observations.
    assert_eq!(q.next_observations.row(2), array![3.0, -3.0]);
    assert_eq!(q.next_observations.row(5), array![6.0, -6.0]);
    assert_eq!(
        q.terminals,
        vec![false, false, true, false, false, false, false, false]
    );
    assert_eq!(q.actions[[0, 0]], 1.5, "the view keeps actions as stored");

    let s = summarize_d4rl(&path).unwrap();
    assert_eq!(
        (s.rows, s.obs_dim, s.act_dim, s.qlearning_rows),
        (10, 2, 1, 8)
    );
    assert_eq!((s.split.episodes(), s.split.dropped_rows()), (2, 3));
    assert!(s.has_next_observations);
}

#[test]
fn written_files_read_back_identically_and_from_episodes_round_trips() {
    let _children = common::hdf5_io();
    let dir = tempfile::tempdir().unwrap();
    let a = arrays(true);
    let path = dir.path().join("d.hdf5");
    a.write(&path).unwrap();
    assert_eq!(D4rlArrays::read(&path).unwrap(), a);
    // Overwriting an existing file replaces it.
    arrays(false).write(&path).unwrap();
    assert_eq!(D4rlArrays::read(&path).unwrap(), arrays(false));

    // Episodes → flat layout → the same episodes.
    let eps = a.episodes();
    assert_eq!(eps.len(), 2);
    assert_eq!(eps[1].obs.row(4), array![106.0, 94.0]);
    let flat = D4rlArrays::from_episodes(&eps).unwrap();
    assert_eq!(flat.episodes(), eps);
    // Transitions → flat layout keeps the episode boundaries.
    let v = a.episode_view(&path, &D4rlOptions::default()).unwrap();
    let back = D4rlArrays::from_transitions(&v.transitions);
    assert_eq!(
        back.terminals(),
        &[false, false, true, false, false, false, false]
    );
    assert_eq!(
        back.timeouts(),
        &[false, false, false, false, false, false, true]
    );
}

#[test]
fn h5py_reads_what_we_write() {
    let _children = common::spawning();
    let Some(py) = common::python("h5py_reads_what_we_write") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("ours.hdf5");
    arrays(true).write(&path).unwrap();
    let code = r#"
import sys, json, h5py, numpy as np
with h5py.File(sys.argv[1], "r") as f:
    out = {k: {"dtype": str(f[k].dtype), "shape": list(f[k].shape), "values": f[k][()].tolist()}
           for k in f.keys()}
print(json.dumps(out))
"#;
    let o = Command::new(py)
        .args(["-c", code])
        .arg(&path)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let keys: Vec<&String> = v.as_object().unwrap().keys().collect();
    assert_eq!(
        keys,
        [
            "actions",
            "next_observations",
            "observations",
            "rewards",
            "terminals",
            "timeouts"
        ]
    );
    assert_eq!(v["observations"]["dtype"], "float32");
    assert_eq!(v["observations"]["shape"], serde_json::json!([10, 2]));
    assert_eq!(v["terminals"]["dtype"], "bool");
    assert_eq!(v["timeouts"]["values"][6], true);
    assert_eq!(v["terminals"]["values"][2], true);
    assert_eq!(v["terminals"]["values"][3], false);
    assert_eq!(v["rewards"]["values"][9], 9.0);
    assert_eq!(v["actions"]["values"][0], serde_json::json!([1.5]));
    assert_eq!(
        v["observations"]["values"][4],
        serde_json::json!([4.0, -4.0])
    );
    assert_eq!(
        v["next_observations"]["values"][4],
        serde_json::json!([104.0, 96.0])
    );
}

#[test]
fn python_written_d4rl_file_reads_with_bool_flags_and_ignored_infos() {
    let _children = common::spawning();
    let Some(py) =
        common::python("python_written_d4rl_file_reads_with_bool_flags_and_ignored_infos")
    else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    common::make_fixtures(&py, dir.path(), 8);
    let path = dir.path().join("d4rl.hdf5");
    let v = read_d4rl_episodes(&path, &D4rlOptions::default()).unwrap();
    // Ends at 49, 99, 123 (terminal), 173, 223, 271 (terminal), 321, 371; rows 372..399 dropped.
    assert_eq!(
        (v.episodes, v.terminal_episodes, v.dropped_rows),
        (8, 2, 28)
    );
    assert_eq!(v.transitions.len(), 372);
    // The script's next_observations at an end is obs + 1000.
    assert_eq!(v.transitions.next_obs()[[49, 0]], 4.0 * 49.0 + 1000.0);
    assert_eq!(v.transitions.next_obs()[[50, 0]], 4.0 * 51.0);
    assert_eq!(v.transitions.discount()[123], 0.0);
    let s = summarize_d4rl(&path).unwrap();
    assert_eq!(
        s.other_members,
        vec!["infos".to_string(), "metadata".to_string()]
    );
}

#[test]
fn a_soft_link_that_loops_or_an_external_link_to_a_missing_file_is_named_as_a_link() {
    let _children = common::hdf5_io();
    let (_dir, path) = written_arrays(false, "links.hdf5");
    {
        let f = hdf5::File::open_rw(&path).unwrap();
        // observations → itself; actions → an object of a file that is not there
        f.unlink("observations").unwrap();
        f.link_soft("/observations", "observations").unwrap();
        f.unlink("actions").unwrap();
        f.link_external("gone.hdf5", "/actions", "actions").unwrap();
    }
    let err = episodes_error(&path);
    assert!(
        err.contains("observations")
            && err.contains("a soft link to `/observations` that cannot be followed")
            && err.contains("points to itself"),
        "{err}"
    );
    assert!(!err.contains("missing dataset"), "{err}");
    // the same file with observations restored: the external link is named with its file
    {
        let f = hdf5::File::open_rw(&path).unwrap();
        f.unlink("observations").unwrap();
        f.new_dataset_builder()
            .with_data(&Array2::<f32>::zeros((10, 2)))
            .create("observations")
            .unwrap();
    }
    let err = episodes_error(&path);
    assert!(
        err.contains("actions")
            && err.contains("an external link to `/actions` in the file gone.hdf5")
            && err.contains("does not exist"),
        "{err}"
    );
}
