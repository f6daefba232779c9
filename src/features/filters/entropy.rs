//! Local entropy of a quantised plane over square windows: column histograms slid along the
//! rows, with the portable kernel and the AVX-512 paths' dispatch.

use crate::features::filters::Rect;
/// A quantised plane: `q` holds `w * h` bins (row-major), each in `0..levels`.
#[derive(Clone, Copy, Debug)]
pub struct QuantPlane<'a> {
    pub q: &'a [u8],
    pub w: usize,
    pub h: usize,
    pub levels: usize,
}

/// Fixed-point scale of the `c log2 c` table: sums of table entries are exact integers, so the
/// running sum never drifts and its add chain is a 1-cycle integer add. Each entry is rounded
/// to 2^-31, so `sum c log2 c / n` is off by at most 2^-31 < 4.7e-10 (a window has at most n
/// nonzero bins). 2^30 keeps the entries of counts below 128 under 2^40 (five bytes), which the
/// AVX-512 byte-plane path needs.
pub(super) const CLOGC_SCALE: f64 = 1_073_741_824.0; // 2^30

/// Size of the fixed-point tables: counts are at most `255 * 255 < 2^16` (windows up to 255),
/// so a table index masked to 16 bits never leaves the table and needs no bounds check.
pub(super) const TABLE: usize = 1 << 16;

/// A table of [`TABLE`] zeros, allocated on the heap directly (`Box::new([0; TABLE])` builds
/// the 512 KiB array on the stack first in unoptimised builds, which overflowed test threads'
/// stacks).
pub(super) fn zeroed_table<T: Copy + Default>() -> Box<[T; TABLE]> {
    match vec![T::default(); TABLE].into_boxed_slice().try_into() {
        Ok(table) => table,
        Err(_) => unreachable!("a vec of TABLE elements is a [T; TABLE]"),
    }
}

/// Reusable buffers for [`local_entropy`].
#[derive(Clone, Debug)]
pub struct EntropyScratch {
    /// `round(c log2(c) 2^30)` for `c = 0..filled` (zero beyond), `(TABLE,)`.
    clogc: Box<[i64; TABLE]>,
    /// `clogc[c + 1] - clogc[c]` (one load per pixel added), `(TABLE,)`.
    up: Box<[i64; TABLE]>,
    /// `log2(n)` as `clogc[n] / (n 2^30)` for `n = 0..filled` (`log2 0` stored as 0, never
    /// used), `(TABLE,)`.
    log2n: Box<[f64; TABLE]>,
    /// `1 / (n 2^30)` for `n = 0..filled`, `(TABLE,)`.
    inv_n: Box<[f64; TABLE]>,
    /// Entries of the tables filled so far.
    filled: usize,
    /// Column histograms `(w, levels)`.
    col: Vec<u32>,
    /// The quantised plane transposed, `(w, h)`: a column's pixels are contiguous.
    qt: Vec<u8>,
    /// Column histograms as bytes, for the AVX-512 path.
    cols8: crate::features::kernels::entropy::ByteColumns,
    /// Column histograms of the AVX-512 path for large windows.
    cols16: Vec<[u16; 32]>,
    /// The AVX-512 byte-plane paths' table (built once the table has its first 128 entries).
    planes: Option<Box<crate::features::kernels::entropy::BytePlanes>>,
    /// The band the AVX-512 column histograms were left at, for [`local_entropy_band`].
    follow: Option<Follow>,
}

/// Where [`local_entropy_band`] left the column histograms: for which computation, the next
/// row, and the rows held.
#[derive(Clone, Copy, Debug)]
pub(super) struct Follow {
    key: BandKey,
    next_y: usize,
    held: (usize, usize),
}

/// What column histograms left by one band are good for: the plane (its address and shape),
/// the window, the columns of the band and the path.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) struct BandKey {
    plane: (usize, usize, usize, usize),
    r: usize,
    x: (usize, usize),
    wide: bool,
}

