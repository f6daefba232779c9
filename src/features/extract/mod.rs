//! `FeatureExtractor`: one frame + ROI -> a `ChipGrid` of chip boxes and their feature vectors
//! `(n_chips, n_features)`; and `Normalization` (z-score) of feature matrices.
//!
//! Per frame: L*a*b* (only the planes needed) over the *work rectangle* (the chips' area
//! grown by the largest window radius, plus 8 px for Canny's own blur and gradient when edges
//! are suppressed, clipped to the frame), with Canny's grey levels and the quantised L* made
//! from each row of L* as it is computed; Canny and its edge mask over the whole rectangle;
//! then, one *band* (row of chips) at a time, the band's texture images, its edge weights
//! (the mask dilated by each window) and its chips' statistics, so that the statistics read
//! values still in cache. Bands are split into contiguous runs, one per rayon worker. The
//! integral images for the std texture roll down with the bands on one worker (only the rows
//! in reach are held, in cache) and are built whole beside Canny on more; every row is
//! computed the same way, so the features do not depend on the number of workers (tested).
//!
//! The hot loops are compiled for baseline x86-64, AVX2 and AVX-512 and chosen by
//! `TERRAMEM_SIMD` and the CPU (`kernels::vectorised!`), or written out in intrinsics beside a
//! portable loop (`kernels`); every path does the same IEEE
//! operations in the same order (Rust never fuses a multiply and an add by itself), so they
//! give the same values. Because windows are clipped to the frame (not to the ROI) and the
//! work rectangle holds every pixel a chip pixel's window reaches, the texture values equal
//! those of the filter run on the whole frame, with two exceptions. The std images' square
//! roots are taken in f32 (of the f64 variances, within 2^-23 of the f64 roots; see
//! [`super::filters::Root`]): the chip statistics are f32. And Canny
//! ([`super::filters::canny`], a buffer-reusing copy of imageproc's): it runs on the work
//! rectangle, so a weak edge whose hysteresis link to a strong edge lies outside it is lost.
//! `bright` and `grad` are computed on the whole frame (equalisation is a whole-frame step).

mod chip_stats;
use crate::features::kernels::quantize::grey_levels;
mod normalize;
use super::color::LabLut;
use super::filters::{
    canny, lane_sum, local_entropy_band, quantize, CannyScratch, EntropyScratch, Integral,
    MaskDilation, QuantPlane, Rect, Root,
};
use super::params::{FeatureConfig, FeatureImage, FeatureSpec};
use crate::geometry::chips::{chip_grid_into, ChipBox, Roi};

use crate::features::extract::chip_stats::{chip_stat, copy_rect};
use crate::features::kernels::chip_sums::ChipRows;
use image::RgbImage;
use ndarray::Array2;
pub use normalize::{Normalization, STD_FLOOR};
use rayon::prelude::*;
use thiserror::Error;

/// Errors from extraction and normalisation.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum FeatureError {
    #[error("features error: ROI {roi:?} does not fit in a {width}x{height} frame")]
    RoiOutOfFrame { roi: Roi, width: u32, height: u32 },
    #[error("features error: feature matrix has {got} columns, normalisation expects {expected}")]
    ShapeMismatch { expected: usize, got: usize },
}

/// The chips of one frame and their features.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ChipGrid {
    boxes: Vec<ChipBox>,
    /// `(n_chips, n_features)`, rows in the order of `boxes`.
    features: Array2<f32>,
}

impl ChipGrid {
    pub fn boxes(&self) -> &[ChipBox] {
        &self.boxes
    }
    /// `(n_chips, n_features)`.
    pub fn features(&self) -> &Array2<f32> {
        &self.features
    }
    pub fn len(&self) -> usize {
        self.boxes.len()
    }
    pub fn is_empty(&self) -> bool {
        self.boxes.is_empty()
    }
    /// Moves the parts out: `(boxes, features (n_chips, n_features))`.
    pub fn into_parts(self) -> (Vec<ChipBox>, Array2<f32>) {
        (self.boxes, self.features)
    }
}

/// Which plane a feature reads.
#[derive(Clone, Copy, Debug)]
enum PlaneRef {
    Simple(usize),
    Std(usize),
    Ent(usize),
}

#[derive(Debug)]
struct SimplePlane {
    image: FeatureImage,
    values: Vec<f64>,
}

#[derive(Debug)]
struct StdPlane {
    rx: usize,
    ry: usize,
}

#[derive(Debug)]
struct EntPlane {
    r: usize,
}

/// Computes chip features for frames; holds buffers reused from frame to frame.
///
/// ```
/// use terramem::features::{FeatureExtractor, FeatureParams, Roi};
/// let config = FeatureParams::new().feature_names(&["paper"]).check().unwrap();
/// let mut fx = FeatureExtractor::new(config);
/// let frame = image::RgbImage::from_pixel(320, 240, image::Rgb([90, 120, 60]));
/// let grid = fx.extract(&frame, Roi::paper_crop(320, 240)).unwrap();
/// assert_eq!(grid.features().dim(), (48, 5));
/// assert!((grid.features()[[0, 1]]).abs() < 1e-6); // flat frame: no texture
/// ```
#[derive(Debug)]
pub struct FeatureExtractor {
    config: FeatureConfig,
    lut: LabLut,
    refs: Vec<PlaneRef>,
    simple: Vec<SimplePlane>,
    stds: Vec<StdPlane>,
    ents: Vec<EntPlane>,
    need_lab: [bool; 3],
    margin: usize,
    grid: ChipGrid,
    lab: [Vec<f64>; 3],
    /// the integral images of L*, whole (when more than one worker computes the bands)
    integral: Integral,
    edges: MaskDilation,
    /// 8-bit L* (`round(2.55 L*)`) as f32, work rectangle
    l8: Vec<u8>,
    /// per row of L*, the sum of its values (taken while the row is in cache), for the
    /// integral images' centring value
    l_row_sums: Vec<f64>,
    /// Canny edges (1 = edge), work rectangle
    edge_px: Vec<u8>,
    canny_sc: CannyScratch,
    quant: Vec<u8>,
    band_scratch: Vec<BandScratch>,
    /// the widest tile of a band, in pixels ([`TILE_PX`]; tests change it)
    tile_px: usize,
    /// The configuration asked for, when it divides some feature by L* (`config` is then its
    /// [`FeatureConfig::base_config`], which the planes and statistics are computed for).
    per_l: Option<PerL>,
}

