//! Canny edges (Gaussian blur, Sobel, non-maximum suppression, hysteresis) in strips of rows,
//! the mask the local std suppresses strong edges with.

use rayon::iter::{IndexedParallelIterator, IntoParallelRefMutIterator, ParallelIterator};
use rayon::prelude::ParallelSliceMut;
/// Reusable buffers for [`canny`].
#[derive(Clone, Debug, Default)]
pub struct CannyScratch {
    /// one pipeline per strip of rows
    pipes: Vec<CannyPipe>,
    /// per pixel, from the suppressed magnitude `t`: bit 1 `t >= high` (a seed), bit 0
    /// `t >= low && t > 0` (joins an edge); 0 on the one-pixel frame
    class: Vec<u8>,
    stack: Vec<usize>,
}

impl CannyScratch {
    pub fn new() -> Self {
        Self::default()
    }
}

/// Canny edges of `img` (`w * h` 8-bit grey values) into `out` (1 = edge).
///
/// A re-implementation of `imageproc::edges::canny` 0.27 that reuses its buffers and runs
/// several times faster, step by step the same: Gaussian blur sigma 1.4 (imageproc's 7-tap
/// kernel, borders clamped, each pass truncated to u8 as imageproc does), 3x3 Sobel (borders
/// clamped), magnitude `hypot(gx, gy)`, non-maximum suppression across the gradient direction
/// quantised to 0/45/90/135 degrees (one-pixel frame left at 0), hysteresis from pixels
/// `>= high` into neighbours `>= low` with imageproc's six-neighbour set. Thresholds are on
/// imageproc's scale (absolute gradient magnitude, 0 to about 1140). The one difference:
/// direction sectors come from tangent comparisons instead of `atan2` in degrees, which can
/// disagree for gradients within float rounding of a sector boundary.
///
/// The first four steps run row by row down strips of rows (four per rayon worker, one on one),
/// each stage's rows in a small ring (8 blurred-across rows, 4 of the others): a pixel's
/// values stay in cache from one step to the next instead of passing through five whole
/// planes, and the buffers are a few rows plus one byte a pixel (0.4 MB at 640x480, not
/// 6 MB). The strips' results are the same bits as whole-plane passes (tested). On this
/// project's 2-core test machine the speed came out the same, within 1 %.
pub fn canny(
    img: &[u8],
    w: usize,
    h: usize,
    low: f32,
    high: f32,
    sc: &mut CannyScratch,
    out: &mut [u8],
) {
    out[..w * h].iter_mut().for_each(|v| *v = 0);
    if w < 3 || h < 3 {
        return;
    }
    let k = canny_kernel();
    let n = w * h;
    let CannyScratch {
        pipes,
        class,
        stack,
    } = sc;
    class.resize(n, 0);
    class[..w].iter_mut().for_each(|v| *v = 0);
    class[n - w..].iter_mut().for_each(|v| *v = 0);
    // strips of the interior rows 1..h-1: one on one worker; on more, four a worker, so that
    // a worker that comes late (the integral images run beside Canny) still takes its share.
    // At least 32 rows each: a strip recomputes the few rows above it that its windows reach.
    let inner = h - 2;
    let workers = rayon::current_num_threads().max(1);
    let n_strips = if workers == 1 { 1 } else { 4 * workers };
    let per = inner.div_ceil(n_strips).max(32);
    let strips = inner.div_ceil(per);
    if pipes.len() < strips {
        pipes.resize_with(strips, CannyPipe::default);
    }
    class[w..n - w]
        .par_chunks_mut(per * w)
        .zip(pipes.par_iter_mut())
        .enumerate()
        .for_each(|(i, (cls, pipe))| {
            let y0 = 1 + i * per;
            pipe.run(img, (w, h), &k, (low, high), y0, cls);
        });
    hysteresis(w, h, class, stack, out);
}

/// imageproc's 7-tap Gaussian kernel for sigma 1.4, computed the same way.
pub(super) fn canny_kernel() -> [f32; 2 * CANNY_R + 1] {
    const SIGMA: f32 = 1.4;
    const R: usize = CANNY_R;
    let mut k = [0.0f32; 2 * R + 1];
    for i in 0..=R {
        let x = i as f32;
        let v = (SIGMA * (2.0 * std::f32::consts::PI).sqrt()).recip()
            * (-x.powi(2) / (2.0 * SIGMA.powi(2))).exp();
        k[R + i] = v;
        k[R - i] = v;
    }
    let ks: f32 = k.iter().sum();
    k.iter_mut().for_each(|v| *v /= ks);
    k
}

