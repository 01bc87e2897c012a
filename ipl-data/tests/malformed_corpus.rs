//! A corpus of malformed files, generated here with the hdf5 crate (no Python needed): each is
//! loaded, must return its own specific `IplError::Format` (file, dataset path, row/entry,
//! what was expected), and none may panic.
#![cfg(feature = "hdf5")]

mod common;

use hdf5::types::FixedAscii;
use ipl_core::IplError;
use ipl_data::{
    read_d4rl_episodes, read_d4rl_qlearning, read_human_labels, read_minari, read_robomimic,
    read_transitions_npz, D4rlArrays, D4rlOptions, JoinOptions, RobomimicOptions,
};
use ndarray::{Array1, Array2};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};

const N: usize = 40;

/// Builds a D4RL file from named parts; `None` leaves a dataset out.
struct D4rlParts {
    obs: Option<Array2<f32>>,
    actions: Option<Array2<f32>>,
    rewards: Option<Array1<f32>>,
    terminals: Option<Array1<i64>>,
    timeouts: Option<Array1<bool>>,
    next: Option<Array2<f32>>,
}

fn valid_parts() -> D4rlParts {
    let mut term = Array1::zeros(N);
    term[19] = 1;
    let mut tout = Array1::from_elem(N, false);
    tout[N - 1] = true;
    D4rlParts {
        obs: Some(Array2::from_shape_fn((N, 3), |(r, k)| (r * 3 + k) as f32)),
        actions: Some(Array2::zeros((N, 2))),
        rewards: Some(Array1::ones(N)),
        terminals: Some(term),
        timeouts: Some(tout),
        next: None,
    }
}

fn write_parts(path: &Path, p: &D4rlParts) {
    let f = hdf5::File::create(path).unwrap();
    let b = || f.new_dataset_builder();
    if let Some(a) = &p.obs {
        b().with_data(a).create("observations").unwrap();
    }
    if let Some(a) = &p.actions {
        b().with_data(a).create("actions").unwrap();
    }
    if let Some(a) = &p.rewards {
        b().with_data(a).create("rewards").unwrap();
    }
    if let Some(a) = &p.terminals {
        b().with_data(a).create("terminals").unwrap();
    }
    if let Some(a) = &p.timeouts {
        b().with_data(a).create("timeouts").unwrap();
    }
    if let Some(a) = &p.next {
        b().with_data(a).create("next_observations").unwrap();
    }
}

/// Writes the valid parts, with `leave_out` dropping the dataset the caller adds in its own
/// (malformed) form, to `path`, and opens the file again for that.
fn reopened(path: &Path, leave_out: impl FnOnce(&mut D4rlParts)) -> hdf5::File {
    let mut p = valid_parts();
    leave_out(&mut p);
    write_parts(path, &p);
    hdf5::File::open_rw(path).unwrap()
}

/// Loads one corpus file; the error is what the test inspects.
type Loader = Box<dyn Fn(&Path) -> Result<(), IplError>>;

/// One corpus entry: how to make it, how to load it, and what the error must say.
struct Case {
    name: &'static str,
    file: PathBuf,
    field: &'static str,
    reason_has: &'static [&'static str],
    load: Loader,
}

fn d4rl_episodes(p: &Path) -> Result<(), IplError> {
    read_d4rl_episodes(p, &D4rlOptions::default()).map(|_| ())
}

fn d4rl_case(
    dir: &Path,
    name: &'static str,
    edit: impl Fn(&mut D4rlParts),
    field: &'static str,
    reason_has: &'static [&'static str],
) -> Case {
    let file = dir.join(format!("{name}.hdf5"));
    let mut p = valid_parts();
    edit(&mut p);
    write_parts(&file, &p);
    Case {
        name,
        file,
        field,
        reason_has,
        load: Box::new(d4rl_episodes),
    }
}