/// The `/L` features: the configuration asked for, each feature's column in the base grid,
/// the column of L_mean there, and the grid handed out.
#[derive(Debug)]
struct PerL {
    config: FeatureConfig,
    cols: Vec<usize>,
    l_col: usize,
    grid: ChipGrid,
}

impl PerL {
    /// The features asked for, from the base grid's columns.
    fn fill(&mut self, base: &ChipGrid) {
        let n = base.boxes.len();
        self.grid.boxes.clone_from(&base.boxes);
        let nf = self.config.n_features();
        if self.grid.features.dim() != (n, nf) {
            self.grid.features = Array2::zeros((n, nf));
        }
        let specs = self.config.specs();
        for (mut out, row) in self
            .grid
            .features
            .rows_mut()
            .into_iter()
            .zip(base.features.rows())
        {
            let l = row[self.l_col].max(1.0);
            for ((o, &c), spec) in out.iter_mut().zip(&self.cols).zip(specs) {
                *o = if spec.per_l { row[c] / l } else { row[c] };
            }
        }
    }
}

impl FeatureExtractor {
    pub fn new(config: FeatureConfig) -> Self {
        if config.has_per_l() {
            let (base, cols, l_col) = config.base_config();
            let mut fx = Self::new(base);
            fx.per_l = Some(PerL {
                config,
                cols,
                l_col,
                grid: ChipGrid::default(),
            });
            return fx;
        }
        let mut simple: Vec<SimplePlane> = Vec::new();
        let mut stds: Vec<StdPlane> = Vec::new();
        let mut ents: Vec<EntPlane> = Vec::new();
        let mut refs = Vec::new();
        let mut need_lab = [false; 3];
        let mut radius = 0usize;
        for spec in config.specs() {
            let r = match spec.image {
                FeatureImage::Std { wx, wy } => {
                    let (rx, ry) = (wx as usize / 2, wy as usize / 2);
                    radius = radius.max(rx).max(ry);
                    need_lab[0] = true;
                    let i = stds
                        .iter()
                        .position(|p| p.rx == rx && p.ry == ry)
                        .unwrap_or_else(|| {
                            stds.push(StdPlane { rx, ry });
                            stds.len() - 1
                        });
                    PlaneRef::Std(i)
                }
                FeatureImage::Entropy { w } => {
                    let r = w as usize / 2;
                    radius = radius.max(r);
                    need_lab[0] = true;
                    let i = ents.iter().position(|p| p.r == r).unwrap_or_else(|| {
                        ents.push(EntPlane { r });
                        ents.len() - 1
                    });
                    PlaneRef::Ent(i)
                }
                img => {
                    match img {
                        FeatureImage::L => need_lab[0] = true,
                        FeatureImage::A => need_lab[1] = true,
                        FeatureImage::B => need_lab[2] = true,
                        _ => {}
                    }
                    let i = simple
                        .iter()
                        .position(|p| p.image == img)
                        .unwrap_or_else(|| {
                            simple.push(SimplePlane {
                                image: img,
                                values: Vec::new(),
                            });
                            simple.len() - 1
                        });
                    PlaneRef::Simple(i)
                }
            };
            refs.push(r);
        }
        let canny_margin = if !stds.is_empty() && config.suppress_edges() {
            8
        } else {
            0
        };
        FeatureExtractor {
            lut: LabLut::new(),
            refs,
            simple,
            stds,
            ents,
            need_lab,
            margin: radius + canny_margin,
            grid: ChipGrid::default(),
            lab: [Vec::new(), Vec::new(), Vec::new()],
            integral: Integral::new(),
            edges: MaskDilation::new(),
            l8: Vec::new(),
            l_row_sums: Vec::new(),
            edge_px: Vec::new(),
            canny_sc: CannyScratch::new(),
            quant: Vec::new(),
            band_scratch: Vec::new(),
            tile_px: TILE_PX,
            config,
            per_l: None,
        }
    }

    /// The configuration asked for.
    pub fn config(&self) -> &FeatureConfig {
        self.per_l.as_ref().map_or(&self.config, |p| &p.config)
    }

    /// Chips of `roi` (see [`super::chip_grid`]) and their feature vectors, in the order of
    /// `config().feature_names()`. Errors if the ROI does not fit in the frame. An ROI smaller
    /// than one chip gives an empty grid.
    pub fn extract(&mut self, frame: &RgbImage, roi: Roi) -> Result<&ChipGrid, FeatureError> {
        self.extract_base(frame, roi)?;
        Ok(match &mut self.per_l {
            Some(p) => {
                p.fill(&self.grid);
                &p.grid
            }
            None => &self.grid,
        })
    }

