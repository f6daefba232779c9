//! Local texture filters on a single-channel plane (row-major, `w x h`): local standard
//! deviation over `(2rx+1) x (2ry+1)` windows from f64 integral images, a window "any edge"
//! test from an integral of an edge mask, and local Shannon entropy with a sliding histogram.
//!
//! Border rule (all filters): the window is clipped to the plane and the statistic is taken
//! over the pixels inside it (so a corner pixel of a 5x5 filter uses a 3x3 window).
//! Output is written only for an output rectangle `Rect` (plane coordinates), row-major with
//! the rectangle's width as stride; the input plane may extend beyond it, and pixels outside
//! the rectangle but inside the plane are used by windows that reach them.

mod canny;
mod entropy;
use crate::features::kernels::integral::integral_row;
pub use crate::features::kernels::quantize::quantize;
pub use canny::{canny, CannyScratch};
pub use entropy::{
    local_entropy, local_entropy_band, local_entropy_portable, EntropyScratch, QuantPlane,
};
use rayon::prelude::*;

/// Half-open rectangle of pixels in plane coordinates: columns `x0..x1`, rows `y0..y1`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Rect {
    pub x0: usize,
    pub y0: usize,
    pub x1: usize,
    pub y1: usize,
}

impl Rect {
    pub fn full(w: usize, h: usize) -> Self {
        Rect {
            x0: 0,
            y0: 0,
            x1: w,
            y1: h,
        }
    }
    pub fn width(&self) -> usize {
        self.x1.saturating_sub(self.x0)
    }
    pub fn height(&self) -> usize {
        self.y1.saturating_sub(self.y0)
    }
    pub fn area(&self) -> usize {
        self.width() * self.height()
    }
}

/// Zeroes the first row and the first column of the row-major `s` (rows of `stride`).
fn zero_border<T: Copy + Default>(s: &mut [T], stride: usize) {
    let first = stride.min(s.len());
    s[..first].fill(T::default());
    for row in s.chunks_exact_mut(stride.max(1)) {
        row[0] = T::default();
    }
}

/// `g` consecutive rows of `stride` starting at row slot `b` of `s` (mutable), and the row at
/// slot `a` (outside them).
fn rows_and_above(
    s: &mut [f64],
    stride: usize,
    a: usize,
    b: usize,
    g: usize,
) -> (&[f64], &mut [f64]) {
    if a < b {
        let (top, below) = s.split_at_mut(b * stride);
        (&top[a * stride..(a + 1) * stride], &mut below[..g * stride])
    } else {
        let (below, top) = s.split_at_mut(a * stride);
        (&top[..stride], &mut below[b * stride..(b + g) * stride])
    }
}

/// Integral images of `v - c` and `(v - c)^2` (f64), where `c` is the plane's mean (centring
/// keeps the sums small, so the variance `E[v^2] - E[v]^2` loses little precision). Integral
/// row `i` (of `h + 1`; `w + 1` entries, the first 0) sums the plane's rows above `i`.
///
/// Either whole ([`Integral::build`]) or rolling ([`Integral::start`], then
/// [`Integral::advance`] row by row down the plane): the rolling one holds only its last
/// `cap` rows, in a ring, so that they stay in cache (the whole images of a frame are
/// megabytes). Both compute each row from the one above in the same way, so they hold the
/// same values.
#[derive(Clone, Debug, Default)]
pub struct Integral {
    w: usize,
    h: usize,
    c: f64,
    /// rows held (ring slots)
    cap: usize,
    /// integral rows `0..=built` are computed; the last `cap` of them are held
    built: usize,
    s1: Vec<f64>,
    s2: Vec<f64>,
}

impl Integral {
    pub fn new() -> Self {
        Self::default()
    }

    /// The centring value [`Integral`] uses for `plane`: its mean.
    pub fn centre(plane: &[f64]) -> f64 {
        if plane.is_empty() {
            0.0
        } else {
            lane_sum(plane) / plane.len() as f64
        }
    }

    /// Builds the whole images from `plane` (`w * h` values, row-major). Reuses its buffers.
    pub fn build(&mut self, plane: &[f64], w: usize, h: usize) {
        self.build_centred(plane, w, h, Self::centre(plane));
    }

    /// [`Self::build`] centred by `c` (the plane's mean, or near it, known already).
    pub fn build_centred(&mut self, plane: &[f64], w: usize, h: usize, c: f64) {
        debug_assert_eq!(plane.len(), w * h);
        self.start(w, h, c, h + 1);
        self.advance(plane, h);
    }

    /// Starts rolling images of a `w x h` plane centred by `c`, holding `cap` rows (at least
    /// 2: a row and the one it is computed from); only row 0 is computed.
    pub fn start(&mut self, w: usize, h: usize, c: f64, cap: usize) {
        let cap = cap.max(2);
        self.w = w;
        self.h = h;
        self.c = c;
        self.cap = cap;
        self.built = 0;
        let stride = w + 1;
        // every entry of a computed row is written except its zero first column: only those
        // and row 0 are zeroed (clearing the whole buffers cost a pass over memory)
        for s in [&mut self.s1, &mut self.s2] {
            s.resize(stride * cap, 0.0);
            zero_border(s, stride);
        }
    }

