//! The AVX-512 entropy kernels: the byte-plane path for small windows, the gathering one for
//! wide windows, and the byte-plane variant of that.

use super::{BytePlanes, Input, QuantPlane, Rect, EVEN_BYTES, PLANES};
use std::arch::x86_64::*;

/// The output rows of `rect` one by one, each plane column's histogram (`cols[x]`) kept
/// over the rows of the current row's window: the rows that leave it are taken out, those
/// that enter are added, through `bump(column, bin, add)`.
struct ColumnWalk<'a, C> {
    q: &'a [u8],
    w: usize,
    h: usize,
    r: usize,
    rect: Rect,
    cols: &'a mut Vec<C>,
    /// the columns the windows of `rect` touch
    cx: (usize, usize),
    /// rows held in the column histograms
    held: (usize, usize),
    /// the next output row
    y: usize,
    /// whether the histograms start empty (not continuing a band)
    fresh: bool,
}

/// One output row `y`: its window's height `hy`, and the columns `xa..xb` of its first
/// window.
struct WindowRow {
    y: usize,
    hy: u32,
    xa: usize,
    xb: usize,
}

impl<'a, C: Copy> ColumnWalk<'a, C> {
    fn new(
        q: &'a [u8],
        (w, h): (usize, usize),
        r: usize,
        rect: Rect,
        cols: &'a mut Vec<C>,
        zero: C,
        held: Option<(usize, usize)>,
    ) -> Self {
        let held = held.filter(|_| cols.len() == w);
        if held.is_none() {
            cols.clear();
            cols.resize(w, zero);
        }
        let cx = (rect.x0.saturating_sub(r), (rect.x1 + r).min(w));
        let y = rect.y0;
        ColumnWalk {
            q,
            w,
            h,
            r,
            rect,
            cols,
            cx,
            held: held.unwrap_or((0, 0)),
            y,
            fresh: held.is_none(),
        }
    }

    #[inline(always)]
    fn next_row(&mut self, bump: impl Fn(&mut C, usize, bool)) -> Option<WindowRow> {
        let (y, r, w) = (self.y, self.r, self.w);
        if y >= self.rect.y1 {
            return None;
        }
        let (ya, yb) = (y.saturating_sub(r), (y + r + 1).min(self.h));
        let from = if self.fresh && y == self.rect.y0 {
            (ya, ya)
        } else {
            self.held
        };
        let (cx0, cx1) = self.cx;
        if ya == from.0 + 1 && yb == from.1 + 1 {
            // the steady state, one row out and one in: both in one pass over the columns
            // (four columns a step: the loop's own instructions were a third of it)
            let (yo, yi) = (from.0, from.1);
            let cols = &mut self.cols[cx0..cx1];
            let out_row = &self.q[yo * w + cx0..yo * w + cx1];
            let in_row = &self.q[yi * w + cx0..yi * w + cx1];
            let mut c4 = cols.chunks_exact_mut(4);
            let (mut o4, mut i4) = (out_row.chunks_exact(4), in_row.chunks_exact(4));
            for ((c, o), i) in (&mut c4).zip(&mut o4).zip(&mut i4) {
                for k in 0..4 {
                    bump(&mut c[k], o[k] as usize, false);
                    bump(&mut c[k], i[k] as usize, true);
                }
            }
            let rest = o4.remainder().iter().zip(i4.remainder());
            for (c, (&bo, &bi)) in c4.into_remainder().iter_mut().zip(rest) {
                bump(c, bo as usize, false);
                bump(c, bi as usize, true);
            }
            self.held = (ya, yb);
            self.y += 1;
            return Some(self.window_row(y));
        }
        for (rows, add) in [(from.0..ya, false), (from.1..yb, true)] {
            for yy in rows {
                for (c, &b) in self.cols[cx0..cx1]
                    .iter_mut()
                    .zip(&self.q[yy * w + cx0..yy * w + cx1])
                {
                    bump(c, b as usize, add);
                }
            }
        }
        self.held = (ya, yb);
        self.y += 1;
        Some(self.window_row(y))
    }

