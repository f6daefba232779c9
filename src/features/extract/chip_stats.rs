//! Statistics of each chip over a feature image (mean, std, median, with Canny-masked pixels
//! left out), from the chip sums of [`crate::features::kernels::chip_sums`].

use crate::features::filters::Rect;
pub(super) use crate::features::kernels::chip_sums::{chip_sums, ChipRows, Term};
use crate::features::ChipStat;

/// The statistic `s` of the values of `values` in the rows `rows`, leaving out those
/// whose `keep` weight is 0 (weights are 0 or 1); when every value is left out, of all of
/// them. `buf` is scratch.
pub(super) fn chip_stat(
    values: &[f64],
    keep: Option<&[u8]>,
    rows: ChipRows,
    s: ChipStat,
    buf: &mut Vec<f64>,
) -> f64 {
    if s != ChipStat::Median {
        // mean / std straight from the plane, no copy
        return moments(values, keep, rows, s)
            .or_else(|| moments(values, None, rows, s))
            .unwrap_or(0.0);
    }
    let rows = rows.ranges();
    buf.clear();
    for rr in rows.clone() {
        match keep {
            Some(k) => buf.extend(
                values[rr.clone()]
                    .iter()
                    .zip(&k[rr])
                    .filter(|(_, &k)| k != 0)
                    .map(|(v, _)| *v),
            ),
            None => buf.extend_from_slice(&values[rr]),
        }
    }
    if buf.is_empty() {
        for rr in rows {
            buf.extend_from_slice(&values[rr]);
        }
    }
    if buf.is_empty() {
        return 0.0;
    }
    stat(buf, s)
}

crate::features::kernels::vectorised! {
    /// Mean or population std of the values of `values` in the chip's rows, weighted by `keep`
    /// (0 or 1: leaves values out); `None` if no value is left (or for median). Weighted: the
    /// count and the sum in one pass, then the squared deviations from the mean. Unweighted std:
    /// one pass over the values shifted by the chip's first value `s`, `var = E[(v-s)^2] -
    /// E[v-s]^2` (the shift keeps the cancellation small: values within a chip are close).
    /// Compiled for AVX2 too, chosen by `TERRAMEM_SIMD` and the CPU (the same operations, so the same values).
    pub(super) fn moments(
        values: &[f64],
        keep: Option<&[u8]>,
        rows: ChipRows,
        s: ChipStat,
    ) -> Option<f64> {
        if s == ChipStat::Median || rows.bw * rows.bh == 0 {
            return None;
        }
        match keep {
            Some(_) => {
                // the number kept is an exact integer (a sum of ones)
                let [n, sum] = chip_sums(values, keep, rows, [Term::One, Term::Value]);
                if n == 0.0 {
                    return None;
                }
                let mean = sum / n;
                if s == ChipStat::Std {
                    let [ss, _] = chip_sums(values, keep, rows, [Term::Dev(mean), Term::One]);
                    return Some((ss / n).sqrt());
                }
                Some(mean)
            }
            None => {
                let n = (rows.bw * rows.bh) as f64;
                if s == ChipStat::Std {
                    let shift = values[rows.base];
                    let t = [Term::Shifted(shift), Term::Dev(shift)];
                    let [s1, s2] = chip_sums(values, None, rows, t);
                    let m = s1 / n;
                    return Some((s2 / n - m * m).max(0.0).sqrt());
                }
                let [sum, _] = chip_sums(values, None, rows, [Term::Value, Term::One]);
                Some(sum / n)
            }
        }
    }
}

/// Copies rectangle `r` of `plane` (row stride `stride`) into `out` (`r.area()`, row-major).
pub(super) fn copy_rect(plane: &[f64], stride: usize, r: Rect, out: &mut [f64]) {
    let w = r.width();
    for (j, orow) in out.chunks_mut(w.max(1)).take(r.height()).enumerate() {
        let s = (r.y0 + j) * stride + r.x0;
        orow.copy_from_slice(&plane[s..s + w]);
    }
}

/// Mean, population std or median of `v` (non-empty); reorders `v` for the median.
pub(super) fn stat(v: &mut [f64], s: ChipStat) -> f64 {
    let n = v.len() as f64;
    match s {
        ChipStat::Mean => v.iter().sum::<f64>() / n,
        ChipStat::Std => {
            let m = v.iter().sum::<f64>() / n;
            (v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / n).sqrt()
        }
        ChipStat::Median => {
            let len = v.len();
            let k = len / 2;
            let (lo, mid, _) = v.select_nth_unstable_by(k, f64::total_cmp);
            let mid = *mid;
            if len % 2 == 1 {
                mid
            } else {
                let below = lo.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                0.5 * (below + mid)
            }
        }
    }
}