impl BandKey {
    pub(super) fn new(plane: QuantPlane<'_>, r: usize, rect: Rect, wide: bool) -> Self {
        BandKey {
            plane: (plane.q.as_ptr() as usize, plane.w, plane.h, plane.levels),
            r,
            x: (rect.x0, rect.x1),
            wide,
        }
    }
}

impl Default for EntropyScratch {
    fn default() -> Self {
        Self::new()
    }
}

impl EntropyScratch {
    pub fn new() -> Self {
        EntropyScratch {
            clogc: zeroed_table(),
            up: zeroed_table(),
            log2n: zeroed_table(),
            inv_n: zeroed_table(),
            filled: 0,
            col: Vec::new(),
            qt: Vec::new(),
            cols8: Default::default(),
            cols16: Vec::new(),
            planes: None,
            follow: None,
        }
    }

    /// Forgets the band [`local_entropy_band`] left off at: the next call starts afresh. Call
    /// it whenever the plane's contents change (a new frame in the same buffer).
    pub fn forget(&mut self) {
        self.follow = None;
    }
    /// The AVX-512 paths' input over this scratch's tables, with its byte and u16 column
    /// buffers.
    /// (Continuing the band [`Self::follow`] left, when it is the one above `rect`: same plane,
    /// window, columns and path.)
    pub(super) fn avx512_parts<'a>(
        &'a mut self,
        plane: QuantPlane<'a>,
        r: usize,
        rect: Rect,
        wide: bool,
    ) -> (
        crate::features::kernels::entropy::Input<'a>,
        &'a crate::features::kernels::entropy::BytePlanes,
        &'a mut crate::features::kernels::entropy::ByteColumns,
        &'a mut Vec<[u16; 32]>,
    ) {
        let key = BandKey::new(plane, r, rect, wide);
        let held = self
            .follow
            .take()
            .filter(|f| f.key == key && f.next_y == rect.y0)
            .map(|f| f.held);
        let EntropyScratch {
            clogc,
            log2n,
            inv_n,
            cols8,
            cols16,
            planes,
            ..
        } = self;
        let planes = planes.get_or_insert_with(|| {
            Box::new(crate::features::kernels::entropy::byte_planes(&clogc[..]))
        });
        let inp = crate::features::kernels::entropy::Input {
            plane,
            r,
            rect,
            clogc: &clogc[..],
            log2n: &log2n[..],
            inv_n: &inv_n[..],
            held,
        };
        (inp, planes, cols8, cols16)
    }

    /// Records where an AVX-512 path left the column histograms (`held`, from its return).
    pub(super) fn left_at(
        &mut self,
        plane: QuantPlane<'_>,
        r: usize,
        rect: Rect,
        wide: bool,
        held: Option<(usize, usize)>,
    ) {
        self.follow = held.map(|held| Follow {
            key: BandKey::new(plane, r, rect, wide),
            next_y: rect.y1,
            held,
        });
    }

    pub(super) fn prepare(&mut self, max_count: usize, w: usize, levels: usize) {
        // at least the 128 entries the byte planes take
        let m = (max_count.max(127) + 2).min(TABLE);
        if self.filled < m {
            let clogc = |c: usize| {
                if c == 0 {
                    0
                } else {
                    (c as f64 * (c as f64).log2() * CLOGC_SCALE).round() as i64
                }
            };
            for c in self.filled..m {
                self.clogc[c] = clogc(c);
                self.up[c] = clogc(c + 1) - clogc(c);
                self.inv_n[c] = if c == 0 {
                    0.0
                } else {
                    1.0 / (c as f64 * CLOGC_SCALE)
                };
                // log2 c as the table has it (within 2^-31 of it): a window of one bin, whose
                // s is `clogc[n]`, then gives exactly 0
                self.log2n[c] = self.clogc[c] as f64 * self.inv_n[c];
            }
            self.filled = m;
        }
        self.col.clear();
        self.col.resize(w * levels, 0);
    }
}

