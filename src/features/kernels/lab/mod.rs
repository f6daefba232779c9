//! L* of a row of pixels from the Lab table's Y row ([`l_row`]), and the cube root the L*a*b*
//! formulas share. Plain loops only: compiled for AVX2 they run faster than the hand-written
//! AVX2 kernel they replaced (`L_mean` of a 640×480 ground band 0.58–0.63 ms against
//! 0.79 ms, interleaved).

mod portable;

pub(crate) use portable::l_row_portable as l_row;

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
