//! Plain CDR (the ROS 2 wire format): a length-checked reader that borrows byte arrays
//! from the payload instead of copying them, and the matching writer.
//!
//! A payload starts with a 4-byte encapsulation header: `00 01 00 00` is little-endian
//! plain CDR, `00 00 00 00` big-endian. Alignment counts from the byte after the header, and
//! every primitive is aligned to its own size (8-byte values to 8). Other encapsulations
//! (PL_CDR, XCDR2) are refused. No length read from the payload is trusted: a sequence
//! count is checked against the bytes that remain before anything is allocated.

use thiserror::Error;

/// What went wrong while decoding a CDR payload. Offsets count from the payload start,
/// encapsulation header included.
#[derive(Debug, Error, Clone, PartialEq, Eq)]
pub enum CdrError {
    #[error("CDR payload is {len} bytes, shorter than the 4-byte encapsulation header")]
    NoHeader { len: usize },
    #[error("CDR encapsulation {kind:#06x} is not plain CDR (only 0x0000 big-endian and 0x0001 little-endian are read)")]
    Encapsulation { kind: u16 },
    #[error("CDR payload too short: needed {needed} bytes at offset {offset} for `{field}`, payload is {len} bytes")]
    TooShort {
        field: &'static str,
        offset: usize,
        needed: usize,
        len: usize,
    },
    #[error("CDR sequence `{field}` at offset {offset} claims {count} elements, more than the {remaining} bytes left can hold")]
    AbsurdLength {
        field: &'static str,
        offset: usize,
        count: u64,
        remaining: usize,
    },
    #[error("CDR string `{field}` at offset {offset} is not NUL-terminated UTF-8")]
    BadString { field: &'static str, offset: usize },
}

/// Reads primitives from a CDR payload, borrowing byte sequences from it.
#[derive(Debug, Clone)]
pub struct CdrReader<'a> {
    /// The payload without its 4-byte header; alignment is relative to its start.
    body: &'a [u8],
    pos: usize,
    little_endian: bool,
}

impl<'a> CdrReader<'a> {
    /// Checks the encapsulation header and positions the reader after it.
    pub fn new(payload: &'a [u8]) -> Result<Self, CdrError> {
        let (header, body) = payload
            .split_at_checked(4)
            .ok_or(CdrError::NoHeader { len: payload.len() })?;
        let kind = u16::from_be_bytes([header[0], header[1]]);
        let little_endian = match kind {
            0x0000 => false,
            0x0001 => true,
            other => return Err(CdrError::Encapsulation { kind: other }),
        };
        Ok(Self {
            body,
            pos: 0,
            little_endian,
        })
    }

    /// Whether the payload is little-endian.
    pub fn little_endian(&self) -> bool {
        self.little_endian
    }

    /// Bytes not yet read.
    pub fn remaining(&self) -> usize {
        self.body.len().saturating_sub(self.pos)
    }

    fn align(&mut self, n: usize) {
        let rem = self.pos % n;
        if rem != 0 {
            self.pos += n - rem;
        }
    }

