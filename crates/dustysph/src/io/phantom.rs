//! Phantom's native dump format (Price et al. 2018, PASA 35, e031; `utils_dumpfiles.f90`):
//! a Fortran sequential unformatted file of tagged records, byte for byte as in
//! ECOSYSTEM.md §1, and a reader that refuses anything else with the record that broke.
//!
//! Layout: the capture pattern, a 100-byte file id, eight typed header blocks (`nvars`, then
//! 16-character tags, then values, in the type order of [`Kind`]), then `nblocks` groups of two
//! array lengths (SPH particles, sinks), each with its 40-byte block header (`n`, then how many
//! arrays of each type) and the tagged arrays. Every record is `int32 nbytes | payload | int32
//! nbytes`, little-endian, with int32 default integers and real*8 default reals.
//!
//! This module knows the format only; `io::phantom_sim` maps a simulation onto it.

use std::fmt;
use std::io::{self, Read, Write};
use std::path::{Path, PathBuf};

/// The largest payload of one record: gfortran splits longer records into sub-records, which
/// sarracen does not understand (ECOSYSTEM.md §1.1).
pub const MAX_RECORD_BYTES: usize = 2_147_483_639;

/// The capture pattern's integers (`i1`, `i2`, `iversion`, `i3`) and real.
const I1: i32 = 60769;
const R1: f64 = 60878.0;
const I2: i32 = 60878;
const I3: i32 = 690706;

/// Length of the file id record.
pub const FILE_ID_LEN: usize = 100;
/// Length of one tag.
pub const TAG_LEN: usize = 16;

/// The eight data types, in the order of the header blocks and of the arrays in a block.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    /// Default integer (int32).
    Int,
    /// int*1.
    Int1,
    /// int*2.
    Int2,
    /// int*4.
    Int4,
    /// int*8.
    Int8,
    /// Default real (real*8).
    Real,
    /// real*4.
    Real4,
    /// real*8.
    Real8,
}

/// The types in file order.
pub const KINDS: [Kind; 8] =
    [Kind::Int, Kind::Int1, Kind::Int2, Kind::Int4, Kind::Int8, Kind::Real, Kind::Real4, Kind::Real8];

impl Kind {
    /// Bytes per value.
    pub fn size(self) -> usize {
        match self {
            Kind::Int1 => 1,
            Kind::Int2 => 2,
            Kind::Int | Kind::Int4 | Kind::Real4 => 4,
            Kind::Int8 | Kind::Real | Kind::Real8 => 8,
        }
    }

    /// Fortran name, for messages.
    pub fn name(self) -> &'static str {
        match self {
            Kind::Int => "default int (int*4)",
            Kind::Int1 => "int*1",
            Kind::Int2 => "int*2",
            Kind::Int4 => "int*4",
            Kind::Int8 => "int*8",
            Kind::Real => "default real (real*8)",
            Kind::Real4 => "real*4",
            Kind::Real8 => "real*8",
        }
    }

    fn index(self) -> usize {
        KINDS.iter().position(|&k| k == self).unwrap_or(0)
    }
}

/// Values of one type.
#[derive(Clone, Debug, PartialEq)]
pub enum Values {
    /// Integers (default int, int*1, int*2, int*4 or int*8), widened.
    Int(Kind, Vec<i64>),
    /// Reals (default real, real*4 or real*8), widened.
    Real(Kind, Vec<f64>),
}

impl Values {
    /// An empty array of `kind`.
    pub fn empty(kind: Kind) -> Self {
        match kind {
            Kind::Real | Kind::Real4 | Kind::Real8 => Values::Real(kind, Vec::new()),
            _ => Values::Int(kind, Vec::new()),
        }
    }

    /// The type.
    pub fn kind(&self) -> Kind {
        match self {
            Values::Int(k, _) | Values::Real(k, _) => *k,
        }
    }

    /// Number of values.
    pub fn len(&self) -> usize {
        match self {
            Values::Int(_, v) => v.len(),
            Values::Real(_, v) => v.len(),
        }
    }

