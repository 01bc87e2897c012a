//! robomimic and Minari files built here with the hdf5 crate: demo order, key concatenation,
//! forced terminal last step, the qlearning view, Minari's T + 1 observations and its local
//! store lookup.
#![cfg(feature = "hdf5")]

use ipl_data::{
    minari_data_file, read_minari, read_robomimic, read_robomimic_demos, read_robomimic_qlearning,
    RobomimicOptions, ACTION_CLIP,
};
use ndarray::{array, Array1, Array2};
use std::path::Path;

/// Demo `d` has `t = 2 + d % 3` steps; obs key `a` (width 1) is `100·d + step`, key `b`
/// (width 2) is `[−step, d]`; next_obs is obs shifted by one step.
fn write_robomimic(path: &Path, demos: usize, mid_done: Option<(usize, usize)>) {
    let f = hdf5::File::create(path).unwrap();
    let data = f.create_group("data").unwrap();
    for d in 0..demos {
        let t = 2 + d % 3;
        let g = data.create_group(&format!("demo_{d}")).unwrap();
        let a = |s: usize| (100 * d + s) as f64;
        let obs_a = Array2::from_shape_fn((t + 1, 1), |(s, _)| a(s));
        let obs_b = Array2::from_shape_fn(
            (t + 1, 2),
            |(s, k)| if k == 0 { -(s as f64) } else { d as f64 },
        );
        for (grp, lo) in [("obs", 0), ("next_obs", 1)] {
            let og = g.create_group(grp).unwrap();
            og.new_dataset_builder()
                .with_data(&obs_a.slice(ndarray::s![lo..lo + t, ..]))
                .create("a")
                .unwrap();
            og.new_dataset_builder()
                .with_data(&obs_b.slice(ndarray::s![lo..lo + t, ..]))
                .create("b")
                .unwrap();
        }
        let act = Array2::from_shape_fn((t, 1), |(s, _)| if s == 0 { 2.0f64 } else { -0.5 });
        g.new_dataset_builder()
            .with_data(&act)
            .create("actions")
            .unwrap();
        let rew = Array1::from_shape_fn(t, |s| if s + 1 == t { 1.0f64 } else { 0.0 });
        g.new_dataset_builder()
            .with_data(&rew)
            .create("rewards")
            .unwrap();
        let mut dones = Array1::<i64>::zeros(t);
        if mid_done == Some((d, 0)) {
            dones[0] = 1;
        }
        g.new_dataset_builder()
            .with_data(&dones)
            .create("dones")
            .unwrap();
    }
}

fn opts(keys: &[&str]) -> RobomimicOptions {
    RobomimicOptions {
        obs_keys: keys.iter().map(|k| k.to_string()).collect(),
        gamma: 0.5,
    }
}

#[test]
fn robomimic_demos_come_in_h5py_order_with_keys_concatenated_as_configured() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("low_dim.hdf5");
    write_robomimic(&path, 12, Some((1, 0)));
    let demos = read_robomimic_demos(&path, &opts(&["a", "b"])).unwrap();
    let names: Vec<&str> = demos.iter().map(|d| d.name.as_str()).collect();
    assert_eq!(
        names,
        [
            "demo_0", "demo_1", "demo_10", "demo_11", "demo_2", "demo_3", "demo_4", "demo_5",
            "demo_6", "demo_7", "demo_8", "demo_9"
        ]
    );
    // demo_10: t = 3; obs row 1 = [a, b0, b1] = [1001, −1, 10].
    assert_eq!(demos[2].obs.row(1), array![1001.0, -1.0, 10.0]);
    assert_eq!(demos[2].final_obs, array![1003.0, -3.0, 10.0]);
    // Key order is configurable: b then a.
    let swapped = read_robomimic_demos(&path, &opts(&["b", "a"])).unwrap();
    assert_eq!(swapped[2].obs.row(1), array![-1.0, 10.0, 1001.0]);

    let v = read_robomimic(&path, &opts(&["a", "b"])).unwrap();
    let t = &v.transitions;
    // demo_0 (2 steps) then demo_1 (3 steps, done at step 0).
    assert_eq!(
        t.discount().slice(ndarray::s![..5]),
        array![0.5, 0.0, 0.0, 0.5, 0.0]
    );
    assert_eq!(
        t.next_obs().row(1),
        array![2.0, -2.0, 0.0],
        "final obs = next_obs[T − 1]"
    );
    assert_eq!(t.next_obs().row(0), t.obs().row(1));
    assert_eq!(t.action()[[0, 0]], ACTION_CLIP);
    assert_eq!(t.reward()[1], 1.0);
    assert_eq!(v.demos[2], ("demo_10".to_string(), 3));
    // Episodes end terminal whatever the stored dones say.
    assert!(demos.iter().all(|d| d.to_episode().terminal));
}

