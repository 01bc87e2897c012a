//! The npz reader accepts float32 and float64 files, round-trips what the writer produces, and
//! turns every malformed file into a specific `IplError` that names the file and the field.

use ipl_core::IplError;
use ipl_data::{read_preferences_npz, write_preferences_npz, PreferenceDataset, ACTION_CLIP};
use ndarray::{Array, Array1, Array3, ArrayD, IxDyn};
use ndarray_npy::NpzWriter;
use std::fs::File;
use std::path::{Path, PathBuf};

const N: usize = 3;
const L: usize = 4;

/// Valid arrays with distinct, exactly representable values; actions stay inside the clip.
fn valid_arrays() -> Vec<(&'static str, ArrayD<f32>)> {
    let obs = |seg: f32| {
        Array::from_shape_fn((N, L, 2), move |(i, t, k)| {
            seg * 100.0 + (i * 10 + t) as f32 + 0.25 * k as f32
        })
        .into_dyn()
    };
    let act = |seg: f32| {
        Array::from_shape_fn((N, L, 1), move |(i, t, _)| {
            seg * 0.25 - 0.0625 * (i + t) as f32
        })
        .into_dyn()
    };
    vec![
        ("obs_1", obs(1.0)),
        ("obs_2", obs(2.0)),
        ("action_1", act(1.0)),
        ("action_2", act(2.0)),
        ("label", Array1::from(vec![0.0f32, 0.5, 1.0]).into_dyn()),
    ]
}

fn write_f32(path: &Path, arrays: &[(&str, ArrayD<f32>)]) {
    let mut npz = NpzWriter::new_compressed(File::create(path).unwrap());
    for (name, a) in arrays {
        npz.add_array(*name, a).unwrap();
    }
    npz.finish().unwrap();
}

fn write_f64(path: &Path, arrays: &[(&str, ArrayD<f32>)]) {
    let mut npz = NpzWriter::new_compressed(File::create(path).unwrap());
    for (name, a) in arrays {
        npz.add_array(*name, &a.mapv(f64::from)).unwrap();
    }
    npz.finish().unwrap();
}

fn replace(
    mut arrays: Vec<(&'static str, ArrayD<f32>)>,
    name: &str,
    new: ArrayD<f32>,
) -> Vec<(&'static str, ArrayD<f32>)> {
    let slot = arrays.iter_mut().find(|(n, _)| *n == name).unwrap();
    slot.1 = new;
    arrays
}

/// Writes `arrays`, reads them back, and returns the Format error's field and message.
fn format_error(
    dir: &Path,
    file: &str,
    arrays: &[(&str, ArrayD<f32>)],
) -> (String, String, PathBuf) {
    let path = dir.join(file);
    write_f32(&path, arrays);
    expect_format_error(&path)
}

/// Writes the valid arrays with `key` replaced by `new` as `file` (in a fresh directory) and
/// checks that reading it is a Format error for `field` whose message holds each of `wants`.
fn assert_refused(file: &str, key: &str, new: ArrayD<f32>, field: &str, wants: &[&str]) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join(file);
    write_f32(&path, &replace(valid_arrays(), key, new));
    assert_format_error(&path, field, wants);
}

/// Checks that reading `path` is a Format error for `field` whose message holds each of `wants`.
fn assert_format_error(path: &Path, field: &str, wants: &[&str]) {
    let (got, msg, _) = expect_format_error(path);
    assert_eq!(got, field);
    for want in wants {
        assert!(msg.contains(want), "{want:?} in {msg}");
    }
}

fn expect_format_error(path: &Path) -> (String, String, PathBuf) {
    let err = read_preferences_npz(path).expect_err("malformed file must be rejected");
    let msg = err.to_string();
    match err {
        IplError::Format { path: p, field, .. } => {
            assert!(
                msg.contains(&path.display().to_string()),
                "message must name the file: {msg}"
            );
            (field, msg, p)
        }
        other => panic!("expected IplError::Format, got {other:?}"),
    }
}

