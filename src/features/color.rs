//! sRGB (8-bit) to CIE L*a*b* (D65) conversion with lookup tables.
//!
//! Reference followed: the `palette` crate 0.7 (`Srgb<u8>` -> `Lab<D65, f64>`). The sRGB
//! decoding table is palette's own `into_linear`, and the linear-RGB -> XYZ matrix is read
//! from palette (its matrix is derived from the sRGB primaries, so white maps exactly onto
//! palette's D65 white). `skimage.color.rgb2lab` uses a rounded matrix and differs from this
//! by up to about 5e-3 in a* and b* (see DEPENDENCIES.md). The Lab step is the CIE formula:
//! `f(t) = t^(1/3)` if `t > (6/29)^3`, else `t * 841/108 + 4/29`;
//! `L = 116 f(Y/Yn) - 16`, `a = 500 (f(X/Xn) - f(Y/Yn))`, `b = 200 (f(Y/Yn) - f(Z/Zn))`.

use crate::features::kernels::lab::{fast_cbrt, l_row, lab_f, DELTA, EPSILON, KAPPA};
use palette::{white_point::WhitePoint, FromColor, LinSrgb, Srgb, Xyz};

/// Precomputed tables: `tab[row][channel][value]` = (row of the XYZ matrix / white) times the
/// linear value of `value` in that channel, so `X/Xn = tab[0][0][r] + tab[0][1][g] + tab[0][2][b]`.
#[derive(Clone, Debug)]
pub struct LabLut {
    tab: Box<[[[f32; 256]; 3]; 3]>,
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
    /// values as [`LabLut::l`], in blocks of eight the compiler vectorises (compiled for AVX2
    /// and AVX-512 too, chosen by `TERRAMEM_SIMD` and the CPU).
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

crate::features::kernels::vectorised! {
    /// [`LabLut::lab_row`] over whole blocks of eight pixels (`rgb.len()` a multiple of 24):
    /// the table reads one by one, then the cube roots and the rest of the formula on the
    /// block, which the compiler vectorises (compiled for AVX2 too, chosen by `TERRAMEM_SIMD` and the CPU; the same
    /// IEEE operations, so the same values).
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
        {
            let path = crate::features::kernels::vector_path();
            for n in [rgb.len() / 3, 1024 + 15, 16, 9, 1, 0] {
                let rgb = &rgb[..3 * n];
                let mut out = vec![-1.0; n];
                crate::features::kernels::lab::l_row(&lut.tab[1], rgb, &mut out);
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
