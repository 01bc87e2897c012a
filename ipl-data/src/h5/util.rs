//! Checked access to HDF5 content: every failure becomes an [`IplError::Format`] naming the
//! file, the dataset path inside it, the row and what was expected.

use hdf5::types::TypeDescriptor;
use hdf5::H5Type;
use hdf5::{Dataset, File, Group, LocationType};
use ipl_core::{IplError, Result};
use ndarray::{s, Array1, Array2};
use std::ops::Range;
use std::path::Path;

use crate::npz::MAX_ARRAY_BYTES;

/// The most a deflate stream expands (its format's limit, about 1032:1).
const MAX_DEFLATE_RATIO: u64 = 1032;

/// Rows read per HDF5 call when a dataset is streamed through a bounded buffer.
pub(crate) const CHUNK_ROWS: usize = 1 << 16;

pub(crate) fn format_err(path: &Path, field: &str, reason: impl Into<String>) -> IplError {
    IplError::Format {
        path: path.to_path_buf(),
        // The empty group path is the file's root group.
        field: if field.is_empty() { "/" } else { field }.to_string(),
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

/// Why a link that exists in `group` cannot be followed, naming where it points: a soft link
/// (to a path that is missing or loops back) or an external link (to a file or object that
/// cannot be opened). `None` for a hard link or a link HDF5 cannot describe.
fn unresolved_link(group: &Group, path: &Path, name: &str) -> Option<String> {
    let info = group
        .links(hdf5::IndexType::Name, hdf5::IterationOrder::Native)
        .ok()?
        .into_iter()
        .find(|(n, _)| n == name)?
        .1;
    let value = link_value(group, name)?;
    match info.link_type {
        hdf5::LinkType::Hard => None,
        hdf5::LinkType::Soft => {
            let target = c_text(&value);
            let own = join_path(group, name);
            let why = if target.trim_start_matches('/') == own || target == name {
                "it points to itself"
            } else {
                "its target is missing, or a chain of soft links loops"
            };
            Some(format!(
                "a soft link to `{target}` that cannot be followed: {why}"
            ))
        }
        hdf5::LinkType::External => {
            let (file, object) = external_target(&value)?;
            let beside = path.parent().unwrap_or(Path::new("")).join(&file);
            let why = if beside.exists() || Path::new(&file).exists() {
                format!("`{object}` cannot be opened in it")
            } else {
                "that file does not exist".to_string()
            };
            Some(format!(
                "an external link to `{object}` in the file {file}: {why}"
            ))
        }
    }
}

/// The path of member `name` of `group` inside the file, without the leading `/`.
fn join_path(group: &Group, name: &str) -> String {
    join(group.name().trim_start_matches('/'), name)
}

/// The text before the first NUL of `bytes`.
fn c_text(bytes: &[u8]) -> String {
    let end = bytes.iter().position(|&b| b == 0).unwrap_or(bytes.len());
    String::from_utf8_lossy(&bytes[..end]).into_owned()
}

/// The stored value of the soft or external link `name` (the target path; for an external
/// link, its packed file and object names), at most 4 KiB of it.
fn link_value(group: &Group, name: &str) -> Option<Vec<u8>> {
    let cname = std::ffi::CString::new(name).ok()?;
    let mut buf = vec![0u8; 4096];
    // SAFETY: `group.id()` is an open group of this process, `cname` a NUL-terminated string,
    // and H5Lget_val writes at most `buf.len()` bytes into `buf`; HDF5's global lock is held
    // as for every call of the hdf5 crate.
    let status = hdf5::sync::sync(|| unsafe {
        hdf5_sys::h5l::H5Lget_val(
            group.id(),
            cname.as_ptr(),
            buf.as_mut_ptr().cast(),
            buf.len(),
            hdf5_sys::h5p::H5P_DEFAULT,
        )
    });
    (status >= 0).then_some(buf)
}

/// The file and object names of an external link's stored value.
fn external_target(value: &[u8]) -> Option<(String, String)> {
    let (mut flags, mut file, mut object) = (0u32, std::ptr::null(), std::ptr::null());
    // SAFETY: `value` is the link value H5Lget_val returned (NUL-padded to its length);
    // H5Lunpack_elink_val only reads it and points `file` and `object` into it.
    let status = hdf5::sync::sync(|| unsafe {
        hdf5_sys::h5l::H5Lunpack_elink_val(
            value.as_ptr().cast(),
            value.len(),
            &mut flags,
            &mut file,
            &mut object,
        )
    });
    if status < 0 || file.is_null() || object.is_null() {
        return None;
    }
    // SAFETY: both point to NUL-terminated strings inside `value`, which outlives them here.
    let text = |p| {
        unsafe { std::ffi::CStr::from_ptr(p) }
            .to_string_lossy()
            .into_owned()
    };
    Some((text(file), text(object)))
}

/// The error for member `name` of `group` that is absent, or present as a link that cannot
/// be followed; `what` is "dataset" or "group".
fn missing(group: &Group, path: &Path, prefix: &str, name: &str, what: &str) -> IplError {
    let field = join(prefix, name);
    if group.link_exists(name) {
        if let Some(why) = unresolved_link(group, path, name) {
            return format_err(path, &field, format!("expected a {what}, found {why}"));
        }
    }
    let found = members(group, path, prefix).unwrap_or_default();
    let place = if prefix.is_empty() {
        "the file".to_string()
    } else {
        format!("`{prefix}`")
    };
    format_err(
        path,
        &field,
        format!("missing {what}; {place} holds {found:?}"),
    )
}

/// Opens the dataset `name` in `group` (whose path in the file is `prefix`).
pub(crate) fn dataset(group: &Group, path: &Path, prefix: &str, name: &str) -> Result<Dataset> {
    let member = Member {
        what: "dataset",
        is: |t| matches!(t, LocationType::Dataset),
        hint: " (a Dict/Tuple space is not supported)",
    };
    member.open(group, path, prefix, name, |g| g.dataset(name))
}

/// Opens the group `name` in `group`.
pub(crate) fn group(parent: &Group, path: &Path, prefix: &str, name: &str) -> Result<Group> {
    let member = Member {
        what: "group",
        is: |t| matches!(t, LocationType::Group),
        hint: "",
    };
    member.open(parent, path, prefix, name, |g| g.group(name))
}

/// The kind of member [`dataset`] and [`group`] open, for their checks and messages.
struct Member {
    /// "dataset" or "group".
    what: &'static str,
    /// Whether a member's location type is this kind.
    is: fn(&LocationType) -> bool,
    /// Appended to the message for a member of another kind.
    hint: &'static str,
}

impl Member {
    /// Opens member `name` of `parent` with `open` once it is known to be of this kind; a
    /// missing member, one of another kind or one HDF5 cannot open is a Format error.
    fn open<T>(
        &self,
        parent: &Group,
        path: &Path,
        prefix: &str,
        name: &str,
        open: impl FnOnce(&Group) -> hdf5::Result<T>,
    ) -> Result<T> {
        let (what, field) = (self.what, join(prefix, name));
        match kind(parent, name) {
            None => Err(missing(parent, path, prefix, name, what)),
            Some(t) if (self.is)(&t) => open(parent)
                .map_err(|e| format_err(path, &field, format!("cannot open the {what}: {e}"))),
            Some(other) => Err(format_err(
                path,
                &field,
                format!("expected a {what}, found a {other:?}{}", self.hint),
            )),
        }
    }
}

/// The element type, or a Format error.
fn descriptor(ds: &Dataset, path: &Path, field: &str) -> Result<TypeDescriptor> {
    ds.dtype()
        .and_then(|t| t.to_descriptor())
        .map_err(|e| format_err(path, field, format!("unreadable element type: {e}")))
}

/// A type's kind in words, for messages. Never the type's Debug form: enum member and
/// compound field names come from the file and need not be valid UTF-8 (formatting one
/// panicked on a fuzzed file).
fn kind_of(t: &TypeDescriptor) -> String {
    match t {
        TypeDescriptor::Integer(_) => "integers".into(),
        TypeDescriptor::Unsigned(_) => "unsigned integers".into(),
        TypeDescriptor::Float(_) => "floats".into(),
        TypeDescriptor::Boolean => "booleans".into(),
        TypeDescriptor::Enum(e) => format!("an enum of {} members", e.members.len()),
        TypeDescriptor::Compound(c) => format!("compounds of {} fields", c.fields.len()),
        TypeDescriptor::FixedArray(..) | TypeDescriptor::VarLenArray(_) => "arrays".into(),
        TypeDescriptor::FixedAscii(_)
        | TypeDescriptor::FixedUnicode(_)
        | TypeDescriptor::VarLenAscii
        | TypeDescriptor::VarLenUnicode => "strings".into(),
        _ => "another type".into(),
    }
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
            format!(
                "elements are {}; expected float32/float64 (or integer) numbers",
                kind_of(&other)
            ),
        )),
    }
}