    /// Computes the integral rows down to `upto` (at most `h`) from `plane`, the plane given to
    /// [`Integral::start`] (`w * h` values); rows more than `cap` above drop out.
    pub fn advance(&mut self, plane: &[f64], upto: usize) {
        let (w, cap, stride) = (self.w, self.cap, self.w + 1);
        let upto = upto.min(self.h);
        if w == 0 {
            self.built = self.built.max(upto);
            return;
        }
        while self.built < upto {
            let y = self.built;
            let (a, b) = (y % cap, (y + 1) % cap);
            let (above1, below1) = rows_and_above(&mut self.s1, stride, a, b, 1);
            let (above2, below2) = rows_and_above(&mut self.s2, stride, a, b, 1);
            let row = &plane[y * w..(y + 1) * w];
            integral_row((above1, above2), (below1, below2), row, self.c);
            self.built += 1;
        }
    }

    /// Integral row `i`'s two images. Panics if it is not held (a caller's bug: the ring
    /// slot would hold another row).
    fn row(&self, i: usize) -> (&[f64], &[f64]) {
        assert!(
            i <= self.built && i + self.cap > self.built,
            "integral row {i} not held (rows {}..={} are)",
            (self.built + 1).saturating_sub(self.cap),
            self.built
        );
        let (stride, k) = (self.w + 1, i % self.cap);
        (
            &self.s1[k * stride..(k + 1) * stride],
            &self.s2[k * stride..(k + 1) * stride],
        )
    }

    /// Local standard deviation (population, divisor n) over windows of half-size `(rx, ry)`
    /// for every pixel of `rect`, into `out` (`rect.area()` values), its square root taken as
    /// `root` says. Rows run in parallel. The integral rows the windows reach must be held
    /// (computed, and within the last `cap`).
    pub fn std_into(&self, rx: usize, ry: usize, rect: Rect, root: Root, out: &mut [f64]) {
        let (w, h) = (self.w, self.h);
        let ow = rect.width();
        if ow == 0 {
            return;
        }
        // interior columns, whose window is not clipped: contiguous slices (vectorises)
        let (lo, hi) = interior(rect, rx, w);
        let inv_nx_in = 1.0 / (2 * rx + 1) as f64;
        out[..rect.area()]
            .par_chunks_mut(ow)
            .enumerate()
            .for_each(|(j, orow)| {
                let y = rect.y0 + j;
                let ya = y.saturating_sub(ry);
                let yb = (y + ry + 1).min(h);
                let inv_ny = 1.0 / (yb - ya) as f64;
                let ((a1, a2), (b1, b2)) = (self.row(ya), self.row(yb));
                let std = |xa: usize, xb: usize, inv_nx: f64| {
                    let inv_n = inv_nx * inv_ny;
                    let t1 = b1[xb] - b1[xa] - a1[xb] + a1[xa];
                    let t2 = b2[xb] - b2[xa] - a2[xb] + a2[xa];
                    let var = (t2 - t1 * t1 * inv_n) * inv_n;
                    root.of(var.max(0.0))
                };
                // the clipped border columns (no allocation: a few per row)
                for x in (rect.x0..lo).chain(hi..rect.x1) {
                    let (xa, xb) = (x.saturating_sub(rx), (x + rx + 1).min(w));
                    orow[x - rect.x0] = std(xa, xb, 1.0 / (xb - xa) as f64);
                }
                let n = hi - lo;
                if n > 0 {
                    let (m, p) = (lo - rx, lo + rx + 1);
                    std_interior(
                        [&a1[m..m + n], &a1[p..p + n], &b1[m..m + n], &b1[p..p + n]],
                        [&a2[m..m + n], &a2[p..p + n], &b2[m..m + n], &b2[p..p + n]],
                        inv_nx_in * inv_ny,
                        root,
                        &mut orow[lo - rect.x0..hi - rect.x0],
                    );
                }
            });
    }
}

/// How [`Integral::std_into`] takes the square root of each window's variance (an f64 from
/// the f64 integral images either way).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Root {
    /// The correctly rounded f64 square root (the filter, tested to 1e-9 against brute force).
    F64,
    /// The f32 square root of the variance rounded to f32, widened back: within 2^-23 of the
    /// f64 root, relative (tested). For the chip statistics, which are f32 (whose own rounding
    /// is 2^-24): the f32 roots go several times as fast, and the square roots bounded the
    /// std images' cost.
    F32,
}

impl Root {
    #[inline(always)]
    fn of(self, var: f64) -> f64 {
        match self {
            Root::F64 => var.sqrt(),
            Root::F32 => f64::from((var as f32).sqrt()),
        }
    }
}

crate::features::kernels::vectorised! {
    /// The std of windows whose corners in the two integral images are `s1 = [top-left,
    /// top-right, bottom-left, bottom-right]` (and `s2` likewise), `inv_n` one over the window's
    /// pixel count, the square roots taken as `root` says; compiled for AVX-512 and AVX2 too,
    /// chosen by `TERRAMEM_SIMD` and the CPU (the same operations, so the same values).
    fn std_interior(s1: [&[f64]; 4], s2: [&[f64]; 4], inv_n: f64, root: Root, out: &mut [f64]) {
        let it = s1[3]
            .iter()
            .zip(s1[2])
            .zip(s1[1].iter().zip(s1[0]))
            .zip(s2[3].iter().zip(s2[2]))
            .zip(s2[1].iter().zip(s2[0]));
        for (o, ((((b1b, b1a), (a1b, a1a)), (b2b, b2a)), (a2b, a2a))) in out.iter_mut().zip(it) {
            let t1 = b1b - b1a - a1b + a1a;
            let t2 = b2b - b2a - a2b + a2a;
            let var = (t2 - t1 * t1 * inv_n) * inv_n;
            // (the choice of root is taken out of the loop by the compiler: a loop for each)
            *o = root.of(var.max(0.0));
        }
    }
}