    /// Row `y`'s window (with the rows held now).
    fn window_row(&self, y: usize) -> WindowRow {
        let (r, w) = (self.r, self.w);
        WindowRow {
            y,
            hy: (self.held.1 - self.held.0) as u32,
            xa: self.rect.x0.saturating_sub(r),
            xb: (self.rect.x0 + r + 1).min(w),
        }
    }

    fn cols(&self) -> &[C] {
        self.cols
    }

    /// The rows the column histograms hold.
    fn held(&self) -> (usize, usize) {
        self.held
    }
}

/// `clogc[c]` for the count `c` in every byte of `counts` (each below 128), summed in
/// groups of eight bytes: eight u64 lanes, each the table sum of its eight bins. The
/// table's byte planes `k` are `lo[k]` (entries 0..64) and `hi[k]` (64..128).
#[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vbmi,avx512ifma")]
#[inline]
fn table_sums(
    lo: &[__m512i; PLANES],
    hi: &[__m512i; PLANES],
    counts: __m512i,
    small: bool,
) -> __m512i {
    let zero = _mm512_setzero_si512();
    let mut acc = zero;
    // counts below 64 need only the low half of the table: a one-table permute, which
    // costs less than the two-table one
    let small = small || _mm512_test_epi8_mask(counts, _mm512_set1_epi8(0x40)) == 0;
    for k in 0..PLANES {
        let bytes = if small {
            _mm512_permutexvar_epi8(counts, lo[k])
        } else {
            _mm512_permutex2var_epi8(lo[k], counts, hi[k])
        };
        let sums = _mm512_sad_epu8(bytes, zero);
        // plane k's sums shifted into place and added in one 52-bit multiply-add: one
        // operation instead of a shift and an add (a lane, eight entries below 2^40, stays
        // below 2^43, within the multiplier's 52 bits)
        acc = if k == 0 {
            sums
        } else {
            _mm512_madd52lo_epu64(acc, sums, _mm512_set1_epi64(1 << (8 * k)))
        };
    }
    acc
}

/// The four registers of eight windows' table sums (each window's sum spread over four
/// u64 lanes, two windows a register, as [`table_sums`] gives them for two windows' bytes)
/// reduced together by a transpose (unpack, 128-bit lane shuffle, add) into one register
/// of the eight windows' sums.
#[target_feature(enable = "avx512f")]
#[inline]
fn reduce8([a, b, c, d]: [__m512i; 4]) -> __m512i {
    let t0 = _mm512_add_epi64(_mm512_unpacklo_epi64(a, b), _mm512_unpackhi_epi64(a, b));
    let t1 = _mm512_add_epi64(_mm512_unpacklo_epi64(c, d), _mm512_unpackhi_epi64(c, d));
    // lanes: pixels 0 2 1 3 4 6 5 7
    let u = _mm512_add_epi64(
        _mm512_shuffle_i64x2::<0x88>(t0, t1),
        _mm512_shuffle_i64x2::<0xDD>(t0, t1),
    );
    _mm512_permutexvar_epi64(_mm512_set_epi64(7, 5, 6, 4, 3, 1, 2, 0), u)
}

/// H of eight sums over windows of `n` pixels (`lg = log2 n`, `iv = 1 / (n 2^30)`), in f64
/// vector operations: the same operations in the same order as the scalar
/// `log2n[n] - s * inv_n[n]`, so the same bits.
#[inline(always)]
unsafe fn entropy8(sums: __m512i, lg: __m512d, iv: __m512d) -> __m512d {
    let hv = _mm512_sub_pd(lg, _mm512_mul_pd(_mm512_cvtepi64_pd(sums), iv));
    _mm512_max_pd(hv, _mm512_setzero_pd())
}