/// Every corpus entry, by kind of fault (each kind builds its own files in `dir`).
fn corpus(dir: &Path) -> Vec<Case> {
    [
        d4rl_table_cases(dir),
        d4rl_type_and_size_cases(dir),
        d4rl_flag_and_file_cases(dir),
        label_cases(dir),
        robomimic_cases(dir),
        minari_cases(dir),
        npz_cases(dir),
    ]
    .into_iter()
    .flatten()
    .collect()
}

/// D4RL files that are one edit away from a valid one (a dataset dropped, resized or spoiled).
fn d4rl_table_cases(dir: &Path) -> Vec<Case> {
    let mut cases = vec![
        d4rl_case(
            dir,
            "missing_timeouts",
            |p| p.timeouts = None,
            "timeouts",
            &["missing dataset", "holds"],
        ),
        d4rl_case(
            dir,
            "actions_short",
            |p| p.actions = Some(Array2::zeros((N - 1, 2))),
            "actions",
            &["39 rows", "expected 40"],
        ),
        d4rl_case(
            dir,
            "observations_1d",
            |p| p.obs = Some(Array2::zeros((N, 1)).into_shape_with_order((N, 1)).unwrap()),
            "-",
            &[],
        ),
        d4rl_case(
            dir,
            "nan_row",
            |p| {
                if let Some(o) = &mut p.obs {
                    o[[5, 1]] = f32::NAN;
                }
            },
            "observations",
            &["NaN", "row 5, column 1"],
        ),
        d4rl_case(
            dir,
            "inf_reward",
            |p| {
                if let Some(r) = &mut p.rewards {
                    r[3] = f32::INFINITY;
                }
            },
            "rewards",
            &["inf", "row 3"],
        ),
        d4rl_case(
            dir,
            "empty",
            |p| {
                p.obs = Some(Array2::zeros((0, 3)));
                p.actions = Some(Array2::zeros((0, 2)));
                p.rewards = Some(Array1::zeros(0));
                p.terminals = Some(Array1::zeros(0));
                p.timeouts = Some(Array1::from_elem(0, false));
            },
            "observations",
            &["empty dataset", "[0, 3]"],
        ),
        d4rl_case(
            dir,
            "flag_2",
            |p| {
                if let Some(t) = &mut p.terminals {
                    t[7] = 2;
                }
            },
            "terminals",
            &["value 2 at row 7", "flag"],
        ),
        d4rl_case(
            dir,
            "no_episode_end",
            |p| {
                p.terminals = Some(Array1::zeros(N));
                p.timeouts = Some(Array1::from_elem(N, false));
            },
            "terminals",
            &["no complete episode"],
        ),
        d4rl_case(
            dir,
            "next_obs_width",
            |p| p.next = Some(Array2::zeros((N, 4))),
            "next_observations",
            &["4 columns", "expected 3"],
        ),
    ];
    // The 1-D observations case: replace the file with a truly 1-D dataset.
    {
        let c = cases
            .iter_mut()
            .find(|c| c.name == "observations_1d")
            .unwrap();
        let f = reopened(&c.file, |p| p.obs = None);
        f.new_dataset_builder()
            .with_data(&Array1::<f32>::zeros(N))
            .create("observations")
            .unwrap();
        c.field = "observations";
        c.reason_has = &["shape [40]", "expected a 2-D array"];
    }

    cases
}

