//! Checkpoints in safetensors: every parameter, optimiser moment and RNG state of an agent.
//!
//! Tensor names follow PyTorch `state_dict` style (`critic.0.weight`); scalars (step counters,
//! RNG state, the config) go in the header metadata as strings.
//!
//! Every tensor must be finite when written and when read (a diverged model is refused, not
//! saved or resumed), and the metadata key [`CHECKSUM_KEY`] holds a checksum of the tensors'
//! names, shapes and bytes that [`CheckpointReader::open`] verifies, so a corrupted or edited
//! file is an error naming it.

use super::adam::Adam;
use super::mlp::Mlp;
use super::tensor::T3;
use crate::error::{IplError, Result};
use dfdx::shapes::HasShape;
use rand::SeedableRng;
use safetensors::tensor::{Dtype, TensorView};
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

pub use super::tensor::Rng;

/// The metadata key of the tensors' checksum (FNV-1a 64 over names, shapes and bytes, hex).
pub const CHECKSUM_KEY: &str = "checksum.fnv1a64";

/// FNV-1a 64 over every tensor, in name order: name, shape, little-endian bytes.
fn checksum<'a>(tensors: impl Iterator<Item = (&'a str, &'a [usize], &'a [u8])>) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |bytes: &[u8]| {
        for b in bytes {
            h ^= u64::from(*b);
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
    };
    for (name, shape, bytes) in tensors {
        eat(name.as_bytes());
        eat(&[0]);
        for d in shape {
            eat(&(*d as u64).to_le_bytes());
        }
        eat(bytes);
    }
    format!("{h:016x}")
}

/// The first non-finite value of a tensor, as an error naming the file and the tensor.
fn check_finite(path: &Path, name: &str, values: impl Iterator<Item = f32>) -> Result<()> {
    for (i, v) in values.enumerate() {
        if !v.is_finite() {
            return Err(ckpt_err(
                path,
                format!("tensor {name} holds {v} at index {i}; a checkpoint must be finite (the model diverged?)"),
            ));
        }
    }
    Ok(())
}

/// Collects named tensors and metadata, then writes them in one safetensors file.
#[derive(Debug, Default)]
pub struct CheckpointWriter {
    tensors: BTreeMap<String, (Vec<usize>, Vec<u8>)>,
    metadata: HashMap<String, String>,
}

impl CheckpointWriter {
    /// An empty checkpoint.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds one tensor under `name`.
    pub fn tensor(&mut self, name: impl Into<String>, shape: &[usize], values: &[f32]) {
        let bytes = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        self.tensors.insert(name.into(), (shape.to_vec(), bytes));
    }

    /// Adds a metadata string.
    pub fn meta(&mut self, key: impl Into<String>, value: impl ToString) {
        self.metadata.insert(key.into(), value.to_string());
    }

    /// Adds every parameter of `net` as `{prefix}.{i}`.
    pub fn mlp(&mut self, prefix: &str, net: &Mlp) {
        for (i, p) in net.params().iter().enumerate() {
            self.param(&format!("{prefix}.{i}"), p);
        }
    }

    /// Adds one parameter tensor.
    pub fn param(&mut self, name: &str, p: &T3) {
        let (a, b, c) = *p.shape();
        self.tensor(name, &[a, b, c], &p.as_vec());
    }

    /// Adds an optimiser's moments as `{prefix}.m1.{i}`, `{prefix}.m2.{i}` and its step counter.
    pub fn adam(&mut self, prefix: &str, opt: &Adam) {
        let (step, m1, m2) = opt.state();
        for (i, m) in m1.iter().enumerate() {
            self.tensor(format!("{prefix}.m1.{i}"), &[m.len()], m);
        }
        for (i, m) in m2.iter().enumerate() {
            self.tensor(format!("{prefix}.m2.{i}"), &[m.len()], m);
        }
        self.meta(format!("{prefix}.step"), step);
    }

    /// Records an RNG's exact position under `key`.
    pub fn rng(&mut self, key: &str, rng: &Rng) {
        let seed: String = rng.get_seed().iter().map(|b| format!("{b:02x}")).collect();
        self.meta(
            key,
            format!("{seed}:{}:{}", rng.get_stream(), rng.get_word_pos()),
        );
    }

