//! sRGB (8-bit) to CIE L*a*b* (D65) conversion with lookup tables.
//!
//! Reference followed: the `palette` crate 0.7 (`Srgb<u8>` -> `Lab<D65, f64>`). The sRGB
//! decoding table is palette's own `into_linear`, and the linear-RGB -> XYZ matrix is read
//! from palette (its matrix is derived from the sRGB primaries, so white maps exactly onto
//! palette's D65 white). `skimage.color.rgb2lab` uses a rounded matrix and differs from this
//! by up to about 5e-3 in a* and b* (see DEPENDENCIES.md). The Lab step is the CIE formula:
//! `f(t) = t^(1/3)` if `t > (6/29)^3`, else `t * 841/108 + 4/29`;
//! `L = 116 f(Y/Yn) - 16`, `a = 500 (f(X/Xn) - f(Y/Yn))`, `b = 200 (f(Y/Yn) - f(Z/Zn))`.

// One of the four files where the vector kernels live: the crate denies `unsafe` elsewhere.
#![allow(unsafe_code)]

use palette::{white_point::WhitePoint, FromColor, LinSrgb, Srgb, Xyz};

/// Precomputed tables: `tab[row][channel][value]` = (row of the XYZ matrix / white) times the
/// linear value of `value` in that channel, so `X/Xn = tab[0][0][r] + tab[0][1][g] + tab[0][2][b]`.
#[derive(Clone, Debug)]
pub struct LabLut {
    tab: Box<[[[f32; 256]; 3]; 3]>,
}

const EPSILON: f32 = (6.0 / 29.0) * (6.0 / 29.0) * (6.0 / 29.0);
const KAPPA: f32 = 841.0 / 108.0;
const DELTA: f32 = 4.0 / 29.0;

/// Cube root for `t` in `(EPSILON, ~1.1]`, without a division and all in f32: the inverse
/// cube root `r = t^(-1/3)` from a bit-trick start (within about 4 %), one Newton step
/// `r (4 - t r^3) / 3` (to about 2e-3), and one second-order step `r (1 + e/3 + 2e^2/9)`,
/// `e = 1 - t r^3` (to about 1e-8 before rounding); then `t r^2`. Relative error below 4e-7
/// (a few f32 ulps; L* to within 5e-5), checked against `f64::cbrt` over the whole range in
/// the tests. (The previous start, two Newton steps in f32 and one in f64, was within 6e-8 and
/// cost more.)
#[inline]
fn fast_cbrt(t: f32) -> f32 {
    // the bits' third through f32 (exact enough for a start): vector conversions exist for
    // i32 <-> f32, not for an integer division
    let third = (t.to_bits() as i32) as f32 * (1.0 / 3.0);
    // SAFETY: `third` is an i32 divided by 3, so it is finite and within i32 range whatever
    // `t` is (the unchecked cast skips the saturation checks, which lets this vectorise)
    let third = unsafe { third.to_int_unchecked::<i32>() };
    let mut r = f32::from_bits(0x54a2_1d2a_u32.wrapping_sub(third as u32));
    r = r * (4.0 - t * (r * r * r)) * (1.0 / 3.0);
    let e = 1.0 - t * (r * r * r);
    r = r + r * (e * ((1.0 / 3.0) + e * (2.0 / 9.0)));
    t * (r * r)
}

#[inline]
fn lab_f(t: f32) -> f32 {
    if t > EPSILON {
        fast_cbrt(t)
    } else {
        KAPPA * t + DELTA
    }
}

impl Default for LabLut {
    fn default() -> Self {
        Self::new()
    }
}

