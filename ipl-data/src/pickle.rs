//! A minimal reader for the Python pickles that hold human preference labels: a 1-D numpy
//! integer array (the Preference Transformer `indices*` files, the Uni-RLHF `indices_*` and
//! `human_label_*` files) or a list of Python ints (the PT `label_human` files).
//!
//! No Python is needed. The reader is a small pickle virtual machine that understands the opcodes
//! of protocols 2 to 5 that such files use, and only the callables numpy's pickles call:
//! `numpy.core.multiarray._reconstruct` + `numpy.dtype` (protocols ≤ 4, numpy 1.x and 2.x module
//! names), `numpy.core.numeric._frombuffer` (protocol 5), `_codecs.encode` (protocol 2 bytes) and
//! `numpy.core.multiarray.scalar` (numpy integer scalars inside a list). Anything else — another
//! global, a dict, an object array, out-of-band buffers — is refused with an error naming the
//! file, the opcode and its byte offset, so arbitrary pickles are never executed or trusted.

use ipl_core::{IplError, Result};
use std::collections::HashMap;
use std::path::Path;

/// Upper bound on the elements of one array or list, far above any label file (PT: ≤ 1,000;
/// Uni-RLHF: 2,000), so a corrupt length field cannot make the reader allocate gigabytes.
const MAX_ELEMENTS: usize = 1 << 28;

/// Deepest nesting of tuples/lists accepted (numpy's array state nests three levels), so that
/// neither building nor dropping a value can exhaust the stack.
const MAX_DEPTH: usize = 6;

/// Elements that memo lookups may copy in total beyond the file's own size, so a small file
/// cannot expand into gigabytes by fetching the same memoised list again and again.
const COPY_BUDGET: usize = 1 << 20;

/// Reads a pickle holding a 1-D numpy integer array (any width, either byte order) or a
/// list/tuple of ints, and returns its values in order.
///
/// Errors: [`IplError::Io`] when the file cannot be read; [`IplError::Format`] (field `-`) when
/// the bytes are not such a pickle — truncated, an unsupported opcode or callable, a non-integer
/// or multi-dimensional array, a value outside `i64` — with the byte offset where it went wrong.
pub fn read_int_pickle(path: impl AsRef<Path>) -> Result<Vec<i64>> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).map_err(|source| IplError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    parse_int_pickle(&bytes).map_err(|reason| IplError::Format {
        path: path.to_path_buf(),
        field: "-".into(),
        reason,
    })
}

/// [`read_int_pickle`] on bytes already in memory; the error is the reason only (the caller
/// knows the file).
pub fn parse_int_pickle(bytes: &[u8]) -> std::result::Result<Vec<i64>, String> {
    let value = Machine::new(bytes).run()?;
    into_ints(value)
}

/// Element type of a numpy integer array.
#[derive(Debug, Clone, Copy, PartialEq)]
struct IntDtype {
    signed: bool,
    size: usize,
    big_endian: bool,
}

impl IntDtype {
    /// Parses numpy's dtype string (`i4`, `<i8`, `u1`, `int64`, …).
    fn parse(s: &str) -> std::result::Result<Self, String> {
        let (order, body) = match s.as_bytes().first() {
            Some(b'<' | b'=' | b'|') => (Some(false), &s[1..]),
            Some(b'>') => (Some(true), &s[1..]),
            _ => (None, s),
        };
        let (signed, size) = match body {
            "i1" | "int8" | "b" => (true, 1),
            "i2" | "int16" | "h" => (true, 2),
            "i4" | "int32" | "i" | "l" => (true, 4),
            "i8" | "int64" | "q" => (true, 8),
            "u1" | "uint8" | "B" => (false, 1),
            "u2" | "uint16" | "H" => (false, 2),
            "u4" | "uint32" | "I" | "L" => (false, 4),
            "u8" | "uint64" | "Q" => (false, 8),
            other => {
                return Err(format!(
                    "numpy array of dtype `{other}`; expected an integer dtype (int8…int64, \
                     uint8…uint64)"
                ))
            }
        };
        Ok(Self {
            signed,
            size,
            big_endian: order.unwrap_or(false),
        })
    }

    /// Decodes one element.
    fn decode(&self, b: &[u8]) -> std::result::Result<i64, String> {
        let mut buf = [0u8; 8];
        if self.big_endian {
            buf[8 - self.size..].copy_from_slice(b);
            buf.reverse();
        } else {
            buf[..self.size].copy_from_slice(b);
        }
        let raw = u64::from_le_bytes(buf);
        if self.signed {
            // Sign-extend from `size` bytes.
            let shift = 64 - 8 * self.size as u32;
            Ok(((raw << shift) as i64) >> shift)
        } else {
            i64::try_from(raw).map_err(|_| format!("uint64 value {raw} does not fit in i64"))
        }
    }

