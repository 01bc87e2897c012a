//! Checked access to HDF5 content: every failure becomes an [`IplError::Format`] naming the
//! file, the dataset path inside it, the row and what was expected.

use hdf5::types::TypeDescriptor;
use hdf5::{Dataset, File, Group, LocationType};
use ipl_core::{IplError, Result};
use ndarray::{s, Array1, Array2};
use std::ops::Range;
use std::path::Path;

/// Rows read per HDF5 call when a dataset is streamed through a bounded buffer.
pub(crate) const CHUNK_ROWS: usize = 1 << 16;

pub(crate) fn format_err(path: &Path, field: &str, reason: impl Into<String>) -> IplError {
    IplError::Format {
        path: path.to_path_buf(),
        field: field.to_string(),
        reason: reason.into(),
    }
}

/// Opens an HDF5 file for reading.
pub(crate) fn open(path: &Path) -> Result<File> {
    if let Err(source) = std::fs::metadata(path) {
        return Err(IplError::Io {
            path: path.to_path_buf(),
            source,
        });
    }
    File::open(path).map_err(|e| {
        format_err(
            path,
            "-",
            format!("not a readable HDF5 file (truncated, corrupt or another format): {e}"),
        )
    })
}

/// Joins a group path and a member name for messages (`data/demo_0` + `obs` → `data/demo_0/obs`).
pub(crate) fn join(prefix: &str, name: &str) -> String {
    if prefix.is_empty() {
        name.to_string()
    } else {
        format!("{prefix}/{name}")
    }
}

/// The member names of a group, sorted bytewise (h5py's order for files that do not track
/// creation order: `demo_0, demo_1, demo_10, …`).
pub(crate) fn members(group: &Group, path: &Path, field: &str) -> Result<Vec<String>> {
    let mut names = group
        .member_names()
        .map_err(|e| format_err(path, field, format!("cannot list the group's members: {e}")))?;
    names.sort();
    Ok(names)
}

/// What kind of object `name` is inside `group`, or `None` when absent.
pub(crate) fn kind(group: &Group, name: &str) -> Option<LocationType> {
    if !group.link_exists(name) {
        return None;
    }
    group.loc_type_by_name(name).ok()
}

/// Opens the dataset `name` in `group` (whose path in the file is `prefix`).
pub(crate) fn dataset(group: &Group, path: &Path, prefix: &str, name: &str) -> Result<Dataset> {
    let field = join(prefix, name);
    match kind(group, name) {
        None => {
            let found = members(group, path, prefix).unwrap_or_default();
            let place = if prefix.is_empty() {
                "the file".to_string()
            } else {
                format!("`{prefix}`")
            };
            Err(format_err(
                path,
                &field,
                format!("missing dataset; {place} holds {found:?}"),
            ))
        }
        Some(LocationType::Dataset) => group
            .dataset(name)
            .map_err(|e| format_err(path, &field, format!("cannot open the dataset: {e}"))),
        Some(other) => Err(format_err(
            path,
            &field,
            format!("expected a dataset, found a {other:?} (a Dict/Tuple space is not supported)"),
        )),
    }
}

/// Opens the group `name` in `group`.
pub(crate) fn group(parent: &Group, path: &Path, prefix: &str, name: &str) -> Result<Group> {
    let field = join(prefix, name);
    match kind(parent, name) {
        None => {
            let found = members(parent, path, prefix).unwrap_or_default();
            let place = if prefix.is_empty() {
                "the file".to_string()
            } else {
                format!("`{prefix}`")
            };
            Err(format_err(
                path,
                &field,
                format!("missing group; {place} holds {found:?}"),
            ))
        }
        Some(LocationType::Group) => parent
            .group(name)
            .map_err(|e| format_err(path, &field, format!("cannot open the group: {e}"))),
        Some(other) => Err(format_err(
            path,
            &field,
            format!("expected a group, found a {other:?}"),
        )),
    }
}

/// The element type, or a Format error.
fn descriptor(ds: &Dataset, path: &Path, field: &str) -> Result<TypeDescriptor> {
    ds.dtype()
        .and_then(|t| t.to_descriptor())
        .map_err(|e| format_err(path, field, format!("unreadable element type: {e}")))
}

/// Checks that the dataset holds numbers (float or integer) that can be read as f32.
pub(crate) fn check_numeric(ds: &Dataset, path: &Path, field: &str) -> Result<()> {
    match descriptor(ds, path, field)? {
        TypeDescriptor::Float(_) | TypeDescriptor::Integer(_) | TypeDescriptor::Unsigned(_) => {
            Ok(())
        }
        other => Err(format_err(
            path,
            field,
            format!("elements are {other:?}; expected float32/float64 (or integer) numbers"),
        )),
    }
}