    /// True if there are none.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The values as reals.
    pub fn to_f64(&self) -> Vec<f64> {
        match self {
            Values::Int(_, v) => v.iter().map(|&x| x as f64).collect(),
            Values::Real(_, v) => v.clone(),
        }
    }

    /// The values as integers (reals truncated).
    pub fn to_i64(&self) -> Vec<i64> {
        match self {
            Values::Int(_, v) => v.clone(),
            Values::Real(_, v) => v.iter().map(|&x| x as i64).collect(),
        }
    }

    fn slice(&self, start: usize, end: usize) -> Values {
        match self {
            Values::Int(k, v) => Values::Int(*k, v[start..end].to_vec()),
            Values::Real(k, v) => Values::Real(*k, v[start..end].to_vec()),
        }
    }

    fn bytes(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(self.len() * self.kind().size());
        match self {
            Values::Int(k, v) => {
                for &x in v {
                    match k {
                        Kind::Int1 => out.extend((x as i8).to_le_bytes()),
                        Kind::Int2 => out.extend((x as i16).to_le_bytes()),
                        Kind::Int | Kind::Int4 => out.extend((x as i32).to_le_bytes()),
                        _ => out.extend(x.to_le_bytes()),
                    }
                }
            }
            Values::Real(k, v) => {
                for &x in v {
                    match k {
                        Kind::Real4 => out.extend((x as f32).to_le_bytes()),
                        _ => out.extend(x.to_le_bytes()),
                    }
                }
            }
        }
        out
    }

    fn from_bytes(kind: Kind, b: &[u8]) -> Values {
        let chunks = b.chunks_exact(kind.size());
        match kind {
            Kind::Int1 => Values::Int(kind, chunks.map(|c| i8::from_le_bytes([c[0]]) as i64).collect()),
            Kind::Int2 => Values::Int(kind, chunks.map(|c| i16::from_le_bytes([c[0], c[1]]) as i64).collect()),
            Kind::Int | Kind::Int4 => {
                Values::Int(kind, chunks.map(|c| i32::from_le_bytes(c.try_into().unwrap()) as i64).collect())
            }
            Kind::Int8 => Values::Int(kind, chunks.map(|c| i64::from_le_bytes(c.try_into().unwrap())).collect()),
            Kind::Real4 => {
                Values::Real(kind, chunks.map(|c| f32::from_le_bytes(c.try_into().unwrap()) as f64).collect())
            }
            Kind::Real | Kind::Real8 => {
                Values::Real(kind, chunks.map(|c| f64::from_le_bytes(c.try_into().unwrap())).collect())
            }
        }
    }
}

/// One tagged array (or, in the header, one tagged group of scalars of the same type).
#[derive(Clone, Debug, PartialEq)]
pub struct Tagged {
    /// The tag (at most 16 characters).
    pub tag: String,
    /// The values.
    pub values: Values,
}

/// The global header: for each of the eight types, its (tag, value) pairs in order; an array is
/// the same tag repeated (`massoftype` 28 times).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Header {
    /// Integer entries by type (default int, int*1, int*2, int*4, int*8).
    pub ints: [Vec<(String, i64)>; 5],
    /// Real entries by type (default real, real*4, real*8).
    pub reals: [Vec<(String, f64)>; 3],
}

impl Header {
    /// Append an integer of `kind`.
    pub fn push_int(&mut self, kind: Kind, tag: &str, value: i64) {
        self.ints[kind.index()].push((tag.to_owned(), value));
    }

    /// Append a real of `kind`.
    pub fn push_real(&mut self, kind: Kind, tag: &str, value: f64) {
        self.reals[kind.index() - 5].push((tag.to_owned(), value));
    }

    /// The first integer tagged `tag`, in any integer type.
    pub fn int(&self, tag: &str) -> Option<i64> {
        first_of(&self.ints, tag)
    }

    /// Every integer tagged `tag`, in file order of the first type that has it.
    pub fn ints_of(&self, tag: &str) -> Vec<i64> {
        all_of(&self.ints, tag)
    }