/// The sum of `v` in eight lanes (independent chains of additions, which vectorise), added in
/// a fixed order.
pub(crate) fn lane_sum(v: &[f64]) -> f64 {
    let mut acc = [0.0f64; 8];
    let mut chunks = v.chunks_exact(8);
    for c in &mut chunks {
        for (a, x) in acc.iter_mut().zip(c) {
            *a += x;
        }
    }
    for (a, x) in acc.iter_mut().zip(chunks.remainder()) {
        *a += x;
    }
    lanes_total(acc)
}

/// Eight lane sums added in a fixed order (so a sum does not depend on the CPU's vector width).
#[inline(always)]
pub(crate) fn lanes_total(acc: [f64; 8]) -> f64 {
    ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7]))
}

/// The columns `lo..hi` of `rect` whose `(2r+1)`-wide window lies inside `0..w` (empty when
/// there are none); the rest are borders.
fn interior(rect: Rect, r: usize, w: usize) -> (usize, usize) {
    let lo = rect.x0.max(r).min(rect.x1);
    let hi = rect.x1.min(w.saturating_sub(r)).max(lo);
    (lo, hi)
}

/// A 0/1 mask, to ask "is any marked pixel in this window" by dilating it: the OR over the
/// window's columns, then over its rows, each by doubling (the OR of spans 1, 2, 4, ... and
/// one last overlapping span), in bytes over the whole block of rows asked at once.
#[derive(Clone, Debug, Default)]
pub struct MaskDilation {
    w: usize,
    h: usize,
    m: Vec<u8>,
}

impl MaskDilation {
    pub fn new() -> Self {
        Self::default()
    }

    /// Builds from `mask` (`w * h`, nonzero = marked).
    pub fn build(&mut self, mask: &[u8], w: usize, h: usize) {
        self.w = w;
        self.h = h;
        self.m.clear();
        self.m
            .extend(mask[..w * h].iter().map(|&v| u8::from(v != 0)));
    }

    /// For each pixel of `rect`, as a chip-statistic weight: 0 where the window of half-size
    /// `(rx, ry)` (clipped to the mask) holds a marked pixel (left out), 1 elsewhere (kept).
    /// `scratch` is reused between calls.
    pub fn keep_into(
        &self,
        rx: usize,
        ry: usize,
        rect: Rect,
        scratch: &mut Vec<u8>,
        out: &mut [u8],
    ) {
        let (w, h) = (self.w, self.h);
        let (ow, oh) = (rect.width(), rect.height());
        if ow == 0 || oh == 0 {
            return;
        }
        // the block the windows reach: row r is mask row rect.y0 - ry + r, column c mask
        // column rect.x0 - rx + c, 0 outside the mask (which is the clipping)
        let (pw, ph) = (ow + 2 * rx, oh + 2 * ry);
        let len = pw * ph;
        scratch.clear();
        scratch.resize(2 * len, 0);
        let (mut cur, mut next) = scratch.split_at_mut(len);
        let (sa, sb) = (rect.x0.saturating_sub(rx), (rect.x1 + rx).min(w));
        let col = sa + rx - rect.x0;
        for (r, row) in cur.chunks_exact_mut(pw).enumerate() {
            let Some(y) = (rect.y0 + r).checked_sub(ry).filter(|&y| y < h) else {
                continue;
            };
            row[col..col + sb - sa].copy_from_slice(&self.m[y * w + sa..y * w + sb]);
        }
        // along the rows, then down the columns (a step of a whole block row)
        for (width, step) in [(2 * rx + 1, 1), (2 * ry + 1, pw)] {
            let mut span = 1;
            while span < width {
                let shift = span.min(width - span);
                or_shifted(cur, shift * step, next);
                std::mem::swap(&mut cur, &mut next);
                span += shift;
            }
        }
        for (orow, drow) in out[..rect.area()]
            .chunks_exact_mut(ow)
            .zip(cur.chunks_exact(pw))
        {
            for (o, &d) in orow.iter_mut().zip(drow) {
                *o = 1 - d;
            }
        }
    }
}

crate::features::kernels::vectorised! {
    /// `out[i] = v[i] | v[i + shift]` (and `v[i]` where `i + shift` is past the end); compiled for
    /// AVX-512 and AVX2 too.
    fn or_shifted(v: &[u8], shift: usize, out: &mut [u8]) {
        let n = v.len().saturating_sub(shift);
        for ((o, &a), &b) in out[..n].iter_mut().zip(&v[..n]).zip(&v[shift..]) {
            *o = a | b;
        }
        out[n..].copy_from_slice(&v[n..]);
    }
}

#[cfg(test)]
mod tests {
    use super::canny::{blur_h_row, blur_v_row, canny_kernel, sobel_row, Sector, CANNY_R};
    use super::entropy::local_entropy_gather;
    use super::*;
    use crate::features::kernels::integral::integral_row_portable;
    use rand::{Rng, SeedableRng};
    use rand_xoshiro::Xoshiro256Plus;