/// D4RL files whose datasets hold strings or declare sizes the file does not hold.
fn d4rl_type_and_size_cases(dir: &Path) -> Vec<Case> {
    let mut cases = Vec::new();
    // Strings where numbers belong.
    let strings = dir.join("string_actions.hdf5");
    {
        let f = reopened(&strings, |p| p.actions = None);
        let s = Array2::from_elem((N, 2), FixedAscii::<4>::from_ascii(b"abcd").unwrap());
        f.new_dataset_builder()
            .with_data(&s)
            .create("actions")
            .unwrap();
    }
    cases.push(Case {
        name: "string_actions",
        file: strings,
        field: "actions",
        reason_has: &["expected float32/float64"],
        load: Box::new(d4rl_episodes),
    });

    // Declared sizes the file does not hold: HDF5 keeps the shape of chunks never written, so a
    // few-kilobyte file can declare billions of rows. Refused before anything is allocated.
    let declared = |name: &str, rows: usize, deflate: bool| -> PathBuf {
        let path = dir.join(format!("{name}.hdf5"));
        let f = reopened(&path, |p| p.obs = None);
        let mut b = f.new_dataset::<f32>();
        b = b.chunk([1024, 3]);
        if deflate {
            b = b.deflate(4);
        }
        b.shape([rows, 3]).create("observations").unwrap();
        path
    };
    cases.push(Case {
        name: "declares_billions_of_rows",
        file: declared("declares_billions_of_rows", 3_000_000_000, false),
        field: "observations",
        reason_has: &[
            "[3000000000, 3]",
            "36000000000 bytes once read",
            "read limit",
        ],
        load: Box::new(d4rl_episodes),
    });
    cases.push(Case {
        name: "declares_unstored_rows",
        file: declared("declares_unstored_rows", 100_000_000, false),
        field: "observations",
        reason_has: &["1200000000 bytes", "0 bytes stored", "must all be stored"],
        load: Box::new(d4rl_episodes),
    });
    cases.push(Case {
        name: "declares_unstored_compressed_rows",
        file: declared("declares_unstored_compressed_rows", 10_000_000, true),
        field: "observations",
        reason_has: &["120000000 bytes", "0 bytes stored", "1032-fold"],
        load: Box::new(d4rl_episodes),
    });

    cases
}

/// D4RL files with flags that are not h5py's bool, or that are not (whole) HDF5 files.
fn d4rl_flag_and_file_cases(dir: &Path) -> Vec<Case> {
    let mut cases = Vec::new();
    // Flags stored as an enum that is not h5py's bool: refused before HDF5 converts it.
    let tri = dir.join("enum_flags.hdf5");
    {
        #[derive(hdf5::H5Type, Clone, Copy)]
        #[repr(u8)]
        enum Tri {
            No = 0,
            Yes = 1,
            Maybe = 2,
        }
        let mut flags = vec![Tri::No; N];
        flags[N - 1] = Tri::Yes;
        flags[0] = Tri::Maybe;
        let f = reopened(&tri, |p| p.timeouts = None);
        f.new_dataset_builder()
            .with_data(&flags)
            .create("timeouts")
            .unwrap();
    }
    cases.push(Case {
        name: "enum_flags",
        file: tri,
        field: "timeouts",
        reason_has: &["an enum of 3 members", "expected a flag"],
        load: Box::new(d4rl_episodes),
    });

    // A truncated HDF5 file: the first 60% of a valid one (with next_observations so it is big).
    let full = dir.join("full.hdf5");
    let mut p = valid_parts();
    p.next = p.obs.clone();
    write_parts(&full, &p);
    let bytes = std::fs::read(&full).unwrap();
    let truncated = dir.join("truncated.hdf5");
    std::fs::write(&truncated, &bytes[..bytes.len() * 6 / 10]).unwrap();
    cases.push(Case {
        name: "truncated",
        file: truncated,
        field: "-",
        reason_has: &["not a readable HDF5 file"],
        load: Box::new(d4rl_episodes),
    });
    // Not HDF5 at all.
    let text = dir.join("notes.hdf5");
    std::fs::write(&text, "observations,actions\n1,2\n").unwrap();
    cases.push(Case {
        name: "not_hdf5",
        file: text,
        field: "-",
        reason_has: &["not a readable HDF5 file"],
        load: Box::new(d4rl_episodes),
    });
    cases
}