/// Writes the entropy of eight windows (their table sums `sums`, their pixel counts `ns`)
/// to `orow8`: in one vector when the counts agree, else pixel by pixel.
#[inline(always)]
unsafe fn store_entropy8(
    orow8: &mut [f64],
    sums: __m512i,
    ns: &[usize; 8],
    log2n: &[f64],
    inv_n: &[f64],
) {
    let orow8 = &mut orow8[..8];
    if ns.iter().all(|&n| n == ns[0]) {
        let n = ns[0];
        let hv = entropy8(sums, _mm512_set1_pd(log2n[n]), _mm512_set1_pd(inv_n[n]));
        _mm512_storeu_pd(orow8.as_mut_ptr(), hv);
    } else {
        let mut sv = [0.0f64; 8];
        _mm512_storeu_pd(sv.as_mut_ptr(), _mm512_cvtepi64_pd(sums));
        for ((o, &n), sk) in orow8.iter_mut().zip(ns).zip(sv) {
            *o = (log2n[n] - sk * inv_n[n]).max(0.0);
        }
    }
}

/// [`super::local_entropy`] with `L`-byte column histograms: 32 (at most 32 levels) or 64.
#[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vbmi,avx512ifma")]
pub(super) unsafe fn run<const L: usize>(
    inp: Input<'_>,
    planes: &BytePlanes,
    cols: &mut Vec<[u8; L]>,
    out: &mut [f64],
) -> Option<(usize, usize)> {
    let Input {
        plane: QuantPlane { q, w, h, levels },
        r,
        rect,
        log2n,
        inv_n,
        held,
        ..
    } = inp;
    let ow = rect.width();
    if ow == 0 || rect.height() == 0 {
        return None;
    }
    // the two 64-byte halves of each plane's 128-entry table
    let mut lo = [_mm512_setzero_si512(); PLANES];
    let mut hi = [_mm512_setzero_si512(); PLANES];
    for k in 0..PLANES {
        lo[k] = _mm512_loadu_si512(planes[k].as_ptr().cast());
        hi[k] = _mm512_loadu_si512(planes[k][64..].as_ptr().cast());
    }
    let zero = _mm512_setzero_si512();
    let small = (2 * r + 1) * (2 * r + 1) < 64;
    assert!(
        L == 64 || (L == 32 && levels <= 32),
        "{L}-byte columns for {levels} levels"
    );
    let mut walk = ColumnWalk::new(q, (w, h), r, rect, cols, [0u8; L], held);
    while let Some(WindowRow { y, hy, xa, xb }) = walk.next_row(|c, b, add| {
        let c = &mut c[b & (L - 1)];
        *c = if add { *c + 1 } else { *c - 1 };
    }) {
        let cols = walk.cols();
        let mut ncols = (xb - xa) as u32;
        let orow = &mut out[(y - rect.y0) * ow..(y - rect.y0 + 1) * ow];
        if L == 32 || levels <= 32 {
            // 32 bins: two pixels' windows share one register, one in each half
            let mut win = _mm256_setzero_si256();
            for c in &cols[xa..xb] {
                win = _mm256_add_epi8(win, _mm256_loadu_si256(c.as_ptr().cast()));
            }
            // moves the window to column x (from x - 1)
            let step = |win: __m256i, ncols: &mut u32, x: usize| {
                let mut win = win;
                if x + r < w {
                    win = _mm256_add_epi8(win, _mm256_loadu_si256(cols[x + r].as_ptr().cast()));
                    *ncols += 1;
                }
                if x > r {
                    let rem = cols[x - r - 1].as_ptr().cast();
                    win = _mm256_sub_epi8(win, _mm256_loadu_si256(rem));
                    *ncols -= 1;
                }
                win
            };
            let half = |v: __m256i| {
                let t = _mm_add_epi64(_mm256_castsi256_si128(v), _mm256_extracti128_si256::<1>(v));
                _mm_cvtsi128_si64(_mm_add_epi64(t, _mm_unpackhi_epi64(t, t)))
            };
            // windows not clipped by the plane's sides: every step adds one column and
            // takes one away, and all hold the same number of pixels
            let full = (2 * r + 1) as u32;
            let n_full = (full * hy) as usize;
            let (lg_full, iv_full) = (_mm512_set1_pd(log2n[n_full]), _mm512_set1_pd(inv_n[n_full]));
            let slide = |win: __m256i, x: usize| {
                let win = _mm256_add_epi8(win, _mm256_loadu_si256(cols[x + r].as_ptr().cast()));
                _mm256_sub_epi8(win, _mm256_loadu_si256(cols[x - r - 1].as_ptr().cast()))
            };
            let mut i = 0;
            // eight pixels at a time
            while i + 8 <= ow {
                let x0 = rect.x0 + i;
                let orow8 = &mut orow[i..i + 8];
                if i > 0 && ncols == full && x0 > r && x0 + 7 + r < w {
                    // all eight windows whole: no side checks, one n
                    let mut accs = [zero; 4];
                    for (k, acc) in accs.iter_mut().enumerate() {
                        let w0 = slide(win, x0 + 2 * k);
                        let w1 = slide(w0, x0 + 2 * k + 1);
                        let both = _mm512_inserti64x4::<1>(_mm512_castsi256_si512(w0), w1);
                        *acc = table_sums(&lo, &hi, both, small);
                        win = w1;
                    }
                    let hv = entropy8(reduce8(accs), lg_full, iv_full);
                    _mm512_storeu_pd(orow8.as_mut_ptr(), hv);
                    i += 8;
                    continue;
                }
                let mut accs = [zero; 4];
                let mut ns = [0usize; 8];
                for (k, acc) in accs.iter_mut().enumerate() {
                    let x = x0 + 2 * k;
                    if i + 2 * k > 0 {
                        win = step(win, &mut ncols, x);
                    }
                    ns[2 * k] = (ncols * hy) as usize;
                    let w1 = step(win, &mut ncols, x + 1);
                    ns[2 * k + 1] = (ncols * hy) as usize;
                    let both = _mm512_inserti64x4::<1>(_mm512_castsi256_si512(win), w1);
                    *acc = table_sums(&lo, &hi, both, small);
                    win = w1;
                }
                store_entropy8(orow8, reduce8(accs), &ns, log2n, inv_n);
                i += 8;
            }
            while i < ow {
                let x = rect.x0 + i;
                if i > 0 {
                    win = step(win, &mut ncols, x);
                }
                let n0 = (ncols * hy) as usize;
                let (win1, n1) = if i + 1 < ow {
                    let mut nc = ncols;
                    let w1 = step(win, &mut nc, x + 1);
                    (w1, Some((nc, w1)))
                } else {
                    (win, None)
                };
                let both = _mm512_inserti64x4::<1>(_mm512_castsi256_si512(win), win1);
                let acc = table_sums(&lo, &hi, both, small);
                let s0 = half(_mm512_castsi512_si256(acc));
                orow[i] = (log2n[n0] - s0 as f64 * inv_n[n0]).max(0.0);
                if let Some((nc, w1)) = n1 {
                    let s1 = half(_mm512_extracti64x4_epi64::<1>(acc));
                    let n = (nc * hy) as usize;
                    orow[i + 1] = (log2n[n] - s1 as f64 * inv_n[n]).max(0.0);
                    win = w1;
                    ncols = nc;
                }
                i += 2;
            }
            continue;
        }
        // 64-byte columns: `L` is 64 here (the branch above takes every row when it is 32)
        debug_assert_eq!(L, 64);
        let mut win = zero;
        for c in &cols[xa..xb] {
            win = _mm512_add_epi8(win, _mm512_loadu_si512(c.as_ptr().cast()));
        }
        for (i, o) in orow.iter_mut().enumerate() {
            let x = rect.x0 + i;
            if i > 0 {
                let add = x + r; // column entering
                if add < w {
                    win = _mm512_add_epi8(win, _mm512_loadu_si512(cols[add].as_ptr().cast()));
                    ncols += 1;
                }
                if x > r {
                    let rem = x - r - 1; // column leaving
                    win = _mm512_sub_epi8(win, _mm512_loadu_si512(cols[rem].as_ptr().cast()));
                    ncols -= 1;
                }
            }
            let s = _mm512_reduce_add_epi64(table_sums(&lo, &hi, win, small));
            let n = (ncols * hy) as usize;
            *o = (log2n[n] - s as f64 * inv_n[n]).max(0.0);
        }
    }
    Some(walk.held())
}

