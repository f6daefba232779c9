//! Partial banks: what one machine learnt from some drives, before clustering, in a form that
//! merges. A partial holds the feature configuration, a bounded, weighted, seeded sample of
//! labelled chips (raw features, labels, chip images, where each was seen) and the counts a
//! merge needs. Fleets map drives to partials and reduce the partials to one bank.
//!
//! The sample is *priority sampling* (Duffield, Lund & Thorup): an item of weight `w` gets the
//! priority `w / u`, with `u` in (0, 1] hashed from the seed and where the chip was seen, and
//! the `capacity` items of highest priority are kept. `threshold` is the highest priority not
//! kept (0 while everything fits), and a kept item stands for `max(w, threshold)` chips, an
//! unbiased estimate of the weight it represents. Because an item's priority does not depend
//! on the part it is in, merging is the same top-`capacity` selection over the union: it is
//! associative and commutative exactly, and a merge holds at most two parts' rows at a time.
//!
//! Parsing ([`PartialBank::from_bytes`]) and encoding ([`PartialBank::to_bytes`]) are kept apart
//! from the file I/O ([`read_partial`], [`write_partial`]).
//!
//! The file: the magic `TMPART\0\0`, a little-endian `u32` format version, a `u32` header length
//! and the header as JSON ([`PartialHeader`]), then the rows, then a `u64` FNV-1a hash of the
//! rows. Each row: priority and weight (`f64`), the features (`f32` each), the three labels
//! (`f64`, NaN where not measured), the lower bound of friction where the wheels did not slip
//! (`f64`, NaN where none; since format version 2), the source (log index `u32`, stamp `i64`, x and y `u32`),
//! the truth class index (`u32`, `u32::MAX` for none), the chip's width and height (`u16`) and
//! its RGB bytes.

use super::{BankError, ChipLabels, ChipSource, TrainingRow};
use crate::features::FeatureConfig;
use crate::hash::{fnv1a, splitmix64, FNV_OFFSET};
use crate::vti::Vti;
use image::RgbImage;
use serde::{Deserialize, Serialize};
use std::cmp::Ordering;
use std::collections::HashMap;
use std::io::{Read, Write};
use std::path::Path;

/// Version of the partial bank file; readers refuse any other.
pub const PARTIAL_FORMAT_VERSION: u32 = 2;

/// The first bytes of a partial bank file.
pub const PARTIAL_MAGIC: &[u8; 8] = b"TMPART\0\0";

/// A header longer than this is corrupt (a thousand drives' entries take a few hundred KiB).
const MAX_HEADER_BYTES: usize = 64 << 20;

/// Chips a partial keeps unless told otherwise (as many as `replay` fits a bank on).
pub const DEFAULT_CAPACITY: usize = 40_000;

/// One drive a partial learnt from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PartialDrive {
    /// The log as it was given.
    pub log: String,
    /// Seconds of log walked.
    pub seconds: f64,
    /// Camera frames used.
    pub frames: u64,
    /// Chips that got a label.
    pub chips_labelled: u64,
}

/// One bank a partial took in as weighted exemplars (a bank saved by `run`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PartialBankInput {
    /// The bank folder as it was given.
    pub path: String,
    pub exemplars: usize,
    /// The chips its exemplars stand for.
    pub chips: u64,
}

/// What a partial bank says about itself (the file's JSON header).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PartialHeader {
    pub format_version: u32,
    /// How the chips are described; parts merge only with the same.
    pub feature_config: FeatureConfig,
    pub n_features: usize,
    /// Rows kept at most.
    pub capacity: usize,
    /// Seed of the priorities; parts merge only with the same.
    pub seed: u64,
    /// Chips farther than this were not labelled (m); parts merge only with the same.
    pub max_range_m: f64,
    /// Items offered to the sample (chips, and exemplars taken in).
    pub chips_seen: u64,
    /// Their total weight (the chips they stand for).
    pub weight_seen: f64,
    /// Labelled items offered, per VTI value.
    pub label_counts: Vti<u64>,
    /// The highest priority not kept (0 while everything fits).
    pub threshold: f64,
    pub drives: Vec<PartialDrive>,
    #[serde(default)]
    pub banks: Vec<PartialBankInput>,
    /// Rows in the file.
    pub rows: usize,
    /// Bytes of the rows in the file.
    pub body_bytes: u64,
    /// The logs the rows' sources name, by index.
    pub logs: Vec<String>,
    /// The truth classes the rows name, by index.
    pub truth_classes: Vec<String>,
}