/// A dataset's shape as `[rows, cols]`: rank 2 as is; rank 1 as `[n, 1]` when `allow_1d`.
pub(crate) fn matrix_shape(
    ds: &Dataset,
    path: &Path,
    field: &str,
    allow_1d: bool,
) -> Result<(usize, usize)> {
    match ds.shape().as_slice() {
        [n, k] => Ok((*n, *k)),
        [n] if allow_1d => Ok((*n, 1)),
        other => Err(format_err(
            path,
            field,
            format!("shape {other:?}; expected a 2-D array [N, dim]"),
        )),
    }
}

/// A dataset's length as a vector: `[n]` or `[n, 1]`.
pub(crate) fn vector_len(ds: &Dataset, path: &Path, field: &str) -> Result<usize> {
    match ds.shape().as_slice() {
        [n] | [n, 1] => Ok(*n),
        other => Err(format_err(
            path,
            field,
            format!("shape {other:?}; expected a 1-D array [N]"),
        )),
    }
}

/// Checks a row count against the one the layout requires.
pub(crate) fn expect_rows(
    path: &Path,
    field: &str,
    got: usize,
    want: usize,
    because: &str,
) -> Result<()> {
    if got == want {
        Ok(())
    } else {
        Err(format_err(
            path,
            field,
            format!("{got} rows; expected {want} ({because})"),
        ))
    }
}

/// Errors on the first non-finite value, naming its row (offset by `first_row`) and column.
/// True when every value is finite; a branch-free pass the compiler vectorises (the slow
/// search for the offending row runs only when this fails).
fn all_finite(values: &[f32]) -> bool {
    values
        .chunks(1024)
        .all(|c| c.iter().fold(true, |ok, v| ok & v.is_finite()))
}

pub(crate) fn check_finite_rows(
    path: &Path,
    field: &str,
    a: &Array2<f32>,
    first_row: usize,
) -> Result<()> {
    if a.as_slice_memory_order().is_some_and(all_finite) {
        return Ok(());
    }
    for (r, row) in a.outer_iter().enumerate() {
        if let Some(c) = row.iter().position(|v| !v.is_finite()) {
            return Err(format_err(
                path,
                field,
                format!(
                    "non-finite value {} at row {}, column {c}; expected finite numbers",
                    row[c],
                    first_row + r
                ),
            ));
        }
    }
    Ok(())
}

pub(crate) fn check_finite_vec(
    path: &Path,
    field: &str,
    a: &Array1<f32>,
    first_row: usize,
) -> Result<()> {
    if a.as_slice_memory_order().is_some_and(all_finite) {
        return Ok(());
    }
    match a.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(i) => Err(format_err(
            path,
            field,
            format!(
                "non-finite value {} at row {}; expected finite numbers",
                a[i],
                first_row + i
            ),
        )),
    }
}

fn read_failed(path: &Path, field: &str, e: hdf5::Error) -> IplError {
    format_err(
        path,
        field,
        format!("cannot read the data (file truncated or corrupt?): {e}"),
    )
}

/// Reads rows `rows` of a numeric `[N, k]` (or, with `allow_1d`, `[N]`) dataset as f32 and
/// checks they are finite.
pub(crate) fn read_rows(
    ds: &Dataset,
    path: &Path,
    field: &str,
    rows: Range<usize>,
    allow_1d: bool,
) -> Result<Array2<f32>> {
    check_numeric(ds, path, field)?;
    let (_, k) = matrix_shape(ds, path, field, allow_1d)?;
    let first = rows.start;
    let a = if ds.ndim() == 1 {
        let v: Array1<f32> = ds
            .read_slice_1d(s![rows])
            .map_err(|e| read_failed(path, field, e))?;
        v.insert_axis(ndarray::Axis(1))
    } else if rows.is_empty() {
        Array2::zeros((0, k))
    } else {
        ds.read_slice_2d(s![rows, ..])
            .map_err(|e| read_failed(path, field, e))?
    };
    check_finite_rows(path, field, &a, first)?;
    Ok(a)
}

/// Reads a whole numeric `[N, k]` dataset as f32 (finite-checked).
pub(crate) fn read_matrix(
    ds: &Dataset,
    path: &Path,
    field: &str,
    allow_1d: bool,
) -> Result<Array2<f32>> {
    let (n, _) = matrix_shape(ds, path, field, allow_1d)?;
    read_rows(ds, path, field, 0..n, allow_1d)
}