/// Moves a wide path's window (32 u16 counts) along a row of its column histograms.
struct WideStep<'a> {
    cols: &'a [[u16; 32]],
    r: usize,
    w: usize,
}

impl WideStep<'_> {
    /// The window at column `x`, from the window at `x - 1` (`ncols` columns wide).
    #[inline(always)]
    unsafe fn step(&self, win: __m512i, ncols: &mut u32, x: usize) -> __m512i {
        let (cols, r) = (self.cols, self.r);
        let mut win = win;
        if x + r < self.w {
            win = _mm512_add_epi16(win, _mm512_loadu_si512(cols[x + r].as_ptr().cast()));
            *ncols += 1;
        }
        if x > r {
            win = _mm512_sub_epi16(win, _mm512_loadu_si512(cols[x - r - 1].as_ptr().cast()));
            *ncols -= 1;
        }
        win
    }

    /// [`Self::step`] for a window whole on both sides before and after the move.
    #[inline(always)]
    unsafe fn slide(&self, win: __m512i, x: usize) -> __m512i {
        let cols = self.cols;
        let win = _mm512_add_epi16(win, _mm512_loadu_si512(cols[x + self.r].as_ptr().cast()));
        _mm512_sub_epi16(
            win,
            _mm512_loadu_si512(cols[x - self.r - 1].as_ptr().cast()),
        )
    }

    /// Whether the eight windows from column `x0` (the window at `x0 - 1` being `ncols`
    /// columns wide) are all whole, so [`Self::slide`] moves to each.
    #[inline(always)]
    fn whole8(&self, x0: usize, ncols: u32) -> bool {
        let r = self.r;
        ncols as usize == 2 * r + 1 && x0 > r && x0 + 7 + r < self.w
    }
}