    /// Plain window loops: population std over the clipped window, two-pass.
    fn brute_std(p: &[f64], w: usize, h: usize, rx: usize, ry: usize, x: usize, y: usize) -> f64 {
        let mut vals = Vec::new();
        for yy in y.saturating_sub(ry)..=(y + ry).min(h - 1) {
            for xx in x.saturating_sub(rx)..=(x + rx).min(w - 1) {
                vals.push(p[yy * w + xx]);
            }
        }
        let n = vals.len() as f64;
        let m = vals.iter().sum::<f64>() / n;
        (vals.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / n).sqrt()
    }

    fn brute_entropy(
        q: &[u8],
        w: usize,
        h: usize,
        levels: usize,
        r: usize,
        x: usize,
        y: usize,
    ) -> f64 {
        let mut hist = vec![0usize; levels];
        let mut n = 0usize;
        for yy in y.saturating_sub(r)..=(y + r).min(h - 1) {
            for xx in x.saturating_sub(r)..=(x + r).min(w - 1) {
                hist[q[yy * w + xx] as usize] += 1;
                n += 1;
            }
        }
        hist.iter()
            .filter(|&&c| c > 0)
            .map(|&c| {
                let p = c as f64 / n as f64;
                -p * p.log2()
            })
            .sum()
    }

    fn random_rect(rng: &mut Xoshiro256Plus, w: usize, h: usize) -> Rect {
        let x0 = rng.gen_range(0..w);
        let y0 = rng.gen_range(0..h);
        Rect {
            x0,
            y0,
            x1: rng.gen_range(x0 + 1..=w),
            y1: rng.gen_range(y0 + 1..=h),
        }
    }

    #[test]
    fn local_std_matches_brute_force() {
        let mut rng = Xoshiro256Plus::seed_from_u64(11);
        let mut ii = Integral::new();
        for trial in 0..40 {
            let w = rng.gen_range(1..60);
            let h = rng.gen_range(1..50);
            let p: Vec<f64> = (0..w * h).map(|_| rng.gen_range(0.0..100.0)).collect();
            ii.build(&p, w, h);
            let rx = rng.gen_range(0..12);
            let ry = if trial % 3 == 0 {
                0
            } else {
                rng.gen_range(0..12)
            };
            let rect = if trial % 2 == 0 {
                Rect::full(w, h)
            } else {
                random_rect(&mut rng, w, h)
            };
            let mut out = vec![0.0; rect.area()];
            ii.std_into(rx, ry, rect, Root::F64, &mut out);
            for y in rect.y0..rect.y1 {
                for x in rect.x0..rect.x1 {
                    let want = brute_std(&p, w, h, rx, ry, x, y);
                    let got = out[(y - rect.y0) * rect.width() + x - rect.x0];
                    assert!(
                        (got - want).abs() < 1e-9,
                        "w{w} h{h} r({rx},{ry}) at ({x},{y}): {got} vs {want}"
                    );
                }
            }
        }
    }

    /// The f32 roots are the f64 roots to within 2^-23 relative (and zero where they are),
    /// borders and interior, on windows of every shape.
    #[test]
    fn local_std_f32_roots_within_2_pow_23_of_f64() {
        let mut rng = Xoshiro256Plus::seed_from_u64(17);
        let mut ii = Integral::new();
        for trial in 0..40 {
            let w = rng.gen_range(1..90);
            let h = rng.gen_range(1..40);
            // flat patches too, whose variance is 0 (or rounds below it)
            let p: Vec<f64> = (0..w * h)
                .map(|i| {
                    if (i / 7) % 3 == 0 {
                        42.0
                    } else {
                        rng.gen_range(0.0..100.0)
                    }
                })
                .collect();
            ii.build(&p, w, h);
            let (rx, ry) = (rng.gen_range(0..12), rng.gen_range(0..12));
            let rect = if trial % 2 == 0 {
                Rect::full(w, h)
            } else {
                random_rect(&mut rng, w, h)
            };
            let mut exact = vec![0.0; rect.area()];
            let mut single = vec![0.0; rect.area()];
            ii.std_into(rx, ry, rect, Root::F64, &mut exact);
            ii.std_into(rx, ry, rect, Root::F32, &mut single);
            for (i, (&e, &s)) in exact.iter().zip(&single).enumerate() {
                assert!(
                    (s - e).abs() <= e * f64::powi(2.0, -23),
                    "w{w} h{h} r({rx},{ry}) pixel {i}: {s} vs {e}"
                );
            }
        }
    }

    type IntegralRowFn = fn((&[f64], &[f64]), (&mut [f64], &mut [f64]), &[f64], f64);