/// Label sets that do not fit the data they label.
fn label_cases(dir: &Path) -> Vec<Case> {
    let mut cases = Vec::new();
    // Label sets whose indices point past the qlearning view, or whose label is not −1/0/1.
    let good = dir.join("good.hdf5");
    write_parts(&good, &valid_parts());
    let labels_oob = dir.join("labels_oob");
    // The view has 39 rows (40 − 1, the last-row timeout is row 39 and excluded anyway).
    common::write_pt_labels(&labels_oob, "3_q5", &[0, 34, 35], &[1, 2, 3], &[0, 1, -1]);
    let g = good.clone();
    cases.push(Case {
        name: "index_out_of_range",
        file: labels_oob.join("indices_num3_q5"),
        field: "entry 2",
        reason_has: &["[35, 40)", "0..=34", "good.hdf5"],
        load: Box::new(move |p: &Path| {
            let labels = read_human_labels(p)?;
            read_d4rl_qlearning(&g)?
                .join(&labels, &JoinOptions::default())
                .map(|_| ())
        }),
    });
    let labels_bad = dir.join("labels_bad");
    common::write_pt_labels(&labels_bad, "2", &[0, 1], &[1, 2], &[0, 3]);
    cases.push(Case {
        name: "label_out_of_set",
        file: labels_bad.join("label_human"),
        field: "entry 1",
        reason_has: &["label 3"],
        load: Box::new(|p: &Path| read_human_labels(p).map(|_| ())),
    });
    cases
}

/// robomimic files.
fn robomimic_cases(dir: &Path) -> Vec<Case> {
    let mut cases = Vec::new();
    // robomimic: a missing obs key, a dones/actions mismatch, an empty demo, no `data` group.
    let robo = |name: &'static str, edit: &dyn Fn(&hdf5::Group)| -> PathBuf {
        let path = dir.join(format!("{name}.hdf5"));
        let f = hdf5::File::create(&path).unwrap();
        let d = f
            .create_group("data")
            .unwrap()
            .create_group("demo_0")
            .unwrap();
        for g in ["obs", "next_obs"] {
            let og = d.create_group(g).unwrap();
            og.new_dataset_builder()
                .with_data(&Array2::<f64>::zeros((4, 2)))
                .create("a")
                .unwrap();
        }
        d.new_dataset_builder()
            .with_data(&Array2::<f64>::zeros((4, 1)))
            .create("actions")
            .unwrap();
        d.new_dataset_builder()
            .with_data(&Array1::<f64>::zeros(4))
            .create("rewards")
            .unwrap();
        d.new_dataset_builder()
            .with_data(&Array1::<i64>::zeros(4))
            .create("dones")
            .unwrap();
        edit(&d);
        path
    };
    let ropts = || RobomimicOptions {
        obs_keys: vec!["a".into(), "b".into()],
        gamma: 0.99,
    };
    let robo_load = move |p: &Path| read_robomimic(p, &ropts()).map(|_| ());
    cases.push(Case {
        name: "robomimic_missing_key",
        file: robo("robomimic_missing_key", &|_| {}),
        field: "data/demo_0/obs/b",
        reason_has: &["missing dataset", "[\"a\"]", "obs_keys"],
        load: Box::new(robo_load),
    });
    cases.push(Case {
        name: "robomimic_declares_billions",
        file: robo("robomimic_declares_billions", &|d| {
            d.group("obs")
                .unwrap()
                .new_dataset::<f64>()
                .chunk([4096])
                .shape([4_000_000_000usize])
                .create("b")
                .unwrap();
        }),
        field: "data/demo_0/obs/b",
        reason_has: &["[4000000000]", "read limit"],
        load: Box::new(robo_load),
    });
    cases.push(Case {
        name: "robomimic_dones_short",
        file: robo("robomimic_dones_short", &|d| {
            d.unlink("dones").unwrap();
            d.new_dataset_builder()
                .with_data(&Array1::<i64>::zeros(3))
                .create("dones")
                .unwrap();
        }),
        field: "data/demo_0/dones",
        reason_has: &["3 rows", "expected 4"],
        load: Box::new(robo_load),
    });
    cases.push(Case {
        name: "robomimic_empty_demo",
        file: robo("robomimic_empty_demo", &|d| {
            d.unlink("actions").unwrap();
            d.new_dataset_builder()
                .with_data(&Array2::<f64>::zeros((0, 1)))
                .create("actions")
                .unwrap();
        }),
        field: "data/demo_0/actions",
        reason_has: &["empty demo"],
        load: Box::new(robo_load),
    });
    let no_data = dir.join("robomimic_no_data.hdf5");
    write_parts(&no_data, &valid_parts());
    cases.push(Case {
        name: "robomimic_no_data_group",
        file: no_data,
        field: "data",
        reason_has: &["missing group"],
        load: Box::new(robo_load),
    });
    cases
}

