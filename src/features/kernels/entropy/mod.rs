//! Local entropy on CPUs with AVX-512: the same values as the portable paths of
//! [`crate::features::filters::local_entropy`], bit for bit. [`local_entropy`] (AVX-512 VBMI and
//! IFMA) for the small windows the default features use; [`local_entropy_wide`] (AVX-512
//! BW, and VBMI, VBMI2 and IFMA for its byte-plane lookups) for windows of 128 pixels and
//! more, at most 32 levels, described at the function. Both can go on from one band of rows
//! to the next with the column histograms the last band left (`Input::held`).
//!
//! Each column keeps its histogram (u8 counts over the window's rows, at most 64 levels) and
//! the window histogram, one 64-byte register, moves by adding the entering column and
//! subtracting the leaving one. Then `s = sum_b c_b log2 c_b` is summed afresh from the
//! fixed-point table: its 40-bit entries are split into five byte planes, each looked up for
//! all 64 bins at once (`vpermi2b`, a 128-entry byte table, so counts must stay below 128:
//! windows of at most 127 pixels; the one-table `vpermb`, which costs less, when every count
//! is below 64), byte-summed (`vpsadbw`) and shifted into place (by a 52-bit multiply-add,
//! `vpmadd52luq`: one operation where a shift and an add took two). The sum is the exact
//! integer the portable path keeps incrementally, so `H = log2 n - s / n` is the same
//! f64 operation on the same operands.
//!
//! Measured ratio: not on the developers' machine, which has AVX2 and no AVX-512 and cannot run
//! these kernels. On a CPU with AVX-512 a whole 640×480 frame (`eval`, one thread) took
//! 11.8–12.7 ms on `native` (these kernels) against 18.0 ms on `avx2` (the portable entropy
//! compiled for AVX2): 1.4–1.5× the frame, most of it the entropy, whose portable path is 41 %
//! of a frame's features here.

use crate::features::filters::{QuantPlane, Rect};

#[cfg(target_arch = "x86_64")]
mod x86;

/// Byte indices for `vpermt2b` that take the low byte of each u16 of two registers: bytes
/// 0, 2, ..., 62 of the first, then of the second (indices 64 and up).
const EVEN_BYTES: [u8; 64] = {
    let mut t = [0u8; 64];
    let mut i = 0;
    while i < 64 {
        t[i] = 2 * i as u8;
        i += 1;
    }
    t
};

/// Fixed-point `c log2 c` entries needed: counts 0..=127.
const N: usize = 128;
/// Byte planes of a table entry (entries are below 2^40 for counts below 128: 127 log2 127
/// 2^30 < 2^40).
const PLANES: usize = 5;

/// The AVX-512 paths.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Path {
    /// [`local_entropy`]: windows of fewer than 128 pixels, at most 64 levels, AVX-512 VBMI
    /// and IFMA.
    BytePlanes,
    /// [`local_entropy_wide`]: windows of fewer than 2^16 pixels, at most 32 levels,
    /// AVX-512 BW (taken for the small windows too on CPUs without VBMI and IFMA).
    Gather,
}

/// Which AVX-512 path can run here for windows of `area` pixels and `levels` levels, if any.
pub fn path(area: usize, levels: usize) -> Option<Path> {
    #[cfg(target_arch = "x86_64")]
    {
        use crate::features::simd::has;
        let bw = has!("avx512f") && has!("avx512bw");
        let vbmi = has!("avx512dq") && has!("avx512vbmi") && has!("avx512ifma");
        if area < N && levels <= 64 && bw && vbmi {
            Some(Path::BytePlanes)
        } else if area < 1 << 16 && levels <= 32 && bw {
            Some(Path::Gather)
        } else {
            None
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = (area, levels);
        None
    }
}

/// What the AVX-512 paths read: the quantised plane, the window half-size `r` (windows are
/// `(2r+1) x (2r+1)`, clipped to the plane), the pixels to compute (`rect`, written row-major
/// into `out`), and the portable path's tables: `clogc[c] = round(c log2 c 2^30)`,
/// `log2n[n]` and `inv_n[n] = 1 / (n 2^30)`.
///
/// `held` continues a band: the rows `ya..yb` that the column histograms (the `cols` given
/// with it) already hold, for this plane, `r` and the columns of `rect`, as the previous call
/// over the rows just above `rect` returned them. `None` starts afresh.
#[derive(Clone, Copy, Debug)]
pub struct Input<'a> {
    pub plane: QuantPlane<'a>,
    pub r: usize,
    pub rect: Rect,
    pub clogc: &'a [i64],
    pub log2n: &'a [f64],
    pub inv_n: &'a [f64],
    pub held: Option<(usize, usize)>,
}

