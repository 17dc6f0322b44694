//! Checkpoints: the whole state of a run, bit for bit, in one self-checking binary file.
//!
//! Layout (little-endian): the 16-byte magic `DUSTYSPH-CKPT\0v1`, then named entries
//! (`u16` name length, name, `u8` kind, `u64` count, payload), then the 8-byte end marker
//! `ENDCKPT\0`, the `u64` byte count of everything before it and its FNV-1a 64-bit checksum.
//! A file cut short, with a flipped bit or of another kind is refused with the reason; the
//! writer uses `write_atomically` and `fsync`, so `kill -9` at any moment leaves either the
//! previous checkpoint or the new one, never half of one.

use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};

const MAGIC: &[u8; 16] = b"DUSTYSPH-CKPT\0v1";
const END: &[u8; 8] = b"ENDCKPT\0";

/// One entry's values.
#[derive(Clone, Debug, PartialEq)]
pub enum Entry {
    /// Reals.
    F64(Vec<f64>),
    /// Unsigned integers.
    U64(Vec<u64>),
    /// Bytes (booleans, bins).
    U8(Vec<u8>),
    /// Text (the configuration).
    Text(String),
}

impl Entry {
    fn kind(&self) -> u8 {
        match self {
            Entry::F64(_) => 1,
            Entry::U64(_) => 2,
            Entry::U8(_) => 3,
            Entry::Text(_) => 4,
        }
    }
}

/// A checkpoint's entries by name.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Checkpoint {
    /// The entries.
    pub entries: BTreeMap<String, Entry>,
}

/// Why a checkpoint could not be read.
#[derive(Debug)]
pub struct CheckpointError {
    /// The file.
    pub file: PathBuf,
    /// What was wrong.
    pub message: String,
}

impl fmt::Display for CheckpointError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.file.display(), self.message)
    }
}

impl std::error::Error for CheckpointError {}