/// A dataset's shape as `[rows, cols]`: rank 2 as is; rank 1 as `[n, 1]` when `allow_1d`.
/// The shape is checked against the bytes the file holds ([`check_declared_size`]).
pub(crate) fn matrix_shape(
    ds: &Dataset,
    path: &Path,
    field: &str,
    allow_1d: bool,
) -> Result<(usize, usize)> {
    let shape = match ds.shape().as_slice() {
        [n, k] => (*n, *k),
        [n] if allow_1d => (*n, 1),
        other => {
            return Err(format_err(
                path,
                field,
                format!("shape {other:?}; expected a 2-D array [N, dim]"),
            ))
        }
    };
    check_declared_size(ds, path, field)?;
    Ok(shape)
}

/// A dataset's length as a vector: `[n]` or `[n, 1]`, checked against the bytes the file holds.
pub(crate) fn vector_len(ds: &Dataset, path: &Path, field: &str) -> Result<usize> {
    let n = match ds.shape().as_slice() {
        [n] | [n, 1] => *n,
        other => {
            return Err(format_err(
                path,
                field,
                format!("shape {other:?}; expected a 1-D array [N]"),
            ))
        }
    };
    check_declared_size(ds, path, field)?;
    Ok(n)
}

/// Checks a dataset's declared size before anything is allocated for it: a few-kilobyte file
/// may declare billions of rows (HDF5 stores the shape, not the data, of chunks never
/// written), and reading it would abort the process on the allocation. Refused: more than
/// [`MAX_ARRAY_BYTES`] once read as f32; more bytes than the dataset has stored or the file
/// holds (for compressed data, 1032 times that: deflate's largest expansion). Reads then go in
/// blocks of [`CHUNK_ROWS`] rows.
fn check_declared_size(ds: &Dataset, path: &Path, field: &str) -> Result<()> {
    let shape = ds.shape();
    let elements = shape
        .iter()
        .try_fold(1u64, |acc, &d| acc.checked_mul(d as u64))
        .unwrap_or(u64::MAX);
    let item = ds.dtype().map(|t| t.size() as u64).unwrap_or(0);
    let declared = elements.saturating_mul(item);
    let in_memory = elements.saturating_mul(4).max(declared);
    if in_memory > MAX_ARRAY_BYTES {
        return Err(format_err(
            path,
            field,
            format!(
                "declares shape {shape:?} ({in_memory} bytes once read), over the read limit \
                 of {MAX_ARRAY_BYTES} bytes"
            ),
        ));
    }
    let stored = ds.storage_size();
    let file_len = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0);
    // Compressed data states no uncompressed size; deflate (the compressor h5py, D4RL and
    // robomimic use) expands at most 1032-fold, so more than that was never written (HDF5
    // would fill it in).
    let (most, why) = if ds.filters().is_empty() {
        (stored.min(file_len), "uncompressed data must all be stored")
    } else {
        (
            stored.min(file_len).saturating_mul(MAX_DEFLATE_RATIO),
            "compressed data expands at most 1032-fold",
        )
    };
    if declared > most {
        return Err(format_err(
            path,
            field,
            format!(
                "declares shape {shape:?} of {item}-byte elements ({declared} bytes), but the \
                 dataset has {stored} bytes stored in a file of {file_len} bytes ({why})"
            ),
        ));
    }
    Ok(())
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

