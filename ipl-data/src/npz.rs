//! Reading and writing the project's own portable format: `.npz` archives of feedback datasets
//! in the reference layout (`np.savez_compressed` with keys `obs_1`, `obs_2`, `action_1`,
//! `action_2`, `label`), of transition datasets (`obs`, `action`, `next_obs`, `reward`,
//! `discount`) and of K-way ranking datasets (`obs`, `action`, `order`).

use crate::preference::{check_parts, PreferenceDataset, ACTION_CLIP};
use crate::ranking::RankingDataset;
use crate::transitions::TransitionDataset;
use ipl_core::{IplError, Result};
use ndarray::{Array, Array2, ArrayD, Ix1, Ix2, Ix3, Ix4};
use ndarray_npy::{NpzReader, NpzWriter, ReadNpyError, ReadNpzError};
use std::fs::File;
use std::io::{BufReader, Cursor, Read, Seek};
use std::path::Path;

/// The arrays a feedback file must hold, in the order they are checked.
pub const PREFERENCE_KEYS: [&str; 5] = ["obs_1", "obs_2", "action_1", "action_2", "label"];

fn format_error(path: &Path, field: &str, reason: impl Into<String>) -> IplError {
    IplError::Format {
        path: path.to_path_buf(),
        field: field.to_string(),
        reason: reason.into(),
    }
}

/// The most bytes one array of a file may declare before any is allocated: far above the data
/// sets ipl reads (the largest D4RL file's arrays are under 1 GiB), far below what would abort
/// the process on the machines it runs on.
pub const MAX_ARRAY_BYTES: u64 = 8 << 30;

/// Checks every `.npy` member's declared shape against the bytes the zip directory says it
/// holds and against [`MAX_ARRAY_BYTES`], before ndarray-npy allocates what the header asks
/// for: a few-kilobyte file declaring a huge shape is a format error naming the member, not an
/// allocation failure that aborts the process.
fn check_declared_sizes(path: &Path) -> Result<()> {
    let mut zip = zip6::ZipArchive::new(BufReader::new(open_file(path)?)).map_err(|e| {
        format_error(
            path,
            "-",
            format!("not a readable npz (zip) archive, truncated or corrupt: {e}"),
        )
    })?;
    for i in 0..zip.len() {
        let mut member = zip
            .by_index(i)
            .map_err(|e| format_error(path, "-", format!("member {i}: {e}")))?;
        let name = member.name().trim_end_matches(".npy").to_string();
        let stated = member.size();
        // Headers that do not parse are left to ndarray-npy, which names what is wrong.
        let Some((header_len, shape, item)) = npy_header(&mut member) else {
            continue;
        };
        let declared = shape
            .iter()
            .try_fold(item, |acc, d| acc.checked_mul(*d))
            .unwrap_or(u64::MAX);
        let present = stated.saturating_sub(header_len);
        if declared > present || declared > MAX_ARRAY_BYTES {
            return Err(format_error(
                path,
                &name,
                format!(
                    "the header declares shape {shape:?} of {item}-byte elements ({declared} \
                     bytes), but the member holds {present} bytes of data (read limit \
                     {MAX_ARRAY_BYTES} bytes)"
                ),
            ));
        }
    }
    Ok(())
}