/// FNV-1a, 64 bits.
fn fnv1a(data: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in data {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

impl Checkpoint {
    /// Store reals.
    pub fn put_f64(&mut self, name: &str, v: Vec<f64>) {
        self.entries.insert(name.into(), Entry::F64(v));
    }
    /// Store unsigned integers.
    pub fn put_u64(&mut self, name: &str, v: Vec<u64>) {
        self.entries.insert(name.into(), Entry::U64(v));
    }
    /// Store bytes.
    pub fn put_u8(&mut self, name: &str, v: Vec<u8>) {
        self.entries.insert(name.into(), Entry::U8(v));
    }
    /// Store text.
    pub fn put_text(&mut self, name: &str, v: &str) {
        self.entries.insert(name.into(), Entry::Text(v.into()));
    }

    fn missing(name: &str, kind: &str) -> String {
        format!("entry `{name}` ({kind}) is missing or of another kind")
    }

    /// Reals stored as `name`.
    pub fn f64s(&self, name: &str) -> Result<&[f64], String> {
        match self.entries.get(name) {
            Some(Entry::F64(v)) => Ok(v),
            _ => Err(Self::missing(name, "reals")),
        }
    }
    /// Unsigned integers stored as `name`.
    pub fn u64s(&self, name: &str) -> Result<&[u64], String> {
        match self.entries.get(name) {
            Some(Entry::U64(v)) => Ok(v),
            _ => Err(Self::missing(name, "integers")),
        }
    }
    /// Bytes stored as `name`.
    pub fn u8s(&self, name: &str) -> Result<&[u8], String> {
        match self.entries.get(name) {
            Some(Entry::U8(v)) => Ok(v),
            _ => Err(Self::missing(name, "bytes")),
        }
    }
    /// Text stored as `name`.
    pub fn text(&self, name: &str) -> Result<&str, String> {
        match self.entries.get(name) {
            Some(Entry::Text(v)) => Ok(v),
            _ => Err(Self::missing(name, "text")),
        }
    }
    /// One real.
    pub fn f64(&self, name: &str) -> Result<f64, String> {
        self.f64s(name)?.first().copied().ok_or_else(|| format!("entry `{name}` is empty"))
    }
    /// One unsigned integer.
    pub fn u64(&self, name: &str) -> Result<u64, String> {
        self.u64s(name)?.first().copied().ok_or_else(|| format!("entry `{name}` is empty"))
    }

    /// The file's bytes.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = Vec::from(&MAGIC[..]);
        for (name, e) in &self.entries {
            out.extend((name.len() as u16).to_le_bytes());
            out.extend(name.as_bytes());
            out.push(e.kind());
            match e {
                Entry::F64(v) => {
                    out.extend((v.len() as u64).to_le_bytes());
                    v.iter().for_each(|x| out.extend(x.to_le_bytes()));
                }
                Entry::U64(v) => {
                    out.extend((v.len() as u64).to_le_bytes());
                    v.iter().for_each(|x| out.extend(x.to_le_bytes()));
                }
                Entry::U8(v) => {
                    out.extend((v.len() as u64).to_le_bytes());
                    out.extend(v);
                }
                Entry::Text(s) => {
                    out.extend((s.len() as u64).to_le_bytes());
                    out.extend(s.as_bytes());
                }
            }
        }
        out.extend(END);
        let len = out.len() as u64;
        let sum = fnv1a(&out);
        out.extend(len.to_le_bytes());
        out.extend(sum.to_le_bytes());
        out
    }

    /// Parse a checkpoint's bytes (`file` names it in errors).
    pub fn from_bytes(file: &Path, b: &[u8]) -> Result<Checkpoint, CheckpointError> {
        let err = |m: String| CheckpointError { file: file.to_path_buf(), message: m };
        if b.len() < MAGIC.len() || &b[..MAGIC.len()] != MAGIC {
            return Err(err("not a dustysph checkpoint (its first 16 bytes are not DUSTYSPH-CKPT\\0v1)".into()));
        }
        if b.len() < MAGIC.len() + 24 {
            return Err(err(format!("only {} bytes: the checkpoint is truncated", b.len())));
        }
        let tail = b.len() - 16;
        let len = u64::from_le_bytes(b[tail..tail + 8].try_into().unwrap());
        let sum = u64::from_le_bytes(b[tail + 8..].try_into().unwrap());
        if len != tail as u64 || &b[tail - 8..tail] != END {
            return Err(err(format!(
                "{} bytes, no end marker where one should be: the checkpoint is truncated or damaged",
                b.len()
            )));
        }
        if fnv1a(&b[..tail]) != sum {
            return Err(err("checksum mismatch: the checkpoint is damaged".into()));
        }
        let body = &b[MAGIC.len()..tail - 8];
        let mut pos = 0;
        let mut cp = Checkpoint::default();
        let take = |pos: &mut usize, n: usize| -> Result<&[u8], CheckpointError> {
            let s =
                body.get(*pos..*pos + n).ok_or_else(|| err(format!("entry data end beyond byte {}", body.len())))?;
            *pos += n;
            Ok(s)
        };
        while pos < body.len() {
            let nl = u16::from_le_bytes(take(&mut pos, 2)?.try_into().unwrap()) as usize;
            let name = String::from_utf8_lossy(take(&mut pos, nl)?).into_owned();
            let kind = take(&mut pos, 1)?[0];
            let count = u64::from_le_bytes(take(&mut pos, 8)?.try_into().unwrap()) as usize;
            let width = match kind {
                1 | 2 => 8,
                3 | 4 => 1,
                k => return Err(err(format!("entry `{name}` has unknown kind {k}"))),
            };
            let data =
                take(&mut pos, count.checked_mul(width).ok_or_else(|| err(format!("entry `{name}`: bad count")))?)?;
            let e = match kind {
                1 => Entry::F64(data.chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().unwrap())).collect()),
                2 => Entry::U64(data.chunks_exact(8).map(|c| u64::from_le_bytes(c.try_into().unwrap())).collect()),
                3 => Entry::U8(data.to_vec()),
                _ => Entry::Text(
                    String::from_utf8(data.to_vec()).map_err(|_| err(format!("entry `{name}` is not UTF-8")))?,
                ),
            };
            cp.entries.insert(name, e);
        }
        Ok(cp)
    }

    /// Write atomically (temporary file, fsync, rename).
    pub fn write(&self, path: &Path) -> std::io::Result<()> {
        super::write_atomically(path, |tmp| {
            use std::io::Write;
            let mut f = std::fs::File::create(tmp)?;
            f.write_all(&self.to_bytes())?;
            f.sync_all()
        })?;
        // make the rename itself durable
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            if let Ok(d) = std::fs::File::open(dir) {
                let _ = d.sync_all();
            }
        }
        Ok(())
    }

    /// Read and verify `path`.
    pub fn read(path: &Path) -> Result<Checkpoint, CheckpointError> {
        let b =
            std::fs::read(path).map_err(|e| CheckpointError { file: path.to_path_buf(), message: e.to_string() })?;
        Self::from_bytes(path, &b)
    }
}

