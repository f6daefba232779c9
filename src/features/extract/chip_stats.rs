//! Statistics of each chip over a feature image (mean, std, median, with Canny-masked pixels
//! left out): the rows of a chip, lane-wise sums the compiler vectorises, and their AVX2 and
//! AVX-512 paths.

use super::*;

/// Where a chip's values lie in a plane: `bh` rows of `bw` values, the first at `base`, rows
/// `stride` apart.
#[derive(Clone, Copy, Debug)]
pub(super) struct ChipRows {
    pub(super) base: usize,
    pub(super) stride: usize,
    pub(super) bw: usize,
    pub(super) bh: usize,
}

impl ChipRows {
    /// The index ranges of the rows.
    pub(super) fn ranges(self) -> impl Iterator<Item = std::ops::Range<usize>> + Clone {
        let ChipRows {
            base,
            stride,
            bw,
            bh,
        } = self;
        (0..bh).map(move |y| base + y * stride..base + y * stride + bw)
    }
}

/// The statistic `s` of the values of `values` in the rows `rows`, leaving out those
/// whose `keep` weight is 0 (weights are 0 or 1); when every value is left out, of all of
/// them. `buf` is scratch.
pub(super) fn chip_stat(
    values: &[f64],
    keep: Option<&[u8]>,
    rows: ChipRows,
    s: ChipStat,
    buf: &mut Vec<f64>,
) -> f64 {
    if s != ChipStat::Median {
        // mean / std straight from the plane, no copy
        return moments(values, keep, rows, s)
            .or_else(|| moments(values, None, rows, s))
            .unwrap_or(0.0);
    }
    let rows = rows.ranges();
    buf.clear();
    for rr in rows.clone() {
        match keep {
            Some(k) => buf.extend(
                values[rr.clone()]
                    .iter()
                    .zip(&k[rr])
                    .filter(|(_, &k)| k != 0)
                    .map(|(v, _)| *v),
            ),
            None => buf.extend_from_slice(&values[rr]),
        }
    }
    if buf.is_empty() {
        for rr in rows {
            buf.extend_from_slice(&values[rr]);
        }
    }
    if buf.is_empty() {
        return 0.0;
    }
    stat(buf, s)
}

/// Accumulator lanes of [`moments`]: independent sums, so the additions vectorise and do not
/// wait on each other.
pub(super) const LANES: usize = 8;

/// The chip width with its own loop: the default chip size.
pub(super) const WIDE: usize = 24;

/// What a chip sum adds for each value `v`: 1 (counting), `v`, `v - s`, or `(v - m)^2`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum Term {
    One,
    Value,
    Shifted(f64),
    Dev(f64),
}

impl Term {
    #[inline(always)]
    pub(super) fn of(self, v: f64) -> f64 {
        match self {
            Term::One => 1.0,
            Term::Value => v,
            Term::Shifted(s) => v - s,
            Term::Dev(m) => (v - m) * (v - m),
        }
    }
}

/// `sum_i k_i t(v_i)` over the chip's rows for the two terms `t`, `k_i` the `keep` weights (1
/// when there are none), each added in a fixed order; one pass over the values. Chips of the
/// default width ([`WIDE`]) take their own loop.
#[inline(always)]
pub(super) fn chip_sums(
    values: &[f64],
    keep: Option<&[u8]>,
    rows: ChipRows,
    t: [Term; 2],
) -> [f64; 2] {
    if rows.bw != WIDE {
        return lane_sums::<LANES>(values, keep, rows, t).map(lanes_total);
    }
    #[cfg(target_arch = "x86_64")]
    {
        use crate::features::simd::has;
        if has!("avx512f") && has!("avx512dq") {
            // SAFETY: the CPU has AVX-512 F and DQ (detected just above)
            if let Some(w) = unsafe { wide_sums_avx512(values, keep, rows, t) } {
                return w.map(fold_wide);
            }
        }
        if has!("avx2") {
            // SAFETY: the CPU has AVX2 (detected just above)
            if let Some(w) = unsafe { wide_sums_avx2(values, keep, rows, t) } {
                return w.map(fold_wide);
            }
        }
    }
    wide_sums(values, keep, rows, t).map(fold_wide)
}

/// `sum_i k_i t(v_i)` over the rows into `L` lane sums per term (value `i` of a row into lane
/// `i % L`).
#[inline(always)]
pub(super) fn lane_sums<const L: usize>(
    values: &[f64],
    keep: Option<&[u8]>,
    rows: ChipRows,
    t: [Term; 2],
) -> [[f64; L]; 2] {
    let mut acc = [[0.0f64; L]; 2];
    for rr in rows.ranges() {
        let v = &values[rr.clone()];
        for (i, &x) in v.iter().enumerate() {
            // a suppressed value adds exactly 0 (values are finite)
            let kk = keep.map_or(1.0, |k| f64::from(k[rr.start + i]));
            for (a, t) in acc.iter_mut().zip(t) {
                a[i % L] += t.of(x) * kk;
            }
        }
    }
    acc
}