    /// An integral row is the plain running sums (to rounding) plus the row above, and the
    /// vector path gives the portable path's bits, at every width's block remainder.
    #[test]
    fn integral_row_paths_agree_and_sum() {
        let mut rng = Xoshiro256Plus::seed_from_u64(12);
        for w in (0..40).chain([255, 640]) {
            let row: Vec<f64> = (0..w).map(|_| rng.gen_range(0.0..100.0)).collect();
            let c = rng.gen_range(0.0..100.0);
            let above: [Vec<f64>; 2] = std::array::from_fn(|_| {
                let mut a: Vec<f64> = (0..=w).map(|_| rng.gen_range(-1e4..1e4)).collect();
                a[0] = 0.0;
                a
            });
            let run = |f: IntegralRowFn| {
                let mut below = [vec![0.0; w + 1], vec![0.0; w + 1]];
                let [b1, b2] = &mut below;
                f((&above[0], &above[1]), (b1, b2), &row, c);
                below
            };
            let want = run(integral_row_portable);
            let got = run(integral_row);
            for k in 0..2 {
                assert!(
                    got[k]
                        .iter()
                        .zip(&want[k])
                        .all(|(g, w)| g.to_bits() == w.to_bits()),
                    "width {w}, image {k}: the paths differ"
                );
            }
            let (mut r1, mut r2) = (0.0f64, 0.0f64);
            for x in 0..w {
                let d = row[x] - c;
                r1 += d;
                r2 += d * d;
                let (e1, e2) = (
                    want[0][x + 1] - above[0][x + 1],
                    want[1][x + 1] - above[1][x + 1],
                );
                assert!((e1 - r1).abs() < 1e-9, "width {w}, x {x}: {e1} vs {r1}");
                assert!(
                    (e2 - r2).abs() < 1e-7 * r2.max(1.0),
                    "width {w}, x {x}: {e2} vs {r2}"
                );
            }
        }
    }

    #[test]
    fn mask_keep_weights_match_brute_force() {
        let mut rng = Xoshiro256Plus::seed_from_u64(5);
        let mut mi = MaskDilation::new();
        let mut scratch = Vec::new();
        for _ in 0..30 {
            let w = rng.gen_range(1..40);
            let h = rng.gen_range(1..40);
            let m: Vec<u8> = (0..w * h)
                .map(|_| (rng.gen_range(0..30) == 0) as u8 * 255)
                .collect();
            mi.build(&m, w, h);
            let (rx, ry) = (rng.gen_range(0..6), rng.gen_range(0..6));
            let rect = random_rect(&mut rng, w, h);
            let mut keep = vec![7u8; rect.area()];
            mi.keep_into(rx, ry, rect, &mut scratch, &mut keep);
            for y in rect.y0..rect.y1 {
                for x in rect.x0..rect.x1 {
                    let mut want = false;
                    for yy in y.saturating_sub(ry)..=(y + ry).min(h - 1) {
                        for xx in x.saturating_sub(rx)..=(x + rx).min(w - 1) {
                            want |= m[yy * w + xx] != 0;
                        }
                    }
                    let i = (y - rect.y0) * rect.width() + x - rect.x0;
                    assert_eq!(keep[i], u8::from(!want));
                }
            }
        }
    }

    #[test]
    fn local_entropy_matches_brute_force_both_paths() {
        let mut rng = Xoshiro256Plus::seed_from_u64(7);
        let mut sc = EntropyScratch::new();
        for trial in 0..60 {
            let w = rng.gen_range(1..50);
            let h = rng.gen_range(1..45);
            let levels = [2usize, 4, 8, 32, 64][trial % 5];
            // few distinct values sometimes, so histograms have big counts
            let span = if trial % 4 == 0 {
                2.min(levels)
            } else {
                levels
            };
            let q: Vec<u8> = (0..w * h).map(|_| rng.gen_range(0..span) as u8).collect();
            let r = rng.gen_range(0..10);
            let rect = if trial % 2 == 0 {
                Rect::full(w, h)
            } else {
                random_rect(&mut rng, w, h)
            };
            let plane = QuantPlane {
                q: &q,
                w,
                h,
                levels,
            };
            let mut out = vec![0.0; rect.area()];
            let mut portable = vec![0.0; rect.area()];
            local_entropy(plane, r, rect, &mut sc, &mut out);
            local_entropy_portable(plane, r, rect, &mut sc, &mut portable);
            for y in rect.y0..rect.y1 {
                for x in rect.x0..rect.x1 {
                    let want = brute_entropy(&q, w, h, levels, r, x, y);
                    let i = (y - rect.y0) * rect.width() + x - rect.x0;
                    for got in [out[i], portable[i]] {
                        assert!(
                            (got - want).abs() < 1e-9,
                            "trial {trial} L{levels} r{r} ({x},{y}): {got} vs {want}"
                        );
                    }
                }
            }
            // the vector path (where this CPU has it) gives the portable values bit for bit
            assert!(out == portable, "trial {trial} L{levels} r{r}");
        }
    }

    /// The AVX-512 path on frame-sized planes with smooth texture (long runs of one level),
    /// at the default windows and levels: bit for bit the portable values.
    #[test]
    fn entropy_vector_path_equals_portable_on_frames() {
        let mut rng = Xoshiro256Plus::seed_from_u64(8);
        let (w, h) = (203, 157);
        let mut sc = EntropyScratch::new();
        for levels in [32usize, 64, 3] {
            let q: Vec<u8> = (0..w * h)
                .map(|i| {
                    let (x, y) = ((i % w) as f64, (i / w) as f64);
                    let v = (x * 0.07).sin() * (y * 0.05).cos() * 0.45 + 0.5;
                    let v = v + rng.gen_range(-0.05..0.05);
                    ((v.clamp(0.0, 0.999)) * levels as f64) as u8
                })
                .collect();
            let plane = QuantPlane {
                q: &q,
                w,
                h,
                levels,
            };
            for r in [0usize, 1, 2, 4, 5, 6, 8, 16] {
                let rect = Rect {
                    x0: 3,
                    y0: 5,
                    x1: w - 2,
                    y1: h,
                };
                let mut a = vec![0.0; rect.area()];
                let mut b = vec![0.0; rect.area()];
                local_entropy(plane, r, rect, &mut sc, &mut a);
                local_entropy_portable(plane, r, rect, &mut sc, &mut b);
                assert!(a == b, "levels {levels} r {r}");
                // the gather path also takes small windows (on CPUs without VBMI)
                // (with and without the byte-plane lookups for small counts)
                if crate::features::kernels::entropy::path(1, levels).is_some() && levels <= 32 {
                    for bytes in [false, true] {
                        a.fill(-1.0);
                        local_entropy_gather(plane, r, rect, &mut sc, bytes, &mut a);
                        assert!(a == b, "gather path: levels {levels} r {r} bytes {bytes}");
                    }
                }
            }
        }
    }