/// Local entropy of `inp.plane` (values below its `levels`) for every pixel of `inp.rect`,
/// into `out` (`rect.area()`). The tables need at least 128 entries each, and `planes` is
/// [`byte_planes`] of `inp.clogc`. `cols` holds the column histograms. Returns the rows they
/// hold at the end, for the next band's `inp.held` (`None` when there are none). Call only
/// when [`path`] gives [`Path::BytePlanes`].
pub fn local_entropy(
    inp: Input<'_>,
    planes: &BytePlanes,
    cols: &mut ByteColumns,
    out: &mut [f64],
) -> Option<(usize, usize)> {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: callers check `path`, which detected the CPU features the function needs.
    unsafe {
        if inp.plane.levels <= 32 {
            x86::run::<32>(inp, planes, &mut cols.narrow, out)
        } else {
            x86::run::<64>(inp, planes, &mut cols.full, out)
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = (inp, planes, cols, out);
        None
    }
}

/// [`local_entropy`] for large windows: each column keeps its histogram as 32 u16 counts (one
/// 64-byte register), the window histogram moves by whole columns, and `s = sum_b clogc[c_b]`
/// is gathered from the fixed-point table eight bins at a time (`vpgatherqq`). The same exact
/// integer sum as the portable column path, so the same bits. The tables must hold every
/// count of a `(2r+1)^2` window (at most `2^16` entries). With `bytes`, on CPUs with AVX-512
/// VBMI, VBMI2 and IFMA, a pixel's counts below 128 are summed by byte planes instead (as
/// [`local_entropy`], two pixels a register), and only its larger counts (at most `n / 128`)
/// are gathered: the same integer. Call only when
/// [`path`] gives a path (either: this one runs wherever the byte-plane one does). Bands
/// continue as in [`local_entropy`].
pub fn local_entropy_wide(
    inp: Input<'_>,
    planes: &BytePlanes,
    cols: &mut Vec<[u16; 32]>,
    bytes: bool,
    out: &mut [f64],
) -> Option<(usize, usize)> {
    let side = 2 * inp.r + 1;
    let n = side * side;
    assert!(
        inp.clogc.len() > n && inp.log2n.len() > n && inp.inv_n.len() > n,
        "entropy tables shorter than the window"
    );
    #[cfg(target_arch = "x86_64")]
    {
        use crate::features::simd::has;
        let vbmi = has!("avx512dq") && has!("avx512vbmi") && has!("avx512ifma");
        if bytes && vbmi && has!("avx512vbmi2") {
            // SAFETY: as below, and the CPU has the byte permutes and the word compress
            // (detected just above).
            unsafe { x86::run_wide_bytes(inp, planes, cols, out) }
        } else {
            // SAFETY: callers check `path` (CPU features); the tables hold every count a
            // window can reach (asserted above), so every gathered index is in bounds.
            unsafe { x86::run_wide(inp, cols, out) }
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = (inp, planes, cols, bytes, out);
        None
    }
}

/// The byte column histograms of [`local_entropy`]: 32 bytes a column for at most 32 levels
/// (half the cache of 64: a 640-pixel row's columns take 20 KiB), else 64.
#[derive(Clone, Debug, Default)]
pub struct ByteColumns {
    narrow: Vec<[u8; 32]>,
    full: Vec<[u8; 64]>,
}

/// The table's first [`N`] entries as byte planes: plane `k` holds byte `k` of each.
pub type BytePlanes = [[u8; N]; PLANES];

/// The byte planes of the table's first [`N`] entries: plane `k` holds byte `k` of each.
pub fn byte_planes(clogc: &[i64]) -> BytePlanes {
    let mut planes = [[0u8; N]; PLANES];
    for (c, &v) in clogc.iter().take(N).enumerate() {
        for (k, p) in planes.iter_mut().enumerate() {
            p[c] = (v >> (8 * k)) as u8;
        }
    }
    planes
}
