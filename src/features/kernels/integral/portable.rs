//! [`super::integral_row`] in plain Rust.

use super::SCAN;

/// [`super::integral_row`] without vector intrinsics.
pub(crate) fn integral_row_portable(
    (above1, above2): (&[f64], &[f64]),
    (below1, below2): (&mut [f64], &mut [f64]),
    row: &[f64],
    c: f64,
) {
    let w = row.len();
    let (mut carry1, mut carry2) = (0.0f64, 0.0f64);
    for x0 in (0..w).step_by(SCAN) {
        let n = (w - x0).min(SCAN);
        // values past the row's end are 0 (they add exactly nothing to the lanes before)
        let mut d1 = [0.0f64; SCAN];
        let mut d2 = [0.0f64; SCAN];
        for i in 0..n {
            let d = row[x0 + i] - c;
            d1[i] = d;
            d2[i] = d * d;
        }
        for d in [&mut d1, &mut d2] {
            for shift in [1, 2, 4] {
                let before = *d;
                for i in 0..SCAN {
                    d[i] += if i >= shift { before[i - shift] } else { 0.0 };
                }
            }
        }
        for i in 0..SCAN {
            d1[i] += carry1;
            d2[i] += carry2;
        }
        (carry1, carry2) = (d1[SCAN - 1], d2[SCAN - 1]);
        for i in 0..n {
            let x = x0 + i + 1;
            below1[x] = d1[i] + above1[x];
            below2[x] = d2[i] + above2[x];
        }
    }
}
