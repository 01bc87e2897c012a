//! A minimal TensorBoard event-file writer (scalars only): TFRecord framing with masked CRC-32C
//! and the `Event`/`Summary` protobufs, encoded by hand (no registry crate for this was both
//! maintained and light enough). [`read_scalars`] reads the files back, for tests and tools.

use anyhow::{bail, Context, Result};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

const CRC32C_POLY: u32 = 0x82F6_3B78;

fn crc32c(data: &[u8]) -> u32 {
    let mut crc = !0u32;
    for &b in data {
        crc ^= u32::from(b);
        for _ in 0..8 {
            crc = if crc & 1 == 1 {
                (crc >> 1) ^ CRC32C_POLY
            } else {
                crc >> 1
            };
        }
    }
    !crc
}

fn masked_crc(data: &[u8]) -> u32 {
    let c = crc32c(data);
    c.rotate_right(15).wrapping_add(0xa282_ead8)
}

fn varint(out: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        out.push((v as u8) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

fn bytes_field(out: &mut Vec<u8>, field: u32, data: &[u8]) {
    varint(out, u64::from(field << 3 | 2));
    varint(out, data.len() as u64);
    out.extend_from_slice(data);
}

fn event(wall_time: f64, step: i64, body: impl FnOnce(&mut Vec<u8>)) -> Vec<u8> {
    let mut e = vec![0x09];
    e.extend_from_slice(&wall_time.to_le_bytes());
    e.push(0x10);
    varint(&mut e, step as u64);
    body(&mut e);
    e
}

/// Appends scalar summaries to one `events.out.tfevents.*` file.
pub struct EventWriter {
    out: BufWriter<File>,
    path: PathBuf,
}

fn now() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

impl EventWriter {
    /// Creates a new event file in `dir` (TensorBoard reads every file of a folder).
    pub fn create(dir: &Path) -> Result<Self> {
        std::fs::create_dir_all(dir)?;
        let t = now();
        let mut n = 0;
        let path = loop {
            let p = dir.join(format!("events.out.tfevents.{}.ipl.{n}", t as u64));
            if !p.exists() {
                break p;
            }
            n += 1;
        };
        let file = File::create(&path).with_context(|| format!("creating {}", path.display()))?;
        let mut w = Self {
            out: BufWriter::new(file),
            path,
        };
        let e = event(t, 0, |e| bytes_field(e, 3, b"brain.Event:2"));
        w.record(&e)?;
        Ok(w)
    }

    /// The file written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn record(&mut self, data: &[u8]) -> Result<()> {
        let len = (data.len() as u64).to_le_bytes();
        self.out.write_all(&len)?;
        self.out.write_all(&masked_crc(&len).to_le_bytes())?;
        self.out.write_all(data)?;
        self.out.write_all(&masked_crc(data).to_le_bytes())?;
        Ok(())
    }

    /// Writes `tag = value` at `step`.
    pub fn scalar(&mut self, tag: &str, step: u64, value: f32) -> Result<()> {
        let mut v = Vec::new();
        bytes_field(&mut v, 1, tag.as_bytes());
        v.push(0x15);
        v.extend_from_slice(&value.to_le_bytes());
        let mut summary = Vec::new();
        bytes_field(&mut summary, 1, &v);
        let e = event(now(), step as i64, |e| bytes_field(e, 5, &summary));
        self.record(&e)
    }

    /// Flushes buffered events to disk.
    pub fn flush(&mut self) -> Result<()> {
        Ok(self.out.flush()?)
    }
}

impl Drop for EventWriter {
    fn drop(&mut self) {
        let _ = self.out.flush();
    }
}

fn read_varint(b: &[u8], i: &mut usize) -> Result<u64> {
    let mut v = 0u64;
    for shift in (0..64).step_by(7) {
        let Some(&byte) = b.get(*i) else {
            bail!("truncated varint")
        };
        *i += 1;
        v |= u64::from(byte & 0x7f) << shift;
        if byte & 0x80 == 0 {
            return Ok(v);
        }
    }
    bail!("varint too long")
}

/// Protobuf fields of one message: (field number, wire type, payload bytes or varint).
fn fields(b: &[u8]) -> Result<Vec<(u32, &[u8], u64)>> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < b.len() {
        let key = read_varint(b, &mut i)?;
        let (field, wire) = ((key >> 3) as u32, key & 7);
        let take = |i: &mut usize, n: usize| -> Result<&[u8]> {
            let s = b.get(*i..*i + n).context("truncated field")?;
            *i += n;
            Ok(s)
        };
        match wire {
            0 => {
                let v = read_varint(b, &mut i)?;
                out.push((field, &b[0..0], v));
            }
            1 => out.push((field, take(&mut i, 8)?, 0)),
            2 => {
                let n = read_varint(b, &mut i)? as usize;
                out.push((field, take(&mut i, n)?, 0));
            }
            5 => out.push((field, take(&mut i, 4)?, 0)),
            w => bail!("unsupported wire type {w}"),
        }
    }
    Ok(out)
}

/// Every scalar of an event file as (tag, step, value), checking both CRCs of every record.
pub fn read_scalars(path: &Path) -> Result<Vec<(String, u64, f32)>> {
    let b = std::fs::read(path)?;
    let mut i = 0;
    let mut out = Vec::new();
    while i < b.len() {
        let hdr = b.get(i..i + 12).context("truncated record header")?;
        let len = u64::from_le_bytes(hdr[..8].try_into().unwrap()) as usize;
        if u32::from_le_bytes(hdr[8..].try_into().unwrap()) != masked_crc(&hdr[..8]) {
            bail!("bad length CRC at byte {i}");
        }
        let data = b.get(i + 12..i + 12 + len).context("truncated record")?;
        let crc = b
            .get(i + 12 + len..i + 16 + len)
            .context("truncated record CRC")?;
        if u32::from_le_bytes(crc.try_into().unwrap()) != masked_crc(data) {
            bail!("bad data CRC at byte {i}");
        }
        i += 16 + len;
        let ev = fields(data)?;
        let step = ev.iter().find(|f| f.0 == 2).map_or(0, |f| f.2);
        for (_, summary, _) in ev.iter().filter(|f| f.0 == 5) {
            for (_, value, _) in fields(summary)?.iter().filter(|f| f.0 == 1) {
                let vf = fields(value)?;
                let tag = vf
                    .iter()
                    .find(|f| f.0 == 1)
                    .map(|f| f.1)
                    .unwrap_or_default();
                if let Some(v) = vf.iter().find(|f| f.0 == 2) {
                    let val = f32::from_le_bytes(v.1.try_into().context("simple_value")?);
                    out.push((String::from_utf8_lossy(tag).into_owned(), step, val));
                }
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc32c_matches_the_standard_check_value() {
        assert_eq!(crc32c(b"123456789"), 0xE306_9283);
    }
}