/// Local Shannon entropy in bits, `-sum p log2 p` over the histogram of the quantised plane
/// `q` (`w * h` bins in `0..levels`) in the `(2r+1) x (2r+1)` window (clipped), for every
/// pixel of `rect`, into `out`. Windows up to 255 pixels (`r <= 127`; larger `r` is clamped).
///
/// The window histogram slides along each row and the entropy is kept incrementally through
/// `s = sum c log2 c` (a fixed-point table lookup per changed bin), with `H = log2 n - s / n`.
/// Two update paths, picked by window height: for short windows (`2 (2r+1) <= levels`) the
/// columns that enter and leave are added pixel by pixel from a transposed copy of the plane
/// (O(window height) per pixel); for tall windows per-column histograms are kept (each moves
/// down one row per output row) and the window changes by their difference, O(levels) per
/// pixel whatever the window size.
///
/// Two AVX-512 paths give the same values bit for bit: on CPUs with AVX-512 VBMI and IFMA,
/// windows of at most 127 pixels with at most 64 levels (the defaults: 5x5 and 11x11, 32
/// levels) sum the table by byte-plane lookups; larger windows with at most 32 levels (13x13
/// and up) keep u16 column histograms, look up their counts below 128 by byte planes (with
/// AVX-512 VBMI, VBMI2 and IFMA) and gather the table entries of the others (all of them with
/// AVX-512 BW alone).
/// [`local_entropy_portable`] is the path for everything else.
pub fn local_entropy(
    plane: QuantPlane<'_>,
    r: usize,
    rect: Rect,
    scratch: &mut EntropyScratch,
    out: &mut [f64],
) {
    scratch.forget();
    local_entropy_band(plane, r, rect, scratch, out);
    scratch.forget();
}

/// [`local_entropy`] for a plane computed band by band, top to bottom: when `rect` starts
/// on the row after the last call's `rect` (with the same plane, `r` and columns), the
/// AVX-512 paths go on with the column histograms that call left, instead of filling them
/// again from the window's `2r+1` rows. The values are the same bits either way. Call
/// [`EntropyScratch::forget`] whenever the plane's contents change.
pub fn local_entropy_band(
    plane: QuantPlane<'_>,
    r: usize,
    rect: Rect,
    scratch: &mut EntropyScratch,
    out: &mut [f64],
) {
    let r = r.min(127);
    let side = 2 * r + 1;
    use crate::features::kernels::entropy::{self as avx512, Path};
    match avx512::path(side * side, plane.levels) {
        Some(Path::BytePlanes) => {
            scratch.prepare(127, 0, plane.levels);
            let (inp, planes, cols, _) = scratch.avx512_parts(plane, r, rect, false);
            let held = avx512::local_entropy(inp, planes, cols, out);
            scratch.left_at(plane, r, rect, false, held);
        }
        Some(Path::Gather) => local_entropy_gather(plane, r, rect, scratch, true, out),
        None => {
            scratch.forget();
            local_entropy_portable(plane, r, rect, scratch, out)
        }
    }
}

/// The AVX-512 gather path of [`local_entropy`]; call only where
/// `kernels::entropy::path` gives a path.
pub(super) fn local_entropy_gather(
    plane: QuantPlane<'_>,
    r: usize,
    rect: Rect,
    scratch: &mut EntropyScratch,
    bytes: bool,
    out: &mut [f64],
) {
    let side = 2 * r + 1;
    scratch.prepare(side * side, 0, plane.levels);
    let (inp, planes, _, cols) = scratch.avx512_parts(plane, r, rect, true);
    let held = crate::features::kernels::entropy::local_entropy_wide(inp, planes, cols, bytes, out);
    scratch.left_at(plane, r, rect, true, held);
}

