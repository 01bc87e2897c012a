//! Reading and writing feedback datasets in the reference `.npz` format
//! (`np.savez_compressed` with keys `obs_1`, `obs_2`, `action_1`, `action_2`, `label`).

use crate::preference::{check_parts, PreferenceDataset, ACTION_CLIP};
use ipl_core::{IplError, Result};
use ndarray::{Array1, Array3, ArrayD, Ix1, Ix3};
use ndarray_npy::{NpzReader, NpzWriter, ReadNpyError, ReadNpzError};
use std::fs::File;
use std::io::{BufReader, BufWriter, Read, Seek, Write};
use std::path::{Path, PathBuf};

/// The arrays a feedback file must hold, in the order they are checked.
pub const PREFERENCE_KEYS: [&str; 5] = ["obs_1", "obs_2", "action_1", "action_2", "label"];

fn format_error(path: &Path, field: &str, reason: impl Into<String>) -> IplError {
    IplError::Format {
        path: path.to_path_buf(),
        field: field.to_string(),
        reason: reason.into(),
    }
}

/// Reads one array as f32, accepting float32 or float64 storage (the PT files are float64,
/// the MetaWorld ones float32; both become f32, as in the reference loader).
fn read_float_array<R: Read + Seek>(
    npz: &mut NpzReader<R>,
    path: &Path,
    key: &str,
) -> Result<ArrayD<f32>> {
    let describe = |e: ReadNpzError| format_error(path, key, format!("cannot read array: {e}"));
    match npz.by_name::<_, ndarray::IxDyn>(key) {
        Ok(a) => Ok(a),
        Err(ReadNpzError::Npy(ReadNpyError::WrongDescriptor(_))) => {
            match npz.by_name::<ndarray::OwnedRepr<f64>, ndarray::IxDyn>(key) {
                // Narrowing is the intended conversion; values beyond f32's range become ±inf
                // and are then reported by the finiteness check.
                Ok(a) => Ok(a.mapv(|v| v as f32)),
                Err(ReadNpzError::Npy(ReadNpyError::WrongDescriptor(desc))) => Err(format_error(
                    path,
                    key,
                    format!("expected float32 or float64 elements, found dtype {desc}"),
                )),
                Err(e) => Err(describe(e)),
            }
        }
        Err(e) => Err(describe(e)),
    }
}

/// Checks the rank before converting, so that a 2-D `label` or a 2-D `obs_1` is reported with
/// the shape the field should have rather than as a generic dimensionality error.
fn into_rank3(path: &Path, key: &str, expected: &str, a: ArrayD<f32>) -> Result<Array3<f32>> {
    let shape = a.shape().to_vec();
    a.into_dimensionality::<Ix3>().map_err(|_| {
        format_error(
            path,
            key,
            format!("expected a 3-D array {expected}, found shape {shape:?}"),
        )
    })
}

fn into_rank1(path: &Path, key: &str, a: ArrayD<f32>) -> Result<Array1<f32>> {
    let shape = a.shape().to_vec();
    a.into_dimensionality::<Ix1>().map_err(|_| {
        format_error(
            path,
            key,
            format!("expected a 1-D array [N], found shape {shape:?}"),
        )
    })
}

/// Loads a feedback dataset from a reference `.npz` file.
///
/// Each array may be float32 or float64 (converted to f32). After validation (the rules of
/// [`PreferenceDataset::new`]) actions are clipped to `±ACTION_CLIP` like the reference buffer.
///
/// Errors: [`IplError::Io`] when the file cannot be opened; [`IplError::Format`] naming the file
/// and the field for a missing key (with the keys found), a wrong dtype, rank or shape (with the
/// expected shape), a non-finite value (with its flat index), a label outside `[0, 1]`, an empty
/// dataset, or — with field `-` — a file that is not a readable zip archive (truncated, corrupt).
pub fn read_preferences_npz(path: impl AsRef<Path>) -> Result<PreferenceDataset> {
    let path = path.as_ref();
    let file = File::open(path).map_err(|source| IplError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let mut npz = NpzReader::new(BufReader::new(file)).map_err(|e| {
        format_error(
            path,
            "-",
            format!("not a readable npz (zip) archive, truncated or corrupt: {e}"),
        )
    })?;
    let names = npz.names().map_err(|e| {
        format_error(
            path,
            "-",
            format!("cannot list the arrays in the archive: {e}"),
        )
    })?;
    if let Some(missing) = PREFERENCE_KEYS
        .iter()
        .find(|k| !names.iter().any(|n| n == *k))
    {
        return Err(format_error(
            path,
            missing,
            format!("missing array; expected keys {PREFERENCE_KEYS:?}, the file holds {names:?}"),
        ));
    }

    let obs_1 = read_float_array(&mut npz, path, "obs_1")?;
    let obs_1 = into_rank3(path, "obs_1", "[N, L, obs_dim]", obs_1)?;
    let obs_2 = read_float_array(&mut npz, path, "obs_2")?;
    let obs_2 = into_rank3(path, "obs_2", "[N, L, obs_dim]", obs_2)?;
    let action_1 = read_float_array(&mut npz, path, "action_1")?;
    let mut action_1 = into_rank3(path, "action_1", "[N, L, act_dim]", action_1)?;
    let action_2 = read_float_array(&mut npz, path, "action_2")?;
    let mut action_2 = into_rank3(path, "action_2", "[N, L, act_dim]", action_2)?;
    let label = read_float_array(&mut npz, path, "label")?;
    let label = into_rank1(path, "label", label)?;

    check_parts(&obs_1, &action_1, &obs_2, &action_2, &label)
        .map_err(|v| format_error(path, v.field(), v.reason()))?;

    // Clip only after the finiteness check: clamping would otherwise hide an infinite action.
    for a in [&mut action_1, &mut action_2] {
        a.mapv_inplace(|v| v.clamp(-ACTION_CLIP, ACTION_CLIP));
    }
    Ok(PreferenceDataset::from_checked(
        obs_1, action_1, obs_2, action_2, label,
    ))
}

/// Writes a feedback dataset as a compressed `.npz` of float32 arrays under the keys
/// [`PREFERENCE_KEYS`], readable by [`read_preferences_npz`] and by `numpy.load`.
///
/// Errors: [`IplError::Io`] when the file cannot be created or flushed; [`IplError::Format`]
/// naming the array being written when the archive cannot be written.
pub fn write_preferences_npz(path: impl AsRef<Path>, data: &PreferenceDataset) -> Result<()> {
    let path = path.as_ref();
    let io_error = |source| IplError::Io {
        path: PathBuf::from(path),
        source,
    };
    let file = File::create(path).map_err(io_error)?;
    let mut npz = NpzWriter::new_compressed(BufWriter::new(file));
    let write_failed =
        |field: &str, e: ndarray_npy::WriteNpzError| format_error(path, field, e.to_string());
    for (key, array) in [
        ("obs_1", data.obs_1()),
        ("obs_2", data.obs_2()),
        ("action_1", data.action_1()),
        ("action_2", data.action_2()),
    ] {
        npz.add_array(key, array)
            .map_err(|e| write_failed(key, e))?;
    }
    npz.add_array("label", data.label())
        .map_err(|e| write_failed("label", e))?;
    let mut writer = npz.finish().map_err(|e| write_failed("-", e))?;
    writer.flush().map_err(io_error)?;
    Ok(())
}