/// True when every value is finite; a branch-free pass the compiler vectorises (the slow
/// search for the offending row runs only when this fails).
fn all_finite(values: &[f32]) -> bool {
    values
        .chunks(1024)
        .all(|c| c.iter().fold(true, |ok, v| ok & v.is_finite()))
}

/// Errors on the first non-finite value of `values` (row-major, `width` per row), naming its
/// row (offset by `first_row`) and, for matrices, its column.
fn check_finite(
    path: &Path,
    field: &str,
    values: &[f32],
    width: Option<usize>,
    first_row: usize,
) -> Result<()> {
    if all_finite(values) {
        return Ok(());
    }
    let Some(i) = values.iter().position(|v| !v.is_finite()) else {
        return Ok(());
    };
    let at = match width {
        Some(k) => format!("row {}, column {}", first_row + i / k, i % k),
        None => format!("row {}", first_row + i),
    };
    Err(format_err(
        path,
        field,
        format!(
            "non-finite value {} at {at}; expected finite numbers",
            values[i]
        ),
    ))
}

fn read_failed(path: &Path, field: &str, e: hdf5::Error) -> IplError {
    format_err(
        path,
        field,
        format!("cannot read the data (file truncated or corrupt?): {e}"),
    )
}

/// Reads rows `rows` of a 1-D or 2-D dataset, in blocks of [`CHUNK_ROWS`] rows, as one
/// row-major vector of `T` (HDF5 converts the stored type). `check` sees each block and its
/// first row before the next is read, so a bad value stops the read where it is. The caller
/// has checked the shape (and with it the declared size), so the capacity is bounded.
fn read_blocks<T: H5Type + Clone>(
    ds: &Dataset,
    path: &Path,
    field: &str,
    rows: Range<usize>,
    width: usize,
    mut check: impl FnMut(&[T], usize) -> Result<()>,
) -> Result<Vec<T>> {
    let mut out = Vec::with_capacity(rows.len() * width);
    let mut start = rows.start;
    while start < rows.end {
        let stop = (start + CHUNK_ROWS).min(rows.end);
        let block = if ds.ndim() == 1 {
            ds.read_slice_1d::<T, _>(s![start..stop])
                .map(|a| a.into_raw_vec_and_offset().0)
        } else {
            ds.read_slice_2d::<T, _>(s![start..stop, ..])
                .map(|a| a.into_raw_vec_and_offset().0)
        }
        .map_err(|e| read_failed(path, field, e))?;
        check(&block, start)?;
        out.extend_from_slice(&block);
        start = stop;
    }
    Ok(out)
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
    let n = rows.len();
    let v = read_blocks(ds, path, field, rows, k, |b: &[f32], first| {
        check_finite(path, field, b, Some(k), first)
    })?;
    Array2::from_shape_vec((n, k), v).map_err(|e| format_err(path, field, e.to_string()))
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
    let v = read_blocks(ds, path, field, rows, 1, |b: &[f32], first| {
        check_finite(path, field, b, None, first)
    })?;
    Ok(Array1::from(v))
}