    /// The features of [`Self::config`] before any `/L` division, into `self.grid`.
    fn extract_base(&mut self, frame: &RgbImage, roi: Roi) -> Result<(), FeatureError> {
        let (fw, fh) = frame.dimensions();
        if !roi.fits(fw, fh) {
            return Err(FeatureError::RoiOutOfFrame {
                roi,
                width: fw,
                height: fh,
            });
        }
        let cs = self.config.chip_size();
        let nf = self.config.n_features();
        let (nx, ny) = chip_grid_into(roi, cs, &mut self.grid.boxes);
        let n_chips = self.grid.boxes.len();
        if self.grid.features.dim() != (n_chips, nf) {
            self.grid.features = Array2::zeros((n_chips, nf));
        }
        if n_chips == 0 {
            return Ok(());
        }
        let (fw, fh) = (fw as usize, fh as usize);
        // chips' area in frame coordinates
        let c = Rect {
            x0: roi.x0 as usize,
            y0: roi.y0 as usize,
            x1: (roi.x0 + nx * cs) as usize,
            y1: (roi.y0 + ny * cs) as usize,
        };
        let m = self.margin;
        let wr = Rect {
            x0: c.x0.saturating_sub(m),
            y0: c.y0.saturating_sub(m),
            x1: (c.x1 + m).min(fw),
            y1: (c.y1 + m).min(fh),
        };
        let (ww, wh) = (wr.width(), wr.height());
        // chips' area in work-rectangle coordinates
        let cw = Rect {
            x0: c.x0 - wr.x0,
            y0: c.y0 - wr.y0,
            x1: c.x1 - wr.x0,
            y1: c.y1 - wr.y0,
        };
        self.lab_planes(frame, wr);

        let suppress = self.config.suppress_edges();
        let (low, high) = (self.config.canny_low(), self.config.canny_high());
        // On one worker the integral images roll down the plane with the bands (in cache);
        // on more, they are built whole beside Canny, so that two workers share the load. Both
        // compute every row the same way, so the values do not depend on the worker count.
        let rolling = rayon::current_num_threads() == 1;
        let centre = self.l_centre();
        {
            let Self {
                lab,
                integral,
                edges,
                l8,
                edge_px,
                canny_sc,
                stds,
                ..
            } = self;
            let lplane = &lab[0];
            // (Canny's stages run their rows in parallel; the grey levels and the quantised
            // L* came with L*, row by row)
            rayon::join(
                || {
                    if !stds.is_empty() && suppress {
                        edge_px.resize(ww * wh, 0);
                        canny(l8, ww, wh, low, high, canny_sc, edge_px);
                        edges.build(edge_px, ww, wh);
                    }
                },
                || {
                    if !stds.is_empty() && !rolling {
                        integral.build_centred(lplane, ww, wh, centre);
                    }
                },
            );
        }
        self.two_stage_planes(frame, c);
        self.bands(c, cw, (ww, wh), nx as usize, (rolling, centre));
        Ok(())
    }

    /// L*, a*, b* (as needed) over the work rectangle `wr` of the frame, and from L*, row by
    /// row while it is in cache, Canny's grey levels and the quantised L* (as needed).
    fn lab_planes(&mut self, frame: &RgbImage, wr: Rect) {
        let (ww, wh) = (wr.width(), wr.height());
        let fw = frame.width() as usize;
        let raw = frame.as_raw();
        let grey_on = !self.stds.is_empty() && self.config.suppress_edges();
        let quant_on = !self.ents.is_empty();
        let levels = self.config.entropy_levels() as usize;
        // sized even when unused, so that their rows can be zipped with L*'s
        self.l8.resize(ww * wh, 0);
        self.quant.resize(ww * wh, 0);
        self.l_row_sums.resize(wh, 0.0);
        let (l8, quant, sums) = (&mut self.l8, &mut self.quant, &mut self.l_row_sums);
        let derived = |lr: &[f64], gr: &mut [u8], qr: &mut [u8], sum: &mut f64| {
            *sum = lane_sum(lr);
            if grey_on {
                grey_levels(lr, gr);
            }
            if quant_on {
                quantize(lr, 0.0, 100.0, levels, qr);
            }
        };
        let lut = &self.lut;
        let [lp, ap, bp] = &mut self.lab;
        let need = self.need_lab;
        for (k, p) in [&mut *lp, &mut *ap, &mut *bp].into_iter().enumerate() {
            if need[k] {
                p.resize(ww * wh, 0.0);
            }
        }
        if need[1] || need[2] {
            for p in [&mut *lp, &mut *ap, &mut *bp] {
                p.resize(ww * wh, 0.0);
            }
            lp.par_chunks_mut(ww)
                .zip(ap.par_chunks_mut(ww))
                .zip(bp.par_chunks_mut(ww))
                .zip(l8.par_chunks_mut(ww).zip(quant.par_chunks_mut(ww)))
                .zip(sums.par_iter_mut())
                .enumerate()
                .for_each(|(y, ((((lr, ar), br), (gr, qr)), sum))| {
                    let s = 3 * ((wr.y0 + y) * fw + wr.x0);
                    lut.lab_row(&raw[s..s + 3 * ww], lr, ar, br);
                    derived(lr, gr, qr, sum);
                });
        } else if need[0] {
            lp.par_chunks_mut(ww)
                .zip(l8.par_chunks_mut(ww).zip(quant.par_chunks_mut(ww)))
                .zip(sums.par_iter_mut())
                .enumerate()
                .for_each(|(y, ((lr, (gr, qr)), sum))| {
                    let s = 3 * ((wr.y0 + y) * fw + wr.x0);
                    lut.l_row(&raw[s..s + 3 * ww], lr);
                    derived(lr, gr, qr, sum);
                });
        }
    }

    /// The integral images' centring value: the mean of the L* plane, from the row sums
    /// [`Self::lab_planes`] took (added in row order, so the same on any number of workers).
    fn l_centre(&self) -> f64 {
        let n = self.lab[0].len();
        if n == 0 || self.l_row_sums.is_empty() {
            0.0
        } else {
            self.l_row_sums.iter().sum::<f64>() / n as f64
        }
    }

