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
/// last). The pairs of terms the means ask for have loops of their own, with the terms
/// decided once rather than per value.
pub(crate) fn wide_sums(
    values: &[f64],
    keep: Option<&[u8]>,
    rows: ChipRows,
    t: [Term; 2],
) -> [[f64; WIDE]; 2] {
    match t {
        [Term::One, Term::Value] => count_and_sum(values, keep, rows),
        [Term::Value, Term::One] => sum_and_count(values, keep, rows),
        [Term::Dev(m), Term::One] => dev_and_count(values, keep, rows, m),
        [Term::Shifted(a), Term::Dev(b)] => shifted_and_dev(values, keep, rows, a, b),
        _ => lane_sums::<WIDE>(values, keep, rows, t),
    }
}

/// The lanes of [`lane_sums`] for rows of [`WIDE`] values and the terms `term` gives: the same
/// operations in the same order (a weight of 1 multiplies nothing: `x · 1 = x`), so the same
/// bits.
#[inline(always)]
fn wide_rows(
    values: &[f64],
    keep: Option<&[u8]>,
    rows: ChipRows,
    term: impl Fn(f64) -> [f64; 2],
) -> [[f64; WIDE]; 2] {
    let [mut a0, mut a1] = [[0.0f64; WIDE]; 2];
    for rr in rows.ranges() {
        let v = &values[rr.start..rr.start + WIDE];
        match keep {
            Some(k) => {
                let k = &k[rr.start..rr.start + WIDE];
                for (((s0, s1), &x), &kk) in a0.iter_mut().zip(a1.iter_mut()).zip(v).zip(k) {
                    let [t0, t1] = term(x);
                    let kk = f64::from(kk);
                    *s0 += t0 * kk;
                    *s1 += t1 * kk;
                }
            }
            None => {
                for ((s0, s1), &x) in a0.iter_mut().zip(a1.iter_mut()).zip(v) {
                    let [t0, t1] = term(x);
                    *s0 += t0;
                    *s1 += t1;
                }
            }
        }
    }
    [a0, a1]
}

crate::features::kernels::vectorised! {
    /// [`wide_sums`] of `[Term::One, Term::Value]` (compiled for AVX2 and AVX-512 too).
    fn count_and_sum(values: &[f64], keep: Option<&[u8]>, rows: ChipRows) -> [[f64; WIDE]; 2] {
        wide_rows(values, keep, rows, |x| [1.0, x])
    }
}

crate::features::kernels::vectorised! {
    /// [`wide_sums`] of `[Term::Value, Term::One]` (compiled for AVX2 and AVX-512 too).
    fn sum_and_count(values: &[f64], keep: Option<&[u8]>, rows: ChipRows) -> [[f64; WIDE]; 2] {
        wide_rows(values, keep, rows, |x| [x, 1.0])
    }
}

crate::features::kernels::vectorised! {
    /// [`wide_sums`] of `[Term::Dev(m), Term::One]` (compiled for AVX2 and AVX-512 too).
    fn dev_and_count(values: &[f64], keep: Option<&[u8]>, rows: ChipRows, m: f64) -> [[f64; WIDE]; 2] {
        wide_rows(values, keep, rows, |x| [Term::Dev(m).of(x), 1.0])
    }
}

crate::features::kernels::vectorised! {
    /// [`wide_sums`] of `[Term::Shifted(a), Term::Dev(b)]` (compiled for AVX2 and AVX-512 too).
    fn shifted_and_dev(values: &[f64], keep: Option<&[u8]>, rows: ChipRows, a: f64, b: f64) -> [[f64; WIDE]; 2] {
        wide_rows(values, keep, rows, |x| [Term::Shifted(a).of(x), Term::Dev(b).of(x)])
    }
}