/// A sampled chip.
#[derive(Clone, Debug)]
pub struct SampledRow {
    /// `weight / u`.
    pub priority: f64,
    /// The chips the item itself stands for (1 for a chip, the chip count of an exemplar).
    pub weight: f64,
    /// Raw features (not normalised), the chip image, labels, source and truth.
    pub row: TrainingRow,
}

/// Errors of reading, writing and merging partial banks. Each names the part.
#[derive(Debug, thiserror::Error)]
pub enum PartialError {
    #[error("{path} is not a partial bank (no TMPART header); partial banks are written by `terramem replay LOG --partial OUT.tmpart`")]
    NotAPartial { path: String },
    #[error("{path} has partial format version {found}, this terramem reads {expected}; write it again with this version's `terramem replay --partial`")]
    FormatVersion {
        path: String,
        found: u32,
        expected: u32,
    },
    #[error("{path} is truncated: {why}; write the part again")]
    Truncated { path: String, why: String },
    #[error("{path} is corrupt: {why}; write the part again")]
    Corrupt { path: String, why: String },
    #[error("{path} was made with {what} {found}, the other parts with {expected}; partial banks merge only when made with the same settings")]
    Mismatch {
        path: String,
        what: &'static str,
        found: String,
        expected: String,
    },
    #[error(
        "{log} is in {path} and in an earlier part: each drive must be mapped to one part only"
    )]
    DuplicateDrive { path: String, log: String },
    #[error("encoding a partial bank's header: {0}")]
    Header(#[source] serde_json::Error),
    #[error("{path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
}

/// The item's `u` in (0, 1]: a hash of the seed and where the chip was seen (the log's file
/// name, not its folder, the frame's stamp and the chip's place), so the same chip gets the
/// same priority in every part and on every machine, wherever the fleet keeps its logs.
pub fn sample_u(seed: u64, source: &ChipSource) -> f64 {
    let log = source.log.trim_end_matches(['/', '\\']);
    let name = log.rsplit(['/', '\\']).next().unwrap_or(log);
    let mut h = fnv1a(FNV_OFFSET ^ splitmix64(seed), name.as_bytes());
    h = fnv1a(h, &source.stamp_ns.to_le_bytes());
    h = fnv1a(h, &source.x.to_le_bytes());
    h = fnv1a(h, &source.y.to_le_bytes());
    ((splitmix64(h) >> 11) + 1) as f64 / (1u64 << 53) as f64
}

/// Highest priority first; ties (the same priority) by where the chip was seen.
fn by_priority(a: &SampledRow, b: &SampledRow) -> Ordering {
    b.priority
        .total_cmp(&a.priority)
        .then_with(|| a.row.source.log.cmp(&b.row.source.log))
        .then_with(|| a.row.source.stamp_ns.cmp(&b.row.source.stamp_ns))
        .then_with(|| (a.row.source.y, a.row.source.x).cmp(&(b.row.source.y, b.row.source.x)))
}

/// A partial bank: its header and its rows, highest priority first.
#[derive(Clone, Debug)]
pub struct PartialBank {
    pub header: PartialHeader,
    rows: Vec<SampledRow>,
}