/// Reads a whole numeric vector dataset as f32 (finite-checked).
pub(crate) fn read_vector(ds: &Dataset, path: &Path, field: &str) -> Result<Array1<f32>> {
    let n = vector_len(ds, path, field)?;
    read_vector_rows(ds, path, field, 0..n)
}

/// The check of a block that needs none.
fn any_values<T>(_: &[T], _: usize) -> Result<()> {
    Ok(())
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
    let flags = |values: Vec<f64>| -> Result<Vec<bool>> {
        values
            .into_iter()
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
    };
    match descriptor(ds, path, field)? {
        // h5py stores bool as an enum of FALSE and TRUE; any other enum is refused before
        // HDF5 builds a conversion for it (slow for an enum of many members).
        TypeDescriptor::Enum(e) if e.members.len() != 2 => Err(format_err(
            path,
            field,
            format!(
                "an enum of {} members; expected a flag (h5py's bool: FALSE/TRUE)",
                e.members.len()
            ),
        )),
        // Enums (h5py's bool among them) are read as their integer values, never into Rust
        // `bool`: HDF5 writes all-ones bytes for a value with no matching member, which as a
        // `bool` would be undefined behaviour (a fuzzer found it).
        TypeDescriptor::Boolean
        | TypeDescriptor::Enum(_)
        | TypeDescriptor::Integer(_)
        | TypeDescriptor::Unsigned(_) => {
            let v = read_blocks::<i64>(ds, path, field, 0..n, 1, any_values)?;
            flags(v.into_iter().map(|x| x as f64).collect())
        }
        TypeDescriptor::Float(_) => {
            flags(read_blocks::<f64>(ds, path, field, 0..n, 1, any_values)?)
        }
        other => Err(format_err(
            path,
            field,
            format!(
                "elements are {}; expected bool, integer or float flags",
                kind_of(&other)
            ),
        )),
    }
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
