//! L* of a row of pixels from the Lab table's Y row: the dispatch to the fastest path this CPU
//! has ([`l_row`]); the paths give the same values.

mod portable;
#[cfg(target_arch = "x86_64")]
mod x86;

use portable::l_row_portable;

pub(crate) const EPSILON: f32 = (6.0 / 29.0) * (6.0 / 29.0) * (6.0 / 29.0);
pub(crate) const KAPPA: f32 = 841.0 / 108.0;
pub(crate) const DELTA: f32 = 4.0 / 29.0;

/// Cube root for `t` in `(EPSILON, ~1.1]`, without a division and all in f32: the inverse
/// cube root `r = t^(-1/3)` from a bit-trick start (within about 4 %), one Newton step
/// `r (4 - t r^3) / 3` (to about 2e-3), and one second-order step `r (1 + e/3 + 2e^2/9)`,
/// `e = 1 - t r^3` (to about 1e-8 before rounding); then `t r^2`. Relative error below 4e-7
/// (a few f32 ulps; L* to within 5e-5), checked against `f64::cbrt` over the whole range in
/// the tests. (The previous start, two Newton steps in f32 and one in f64, was within 6e-8 and
/// cost more.)
#[inline]
pub(crate) fn fast_cbrt(t: f32) -> f32 {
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

/// CIE's `f` of the L*a*b* formulas: the cube root above [`EPSILON`], the line below.
#[inline]
pub(crate) fn lab_f(t: f32) -> f32 {
    if t > EPSILON {
        fast_cbrt(t)
    } else {
        KAPPA * t + DELTA
    }
}

#[cfg(target_arch = "x86_64")]
use x86::{l_row_avx2, l_row_avx512};

/// The ways [`l_row`] can run, the fastest first; they give the same values.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum LRowPath {
    /// [`l_row_avx512`]: AVX-512 F, BW and VBMI (and AVX2)
    Avx512,
    /// [`l_row_avx2`]
    Avx2,
    /// [`l_row_portable`]
    Portable,
}

impl LRowPath {
    /// Whether this CPU can take the path.
    pub(crate) fn available(self) -> bool {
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
    pub(crate) fn run(self, t: &[[f32; 256]; 3], rgb: &[u8], out: &mut [f64]) {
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
pub(crate) fn l_row(t: &[[f32; 256]; 3], rgb: &[u8], out: &mut [f64]) {
    let path = [LRowPath::Avx512, LRowPath::Avx2]
        .into_iter()
        .find(|p| p.available())
        .unwrap_or(LRowPath::Portable);
    path.run(t, rgb, out)
}