#[test]
fn float32_and_float64_files_load_and_agree() {
    let dir = tempfile::tempdir().unwrap();
    let (p32, p64) = (dir.path().join("a32.npz"), dir.path().join("a64.npz"));
    write_f32(&p32, &valid_arrays());
    write_f64(&p64, &valid_arrays());
    let a = read_preferences_npz(&p32).unwrap();
    let b = read_preferences_npz(&p64).unwrap();
    assert_eq!(a, b);
    assert_eq!(
        (a.len(), a.segment_len(), a.obs_dim(), a.act_dim()),
        (N, L, 2, 1)
    );
    assert_eq!(
        a.obs_2().as_slice().unwrap(),
        valid_arrays()[1].1.as_slice().unwrap()
    );
}

#[test]
fn write_then_read_is_identical() {
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path().join("src.npz");
    write_f32(&src, &valid_arrays());
    let d = read_preferences_npz(&src).unwrap();
    let out = dir.path().join("out.npz");
    write_preferences_npz(&out, &d).unwrap();
    let back = read_preferences_npz(&out).unwrap();
    assert_eq!(back, d);
    assert_eq!(back.label_counts(), d.label_counts());
}

#[test]
fn write_to_a_missing_directory_is_an_io_error_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let d = PreferenceDataset::new(
        Array3::zeros((1, 2, 1)),
        Array3::zeros((1, 2, 1)),
        Array3::zeros((1, 2, 1)),
        Array3::zeros((1, 2, 1)),
        Array1::zeros(1),
    )
    .unwrap();
    let path = dir.path().join("no/such/dir.npz");
    let err = write_preferences_npz(&path, &d).unwrap_err();
    assert!(matches!(err, IplError::Io { .. }), "{err:?}");
    assert!(err.to_string().contains("dir.npz"));
}

#[test]
fn actions_are_clipped_on_load_after_the_finiteness_check() {
    let dir = tempfile::tempdir().unwrap();
    let mut act = Array3::<f32>::zeros((N, L, 1));
    act[[0, 0, 0]] = 1.0;
    act[[1, 1, 0]] = -3.0;
    act[[2, 2, 0]] = 0.5;
    let arrays = replace(valid_arrays(), "action_2", act.into_dyn());
    let path = dir.path().join("clip.npz");
    write_f32(&path, &arrays);
    let d = read_preferences_npz(&path).unwrap();
    assert_eq!(d.action_2()[[0, 0, 0]], ACTION_CLIP);
    assert_eq!(d.action_2()[[1, 1, 0]], -ACTION_CLIP);
    assert_eq!(d.action_2()[[2, 2, 0]], 0.5);

    // An infinite action must be reported, not clamped into range.
    let mut inf = Array3::<f32>::zeros((N, L, 1));
    inf[[0, 1, 0]] = f32::INFINITY;
    assert_refused(
        "inf.npz",
        "action_1",
        inf.into_dyn(),
        "action_1",
        &["flat index 1"],
    );
}

#[test]
fn wrong_key_name_lists_the_keys_found() {
    let dir = tempfile::tempdir().unwrap();
    let mut arrays = valid_arrays();
    arrays[4].0 = "labels";
    let (field, msg, path) = format_error(dir.path(), "key.npz", &arrays);
    assert_eq!(field, "label");
    assert_eq!(path, dir.path().join("key.npz"));
    assert!(
        msg.contains("missing") && msg.contains("\"labels\""),
        "{msg}"
    );
}

#[test]
fn obs_2_with_another_segment_length_names_the_expected_shape() {
    let short = Array3::<f32>::zeros((N, L - 1, 2)).into_dyn();
    assert_refused(
        "l.npz",
        "obs_2",
        short,
        "obs_2",
        &["[N, L, obs_dim]", "[3, 3, 2]"],
    );
}