    fn decode_all(&self, data: &[u8], count: usize) -> std::result::Result<Vec<i64>, String> {
        if data.len() != count * self.size {
            return Err(format!(
                "array data holds {} bytes; expected {count} elements × {} bytes = {}",
                data.len(),
                self.size,
                count * self.size
            ));
        }
        data.chunks_exact(self.size)
            .map(|c| self.decode(c))
            .collect()
    }
}

/// The values the machine can hold. Only what numpy integer arrays and int lists need.
#[derive(Debug, Clone)]
enum Value {
    Mark,
    None,
    Bool(bool),
    Int(i64),
    /// A float (never valid in a label file; kept to report it).
    Float,
    Str(String),
    Bytes(Vec<u8>),
    Tuple(Vec<Value>),
    List(Vec<Value>),
    /// A module attribute pushed by GLOBAL / STACK_GLOBAL.
    Global(String),
    /// `numpy.dtype(...)`, before and after its BUILD.
    Dtype(IntDtypeOrOther),
    /// `_reconstruct(ndarray, (0,), b'b')` awaiting its BUILD state.
    PendingArray,
    /// A finished 1-D integer array.
    Array(Vec<i64>),
}

/// A dtype that may or may not be an integer one; the error is deferred until the array is
/// built, so that the message can say what the array holds.
#[derive(Debug, Clone)]
enum IntDtypeOrOther {
    Int(IntDtype),
    Other(String),
}

struct Machine<'a> {
    bytes: &'a [u8],
    pos: usize,
    stack: Vec<Value>,
    memo: HashMap<usize, Value>,
    /// Elements memo lookups may still copy.
    budget: usize,
}

/// Nesting depth (bounded by [`MAX_DEPTH`] for every value the machine builds).
fn depth(v: &Value) -> usize {
    match v {
        Value::Tuple(items) | Value::List(items) => 1 + items.iter().map(depth).max().unwrap_or(0),
        _ => 0,
    }
}

/// Elements a copy of `v` allocates (roughly; bytes count per 8).
fn weight(v: &Value) -> usize {
    match v {
        Value::Tuple(items) | Value::List(items) => 1 + items.iter().map(weight).sum::<usize>(),
        Value::Bytes(b) => 1 + b.len() / 8,
        Value::Str(s) => 1 + s.len() / 8,
        Value::Array(a) => 1 + a.len(),
        _ => 1,
    }
}

/// Wraps `items` in a tuple or list after checking the nesting bound.
fn container(items: Vec<Value>, list: bool, op_at: usize) -> std::result::Result<Value, String> {
    if items.iter().map(depth).max().unwrap_or(0) + 1 > MAX_DEPTH {
        return Err(format!(
            "containers nested deeper than {MAX_DEPTH} at offset {op_at}; a label file holds a \
             flat array or list"
        ));
    }
    Ok(if list {
        Value::List(items)
    } else {
        Value::Tuple(items)
    })
}

fn type_name(v: &Value) -> &'static str {
    match v {
        Value::Mark => "mark",
        Value::None => "None",
        Value::Bool(_) => "bool",
        Value::Int(_) => "int",
        Value::Float => "float",
        Value::Str(_) => "str",
        Value::Bytes(_) => "bytes",
        Value::Tuple(_) => "tuple",
        Value::List(_) => "list",
        Value::Global(_) => "global",
        Value::Dtype(_) => "numpy.dtype",
        Value::PendingArray => "numpy.ndarray (unfinished)",
        Value::Array(_) => "numpy.ndarray",
    }
}

/// What the pickle must evaluate to: an integer array or a list/tuple of ints.
fn into_ints(v: Value) -> std::result::Result<Vec<i64>, String> {
    match v {
        Value::Array(a) => Ok(a),
        Value::List(items) | Value::Tuple(items) => items
            .into_iter()
            .enumerate()
            .map(|(i, item)| match item {
                Value::Int(x) => Ok(x),
                Value::Bool(b) => Ok(i64::from(b)),
                other => Err(format!(
                    "list element {i} is a {}; expected an int",
                    type_name(&other)
                )),
            })
            .collect(),
        other => Err(format!(
            "the pickle holds a {}; expected a 1-D numpy integer array or a list of ints",
            type_name(&other)
        )),
    }
}