impl LabLut {
    /// Builds the tables from palette.
    pub fn new() -> Self {
        let white =
            palette::white_point::D65::get_xyz().with_white_point::<palette::white_point::D65>();
        let white: Xyz<palette::white_point::D65, f64> = white;
        let wn = [white.x, white.y, white.z];
        // Column c of the matrix = XYZ of the linear primary c.
        let mut m = [[0.0f64; 3]; 3];
        for (c, prim) in [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
            .iter()
            .enumerate()
        {
            let xyz: Xyz<palette::white_point::D65, f64> =
                Xyz::from_color(LinSrgb::new(prim[0], prim[1], prim[2]));
            m[0][c] = xyz.x;
            m[1][c] = xyz.y;
            m[2][c] = xyz.z;
        }
        let mut lin = [0.0f64; 256];
        for (v, l) in lin.iter_mut().enumerate() {
            *l = Srgb::new(v as u8, 0, 0)
                .into_format::<f64>()
                .into_linear::<f64>()
                .red;
        }
        let mut tab = Box::new([[[0.0f32; 256]; 3]; 3]);
        for row in 0..3 {
            for c in 0..3 {
                for v in 0..256 {
                    tab[row][c][v] = (m[row][c] * lin[v] / wn[row]) as f32;
                }
            }
        }
        LabLut { tab }
    }

    /// L* (0..100) of one sRGB pixel.
    #[inline]
    pub fn l(&self, p: [u8; 3]) -> f32 {
        let t = &self.tab[1];
        let y = t[0][p[0] as usize] + t[1][p[1] as usize] + t[2][p[2] as usize];
        116.0 * lab_f(y) - 16.0
    }

    /// L\*, a\* and b\* of a row of packed RGB pixels (`rgb.len() == 3 * l.len()`, and `a`,
    /// `b` as long as `l`), as f64: the same values as [`LabLut::lab`], in portable blocks of
    /// eight pixels (the table reads one by one, the cube roots and the rest in straight-line
    /// code the compiler vectorises).
    pub fn lab_row(&self, rgb: &[u8], l: &mut [f64], a: &mut [f64], b: &mut [f64]) {
        let n = l.len().min(a.len()).min(b.len()).min(rgb.len() / 3);
        let full = n / 8 * 8;
        lab_blocks(&self.tab, &rgb[..3 * full], l, a, b);
        for i in full..n {
            let [lv, av, bv] = self.lab([rgb[3 * i], rgb[3 * i + 1], rgb[3 * i + 2]]);
            l[i] = lv as f64;
            a[i] = av as f64;
            b[i] = bv as f64;
        }
    }

    /// L* of a row of packed RGB pixels (`rgb.len() == 3 * out.len()`), as f64; the same
    /// values as [`LabLut::l`], sixteen or eight pixels at a time on CPUs with AVX-512 or
    /// AVX2 (chosen at run time), else in portable blocks of eight.
    pub fn l_row(&self, rgb: &[u8], out: &mut [f64]) {
        l_row(&self.tab[1], rgb, out);
    }

    /// `[L*, a*, b*]` of one sRGB pixel.
    #[inline]
    pub fn lab(&self, p: [u8; 3]) -> [f32; 3] {
        let (r, g, b) = (p[0] as usize, p[1] as usize, p[2] as usize);
        let t = &self.tab;
        let fx = lab_f(t[0][0][r] + t[0][1][g] + t[0][2][b]);
        let fy = lab_f(t[1][0][r] + t[1][1][g] + t[1][2][b]);
        let fz = lab_f(t[2][0][r] + t[2][1][g] + t[2][2][b]);
        [116.0 * fy - 16.0, 500.0 * (fx - fy), 200.0 * (fy - fz)]
    }
}

/// [`LabLut::lab_row`] over whole blocks of eight pixels (`rgb.len()` a multiple of 24):
/// the table reads one by one, then the cube roots and the rest of the formula on the
/// block, which the compiler vectorises (compiled for AVX2 too, chosen at run time; the same
/// IEEE operations, so the same values).
#[multiversion::multiversion(targets("x86_64+avx2+fma"))]
fn lab_blocks(t: &[[[f32; 256]; 3]; 3], rgb: &[u8], l: &mut [f64], a: &mut [f64], b: &mut [f64]) {
    for (i, p8) in rgb.chunks_exact(24).enumerate() {
        let mut v = [[0.0f32; 8]; 3];
        for (k, p) in p8.chunks_exact(3).enumerate() {
            let (r, g, bl) = (p[0] as usize, p[1] as usize, p[2] as usize);
            for (row, vr) in v.iter_mut().enumerate() {
                vr[k] = t[row][0][r] + t[row][1][g] + t[row][2][bl];
            }
        }
        let mut f = [[0.0f32; 8]; 3];
        for (fr, vr) in f.iter_mut().zip(&v) {
            for (fk, &vk) in fr.iter_mut().zip(vr) {
                let c = fast_cbrt(vk.max(EPSILON));
                let lin = KAPPA * vk + DELTA;
                *fk = if vk > EPSILON { c } else { lin };
            }
        }
        let o = 8 * i;
        let (lo, ao, bo) = (&mut l[o..o + 8], &mut a[o..o + 8], &mut b[o..o + 8]);
        for k in 0..8 {
            lo[k] = (116.0 * f[1][k] - 16.0) as f64;
            ao[k] = (500.0 * (f[0][k] - f[1][k])) as f64;
            bo[k] = (200.0 * (f[1][k] - f[2][k])) as f64;
        }
    }
}

/// The ways [`l_row`] can run, the fastest first; they give the same values.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum LRowPath {
    /// [`l_row_avx512`]: AVX-512 F, BW and VBMI (and AVX2)
    Avx512,
    /// [`l_row_avx2`]
    Avx2,
    /// [`l_row_portable`]
    Portable,
}