    /// `bright` and `grad` planes over the chips' area `c` (frame coordinates).
    fn two_stage_planes(&mut self, frame: &RgbImage, c: Rect) {
        if !self
            .simple
            .iter()
            .any(|p| matches!(p.image, FeatureImage::Bright | FeatureImage::Grad))
        {
            return;
        }
        let gray = image::imageops::grayscale(frame);
        let fw = frame.width() as usize;
        for p in self.simple.iter_mut() {
            p.values.resize(c.area(), 0.0);
            match p.image {
                FeatureImage::Bright => {
                    let mut eq = gray.clone();
                    imageproc::contrast::equalize_histogram_mut(&mut eq);
                    let blurred =
                        imageproc::filter::gaussian_blur_f32(&eq, self.config.bright_sigma());
                    let plane: Vec<f64> = blurred.as_raw().iter().map(|&v| v as f64).collect();
                    copy_rect(&plane, fw, c, &mut p.values);
                }
                FeatureImage::Grad => {
                    let g = imageproc::gradients::sobel_gradients(&gray);
                    let plane: Vec<f64> = g.as_raw().iter().map(|&v| v as f64).collect();
                    copy_rect(&plane, fw, c, &mut p.values);
                }
                _ => {}
            }
        }
    }

    /// The texture images and chip statistics, one band (row of chips) at a time, so that a
    /// band's texture values are still in cache when its chips' statistics read them. Bands
    /// are split into contiguous runs, one per rayon worker. `c` is the chips' area in frame
    /// coordinates, `cw` in work-rectangle coordinates; `nx` chips per band; `rolling`: the
    /// worker computes the integral images as it goes down (else they were built whole),
    /// centred by `centre` ([`Self::l_centre`]).
    fn bands(
        &mut self,
        c: Rect,
        cw: Rect,
        (ww, wh): (usize, usize),
        nx: usize,
        (rolling, centre): (bool, f64),
    ) {
        let nf = self.config.n_features();
        let cs = self.config.chip_size() as usize;
        let n_bands = cw.height() / cs;
        if nx == 0 || n_bands == 0 {
            return;
        }
        let workers = rayon::current_num_threads().clamp(1, n_bands);
        let per_worker = n_bands.div_ceil(workers);
        if self.band_scratch.len() < workers {
            self.band_scratch.resize_with(workers, BandScratch::default);
        }
        let suppress = self.config.suppress_edges();
        let levels = self.config.entropy_levels() as usize;
        let Self {
            config,
            refs,
            simple,
            stds,
            ents,
            lab,
            integral,
            edges,
            quant,
            grid,
            band_scratch,
            tile_px,
            ..
        } = self;
        // the integral images, rolling (`rolling`, one worker): held are the rows the band's
        // windows reach (each row is computed from the one above, the first of them)
        let lplane = &lab[0][..];
        let rolling = rolling && !stds.is_empty();
        let ry_max = stds.iter().map(|p| p.ry).max().unwrap_or(0);
        let cap = cs + 2 * ry_max + 1;
        let ChipGrid { boxes, features } = grid;
        let Some(rows) = features.as_slice_mut() else {
            return;
        };
        let chips = ChipPlanes {
            specs: config.specs(),
            refs,
            simple,
            lab,
            c,
            cw,
            ww,
        };
        // wide bands go in tiles of whole chips, at most `tile_px` wide, so that a tile's
        // texture images, edge weights and entropy columns stay in cache whatever the width
        let tile_chips = nx.div_ceil((nx * cs).div_ceil((*tile_px).max(1)));
        let n_tiles = nx.div_ceil(tile_chips);
        rows.par_chunks_mut(per_worker * nx * nf)
            .zip(boxes.par_chunks(per_worker * nx))
            .zip(band_scratch.par_iter_mut())
            .enumerate()
            .for_each(|(t, ((rows, boxes), sc))| {
                let ts = &mut sc.tile;
                ts.std_values.resize_with(stds.len(), Vec::new);
                ts.keep.resize_with(stds.len(), Vec::new);
                ts.ent_values.resize_with(ents.len(), Vec::new);
                // one entropy scratch per image and tile: each tile's column histograms go on
                // from band to band of this worker's run of bands (in this frame only)
                ts.ent_scratch
                    .resize_with(ents.len() * n_tiles, EntropyScratch::new);
                ts.ent_scratch.iter_mut().for_each(EntropyScratch::forget);
                if rolling {
                    sc.integral.start(ww, wh, centre, cap);
                }
                for (jj, (rows, boxes)) in
                    rows.chunks_mut(nx * nf).zip(boxes.chunks(nx)).enumerate()
                {
                    let j = t * per_worker + jj;
                    let (y0, y1) = (cw.y0 + j * cs, cw.y0 + (j + 1) * cs);
                    if rolling {
                        sc.integral.advance(lplane, y1 + ry_max);
                    }
                    let ii = if rolling { &sc.integral } else { &*integral };
                    for ti in 0..n_tiles {
                        let (c0, c1) = (ti * tile_chips, ((ti + 1) * tile_chips).min(nx));
                        let tile = Rect {
                            x0: cw.x0 + c0 * cs,
                            x1: cw.x0 + c1 * cs,
                            y0,
                            y1,
                        };
                        let quant = QuantPlane {
                            q: quant,
                            w: ww,
                            h: wh,
                            levels,
                        };
                        let texture = TileTexture {
                            stds,
                            ents,
                            ii,
                            edges: suppress.then_some(&*edges),
                            quant,
                        };
                        sc.tile.tile_images(&texture, tile, ti);
                        let tile_rows = rows[c0 * nf..c1 * nf].chunks_mut(nf);
                        for (row, b) in tile_rows.zip(&boxes[c0..c1]) {
                            chips.stats(b, tile, &mut sc.tile, row);
                        }
                    }
                }
            });
    }
}

/// The widest tile of a band, in pixels: a band wider than this is computed in tiles of whole
/// chips (texture images, then the tile's chips), so that a tile's texture rows, edge weights
/// and entropy column histograms stay in cache however wide the frame. The values are the
/// same bits with any tiling (tested).
const TILE_PX: usize = 768;

/// What a tile's texture images are computed from: the std and entropy images asked for,
/// the integral images of L\* (holding the tile's rows), the dilated Canny edges (`None`:
/// no suppression) and the quantised L\*.
struct TileTexture<'a> {
    stds: &'a [StdPlane],
    ents: &'a [EntPlane],
    ii: &'a Integral,
    edges: Option<&'a MaskDilation>,
    quant: QuantPlane<'a>,
}