impl PartialBank {
    /// An empty partial for chips described by `feature_config`.
    pub fn new(
        feature_config: FeatureConfig,
        capacity: usize,
        seed: u64,
        max_range_m: f64,
    ) -> Self {
        PartialBank {
            header: PartialHeader {
                format_version: PARTIAL_FORMAT_VERSION,
                n_features: feature_config.n_features(),
                feature_config,
                capacity: capacity.max(1),
                seed,
                max_range_m,
                chips_seen: 0,
                weight_seen: 0.0,
                label_counts: Vti::default(),
                threshold: 0.0,
                drives: Vec::new(),
                banks: Vec::new(),
                rows: 0,
                body_bytes: 0,
                logs: Vec::new(),
                truth_classes: Vec::new(),
            },
            rows: Vec::new(),
        }
    }

    /// The rows, highest priority first.
    pub fn rows(&self) -> &[SampledRow] {
        &self.rows
    }

    /// Offers a chip (or an exemplar) of weight `weight` to the sample.
    pub fn offer(&mut self, row: TrainingRow, weight: f64) {
        let h = &mut self.header;
        h.chips_seen += 1;
        h.weight_seen += weight;
        let l = &row.labels;
        h.label_counts = h.label_counts.zip(*l, |c, v| c + u64::from(v.is_some()));
        let priority = weight / sample_u(h.seed, &row.source);
        if self.rows.len() >= h.capacity && priority <= h.threshold {
            return;
        }
        self.rows.push(SampledRow {
            priority,
            weight,
            row,
        });
        if self.rows.len() >= 2 * self.header.capacity {
            self.compact();
        }
    }

    /// Sorts the rows and drops those beyond the capacity, raising the threshold to the
    /// highest priority dropped.
    fn compact(&mut self) {
        self.rows.sort_by(by_priority);
        self.rows.dedup_by(|b, a| a.row.source == b.row.source);
        let cap = self.header.capacity;
        if let Some(first_dropped) = self.rows.get(cap) {
            self.header.threshold = self.header.threshold.max(first_dropped.priority);
            self.rows.truncate(cap);
        }
        self.header.rows = self.rows.len();
    }

    /// Records a drive this partial learnt from.
    pub fn add_drive(&mut self, drive: PartialDrive) {
        self.header.drives.push(drive);
    }

    /// Records a bank this partial took in.
    pub fn add_bank(&mut self, bank: PartialBankInput) {
        self.header.banks.push(bank);
    }

    /// Checks that `other` (read from `path`) can merge into this one.
    pub fn check_compatible(&self, other: &PartialHeader, path: &str) -> Result<(), PartialError> {
        let (a, b) = (&self.header, other);
        let mismatch = |what, found: String, expected: String| PartialError::Mismatch {
            path: path.to_string(),
            what,
            found,
            expected,
        };
        if a.feature_config != b.feature_config {
            return Err(mismatch(
                "the features",
                b.feature_config.weighted_names().join(","),
                a.feature_config.weighted_names().join(","),
            ));
        }
        if a.seed != b.seed {
            return Err(mismatch("--seed", b.seed.to_string(), a.seed.to_string()));
        }
        if a.max_range_m != b.max_range_m {
            return Err(mismatch(
                "--max-range",
                b.max_range_m.to_string(),
                a.max_range_m.to_string(),
            ));
        }
        for d in &b.drives {
            if a.drives.iter().any(|e| e.log == d.log) {
                return Err(PartialError::DuplicateDrive {
                    path: path.to_string(),
                    log: d.log.clone(),
                });
            }
        }
        Ok(())
    }

    /// Merges `other` (read from `path`) into this partial: the union's top-`capacity` rows,
    /// the counts added. The capacity is this partial's.
    pub fn merge(&mut self, other: PartialBank, path: &str) -> Result<(), PartialError> {
        self.check_compatible(&other.header, path)?;
        let PartialBank { header: o, rows } = other;
        let h = &mut self.header;
        h.chips_seen += o.chips_seen;
        h.weight_seen += o.weight_seen;
        h.label_counts = h.label_counts.zip(o.label_counts, |a, b| a + b);
        h.threshold = h.threshold.max(o.threshold);
        h.drives.extend(o.drives);
        h.drives.sort_by(|a, b| a.log.cmp(&b.log));
        h.banks.extend(o.banks);
        h.banks.sort_by(|a, b| a.path.cmp(&b.path));
        self.rows.extend(rows);
        self.compact();
        Ok(())
    }