    /// The first real tagged `tag`, in any real type.
    pub fn real(&self, tag: &str) -> Option<f64> {
        first_of(&self.reals, tag)
    }

    /// Every real tagged `tag`, in file order of the first type that has it.
    pub fn reals_of(&self, tag: &str) -> Vec<f64> {
        all_of(&self.reals, tag)
    }
}

/// The first value tagged `tag` in any of the type blocks.
fn first_of<T: Copy>(blocks: &[Vec<(String, T)>], tag: &str) -> Option<T> {
    blocks.iter().flatten().find(|(t, _)| t == tag).map(|(_, v)| *v)
}

/// Every value tagged `tag` in the first type block that has it (a repeated tag is an array).
fn all_of<T: Copy>(blocks: &[Vec<(String, T)>], tag: &str) -> Vec<T> {
    blocks
        .iter()
        .map(|b| b.iter().filter(|(t, _)| t == tag).map(|(_, v)| *v).collect::<Vec<_>>())
        .find(|v| !v.is_empty())
        .unwrap_or_default()
}

/// A whole dump: id, header and the arrays of every block, blocks already joined.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Dump {
    /// The 100-character file id (trailing blanks removed).
    pub file_id: String,
    /// The global header.
    pub header: Header,
    /// Arrays of length 1 (SPH particles), in file order within each type.
    pub particles: Vec<Tagged>,
    /// Arrays of length 2 (sinks).
    pub sinks: Vec<Tagged>,
    /// Number of particles (array length 1).
    pub n_particles: usize,
    /// Number of sinks (array length 2).
    pub n_sinks: usize,
}

impl Dump {
    /// The particle array tagged `tag` (the first, if repeated).
    pub fn particle_array(&self, tag: &str) -> Option<&Values> {
        self.particles.iter().find(|a| a.tag == tag).map(|a| &a.values)
    }

    /// The sink array tagged `tag`.
    pub fn sink_array(&self, tag: &str) -> Option<&Values> {
        self.sinks.iter().find(|a| a.tag == tag).map(|a| &a.values)
    }
}

/// Why a dump could not be read: the file, the record (1-based) and what was expected.
#[derive(Debug)]
pub struct DumpError {
    /// The file.
    pub file: PathBuf,
    /// The record number (1-based), 0 for the file as a whole.
    pub record: usize,
    /// What the record should have been and what it was.
    pub message: String,
}

impl fmt::Display for DumpError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.record == 0 {
            write!(f, "{}: {}", self.file.display(), self.message)
        } else {
            write!(f, "{}: record {}: {}", self.file.display(), self.record, self.message)
        }
    }
}

impl std::error::Error for DumpError {}

/// A 16-character tag, blank-padded.
fn tag_bytes(tag: &str) -> [u8; TAG_LEN] {
    let mut b = [b' '; TAG_LEN];
    for (d, s) in b.iter_mut().zip(tag.bytes()) {
        *d = s;
    }
    b
}

/// Writes Fortran records.
struct RecordWriter<W: Write> {
    out: W,
}

impl<W: Write> RecordWriter<W> {
    fn record(&mut self, payload: &[u8]) -> io::Result<()> {
        if payload.len() > MAX_RECORD_BYTES {
            return Err(io::Error::other(format!(
                "record of {} bytes exceeds Fortran's {MAX_RECORD_BYTES}-byte limit",
                payload.len()
            )));
        }
        let marker = (payload.len() as i32).to_le_bytes();
        self.out.write_all(&marker)?;
        self.out.write_all(payload)?;
        self.out.write_all(&marker)
    }
}

/// The file id for a full dump: `FT:Phantom:dustysph:<version> (<physics>): dd/mm/yyyy hh:mm:ss.s`,
/// blank-padded to 100 characters. `physics` is e.g. `hydro+grav+dust`.
pub fn file_id(physics: &str, timestamp: &str) -> String {
    let mut id = format!("FT:Phantom:dustysph:{} ({physics}): {timestamp}", env!("CARGO_PKG_VERSION"));
    id.truncate(FILE_ID_LEN);
    id
}