/// `(header length in bytes, shape, element size)` of an `.npy` stream, or `None` when the
/// header is not one this check understands.
fn npy_header(r: &mut impl Read) -> Option<(u64, Vec<u64>, u64)> {
    let mut magic = [0u8; 8];
    r.read_exact(&mut magic).ok()?;
    if &magic[..6] != b"\x93NUMPY" {
        return None;
    }
    let (len, prefix) = if magic[6] == 1 {
        let mut l = [0u8; 2];
        r.read_exact(&mut l).ok()?;
        (u64::from(u16::from_le_bytes(l)), 10)
    } else {
        let mut l = [0u8; 4];
        r.read_exact(&mut l).ok()?;
        (u64::from(u32::from_le_bytes(l)), 12)
    };
    let mut dict = vec![0u8; usize::try_from(len).ok()?.min(1 << 16)];
    r.read_exact(&mut dict).ok()?;
    let dict = String::from_utf8_lossy(&dict);
    let descr = dict.split("'descr':").nth(1)?.split('\'').nth(1)?;
    let item: u64 = descr
        .trim_start_matches(['<', '>', '|', '='])
        .get(1..)?
        .parse()
        .ok()?;
    let shape = dict.split("'shape':").nth(1)?;
    let shape = shape.split('(').nth(1)?.split(')').next()?;
    let dims = shape
        .split(',')
        .map(str::trim)
        .filter(|d| !d.is_empty())
        .map(|d| d.trim_end_matches('L').parse().ok())
        .collect::<Option<Vec<u64>>>()?;
    Some((prefix + len, dims, item))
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
fn into_rank<D: ndarray::Dimension, T>(
    path: &Path,
    key: &str,
    expected: &str,
    a: ArrayD<T>,
) -> Result<Array<T, D>> {
    let shape = a.shape().to_vec();
    let rank = D::NDIM.unwrap_or(shape.len());
    a.into_dimensionality::<D>().map_err(|_| {
        format_error(
            path,
            key,
            format!("expected a {rank}-D array {expected}, found shape {shape:?}"),
        )
    })
}

/// Reads array `key` as f32 ([`read_float_array`]) of rank `D` ([`into_rank`], `expected`
/// naming its shape).
fn read_rank<D: ndarray::Dimension, R: Read + Seek>(
    npz: &mut NpzReader<R>,
    path: &Path,
    key: &str,
    expected: &str,
) -> Result<Array<f32, D>> {
    into_rank::<D, _>(path, key, expected, read_float_array(npz, path, key)?)
}

/// Opens `path` for reading; a failure is an [`IplError::Io`] naming it.
fn open_file(path: &Path) -> Result<File> {
    File::open(path).map_err(|source| IplError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Opens `path` as an npz (zip) archive, a file that is not one being a Format error (field `-`).
fn open_archive(path: &Path) -> Result<NpzReader<BufReader<File>>> {
    NpzReader::new(BufReader::new(open_file(path)?)).map_err(|e| {
        format_error(
            path,
            "-",
            format!("not a readable npz (zip) archive, truncated or corrupt: {e}"),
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
    check_declared_sizes(path)?;
    let mut npz = open_archive(path)?;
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

    let obs_1 = read_rank::<Ix3, _>(&mut npz, path, "obs_1", "[N, L, obs_dim]")?;
    let obs_2 = read_rank::<Ix3, _>(&mut npz, path, "obs_2", "[N, L, obs_dim]")?;
    let mut action_1 = read_rank::<Ix3, _>(&mut npz, path, "action_1", "[N, L, act_dim]")?;
    let mut action_2 = read_rank::<Ix3, _>(&mut npz, path, "action_2", "[N, L, act_dim]")?;
    let label = read_rank::<Ix1, _>(&mut npz, path, "label", "[N]")?;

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
    write_npz(path.as_ref(), |npz| {
        for (key, array) in [
            ("obs_1", data.obs_1()),
            ("obs_2", data.obs_2()),
            ("action_1", data.action_1()),
            ("action_2", data.action_2()),
        ] {
            npz.add_array(key, array).map_err(|e| (key, e))?;
        }
        npz.add_array("label", data.label())
            .map_err(|e| ("label", e))
    })
}

/// The field that failed and why, while an archive is written.
type AddFailed = (&'static str, ndarray_npy::WriteNpzError);

/// Writes a compressed `.npz` whose arrays `add` puts in. The archive is built in memory and
/// then written atomically ([`ipl_core::fs::write_atomic`]): a failure (a full disk) leaves no
/// partial file and no temporary one, and an existing `path` keeps its content.
///
/// Errors: [`IplError::Io`] naming `path` when it cannot be written; [`IplError::Format`]
/// naming the array being written when the archive cannot be built.
fn write_npz(
    path: &Path,
    add: impl FnOnce(&mut NpzWriter<Cursor<Vec<u8>>>) -> std::result::Result<(), AddFailed>,
) -> Result<()> {
    let mut npz = NpzWriter::new_compressed(Cursor::new(Vec::new()));
    add(&mut npz).map_err(|(field, e)| format_error(path, field, e.to_string()))?;
    let bytes = npz
        .finish()
        .map_err(|e| format_error(path, "-", e.to_string()))?
        .into_inner();
    ipl_core::fs::write_atomic(path, &bytes)
}

/// The arrays of a transition file (the project's own portable format for D_o), in the order
/// they are checked: `obs [N, o]`, `action [N, a]`, `next_obs [N, o]`, `reward [N]`,
/// `discount [N]` (γ·(1 − terminal)), float32 or float64.
pub const TRANSITION_KEYS: [&str; 5] = ["obs", "action", "next_obs", "reward", "discount"];

/// The array names in an `.npz` file (without the `.npy` suffix).
///
/// Errors: [`IplError::Io`] when the file cannot be opened; [`IplError::Format`] (field `-`)
/// when it is not a readable zip archive.
pub fn npz_keys(path: impl AsRef<Path>) -> Result<Vec<String>> {
    let path = path.as_ref();
    let mut npz = open_archive(path)?;
    npz.names()
        .map(|names| {
            names
                .into_iter()
                .map(|n| n.strip_suffix(".npy").map(str::to_string).unwrap_or(n))
                .collect()
        })
        .map_err(|e| format_error(path, "-", format!("cannot list the arrays: {e}")))
}

/// Opens an `.npz` whose declared sizes fit the budget and that holds every array of `keys`
/// (else an error listing the keys it does hold).
fn open_with_keys(path: &Path, keys: &[&str]) -> Result<NpzReader<BufReader<File>>> {
    check_declared_sizes(path)?;
    let names = npz_keys(path)?;
    if let Some(missing) = keys.iter().find(|k| !names.iter().any(|n| n == *k)) {
        return Err(format_error(
            path,
            missing,
            format!("missing array; expected keys {keys:?}, the file holds {names:?}"),
        ));
    }
    NpzReader::new(BufReader::new(open_file(path)?))
        .map_err(|e| format_error(path, "-", format!("not a readable npz archive: {e}")))
}

/// Loads a transition dataset from an `.npz` with [`TRANSITION_KEYS`] (as written by
/// [`write_transitions_npz`]); values are checked like [`TransitionDataset::new`] and errors
/// name the file and the array.
///
/// Errors: [`IplError::Io`] when the file cannot be opened; [`IplError::Format`] naming the
/// file and the field for a missing key, wrong dtype or rank, row counts that disagree, a
/// non-finite value, a discount outside `[0, 1]` or an empty dataset.
pub fn read_transitions_npz(path: impl AsRef<Path>) -> Result<TransitionDataset> {
    let path = path.as_ref();
    let mut npz = open_with_keys(path, &TRANSITION_KEYS)?;
    let obs = read_rank::<Ix2, _>(&mut npz, path, "obs", "[N, obs_dim]")?;
    let action = read_rank::<Ix2, _>(&mut npz, path, "action", "[N, act_dim]")?;
    let next_obs = read_rank::<Ix2, _>(&mut npz, path, "next_obs", "[N, obs_dim]")?;
    let reward = read_rank::<Ix1, _>(&mut npz, path, "reward", "[N]")?;
    let discount = read_rank::<Ix1, _>(&mut npz, path, "discount", "[N]")?;
    TransitionDataset::new(obs, action, next_obs, discount, reward).map_err(|e| in_file(path, e))
}

/// A validation error of arrays read from `path` as a [`IplError::Format`] naming the file and
/// the array (the last word of the error's `what`).
fn in_file(path: &Path, e: IplError) -> IplError {
    match e {
        IplError::Shape {
            what,
            expected,
            got,
        } => format_error(
            path,
            what.rsplit(' ').next().unwrap_or("-"),
            format!("expected shape {expected}, found {got}"),
        ),
        IplError::InvalidValue {
            what,
            index,
            reason,
        } => format_error(
            path,
            what.rsplit(' ').next().unwrap_or("-"),
            format!("{reason} at flat index {index}"),
        ),
        other => other,
    }
}

/// Writes a transition dataset as a compressed `.npz` of float32 arrays under
/// [`TRANSITION_KEYS`], readable by [`read_transitions_npz`] and `numpy.load`.
///
/// Errors: [`IplError::Io`] / [`IplError::Format`] as [`write_preferences_npz`].
pub fn write_transitions_npz(path: impl AsRef<Path>, data: &TransitionDataset) -> Result<()> {
    write_npz(path.as_ref(), |npz| {
        for (key, array) in [
            ("obs", data.obs()),
            ("action", data.action()),
            ("next_obs", data.next_obs()),
        ] {
            npz.add_array(key, array).map_err(|e| (key, e))?;
        }
        for (key, array) in [("reward", data.reward()), ("discount", data.discount())] {
            npz.add_array(key, array).map_err(|e| (key, e))?;
        }
        Ok(())
    })
}

/// The arrays of a ranking file, in the order they are checked: `obs [N, K, L, obs_dim]`,
/// `action [N, K, L, act_dim]` (float32 or float64) and `order [N, K]` (integers: `order[n, k]`
/// is the segment of query `n` ranked `k`-th, best first).
pub const RANKING_KEYS: [&str; 3] = ["obs", "action", "order"];

/// Reads `order` as `[N, K]` indices from int64, int32 or uint8 storage (what `numpy.argsort`
/// and hand-written files give), refusing negative entries.
fn read_order<R: Read + Seek>(npz: &mut NpzReader<R>, path: &Path) -> Result<Array2<usize>> {
    let key = "order";
    let wide: ArrayD<i64> = match npz.by_name::<ndarray::OwnedRepr<i64>, ndarray::IxDyn>(key) {
        Ok(a) => a,
        Err(ReadNpzError::Npy(ReadNpyError::WrongDescriptor(_))) => {
            match npz.by_name::<ndarray::OwnedRepr<i32>, ndarray::IxDyn>(key) {
                Ok(a) => a.mapv(i64::from),
                Err(ReadNpzError::Npy(ReadNpyError::WrongDescriptor(_))) => npz
                    .by_name::<ndarray::OwnedRepr<u8>, ndarray::IxDyn>(key)
                    .map(|a| a.mapv(i64::from))
                    .map_err(|e| {
                        format_error(
                            path,
                            key,
                            format!("expected int64, int32 or uint8 elements: {e}"),
                        )
                    })?,
                Err(e) => return Err(format_error(path, key, format!("cannot read array: {e}"))),
            }
        }
        Err(e) => return Err(format_error(path, key, format!("cannot read array: {e}"))),
    };
    if let Some((index, v)) = wide.iter().enumerate().find(|(_, v)| **v < 0) {
        return Err(format_error(
            path,
            key,
            format!("expected segment indices ≥ 0, found {v} at flat index {index}"),
        ));
    }
    into_rank::<Ix2, _>(path, key, "[N, K]", wide.mapv(|v| v as usize))
}

/// Loads a K-way ranking dataset from an `.npz` with [`RANKING_KEYS`] (as written by
/// [`write_rankings_npz`]). Values are checked like [`RankingDataset::new`] (shapes, every
/// `order` row a permutation of `0..K`, finiteness); actions are then clipped to
/// `±ACTION_CLIP` like preference files.
///
/// Errors: [`IplError::Io`] when the file cannot be opened; [`IplError::Format`] naming the file
/// and the array for a missing key, wrong dtype, rank or shape, a row of `order` that is not a
/// permutation, a non-finite value, or an empty dataset.
pub fn read_rankings_npz(path: impl AsRef<Path>) -> Result<RankingDataset> {
    let path = path.as_ref();
    let mut npz = open_with_keys(path, &RANKING_KEYS)?;
    let obs = read_rank::<Ix4, _>(&mut npz, path, "obs", "[N, K, L, obs_dim]")?;
    let action = read_rank::<Ix4, _>(&mut npz, path, "action", "[N, K, L, act_dim]")?;
    let order = read_order(&mut npz, path)?;
    if obs.shape()[0] != order.nrows() || obs.shape()[1] != order.ncols() {
        return Err(format_error(
            path,
            "order",
            format!(
                "expected shape [{}, {}] (N and K of obs), found {:?}",
                obs.shape()[0],
                obs.shape()[1],
                order.shape()
            ),
        ));
    }
    // checked before clipping, so that an infinite action is reported, not clamped
    let data = RankingDataset::new(obs, action, order).map_err(|e| in_file(path, e))?;
    Ok(data.with_clipped_actions(ACTION_CLIP))
}

/// Writes a ranking dataset as a compressed `.npz` under [`RANKING_KEYS`] (`obs`, `action` as
/// float32, `order` as int64), readable by [`read_rankings_npz`] and `numpy.load`.
///
/// Errors: [`IplError::Io`] / [`IplError::Format`] as [`write_preferences_npz`].
pub fn write_rankings_npz(path: impl AsRef<Path>, data: &RankingDataset) -> Result<()> {
    write_npz(path.as_ref(), |npz| {
        for (key, array) in [("obs", data.obs()), ("action", data.action())] {
            npz.add_array(key, array).map_err(|e| (key, e))?;
        }
        npz.add_array("order", &data.order().mapv(|v| v as i64))
            .map_err(|e| ("order", e))
    })
}