/// Minari dataset folders.
fn minari_cases(dir: &Path) -> Vec<Case> {
    let mut cases = Vec::new();
    // Minari: T observations instead of T + 1; a missing `truncations`.
    let minari = |name: &'static str, obs_rows: usize, with_trunc: bool| -> PathBuf {
        let d = dir.join(name);
        std::fs::create_dir_all(&d).unwrap();
        let f = hdf5::File::create(d.join("main_data.hdf5")).unwrap();
        let g = f.create_group("episode_0").unwrap();
        g.new_dataset_builder()
            .with_data(&Array2::<f64>::zeros((obs_rows, 2)))
            .create("observations")
            .unwrap();
        g.new_dataset_builder()
            .with_data(&Array2::<f32>::zeros((3, 1)))
            .create("actions")
            .unwrap();
        g.new_dataset_builder()
            .with_data(&Array1::<f64>::zeros(3))
            .create("rewards")
            .unwrap();
        g.new_dataset_builder()
            .with_data(&Array1::from_elem(3, false))
            .create("terminations")
            .unwrap();
        if with_trunc {
            g.new_dataset_builder()
                .with_data(&Array1::from_elem(3, false))
                .create("truncations")
                .unwrap();
        }
        d
    };
    cases.push(Case {
        name: "minari_obs_rows",
        file: minari("minari_obs_rows", 3, true),
        field: "episode_0/observations",
        reason_has: &["3 rows", "expected 4", "T + 1"],
        load: Box::new(|p: &Path| read_minari(p).map(|_| ())),
    });
    cases.push(Case {
        name: "minari_missing_truncations",
        file: minari("minari_missing_truncations", 4, false),
        field: "episode_0/truncations",
        reason_has: &["missing dataset"],
        load: Box::new(|p: &Path| read_minari(p).map(|_| ())),
    });
    cases
}

/// Transition npz files.
fn npz_cases(dir: &Path) -> Vec<Case> {
    let mut cases = Vec::new();
    // Transition npz with a NaN and with a discount above 1.
    let npz = |name: &'static str, nan: bool| -> PathBuf {
        let path = dir.join(format!("{name}.npz"));
        let mut obs = Array2::<f32>::zeros((4, 2));
        let mut disc = Array1::from_elem(4, 0.9f32);
        if nan {
            obs[[2, 1]] = f32::NAN;
        } else {
            disc[1] = 1.5;
        }
        let mut w = ndarray_npy::NpzWriter::new(std::fs::File::create(&path).unwrap());
        w.add_array("obs", &obs).unwrap();
        w.add_array("action", &Array2::<f32>::zeros((4, 1)))
            .unwrap();
        w.add_array("next_obs", &Array2::<f32>::zeros((4, 2)))
            .unwrap();
        w.add_array("reward", &Array1::<f32>::zeros(4)).unwrap();
        w.add_array("discount", &disc).unwrap();
        w.finish().unwrap();
        path
    };
    cases.push(Case {
        name: "npz_nan",
        file: npz("npz_nan", true),
        field: "obs",
        reason_has: &["finite", "index 5"],
        load: Box::new(|p: &Path| read_transitions_npz(p).map(|_| ())),
    });
    cases.push(Case {
        name: "npz_discount",
        file: npz("npz_discount", false),
        field: "discount",
        reason_has: &["[0, 1]", "index 1"],
        load: Box::new(|p: &Path| read_transitions_npz(p).map(|_| ())),
    });
    cases
}
/// Copies the HDF5 and npz cases into the fuzz corpora (`fuzz/corpus/<target>/seed-<case>`,
/// run with `IPL_FUZZ_SEEDS=fuzz/corpus`; fuzz/README.md), each to the target of its reader.
fn write_fuzz_seeds(corpus: &Path, cases: &[Case]) {
    for c in cases {
        // A Minari case is its dataset folder; the target reads the data file.
        let file = if c.file.is_dir() {
            c.file.join("main_data.hdf5")
        } else {
            c.file.clone()
        };
        let target = match c.name.split('_').next() {
            Some("robomimic") => "robomimic",
            Some("minari") => "minari",
            Some("npz") => "npz",
            _ if file.extension().is_some_and(|e| e == "hdf5") => "d4rl",
            _ => continue,
        };
        let dir = corpus.join(target);
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::copy(&file, dir.join(format!("seed-{}", c.name))).unwrap();
    }
}