/// Write `dump` to `w` with at most `max_per_block` particles per block (the last blocks may hold
/// fewer; the sinks go with the first block, later blocks have none). The header's `nblocks`
/// is set to the number of blocks written.
pub fn write_to<W: Write>(w: W, dump: &Dump, max_per_block: usize) -> io::Result<()> {
    let per_block = max_per_block.max(1);
    let nblocks = dump.n_particles.div_ceil(per_block).max(1);
    let mut header = dump.header.clone();
    for (tag, v) in header.ints.iter_mut().flatten() {
        if tag == "nblocks" {
            *v = nblocks as i64;
        }
    }
    let mut r = RecordWriter { out: w };
    let mut cap = Vec::with_capacity(24);
    cap.extend(I1.to_le_bytes());
    cap.extend(R1.to_le_bytes());
    cap.extend(I2.to_le_bytes());
    cap.extend(1i32.to_le_bytes());
    cap.extend(I3.to_le_bytes());
    r.record(&cap)?;
    let mut id = dump.file_id.clone().into_bytes();
    id.resize(FILE_ID_LEN, b' ');
    r.record(&id)?;
    for kind in KINDS {
        let (tags, values): (Vec<&String>, Values) = match kind {
            Kind::Real | Kind::Real4 | Kind::Real8 => {
                let e = &header.reals[kind.index() - 5];
                (e.iter().map(|(t, _)| t).collect(), Values::Real(kind, e.iter().map(|(_, v)| *v).collect()))
            }
            _ => {
                let e = &header.ints[kind.index()];
                (e.iter().map(|(t, _)| t).collect(), Values::Int(kind, e.iter().map(|(_, v)| *v).collect()))
            }
        };
        r.record(&(tags.len() as i32).to_le_bytes())?;
        if !tags.is_empty() {
            let t: Vec<u8> = tags.iter().flat_map(|t| tag_bytes(t)).collect();
            r.record(&t)?;
            r.record(&values.bytes())?;
        }
    }
    r.record(&(2 * nblocks as i32).to_le_bytes())?;
    for b in 0..nblocks {
        let start = b * per_block;
        let end = ((b + 1) * per_block).min(dump.n_particles);
        let n_sinks = if b == 0 { dump.n_sinks } else { 0 };
        let lengths: [(usize, &[Tagged], usize, usize); 2] =
            [(end - start, &dump.particles, start, end), (n_sinks, &dump.sinks, 0, n_sinks)];
        for (n, arrays, _, _) in &lengths {
            let mut h = Vec::with_capacity(40);
            h.extend((*n as i64).to_le_bytes());
            for kind in KINDS {
                let count = if *n == 0 { 0 } else { arrays.iter().filter(|a| a.values.kind() == kind).count() };
                h.extend((count as i32).to_le_bytes());
            }
            r.record(&h)?;
        }
        for (n, arrays, s, e) in &lengths {
            if *n == 0 {
                continue;
            }
            for kind in KINDS {
                for a in arrays.iter().filter(|a| a.values.kind() == kind) {
                    r.record(&tag_bytes(&a.tag))?;
                    r.record(&a.values.slice(*s, *e).bytes())?;
                }
            }
        }
    }
    r.out.flush()
}

/// The most particles per block that keeps every array record under [`MAX_RECORD_BYTES`].
pub fn max_particles_per_block(dump: &Dump) -> usize {
    let widest = dump.particles.iter().map(|a| a.values.kind().size()).max().unwrap_or(8);
    MAX_RECORD_BYTES / widest
}

/// Write `dump` to `path` atomically (temporary file, then rename), splitting it into blocks of
/// at most `max_per_block` particles (None: as few as keep every record under the Fortran limit).
pub fn write(path: &Path, dump: &Dump, max_per_block: Option<usize>) -> io::Result<()> {
    check_consistent(dump)?;
    let limit = max_particles_per_block(dump);
    let per_block = max_per_block.map_or(limit, |m| m.clamp(1, limit));
    super::write_atomically(path, |tmp| {
        let f = std::fs::File::create(tmp)?;
        let mut w = io::BufWriter::with_capacity(1 << 20, f);
        write_to(&mut w, dump, per_block)?;
        w.into_inner().map_err(|e| e.into_error())?.sync_all()
    })
}

