//! [`super::l_row`] in AVX2 and AVX-512 registers.

use super::{lab_f, DELTA, EPSILON, KAPPA};

/// L* of a register of Y values `$y` (type `$v`), through the intrinsics named: [`fast_cbrt`]
/// of `max(y, EPSILON)` and the rest of [`lab_f`], step by step, the same IEEE operations in
/// the same order as the scalar code (so the same values). `$select(y, eps, lin, c)` takes
/// `c` where `y > eps`, else `lin`. One body for the AVX2 and the AVX-512 rows.
#[cfg(target_arch = "x86_64")]
macro_rules! l_of_y {
    (
        $y:expr, $v:ty, $set:ident, $max:ident, $add:ident, $sub:ident, $mul:ident,
        $cvt_i2f:ident, $cast_f2i:ident, $cast_i2f:ident, $sub_i:ident, $set_i:ident,
        $cvtt:ident, $select:expr
    ) => {{
        let y = $y;
        let tv = $max(y, $set(EPSILON));
        let third = $mul($cvt_i2f($cast_f2i(tv)), $set(1.0 / 3.0));
        let mut r = $cast_i2f($sub_i($set_i(0x54a2_1d2a), $cvtt(third)));
        let cube = |r: $v| $mul($mul(r, r), r);
        r = $mul($mul(r, $sub($set(4.0), $mul(tv, cube(r)))), $set(1.0 / 3.0));
        let e = $sub($set(1.0), $mul(tv, cube(r)));
        let poly = $mul(e, $add($set(1.0 / 3.0), $mul(e, $set(2.0 / 9.0))));
        r = $add(r, $mul(r, poly));
        let c = $mul(tv, $mul(r, r));
        let lin = $add($mul($set(KAPPA), y), $set(DELTA));
        let f = $select(y, $set(EPSILON), lin, c);
        $sub($mul($set(116.0), f), $set(16.0))
    }};
}

/// [`l_row`] in AVX2 registers, eight pixels at a time: Y by gathers from the table rows `t`,
/// then [`fast_cbrt`] and the rest of [`lab_f`] written out, the same IEEE operations in the
/// same order, so the same values. (The compiler vectorised the portable loop four lanes
/// wide, with spills, and built the vector of Y from scalar lookups by a chain of inserts.)
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
pub(super) unsafe fn l_row_avx2(t: &[[f32; 256]; 3], rgb: &[u8], out: &mut [f64]) {
    use std::arch::x86_64::*;
    let n = out.len().min(rgb.len() / 3);
    let blocks = n / 8;
    for i in 0..blocks {
        let p = &rgb[24 * i..24 * i + 24];
        // SAFETY: bytes 0..16 and 8..24 of `p` are in bounds
        let (lo, hi) = unsafe {
            (
                _mm_loadu_si128(p.as_ptr().cast()),
                _mm_loadu_si128(p.as_ptr().add(8).cast()),
            )
        };
        // channel `c` of pixels 0..4 (bytes 3k + c of `lo`) and 4..8 (bytes 3k + c - 8 of
        // `hi`), each byte zero-extended into a 32-bit lane
        let idx = |c: i8| {
            let z = -1;
            let m_lo = _mm_setr_epi8(c, z, z, z, 3 + c, z, z, z, 6 + c, z, z, z, 9 + c, z, z, z);
            let m_hi = _mm_setr_epi8(
                4 + c,
                z,
                z,
                z,
                7 + c,
                z,
                z,
                z,
                10 + c,
                z,
                z,
                z,
                13 + c,
                z,
                z,
                z,
            );
            _mm256_set_m128i(_mm_shuffle_epi8(hi, m_hi), _mm_shuffle_epi8(lo, m_lo))
        };
        // SAFETY: every index is a byte, below the tables' 256 entries
        let gather =
            |tab: &[f32; 256], c: i8| unsafe { _mm256_i32gather_ps::<4>(tab.as_ptr(), idx(c)) };
        let y = _mm256_add_ps(
            _mm256_add_ps(gather(&t[0], 0), gather(&t[1], 1)),
            gather(&t[2], 2),
        );
        let l = l_of_y!(
            y,
            __m256,
            _mm256_set1_ps,
            _mm256_max_ps,
            _mm256_add_ps,
            _mm256_sub_ps,
            _mm256_mul_ps,
            _mm256_cvtepi32_ps,
            _mm256_castps_si256,
            _mm256_castsi256_ps,
            _mm256_sub_epi32,
            _mm256_set1_epi32,
            _mm256_cvttps_epi32,
            |y, eps, lin, c| _mm256_blendv_ps(lin, c, _mm256_cmp_ps::<_CMP_GT_OQ>(y, eps))
        );
        let o = &mut out[8 * i..8 * i + 8];
        // SAFETY: `o` holds eight values
        unsafe {
            _mm256_storeu_pd(o.as_mut_ptr(), _mm256_cvtps_pd(_mm256_castps256_ps128(l)));
            _mm256_storeu_pd(
                o.as_mut_ptr().add(4),
                _mm256_cvtps_pd(_mm256_extractf128_ps::<1>(l)),
            );
        }
    }
    for (o, p) in out[8 * blocks..n]
        .iter_mut()
        .zip(rgb[24 * blocks..].chunks_exact(3))
    {
        let y = t[0][p[0] as usize] + t[1][p[1] as usize] + t[2][p[2] as usize];
        *o = (116.0 * lab_f(y) - 16.0) as f64;
    }
}