#[test]
fn wrong_ranks_are_reported_with_the_expected_rank() {
    let label_2d = Array::<f32, _>::zeros((N, 1)).into_dyn();
    assert_refused(
        "label2d.npz",
        "label",
        label_2d,
        "label",
        &["1-D array [N]", "[3, 1]"],
    );
    let obs_2d = Array::<f32, _>::zeros((N, L)).into_dyn();
    assert_refused(
        "obs2d.npz",
        "obs_1",
        obs_2d,
        "obs_1",
        &["3-D array [N, L, obs_dim]"],
    );
    let wrong_n = Array1::<f32>::zeros(N + 1).into_dyn();
    assert_refused("labeln.npz", "label", wrong_n, "label", &["[N] = [3]"]);
}

#[test]
fn nan_in_obs_1_is_reported_with_its_flat_index() {
    let mut obs = valid_arrays()[0].1.clone();
    obs[IxDyn(&[1, 2, 0])] = f32::NAN;
    // [1, 2, 0] in [3, 4, 2] is 1·8 + 2·2 = 12.
    assert_refused(
        "nan.npz",
        "obs_1",
        obs,
        "obs_1",
        &["flat index 12", "finite"],
    );
}

#[test]
fn label_outside_unit_interval_is_rejected() {
    let label = Array1::from(vec![0.0f32, 2.0, 1.0]).into_dyn();
    assert_refused(
        "y.npz",
        "label",
        label,
        "label",
        &["[0, 1]", "flat index 1"],
    );
}

#[test]
fn empty_dataset_is_rejected() {
    let dir = tempfile::tempdir().unwrap();
    let arrays = vec![
        ("obs_1", Array3::<f32>::zeros((0, L, 2)).into_dyn()),
        ("obs_2", Array3::<f32>::zeros((0, L, 2)).into_dyn()),
        ("action_1", Array3::<f32>::zeros((0, L, 1)).into_dyn()),
        ("action_2", Array3::<f32>::zeros((0, L, 1)).into_dyn()),
        ("label", Array1::<f32>::zeros(0).into_dyn()),
    ];
    let path = dir.path().join("empty.npz");
    write_f32(&path, &arrays);
    assert_format_error(&path, "obs_1", &["N ≥ 1"]);
}

#[test]
fn truncated_zip_is_a_whole_file_format_error() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("cut.npz");
    write_f32(&path, &valid_arrays());
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
    assert_format_error(&path, "-", &["zip"]);

    // Not a zip at all.
    std::fs::write(&path, b"obs_1,obs_2\n1,2\n").unwrap();
    assert_eq!(expect_format_error(&path).0, "-");
}

#[test]
fn integer_arrays_are_rejected_naming_the_dtype() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("int.npz");
    let mut npz = NpzWriter::new(File::create(&path).unwrap());
    for (name, a) in valid_arrays() {
        if name == "label" {
            npz.add_array(name, &Array1::from(vec![0i64, 1, 1]))
                .unwrap();
        } else {
            npz.add_array(name, &a).unwrap();
        }
    }
    npz.finish().unwrap();
    assert_format_error(&path, "label", &["float32 or float64"]);
}

#[test]
fn missing_file_is_an_io_error_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("absent.npz");
    let err = read_preferences_npz(&path).unwrap_err();
    assert!(
        matches!(&err, IplError::Io { path: p, .. } if *p == path),
        "{err:?}"
    );
    assert!(err.to_string().contains("absent.npz"));
}

#[cfg(unix)]
#[test]
fn a_symlink_loop_or_a_dangling_link_is_named_as_what_it_is() {
    let dir = tempfile::tempdir().unwrap();
    let looped = dir.path().join("loop.npz");
    std::os::unix::fs::symlink(&looped, &looped).unwrap();
    let err = ipl_data::detect_format(&looped).unwrap_err().to_string();
    assert!(
        err.starts_with(&looped.display().to_string())
            && err.contains("Too many levels of symbolic links"),
        "{err}"
    );
    assert!(!err.contains("no such file"), "{err}");
    let dangling = dir.path().join("dangling.npz");
    std::os::unix::fs::symlink(dir.path().join("gone.npz"), &dangling).unwrap();
    let err = ipl_data::detect_format(&dangling).unwrap_err().to_string();
    assert!(
        err.contains("a symbolic link to") && err.contains("gone.npz, which does not exist"),
        "{err}"
    );
}