    /// Band by band (`local_entropy_band`, the column histograms going on from one band to
    /// the next) gives the same bits as one call over the whole rectangle. When the plane's
    /// contents change between two bands (a new frame in the same buffer) and the scratch is
    /// told (`forget`), the next band is computed from the new contents.
    #[test]
    fn entropy_band_by_band_equals_one_call() {
        let mut rng = Xoshiro256Plus::seed_from_u64(21);
        let (w, h) = (97, 131);
        let levels = 32;
        let smooth = |rng: &mut Xoshiro256Plus, f: f64| -> Vec<u8> {
            (0..w * h)
                .map(|i| {
                    let (x, y) = ((i % w) as f64, (i / w) as f64);
                    let v = (x * 0.06 * f).sin() * (y * 0.04).cos() * 0.45 + 0.5;
                    let v = v + rng.gen_range(-0.08..0.08);
                    (v.clamp(0.0, 0.999) * levels as f64) as u8
                })
                .collect()
        };
        let (first, second) = (smooth(&mut rng, 1.0), smooth(&mut rng, 1.7));
        let mut sc = EntropyScratch::new();
        let mut band_sc = EntropyScratch::new();
        let whole = |q: &[u8], r: usize, rect: Rect, sc: &mut EntropyScratch| {
            let plane = QuantPlane { q, w, h, levels };
            let mut out = vec![0.0; rect.area()];
            local_entropy(plane, r, rect, sc, &mut out);
            out
        };
        for r in [1usize, 2, 5, 8, 16, 20] {
            for band_h in [1usize, 7, 24] {
                let (x0, x1) = (2, w - 3);
                let n_bands = (h - 4) / band_h;
                let rect = Rect {
                    x0,
                    y0: 4,
                    x1,
                    y1: 4 + band_h * n_bands,
                };
                let want_first = whole(&first, r, rect, &mut sc);
                let want_second = whole(&second, r, rect, &mut sc);
                // one buffer: the first plane for the first half of the bands, then the second
                let mut q = first.clone();
                let mut got = Vec::with_capacity(rect.area());
                for j in 0..n_bands {
                    if j == n_bands / 2 {
                        q.copy_from_slice(&second);
                        band_sc.forget();
                    }
                    let band = Rect {
                        x0,
                        x1,
                        y0: rect.y0 + j * band_h,
                        y1: rect.y0 + (j + 1) * band_h,
                    };
                    let plane = QuantPlane {
                        q: &q,
                        w,
                        h,
                        levels,
                    };
                    let mut v = vec![-1.0; band.area()];
                    local_entropy_band(plane, r, band, &mut band_sc, &mut v);
                    got.extend_from_slice(&v);
                }
                let split = (n_bands / 2) * band_h * rect.width();
                assert!(
                    got[..split] == want_first[..split],
                    "r {r} band height {band_h}"
                );
                assert!(
                    got[split..] == want_second[split..],
                    "r {r} band height {band_h}, after the plane changed"
                );
                band_sc.forget();
            }
        }
    }

    /// Windows with more than eight counts of 128 and more (vertical stripes four pixels
    /// wide under 41x41 and 49x49 windows: ten or more bins of 164 and more): the wide path
    /// gathers eight and adds the rest one by one; the same bits as the portable path.
    #[test]
    fn entropy_many_large_counts_equals_portable() {
        let (w, h) = (150, 90);
        let q: Vec<u8> = (0..w * h).map(|i| ((i % w) / 4 % 32) as u8).collect();
        let plane = QuantPlane {
            q: &q,
            w,
            h,
            levels: 32,
        };
        let mut sc = EntropyScratch::new();
        for r in [20usize, 24] {
            let rect = Rect::full(w, h);
            let mut a = vec![0.0; rect.area()];
            let mut b = vec![1.0; rect.area()];
            local_entropy(plane, r, rect, &mut sc, &mut a);
            local_entropy_portable(plane, r, rect, &mut sc, &mut b);
            assert!(a == b, "r {r}");
            // a whole window there holds ten or more bins of 164 and more pixels
            let y = h / 2;
            assert!(a[y * w + w / 2] > 3.0, "{}", a[y * w + w / 2]);
        }
    }