    /// Finishes the sample: rows sorted, at most the capacity kept.
    pub fn finish(&mut self) {
        self.compact();
    }

    /// The sampled chips as training rows, each weighted by the chips it stands for
    /// (`max(weight, threshold)`), in the order `replay` gathers chips: by log, frame, row
    /// and column. So the bank does not depend on how the parts were grouped, and equals
    /// `replay`'s (given the logs in that order) while the sample holds every chip.
    pub fn into_training_rows(mut self) -> Vec<TrainingRow> {
        self.compact();
        let t = self.header.threshold;
        self.rows.sort_by(|a, b| {
            let (a, b) = (&a.row.source, &b.row.source);
            (&a.log, a.stamp_ns, a.y, a.x).cmp(&(&b.log, b.stamp_ns, b.y, b.x))
        });
        self.rows
            .into_iter()
            .map(|s| {
                let mut row = s.row;
                row.weight = s.weight.max(t) as f32;
                row
            })
            .collect()
    }

    /// The file's bytes.
    pub fn to_bytes(&self) -> Result<Vec<u8>, PartialError> {
        let mut out = Vec::new();
        self.write_to(&mut out, "memory")?;
        Ok(out)
    }

    /// Writes the file to `w`, the rows one at a time (no copy of the sample is held); `path`
    /// names it in errors.
    pub fn write_to(&self, w: &mut impl Write, path: &str) -> Result<(), PartialError> {
        let io = |source| PartialError::Io {
            path: path.to_string(),
            source,
        };
        let mut rows: Vec<&SampledRow> = self.rows.iter().collect();
        rows.sort_by(|a, b| by_priority(a, b));
        let mut header = self.header.clone();
        header.rows = rows.len();
        header.logs = Vec::new();
        header.truth_classes = Vec::new();
        let (mut logs, mut classes) = (HashMap::new(), HashMap::new());
        for s in &rows {
            if !logs.contains_key(&s.row.source.log) {
                logs.insert(s.row.source.log.clone(), header.logs.len() as u32);
                header.logs.push(s.row.source.log.clone());
            }
            if let Some(t) = &s.row.truth {
                if !classes.contains_key(t) {
                    classes.insert(t.clone(), header.truth_classes.len() as u32);
                    header.truth_classes.push(t.clone());
                }
            }
        }
        let fixed = row_fixed_bytes(header.n_features);
        header.body_bytes = rows
            .iter()
            .map(|s| (fixed + s.row.chip.as_raw().len()) as u64)
            .sum();
        let json = serde_json::to_vec(&header).map_err(PartialError::Header)?;
        w.write_all(PARTIAL_MAGIC).map_err(io)?;
        w.write_all(&PARTIAL_FORMAT_VERSION.to_le_bytes())
            .map_err(io)?;
        w.write_all(&(json.len() as u32).to_le_bytes())
            .map_err(io)?;
        w.write_all(&json).map_err(io)?;
        let mut hash = FNV_OFFSET;
        let mut buf = Vec::with_capacity(fixed + 24 * 24 * 3);
        for s in &rows {
            let r = &s.row;
            buf.clear();
            buf.extend_from_slice(&s.priority.to_le_bytes());
            buf.extend_from_slice(&s.weight.to_le_bytes());
            for v in &r.features {
                buf.extend_from_slice(&v.to_le_bytes());
            }
            for l in r.labels.to_array() {
                buf.extend_from_slice(&l.unwrap_or(f64::NAN).to_le_bytes());
            }
            buf.extend_from_slice(&r.friction_min.unwrap_or(f64::NAN).to_le_bytes());
            let log = logs.get(&r.source.log).copied().unwrap_or(0);
            buf.extend_from_slice(&log.to_le_bytes());
            buf.extend_from_slice(&r.source.stamp_ns.to_le_bytes());
            buf.extend_from_slice(&r.source.x.to_le_bytes());
            buf.extend_from_slice(&r.source.y.to_le_bytes());
            let truth = r
                .truth
                .as_deref()
                .map_or(u32::MAX, |t| classes.get(t).copied().unwrap_or(u32::MAX));
            buf.extend_from_slice(&truth.to_le_bytes());
            buf.extend_from_slice(&(r.chip.width() as u16).to_le_bytes());
            buf.extend_from_slice(&(r.chip.height() as u16).to_le_bytes());
            buf.extend_from_slice(r.chip.as_raw());
            hash = fnv1a(hash, &buf);
            w.write_all(&buf).map_err(io)?;
        }
        w.write_all(&hash.to_le_bytes()).map_err(io)?;
        Ok(())
    }