#[test]
fn robomimic_qlearning_view_drops_the_last_step_of_each_demo() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("low_dim.hdf5");
    write_robomimic(&path, 3, None);
    let q = read_robomimic_qlearning(&path, &opts(&["a", "b"])).unwrap();
    // Demos of 2, 3, 4 steps → 1 + 2 + 3 rows.
    assert_eq!(q.len(), 6);
    assert_eq!(q.source_rows, vec![0, 2, 3, 5, 6, 7]);
    assert_eq!(
        q.observations.column(0).to_vec(),
        vec![0.0, 100.0, 101.0, 200.0, 201.0, 202.0]
    );
    assert_eq!(q.next_observations[[0, 0]], 1.0);
    assert_eq!(q.actions[[0, 0]], 2.0, "stored actions; the join clips");
}

fn write_minari(dir: &Path, episodes: &[(usize, bool, bool)], meta: Option<&str>) {
    std::fs::create_dir_all(dir).unwrap();
    let f = hdf5::File::create(dir.join("main_data.hdf5")).unwrap();
    for (i, &(t, term, trunc)) in episodes.iter().enumerate() {
        let g = f.create_group(&format!("episode_{i}")).unwrap();
        let obs = Array2::from_shape_fn((t + 1, 2), |(s, k)| (10 * i + s) as f64 + k as f64 / 2.0);
        g.new_dataset_builder()
            .with_data(&obs)
            .create("observations")
            .unwrap();
        let act = Array2::from_shape_fn((t, 1), |(s, _)| s as f32);
        g.new_dataset_builder()
            .with_data(&act)
            .create("actions")
            .unwrap();
        let rew = Array1::from_elem(t, 1.0f64);
        g.new_dataset_builder()
            .with_data(&rew)
            .create("rewards")
            .unwrap();
        let mut te = vec![false; t];
        te[t - 1] = term;
        let mut tr = vec![false; t];
        tr[t - 1] = trunc;
        g.new_dataset_builder()
            .with_data(&Array1::from(te))
            .create("terminations")
            .unwrap();
        g.new_dataset_builder()
            .with_data(&Array1::from(tr))
            .create("truncations")
            .unwrap();
        g.create_group("infos").unwrap();
    }
    if let Some(m) = meta {
        std::fs::write(dir.join("metadata.json"), m).unwrap();
    }
}

