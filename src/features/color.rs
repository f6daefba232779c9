//! sRGB (8-bit) to CIE L*a*b* (D65) conversion with lookup tables.
//!
//! Reference followed: the `palette` crate 0.7 (`Srgb<u8>` -> `Lab<D65, f64>`). The sRGB
//! decoding table is palette's own `into_linear`, and the linear-RGB -> XYZ matrix is read
//! from palette (its matrix is derived from the sRGB primaries, so white maps exactly onto
//! palette's D65 white). `skimage.color.rgb2lab` uses a rounded matrix and differs from this
//! by up to about 5e-3 in a* and b* (see DEPENDENCIES.md). The Lab step is the CIE formula:
//! `f(t) = t^(1/3)` if `t > (6/29)^3`, else `t * 841/108 + 4/29`;
//! `L = 116 f(Y/Yn) - 16`, `a = 500 (f(X/Xn) - f(Y/Yn))`, `b = 200 (f(Y/Yn) - f(Z/Zn))`.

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

/// Cube root for `t` in `(EPSILON, ~1.1]`, without a division: the inverse cube root
/// `r = t^(-1/3)` from a bit-trick start (within about 4 %) and Newton steps
/// `r (4 - t r^3) / 3`, two in f32 and one in f64, then `t r^2` rounded once to f32 (relative
/// error below 6e-8, checked against `f64::cbrt` in the tests).
#[inline]
fn fast_cbrt(t: f32) -> f32 {
    let mut r = f32::from_bits(0x54a2_1d2a - t.to_bits() / 3);
    r = r * (4.0 - t * (r * r * r)) * (1.0 / 3.0);
    r = r * (4.0 - t * (r * r * r)) * (1.0 / 3.0);
    let (rd, td) = (r as f64, t as f64);
    let rd = rd * (4.0 - td * (rd * rd * rd)) * (1.0 / 3.0);
    (td * (rd * rd)) as f32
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

    /// L* of a row of packed RGB pixels (`rgb.len() == 3 * out.len()`), as f64; the same
    /// values as [`LabLut::l`], in blocks of 8 with the cube root taken branch-free (so the
    /// compiler can vectorise it).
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

/// [`LabLut::l_row`] over the Y row `t` of the table (compiled for AVX2 too, chosen at run
/// time; the same operations, so the same values).
#[multiversion::multiversion(targets("x86_64+avx2+fma"))]
fn l_row(t: &[[f32; 256]; 3], rgb: &[u8], out: &mut [f64]) {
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
        let mut t = EPSILON as f64;
        while t < 1.2 {
            let got = fast_cbrt(t as f32) as f64;
            let want = (t as f32 as f64).cbrt();
            assert!(((got - want) / want).abs() < 6.0e-8, "{t}: {got} vs {want}");
            t *= 1.0001;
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
}