/// [`local_entropy`] without the vector path, on any CPU.
pub fn local_entropy_portable(
    plane: QuantPlane<'_>,
    r: usize,
    rect: Rect,
    scratch: &mut EntropyScratch,
    out: &mut [f64],
) {
    let QuantPlane { q, w, h, levels } = plane;
    let ow = rect.width();
    if ow == 0 || rect.height() == 0 {
        return;
    }
    let r = r.min(127);
    let side = 2 * r + 1;
    let use_columns = 2 * side > levels;
    scratch.prepare(side * side, if use_columns { w } else { 0 }, levels);
    let EntropyScratch {
        clogc,
        up,
        log2n,
        inv_n,
        col,
        qt,
        ..
    } = scratch;
    let (t, up, log2n, inv_n) = (&**clogc, &**up, &**log2n, &**inv_n);
    let ix = |c: u32| (c as usize) & (TABLE - 1);
    let mut win = [0u32; 256];
    // columns that the windows of `rect` touch
    let cx0 = rect.x0.saturating_sub(r);
    let cx1 = (rect.x1 + r).min(w);
    if !use_columns {
        // the plane transposed, over the rows the windows of `rect` reach only (the rest of
        // `qt` is never read)
        qt.resize(w * h, 0);
        let (ry0, ry1) = (rect.y0.saturating_sub(r), (rect.y1 + r).min(h));
        for (y, qrow) in q.chunks_exact(w).enumerate().take(ry1).skip(ry0) {
            for (x, &b) in qrow.iter().enumerate().take(cx1).skip(cx0) {
                qt[x * h + y] = b;
            }
        }
    }
    // 2 side pixel updates a step (each waiting on the last when they hit one bin) against 32
    // independent loads: the byte columns from 9×9 up (11×11: 5.3-5.5 against 6.1 ms for
    // ent11_mean on AVX2, 5.9 against 6.4 ms portable; 5×5 was slower by them)
    if side >= 9 && side * side <= BYTE_COUNTS_MAX && levels <= BYTE_BINS {
        let byte_table: &[i64; 256] = match t[..256].try_into() {
            Ok(b) => b,
            Err(_) => unreachable!("TABLE holds at least 256 entries"),
        };
        by_byte_columns(plane, r, rect, byte_table, log2n, inv_n, out);
        return;
    }
    let (mut hist_ya, mut hist_yb) = (0usize, 0usize); // rows held in column histograms
    for y in rect.y0..rect.y1 {
        let ya = y.saturating_sub(r);
        let yb = (y + r + 1).min(h);
        if use_columns {
            let (from_a, from_b) = if y == rect.y0 {
                (ya, ya)
            } else {
                (hist_ya, hist_yb)
            };
            for yy in from_a..ya {
                let qrow = &q[yy * w + cx0..yy * w + cx1];
                for (cs, &b) in col[cx0 * levels..].chunks_exact_mut(levels).zip(qrow) {
                    cs[b as usize] -= 1;
                }
            }
            for yy in from_b..yb {
                let qrow = &q[yy * w + cx0..yy * w + cx1];
                for (cs, &b) in col[cx0 * levels..].chunks_exact_mut(levels).zip(qrow) {
                    cs[b as usize] += 1;
                }
            }
            hist_ya = ya;
            hist_yb = yb;
        }
        let hy = (yb - ya) as u32;
        // first window of the row
        win.iter_mut().for_each(|c| *c = 0);
        let xa = rect.x0.saturating_sub(r);
        let xb = (rect.x0 + r + 1).min(w);
        for yy in ya..yb {
            for &b in &q[yy * w + xa..yy * w + xb] {
                win[b as usize] += 1;
            }
        }
        let mut s: i64 = win.iter().map(|&c| t[ix(c)]).sum();
        let mut ncols = (xb - xa) as u32;
        let orow = &mut out[(y - rect.y0) * ow..(y - rect.y0 + 1) * ow];
        for (i, o) in orow.iter_mut().enumerate() {
            let x = rect.x0 + i;
            if i > 0 {
                let add = x + r; // column entering
                let rem = x as isize - r as isize - 1; // column leaving
                if use_columns {
                    let wl = &mut win[..levels];
                    let ca = (add < w).then(|| &col[add * levels..(add + 1) * levels]);
                    let cr = (rem >= 0)
                        .then(|| &col[rem as usize * levels..(rem as usize + 1) * levels]);
                    s = slide_by_columns(wl, ca, cr, &mut ncols, t);
                } else {
                    let cr = (rem >= 0).then(|| {
                        let s0 = rem as usize * h;
                        &qt[s0 + ya..s0 + yb]
                    });
                    let ca = (add < w).then(|| &qt[add * h + ya..add * h + yb]);
                    slide_by_pixels(&mut win, ca, cr, &mut ncols, &mut s, up);
                }
            }
            let n = ix(ncols * hy);
            *o = (log2n[n] - s as f64 * inv_n[n]).max(0.0);
        }
    }
}