fn check_consistent(dump: &Dump) -> io::Result<()> {
    let bad = |what: &str, a: &Tagged, n: usize| {
        io::Error::other(format!("{what} array `{}` has {} values, expected {n}", a.tag, a.values.len()))
    };
    for a in &dump.particles {
        if a.values.len() != dump.n_particles {
            return Err(bad("particle", a, dump.n_particles));
        }
    }
    for a in &dump.sinks {
        if a.values.len() != dump.n_sinks {
            return Err(bad("sink", a, dump.n_sinks));
        }
    }
    Ok(())
}

/// Reads Fortran records, counting them for error messages.
struct RecordReader<'a> {
    data: &'a [u8],
    pos: usize,
    record: usize,
    file: &'a Path,
}

impl<'a> RecordReader<'a> {
    fn err(&self, message: String) -> DumpError {
        DumpError { file: self.file.to_path_buf(), record: self.record, message }
    }

    /// The next record's payload; `what` names it for errors.
    fn next(&mut self, what: &str) -> Result<&'a [u8], DumpError> {
        self.record += 1;
        let start = self.pos;
        let left = self.data.len() - start;
        if left < 4 {
            return Err(self.err(format!("expected {what}, but the file ends after {} bytes (truncated?)", start)));
        }
        let n = i32::from_le_bytes(self.data[start..start + 4].try_into().unwrap());
        if n < 0 {
            return Err(self.err(format!(
                "expected {what}, found a record marker of {n} (a split Fortran sub-record or a corrupted file)"
            )));
        }
        let n = n as usize;
        if left < n + 8 {
            return Err(self.err(format!(
                "expected {what} of {n} bytes at byte {start}, but only {} bytes are left (truncated?)",
                left.saturating_sub(8)
            )));
        }
        let end_marker = i32::from_le_bytes(self.data[start + 4 + n..start + 8 + n].try_into().unwrap());
        if end_marker as usize != n || end_marker < 0 {
            return Err(self.err(format!(
                "expected {what}: start marker says {n} bytes but end marker says {end_marker} (corrupted file)"
            )));
        }
        self.pos = start + 8 + n;
        let data: &'a [u8] = self.data;
        Ok(&data[start + 4..start + 4 + n])
    }

    /// The next record, which must hold exactly `len` bytes.
    fn exact(&mut self, what: &str, len: usize) -> Result<&'a [u8], DumpError> {
        let rec = self.record + 1;
        let p = self.next(what)?;
        if p.len() != len {
            let message = format!("expected {what} of {len} bytes, found {} bytes", p.len());
            return Err(DumpError { file: self.file.to_path_buf(), record: rec, message });
        }
        Ok(p)
    }

    fn int32(&mut self, what: &str) -> Result<i32, DumpError> {
        let p = self.exact(what, 4)?;
        Ok(i32::from_le_bytes(p.try_into().unwrap()))
    }

    fn tag(&mut self, what: &str) -> Result<String, DumpError> {
        let p = self.exact(what, TAG_LEN)?;
        Ok(tag_text(p))
    }
}

fn tag_text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).trim_end_matches([' ', '\0']).to_owned()
}

/// Read a Phantom full dump from `path`.
pub fn read(path: &Path) -> Result<Dump, DumpError> {
    let mut data = Vec::new();
    std::fs::File::open(path).and_then(|mut f| f.read_to_end(&mut data)).map_err(|e| DumpError {
        file: path.to_path_buf(),
        record: 0,
        message: e.to_string(),
    })?;
    parse(path, &data)
}