    /// Writes the file atomically ([`crate::fs::write_atomic`]), so an existing checkpoint is
    /// never left half-written.
    /// Refuses a tensor with a non-finite value, naming it.
    pub fn write(&self, path: &Path) -> Result<()> {
        for (name, (_, bytes)) in &self.tensors {
            let values = bytes
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]));
            check_finite(path, name, values)?;
        }
        let mut metadata = self.metadata.clone();
        metadata.insert(
            CHECKSUM_KEY.to_string(),
            checksum(
                self.tensors
                    .iter()
                    .map(|(n, (s, b))| (n.as_str(), s.as_slice(), b.as_slice())),
            ),
        );
        let views: Vec<(String, TensorView<'_>)> = self
            .tensors
            .iter()
            .map(|(name, (shape, bytes))| {
                TensorView::new(Dtype::F32, shape.clone(), bytes)
                    .map(|v| (name.clone(), v))
                    .map_err(|e| ckpt_err(path, format!("tensor {name}: {e}")))
            })
            .collect::<Result<_>>()?;
        let bytes = safetensors::serialize(views, Some(metadata))
            .map_err(|e| ckpt_err(path, e.to_string()))?;
        let bytes = with_sorted_header(bytes).map_err(|e| ckpt_err(path, e))?;
        crate::fs::write_atomic(path, &bytes)
    }
}

/// `file` with its JSON header's keys in sorted order. safetensors writes the metadata from a
/// `HashMap`, in an order that changes from process to process. Sorted, the same state gives
/// the same bytes, so a resumed run's checkpoint equals the uninterrupted run's. The header
/// keeps its length (the same entries, compact, padded as before), so the data offsets hold.
fn with_sorted_header(mut file: Vec<u8>) -> std::result::Result<Vec<u8>, String> {
    const N: usize = std::mem::size_of::<u64>();
    let len = file
        .get(..N)
        .and_then(|b| <[u8; N]>::try_from(b).ok())
        .map(u64::from_le_bytes)
        .and_then(|n| usize::try_from(n).ok())
        .filter(|&n| N + n <= file.len())
        .ok_or("safetensors wrote no readable header")?;
    let header = &file[N..N + len];
    let mut entries: BTreeMap<String, serde_json::Value> =
        serde_json::from_slice(header).map_err(|e| e.to_string())?;
    if let Some(meta) = entries.get_mut("__metadata__") {
        let sorted: BTreeMap<String, String> =
            serde_json::from_value(meta.take()).map_err(|e| e.to_string())?;
        *meta = serde_json::to_value(sorted).map_err(|e| e.to_string())?;
    }
    let mut sorted = serde_json::to_vec(&entries).map_err(|e| e.to_string())?;
    if sorted.len() > len {
        return Err(format!(
            "the sorted header ({} bytes) outgrew the written one",
            sorted.len()
        ));
    }
    sorted.resize(len, b' ');
    file[N..N + len].copy_from_slice(&sorted);
    Ok(file)
}