#[test]
fn minari_episodes_keep_t_plus_one_observations_and_their_ends() {
    let store = tempfile::tempdir().unwrap();
    let data = store.path().join("mujoco/hopper/medium-v0/data");
    write_minari(
        &data,
        &[(3, true, false), (2, false, true)],
        Some(
            r#"{"total_episodes": 2, "total_steps": 5, "data_format": "hdf5", "dataset_id": "mujoco/hopper/medium-v0"}"#,
        ),
    );
    // By folder, by data file, and by ID in the store named by MINARI_DATASETS_PATH.
    let by_dir = read_minari(store.path().join("mujoco/hopper/medium-v0")).unwrap();
    let by_file = read_minari(data.join("main_data.hdf5")).unwrap();
    assert_eq!(by_dir, by_file);
    std::env::set_var("MINARI_DATASETS_PATH", store.path());
    assert_eq!(
        minari_data_file("mujoco/hopper/medium-v0").unwrap(),
        store
            .path()
            .join("mujoco/hopper/medium-v0/data/main_data.hdf5")
    );
    let by_id = read_minari("mujoco/hopper/medium-v0").unwrap();
    assert_eq!(by_id, by_dir);
    let err = minari_data_file("mujoco/walker2d/expert-v0").unwrap_err();
    assert!(
        err.to_string().contains("no Minari dataset with this ID"),
        "{err}"
    );

    let m = by_dir;
    assert_eq!(m.dataset_id.as_deref(), Some("mujoco/hopper/medium-v0"));
    assert_eq!(m.episodes.len(), 2);
    assert_eq!(m.total_steps(), 5);
    assert_eq!(m.episodes[0].obs.nrows(), 4);
    assert!(m.episodes[0].terminal && !m.episodes[1].terminal);
    assert_eq!(m.truncated, vec![false, true]);
    let t = m.transitions(0.9).unwrap();
    assert_eq!(t.discount(), &array![0.9, 0.9, 0.0, 0.9, 0.9]);
    assert_eq!(t.next_obs().row(2), array![3.0, 3.5]);
    assert_eq!(t.obs().row(3), array![10.0, 10.5]);
}

#[test]
fn minari_rejects_what_it_cannot_read_faithfully() {
    let dir = tempfile::tempdir().unwrap();
    // The arrow data format.
    let arrow = dir.path().join("arrow/data");
    write_minari(
        &arrow,
        &[(2, true, false)],
        Some(r#"{"data_format": "arrow", "total_episodes": 1}"#),
    );
    let err = read_minari(&arrow).unwrap_err();
    assert!(err.to_string().contains("`arrow`"), "{err}");
    // metadata says 2 episodes, the file has 1.
    let short = dir.path().join("short/data");
    write_minari(
        &short,
        &[(2, true, false)],
        Some(r#"{"total_episodes": 2}"#),
    );
    let err = read_minari(&short).unwrap_err();
    assert!(
        matches!(&err, ipl_core::IplError::Format { field, .. } if field == "episode_1"),
        "{err}"
    );
    // metadata says 1 episode, the file has 2: never dropped silently.
    let extra = dir.path().join("extra/data");
    write_minari(
        &extra,
        &[(2, true, false), (2, true, false)],
        Some(r#"{"total_episodes": 1}"#),
    );
    let err = read_minari(&extra).unwrap_err();
    assert!(
        err.to_string().contains("2 episode groups")
            && err.to_string().contains("total_episodes = 1"),
        "{err}"
    );
    // A termination before the last step.
    let early = dir.path().join("early");
    write_minari(&early, &[(3, true, false)], None);
    {
        let f = hdf5::File::open_rw(early.join("main_data.hdf5")).unwrap();
        let g = f.group("episode_0").unwrap();
        g.unlink("terminations").unwrap();
        g.new_dataset_builder()
            .with_data(&array![true, false, true])
            .create("terminations")
            .unwrap();
    }
    let err = read_minari(&early).unwrap_err();
    assert!(err.to_string().contains("true at step 0 of 3"), "{err}");
    // A Dict observation space (observations is a group).
    let dict = dir.path().join("dict");
    write_minari(&dict, &[(2, true, false)], None);
    {
        let f = hdf5::File::open_rw(dict.join("main_data.hdf5")).unwrap();
        let g = f.group("episode_0").unwrap();
        g.unlink("observations").unwrap();
        g.create_group("observations").unwrap();
    }
    let err = read_minari(&dict).unwrap_err();
    assert!(err.to_string().contains("Dict/Tuple"), "{err}");
}