/// The walk the wide paths share: over the output rows, with u16 column histograms.
/// `each_row(y, hy, win, ncols, step)` computes row `y` (window height `hy`) from its
/// first window's histogram `win`, `ncols` columns wide.
#[inline(always)]
unsafe fn wide_rows(
    inp: Input<'_>,
    cols: &mut Vec<[u16; 32]>,
    mut each_row: impl FnMut(usize, u32, __m512i, u32, &WideStep<'_>),
) -> Option<(usize, usize)> {
    let Input {
        plane: QuantPlane { q, w, h, .. },
        r,
        rect,
        held,
        ..
    } = inp;
    if rect.width() == 0 || rect.height() == 0 {
        return None;
    }
    let mut walk = ColumnWalk::new(q, (w, h), r, rect, cols, [0u16; 32], held);
    while let Some(WindowRow { y, hy, xa, xb }) = walk.next_row(|c, b, add| {
        let c = &mut c[b & 31];
        *c = if add { *c + 1 } else { *c - 1 };
    }) {
        let cols = walk.cols();
        let mut win = _mm512_setzero_si512();
        for c in &cols[xa..xb] {
            win = _mm512_add_epi16(win, _mm512_loadu_si512(c.as_ptr().cast()));
        }
        each_row(y, hy, win, (xb - xa) as u32, &WideStep { cols, r, w });
    }
    Some(walk.held())
}

/// The gather path: every pixel's 32 table entries gathered as four groups of eight u64.
#[target_feature(enable = "avx512f,avx512bw")]
pub(super) unsafe fn run_wide(
    inp: Input<'_>,
    cols: &mut Vec<[u16; 32]>,
    out: &mut [f64],
) -> Option<(usize, usize)> {
    let Input {
        rect,
        clogc,
        log2n,
        inv_n,
        ..
    } = inp;
    let ow = rect.width();
    let table = clogc.as_ptr();
    // the table entries of the 32 counts, as four groups of eight gathered u64 (each lane
    // of the result holds the sum of four of them)
    let gathered = |win: __m512i| {
        let g0 = _mm512_cvtepu16_epi64(_mm512_extracti32x4_epi32::<0>(win));
        let g1 = _mm512_cvtepu16_epi64(_mm512_extracti32x4_epi32::<1>(win));
        let g2 = _mm512_cvtepu16_epi64(_mm512_extracti32x4_epi32::<2>(win));
        let g3 = _mm512_cvtepu16_epi64(_mm512_extracti32x4_epi32::<3>(win));
        let t0 = _mm512_i64gather_epi64::<8>(g0, table.cast());
        let t1 = _mm512_i64gather_epi64::<8>(g1, table.cast());
        let t2 = _mm512_i64gather_epi64::<8>(g2, table.cast());
        let t3 = _mm512_i64gather_epi64::<8>(g3, table.cast());
        _mm512_add_epi64(_mm512_add_epi64(t0, t1), _mm512_add_epi64(t2, t3))
    };
    wide_rows(inp, cols, |y, hy, mut win, mut ncols, step| {
        let orow = &mut out[(y - rect.y0) * ow..(y - rect.y0 + 1) * ow];
        for (i, o) in orow.iter_mut().enumerate() {
            if i > 0 {
                win = step.step(win, &mut ncols, rect.x0 + i);
            }
            let s = _mm512_reduce_add_epi64(gathered(win));
            let n = (ncols * hy) as usize;
            *o = (log2n[n] - s as f64 * inv_n[n]).max(0.0);
        }
    })
}

/// [`run_wide`] by byte planes, as in [`run`]: each window's counts below 128 are narrowed
/// to bytes (two windows a register, eight windows reduced together), and the table
/// entries of the few counts of 128 and more (at most `n / 128` bins a window) are added
/// one by one. The same exact integer sum, so the same bits, with no gathers.
#[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vbmi,avx512vbmi2,avx512ifma")]
pub(super) unsafe fn run_wide_bytes(
    inp: Input<'_>,
    planes: &BytePlanes,
    cols: &mut Vec<[u16; 32]>,
    out: &mut [f64],
) -> Option<(usize, usize)> {
    let Input {
        rect,
        clogc,
        log2n,
        inv_n,
        ..
    } = inp;
    let mut lo = [_mm512_setzero_si512(); PLANES];
    let mut hi = [_mm512_setzero_si512(); PLANES];
    for k in 0..PLANES {
        lo[k] = _mm512_loadu_si512(planes[k].as_ptr().cast());
        hi[k] = _mm512_loadu_si512(planes[k][64..].as_ptr().cast());
    }
    let below_128 = _mm512_set1_epi16(127);
    let ow = rect.width();
    // a window's counts as bytes, those of 128 and more zeroed (entry 0 is 0), and the
    // table entries of those large counts gathered (at most eight: windows below 1152
    // pixels; any more are added to `extra`)
    let narrow = |win: __m512i, extra: &mut i64| {
        let large = _mm512_cmpgt_epu16_mask(win, below_128);
        let mut g = _mm512_setzero_si512();
        if large != 0 {
            let idx = _mm512_maskz_compress_epi16(large, win);
            let idx = _mm512_cvtepu16_epi64(_mm512_castsi512_si128(idx));
            let k = large.count_ones();
            let m8 = if k >= 8 { 0xff } else { (1u8 << k) - 1 };
            g = _mm512_mask_i64gather_epi64::<8>(g, m8, idx, clogc.as_ptr().cast());
            if k > 8 {
                let mut c = [0u16; 32];
                _mm512_storeu_si512(c.as_mut_ptr().cast(), win);
                let mut m = large;
                for _ in 0..8 {
                    m &= m - 1;
                }
                while m != 0 {
                    *extra += clogc[c[m.trailing_zeros() as usize] as usize];
                    m &= m - 1;
                }
            }
        }
        (large, g)
    };
    // two windows' gathered entries folded into four lanes each, as `table_sums` lays out
    // two windows
    let fold = |a: __m512i, b: __m512i| {
        _mm512_add_epi64(
            _mm512_shuffle_i64x2::<0x44>(a, b),
            _mm512_shuffle_i64x2::<0xEE>(a, b),
        )
    };
    // two windows' counts as the bytes of one register (the low byte of each u16, one byte
    // permute), the large counts zeroed
    let even_bytes = _mm512_loadu_si512(EVEN_BYTES.as_ptr().cast());
    let pair = |a: __m512i, la: __mmask32, b: __m512i, lb: __mmask32| {
        let keep = !(la as u64 | (lb as u64) << 32);
        _mm512_maskz_permutex2var_epi8(keep, a, even_bytes, b)
    };
    wide_rows(inp, cols, |y, hy, mut win, mut ncols, step| {
        let orow = &mut out[(y - rect.y0) * ow..(y - rect.y0 + 1) * ow];
        let mut i = 0;
        let n_full = (2 * inp.r + 1) * hy as usize;
        let (lg_full, iv_full) = (_mm512_set1_pd(log2n[n_full]), _mm512_set1_pd(inv_n[n_full]));
        while i + 8 <= ow {
            let mut accs = [_mm512_setzero_si512(); 4];
            let mut ns = [0usize; 8];
            let mut extra = [0i64; 8];
            // all eight windows whole: no side checks, one n
            let whole = i > 0 && step.whole8(rect.x0 + i, ncols);
            for (k, acc) in accs.iter_mut().enumerate() {
                let (j, x) = (i + 2 * k, rect.x0 + i + 2 * k);
                if whole {
                    win = step.slide(win, x);
                } else if j > 0 {
                    win = step.step(win, &mut ncols, x);
                }
                ns[2 * k] = (ncols * hy) as usize;
                let w0 = win;
                let (l0, g0) = narrow(w0, &mut extra[2 * k]);
                win = if whole {
                    step.slide(win, x + 1)
                } else {
                    step.step(win, &mut ncols, x + 1)
                };
                ns[2 * k + 1] = (ncols * hy) as usize;
                let (l1, g1) = narrow(win, &mut extra[2 * k + 1]);
                let bytes = pair(w0, l0, win, l1);
                *acc = _mm512_add_epi64(table_sums(&lo, &hi, bytes, false), fold(g0, g1));
            }
            let sums = _mm512_add_epi64(reduce8(accs), _mm512_loadu_si512(extra.as_ptr().cast()));
            if whole {
                let hv = entropy8(sums, lg_full, iv_full);
                _mm512_storeu_pd(orow[i..i + 8].as_mut_ptr(), hv);
            } else {
                store_entropy8(&mut orow[i..i + 8], sums, &ns, log2n, inv_n);
            }
            i += 8;
        }
        for (j, o) in orow.iter_mut().enumerate().skip(i) {
            if j > 0 {
                win = step.step(win, &mut ncols, rect.x0 + j);
            }
            let mut s = 0i64;
            let (large, g) = narrow(win, &mut s);
            let bytes = pair(win, large, _mm512_setzero_si512(), !0);
            s += _mm512_reduce_add_epi64(table_sums(&lo, &hi, bytes, false));
            s += _mm512_reduce_add_epi64(g);
            let n = (ncols * hy) as usize;
            *o = (log2n[n] - s as f64 * inv_n[n]).max(0.0);
        }
    })
}