fn ckpt_err(path: &Path, reason: impl Into<String>) -> IplError {
    IplError::Checkpoint {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

/// A loaded checkpoint: look tensors up by name with the shape the agent expects.
#[derive(Debug)]
pub struct CheckpointReader {
    path: PathBuf,
    tensors: HashMap<String, (Vec<usize>, Vec<f32>)>,
    metadata: HashMap<String, String>,
}

impl CheckpointWriter {
    /// Every tensor and metadata entry of `r` (the checksum is recomputed on write), to add to:
    /// how a run adds its own state to an agent's checkpoint in one file.
    pub fn from_checkpoint(r: &CheckpointReader) -> Self {
        let mut w = Self::new();
        for (name, (shape, values)) in &r.tensors {
            w.tensor(name.clone(), shape, values);
        }
        for (k, v) in r.metadata.iter().filter(|(k, _)| *k != CHECKSUM_KEY) {
            w.meta(k.clone(), v);
        }
        w
    }
}

impl CheckpointReader {
    /// Reads and parses a safetensors file.
    pub fn open(path: &Path) -> Result<Self> {
        let bytes = std::fs::read(path).map_err(|source| IplError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let st = safetensors::SafeTensors::deserialize(&bytes)
            .map_err(|e| ckpt_err(path, format!("not a safetensors file: {e}")))?;
        let (_, header) = safetensors::SafeTensors::read_metadata(&bytes)
            .map_err(|e| ckpt_err(path, e.to_string()))?;
        let metadata = header.metadata().clone().unwrap_or_default();
        let mut views = st.tensors();
        views.sort_by(|a, b| a.0.cmp(&b.0));
        if let Some(want) = metadata.get(CHECKSUM_KEY) {
            let got = checksum(views.iter().map(|(n, v)| (n.as_str(), v.shape(), v.data())));
            if &got != want {
                return Err(ckpt_err(
                    path,
                    format!("content checksum {got} differs from the recorded {want}: the file is corrupted or was edited"),
                ));
            }
        }
        let mut tensors = HashMap::new();
        for (name, view) in views {
            if view.dtype() != Dtype::F32 {
                return Err(ckpt_err(
                    path,
                    format!("tensor {name}: expected F32, got {:?}", view.dtype()),
                ));
            }
            let values: Vec<f32> = view
                .data()
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect();
            check_finite(path, &name, values.iter().copied())?;
            tensors.insert(name, (view.shape().to_vec(), values));
        }
        Ok(Self {
            path: path.to_path_buf(),
            tensors,
            metadata,
        })
    }

    /// Every tensor name, sorted.
    pub fn names(&self) -> Vec<&str> {
        let mut n: Vec<&str> = self.tensors.keys().map(String::as_str).collect();
        n.sort_unstable();
        n
    }

    /// The tensor `name` with whatever shape it has.
    pub fn tensor_any(&self, name: &str) -> Result<(&[usize], &[f32])> {
        self.tensors
            .get(name)
            .map(|(s, v)| (s.as_slice(), v.as_slice()))
            .ok_or_else(|| ckpt_err(&self.path, format!("missing tensor {name}")))
    }

    /// The tensor `name`, which must have exactly `shape`.
    pub fn tensor(&self, name: &str, shape: &[usize]) -> Result<&[f32]> {
        let (got, values) = self
            .tensors
            .get(name)
            .ok_or_else(|| ckpt_err(&self.path, format!("missing tensor {name}")))?;
        if got != shape {
            return Err(ckpt_err(
                &self.path,
                format!("tensor {name}: expected shape {shape:?}, found {got:?}"),
            ));
        }
        Ok(values)
    }

    /// A metadata string.
    pub fn meta(&self, key: &str) -> Result<&str> {
        self.metadata
            .get(key)
            .map(String::as_str)
            .ok_or_else(|| ckpt_err(&self.path, format!("missing metadata {key}")))
    }

    /// A metadata value parsed as `T`.
    pub fn meta_parse<T: std::str::FromStr>(&self, key: &str) -> Result<T> {
        let s = self.meta(key)?;
        s.parse()
            .map_err(|_| ckpt_err(&self.path, format!("metadata {key}: cannot parse {s:?}")))
    }

    /// Copies `{prefix}.{i}` into every parameter of `net`.
    pub fn mlp(&self, prefix: &str, net: &mut Mlp) -> Result<()> {
        for (i, p) in net.params_mut().into_iter().enumerate() {
            self.param(&format!("{prefix}.{i}"), p)?;
        }
        Ok(())
    }

    /// Copies a tensor into a parameter of the same shape.
    pub fn param(&self, name: &str, p: &mut T3) -> Result<()> {
        let (a, b, c) = *p.shape();
        let values = self.tensor(name, &[a, b, c])?;
        p.copy_from(values);
        Ok(())
    }

    /// Restores an optimiser written by [`CheckpointWriter::adam`].
    pub fn adam(&self, prefix: &str, opt: &mut Adam) -> Result<()> {
        let (_, m1, m2) = opt.state();
        let load = |kind: &str, ms: &[&[f32]]| -> Result<Vec<Vec<f32>>> {
            ms.iter()
                .enumerate()
                .map(|(i, m)| {
                    Ok(self
                        .tensor(&format!("{prefix}.{kind}.{i}"), &[m.len()])?
                        .to_vec())
                })
                .collect()
        };
        let (m1, m2) = (load("m1", &m1)?, load("m2", &m2)?);
        let step = self.meta_parse(&format!("{prefix}.step"))?;
        opt.set_state(step, &m1, &m2)
    }

    /// Restores an RNG written by [`CheckpointWriter::rng`].
    pub fn rng(&self, key: &str) -> Result<Rng> {
        let s = self.meta(key)?;
        let bad = || {
            ckpt_err(
                &self.path,
                format!("metadata {key}: malformed RNG state {s:?}"),
            )
        };
        let mut parts = s.split(':');
        let (seed_hex, stream, pos) = (
            parts.next().ok_or_else(bad)?,
            parts.next().ok_or_else(bad)?,
            parts.next().ok_or_else(bad)?,
        );
        // ASCII first: the hex pairs are sliced by byte offsets.
        if seed_hex.len() != 64 || !seed_hex.is_ascii() {
            return Err(bad());
        }
        let mut seed = [0u8; 32];
        for (i, b) in seed.iter_mut().enumerate() {
            *b = u8::from_str_radix(&seed_hex[2 * i..2 * i + 2], 16).map_err(|_| bad())?;
        }
        let mut rng = Rng::from_seed(seed);
        rng.set_stream(stream.parse().map_err(|_| bad())?);
        rng.set_word_pos(pos.parse().map_err(|_| bad())?);
        Ok(rng)
    }
}