/// An `.npy` stream whose header declares `shape` of f8 elements, followed by `data` bytes.
fn npy_declaring(shape: &str, data: usize) -> Vec<u8> {
    let mut dict = format!("{{'descr': '<f8', 'fortran_order': False, 'shape': {shape}, }}");
    while (10 + dict.len() + 1) % 64 != 0 {
        dict.push(' ');
    }
    dict.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(dict.len() as u16).to_le_bytes());
    out.extend_from_slice(dict.as_bytes());
    out.extend(std::iter::repeat_n(0u8, data));
    out
}

#[test]
fn a_header_declaring_more_than_the_file_holds_is_refused_before_allocating() {
    use std::io::Write;
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("huge.npz");
    // 2 KB of file whose obs_1 header asks for 10⁹ × 100 × 11 float64s (8.8 TB).
    let mut zip = zip6::ZipWriter::new(File::create(&path).unwrap());
    let opts = zip6::write::SimpleFileOptions::default()
        .compression_method(zip6::CompressionMethod::Stored);
    zip.start_file("obs_1.npy", opts).unwrap();
    zip.write_all(&npy_declaring("(1000000000, 100, 11)", 1024))
        .unwrap();
    zip.finish().unwrap();
    assert_format_error(&path, "obs_1", &["declares shape [1000000000, 100, 11]"]);
    // A declared shape that matches its bytes passes this check (and fails later on content).
    let ok = dir.path().join("small.npz");
    let mut zip = zip6::ZipWriter::new(File::create(&ok).unwrap());
    zip.start_file("label.npy", opts).unwrap();
    zip.write_all(&npy_declaring("(4,)", 32)).unwrap();
    zip.finish().unwrap();
    let (_, msg, _) = expect_format_error(&ok);
    assert!(!msg.contains("declares shape"), "{msg}");
}

#[test]
fn zero_wide_observations_or_actions_are_refused_as_no_learner_takes_them() {
    // (class 7 of the hostile-files issue: the reader used to accept what training refuses)
    let dir = tempfile::tempdir().unwrap();
    let empty = |d: usize| Array3::<f32>::zeros((N, L, d)).into_dyn();
    for (key, name) in [("obs", "obs_1"), ("action", "action_1")] {
        let mut arrays = valid_arrays();
        for (k, a) in arrays.iter_mut() {
            if k.starts_with(key) {
                *a = empty(0);
            }
        }
        let path = dir.path().join(format!("{key}0.npz"));
        write_f32(&path, &arrays);
        assert_format_error(&path, name, &["obs_dim and act_dim must be positive"]);
    }
    // the transition and ranking readers say the same
    let t = ipl_data::TransitionDataset::new(
        ndarray::Array2::zeros((3, 0)),
        ndarray::Array2::zeros((3, 1)),
        ndarray::Array2::zeros((3, 0)),
        Array1::from_elem(3, 0.9),
        Array1::zeros(3),
    )
    .unwrap_err()
    .to_string();
    assert!(t.contains("obs_dim and act_dim must be positive"), "{t}");
    let r = ipl_data::RankingDataset::new(
        ndarray::Array4::zeros((1, 2, 2, 1)),
        ndarray::Array4::zeros((1, 2, 2, 0)),
        ndarray::Array2::from_shape_vec((1, 2), vec![1, 0]).unwrap(),
    )
    .unwrap_err()
    .to_string();
    assert!(r.contains("obs_dim and act_dim must be positive"), "{r}");
}