/// Canny's hysteresis over the classes (see [`CannyScratch::class`]) of a `w x h` image,
/// whose one-pixel frame is 0: from every seed (scanned row by row, runs of 16 with none
/// skipped) into the neighbours that join, imageproc's six-neighbour set; marks `out` (1 =
/// edge).
pub(super) fn hysteresis(w: usize, h: usize, class: &[u8], stack: &mut Vec<usize>, out: &mut [u8]) {
    let seed = |i: usize| class[i] & 2 != 0;
    let joins = |i: usize| class[i] & 1 != 0;
    stack.clear();
    for y in 1..h - 1 {
        // runs of 16 pixels that hold no seed are skipped (the 16 classes read as one u128)
        for x0 in (1..w - 1).step_by(16) {
            let x1 = (x0 + 16).min(w - 1);
            let run = &class[y * w + x0..y * w + x1];
            let any_seed = match <[u8; 16]>::try_from(run) {
                Ok(b) => u128::from_ne_bytes(b) & u128::from_ne_bytes([2; 16]) != 0,
                Err(_) => run.iter().any(|&c| c & 2 != 0),
            };
            if !any_seed {
                continue;
            }
            for x in x0..x1 {
                let i = y * w + x;
                if seed(i) && out[i] == 0 {
                    out[i] = 1;
                    stack.push(i);
                    while let Some(j) = stack.pop() {
                        // imageproc's neighbour set (it leaves out the pixels above and above-right)
                        for nb in [j + 1, j + w + 1, j + w, j - w - 1, j - 1, j + w - 1] {
                            // the one-pixel frame joins nothing, so neighbours stay in the image
                            if joins(nb) && out[nb] == 0 {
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

/// Rows of the blurred-across image a pipeline holds (a blurred row reads 7).
pub(super) const TMP_RING: usize = 8;
/// Rows of the blurred, magnitude and direction images a pipeline holds (each step reads 3).
pub(super) const RING: usize = 4;

/// One strip's Canny rows: each stage's latest rows in a ring, computed as the next stage
/// asks for them.
#[derive(Clone, Debug, Default)]
pub(super) struct CannyPipe {
    /// the input row being blurred across, as f32
    row: Vec<f32>,
    /// the horizontal blur, [`TMP_RING`] rows
    tmp: Vec<f32>,
    /// the vertical blur of `tmp`, [`RING`] rows
    blur: Vec<f32>,
    /// the Sobel magnitude and direction sector ([`Sector`]; 32-bit, as wide as the
    /// magnitudes, so that the selects in non-maximum suppression vectorise), [`RING`] rows
    mag: Vec<f32>,
    dir: Vec<u32>,
    /// the next row each ring computes
    next: (usize, usize, usize),
}

impl CannyPipe {
    /// The classes (see [`CannyScratch::class`]) of the rows from `y0` (at least 1) into
    /// `cls` (whole rows, none past row `h - 2`).
    pub(super) fn run(
        &mut self,
        img: &[u8],
        (w, h): (usize, usize),
        k: &[f32; 2 * CANNY_R + 1],
        (low, high): (f32, f32),
        y0: usize,
        cls: &mut [u8],
    ) {
        const R: usize = CANNY_R;
        self.row.resize(w, 0.0);
        self.tmp.resize(TMP_RING * w, 0.0);
        self.blur.resize(RING * w, 0.0);
        self.mag.resize(RING * w, 0.0);
        self.dir.resize(RING * w, 0);
        // the first rows the strip reads: magnitudes from the row above, blurred rows from
        // the one above that, blurred-across rows from R above that (clamped at the top)
        let first_blur = y0.saturating_sub(2);
        self.next = (first_blur.saturating_sub(R), first_blur, y0 - 1);
        let ring = |v: &[f32], n: usize, y: usize| -> std::ops::Range<usize> {
            let i = y % n;
            debug_assert!(v.len() >= (i + 1) * w);
            i * w..(i + 1) * w
        };
        for (j, crow) in cls.chunks_exact_mut(w).enumerate() {
            let y = y0 + j;
            // magnitudes up to row y + 1, each from blurred rows up to one below it, each
            // from blurred-across rows up to R below it
            while self.next.2 <= y + 1 {
                let ym = self.next.2;
                while self.next.1 <= (ym + 1).min(h - 1) {
                    let yb = self.next.1;
                    while self.next.0 <= (yb + R).min(h - 1) {
                        let yt = self.next.0;
                        let o = ring(&self.tmp, TMP_RING, yt);
                        let row = &mut self.row[..w];
                        widen_row(&img[yt * w..(yt + 1) * w], row);
                        blur_h_row(row, k, &mut self.tmp[o]);
                        self.next.0 += 1;
                    }
                    let tmp = &self.tmp;
                    let src: [&[f32]; 2 * R + 1] = std::array::from_fn(|t| {
                        let yy = (yb + t).saturating_sub(R).min(h - 1);
                        &tmp[ring(tmp, TMP_RING, yy)]
                    });
                    let o = ring(&self.blur, RING, yb);
                    blur_v_row(src, k, &mut self.blur[o]);
                    self.next.1 += 1;
                }
                let b = &self.blur;
                let row = |yy: usize| &b[ring(b, RING, yy)];
                let rows = [row(ym.saturating_sub(1)), row(ym), row((ym + 1).min(h - 1))];
                let o = ring(&self.mag, RING, ym);
                sobel_row(rows, &mut self.dir[o.clone()], &mut self.mag[o]);
                self.next.2 += 1;
            }
            let nn = w - 2;
            let m = &self.mag;
            let (up, mid, down) = (
                &m[ring(m, RING, y - 1)],
                &m[ring(m, RING, y)],
                &m[ring(m, RING, y + 1)],
            );
            let dir = &self.dir[ring(m, RING, y)];
            nms_row(
                [&up[..nn], &up[1..nn + 1], &up[2..nn + 2]],
                [&mid[..nn], &mid[1..nn + 1], &mid[2..nn + 2]],
                [&down[..nn], &down[1..nn + 1], &down[2..nn + 2]],
                &dir[1..1 + nn],
                (low, high),
                &mut crow[1..1 + nn],
            );
            crow[0] = 0;
            crow[w - 1] = 0;
        }
    }
}

/// Canny's half-width of the Gaussian kernel (imageproc's, for sigma 1.4).
pub(super) const CANNY_R: usize = 3;

/// imageproc's f32 -> u8 clamp (truncation) as f32; the blurred values are never NaN.
#[inline(always)]
pub(super) fn trunc_u8(v: f32) -> f32 {
    v.clamp(0.0, 255.0).trunc()
}

crate::features::kernels::vectorised! {
    /// A row of bytes as f32 (compiled for AVX-512 and AVX2 too, chosen by `TERRAMEM_SIMD` and the CPU).
    pub(super) fn widen_row(src: &[u8], dst: &mut [f32]) {
        for (f, &v) in dst.iter_mut().zip(src) {
            *f = f32::from(v);
        }
    }
}

crate::features::kernels::vectorised! {
    /// Canny's horizontal blur of one row (borders clamped), each sum taken in imageproc's order,
    /// so the values are bit-identical; the interior as shifted slices (vectorises).
    pub(super) fn blur_h_row(row: &[f32], k: &[f32; 2 * CANNY_R + 1], o: &mut [f32]) {
        const R: usize = CANNY_R;
        let w = row.len();
        let edge = |x: usize| {
            let mut acc = 0.0f32;
            for (j, kv) in k.iter().enumerate() {
                acc += kv * row[(x + j).saturating_sub(R).min(w - 1)];
            }
            trunc_u8(acc)
        };
        if w > 2 * R {
            // each output's taps summed in a register (one store per pixel, not one per tap)
            for (ov, win) in o[R..w - R].iter_mut().zip(row.windows(2 * R + 1)) {
                let mut acc = 0.0f32;
                for (kv, v) in k.iter().zip(win) {
                    acc += kv * v;
                }
                *ov = trunc_u8(acc);
            }
            for (x, ov) in o.iter_mut().enumerate().take(R) {
                *ov = edge(x);
            }
            for (x, ov) in o.iter_mut().enumerate().skip(w - R) {
                *ov = edge(x);
            }
        } else {
            for (x, ov) in o.iter_mut().enumerate() {
                *ov = edge(x);
            }
        }
    }
}

crate::features::kernels::vectorised! {
    /// Canny's vertical blur of one row from the `2R + 1` source rows (clamped at the borders by
    /// the caller), in imageproc's order.
    pub(super) fn blur_v_row(
        src: [&[f32]; 2 * CANNY_R + 1],
        k: &[f32; 2 * CANNY_R + 1],
        o: &mut [f32],
    ) {
        let n = o.len();
        let src: [&[f32]; 2 * CANNY_R + 1] = std::array::from_fn(|j| &src[j][..n]);
        // each output's taps summed in a register (one store per pixel, not one per tap)
        for (i, ov) in o.iter_mut().enumerate() {
            let mut acc = 0.0f32;
            for (s, kv) in src.iter().zip(k) {
                acc += s[i] * kv;
            }
            *ov = trunc_u8(acc);
        }
    }
}

/// The gradient direction quantised as non-maximum suppression uses it: the neighbours
/// across the edge are left and right (`Horizontal`: the gradient within 22.5 degrees of the
/// x axis), above and below (`Vertical`: within 22.5 degrees of the y axis), or on a
/// diagonal, down-right and up-left where gx and gy have the same sign (`Same`), else
/// down-left and up-right (`Opposite`). Stored as its `u32` value.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u32)]
pub(super) enum Sector {
    Horizontal = 0,
    Vertical = 1,
    Same = 2,
    Opposite = 3,
}

/// The [`Sector`] of the gradient `(x, y)`, as its `u32` value.
#[inline(always)]
pub(super) fn sector(x: f32, y: f32) -> u32 {
    const TAN_22_5: f32 = 0.414_213_57;
    const TAN_67_5: f32 = 2.414_213_6;
    let (ax, ay) = (x.abs(), y.abs());
    let sector = if ay < TAN_22_5 * ax {
        Sector::Horizontal
    } else if ay >= TAN_67_5 * ax {
        Sector::Vertical
    } else if (x > 0.0) == (y > 0.0) {
        Sector::Same
    } else {
        Sector::Opposite
    };
    sector as u32
}

crate::features::kernels::vectorised! {
    /// 3x3 Sobel gradients of one row from the rows above, at and below (`rows`, clamped at the
    /// image's top and bottom by the caller; columns clamped here): their magnitude into `mr`
    /// and their [`Sector`] into `dr`. gx, gy are integers <= 1020 in magnitude, so
    /// `sqrt(gx^2 + gy^2)` is exact to f32 rounding, as imageproc's `hypot`.
    pub(super) fn sobel_row(rows: [&[f32]; 3], dr: &mut [u32], mr: &mut [f32]) {
        let [rm, rc, rp] = rows;
        let w = rc.len();
        // interior: no clamping, slices walked in step (vectorises)
        for x in 1..w - 1 {
            let gx = (rm[x + 1] - rm[x - 1]) + 2.0 * (rc[x + 1] - rc[x - 1]) + (rp[x + 1] - rp[x - 1]);
            let gy = (rp[x - 1] - rm[x - 1]) + 2.0 * (rp[x] - rm[x]) + (rp[x + 1] - rm[x + 1]);
            dr[x] = sector(gx, gy);
            mr[x] = (gx * gx + gy * gy).sqrt();
        }
        for x in [0, w - 1] {
            let (xm, xp) = (x.saturating_sub(1), (x + 1).min(w - 1));
            let gx = (rm[xp] - rm[xm]) + 2.0 * (rc[xp] - rc[xm]) + (rp[xp] - rp[xm]);
            let gy = (rp[xm] - rm[xm]) + 2.0 * (rp[x] - rm[x]) + (rp[xp] - rm[xp]);
            dr[x] = sector(gx, gy);
            mr[x] = (gx * gx + gy * gy).sqrt();
        }
    }
}

crate::features::kernels::vectorised! {
    /// Non-maximum suppression of one row: `up`, `mid`, `down` are the magnitude rows above, at
    /// and below, each as the slices starting one left of, at and one right of the output pixels;
    /// `dir` the gradients' [`Sector`]s at the output pixels. A pixel keeps its magnitude `t` if
    /// it is at least `low` and at least both neighbours across its gradient direction, else `t`
    /// is 0; written as its class (see [`CannyScratch::class`]) for `(low, high)`. Compiled for
    /// AVX-512 and AVX2 too, chosen by `TERRAMEM_SIMD` and the CPU.
    pub(super) fn nms_row(
        up: [&[f32]; 3],
        mid: [&[f32]; 3],
        down: [&[f32]; 3],
        dir: &[u32],
        (low, high): (f32, f32),
        out: &mut [u8],
    ) {
        // a suppressed pixel (t = 0) joins nothing, and is a seed only when high <= 0
        let zero = ((0.0 >= high) as u8) << 1;
        let n = out.len();
        let (ul, uc, ur) = (&up[0][..n], &up[1][..n], &up[2][..n]);
        let (ml, mc, mr) = (&mid[0][..n], &mid[1][..n], &mid[2][..n]);
        let (dl, dc, dr) = (&down[0][..n], &down[1][..n], &down[2][..n]);
        let dir = &dir[..n];
        for i in 0..n {
            let g = mc[i];
            let d = dir[i];
            // every neighbour loaded, then chosen (choosing the address instead does not
            // vectorise)
            let [ul, uc, ur, ml, mr, dl, dc, dr] =
                [ul[i], uc[i], ur[i], ml[i], mr[i], dl[i], dc[i], dr[i]];
            let same = d == Sector::Same as u32;
            let (d1, d2) = (if same { dr } else { dl }, if same { ul } else { ur });
            let vertical = d == Sector::Vertical as u32;
            let (v1, v2) = (
                if vertical { uc } else { d1 },
                if vertical { dc } else { d2 },
            );
            let horizontal = d == Sector::Horizontal as u32;
            let (c1, c2) = (
                if horizontal { ml } else { v1 },
                if horizontal { mr } else { v2 },
            );
            // kept, t = g >= low: it joins when g > 0
            let kept = (((g >= high) as u8) << 1) | (g > 0.0) as u8;
            out[i] = if g >= low && g >= c1 && g >= c2 {
                kept
            } else {
                zero
            };
        }
    }
}