    #[test]
    fn entropy_zero_on_flat_and_near_log2_levels_on_noise() {
        let mut sc = EntropyScratch::new();
        let (w, h) = (120, 120);
        let q = vec![5u8; w * h];
        let mut out = vec![1.0; w * h];
        local_entropy(
            QuantPlane {
                q: &q,
                w,
                h,
                levels: 32,
            },
            8,
            Rect::full(w, h),
            &mut sc,
            &mut out,
        );
        assert!(out.iter().all(|&v| v.abs() < 1e-12));
        let mut rng = Xoshiro256Plus::seed_from_u64(1);
        let q: Vec<u8> = (0..w * h).map(|_| rng.gen_range(0..32u8)).collect();
        let rect = Rect {
            x0: 40,
            y0: 40,
            x1: 80,
            y1: 80,
        };
        let mut out = vec![0.0; rect.area()];
        local_entropy(
            QuantPlane {
                q: &q,
                w,
                h,
                levels: 32,
            },
            30,
            rect,
            &mut sc,
            &mut out,
        ); // 61x61 windows
        for v in out {
            assert!(v > 4.95 && v <= 5.0, "{v}");
        }
    }

    /// The buffers of [`canny_planes`].
    #[derive(Default)]
    struct PlaneScratch {
        tmp: Vec<f32>,
        blur: Vec<f32>,
        mag: Vec<f32>,
        thin: Vec<f32>,
        dir: Vec<u32>,
        stack: Vec<usize>,
    }

    /// [`canny`] as whole-plane passes, one step after the other (the implementation before
    /// the row pipelines), for the pipelines to be checked against, bit for bit.
    fn canny_planes(
        img: &[f32],
        w: usize,
        h: usize,
        low: f32,
        high: f32,
        sc: &mut PlaneScratch,
        out: &mut [u8],
    ) {
        out[..w * h].iter_mut().for_each(|v| *v = 0);
        if w < 3 || h < 3 {
            return;
        }
        const R: usize = CANNY_R;
        let k = canny_kernel();
        let n = w * h;
        // every element of these is overwritten below (thin: interior by NMS, frame zeroed here)
        for b in [&mut sc.tmp, &mut sc.blur, &mut sc.mag, &mut sc.thin] {
            b.resize(n, 0.0);
        }
        sc.dir.resize(n, 0);
        sc.thin[..w].iter_mut().for_each(|v| *v = 0.0);
        sc.thin[n - w..].iter_mut().for_each(|v| *v = 0.0);
        for y in 1..h - 1 {
            sc.thin[y * w] = 0.0;
            sc.thin[y * w + w - 1] = 0.0;
        }
        // Each stage runs its rows in parallel (rows of at least 16 per job); the row functions
        // are compiled for AVX-512 and AVX2 too and chosen by `TERRAMEM_SIMD` and the CPU.
        const ROWS: usize = 16;
        // horizontal blur
        sc.tmp
            .par_chunks_mut(w)
            .with_min_len(ROWS)
            .enumerate()
            .for_each(|(y, o)| blur_h_row(&img[y * w..(y + 1) * w], &k, o));
        // vertical blur
        let tmp = &sc.tmp;
        sc.blur
            .par_chunks_mut(w)
            .with_min_len(ROWS)
            .enumerate()
            .for_each(|(y, o)| {
                let src: [&[f32]; 2 * R + 1] = std::array::from_fn(|j| {
                    let yy = (y + j).saturating_sub(R).min(h - 1);
                    &tmp[yy * w..(yy + 1) * w]
                });
                blur_v_row(src, &k, o);
            });
        // Sobel (borders clamped): magnitude and direction sector
        let b = &sc.blur;
        sc.dir
            .par_chunks_mut(w)
            .zip(sc.mag.par_chunks_mut(w))
            .with_min_len(ROWS)
            .enumerate()
            .for_each(|(y, (dr, mr))| {
                let row = |y: usize| &b[y * w..(y + 1) * w];
                let (rm, rc, rp) = (row(y.saturating_sub(1)), row(y), row((y + 1).min(h - 1)));
                sobel_row([rm, rc, rp], dr, mr);
            });
        // non-maximum suppression (the one-pixel frame stays 0), written plainly
        let (m, dir) = (&sc.mag, &sc.dir);
        for y in 1..h - 1 {
            for x in 1..w - 1 {
                let at = |dx: isize, dy: isize| {
                    m[(y as isize + dy) as usize * w + (x as isize + dx) as usize]
                };
                let (c1, c2) = match dir[y * w + x] {
                    d if d == Sector::Horizontal as u32 => (at(-1, 0), at(1, 0)),
                    d if d == Sector::Vertical as u32 => (at(0, -1), at(0, 1)),
                    d if d == Sector::Same as u32 => (at(1, 1), at(-1, -1)),
                    _ => (at(-1, 1), at(1, -1)),
                };
                let g = m[y * w + x];
                sc.thin[y * w + x] = if g >= low && g >= c1 && g >= c2 {
                    g
                } else {
                    0.0
                };
            }
        }
        // hysteresis
        let t = &sc.thin;
        let stack = &mut sc.stack;
        stack.clear();
        for y in 1..h - 1 {
            // runs of 16 pixels that hold no strong edge are skipped (checked branch-free)
            for x0 in (1..w - 1).step_by(16) {
                let x1 = (x0 + 16).min(w - 1);
                if !t[y * w + x0..y * w + x1]
                    .iter()
                    .fold(false, |a, &v| a | (v >= high))
                {
                    continue;
                }
                for x in x0..x1 {
                    let i = y * w + x;
                    if t[i] >= high && out[i] == 0 {
                        out[i] = 1;
                        stack.push(i);
                        while let Some(j) = stack.pop() {
                            // imageproc's neighbour set (it leaves out the pixels above and above-right)
                            for nb in [j + 1, j + w + 1, j + w, j - w - 1, j - 1, j + w - 1] {
                                // the one-pixel frame of `thin` is 0, so neighbours stay in the image
                                if t[nb] >= low && t[nb] > 0.0 && out[nb] == 0 {
                                    out[nb] = 1;
                                    stack.push(nb);
                                }
                            }
                        }
                    }
                }
            }
        }
    }