/// [`lane_sums`] for rows of [`WIDE`] values, each value `i` into lane `i` of [`WIDE`]: one
/// set of eight lanes was bound by the additions' latency (three per row, each waiting on the
/// last).
pub(super) fn wide_sums(
    values: &[f64],
    keep: Option<&[u8]>,
    rows: ChipRows,
    t: [Term; 2],
) -> [[f64; WIDE]; 2] {
    lane_sums::<WIDE>(values, keep, rows, t)
}

/// [`wide_sums`] in vector registers of `$n` f64 lanes (the same operations in the same
/// order, so the same values; written out because the compiler vectorised the portable loop
/// across rows, which took shuffles), for the pairs of terms [`moments`] asks for; `None` for
/// others. `$keep(k)` widens the `$n` weight bytes at `k` into a register. One body for the
/// AVX2 and the AVX-512 paths, which differ only in their register and intrinsics.
macro_rules! wide_sums_simd {
    (
        $(#[$doc:meta])* $name:ident, $features:literal, $v:ty, $n:literal,
        $setzero:ident, $set1:ident, $loadu:ident, $storeu:ident,
        $add:ident, $sub:ident, $mul:ident, $keep:expr
    ) => {
        $(#[$doc])*
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = $features)]
        pub(super) unsafe fn $name(
            values: &[f64],
            keep: Option<&[u8]>,
            rows: ChipRows,
            t: [Term; 2],
        ) -> Option<[[f64; WIDE]; 2]> {
            use std::arch::x86_64::*;
            /// The loop for one pair of terms (`term` of a register of values) and one
            /// weighting, inlined into each call below so that neither is decided per value.
            #[inline(always)]
            unsafe fn run(
                values: &[f64],
                keep: Option<&[u8]>,
                rows: ChipRows,
                term: impl Fn($v) -> [$v; 2],
            ) -> [[f64; WIDE]; 2] {
                let mut acc = [[$setzero(); WIDE / $n]; 2];
                let ChipRows {
                    base, stride, bh, ..
                } = rows;
                for y in 0..bh {
                    let s = base + y * stride;
                    let v = &values[s..s + WIDE];
                    match keep {
                        Some(k) => {
                            let k = &k[s..s + WIDE];
                            for j in 0..WIDE / $n {
                                // SAFETY: `v` and `k` hold WIDE values: lanes `$n j` to
                                // `$n (j + 1)` are in bounds
                                let (x, kk) = unsafe {
                                    ($loadu(v.as_ptr().add($n * j)), $keep(k.as_ptr().add($n * j)))
                                };
                                for (a, tx) in acc.iter_mut().zip(term(x)) {
                                    a[j] = $add(a[j], $mul(tx, kk));
                                }
                            }
                        }
                        None => {
                            for j in 0..WIDE / $n {
                                // SAFETY: as above
                                let x = unsafe { $loadu(v.as_ptr().add($n * j)) };
                                for (a, tx) in acc.iter_mut().zip(term(x)) {
                                    a[j] = $add(a[j], tx);
                                }
                            }
                        }
                    }
                }
                let mut out = [[0.0f64; WIDE]; 2];
                for (o, a) in out.iter_mut().zip(&acc) {
                    for (j, a) in a.iter().enumerate() {
                        // SAFETY: `o` holds WIDE values
                        unsafe { $storeu(o.as_mut_ptr().add($n * j), *a) };
                    }
                }
                out
            }
            let one = $set1(1.0);
            let dev = |m: f64| {
                let m = $set1(m);
                move |x| {
                    let d = $sub(x, m);
                    $mul(d, d)
                }
            };
            // SAFETY (each call): the caller's CPU has the features
            Some(match (t, keep) {
                ([Term::One, Term::Value], _) => unsafe { run(values, keep, rows, |x| [one, x]) },
                ([Term::Value, Term::One], None) => unsafe {
                    run(values, None, rows, |x| [x, one])
                },
                ([Term::Dev(m), Term::One], Some(_)) => {
                    let dev = dev(m);
                    unsafe { run(values, keep, rows, |x| [dev(x), one]) }
                }
                ([Term::Shifted(s), Term::Dev(m)], None) if s == m => {
                    let (sv, dev) = ($set1(s), dev(m));
                    unsafe { run(values, None, rows, |x| [$sub(x, sv), dev(x)]) }
                }
                _ => return None,
            })
        }
    };
}

