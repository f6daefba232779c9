//! Sums over a chip's rows of a plane (counts, values, deviations), weighted by a keep mask:
//! lane-wise in a fixed order, so every path gives the same bits. Plain loops only: compiled
//! for AVX2 they ran as fast as the hand-written AVX2 kernel they replaced (9.73 against
//! 9.73–9.87 ms for the default features of a 640×480 ground band, interleaved).

mod portable;

use crate::features::filters::lanes_total;
pub(crate) use portable::{lane_sums, wide_sums};

/// Where a chip's values lie in a plane: `bh` rows of `bw` values, the first at `base`, rows
/// `stride` apart.
#[derive(Clone, Copy, Debug)]
pub(crate) struct ChipRows {
    pub(crate) base: usize,
    pub(crate) stride: usize,
    pub(crate) bw: usize,
    pub(crate) bh: usize,
}

impl ChipRows {
    /// The index ranges of the rows.
    pub(crate) fn ranges(self) -> impl Iterator<Item = std::ops::Range<usize>> + Clone {
        let ChipRows {
            base,
            stride,
            bw,
            bh,
        } = self;
        (0..bh).map(move |y| base + y * stride..base + y * stride + bw)
    }
}

/// Accumulator lanes of [`moments`]: independent sums, so the additions vectorise and do not
/// wait on each other.
pub(crate) const LANES: usize = 8;

/// The chip width with its own loop: the default chip size.
pub(crate) const WIDE: usize = 24;

/// What a chip sum adds for each value `v`: 1 (counting), `v`, `v - s`, or `(v - m)^2`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum Term {
    One,
    Value,
    Shifted(f64),
    Dev(f64),
}

impl Term {
    #[inline(always)]
    pub(crate) fn of(self, v: f64) -> f64 {
        match self {
            Term::One => 1.0,
            Term::Value => v,
            Term::Shifted(s) => v - s,
            Term::Dev(m) => (v - m) * (v - m),
        }
    }
}

/// `sum_i k_i t(v_i)` over the chip's rows for the two terms `t`, `k_i` the `keep` weights (1
/// when there are none), each added in a fixed order; one pass over the values. Chips of the
/// default width ([`WIDE`]) take their own loop.
#[inline(always)]
pub(crate) fn chip_sums(
    values: &[f64],
    keep: Option<&[u8]>,
    rows: ChipRows,
    t: [Term; 2],
) -> [f64; 2] {
    if rows.bw != WIDE {
        return lane_sums::<LANES>(values, keep, rows, t).map(lanes_total);
    }
    wide_sums(values, keep, rows, t).map(fold_wide)
}

/// The [`WIDE`] lanes of [`wide_sums`] added in a fixed order.
#[inline(always)]
pub(crate) fn fold_wide(w: [f64; WIDE]) -> f64 {
    let mut acc = [0.0f64; LANES];
    for (i, a) in acc.iter_mut().enumerate() {
        *a = (w[i] + w[LANES + i]) + w[2 * LANES + i];
    }
    lanes_total(acc)
}