/// Windows of at most this many pixels keep byte counts ([`by_byte_columns`]).
const BYTE_COUNTS_MAX: usize = 255;
/// Levels the byte column histograms hold.
const BYTE_BINS: usize = 32;

crate::features::kernels::vectorised! {
    /// The window histogram moved one column right by byte column histograms (`ca` entering,
    /// `cr` leaving; 32 byte lanes), and `s = sum c log2 c` summed afresh over its bins: 32
    /// independent table loads, where adding pixel by pixel made each update wait on the last
    /// (compiled for AVX2 and AVX-512 too).
    fn slide_bytes(win: &mut [u8; BYTE_BINS], ca: &[u8; BYTE_BINS], cr: &[u8; BYTE_BINS], t: &[i64; 256]) -> i64 {
        for ((w, &a), &b) in win.iter_mut().zip(ca).zip(cr) {
            *w = w.wrapping_add(a).wrapping_sub(b);
        }
        let mut acc = [0i64; 4];
        for c4 in win.chunks_exact(4) {
            for (a, &c) in acc.iter_mut().zip(c4) {
                *a += t[c as usize];
            }
        }
        acc.iter().sum()
    }
}

/// [`local_entropy_portable`] for windows of at most [`BYTE_COUNTS_MAX`] pixels and at most
/// [`BYTE_BINS`] levels (the defaults: 5×5 and 11×11, 32 levels): each column keeps its
/// histogram over the window's rows in bytes (a 640-pixel row's columns fit in 20 KiB), moved
/// down a row at a time; the window's moves right by a whole column entering and one leaving,
/// and `s` is summed afresh from the table, an exact integer as on every path, so the values
/// are the same bits.
fn by_byte_columns(
    plane: QuantPlane<'_>,
    r: usize,
    rect: Rect,
    t: &[i64; 256],
    log2n: &[f64; TABLE],
    inv_n: &[f64; TABLE],
    out: &mut [f64],
) {
    let QuantPlane { q, w, h, .. } = plane;
    let ix = |c: u32| (c as usize) & (TABLE - 1);
    let ow = rect.width();
    let cx0 = rect.x0.saturating_sub(r);
    let cx1 = (rect.x1 + r).min(w);
    let mut cols = vec![[0u8; BYTE_BINS]; cx1 - cx0];
    let zero = [0u8; BYTE_BINS];
    let (mut held_a, mut held_b) = (0usize, 0usize);
    for y in rect.y0..rect.y1 {
        let ya = y.saturating_sub(r);
        let yb = (y + r + 1).min(h);
        let (from_a, from_b) = if y == rect.y0 {
            (ya, ya)
        } else {
            (held_a, held_b)
        };
        for yy in from_a..ya {
            for (c, &b) in cols.iter_mut().zip(&q[yy * w + cx0..yy * w + cx1]) {
                c[b as usize] -= 1;
            }
        }
        for yy in from_b.max(ya)..yb {
            for (c, &b) in cols.iter_mut().zip(&q[yy * w + cx0..yy * w + cx1]) {
                c[b as usize] += 1;
            }
        }
        (held_a, held_b) = (ya, yb);
        let hy = (yb - ya) as u32;
        // the row's first window, from its columns
        let xa = rect.x0.saturating_sub(r);
        let xb = (rect.x0 + r + 1).min(w);
        let mut win = [0u8; BYTE_BINS];
        for c in &cols[xa - cx0..xb - cx0] {
            for (wb, &cb) in win.iter_mut().zip(c) {
                *wb += cb;
            }
        }
        let mut s = slide_bytes(&mut win, &zero, &zero, t);
        let mut ncols = (xb - xa) as u32;
        let orow = &mut out[(y - rect.y0) * ow..(y - rect.y0 + 1) * ow];
        for (i, o) in orow.iter_mut().enumerate() {
            let x = rect.x0 + i;
            if i > 0 {
                let add = x + r; // column entering
                let rem = x as isize - r as isize - 1; // column leaving
                let ca = if add < w {
                    &cols[add - cx0]
                } else {
                    ncols -= 1;
                    &zero
                };
                let cr = if rem >= 0 {
                    &cols[rem as usize - cx0]
                } else {
                    ncols += 1;
                    &zero
                };
                s = slide_bytes(&mut win, ca, cr, t);
            }
            let n = ix(ncols * hy);
            *o = (log2n[n] - s as f64 * inv_n[n]).max(0.0);
        }
    }
}