wide_sums_simd!(
    /// [`wide_sums`] in AVX2 registers, four lanes each (six a row).
    wide_sums_avx2, "avx2", __m256d, 4,
    _mm256_setzero_pd, _mm256_set1_pd, _mm256_loadu_pd, _mm256_storeu_pd,
    _mm256_add_pd, _mm256_sub_pd, _mm256_mul_pd,
    // the four weight bytes read as one unaligned i32
    |k: *const u8| _mm256_cvtepi32_pd(_mm_cvtepu8_epi32(_mm_cvtsi32_si128(
        k.cast::<i32>().read_unaligned()
    )))
);

wide_sums_simd!(
    /// [`wide_sums`] in AVX-512 registers, eight lanes each (three a row).
    wide_sums_avx512, "avx512f,avx512dq", __m512d, 8,
    _mm512_setzero_pd, _mm512_set1_pd, _mm512_loadu_pd, _mm512_storeu_pd,
    _mm512_add_pd, _mm512_sub_pd, _mm512_mul_pd,
    // the eight weight bytes read as one unaligned i64
    |k: *const u8| _mm512_cvtepi64_pd(_mm512_cvtepu8_epi64(_mm_cvtsi64_si128(
        k.cast::<i64>().read_unaligned()
    )))
);

/// The [`WIDE`] lanes of [`wide_sums`] added in a fixed order.
#[inline(always)]
pub(super) fn fold_wide(w: [f64; WIDE]) -> f64 {
    let mut acc = [0.0f64; LANES];
    for (i, a) in acc.iter_mut().enumerate() {
        *a = (w[i] + w[LANES + i]) + w[2 * LANES + i];
    }
    lanes_total(acc)
}

/// Mean or population std of the values of `values` in the chip's rows, weighted by `keep`
/// (0 or 1: leaves values out); `None` if no value is left (or for median). Weighted: the
/// count and the sum in one pass, then the squared deviations from the mean. Unweighted std:
/// one pass over the values shifted by the chip's first value `s`, `var = E[(v-s)^2] -
/// E[v-s]^2` (the shift keeps the cancellation small: values within a chip are close).
/// Compiled for AVX2 too, chosen at run time (the same operations, so the same values).
#[multiversion::multiversion(targets("x86_64+avx2+fma"))]
pub(super) fn moments(
    values: &[f64],
    keep: Option<&[u8]>,
    rows: ChipRows,
    s: ChipStat,
) -> Option<f64> {
    if s == ChipStat::Median || rows.bw * rows.bh == 0 {
        return None;
    }
    match keep {
        Some(_) => {
            // the number kept is an exact integer (a sum of ones)
            let [n, sum] = chip_sums(values, keep, rows, [Term::One, Term::Value]);
            if n == 0.0 {
                return None;
            }
            let mean = sum / n;
            if s == ChipStat::Std {
                let [ss, _] = chip_sums(values, keep, rows, [Term::Dev(mean), Term::One]);
                return Some((ss / n).sqrt());
            }
            Some(mean)
        }
        None => {
            let n = (rows.bw * rows.bh) as f64;
            if s == ChipStat::Std {
                let shift = values[rows.base];
                let t = [Term::Shifted(shift), Term::Dev(shift)];
                let [s1, s2] = chip_sums(values, None, rows, t);
                let m = s1 / n;
                return Some((s2 / n - m * m).max(0.0).sqrt());
            }
            let [sum, _] = chip_sums(values, None, rows, [Term::Value, Term::One]);
            Some(sum / n)
        }
    }
}

/// Copies rectangle `r` of `plane` (row stride `stride`) into `out` (`r.area()`, row-major).
pub(super) fn copy_rect(plane: &[f64], stride: usize, r: Rect, out: &mut [f64]) {
    let w = r.width();
    for (j, orow) in out.chunks_mut(w.max(1)).take(r.height()).enumerate() {
        let s = (r.y0 + j) * stride + r.x0;
        orow.copy_from_slice(&plane[s..s + w]);
    }
}

/// Mean, population std or median of `v` (non-empty); reorders `v` for the median.
pub(super) fn stat(v: &mut [f64], s: ChipStat) -> f64 {
    let n = v.len() as f64;
    match s {
        ChipStat::Mean => v.iter().sum::<f64>() / n,
        ChipStat::Std => {
            let m = v.iter().sum::<f64>() / n;
            (v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / n).sqrt()
        }
        ChipStat::Median => {
            let len = v.len();
            let k = len / 2;
            let (lo, mid, _) = v.select_nth_unstable_by(k, f64::total_cmp);
            let mid = *mid;
            if len % 2 == 1 {
                mid
            } else {
                let below = lo.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                0.5 * (below + mid)
            }
        }
    }
}