    /// Parses a partial bank file's bytes; `path` names it in errors.
    pub fn from_bytes(bytes: &[u8], path: &str) -> Result<PartialBank, PartialError> {
        Self::read_from(&mut &bytes[..], bytes.len() as u64, path)
    }

    /// Reads a partial bank file of `len` bytes from `r`, a row at a time; `path` names it in
    /// errors. The header is checked first, the rows' checksum at the end.
    pub fn read_from(r: &mut impl Read, len: u64, path: &str) -> Result<PartialBank, PartialError> {
        let truncated = |why: String| PartialError::Truncated {
            path: path.to_string(),
            why,
        };
        let corrupt = |why: String| PartialError::Corrupt {
            path: path.to_string(),
            why,
        };
        let read = |r: &mut dyn Read, buf: &mut [u8], what: &str| {
            r.read_exact(buf).map_err(|e| match e.kind() {
                std::io::ErrorKind::UnexpectedEof => truncated(format!("the file ends in {what}")),
                _ => PartialError::Io {
                    path: path.to_string(),
                    source: e,
                },
            })
        };
        let head = read_head(r).map_err(|source| PartialError::Io {
            path: path.to_string(),
            source,
        })?;
        let header = read_header(&head, path)?;
        let body_end = head.len() as u64 + header.body_bytes;
        if len < body_end + 8 {
            return Err(truncated(format!(
                "{len} bytes, its header says {}",
                body_end + 8
            )));
        }
        if len > body_end + 8 {
            return Err(corrupt(format!(
                "{} bytes after its end",
                len - body_end - 8
            )));
        }
        let fixed = row_fixed_bytes(header.n_features);
        let mut left = header.body_bytes;
        let mut hash = FNV_OFFSET;
        let mut buf = Vec::with_capacity(fixed + 24 * 24 * 3);
        let mut rows = Vec::with_capacity(header.rows.min(1 << 20));
        for i in 0..header.rows {
            let past = || {
                corrupt(format!(
                    "row {i} of {} runs past the rows' end",
                    header.rows
                ))
            };
            if left < fixed as u64 {
                return Err(past());
            }
            buf.resize(fixed, 0);
            read(r, &mut buf, "a row")?;
            let chip = 3
                * usize::from(u16::from_le_bytes([buf[fixed - 4], buf[fixed - 3]]))
                * usize::from(u16::from_le_bytes([buf[fixed - 2], buf[fixed - 1]]));
            if left < (fixed + chip) as u64 {
                return Err(past());
            }
            left -= (fixed + chip) as u64;
            buf.resize(fixed + chip, 0);
            read(r, &mut buf[fixed..], "a row")?;
            hash = fnv1a(hash, &buf);
            let mut c = Cursor { bytes: &buf, at: 0 };
            let row = read_row(&mut c, &header)
                .ok_or_else(past)?
                .map_err(|why| corrupt(format!("row {i}: {why}")))?;
            rows.push(row);
        }
        if left != 0 {
            return Err(corrupt(format!(
                "{left} bytes after the last of its {} rows",
                header.rows
            )));
        }
        let mut end = [0u8; 8];
        read(r, &mut end, "its checksum")?;
        if hash != u64::from_le_bytes(end) {
            return Err(corrupt("the rows' checksum does not match".into()));
        }
        Ok(PartialBank { header, rows })
    }
}