/// Parse a Phantom full dump held in memory (`path` names it in errors).
pub fn parse(path: &Path, data: &[u8]) -> Result<Dump, DumpError> {
    let mut r = RecordReader { data, pos: 0, record: 0, file: path };
    let cap = r.next("the capture pattern (int32 60769, real 60878, int32 60878, version, int32 690706)")?;
    check_capture(cap).map_err(|m| DumpError { file: path.to_path_buf(), record: 1, message: m })?;
    let id = r.exact("the 100-character file id", FILE_ID_LEN)?;
    let file_id = String::from_utf8_lossy(id).trim_end().to_owned();
    if !file_id.contains("Phantom") || id.get(1) != Some(&b'T') {
        return Err(r.err(format!(
            "file id `{file_id}` is not a tagged Phantom dump (expected `T` as its second character and `Phantom` in it)"
        )));
    }
    if id[0] != b'F' {
        return Err(r.err(format!(
            "file id `{file_id}`: a small dump (single precision, reduced arrays) cannot be restarted from; \
             expected a full dump (id starting with `FT`)"
        )));
    }
    let mut header = Header::default();
    for kind in KINDS {
        let nvars = r.int32(&format!("the number of {} header values", kind.name()))?;
        if !(0..=100_000).contains(&nvars) {
            return Err(r.err(format!("{} header: {nvars} values is not a plausible count", kind.name())));
        }
        if nvars == 0 {
            continue;
        }
        let n = nvars as usize;
        let tags = r.exact(&format!("{n} {} header tags", kind.name()), n * TAG_LEN)?;
        let tags: Vec<String> = tags.chunks_exact(TAG_LEN).map(tag_text).collect();
        let vals = r.exact(&format!("{n} {} header values", kind.name()), n * kind.size())?;
        let values = Values::from_bytes(kind, vals);
        match values {
            Values::Int(_, v) => header.ints[kind.index()].extend(tags.into_iter().zip(v)),
            Values::Real(_, v) => header.reals[kind.index() - 5].extend(tags.into_iter().zip(v)),
        }
    }
    let nblockarrays = r.int32("the number of array blocks (nblockarrays)")?;
    let nblocks = header.int("nblocks").unwrap_or(1).max(1);
    if nblockarrays <= 0 || nblockarrays as i64 % nblocks != 0 {
        return Err(r.err(format!(
            "nblockarrays = {nblockarrays} is not a positive multiple of the header's nblocks = {nblocks}"
        )));
    }
    let nlengths = (nblockarrays as i64 / nblocks) as usize;
    if nlengths > 4 {
        return Err(r.err(format!(
            "nblockarrays = {nblockarrays} with nblocks = {nblocks} gives {nlengths} array lengths per block; \
             Phantom writes 2 (4 with MHD)"
        )));
    }
    let mut dump = Dump { file_id, header, ..Dump::default() };
    for _ in 0..nblocks {
        read_block(&mut r, &mut dump, nlengths)?;
    }
    if r.pos != data.len() {
        return Err(r.err(format!(
            "{} bytes follow the last array block (the header says nblocks = {nblocks}; a corrupted file?)",
            data.len() - r.pos
        )));
    }
    Ok(dump)
}

fn check_capture(p: &[u8]) -> Result<(), String> {
    if p.len() == 20 {
        return Err("a single-precision capture pattern (a small dump or a real*4 build); expected real*8".into());
    }
    if p.len() != 24 {
        return Err(format!(
            "expected the 24-byte capture pattern of a Phantom dump, found a {}-byte record (not a Phantom dump?)",
            p.len()
        ));
    }
    let i1 = i32::from_le_bytes(p[0..4].try_into().unwrap());
    let r1 = f64::from_le_bytes(p[4..12].try_into().unwrap());
    let i2 = i32::from_le_bytes(p[12..16].try_into().unwrap());
    let i3 = i32::from_le_bytes(p[20..24].try_into().unwrap());
    if i1 == I1.swap_bytes() {
        return Err("a big-endian dump; only little-endian dumps are read".into());
    }
    if (i1, r1, i2, i3) != (I1, R1, I2, I3) {
        return Err(format!(
            "capture pattern ({i1}, {r1}, {i2}, {i3}) differs from Phantom's ({I1}, {R1}, {I2}, {I3}): \
             not a Phantom dump, or one with other default int/real kinds"
        ));
    }
    Ok(())
}