impl TileScratch {
    /// The texture images of `tile` (tile `ti` of its band): each std image with its edge
    /// weights, each entropy image (going on from the tile above's column histograms).
    fn tile_images(&mut self, t: &TileTexture<'_>, tile: Rect, ti: usize) {
        let area = tile.area();
        for (k, p) in t.stds.iter().enumerate() {
            let v = &mut self.std_values[k];
            v.resize(area, 0.0);
            // f32 roots: the chip statistics are f32 (see `Root::F32`)
            t.ii.std_into(p.rx, p.ry, tile, Root::F32, v);
            // as weights (1 kept, 0 suppressed): the chip sums then vectorise
            let keep = &mut self.keep[k];
            keep.resize(area, 1);
            match t.edges {
                Some(edges) => edges.keep_into(p.rx, p.ry, tile, &mut self.dilate, keep),
                None => keep.fill(1),
            }
        }
        for (k, p) in t.ents.iter().enumerate() {
            let v = &mut self.ent_values[k];
            v.resize(area, 0.0);
            let esc = &mut self.ent_scratch[ti * t.ents.len() + k];
            local_entropy_band(t.quant, p.r, tile, esc, v);
        }
    }
}

/// Where the chips' statistics read their values: the features asked for and the plane each
/// reads, the whole-frame planes (L\*a\*b\* over the work rectangle, `ww` wide; the
/// two-stage planes over the chips' area), and the chips' area `c` in frame and `cw` in
/// work-rectangle coordinates.
struct ChipPlanes<'a> {
    specs: &'a [FeatureSpec],
    refs: &'a [PlaneRef],
    simple: &'a [SimplePlane],
    lab: &'a [Vec<f64>; 3],
    c: Rect,
    cw: Rect,
    ww: usize,
}

impl ChipPlanes<'_> {
    /// The features of the chip `b`, which lies in `tile` (work-rectangle coordinates), whose
    /// texture images `sc` holds, into `row`.
    fn stats(&self, b: &ChipBox, tile: Rect, sc: &mut TileScratch, row: &mut [f32]) {
        let (c, cw, ww) = (self.c, self.cw, self.ww);
        let cwid = cw.width();
        // the chip's column and first row in the chips' area, and its column in the tile
        let ox = b.x as usize - c.x0;
        let oy = b.y as usize - c.y0;
        let tx = cw.x0 + ox - tile.x0;
        let twid = tile.width();
        let (bw, bh) = (b.w as usize, b.h as usize);
        for (k, spec) in self.specs.iter().enumerate() {
            // the plane, its row stride, and the index of the chip's first pixel
            let (values, keep, base, stride): (&[f64], Option<&[u8]>, usize, usize) =
                match self.refs[k] {
                    PlaneRef::Simple(i) => match self.simple[i].image {
                        FeatureImage::L | FeatureImage::A | FeatureImage::B => {
                            let plane = match self.simple[i].image {
                                FeatureImage::L => &self.lab[0],
                                FeatureImage::A => &self.lab[1],
                                _ => &self.lab[2],
                            };
                            (plane, None, (oy + cw.y0) * ww + cw.x0 + ox, ww)
                        }
                        _ => (&self.simple[i].values, None, oy * cwid + ox, cwid),
                    },
                    PlaneRef::Std(i) => (&sc.std_values[i], Some(&sc.keep[i][..]), tx, twid),
                    PlaneRef::Ent(i) => (&sc.ent_values[i], None, tx, twid),
                };
            let rows = ChipRows {
                base,
                stride,
                bw,
                bh,
            };
            row[k] = chip_stat(values, keep, rows, spec.stat, &mut sc.buf) as f32;
        }
    }
}

/// Per-worker buffers for the bands: the band's texture images and scratch.
#[derive(Debug, Default)]
struct BandScratch {
    /// the integral images of L*, rolling down the worker's bands
    integral: Integral,
    tile: TileScratch,
}

/// A worker's buffers for one tile at a time: its texture images and scratch.
#[derive(Debug, Default)]
struct TileScratch {
    std_values: Vec<Vec<f64>>,
    /// per std image, the edge suppression as weights: 1 kept, 0 left out
    keep: Vec<Vec<u8>>,
    ent_values: Vec<Vec<f64>>,
    /// per tile of a band and entropy image
    ent_scratch: Vec<EntropyScratch>,
    /// the edge mask's dilation
    dilate: Vec<u8>,
    buf: Vec<f64>,
}

#[cfg(test)]
mod tests {
    use super::super::params::FeatureParams;
    use super::chip_stats::moments;
    use super::*;
    use crate::features::kernels::chip_sums::{chip_sums, Term};
    use crate::features::kernels::chip_sums::{fold_wide, wide_sums, WIDE};
    use crate::features::params::ChipStat;
    use image::GrayImage;
    use rand::{Rng, SeedableRng};
    use rand_xoshiro::Xoshiro256Plus;

    /// A frame with smooth blobs, noise and a strong vertical step edge.
    fn test_frame(w: u32, h: u32, seed: u64) -> RgbImage {
        let mut rng = Xoshiro256Plus::seed_from_u64(seed);
        RgbImage::from_fn(w, h, |x, y| {
            let base = if x > w / 2 { 200.0 } else { 40.0 }
                + 30.0 * ((x as f64 * 0.3).sin() * (y as f64 * 0.2).cos());
            let n: f64 = rng.gen_range(-25.0..25.0);
            let v = (base + n).clamp(0.0, 255.0) as u8;
            image::Rgb([v, v.saturating_add((y % 50) as u8), 255 - v])
        })
    }

    fn brute_median(mut v: Vec<f64>) -> f64 {
        v.sort_by(f64::total_cmp);
        let n = v.len();
        if n % 2 == 1 {
            v[n / 2]
        } else {
            0.5 * (v[n / 2 - 1] + v[n / 2])
        }
    }