/// The callables numpy pickles reference, under numpy 1.x (`numpy.core`) and 2.x
/// (`numpy._core`) module names.
fn known_global(module: &str, name: &str) -> Option<&'static str> {
    let core = matches!(module, "numpy.core.multiarray" | "numpy._core.multiarray");
    let numeric = matches!(module, "numpy.core.numeric" | "numpy._core.numeric");
    match (module, name) {
        (_, "_reconstruct") if core => Some("_reconstruct"),
        (_, "scalar") if core => Some("scalar"),
        (_, "_frombuffer") if numeric => Some("_frombuffer"),
        ("numpy", "ndarray") => Some("ndarray"),
        ("numpy", "dtype") => Some("dtype"),
        ("_codecs", "encode") => Some("encode"),
        _ => None,
    }
}

fn shape_1d(v: &Value) -> std::result::Result<usize, String> {
    let Value::Tuple(dims) = v else {
        return Err(format!(
            "array shape is a {}; expected a tuple",
            type_name(v)
        ));
    };
    let dims: Vec<i64> = dims
        .iter()
        .map(|d| match d {
            Value::Int(x) => Ok(*x),
            other => Err(format!(
                "array shape holds a {}; expected ints",
                type_name(other)
            )),
        })
        .collect::<std::result::Result<_, _>>()?;
    match dims.as_slice() {
        [n] if *n >= 0 && (*n as u64) <= MAX_ELEMENTS as u64 => Ok(*n as usize),
        [n] => Err(format!("array length {n} is out of range")),
        _ => Err(format!("array of shape {dims:?}; expected a 1-D array")),
    }
}

fn dtype_of(v: &Value) -> std::result::Result<IntDtype, String> {
    match v {
        Value::Dtype(IntDtypeOrOther::Int(d)) => Ok(*d),
        Value::Dtype(IntDtypeOrOther::Other(msg)) => Err(msg.clone()),
        other => Err(format!("array dtype is a {}", type_name(other))),
    }
}

impl<'a> Machine<'a> {
    fn new(bytes: &'a [u8]) -> Self {
        Self {
            bytes,
            pos: 0,
            stack: Vec::new(),
            memo: HashMap::new(),
            budget: COPY_BUDGET + bytes.len(),
        }
    }