/// `DIR/<name>_NNNNN.checkpoint`.
pub fn checkpoint_path(dir: &Path, name: &str, index: u64) -> PathBuf {
    dir.join(format!("{name}_{index:05}.checkpoint"))
}

/// The checkpoints in `dir`, oldest first, as (index, path).
pub fn list(dir: &Path) -> Vec<(u64, PathBuf)> {
    listed(dir, |_| true)
}

/// The checkpoints of run `run` in `dir`, oldest first (another run's in the same directory
/// are not among them).
pub fn list_of(dir: &Path, run: &str) -> Vec<(u64, PathBuf)> {
    listed(dir, |name| name == run)
}

fn listed(dir: &Path, run: impl Fn(&str) -> bool) -> Vec<(u64, PathBuf)> {
    let parse = |file: &str| -> Option<u64> {
        let (name, index) = file.strip_suffix(".checkpoint")?.rsplit_once('_')?;
        if run(name) {
            index.parse().ok()
        } else {
            None
        }
    };
    let mut out: Vec<(u64, PathBuf)> =
        super::file_names(dir).iter().filter_map(|f| Some((parse(f)?, dir.join(f)))).collect();
    out.sort();
    out
}

/// The newest checkpoint of `dir` that reads back whole, with the errors of newer damaged ones.
pub fn newest(dir: &Path) -> Result<(u64, PathBuf, Checkpoint, Vec<String>), String> {
    let all = list(dir);
    if all.is_empty() {
        return Err(format!("{}: no checkpoint (*.checkpoint) to restart from", dir.display()));
    }
    let mut skipped = Vec::new();
    for (k, p) in all.into_iter().rev() {
        match Checkpoint::read(&p) {
            Ok(cp) => return Ok((k, p, cp, skipped)),
            Err(e) => skipped.push(e.to_string()),
        }
    }
    Err(format!("{}: no checkpoint reads back whole: {}", dir.display(), skipped.join("; ")))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Checkpoint {
        let mut c = Checkpoint::default();
        c.put_f64("x", vec![1.0, -0.0, f64::INFINITY, 1e-300]);
        c.put_u64("id", vec![1, 2, u64::MAX]);
        c.put_u8("fixed", vec![0, 1]);
        c.put_text("config", "[run]\nt_end = 1.0\n");
        c
    }

    #[test]
    fn a_checkpoint_reads_back_bit_for_bit() {
        let c = sample();
        let back = Checkpoint::from_bytes(Path::new("m"), &c.to_bytes()).unwrap();
        assert_eq!(back, c);
        assert_eq!(back.f64s("x").unwrap()[1].to_bits(), (-0.0f64).to_bits());
    }

    #[test]
    fn every_truncation_and_every_flipped_bit_is_refused() {
        let b = sample().to_bytes();
        for cut in 0..b.len() {
            assert!(Checkpoint::from_bytes(Path::new("cut"), &b[..cut]).is_err(), "cut at {cut}");
        }
        for i in 0..b.len() {
            for bit in [0, 3, 7] {
                let mut c = b.clone();
                c[i] ^= 1 << bit;
                assert!(Checkpoint::from_bytes(Path::new("flip"), &c).is_err(), "flip byte {i} bit {bit}");
            }
        }
    }
}