#[test]
fn every_malformed_file_gives_its_specific_error_and_none_panics() {
    let dir = tempfile::tempdir().unwrap();
    let cases = corpus(dir.path());
    let mut failures = Vec::new();
    for c in &cases {
        let outcome = catch_unwind(AssertUnwindSafe(|| (c.load)(&c.file)));
        let err = match outcome {
            Err(_) => {
                failures.push(format!("{}: PANICKED", c.name));
                continue;
            }
            Ok(Ok(())) => {
                failures.push(format!("{}: loaded without error", c.name));
                continue;
            }
            Ok(Err(e)) => e,
        };
        let msg = err.to_string();
        match &err {
            IplError::Format {
                path,
                field,
                reason,
            } => {
                let named = path.as_path() == c.file.as_path()
                    || path.starts_with(&c.file)
                    || c.file.starts_with(path.parent().unwrap_or(path));
                if !named {
                    failures.push(format!(
                        "{}: error names {} not {}",
                        c.name,
                        path.display(),
                        c.file.display()
                    ));
                }
                if field != c.field {
                    failures.push(format!(
                        "{}: field `{field}`, expected `{}` ({msg})",
                        c.name, c.field
                    ));
                }
                for want in c.reason_has {
                    if !reason.contains(want) {
                        failures.push(format!("{}: reason lacks `{want}`: {msg}", c.name));
                    }
                }
            }
            other => failures.push(format!("{}: not a Format error: {other:?}", c.name)),
        }
        println!("{:<28} {msg}", c.name);
    }
    if let Some(seeds) = std::env::var_os("IPL_FUZZ_SEEDS") {
        write_fuzz_seeds(Path::new(&seeds), &cases);
    }
    assert!(
        failures.is_empty(),
        "{} of {} cases failed:\n{}",
        failures.len(),
        cases.len(),
        failures.join("\n")
    );
    assert!(cases.len() >= 20);
}

#[test]
fn in_memory_d4rl_arrays_are_checked_too() {
    let err = D4rlArrays::new(
        Array2::zeros((3, 2)),
        Array2::zeros((2, 1)),
        Array1::zeros(3),
        vec![false; 3],
        vec![false; 3],
        None,
    )
    .unwrap_err();
    assert!(
        matches!(&err, IplError::Shape { what, .. } if what == "d4rl actions"),
        "{err}"
    );
    let mut obs = Array2::zeros((3, 2));
    obs[[1, 1]] = f32::NAN;
    let err = D4rlArrays::new(
        obs,
        Array2::zeros((3, 1)),
        Array1::zeros(3),
        vec![false; 3],
        vec![false; 3],
        None,
    )
    .unwrap_err();
    assert!(
        matches!(&err, IplError::InvalidValue { index: 3, .. }),
        "{err}"
    );
}