    /// The row pipelines give the same edges as whole-plane passes, bit for bit, on any
    /// number of workers (strips), sizes from 3 rows up, and the thresholds' corner cases.
    #[test]
    fn canny_pipelines_equal_whole_plane_passes() {
        let mut rng = Xoshiro256Plus::seed_from_u64(31);
        let mut sc = CannyScratch::new();
        let mut psc = PlaneScratch::default();
        let mut with_edges = 0;
        for trial in 0..24 {
            let (w, h) = if trial < 4 {
                [(3, 3), (5, 3), (3, 9), (4, 200)][trial]
            } else {
                (rng.gen_range(3..150), rng.gen_range(3..260))
            };
            let (fx, fy) = (rng.gen_range(0.05..0.4), rng.gen_range(0.05..0.4));
            let img: Vec<u8> = (0..w * h)
                .map(|i| {
                    let (x, y) = ((i % w) as f32, (i / w) as f32);
                    let v =
                        128.0 + 70.0 * (x * fx).sin() * (y * fy).cos() + rng.gen_range(-30.0..30.0);
                    v.clamp(0.0, 255.0) as u8
                })
                .collect();
            let (lo, hi) = [(50.0, 100.0), (20.0, 60.0), (0.0, 0.0), (80.0, 40.0)][trial % 4];
            let mut want = vec![7u8; w * h];
            let img_f: Vec<f32> = img.iter().map(|&v| f32::from(v)).collect();
            canny_planes(&img_f, w, h, lo, hi, &mut psc, &mut want);
            with_edges += want.contains(&1) as usize;
            for threads in [1, 2, 3, 5] {
                let pool = rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .build()
                    .expect("pool");
                let mut got = vec![9u8; w * h];
                pool.install(|| canny(&img, w, h, lo, hi, &mut sc, &mut got));
                assert!(
                    got == want,
                    "{w}x{h}, thresholds {lo} {hi}, {threads} workers"
                );
            }
        }
        assert!(
            with_edges >= 16,
            "only {with_edges} of 24 test images have edges"
        );
    }

    #[test]
    fn canny_agrees_with_imageproc() {
        let mut rng = Xoshiro256Plus::seed_from_u64(9);
        let mut sc = CannyScratch::new();
        let (mut both, mut either) = (0usize, 0usize);
        for trial in 0..12 {
            let (w, h) = (rng.gen_range(20..120), rng.gen_range(20..100));
            // blobs + steps + noise, on the 0..255 scale
            let (fx, fy) = (rng.gen_range(0.05..0.4), rng.gen_range(0.05..0.4));
            let img: Vec<u8> = (0..w * h)
                .map(|i| {
                    let (x, y) = ((i % w) as f32, (i / w) as f32);
                    let v = 128.0
                        + 60.0 * (x * fx).sin() * (y * fy).cos()
                        + if (x as usize / 17 + y as usize / 13).is_multiple_of(2) {
                            50.0
                        } else {
                            -50.0
                        }
                        + rng.gen_range(-10.0..10.0);
                    v.clamp(0.0, 255.0) as u8
                })
                .collect();
            let (lo, hi) = [(50.0, 100.0), (100.0, 200.0), (20.0, 60.0)][trial % 3];
            let want = imageproc::edges::canny(
                &image::GrayImage::from_raw(w as u32, h as u32, img.clone()).unwrap(),
                lo,
                hi,
            );
            let mut got = vec![0u8; w * h];
            canny(&img, w, h, lo, hi, &mut sc, &mut got);
            for (g, wv) in got.iter().zip(want.as_raw()) {
                let (g, wv) = (*g != 0, *wv != 0);
                both += (g && wv) as usize;
                either += (g || wv) as usize;
            }
        }
        let jaccard = both as f64 / either as f64;
        assert!(either > 500, "test images must have edges");
        assert!(jaccard > 0.995, "edge sets overlap only {jaccard:.4}");
    }

    #[test]
    fn canny_finds_a_step_and_nothing_on_flat() {
        let (w, h) = (40, 30);
        let mut sc = CannyScratch::new();
        let mut out = vec![0u8; w * h];
        canny(&vec![77; w * h], w, h, 10.0, 20.0, &mut sc, &mut out);
        assert!(out.iter().all(|&v| v == 0));
        let step: Vec<u8> = (0..w * h)
            .map(|i| if i % w < 20 { 20 } else { 220 })
            .collect();
        canny(&step, w, h, 100.0, 200.0, &mut sc, &mut out);
        for y in 1..h - 1 {
            let cols: Vec<usize> = (0..w).filter(|&x| out[y * w + x] != 0).collect();
            assert!(
                !cols.is_empty() && cols.iter().all(|&x| x == 19 || x == 20),
                "row {y}: {cols:?}"
            );
        }
    }

    #[test]
    fn quantize_bins() {
        let p = [0.0, 99.99, 100.0, 150.0, -3.0, 50.0, 3.124, 3.126];
        let mut q = [0u8; 8];
        quantize(&p, 0.0, 100.0, 32, &mut q);
        assert_eq!(q, [0, 31, 31, 31, 0, 16, 0, 1]);
    }
}