    fn brute_stat(v: Vec<f64>, s: ChipStat) -> f64 {
        let n = v.len() as f64;
        let m = v.iter().sum::<f64>() / n;
        match s {
            ChipStat::Mean => m,
            ChipStat::Std => (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n).sqrt(),
            ChipStat::Median => brute_median(v),
        }
    }

    /// Whole-frame reference: every feature image by direct window loops, then chip stats.
    fn brute_features(
        frame: &RgbImage,
        roi: Roi,
        cfg: &FeatureConfig,
    ) -> (Vec<ChipBox>, Vec<Vec<f64>>) {
        let lut = LabLut::new();
        let (w, h) = (frame.width() as usize, frame.height() as usize);
        let lab: Vec<[f64; 3]> = frame
            .pixels()
            .map(|p| lut.lab(p.0).map(|v| v as f64))
            .collect();
        let lplane: Vec<f64> = frame.pixels().map(|p| lut.l(p.0) as f64).collect();
        let l8 = GrayImage::from_raw(
            w as u32,
            h as u32,
            lplane
                .iter()
                .map(|&v| (v * 2.55).round().clamp(0.0, 255.0) as u8)
                .collect(),
        )
        .unwrap();
        let edges = imageproc::edges::canny(&l8, cfg.canny_low(), cfg.canny_high());
        let gray = image::imageops::grayscale(frame);
        let mut eq = gray.clone();
        imageproc::contrast::equalize_histogram_mut(&mut eq);
        let bright = imageproc::filter::gaussian_blur_f32(&eq, cfg.bright_sigma());
        let grad = imageproc::gradients::sobel_gradients(&gray);
        let levels = cfg.entropy_levels() as usize;
        let window = |x: usize, y: usize, rx: usize, ry: usize| {
            let mut v = Vec::new();
            for yy in y.saturating_sub(ry)..=(y + ry).min(h - 1) {
                for xx in x.saturating_sub(rx)..=(x + rx).min(w - 1) {
                    v.push(yy * w + xx);
                }
            }
            v
        };
        let pixel_value = |img: FeatureImage, x: usize, y: usize| -> (f64, bool) {
            match img {
                FeatureImage::L => (lab[y * w + x][0], false),
                FeatureImage::A => (lab[y * w + x][1], false),
                FeatureImage::B => (lab[y * w + x][2], false),
                FeatureImage::Bright => (bright.get_pixel(x as u32, y as u32)[0] as f64, false),
                FeatureImage::Grad => (grad.get_pixel(x as u32, y as u32)[0] as f64, false),
                FeatureImage::Std { wx, wy } => {
                    let idx = window(x, y, wx as usize / 2, wy as usize / 2);
                    let vals: Vec<f64> = idx.iter().map(|&i| lplane[i]).collect();
                    let supp = cfg.suppress_edges() && idx.iter().any(|&i| edges.as_raw()[i] != 0);
                    (brute_stat(vals, ChipStat::Std), supp)
                }
                FeatureImage::Entropy { w: win } => {
                    let idx = window(x, y, win as usize / 2, win as usize / 2);
                    let mut hist = vec![0usize; levels];
                    for &i in &idx {
                        let b = ((lplane[i] / 100.0 * levels as f64).floor().max(0.0) as usize)
                            .min(levels - 1);
                        hist[b] += 1;
                    }
                    let n = idx.len() as f64;
                    let e = hist
                        .iter()
                        .filter(|&&c| c > 0)
                        .map(|&c| -(c as f64 / n) * (c as f64 / n).log2())
                        .sum();
                    (e, false)
                }
            }
        };
        let boxes = super::super::chip_grid(roi, cfg.chip_size());
        let feats = boxes
            .iter()
            .map(|b| {
                cfg.specs()
                    .iter()
                    .map(|s| {
                        let mut kept = Vec::new();
                        let mut all = Vec::new();
                        for y in b.y..b.y + b.h {
                            for x in b.x..b.x + b.w {
                                let (v, supp) = pixel_value(s.image, x as usize, y as usize);
                                all.push(v);
                                if !supp {
                                    kept.push(v);
                                }
                            }
                        }
                        brute_stat(if kept.is_empty() { all } else { kept }, s.stat)
                    })
                    .collect()
            })
            .collect();
        (boxes, feats)
    }

    fn check_against_brute(frame: &RgbImage, roi: Roi, cfg: FeatureConfig) {
        let (boxes, want) = brute_features(frame, roi, &cfg);
        let mut fx = FeatureExtractor::new(cfg.clone());
        let got = fx.extract(frame, roi).unwrap();
        assert_eq!(got.boxes(), &boxes[..]);
        assert_eq!(got.features().dim(), (boxes.len(), cfg.n_features()));
        for (i, row) in want.iter().enumerate() {
            for (k, &w) in row.iter().enumerate() {
                let g = got.features()[[i, k]] as f64;
                assert!(
                    (g - w).abs() <= 1e-4 * (1.0 + w.abs()),
                    "chip {i} {}: {g} vs {w}",
                    cfg.feature_names()[k]
                );
            }
        }
    }

    const ALL: [&str; 19] = [
        "L_mean",
        "a_mean",
        "b_median",
        "L_std",
        "std5_mean",
        "std11_std",
        "std7_median",
        "stdh11_mean",
        "stdv9_mean",
        "ent5_std",
        "ent11_mean",
        "ent3_median",
        "ent17_std",
        "bright_mean",
        "bright_std",
        "grad_mean",
        "grad_median",
        "std5_std",
        "ent5_mean",
    ];

    #[test]
    fn matches_whole_frame_brute_force_on_sub_roi_without_edges() {
        let frame = test_frame(97, 83, 1);
        let cfg = FeatureParams::new()
            .feature_names(&ALL)
            .chip_size(13)
            .suppress_edges(false)
            .check()
            .unwrap();
        check_against_brute(
            &frame,
            Roi {
                x0: 9,
                y0: 3,
                x1: 90,
                y1: 70,
            },
            cfg.clone(),
        );
        check_against_brute(&frame, Roi::full(97, 83), cfg);
    }