/// The window histogram `win` (`levels` bins) moved one column right by whole column
/// histograms (`ca` entering, `cr` leaving; a vectorisable loop), and `s = sum c log2 c`
/// summed afresh over its bins from the table `t` (an integer sum: exact).
#[inline(always)]
fn slide_by_columns(
    wl: &mut [u32],
    ca: Option<&[u32]>,
    cr: Option<&[u32]>,
    ncols: &mut u32,
    t: &[i64; TABLE],
) -> i64 {
    let ix = |c: u32| (c as usize) & (TABLE - 1);
    // the window histogram moves by whole columns (a vectorisable loop),
    // then `s` is summed afresh over the bins (integer sum: exact)
    match (ca, cr) {
        (Some(ca), Some(cr)) => {
            for ((wc, &a), &b) in wl.iter_mut().zip(ca).zip(cr) {
                *wc = *wc + a - b;
            }
        }
        (Some(ca), None) => {
            for (wc, &a) in wl.iter_mut().zip(ca) {
                *wc += a;
            }
            *ncols += 1;
        }
        (None, Some(cr)) => {
            for (wc, &b) in wl.iter_mut().zip(cr) {
                *wc -= b;
            }
            *ncols -= 1;
        }
        (None, None) => {}
    }
    let mut acc = [0i64; 4];
    let mut quads = wl.chunks_exact(4);
    for c4 in &mut quads {
        for (a, &c) in acc.iter_mut().zip(c4) {
            *a += t[ix(c)];
        }
    }
    acc.iter().sum::<i64>() + quads.remainder().iter().map(|&c| t[ix(c)]).sum::<i64>()
}

/// The window histogram `win` moved one column right pixel by pixel (`ca` the entering
/// column's values, `cr` the leaving one's, from the transposed plane), `s` updated by the
/// increments `up` as each count changes.
#[inline(always)]
fn slide_by_pixels(
    win: &mut [u32; 256],
    ca: Option<&[u8]>,
    cr: Option<&[u8]>,
    ncols: &mut u32,
    s: &mut i64,
    up: &[i64; TABLE],
) {
    let ix = |c: u32| (c as usize) & (TABLE - 1);
    match (ca, cr) {
        (Some(ca), Some(cr)) => {
            // remove before add, so counts never exceed the window area
            for (&ba, &br) in ca.iter().zip(cr) {
                let c = win[br as usize];
                *s -= up[ix(c.wrapping_sub(1))];
                win[br as usize] = c - 1;
                let c = win[ba as usize];
                *s += up[ix(c)];
                win[ba as usize] = c + 1;
            }
        }
        (Some(ca), None) => {
            for &ba in ca {
                let c = win[ba as usize];
                *s += up[ix(c)];
                win[ba as usize] = c + 1;
            }
            *ncols += 1;
        }
        (None, Some(cr)) => {
            for &br in cr {
                let c = win[br as usize];
                *s -= up[ix(c.wrapping_sub(1))];
                win[br as usize] = c - 1;
            }
            *ncols -= 1;
        }
        (None, None) => {}
    }
}