/// One block: the headers of every array length, then their arrays.
fn read_block(r: &mut RecordReader, dump: &mut Dump, nlengths: usize) -> Result<(), DumpError> {
    let mut lengths = Vec::with_capacity(nlengths);
    for j in 0..nlengths {
        let h = r.exact(&format!("the header of array length {}", j + 1), 40)?;
        let n = i64::from_le_bytes(h[0..8].try_into().unwrap());
        let nums: Vec<i32> = (0..8).map(|k| i32::from_le_bytes(h[8 + 4 * k..12 + 4 * k].try_into().unwrap())).collect();
        if n < 0 || nums.iter().any(|&c| !(0..=10_000).contains(&c)) {
            return Err(r.err(format!("array length {}: implausible block header (n = {n}, counts {nums:?})", j + 1)));
        }
        lengths.push((n as usize, nums));
    }
    for (j, (n, nums)) in lengths.into_iter().enumerate() {
        let mut arrays: Vec<Tagged> = Vec::new();
        for (k, kind) in KINDS.iter().enumerate() {
            for _ in 0..nums[k] {
                let tag = r.tag(&format!("a {} array tag of array length {}", kind.name(), j + 1))?;
                let what = format!("array `{tag}` ({} values of {})", n, kind.name());
                let bytes = n.checked_mul(kind.size()).ok_or_else(|| r.err(format!("{what}: too many values")))?;
                let p = r.exact(&what, bytes)?;
                arrays.push(Tagged { tag, values: Values::from_bytes(*kind, p) });
            }
        }
        match j {
            0 => join(&mut dump.particles, &mut dump.n_particles, arrays, n, r)?,
            // every MPI rank repeats the sinks: keep the first copy
            1 if n > 0 && dump.n_sinks == 0 => {
                dump.sinks = arrays;
                dump.n_sinks = n;
            }
            _ => {}
        }
    }
    Ok(())
}