/// Reads elements `rows` of a numeric `[N]` or `[N, 1]` dataset as f32 (finite-checked).
pub(crate) fn read_vector_rows(
    ds: &Dataset,
    path: &Path,
    field: &str,
    rows: Range<usize>,
) -> Result<Array1<f32>> {
    check_numeric(ds, path, field)?;
    vector_len(ds, path, field)?;
    let first = rows.start;
    let v: Array1<f32> = if ds.ndim() == 1 {
        ds.read_slice_1d(s![rows])
            .map_err(|e| read_failed(path, field, e))?
    } else {
        let m: Array2<f32> = ds
            .read_slice_2d(s![rows, ..])
            .map_err(|e| read_failed(path, field, e))?;
        let len = m.len();
        m.into_shape_with_order(len)
            .map_err(|e| format_err(path, field, e.to_string()))?
    };
    check_finite_vec(path, field, &v, first)?;
    Ok(v)
}

/// Reads a whole numeric vector dataset as f32 (finite-checked).
pub(crate) fn read_vector(ds: &Dataset, path: &Path, field: &str) -> Result<Array1<f32>> {
    let n = vector_len(ds, path, field)?;
    read_vector_rows(ds, path, field, 0..n)
}

/// Reads a flag vector stored as bool (h5py's enum), integers or floats; every value must be
/// 0 or 1.
pub(crate) fn read_flags(ds: &Dataset, path: &Path, field: &str) -> Result<Vec<bool>> {
    let n = vector_len(ds, path, field)?;
    let bad = |i: usize, v: String| {
        format_err(
            path,
            field,
            format!("value {v} at row {i}; expected a flag (0/1 or false/true)"),
        )
    };
    match descriptor(ds, path, field)? {
        TypeDescriptor::Boolean | TypeDescriptor::Enum(_) => {
            let v: Vec<bool> = ds.read_raw().map_err(|e| {
                format_err(
                    path,
                    field,
                    format!("cannot read as booleans (an enum other than FALSE/TRUE?): {e}"),
                )
            })?;
            Ok(v)
        }
        TypeDescriptor::Integer(_) | TypeDescriptor::Unsigned(_) => {
            let v: Vec<i64> = ds.read_raw().map_err(|e| read_failed(path, field, e))?;
            v.into_iter()
                .enumerate()
                .map(|(i, x)| match x {
                    0 => Ok(false),
                    1 => Ok(true),
                    _ => Err(bad(i, x.to_string())),
                })
                .collect()
        }
        TypeDescriptor::Float(_) => {
            let v: Vec<f64> = ds.read_raw().map_err(|e| read_failed(path, field, e))?;
            v.into_iter()
                .enumerate()
                .map(|(i, x)| {
                    if x == 0.0 {
                        Ok(false)
                    } else if x == 1.0 {
                        Ok(true)
                    } else {
                        Err(bad(i, x.to_string()))
                    }
                })
                .collect()
        }
        other => Err(format_err(
            path,
            field,
            format!("elements are {other:?}; expected bool, integer or float flags"),
        )),
    }
    .and_then(|v: Vec<bool>| {
        if v.len() == n {
            Ok(v)
        } else {
            Err(format_err(
                path,
                field,
                format!("read {} values; expected {n}", v.len()),
            ))
        }
    })
}

/// Creates a dataset holding `data` (f32 matrix) in `group`.
pub(crate) fn write_matrix(
    group: &Group,
    path: &Path,
    name: &str,
    data: &Array2<f32>,
) -> Result<()> {
    group
        .new_dataset_builder()
        .with_data(data)
        .create(name)
        .map(|_| ())
        .map_err(|e| format_err(path, name, format!("cannot write the dataset: {e}")))
}

/// Creates a dataset holding `data` (f32 vector) in `group`.
pub(crate) fn write_vector(
    group: &Group,
    path: &Path,
    name: &str,
    data: &Array1<f32>,
) -> Result<()> {
    group
        .new_dataset_builder()
        .with_data(data)
        .create(name)
        .map(|_| ())
        .map_err(|e| format_err(path, name, format!("cannot write the dataset: {e}")))
}

/// Creates a bool dataset (h5py reads it as numpy bool).
pub(crate) fn write_flags(group: &Group, path: &Path, name: &str, data: &[bool]) -> Result<()> {
    let a = ndarray::ArrayView1::from(data);
    group
        .new_dataset_builder()
        .with_data(&a)
        .create(name)
        .map(|_| ())
        .map_err(|e| format_err(path, name, format!("cannot write the dataset: {e}")))
}

/// Creates (truncating) an HDF5 file for writing.
pub(crate) fn create(path: &Path) -> Result<File> {
    File::create(path).map_err(|e| format_err(path, "-", format!("cannot create the file: {e}")))
}