    fn take(&mut self, n: usize) -> std::result::Result<&'a [u8], String> {
        let end = self
            .pos
            .checked_add(n)
            .filter(|&e| e <= self.bytes.len())
            .ok_or_else(|| {
                format!(
                    "truncated pickle: needs {n} more bytes at offset {}, the file has {}",
                    self.pos,
                    self.bytes.len()
                )
            })?;
        let out = &self.bytes[self.pos..end];
        self.pos = end;
        Ok(out)
    }

    fn u8(&mut self) -> std::result::Result<u8, String> {
        Ok(self.take(1)?[0])
    }

    fn le<const N: usize>(&mut self) -> std::result::Result<[u8; N], String> {
        let mut out = [0u8; N];
        out.copy_from_slice(self.take(N)?);
        Ok(out)
    }

    fn len_u32(&mut self) -> std::result::Result<usize, String> {
        Ok(u32::from_le_bytes(self.le::<4>()?) as usize)
    }

    fn len_u64(&mut self) -> std::result::Result<usize, String> {
        let n = u64::from_le_bytes(self.le::<8>()?);
        usize::try_from(n)
            .ok()
            .filter(|&n| n <= self.bytes.len())
            .ok_or_else(|| format!("length {n} at offset {} exceeds the file", self.pos - 8))
    }

    /// A newline-terminated text argument (protocol 0 opcodes GLOBAL, INT, PUT, GET …).
    fn line(&mut self) -> std::result::Result<&'a str, String> {
        let start = self.pos;
        let rest = &self.bytes[start..];
        let nl = rest
            .iter()
            .position(|&b| b == b'\n')
            .ok_or_else(|| format!("truncated pickle: unterminated text argument at {start}"))?;
        self.pos = start + nl + 1;
        std::str::from_utf8(&rest[..nl])
            .map_err(|_| format!("text argument at offset {start} is not UTF-8"))
    }

    fn utf8(&mut self, n: usize) -> std::result::Result<Value, String> {
        let at = self.pos;
        let b = self.take(n)?;
        String::from_utf8(b.to_vec())
            .map(Value::Str)
            .map_err(|_| format!("string at offset {at} is not UTF-8"))
    }

    fn pop(&mut self, op_at: usize) -> std::result::Result<Value, String> {
        match self.stack.pop() {
            Some(Value::Mark) | None => Err(format!("stack underflow at offset {op_at}")),
            Some(v) => Ok(v),
        }
    }

    /// Pops everything above the topmost MARK (and the mark).
    fn pop_mark(&mut self, op_at: usize) -> std::result::Result<Vec<Value>, String> {
        let mark = self
            .stack
            .iter()
            .rposition(|v| matches!(v, Value::Mark))
            .ok_or_else(|| format!("no MARK on the stack at offset {op_at}"))?;
        let items = self.stack.split_off(mark + 1);
        self.stack.pop();
        Ok(items)
    }

    /// The memo index operand of a PUT (`q`, `r`, `p`) or GET (`h`, `j`, `g`) opcode `op`: one
    /// byte, four little-endian bytes, or a decimal line.
    fn memo_index(&mut self, op: u8, op_at: usize) -> std::result::Result<usize, String> {
        match op {
            b'q' | b'h' => Ok(self.u8()? as usize),
            b'r' | b'j' => self.len_u32(),
            _ => {
                let what = if op == b'p' { "PUT" } else { "GET" };
                let line = self.line()?;
                line.parse()
                    .map_err(|_| format!("{what} index `{line}` at offset {op_at}"))
            }
        }
    }

    fn memo_put(&mut self, idx: usize, op_at: usize) -> std::result::Result<(), String> {
        let top = self
            .stack
            .last()
            .cloned()
            .ok_or_else(|| format!("memoize on an empty stack at offset {op_at}"))?;
        let w = weight(&top);
        if w > self.budget {
            return Err(format!("pickle expands beyond its size at offset {op_at}"));
        }
        self.budget -= w;
        self.memo.insert(idx, top);
        Ok(())
    }

    fn memo_get(&mut self, idx: usize, op_at: usize) -> std::result::Result<(), String> {
        let v = self
            .memo
            .get(&idx)
            .ok_or_else(|| format!("memo entry {idx} is not defined (offset {op_at})"))?;
        let w = weight(v);
        if w > self.budget {
            return Err(format!(
                "pickle expands beyond its size (memo entry {idx} fetched at offset {op_at})"
            ));
        }
        self.budget -= w;
        self.stack.push(v.clone());
        Ok(())
    }

    fn push_global(
        &mut self,
        module: &str,
        name: &str,
        op_at: usize,
    ) -> std::result::Result<(), String> {
        match known_global(module, name) {
            Some(g) => {
                self.stack.push(Value::Global(g.to_string()));
                Ok(())
            }
            None => Err(format!(
                "unsupported callable `{module}.{name}` at offset {op_at}; expected a numpy \
                 integer array or a list of ints"
            )),
        }
    }

    fn extend_list(&mut self, items: Vec<Value>, op_at: usize) -> std::result::Result<(), String> {
        if items.iter().map(depth).max().unwrap_or(0) + 1 >= MAX_DEPTH {
            return Err(format!(
                "containers nested deeper than {MAX_DEPTH} at offset {op_at}; a label file holds \
                 a flat array or list"
            ));
        }
        match self.stack.last_mut() {
            Some(Value::List(list)) => {
                if list.len() + items.len() > MAX_ELEMENTS {
                    return Err(format!("list longer than {MAX_ELEMENTS} at offset {op_at}"));
                }
                list.extend(items);
                Ok(())
            }
            Some(other) => Err(format!(
                "APPEND(S) onto a {} at offset {op_at}; expected a list",
                type_name(other)
            )),
            None => Err(format!("APPEND(S) on an empty stack at offset {op_at}")),
        }
    }

    fn reduce(&mut self, op_at: usize) -> std::result::Result<(), String> {
        let args = self.pop(op_at)?;
        let func = self.pop(op_at)?;
        let Value::Global(func) = func else {
            return Err(format!(
                "REDUCE calls a {} at offset {op_at}; expected a numpy callable",
                type_name(&func)
            ));
        };
        let Value::Tuple(args) = args else {
            return Err(format!(
                "REDUCE arguments are not a tuple at offset {op_at}"
            ));
        };
        let result = match (func.as_str(), args.as_slice()) {
            ("_reconstruct", [Value::Global(cls), ..]) if cls == "ndarray" => Value::PendingArray,
            ("dtype", [Value::Str(s), ..]) => Value::Dtype(match IntDtype::parse(s) {
                Ok(d) => IntDtypeOrOther::Int(d),
                Err(e) => IntDtypeOrOther::Other(e),
            }),
            // Protocol 2 stores bytes as `_codecs.encode(latin-1 text, "latin1")`.
            ("encode", [Value::Str(text), Value::Str(codec)]) if codec == "latin1" => Value::Bytes(
                text.chars()
                    .map(|c| u8::try_from(u32::from(c)))
                    .collect::<std::result::Result<_, _>>()
                    .map_err(|_| format!("latin-1 text with a non-latin-1 char at {op_at}"))?,
            ),
            // Protocol 5: `_frombuffer(buffer, dtype, shape, order)`.
            ("_frombuffer", [Value::Bytes(data), dtype, shape, _order]) => {
                let dtype = dtype_of(dtype)?;
                let n = shape_1d(shape)?;
                Value::Array(dtype.decode_all(data, n)?)
            }
            // A numpy integer scalar: `scalar(dtype, bytes)`.
            ("scalar", [dtype, Value::Bytes(data)]) => {
                let dtype = dtype_of(dtype)?;
                let v = dtype.decode_all(data, 1)?;
                Value::Int(v[0])
            }
            (f, a) => {
                return Err(format!(
                    "unexpected call {f}({}) at offset {op_at}",
                    a.iter().map(type_name).collect::<Vec<_>>().join(", ")
                ))
            }
        };
        self.stack.push(result);
        Ok(())
    }

    fn build(&mut self, op_at: usize) -> std::result::Result<(), String> {
        let state = self.pop(op_at)?;
        let target = self.pop(op_at)?;
        let built = match (target, state) {
            // dtype state: (version, byteorder, subarray, names, fields, elsize, alignment, flags)
            (Value::Dtype(d), Value::Tuple(st)) => {
                let order = st.get(1).and_then(|v| match v {
                    Value::Str(s) => Some(s.clone()),
                    _ => None,
                });
                Value::Dtype(match (d, order.as_deref()) {
                    (IntDtypeOrOther::Int(mut d), Some(">")) => {
                        d.big_endian = true;
                        IntDtypeOrOther::Int(d)
                    }
                    (IntDtypeOrOther::Int(mut d), Some("<" | "|" | "=")) => {
                        d.big_endian = false;
                        IntDtypeOrOther::Int(d)
                    }
                    (d, _) => d,
                })
            }
            // ndarray state: (version, shape, dtype, is_fortran, raw data)
            (Value::PendingArray, Value::Tuple(st)) => {
                let [_, shape, dtype, _fortran, data] = st.as_slice() else {
                    return Err(format!(
                        "ndarray state has {} fields at offset {op_at}; expected 5",
                        st.len()
                    ));
                };
                let n = shape_1d(shape)?;
                let dtype = dtype_of(dtype)?;
                let Value::Bytes(data) = data else {
                    return Err(format!(
                        "ndarray data is a {} at offset {op_at}; expected raw bytes (an object \
                         array is not supported)",
                        type_name(data)
                    ));
                };
                Value::Array(dtype.decode_all(data, n)?)
            }
            (t, s) => {
                return Err(format!(
                    "BUILD of a {} with a {} at offset {op_at} is not supported",
                    type_name(&t),
                    type_name(&s)
                ))
            }
        };
        self.stack.push(built);
        Ok(())
    }

    fn run(mut self) -> std::result::Result<Value, String> {
        loop {
            let op_at = self.pos;
            let op = self.u8().map_err(|_| {
                format!("truncated pickle: no STOP opcode before the end ({op_at} bytes)")
            })?;
            match op {
                0x80 => {
                    let proto = self.u8()?;
                    if proto > 5 {
                        return Err(format!("pickle protocol {proto}; expected 2 to 5"));
                    }
                }
                0x95 => {
                    self.take(8)?; // FRAME length: frames are read straight through
                }
                b'.' => {
                    let v = self.pop(op_at)?;
                    return Ok(v);
                }
                b'(' => self.stack.push(Value::Mark),
                b'N' => self.stack.push(Value::None),
                0x88 => self.stack.push(Value::Bool(true)),
                0x89 => self.stack.push(Value::Bool(false)),
                b'K' => {
                    let v = self.u8()?;
                    self.stack.push(Value::Int(i64::from(v)));
                }
                b'M' => {
                    let v = u16::from_le_bytes(self.le::<2>()?);
                    self.stack.push(Value::Int(i64::from(v)));
                }
                b'J' => {
                    let v = i32::from_le_bytes(self.le::<4>()?);
                    self.stack.push(Value::Int(i64::from(v)));
                }
                0x8a => {
                    // LONG1: little-endian two's complement of n ≤ 8 bytes
                    let n = self.u8()? as usize;
                    if n > 8 {
                        return Err(format!(
                            "integer of {n} bytes at offset {op_at} exceeds i64"
                        ));
                    }
                    let b = self.take(n)?;
                    let mut buf = if b.last().is_some_and(|&x| x & 0x80 != 0) {
                        [0xffu8; 8]
                    } else {
                        [0u8; 8]
                    };
                    buf[..n].copy_from_slice(b);
                    self.stack.push(Value::Int(i64::from_le_bytes(buf)));
                }
                b'I' | b'L' => {
                    let text = self.line()?.trim_end_matches('L');
                    let v = match text {
                        "01" => Value::Bool(true),
                        "00" => Value::Bool(false),
                        t => Value::Int(t.parse().map_err(|_| {
                            format!("integer `{t}` at offset {op_at} is not an i64")
                        })?),
                    };
                    self.stack.push(v);
                }
                b'G' => {
                    self.take(8)?;
                    self.stack.push(Value::Float);
                }
                0x8c => {
                    let n = self.u8()? as usize;
                    let v = self.utf8(n)?;
                    self.stack.push(v);
                }
                b'X' => {
                    let n = self.len_u32()?;
                    let v = self.utf8(n)?;
                    self.stack.push(v);
                }
                0x8d => {
                    let n = self.len_u64()?;
                    let v = self.utf8(n)?;
                    self.stack.push(v);
                }
                b'C' | b'U' => {
                    let n = self.u8()? as usize;
                    let b = self.take(n)?.to_vec();
                    self.stack.push(Value::Bytes(b));
                }
                b'B' | b'T' => {
                    let n = self.len_u32()?;
                    let b = self.take(n)?.to_vec();
                    self.stack.push(Value::Bytes(b));
                }
                0x8e | 0x96 => {
                    let n = self.len_u64()?;
                    let b = self.take(n)?.to_vec();
                    self.stack.push(Value::Bytes(b));
                }
                b')' => self.stack.push(Value::Tuple(Vec::new())),
                b't' => {
                    let items = self.pop_mark(op_at)?;
                    self.stack.push(container(items, false, op_at)?);
                }
                0x85..=0x87 => {
                    let n = (op - 0x84) as usize;
                    if self.stack.len() < n
                        || self.stack[self.stack.len() - n..]
                            .iter()
                            .any(|v| matches!(v, Value::Mark))
                    {
                        return Err(format!("stack underflow at offset {op_at}"));
                    }
                    let items = self.stack.split_off(self.stack.len() - n);
                    self.stack.push(container(items, false, op_at)?);
                }
                b']' => self.stack.push(Value::List(Vec::new())),
                b'l' => {
                    let items = self.pop_mark(op_at)?;
                    self.stack.push(container(items, true, op_at)?);
                }
                b'a' => {
                    let v = self.pop(op_at)?;
                    self.extend_list(vec![v], op_at)?;
                }
                b'e' => {
                    let items = self.pop_mark(op_at)?;
                    self.extend_list(items, op_at)?;
                }
                b'c' => {
                    let module = self.line()?.to_string();
                    let name = self.line()?.to_string();
                    self.push_global(&module, &name, op_at)?;
                }
                0x93 => {
                    let name = self.pop(op_at)?;
                    let module = self.pop(op_at)?;
                    match (module, name) {
                        (Value::Str(m), Value::Str(n)) => self.push_global(&m, &n, op_at)?,
                        _ => return Err(format!("STACK_GLOBAL without names at offset {op_at}")),
                    }
                }
                0x94 => {
                    let idx = self.memo.len();
                    self.memo_put(idx, op_at)?;
                }
                b'q' | b'r' | b'p' => {
                    let idx = self.memo_index(op, op_at)?;
                    self.memo_put(idx, op_at)?;
                }
                b'h' | b'j' | b'g' => {
                    let idx = self.memo_index(op, op_at)?;
                    self.memo_get(idx, op_at)?;
                }
                b'R' => self.reduce(op_at)?,
                b'b' => self.build(op_at)?,
                0x97 | 0x98 => {
                    return Err(format!(
                        "out-of-band pickle buffer at offset {op_at} is not supported; re-save \
                         the file with pickle.dump (in-band data)"
                    ))
                }
                other => {
                    return Err(format!(
                        "unsupported pickle opcode 0x{other:02x} at offset {op_at}; expected a \
                         numpy integer array or a list of ints"
                    ))
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hex(s: &str) -> Vec<u8> {
        (0..s.len())
            .step_by(2)
            .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
            .collect()
    }

    // Byte-exact `pickle.dumps(value, protocol=p).hex()` from Python 3.11 + numpy 2.4.
    /// `np.array([3, 1, 2], dtype=np.int32)`, protocol 4 (what PT's indices files are).
    const NP_I32_P4: &str = "80049595000000000000008c166e756d70792e5f636f72652e6d756c74696172726179948c0c5f7265636f6e7374727563749493948c056e756d7079948c076e6461727261799493944b0085944301629487945294284b014b03859468038c0564747970659493948c02693494898887945294284b038c013c944e4e4e4affffffff4affffffff4b0074946289430c030000000100000002000000947494622e";
    /// The same array, protocol 2 (bytes via `_codecs.encode`).
    const NP_I32_P2: &str = "8002636e756d70792e5f636f72652e6d756c746961727261790a5f7265636f6e7374727563740a7100636e756d70790a6e6461727261790a71014b00857102635f636f646563730a656e636f64650a7103580100000062710458060000006c6174696e317105867106527107877108527109284b014b0385710a636e756d70790a64747970650a710b58020000006934710c898887710d52710e284b0358010000003c710f4e4e4e4affffffff4affffffff4b0074711062896803580c00000003000000010000000200000071116805867112527113747114622e";
    /// `np.array([-7, 40000000000], dtype=np.int64)`, protocol 5 (`_frombuffer`).
    const NP_I64_P5: &str = "80059584000000000000008c136e756d70792e5f636f72652e6e756d65726963948c0b5f66726f6d62756666657294939428961000000000000000f9ffffffffffffff00902f5009000000948c056e756d7079948c0564747970659493948c02693894898887945294284b038c013c944e4e4e4affffffff4affffffff4b007494624b0285948c014394749452942e";
    /// `np.array([5, 7], dtype='>i8')`, protocol 4.
    const NP_BE_I8_P4: &str = "80049599000000000000008c166e756d70792e5f636f72652e6d756c74696172726179948c0c5f7265636f6e7374727563749493948c056e756d7079948c076e6461727261799493944b0085944301629487945294284b014b02859468038c0564747970659493948c02693894898887945294284b038c013e944e4e4e4affffffff4affffffff4b0074946289431000000000000000050000000000000007947494622e";
    /// `[0, 1, -1, 1]`, protocol 4 (what PT's `label_human` files are).
    const LIST_P4: &str = "80049510000000000000005d94284b004b014affffffff4b01652e";
    /// `[np.int64(1), np.int64(-1)]`, protocol 4.
    const LIST_NP_SCALARS_P4: &str = "80049581000000000000005d94288c166e756d70792e5f636f72652e6d756c74696172726179948c067363616c61729493948c056e756d7079948c0564747970659493948c02693894898887945294284b038c013c944e4e4e4affffffff4affffffff4b00749462430801000000000000009486945294680368094308ffffffffffffffff9486945294652e";
    /// `np.array([1.0])`, protocol 4.
    const NP_F8_P4: &str = "80049591000000000000008c166e756d70792e5f636f72652e6d756c74696172726179948c0c5f7265636f6e7374727563749493948c056e756d7079948c076e6461727261799493944b0085944301629487945294284b014b01859468038c0564747970659493948c02663894898887945294284b038c013c944e4e4e4affffffff4affffffff4b00749462894308000000000000f03f947494622e";
    /// `np.zeros((2, 2), dtype=np.int64)`, protocol 4.
    const NP_2D_P4: &str = "800495ab000000000000008c166e756d70792e5f636f72652e6d756c74696172726179948c0c5f7265636f6e7374727563749493948c056e756d7079948c076e6461727261799493944b0085944301629487945294284b014b024b02869468038c0564747970659493948c02693894898887945294284b038c013c944e4e4e4affffffff4affffffff4b007494628943200000000000000000000000000000000000000000000000000000000000000000947494622e";

    #[test]
    fn parses_the_shapes_label_files_use() {
        assert_eq!(parse_int_pickle(&hex(NP_I32_P4)), Ok(vec![3, 1, 2]));
        assert_eq!(parse_int_pickle(&hex(NP_I32_P2)), Ok(vec![3, 1, 2]));
        assert_eq!(
            parse_int_pickle(&hex(NP_I64_P5)),
            Ok(vec![-7, 40_000_000_000])
        );
        assert_eq!(parse_int_pickle(&hex(NP_BE_I8_P4)), Ok(vec![5, 7]));
        assert_eq!(parse_int_pickle(&hex(LIST_P4)), Ok(vec![0, 1, -1, 1]));
        assert_eq!(parse_int_pickle(&hex(LIST_NP_SCALARS_P4)), Ok(vec![1, -1]));
    }

    #[test]
    fn numpy_1x_module_names_are_accepted() {
        // numpy 1.x writes `numpy.core.multiarray`; swap the 22-byte module name for the
        // 21-byte old one and fix the SHORT_BINUNICODE length and the frame length.
        let mut bytes = hex(NP_I32_P4);
        let new = b"numpy._core.multiarray";
        let at = bytes.windows(new.len()).position(|w| w == new).unwrap();
        bytes.splice(at..at + new.len(), b"numpy.core.multiarray".iter().copied());
        bytes[at - 1] = 21;
        bytes[3] -= 1;
        assert_eq!(parse_int_pickle(&bytes), Ok(vec![3, 1, 2]));
    }

    #[test]
    fn decodes_widths_and_byte_orders() {
        let be = IntDtype::parse(">i8").unwrap();
        assert_eq!(be.decode(&[0, 0, 0, 0, 0, 0, 0, 5]), Ok(5));
        let le = IntDtype::parse("i2").unwrap();
        assert_eq!(le.decode(&[0xfe, 0xff]), Ok(-2));
        let u = IntDtype::parse("u1").unwrap();
        assert_eq!(u.decode(&[0xff]), Ok(255));
        let u8 = IntDtype::parse("u8").unwrap();
        assert!(u8.decode(&[0xff; 8]).is_err());
        assert!(IntDtype::parse("f8").is_err());
    }

    #[test]
    fn rejects_what_it_does_not_understand() {
        let err = parse_int_pickle(&hex(NP_F8_P4)).unwrap_err();
        assert!(err.contains("`f8`"), "{err}");
        let err = parse_int_pickle(&hex(NP_2D_P4)).unwrap_err();
        assert!(err.contains("[2, 2]") && err.contains("1-D"), "{err}");
        let list = hex(LIST_P4);
        let err = parse_int_pickle(&list[..list.len() - 3]).unwrap_err();
        assert!(err.contains("truncated"), "{err}");
        let arr = hex(NP_I32_P4);
        let err = parse_int_pickle(&arr[..arr.len() / 2]).unwrap_err();
        assert!(err.contains("truncated"), "{err}");
        // EMPTY_DICT is not supported.
        let err = parse_int_pickle(&hex("80047d942e")).unwrap_err();
        assert!(err.contains("opcode 0x7d"), "{err}");
        // GLOBAL os.system is never resolved.
        let err = parse_int_pickle(b"\x80\x02cos\nsystem\n.").unwrap_err();
        assert!(err.contains("os.system"), "{err}");
        // A bare float.
        let err = parse_int_pickle(&hex("800447400000000000000a2e")).unwrap_err();
        assert!(err.contains("float"), "{err}");
        assert!(parse_int_pickle(&[]).is_err());
        assert!(parse_int_pickle(b"not a pickle").is_err());
    }

    #[test]
    fn hostile_nesting_and_expansion_are_refused_without_exhausting_memory() {
        // 100,000 empty lists appended into each other: refused at depth MAX_DEPTH.
        let mut deep = vec![0x80, 4];
        deep.extend(std::iter::repeat_n(b']', 100_000));
        deep.extend(std::iter::repeat_n(b'a', 99_999));
        deep.push(b'.');
        let err = parse_int_pickle(&deep).unwrap_err();
        assert!(err.contains("nested deeper"), "{err}");
        // A 1,000-int list memoised, then fetched 100,000 times: over the copy budget.
        let mut wide = vec![0x80, 4, b']', b'('];
        for _ in 0..1000 {
            wide.extend([b'K', 1]);
        }
        wide.extend([b'e', 0x94, b']', b'(']);
        for _ in 0..100_000 {
            wide.extend([b'h', 0]);
        }
        wide.extend([b'e', b'.']);
        let err = parse_int_pickle(&wide).unwrap_err();
        assert!(err.contains("expands beyond"), "{err}");
        // A huge memo index is only a key, not an allocation.
        let big_put = [0x80, 4, b']', b'r', 0xff, 0xff, 0xff, 0x7f, b'.'];
        assert_eq!(parse_int_pickle(&big_put), Ok(vec![]));
    }
}