/// [`l_row_avx2`] sixteen pixels at a time in AVX-512 registers: each channel's bytes put in
/// the low bytes of the 32-bit lanes by one byte permute (VBMI), the same gathers and the
/// same IEEE operations in the same order, so the same values.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw,avx512vbmi")]
pub(super) unsafe fn l_row_avx512(t: &[[f32; 256]; 3], rgb: &[u8], out: &mut [f64]) {
    use std::arch::x86_64::*;
    let n = out.len().min(rgb.len() / 3);
    let blocks = n / 16;
    // byte 4k of the result takes byte 3k + c of the 48 loaded; the others are zeroed
    let idx = |c: u8| {
        let mut b = [0u8; 64];
        for k in 0..16 {
            b[4 * k] = 3 * k as u8 + c;
        }
        // SAFETY: 64 bytes read from a 64-byte array
        unsafe { _mm512_loadu_si512(b.as_ptr().cast()) }
    };
    let (i0, i1, i2) = (idx(0), idx(1), idx(2));
    let low_bytes: __mmask64 = 0x1111_1111_1111_1111;
    for i in 0..blocks {
        let p = &rgb[48 * i..48 * i + 48];
        // SAFETY: the mask reads bytes 0..48 of `p` only
        let px = unsafe { _mm512_maskz_loadu_epi8((1u64 << 48) - 1, p.as_ptr().cast()) };
        // SAFETY: every index is a byte, below the tables' 256 entries
        let gather = |tab: &[f32; 256], ix: __m512i| unsafe {
            _mm512_i32gather_ps::<4>(
                _mm512_maskz_permutexvar_epi8(low_bytes, ix, px),
                tab.as_ptr(),
            )
        };
        let y = _mm512_add_ps(
            _mm512_add_ps(gather(&t[0], i0), gather(&t[1], i1)),
            gather(&t[2], i2),
        );
        let l = l_of_y!(
            y,
            __m512,
            _mm512_set1_ps,
            _mm512_max_ps,
            _mm512_add_ps,
            _mm512_sub_ps,
            _mm512_mul_ps,
            _mm512_cvtepi32_ps,
            _mm512_castps_si512,
            _mm512_castsi512_ps,
            _mm512_sub_epi32,
            _mm512_set1_epi32,
            _mm512_cvttps_epi32,
            |y, eps, lin, c| _mm512_mask_blend_ps(_mm512_cmp_ps_mask::<_CMP_GT_OQ>(y, eps), lin, c)
        );
        let o = &mut out[16 * i..16 * i + 16];
        // SAFETY: `o` holds sixteen values
        unsafe {
            _mm512_storeu_pd(o.as_mut_ptr(), _mm512_cvtps_pd(_mm512_castps512_ps256(l)));
            _mm512_storeu_pd(
                o.as_mut_ptr().add(8),
                _mm512_cvtps_pd(_mm256_castpd_ps(_mm512_extractf64x4_pd::<1>(
                    _mm512_castps_pd(l),
                ))),
            );
        }
    }
    // SAFETY: callers check `LRowPath::Avx512`, which asks for AVX2 too
    unsafe { l_row_avx2(t, &rgb[48 * blocks..], &mut out[16 * blocks..n]) }
}
