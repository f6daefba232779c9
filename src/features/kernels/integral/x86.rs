//! [`super::integral_row`] in AVX-512 registers.
//!
//! Measured ratio: not on the developers' machine (AVX2, no AVX-512), which runs the portable
//! rows (6 % of a portable frame's features); kept from the AVX-512 machine's figures, where
//! `native` ran a frame 1.4–1.5× faster than `avx2` (this kernel and the entropy's together).

use super::SCAN;

/// [`super::integral_row`] in AVX-512 registers, a block of [`SCAN`] values in each.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
pub(super) unsafe fn integral_row_avx512(
    (above1, above2): (&[f64], &[f64]),
    (below1, below2): (&mut [f64], &mut [f64]),
    row: &[f64],
    c: f64,
) {
    use std::arch::x86_64::*;
    let w = row.len();
    assert!(above1.len() > w && above2.len() > w && below1.len() > w && below2.len() > w);
    let zero = _mm512_setzero_pd();
    let cv = _mm512_set1_pd(c);
    // each lane plus the lane 1, 2 and 4 before it (zero before lane 0)
    let scan = |d: __m512d| {
        let d = _mm512_add_pd(
            d,
            _mm512_castsi512_pd(_mm512_alignr_epi64::<7>(
                _mm512_castpd_si512(d),
                _mm512_castpd_si512(zero),
            )),
        );
        let d = _mm512_add_pd(
            d,
            _mm512_castsi512_pd(_mm512_alignr_epi64::<6>(
                _mm512_castpd_si512(d),
                _mm512_castpd_si512(zero),
            )),
        );
        _mm512_add_pd(
            d,
            _mm512_castsi512_pd(_mm512_alignr_epi64::<4>(
                _mm512_castpd_si512(d),
                _mm512_castpd_si512(zero),
            )),
        )
    };
    let last = _mm512_set1_epi64(SCAN as i64 - 1);
    let (mut carry1, mut carry2) = (zero, zero);
    for x0 in (0..w).step_by(SCAN) {
        let n = (w - x0).min(SCAN);
        let m: __mmask8 = if n == SCAN { 0xff } else { (1u8 << n) - 1 };
        // SAFETY: the mask reads and writes only the block's `n` values, all in bounds
        // (asserted above: the integral rows hold `w + 1`)
        unsafe {
            let v = _mm512_maskz_loadu_pd(m, row.as_ptr().add(x0));
            let d1 = _mm512_maskz_sub_pd(m, v, cv);
            let d2 = _mm512_mul_pd(d1, d1);
            let s1 = _mm512_add_pd(scan(d1), carry1);
            let s2 = _mm512_add_pd(scan(d2), carry2);
            carry1 = _mm512_permutexvar_pd(last, s1);
            carry2 = _mm512_permutexvar_pd(last, s2);
            let a1 = _mm512_maskz_loadu_pd(m, above1.as_ptr().add(x0 + 1));
            let a2 = _mm512_maskz_loadu_pd(m, above2.as_ptr().add(x0 + 1));
            _mm512_mask_storeu_pd(below1.as_mut_ptr().add(x0 + 1), m, _mm512_add_pd(s1, a1));
            _mm512_mask_storeu_pd(below2.as_mut_ptr().add(x0 + 1), m, _mm512_add_pd(s2, a2));
        }
    }
}
