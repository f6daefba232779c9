//! One row of the integral images of a plane and of its squares, on the fastest path this CPU
//! has; every path adds in the same fixed order, so they give the same bits.

mod portable;
#[cfg(test)]
pub(crate) use portable::integral_row_portable;
#[cfg(target_arch = "x86_64")]
mod x86;

/// Values summed a block at a time along an integral row.
pub(crate) const SCAN: usize = 8;

/// Integral row `y + 1` (`below1`, `below2`: `w + 1` entries, the first a zero) of the
/// plane row `row` (`w` values, centred by `c`) from integral row `y` (`above1`, `above2`):
/// entry `x + 1` is the sum of `row[..=x] - c` (and of its squares) plus the entry above.
///
/// The row sums are taken in blocks of [`SCAN`] values, each block's sums in three steps
/// (every value plus the one 1, then 2, then 4 before it) and then the running sum of the
/// blocks before it: a fixed order of additions, so every path gives the same bits. The
/// AVX-512 path runs a block in one register (the additions of one value after another
/// waited on each other); this one the same operations, lane by lane.
pub(crate) fn integral_row(
    (above1, above2): (&[f64], &[f64]),
    (below1, below2): (&mut [f64], &mut [f64]),
    row: &[f64],
    c: f64,
) {
    #[cfg(target_arch = "x86_64")]
    if crate::features::simd::has!("avx512f") {
        // SAFETY: the CPU has AVX-512 F (detected just above)
        return unsafe { x86::integral_row_avx512((above1, above2), (below1, below2), row, c) };
    }
    portable::integral_row_portable((above1, above2), (below1, below2), row, c)
}