/// Append one block's particle arrays to those read so far (same tags in the same order).
fn join(
    all: &mut Vec<Tagged>,
    n_all: &mut usize,
    block: Vec<Tagged>,
    n: usize,
    r: &RecordReader,
) -> Result<(), DumpError> {
    if n == 0 {
        return Ok(());
    }
    if *n_all == 0 {
        *all = block;
    } else {
        let same = all.len() == block.len() && all.iter().zip(&block).all(|(a, b)| a.tag == b.tag);
        if !same {
            return Err(r.err("a later block holds other particle arrays than the first".into()));
        }
        for (a, b) in all.iter_mut().zip(block) {
            match (&mut a.values, b.values) {
                (Values::Int(_, x), Values::Int(_, y)) => x.extend(y),
                (Values::Real(_, x), Values::Real(_, y)) => x.extend(y),
                _ => return Err(r.err(format!("array `{}` changes type between blocks", a.tag))),
            }
        }
    }
    *n_all += n;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(n: usize) -> Dump {
        let mut h = Header::default();
        h.push_int(Kind::Int, "nparttot", n as i64);
        h.push_int(Kind::Int, "nblocks", 1);
        h.push_int(Kind::Int4, "ieos", 3);
        h.push_int(Kind::Int8, "nparttot", n as i64);
        h.push_real(Kind::Real, "time", 12.5);
        for _ in 0..3 {
            h.push_real(Kind::Real, "massoftype", 1e-6);
        }
        h.push_real(Kind::Real8, "udist", 1.496e13);
        let xs: Vec<f64> = (0..n).map(|i| i as f64 * 0.5).collect();
        Dump {
            file_id: file_id("hydro+dust", "12/12/2026 00:00:00.0"),
            header: h,
            particles: vec![
                Tagged {
                    tag: "itype".into(),
                    values: Values::Int(Kind::Int1, (0..n as i64).map(|i| 1 + 6 * (i % 2)).collect()),
                },
                Tagged { tag: "iorig".into(), values: Values::Int(Kind::Int8, (1..=n as i64).collect()) },
                Tagged { tag: "x".into(), values: Values::Real(Kind::Real, xs.clone()) },
                Tagged { tag: "h".into(), values: Values::Real(Kind::Real4, xs.iter().map(|x| x + 0.25).collect()) },
            ],
            sinks: vec![Tagged { tag: "m".into(), values: Values::Real(Kind::Real, vec![1.0]) }],
            n_particles: n,
            n_sinks: 1,
        }
    }

    fn bytes(d: &Dump, per_block: usize) -> Vec<u8> {
        let mut b = Vec::new();
        write_to(&mut b, d, per_block).unwrap();
        b
    }

    #[test]
    fn the_first_records_are_phantoms_capture_pattern_and_id() {
        let b = bytes(&sample(4), 100);
        assert_eq!(&b[0..4], &24i32.to_le_bytes());
        assert_eq!(&b[4..8], &60769i32.to_le_bytes());
        assert_eq!(&b[8..16], &60878.0f64.to_le_bytes());
        assert_eq!(&b[24..28], &690706i32.to_le_bytes());
        assert_eq!(&b[28..32], &24i32.to_le_bytes());
        assert_eq!(&b[32..36], &100i32.to_le_bytes());
        assert_eq!(&b[36..39], b"FT:");
        assert!(String::from_utf8_lossy(&b[36..136]).contains("Phantom"));
    }

    #[test]
    fn a_dump_reads_back_as_written_in_one_block_and_in_several() {
        let d = sample(7);
        for per_block in [100, 3, 1] {
            let back = parse(Path::new("mem"), &bytes(&d, per_block)).unwrap();
            assert_eq!(back.n_particles, 7);
            assert_eq!(back.particle_array("iorig"), d.particle_array("iorig"));
            assert_eq!(back.particle_array("x"), d.particle_array("x"));
            assert_eq!(back.sinks, d.sinks, "sinks once, with the first block");
            assert_eq!(back.header.int("nblocks"), Some(7usize.div_ceil(per_block) as i64));
            assert_eq!(back.header.reals, d.header.reals);
            assert_eq!(back.header.reals_of("massoftype"), vec![1e-6; 3]);
        }
        // three blocks of 3, 3, 1 particles: nblockarrays = 6
        let b = bytes(&d, 3);
        assert!(b.windows(12).any(|w| w == [4, 0, 0, 0, 6, 0, 0, 0, 4, 0, 0, 0]));
    }

    #[test]
    fn h_is_written_in_single_precision() {
        let d = sample(2);
        let back = parse(Path::new("mem"), &bytes(&d, 100)).unwrap();
        assert_eq!(back.particle_array("h").unwrap().kind(), Kind::Real4);
        assert_eq!(back.particle_array("h").unwrap().to_f64(), vec![0.25, 0.75]);
    }

    #[test]
    fn every_truncation_and_every_flipped_byte_is_an_error_or_a_clean_read() {
        let b = bytes(&sample(5), 2);
        for cut in 0..b.len() {
            let e = parse(Path::new("cut"), &b[..cut]).expect_err("a truncated dump must not parse");
            assert!(e.to_string().starts_with("cut"), "{e}");
        }
        for i in 0..b.len() {
            let mut c = b.clone();
            c[i] ^= 0x5a;
            // a flipped value byte may still be a valid dump; a flipped structural byte is an error
            let _ = parse(Path::new("flip"), &c);
        }
    }

    #[test]
    fn foreign_files_are_named_as_such() {
        let e = parse(Path::new("f.h5"), b"\x89HDF\r\n\x1a\n0000000000000000").unwrap_err();
        assert_eq!(e.record, 1, "{e}");
        let mut b = bytes(&sample(2), 100);
        b[36] = b'S';
        let e = parse(Path::new("small"), &b).unwrap_err();
        assert!(e.to_string().contains("small dump"), "{e}");
    }
}