    fn take(&mut self, n: usize, field: &'static str) -> Result<&'a [u8], CdrError> {
        let end = self.pos.checked_add(n);
        match end {
            Some(end) if end <= self.body.len() => {
                let out = &self.body[self.pos..end];
                self.pos = end;
                Ok(out)
            }
            _ => Err(CdrError::TooShort {
                field,
                offset: self.pos + 4,
                needed: n,
                len: self.body.len() + 4,
            }),
        }
    }

    fn fixed<const N: usize>(&mut self, field: &'static str) -> Result<[u8; N], CdrError> {
        self.align(N);
        let bytes = self.take(N, field)?;
        let mut out = [0u8; N];
        out.copy_from_slice(bytes);
        if self.little_endian != cfg!(target_endian = "little") {
            out.reverse();
        }
        Ok(out)
    }

    pub fn u8(&mut self, field: &'static str) -> Result<u8, CdrError> {
        Ok(self.take(1, field)?[0])
    }
    pub fn bool(&mut self, field: &'static str) -> Result<bool, CdrError> {
        Ok(self.u8(field)? != 0)
    }
    pub fn u32(&mut self, field: &'static str) -> Result<u32, CdrError> {
        Ok(u32::from_ne_bytes(self.fixed::<4>(field)?))
    }
    pub fn i32(&mut self, field: &'static str) -> Result<i32, CdrError> {
        Ok(i32::from_ne_bytes(self.fixed::<4>(field)?))
    }
    pub fn f64(&mut self, field: &'static str) -> Result<f64, CdrError> {
        Ok(f64::from_ne_bytes(self.fixed::<8>(field)?))
    }

    /// A fixed-size `float64[N]` array.
    pub fn f64_array<const N: usize>(&mut self, field: &'static str) -> Result<[f64; N], CdrError> {
        let mut out = [0.0; N];
        for v in &mut out {
            *v = self.f64(field)?;
        }
        Ok(out)
    }

    /// Reads a sequence count and checks that `count × min_elem_size` bytes remain.
    pub fn seq_len(
        &mut self,
        field: &'static str,
        min_elem_size: usize,
    ) -> Result<usize, CdrError> {
        self.align(4);
        let offset = self.pos + 4;
        let count = self.u32(field)? as usize;
        let need = count.saturating_mul(min_elem_size.max(1));
        if need > self.remaining() {
            return Err(CdrError::AbsurdLength {
                field,
                offset,
                count: count as u64,
                remaining: self.remaining(),
            });
        }
        Ok(count)
    }

    /// A `uint8[]`, borrowed from the payload.
    pub fn bytes(&mut self, field: &'static str) -> Result<&'a [u8], CdrError> {
        let n = self.seq_len(field, 1)?;
        self.take(n, field)
    }

    /// A `float64[]`.
    pub fn f64_seq(&mut self, field: &'static str) -> Result<Vec<f64>, CdrError> {
        let n = self.seq_len(field, 8)?;
        (0..n).map(|_| self.f64(field)).collect()
    }

    /// A `string`, borrowed from the payload (its NUL terminator is dropped).
    pub fn string(&mut self, field: &'static str) -> Result<&'a str, CdrError> {
        self.align(4);
        let offset = self.pos + 4;
        let n = self.seq_len(field, 1)?;
        let raw = self.take(n, field)?;
        let text = match raw.split_last() {
            Some((0, text)) => text,
            None => raw, // length 0: tolerated as the empty string
            Some(_) => return Err(CdrError::BadString { field, offset }),
        };
        std::str::from_utf8(text).map_err(|_| CdrError::BadString { field, offset })
    }

    /// A `string[]`.
    pub fn string_seq(&mut self, field: &'static str) -> Result<Vec<&'a str>, CdrError> {
        let n = self.seq_len(field, 4)?;
        (0..n).map(|_| self.string(field)).collect()
    }
}

/// Writes a plain CDR payload (little-endian unless asked otherwise).
#[derive(Debug, Clone)]
pub struct CdrWriter {
    buf: Vec<u8>,
    little_endian: bool,
}

impl Default for CdrWriter {
    fn default() -> Self {
        Self::new(true)
    }
}

impl CdrWriter {
    pub fn new(little_endian: bool) -> Self {
        let mut buf = Vec::with_capacity(256);
        buf.extend_from_slice(&[0, u8::from(little_endian), 0, 0]);
        Self { buf, little_endian }
    }

    fn align(&mut self, n: usize) {
        while !(self.buf.len() - 4).is_multiple_of(n) {
            self.buf.push(0);
        }
    }

    fn put<const N: usize>(&mut self, mut bytes: [u8; N]) {
        self.align(N);
        if self.little_endian != cfg!(target_endian = "little") {
            bytes.reverse();
        }
        self.buf.extend_from_slice(&bytes);
    }

    pub fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }
    pub fn bool(&mut self, v: bool) {
        self.buf.push(u8::from(v));
    }
    pub fn u32(&mut self, v: u32) {
        self.put(v.to_ne_bytes());
    }
    pub fn i32(&mut self, v: i32) {
        self.put(v.to_ne_bytes());
    }
    pub fn f64(&mut self, v: f64) {
        self.put(v.to_ne_bytes());
    }
    pub fn f64_array(&mut self, v: &[f64]) {
        for &x in v {
            self.f64(x);
        }
    }
    fn len_prefix(&mut self, n: usize) {
        self.u32(u32::try_from(n).unwrap_or(u32::MAX));
    }
    pub fn bytes(&mut self, v: &[u8]) {
        self.len_prefix(v.len());
        self.buf.extend_from_slice(v);
    }
    pub fn f64_seq(&mut self, v: &[f64]) {
        self.len_prefix(v.len());
        self.f64_array(v);
    }
    pub fn string(&mut self, s: &str) {
        self.len_prefix(s.len() + 1);
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
    }
    pub fn string_seq<S: AsRef<str>>(&mut self, v: &[S]) {
        self.len_prefix(v.len());
        for s in v {
            self.string(s.as_ref());
        }
    }
    /// The finished payload, header included.
    pub fn finish(self) -> Vec<u8> {
        self.buf
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_kinds() {
        assert_eq!(
            CdrReader::new(&[0, 1]).unwrap_err(),
            CdrError::NoHeader { len: 2 }
        );
        assert_eq!(
            CdrReader::new(&[0, 3, 0, 0]).unwrap_err(),
            CdrError::Encapsulation { kind: 3 }
        );
        assert!(CdrReader::new(&[0, 1, 0, 0]).unwrap().little_endian());
        assert!(!CdrReader::new(&[0, 0, 0, 0]).unwrap().little_endian());
    }

    #[test]
    fn alignment_counts_from_after_header() {
        // u8 then f64: the f64 starts at body offset 8.
        let mut w = CdrWriter::new(true);
        w.u8(7);
        w.f64(1.5);
        let buf = w.finish();
        assert_eq!(buf.len(), 4 + 16);
        assert_eq!(&buf[12..20], &1.5f64.to_le_bytes());
        let mut r = CdrReader::new(&buf).unwrap();
        assert_eq!(r.u8("a").unwrap(), 7);
        assert_eq!(r.f64("b").unwrap(), 1.5);
    }

    #[test]
    fn big_endian_round_trip() {
        let mut w = CdrWriter::new(false);
        w.u32(0x0102_0304);
        w.string("hi");
        let buf = w.finish();
        assert_eq!(&buf[4..8], &[1, 2, 3, 4]);
        let mut r = CdrReader::new(&buf).unwrap();
        assert_eq!(r.u32("x").unwrap(), 0x0102_0304);
        assert_eq!(r.string("s").unwrap(), "hi");
    }

    #[test]
    fn errors_give_the_aligned_offset_of_the_count() {
        // u8 at body 0, then a sequence count aligned to body offset 4 = payload offset 8.
        let mut w = CdrWriter::new(true);
        w.u8(1);
        w.u32(1000);
        let buf = w.finish();
        let mut r = CdrReader::new(&buf).unwrap();
        r.u8("a").unwrap();
        assert!(matches!(
            r.f64_seq("d"),
            Err(CdrError::AbsurdLength {
                offset: 8,
                count: 1000,
                ..
            })
        ));
    }

    #[test]
    fn absurd_sequence_is_refused_before_allocation() {
        let mut w = CdrWriter::new(true);
        w.u32(u32::MAX);
        let buf = w.finish();
        let mut r = CdrReader::new(&buf).unwrap();
        assert!(matches!(
            r.f64_seq("d"),
            Err(CdrError::AbsurdLength { count, .. }) if count == u64::from(u32::MAX)
        ));
    }
}