/// The file's first 16 bytes and its JSON header, as far as the input holds them (fewer when
/// it ends first; [`read_header`] says what is missing).
fn read_head(r: &mut impl Read) -> std::io::Result<Vec<u8>> {
    let mut head = vec![0u8; 16];
    let got = read_up_to(r, &mut head)?;
    head.truncate(got);
    let json_len = |h: &[u8]| u32::from_le_bytes([h[12], h[13], h[14], h[15]]) as usize;
    if got == 16 && json_len(&head) <= MAX_HEADER_BYTES {
        let json_len = json_len(&head);
        head.resize(16 + json_len, 0);
        let got = read_up_to(r, &mut head[16..])?;
        head.truncate(16 + got);
    }
    Ok(head)
}

/// Bytes of a row before its chip's pixels, for `nf` features.
fn row_fixed_bytes(nf: usize) -> usize {
    8 + 8 + 4 * nf + 4 * 8 + 4 + 8 + 4 + 4 + 4 + 2 + 2
}

/// Reads until `buf` is full or the input ends; the bytes read.
fn read_up_to(r: &mut impl Read, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut n = 0;
    while n < buf.len() {
        match r.read(&mut buf[n..]) {
            Ok(0) => break,
            Ok(k) => n += k,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(n)
}

/// Reads only the header of a partial bank file's bytes (the first 16 bytes and the JSON).
pub fn read_header(bytes: &[u8], path: &str) -> Result<PartialHeader, PartialError> {
    if bytes.len() < 8 || &bytes[..8] != PARTIAL_MAGIC {
        return Err(PartialError::NotAPartial {
            path: path.to_string(),
        });
    }
    let truncated = |why: String| PartialError::Truncated {
        path: path.to_string(),
        why,
    };
    if bytes.len() < 16 {
        return Err(truncated("the file ends inside its header".into()));
    }
    let version = u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]);
    if version != PARTIAL_FORMAT_VERSION {
        return Err(PartialError::FormatVersion {
            path: path.to_string(),
            found: version,
            expected: PARTIAL_FORMAT_VERSION,
        });
    }
    let json_len = u32::from_le_bytes([bytes[12], bytes[13], bytes[14], bytes[15]]) as usize;
    if json_len > MAX_HEADER_BYTES {
        return Err(PartialError::Corrupt {
            path: path.to_string(),
            why: format!("its header would be {json_len} bytes long"),
        });
    }
    let json = bytes
        .get(16..16 + json_len)
        .ok_or_else(|| truncated("the file ends inside its JSON header".into()))?;
    let header: PartialHeader =
        serde_json::from_slice(json).map_err(|e| PartialError::Corrupt {
            path: path.to_string(),
            why: format!("its header: {e}"),
        })?;
    if header.format_version != version || header.n_features != header.feature_config.n_features() {
        return Err(PartialError::Corrupt {
            path: path.to_string(),
            why: "its header disagrees with itself".into(),
        });
    }
    Ok(header)
}

/// A reader over the rows' bytes.
struct Cursor<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl Cursor<'_> {
    fn take<const N: usize>(&mut self) -> Option<[u8; N]> {
        let s = self.bytes.get(self.at..self.at + N)?;
        self.at += N;
        let mut a = [0u8; N];
        a.copy_from_slice(s);
        Some(a)
    }
    fn f64(&mut self) -> Option<f64> {
        self.take().map(f64::from_le_bytes)
    }
    fn u32(&mut self) -> Option<u32> {
        self.take().map(u32::from_le_bytes)
    }
    fn u16(&mut self) -> Option<u16> {
        self.take().map(u16::from_le_bytes)
    }
    fn slice(&mut self, n: usize) -> Option<&[u8]> {
        let s = self.bytes.get(self.at..self.at + n)?;
        self.at += n;
        Some(s)
    }
}

