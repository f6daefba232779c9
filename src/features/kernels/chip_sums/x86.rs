//! [`super::wide_sums`] in AVX2 and AVX-512 registers.

use super::{ChipRows, Term, WIDE};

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
        pub(crate) unsafe fn $name(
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