impl LRowPath {
    /// Whether this CPU can take the path.
    fn available(self) -> bool {
        #[cfg(target_arch = "x86_64")]
        {
            use crate::features::simd::has;
            match self {
                LRowPath::Avx512 => {
                    // AVX2 too: the row's last pixels take the AVX2 path
                    has!("avx512f") && has!("avx512bw") && has!("avx512vbmi") && has!("avx2")
                }
                LRowPath::Avx2 => has!("avx2"),
                LRowPath::Portable => true,
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            self == LRowPath::Portable
        }
    }

    /// [`l_row`] on this path; the portable one where the CPU lacks the path's features.
    fn run(self, t: &[[f32; 256]; 3], rgb: &[u8], out: &mut [f64]) {
        #[cfg(target_arch = "x86_64")]
        if self.available() {
            match self {
                // SAFETY: the CPU has the path's features (`available`)
                LRowPath::Avx512 => return unsafe { l_row_avx512(t, rgb, out) },
                // SAFETY: as above
                LRowPath::Avx2 => return unsafe { l_row_avx2(t, rgb, out) },
                LRowPath::Portable => {}
            }
        }
        l_row_portable(t, rgb, out)
    }
}

/// [`LabLut::l_row`] over the Y row `t` of the table, on the fastest path this CPU has.
fn l_row(t: &[[f32; 256]; 3], rgb: &[u8], out: &mut [f64]) {
    let path = [LRowPath::Avx512, LRowPath::Avx2]
        .into_iter()
        .find(|p| p.available())
        .unwrap_or(LRowPath::Portable);
    path.run(t, rgb, out)
}

/// [`l_row`] without vector intrinsics, in blocks of 8 with the cube root taken branch-free
/// (so the compiler can vectorise it).
fn l_row_portable(t: &[[f32; 256]; 3], rgb: &[u8], out: &mut [f64]) {
    let (t0, t1, t2) = (&t[0], &t[1], &t[2]);
    let mut px = rgb.chunks_exact(24);
    let mut blocks = out.chunks_exact_mut(8);
    for (p8, o8) in (&mut px).zip(&mut blocks) {
        let mut y = [0.0f32; 8];
        for (yk, p) in y.iter_mut().zip(p8.chunks_exact(3)) {
            *yk = t0[p[0] as usize] + t1[p[1] as usize] + t2[p[2] as usize];
        }
        let mut f = [0.0f32; 8];
        for (fk, &yk) in f.iter_mut().zip(&y) {
            let c = fast_cbrt(yk.max(EPSILON));
            let lin = KAPPA * yk + DELTA;
            *fk = if yk > EPSILON { c } else { lin };
        }
        for (o, &fk) in o8.iter_mut().zip(&f) {
            *o = (116.0 * fk - 16.0) as f64;
        }
    }
    for (o, p) in blocks
        .into_remainder()
        .iter_mut()
        .zip(px.remainder().chunks_exact(3))
    {
        let y = t0[p[0] as usize] + t1[p[1] as usize] + t2[p[2] as usize];
        *o = (116.0 * lab_f(y) - 16.0) as f64;
    }
}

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
unsafe fn l_row_avx2(t: &[[f32; 256]; 3], rgb: &[u8], out: &mut [f64]) {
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
unsafe fn l_row_avx512(t: &[[f32; 256]; 3], rgb: &[u8], out: &mut [f64]) {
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

#[cfg(test)]
mod tests {
    use super::*;
    use palette::{white_point::D65, Lab};
    use rand::{Rng, SeedableRng};

    #[test]
    fn matches_published_cie_values() {
        let lut = LabLut::new();
        // (sRGB, L*, a*, b*) from the CIE formulas with D65 (e.g. Lindbloom / easyrgb tables).
        let table: [([u8; 3], [f32; 3]); 7] = [
            ([255, 255, 255], [100.0, 0.0, 0.0]),
            ([0, 0, 0], [0.0, 0.0, 0.0]),
            ([255, 0, 0], [53.24, 80.09, 67.20]),
            ([0, 255, 0], [87.73, -86.18, 83.18]),
            ([0, 0, 255], [32.30, 79.19, -107.86]),
            ([119, 119, 119], [50.03, 0.0, 0.0]),
            ([255, 255, 0], [97.14, -21.55, 94.48]),
        ];
        for (rgb, want) in table {
            let got = lut.lab(rgb);
            for k in 0..3 {
                assert!(
                    (got[k] - want[k]).abs() < 0.05,
                    "{rgb:?}: got {got:?} want {want:?}"
                );
            }
            assert!((lut.l(rgb) - got[0]).abs() < 1e-6);
        }
    }

    #[test]
    fn l_row_equals_l() {
        let lut = LabLut::new();
        let mut rng = rand_xoshiro::Xoshiro256Plus::seed_from_u64(4);
        for n in [0usize, 1, 7, 8, 9, 61] {
            let mut rgb: Vec<u8> = (0..3 * n).map(|_| rng.gen()).collect();
            if n > 1 {
                rgb[..3].copy_from_slice(&[0, 0, 0]); // the linear branch
                rgb[3..6].copy_from_slice(&[3, 2, 1]);
            }
            let mut out = vec![-1.0; n];
            lut.l_row(&rgb, &mut out);
            for (o, p) in out.iter().zip(rgb.chunks_exact(3)) {
                assert_eq!(*o, lut.l([p[0], p[1], p[2]]) as f64, "{p:?}");
            }
        }
    }

    #[test]
    fn fast_cbrt_is_accurate() {
        // every f32 from EPSILON to 1.2 in steps of 97 ulps (about 100,000 values)
        let (mut bits, mut worst) = (EPSILON.to_bits(), 0.0f64);
        while f32::from_bits(bits) < 1.2 {
            let t = f32::from_bits(bits);
            let got = fast_cbrt(t) as f64;
            let want = (t as f64).cbrt();
            worst = worst.max(((got - want) / want).abs());
            bits += 97;
        }
        eprintln!("fast_cbrt: worst relative error {worst:.2e}");
        assert!(worst < 5.0e-7, "worst relative error {worst:e}");
    }

    #[test]
    fn l_row_is_the_same_on_every_path() {
        // each path this CPU has against the scalar definition, bit for bit, over every value
        // of each channel and random pixels, at lengths that leave every block remainder
        let lut = LabLut::new();
        let mut rng = rand_xoshiro::Xoshiro256Plus::seed_from_u64(9);
        let mut rgb: Vec<u8> = (0..=255u8)
            .flat_map(|v| [v, v, v, v, 0, 0, 0, v, 0, 0, 0, v])
            .collect();
        rgb.extend((0..3 * 1001).map(|_| rng.gen::<u8>()));
        let paths = [LRowPath::Avx512, LRowPath::Avx2, LRowPath::Portable];
        for path in paths.into_iter().filter(|p| p.available()) {
            for n in [rgb.len() / 3, 1024 + 15, 16, 9, 1, 0] {
                let rgb = &rgb[..3 * n];
                let mut out = vec![-1.0; n];
                path.run(&lut.tab[1], rgb, &mut out);
                for (o, p) in out.iter().zip(rgb.chunks_exact(3)) {
                    assert_eq!(
                        o.to_bits(),
                        (lut.l([p[0], p[1], p[2]]) as f64).to_bits(),
                        "{path:?}, {n} pixels: {p:?}"
                    );
                }
            }
        }
    }

    #[test]
    fn matches_palette_on_random_colours() {
        let lut = LabLut::new();
        let mut rng = rand_xoshiro::Xoshiro256Plus::seed_from_u64(3);
        for _ in 0..5000 {
            let p: [u8; 3] = [rng.gen(), rng.gen(), rng.gen()];
            let want: Lab<D65, f64> =
                Lab::from_color(Srgb::new(p[0], p[1], p[2]).into_format::<f64>());
            let got = lut.lab(p);
            assert!((got[0] as f64 - want.l).abs() < 2e-3, "{p:?}");
            assert!((got[1] as f64 - want.a).abs() < 2e-3, "{p:?}");
            assert!((got[2] as f64 - want.b).abs() < 2e-3, "{p:?}");
        }
    }

    #[test]
    fn lab_row_equals_lab_pixel_by_pixel() {
        let lut = LabLut::new();
        // every 8-bit level of each channel, in a row whose length is not a multiple of 8
        let n = 256 * 3 + 5;
        let mut rgb = Vec::with_capacity(3 * n);
        for i in 0..n {
            let v = (i % 256) as u8;
            rgb.extend_from_slice(&[v, v.wrapping_mul(7), 255 - v]);
        }
        let (mut l, mut a, mut b) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        lut.lab_row(&rgb, &mut l, &mut a, &mut b);
        for i in 0..n {
            let want = lut.lab([rgb[3 * i], rgb[3 * i + 1], rgb[3 * i + 2]]);
            assert_eq!([l[i], a[i], b[i]], want.map(f64::from), "pixel {i}");
        }
    }
}