/// One row: `None` when the bytes end first, `Some(Err)` when a value is impossible.
fn read_row(r: &mut Cursor, h: &PartialHeader) -> Option<Result<SampledRow, String>> {
    let priority = r.f64()?;
    let weight = r.f64()?;
    let mut features = Vec::with_capacity(h.n_features);
    for _ in 0..h.n_features {
        features.push(f32::from_le_bytes(r.take()?));
    }
    let mut labels = [None; 3];
    for l in labels.iter_mut() {
        let v = r.f64()?;
        *l = (!v.is_nan()).then_some(v);
    }
    let friction_min = Some(r.f64()?).filter(|v| !v.is_nan());
    let log = r.u32()? as usize;
    let stamp_ns = i64::from_le_bytes(r.take()?);
    let (x, y) = (r.u32()?, r.u32()?);
    let truth = r.u32()?;
    let (w, hgt) = (u32::from(r.u16()?), u32::from(r.u16()?));
    let raw = r.slice(w as usize * hgt as usize * 3)?.to_vec();
    Some((|| {
        if !(priority.is_finite() && priority > 0.0 && weight.is_finite() && weight > 0.0) {
            return Err(format!(
                "priority {priority} or weight {weight} is not positive"
            ));
        }
        if features.iter().any(|v| !v.is_finite())
            || labels.iter().flatten().any(|v| !v.is_finite())
            || friction_min.is_some_and(|v| !v.is_finite())
        {
            return Err("a feature or label is not finite".into());
        }
        let log = h
            .logs
            .get(log)
            .ok_or_else(|| format!("log index {log} of {}", h.logs.len()))?
            .clone();
        let truth = match truth {
            u32::MAX => None,
            t => Some(
                h.truth_classes
                    .get(t as usize)
                    .ok_or_else(|| format!("truth index {t} of {}", h.truth_classes.len()))?
                    .clone(),
            ),
        };
        let chip = RgbImage::from_raw(w, hgt, raw).ok_or("the chip image's size")?;
        Ok(SampledRow {
            priority,
            weight,
            row: TrainingRow {
                features,
                chip,
                labels: ChipLabels {
                    resistance: labels[0],
                    roughness: labels[1],
                    friction: labels[2],
                },
                source: ChipSource {
                    log,
                    stamp_ns,
                    x,
                    y,
                },
                truth,
                weight: 1.0,
                friction_min,
            },
        })
    })())
}

/// Reads a partial bank file, a row at a time.
pub fn read_partial(path: &Path) -> Result<PartialBank, PartialError> {
    let name = path.display().to_string();
    let io = |source| PartialError::Io {
        path: name.clone(),
        source,
    };
    let file = std::fs::File::open(path).map_err(io)?;
    let len = file.metadata().map_err(io)?.len();
    PartialBank::read_from(
        &mut std::io::BufReader::with_capacity(1 << 20, file),
        len,
        &name,
    )
}

/// Reads only the header of the partial bank file at `path`, not its rows.
pub fn read_partial_header(path: &Path) -> Result<PartialHeader, PartialError> {
    let name = path.display().to_string();
    let io = |source| PartialError::Io {
        path: name.clone(),
        source,
    };
    let mut file = std::fs::File::open(path).map_err(io)?;
    read_header(&read_head(&mut file).map_err(io)?, &name)
}

/// Writes a partial bank file atomically, a row at a time.
pub fn write_partial(partial: &PartialBank, path: &Path) -> Result<(), PartialError> {
    let name = path.display().to_string();
    let mut result = Ok(());
    crate::fsio::write_with(path, &mut |f| {
        result = partial.write_to(f, &name);
        Ok(())
    })
    .map_err(|source| PartialError::Io {
        path: name.clone(),
        source,
    })?;
    result
}

impl From<PartialError> for BankError {
    fn from(e: PartialError) -> Self {
        BankError::Partial(Box::new(e))
    }
}

#[cfg(test)]
mod tests;
