//! The chip sums in plain Rust, lane by lane.

use super::{ChipRows, Term, WIDE};

/// `sum_i k_i t(v_i)` over the rows into `L` lane sums per term (value `i` of a row into lane
/// `i % L`).
#[inline(always)]
pub(crate) fn lane_sums<const L: usize>(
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
pub(crate) fn wide_sums(
    values: &[f64],
    keep: Option<&[u8]>,
    rows: ChipRows,
    t: [Term; 2],
) -> [[f64; WIDE]; 2] {
    lane_sums::<WIDE>(values, keep, rows, t)
}