    #[test]
    fn edge_suppression_matches_brute_force() {
        let frame = test_frame(90, 70, 2);
        let cfg = FeatureParams::new()
            .feature_names(&ALL[..9])
            .chip_size(10)
            .canny_thresholds(80.0, 160.0)
            .check()
            .unwrap();
        let (_, want) = brute_features(&frame, Roi::full(90, 70), &cfg);
        let cfg_off = FeatureParams::new()
            .feature_names(&ALL[..9])
            .chip_size(10)
            .suppress_edges(false)
            .check()
            .unwrap();
        let (_, want_off) = brute_features(&frame, Roi::full(90, 70), &cfg_off);
        assert_ne!(want, want_off, "the test frame must have Canny edges");
        check_against_brute(&frame, Roi::full(90, 70), cfg);
    }

    #[test]
    fn the_same_features_on_any_number_of_workers() {
        // one worker rolls the integral images down the bands; more build them whole beside
        // Canny; the bands are split differently: the values must not change, bit for bit
        let frame = test_frame(320, 240, 21);
        let cfg = FeatureParams::new()
            .feature_names(&[
                "L_mean",
                "std5_mean",
                "std11_mean",
                "stdv9_mean",
                "ent5_std",
            ])
            .check()
            .expect("config");
        let mut want: Option<Vec<u32>> = None;
        for threads in [1, 2, 3] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .expect("pool");
            let mut fx = FeatureExtractor::new(cfg.clone());
            let got: Vec<u32> = pool.install(|| {
                let g = fx
                    .extract(&frame, Roi::paper_crop(320, 240))
                    .expect("extract");
                g.features().iter().map(|v| v.to_bits()).collect()
            });
            match &want {
                None => want = Some(got),
                Some(w) => assert_eq!(&got, w, "{threads} workers"),
            }
        }
    }

    /// Bands in tiles (frames wider than `TILE_PX`): the same features as brute force, and
    /// the same bits with any tile width, on one worker and on two.
    #[test]
    fn tiled_bands_match_brute_force_and_any_tiling() {
        let frame = test_frame(1700, 56, 5);
        let names = [
            "L_mean",
            "std5_mean",
            "std11_mean",
            "ent5_std",
            "ent11_std",
            "ent17_std",
        ];
        let cfg = FeatureParams::new()
            .feature_names(&names)
            .check()
            .expect("config");
        check_against_brute(&frame, Roi::full(1700, 56), cfg.clone());
        let mut want: Option<Vec<u32>> = None;
        for threads in [1, 2] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .expect("pool");
            for tile_px in [usize::MAX, TILE_PX, 300, 24, 1] {
                let mut fx = FeatureExtractor::new(cfg.clone());
                fx.tile_px = tile_px;
                let got: Vec<u32> = pool.install(|| {
                    let g = fx.extract(&frame, Roi::full(1700, 56)).expect("extract");
                    g.features().iter().map(|v| v.to_bits()).collect()
                });
                match &want {
                    None => want = Some(got),
                    Some(w) => assert_eq!(&got, w, "{threads} workers, tiles of {tile_px} px"),
                }
            }
        }
    }

    #[test]
    fn buffers_reused_across_frames_and_sizes() {
        let cfg = FeatureParams::new()
            .feature_names(&ALL)
            .chip_size(8)
            .check()
            .unwrap();
        let mut fx = FeatureExtractor::new(cfg.clone());
        for (i, (w, h)) in [(60u32, 50u32), (60, 50), (41, 77), (60, 50)]
            .into_iter()
            .enumerate()
        {
            let frame = test_frame(w, h, 10 + i as u64);
            let roi = Roi {
                x0: 3,
                y0: 5,
                x1: w - 2,
                y1: h - 1,
            };
            let got = fx.extract(&frame, roi).unwrap().clone();
            let fresh = FeatureExtractor::new(cfg.clone())
                .extract(&frame, roi)
                .unwrap()
                .clone();
            assert_eq!(got, fresh);
        }
    }

    #[test]
    fn roi_errors_and_empty_grids() {
        let mut fx = FeatureExtractor::new(FeatureConfig::default());
        let frame = test_frame(40, 30, 3);
        let e = fx
            .extract(
                &frame,
                Roi {
                    x0: 0,
                    y0: 0,
                    x1: 41,
                    y1: 30,
                },
            )
            .unwrap_err();
        assert!(matches!(e, FeatureError::RoiOutOfFrame { .. }));
        assert!(fx
            .extract(
                &frame,
                Roi {
                    x0: 5,
                    y0: 0,
                    x1: 4,
                    y1: 30
                }
            )
            .is_err());
        let g = fx
            .extract(
                &frame,
                Roi {
                    x0: 0,
                    y0: 0,
                    x1: 23,
                    y1: 30,
                },
            )
            .unwrap();
        assert!(g.is_empty());
        assert_eq!(
            g.features().dim(),
            (0, super::super::params::DEFAULT_FEATURES.len())
        );
        let g = fx.extract(&frame, Roi::full(40, 30)).unwrap();
        assert_eq!(g.len(), 1);
    }

    /// A `/L` feature is its base statistic divided by the chip's mean L* (at least 1), with
    /// or without L_mean asked for; the other features are untouched.
    #[test]
    fn per_l_features_divide_by_the_chips_mean_l() {
        let frame = test_frame(160, 120, 8);
        let roi = Roi::full(160, 120);
        let base = FeatureParams::new()
            .feature_names(&["a_mean", "std5_mean", "ent11_mean", "L_mean"])
            .check()
            .unwrap();
        let want = FeatureExtractor::new(base)
            .extract(&frame, roi)
            .unwrap()
            .clone();
        for names in [
            vec!["a_mean/L", "std5_mean/L", "ent11_mean"],
            vec![
                "L_mean",
                "ent11_mean",
                "a_mean/L",
                "std5_mean",
                "std5_mean/L",
            ],
        ] {
            let config = FeatureParams::new().feature_names(&names).check().unwrap();
            let mut fx = FeatureExtractor::new(config.clone());
            assert_eq!(fx.config(), &config);
            let got = fx.extract(&frame, roi).unwrap();
            assert_eq!(got.boxes(), want.boxes());
            assert_eq!(got.features().ncols(), names.len());
            for i in 0..got.len() {
                let l = want.features()[[i, 3]].max(1.0);
                for (k, name) in names.iter().enumerate() {
                    let col = match name.trim_end_matches("/L") {
                        "a_mean" => 0,
                        "std5_mean" => 1,
                        "ent11_mean" => 2,
                        _ => 3,
                    };
                    let v = want.features()[[i, col]];
                    let expect = if name.ends_with("/L") { v / l } else { v };
                    assert_eq!(got.features()[[i, k]], expect, "{name} chip {i}");
                }
            }
        }
    }

    #[test]
    fn normalization_z_scores() {
        let x = ndarray::array![[1.0f32, 5.0, 3.0], [3.0, 5.0, 1.0], [5.0, 5.0, 2.0]];
        let n = Normalization::fit(x.view());
        assert_eq!(n.mean, vec![3.0, 5.0, 2.0]);
        let s0 = (8.0f32 / 3.0).sqrt();
        assert!((n.std[0] - s0).abs() < 1e-6);
        assert_eq!(n.std[1], STD_FLOOR);
        let mut y = x.clone();
        n.apply(y.view_mut()).unwrap();
        assert!((y[[0, 0]] + 2.0 / s0).abs() < 1e-5);
        assert_eq!(y[[1, 1]], 0.0);
        let n2 = Normalization::fit(y.view());
        for k in [0, 2] {
            assert!(n2.mean[k].abs() < 1e-6 && (n2.std[k] - 1.0).abs() < 1e-5);
        }
        let mut bad = ndarray::Array2::<f32>::zeros((2, 2));
        assert_eq!(
            n.apply(bad.view_mut()),
            Err(FeatureError::ShapeMismatch {
                expected: 3,
                got: 2
            })
        );
        let empty = Normalization::fit(ndarray::Array2::<f32>::zeros((0, 2)).view());
        assert_eq!(
            empty,
            Normalization {
                mean: vec![0.0; 2],
                std: vec![1.0; 2],
                weight: Vec::new()
            }
        );
    }

    #[test]
    fn chip_sums_match_plain_sums_and_agree_on_every_path() {
        let mut rng = Xoshiro256Plus::seed_from_u64(12);
        let (stride, bh) = (61usize, 24usize);
        let values: Vec<f64> = (0..stride * (bh + 2))
            .map(|_| rng.gen_range(-3.0..40.0))
            .collect();
        let keep: Vec<u8> = (0..values.len())
            .map(|_| u8::from(rng.gen_bool(0.7)))
            .collect();
        let pairs = [
            [Term::One, Term::Value],
            [Term::Value, Term::One],
            [Term::Dev(11.5), Term::One],
            [Term::Shifted(9.0), Term::Dev(9.0)],
            [Term::Value, Term::Dev(2.0)],
        ];
        for bw in [WIDE, 7, 16, 25] {
            let rows = ChipRows {
                base: stride + 3,
                stride,
                bw,
                bh,
            };
            for t in pairs {
                for k in [None, Some(&keep[..])] {
                    let got = chip_sums(&values, k, rows, t);
                    for (g, term) in got.iter().zip(t) {
                        let plain: f64 = rows
                            .ranges()
                            .flatten()
                            .map(|i| term.of(values[i]) * k.map_or(1.0, |k| f64::from(k[i])))
                            .sum();
                        assert!(
                            (g - plain).abs() <= 1e-12 * plain.abs().max(1.0),
                            "{bw} {t:?}"
                        );
                    }
                    if bw == WIDE {
                        let portable = wide_sums(&values, k, rows, t).map(fold_wide);
                        assert_eq!(got.map(f64::to_bits), portable.map(f64::to_bits), "{t:?}");
                        // the terms' own loops equal the generic one, bit for bit
                        let generic = crate::features::kernels::chip_sums::lane_sums::<WIDE>(
                            &values, k, rows, t,
                        )
                        .map(fold_wide);
                        assert_eq!(
                            portable.map(f64::to_bits),
                            generic.map(f64::to_bits),
                            "{t:?}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn chip_std_single_pass_matches_two_pass() {
        let mut rng = Xoshiro256Plus::seed_from_u64(13);
        for (lo, hi) in [(0.0, 5.0), (3.9, 4.1), (1000.0, 1000.5)] {
            let values: Vec<f64> = (0..24 * 24).map(|_| rng.gen_range(lo..hi)).collect();
            let rows = ChipRows {
                base: 0,
                stride: 24,
                bw: 24,
                bh: 24,
            };
            let got = moments(&values, None, rows, ChipStat::Std).expect("std");
            let n = values.len() as f64;
            let m = values.iter().sum::<f64>() / n;
            let want = (values.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / n).sqrt();
            assert!(
                (got - want).abs() <= 1e-9 * want,
                "{lo}..{hi}: {got} vs {want}"
            );
        }
        let flat = vec![2.5; 24 * 24];
        let rows = ChipRows {
            base: 0,
            stride: 24,
            bw: 24,
            bh: 24,
        };
        assert_eq!(moments(&flat, None, rows, ChipStat::Std), Some(0.0));
    }

    #[test]
    fn autotraits() {
        fn has<T: Send + Sync + Sized + Unpin>() {}
        has::<FeatureExtractor>();
        has::<ChipGrid>();
        has::<FeatureError>();
        has::<Normalization>();
    }
}
