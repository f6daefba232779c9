//! Ground textures for the simulated camera: for each terrain kind one or more square,
//! power-of-two, mip-mapped RGB textures (u8 levels down to 1×1, 2×2 box-filtered), each
//! covering a square ground tile of [`tile_size_m`] metres and repeated (wrapped) over the
//! ground, u along odom x and v along odom y.
//!
//! Two sources: [`TextureSet::procedural`] (coloured multi-scale noise recipes, distinct per
//! kind in mean brightness and local contrast) and [`TextureSet::from_dir`] (photos in
//! `DIR/<kind>/*.png|jpg`). Sampling ([`TextureSet::sample`]) is trilinear: the mip level
//! is chosen from the ground footprint of a pixel, so distant ground is blurred instead of
//! aliased.

use std::path::{Path, PathBuf};

use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

use crate::truth::world::TerrainKind;

/// Edge of the ground tile one texture covers, in metres, per kind. Chosen so that the
/// structure in the procedural textures and typical photos has a realistic size (bricks
/// 20 × 10 cm, pebbles ~4 cm, grass blades ~1 cm wide).
pub fn tile_size_m(kind: TerrainKind) -> f64 {
    match kind {
        TerrainKind::Asphalt => 1.5,
        TerrainKind::BrickPavers => 1.6,
        TerrainKind::Concrete => 2.0,
        TerrainKind::DirtMud => 1.5,
        TerrainKind::Grass => 1.0,
        TerrainKind::Gravel => 1.0,
        TerrainKind::Rock => 2.0,
        TerrainKind::Sand => 2.0,
        TerrainKind::SnowIce => 2.0,
    }
}

/// Largest edge (texels) a photo is resampled to.
pub const MAX_TEXTURE_SIZE: u32 = 512;

/// Edge (texels) of the procedural textures.
pub const PROCEDURAL_SIZE: usize = 256;

/// Procedural textures made per kind.
pub const PROCEDURAL_VARIANTS: u32 = 2;

/// Why textures could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum TextureError {
    #[error("no texture photo (*.png, *.jpg) for terrain kind {kind} in folder {}", dir.display())]
    MissingKind { kind: &'static str, dir: PathBuf },
    #[error("cannot read {}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("cannot decode image {}", path.display())]
    Decode {
        path: PathBuf,
        #[source]
        source: image::ImageError,
    },
}

/// One mip level: `size × size` texels, row-major, RGBA with A unused (4-byte texels).
#[derive(Debug, Clone)]
struct Level {
    size: usize,
    /// (size * size) texels.
    texels: Vec<[u8; 4]>,
}

/// A square power-of-two texture with its box-filtered mip pyramid.
#[derive(Debug, Clone)]
pub struct MipTexture {
    /// levels[0] is full resolution, the last is 1×1.
    levels: Vec<Level>,
    tile_m: f64,
    /// Metres to level-0 texel coordinates in 1/256 texel units: size · 256 / tile_m.
    fx_per_m: f64,
    /// log2 of the level-0 texel size in metres.
    log2_texel_m: f32,
}

impl MipTexture {
    /// Builds the pyramid from a full-resolution RGB image (`size × size`, size a power of
    /// two, row-major, values in [0, 1]) covering a ground tile of `tile_m` metres.
    fn from_rgb_f32(size: usize, rgb: &[[f32; 3]], tile_m: f64) -> MipTexture {
        let to_u8 = |v: f32| (v.clamp(0.0, 1.0) * 255.0 + 0.5) as u8;
        let base = Level {
            size,
            texels: rgb
                .iter()
                .map(|c| [to_u8(c[0]), to_u8(c[1]), to_u8(c[2]), 255])
                .collect(),
        };
        MipTexture::from_level0(base, tile_m)
    }

    fn from_level0(base: Level, tile_m: f64) -> MipTexture {
        let size0 = base.size;
        let mut levels = vec![base];
        while let Some(prev) = levels.last() {
            if prev.size <= 1 {
                break;
            }
            let s = prev.size / 2;
            let mut texels = Vec::with_capacity(s * s);
            for j in 0..s {
                for i in 0..s {
                    let mut acc = [0u32; 3];
                    for (dj, di) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
                        let t = prev.texels[(2 * j + dj) * prev.size + 2 * i + di];
                        for c in 0..3 {
                            acc[c] += u32::from(t[c]);
                        }
                    }
                    texels.push([
                        ((acc[0] + 2) / 4) as u8,
                        ((acc[1] + 2) / 4) as u8,
                        ((acc[2] + 2) / 4) as u8,
                        255,
                    ]);
                }
            }
            levels.push(Level { size: s, texels });
        }
        MipTexture {
            levels,
            tile_m,
            fx_per_m: (size0 * 256) as f64 / tile_m,
            log2_texel_m: (tile_m / size0 as f64).log2() as f32,
        }
    }

    /// Edge of level 0 in texels.
    pub fn size(&self) -> usize {
        self.levels[0].size
    }

    /// Number of mip levels (log2(size) + 1).
    pub fn n_levels(&self) -> usize {
        self.levels.len()
    }

    /// Ground tile edge in metres.
    pub fn tile_m(&self) -> f64 {
        self.tile_m
    }

    /// Continuous mip level for a pixel footprint of `footprint_m` metres on the ground:
    /// log2(footprint / texel size), clamped to [0, n_levels − 1].
    pub fn mip_level(&self, footprint_m: f64) -> f32 {
        let max = (self.levels.len() - 1) as f32;
        let lod = fast_log2(footprint_m.max(1e-12) as f32) - self.log2_texel_m;
        // max/min: NaN becomes 0.
        lod.max(0.0).min(max)
    }

    /// Mean colour of the whole texture (the 1×1 level), in [0, 1].
    pub fn mean_rgb(&self) -> [f32; 3] {
        let t = self.levels[self.levels.len() - 1].texels[0];
        [t[0], t[1], t[2]].map(|v| f32::from(v) / 255.0)
    }

    /// Bilinear sample of level `l` at level-0 texel coordinates in 1/256 texel units
    /// (`u_fx = floor(u_tiles · size · 256)`), wrapped, as packed RGBA u32 (R in the low
    /// byte). Level l halves the coordinate (an arithmetic shift); texel centres sit at
    /// +0.5 texel. Fixed point: 8-bit weights, rounded, two channels per multiply
    /// (0x00FF00FF lanes).
    #[inline(always)]
    fn bilinear_packed(&self, l: usize, u_fx: i64, v_fx: i64) -> u32 {
        let Some(level) = self.levels.get(l) else {
            return 0;
        };
        let s = level.size;
        let mask = (s - 1) as i64;
        let ul = (u_fx >> l) - 128;
        let vl = (v_fx >> l) - 128;
        let (u0, v0) = (ul >> 8, vl >> 8);
        let wu = (ul & 0xFF) as u32;
        let wv = (vl & 0xFF) as u32;
        // Four weights summing to exactly 256, so every 16-bit lane sum stays ≤ 255·256.
        let w11 = (wu * wv) >> 8;
        let w10 = wu - w11;
        let w01 = wv - w11;
        // (256 + w11 >= wu + wv: (256 - wu)(256 - wv) >= 0; in this order no step goes below 0)
        let w00 = 256 + w11 - wu - wv;
        let i0 = (u0 & mask) as usize;
        let i1 = ((u0 + 1) & mask) as usize;
        let j0 = ((v0 & mask) as usize) * s;
        let j1 = (((v0 + 1) & mask) as usize) * s;
        let t = &level.texels;
        let texel = |k: usize| t.get(k).map_or(0, |p| u32::from_le_bytes(*p));
        let (a, b, c, d) = (
            texel(j0 + i0),
            texel(j0 + i1),
            texel(j1 + i0),
            texel(j1 + i1),
        );
        const M: u32 = 0x00FF_00FF;
        let rb = ((a & M) * w00 + (b & M) * w10 + (c & M) * w01 + (d & M) * w11 + 0x0080_0080) >> 8;
        let ga = (((a >> 8) & M) * w00
            + ((b >> 8) & M) * w10
            + ((c >> 8) & M) * w01
            + ((d >> 8) & M) * w11
            + 0x0080_0080)
            >> 8;
        (rb & M) | ((ga & M) << 8)
    }

    /// Bilinear sample of level `l`, RGB in counts (0–255).
    #[inline(always)]
    fn bilinear(&self, l: usize, u_fx: i64, v_fx: i64) -> [f32; 3] {
        let p = self.bilinear_packed(l, u_fx, v_fx);
        [
            (p & 0xFF) as f32,
            ((p >> 8) & 0xFF) as f32,
            ((p >> 16) & 0xFF) as f32,
        ]
    }

    /// Trilinear sample at ground point (x, y) in metres for a pixel footprint of
    /// `footprint_m` metres. Returns RGB in [0, 1].
    #[inline]
    pub fn sample(&self, x_m: f64, y_m: f64, footprint_m: f64) -> [f32; 3] {
        let lod = self.mip_level(footprint_m);
        let u = floor_i64(x_m * self.fx_per_m);
        let v = floor_i64(y_m * self.fx_per_m);
        let l0 = lod as usize;
        let frac = lod - l0 as f32;
        let a = self.bilinear(l0, u, v);
        let out = if frac < 1.0 / 64.0 || l0 + 1 >= self.levels.len() {
            a
        } else {
            let b = self.bilinear(l0 + 1, u, v);
            [
                a[0] + frac * (b[0] - a[0]),
                a[1] + frac * (b[1] - a[1]),
                a[2] + frac * (b[2] - a[2]),
            ]
        };
        out.map(|c| c * (1.0 / 255.0))
    }
}

impl MipTexture {
    /// The renderer's hot path: trilinear sample at ground point (x, y) (metres) for a pixel
    /// whose squared footprint is `footprint2_m2` (m²; no square root needed: the mip level
    /// is ½·log2 of it), RGB in counts (0–255). Same result as [`MipTexture::sample`] × 255.
    #[inline(always)]
    pub fn sample_counts(&self, x_m: f64, y_m: f64, footprint2_m2: f32) -> [f32; 3] {
        let max = (self.levels.len() - 1) as f32;
        let lod = 0.5 * fast_log2(footprint2_m2.max(1e-24)) - self.log2_texel_m;
        // max/min: NaN becomes 0.
        let lod = lod.max(0.0).min(max);
        let u = floor_i64(x_m * self.fx_per_m);
        let v = floor_i64(y_m * self.fx_per_m);
        let l0 = lod as usize;
        let frac = lod - l0 as f32;
        let a = self.bilinear(l0, u, v);
        if frac < 1.0 / 64.0 || l0 + 1 >= self.levels.len() {
            a
        } else {
            let b = self.bilinear(l0 + 1, u, v);
            [
                a[0] + frac * (b[0] - a[0]),
                a[1] + frac * (b[1] - a[1]),
                a[2] + frac * (b[2] - a[2]),
            ]
        }
    }
}

impl MipTexture {
    /// Like [`MipTexture::sample_counts`] but with stochastic level selection: one bilinear
    /// sample of level ⌊lod + dither⌋, whose expectation over the dither (uniform in [0, 1))
    /// is the trilinear sample, for half the texture reads. The dither is a hash of the
    /// level-0 texel under the pixel, so it is fixed on the ground (it moves with the
    /// texture, not with the image, and is the same in every frame); neighbouring levels are
    /// box filters of each other, so the choice stays far below the sensor noise.
    #[inline(always)]
    pub fn sample_counts_dithered(&self, x_m: f64, y_m: f64, footprint2_m2: f32) -> [f32; 3] {
        let max = (self.levels.len() - 1) as f32;
        let lod = 0.5 * fast_log2(footprint2_m2.max(1e-24)) - self.log2_texel_m;
        let u = floor_i64(x_m * self.fx_per_m);
        let v = floor_i64(y_m * self.fx_per_m);
        const M1: u64 = 0x9E37_79B9_7F4A_7C15;
        const M2: u64 = 0xC2B2_AE3D_27D4_EB4F;
        let bits = (((u >> 8) as u64).wrapping_mul(M1) ^ ((v >> 8) as u64).wrapping_mul(M2))
            .wrapping_mul(M1);
        let dither = (bits >> 56) as f32 * (1.0 / 256.0) + 1.0 / 512.0;
        // max/min: NaN becomes 0.
        let lod = (lod.max(0.0) + dither).min(max);
        self.bilinear(lod as usize, u, v)
    }
}

/// floor() as an integer without a libm call (baseline x86-64 has no SSE4.1 `roundsd`).
/// Values beyond the i64 range saturate (they only pick a wrapped texel).
#[inline]
fn floor_i64(x: f64) -> i64 {
    let i = x as i64;
    i - i64::from((i as f64) > x)
}

/// log2 for positive finite x with a cubic mantissa fit (|error| < 0.0011), enough to pick
/// a mip level; exact at powers of two.
#[inline]
fn fast_log2(x: f32) -> f32 {
    let bits = x.to_bits();
    let e = ((bits >> 23) & 0xFF) as i32 - 127;
    let t = f32::from_bits((bits & 0x007F_FFFF) | 0x3F80_0000) - 1.0; // [0, 1)
    e as f32 + t + t * (1.0 - t) * (0.420_864_5 - 0.156_386_1 * t)
}

/// Textures for every terrain kind.
#[derive(Debug, Clone)]
pub struct TextureSet {
    /// Indexed by `TerrainKind::index()`; never empty for a set built by the constructors.
    by_kind: [Vec<MipTexture>; 9],
}

/// Colour used when a kind has no texture (cannot happen for sets made by the constructors).
const FALLBACK_RGB: [f32; 3] = [0.5, 0.5, 0.5];

impl TextureSet {
    /// Procedural textures ([`PROCEDURAL_VARIANTS`] per kind, [`PROCEDURAL_SIZE`] texels),
    /// deterministic in `seed`.
    pub fn procedural(seed: u64) -> TextureSet {
        let by_kind = TerrainKind::ALL.map(|kind| {
            (0..PROCEDURAL_VARIANTS)
                .map(|variant| {
                    let s = seed
                        .wrapping_mul(0x9E37_79B9_7F4A_7C15)
                        .wrapping_add((kind.index() as u64) << 8 | u64::from(variant));
                    let mut rng = Xoshiro256PlusPlus::seed_from_u64(s);
                    let rgb = procedural_rgb(kind, PROCEDURAL_SIZE, &mut rng);
                    MipTexture::from_rgb_f32(PROCEDURAL_SIZE, &rgb, tile_size_m(kind))
                })
                .collect()
        });
        TextureSet { by_kind }
    }

    /// Photos from `dir/<kind name>/*.png|*.jpg|*.jpeg` (case-insensitive extension), sorted
    /// by file name, at most `max_per_kind` per kind (0 means all). Each photo is cropped to
    /// its central square and resampled (triangle filter) to the largest power of two not
    /// above its edge and [`MAX_TEXTURE_SIZE`]. A kind without a photo (or without a folder)
    /// is a [`TextureError::MissingKind`] naming the folder.
    pub fn from_dir(dir: &Path, max_per_kind: usize) -> Result<TextureSet, TextureError> {
        let mut by_kind: [Vec<MipTexture>; 9] = Default::default();
        for kind in TerrainKind::ALL {
            let kind_dir = dir.join(kind.name());
            let missing = || TextureError::MissingKind {
                kind: kind.name(),
                dir: kind_dir.clone(),
            };
            let entries = std::fs::read_dir(&kind_dir).map_err(|_| missing())?;
            let mut paths: Vec<PathBuf> = Vec::new();
            for e in entries {
                let e = e.map_err(|source| TextureError::Io {
                    path: kind_dir.clone(),
                    source,
                })?;
                let p = e.path();
                let ext = p
                    .extension()
                    .and_then(|x| x.to_str())
                    .map(str::to_ascii_lowercase);
                if matches!(ext.as_deref(), Some("png" | "jpg" | "jpeg")) && p.is_file() {
                    paths.push(p);
                }
            }
            paths.sort();
            if max_per_kind > 0 {
                paths.truncate(max_per_kind);
            }
            if paths.is_empty() {
                return Err(missing());
            }
            for p in paths {
                let img = image::open(&p).map_err(|source| TextureError::Decode {
                    path: p.clone(),
                    source,
                })?;
                by_kind[kind.index()].push(photo_texture(&img.to_rgb8(), tile_size_m(kind)));
            }
            tracing::debug!(
                kind = kind.name(),
                n = by_kind[kind.index()].len(),
                "loaded textures"
            );
        }
        Ok(TextureSet { by_kind })
    }

    /// Number of textures of `kind`.
    pub fn n_variants(&self, kind: TerrainKind) -> usize {
        self.by_kind[kind.index()].len()
    }

    /// The texture of `kind` for a region's `variant` (taken modulo the count).
    #[inline]
    pub fn texture(&self, kind: TerrainKind, variant: u32) -> Option<&MipTexture> {
        let v = &self.by_kind[kind.index()];
        if v.is_empty() {
            None
        } else {
            v.get(variant as usize % v.len())
        }
    }

    /// Continuous mip level used for a pixel footprint of `footprint_m` metres.
    pub fn mip_level(&self, kind: TerrainKind, variant: u32, footprint_m: f64) -> f32 {
        self.texture(kind, variant)
            .map_or(0.0, |t| t.mip_level(footprint_m))
    }

    /// Trilinear sample of `kind`'s texture `variant` at ground point (x, y) in metres, for a
    /// pixel whose ground footprint is `footprint_m` metres. RGB in [0, 1].
    #[inline]
    pub fn sample(
        &self,
        kind: TerrainKind,
        variant: u32,
        x_m: f64,
        y_m: f64,
        footprint_m: f64,
    ) -> [f32; 3] {
        self.texture(kind, variant)
            .map_or(FALLBACK_RGB, |t| t.sample(x_m, y_m, footprint_m))
    }
}

/// Central square crop, resampled to a power-of-two edge ≤ [`MAX_TEXTURE_SIZE`].
fn photo_texture(img: &image::RgbImage, tile_m: f64) -> MipTexture {
    let side = img.width().min(img.height()).max(1);
    let mut size = 1u32;
    while size * 2 <= side.min(MAX_TEXTURE_SIZE) {
        size *= 2;
    }
    let x0 = (img.width() - side.min(img.width())) / 2;
    let y0 = (img.height() - side.min(img.height())) / 2;
    let crop = image::imageops::crop_imm(img, x0, y0, side, side).to_image();
    let square = if side == size {
        crop
    } else {
        image::imageops::resize(&crop, size, size, image::imageops::FilterType::Triangle)
    };
    let base = Level {
        size: size as usize,
        texels: square.pixels().map(|p| [p[0], p[1], p[2], 255]).collect(),
    };
    MipTexture::from_level0(base, tile_m)
}

/// Tileable value noise on a `size × size` grid with `px × py` lattice cells across the
/// texture (both must divide `size`), smoothstep interpolation, values in [0, 1].
fn value_noise(size: usize, px: usize, py: usize, rng: &mut Xoshiro256PlusPlus) -> Vec<f32> {
    let lattice: Vec<f32> = (0..px * py).map(|_| rng.gen::<f32>()).collect();
    let cx = size / px;
    let cy = size / py;
    let smooth = |t: f32| t * t * (3.0 - 2.0 * t);
    let mut out = Vec::with_capacity(size * size);
    for j in 0..size {
        let gy = j / cy;
        let ty = smooth((j % cy) as f32 / cy as f32);
        let (y0, y1) = (gy % py, (gy + 1) % py);
        for i in 0..size {
            let gx = i / cx;
            let tx = smooth((i % cx) as f32 / cx as f32);
            let (x0, x1) = (gx % px, (gx + 1) % px);
            let a = lattice[y0 * px + x0];
            let b = lattice[y0 * px + x1];
            let c = lattice[y1 * px + x0];
            let d = lattice[y1 * px + x1];
            let top = a + tx * (b - a);
            let bottom = c + tx * (d - c);
            out.push(top + ty * (bottom - top));
        }
    }
    out
}

/// Tileable cellular (Worley) noise with `cells × cells` feature points: per texel the value
/// of its nearest point's cell (uniform in [0, 1]) and the edge distance F2 − F1 in texels.
fn cellular(size: usize, cells: usize, rng: &mut Xoshiro256PlusPlus) -> (Vec<f32>, Vec<f32>) {
    let c = (size / cells) as f32;
    let points: Vec<(f32, f32, f32)> = (0..cells * cells)
        .map(|k| {
            let (i, j) = ((k % cells) as f32, (k / cells) as f32);
            (
                (i + rng.gen_range(0.15..0.85)) * c,
                (j + rng.gen_range(0.15..0.85)) * c,
                rng.gen::<f32>(),
            )
        })
        .collect();
    let period = size as f32;
    let mut value = Vec::with_capacity(size * size);
    let mut edge = Vec::with_capacity(size * size);
    for j in 0..size {
        for i in 0..size {
            let (x, y) = (i as f32 + 0.5, j as f32 + 0.5);
            let (ci, cj) = ((x / c) as i64, (y / c) as i64);
            let (mut f1, mut f2, mut v1) = (f32::INFINITY, f32::INFINITY, 0.0);
            for dj in -1..=1 {
                for di in -1..=1 {
                    let ni = (ci + di).rem_euclid(cells as i64) as usize;
                    let nj = (cj + dj).rem_euclid(cells as i64) as usize;
                    let (mut fx, mut fy, v) = points[nj * cells + ni];
                    // Unwrap the neighbour across the tile border.
                    fx += ((ci + di).div_euclid(cells as i64)) as f32 * period;
                    fy += ((cj + dj).div_euclid(cells as i64)) as f32 * period;
                    let d = ((fx - x).powi(2) + (fy - y).powi(2)).sqrt();
                    if d < f1 {
                        f2 = f1;
                        f1 = d;
                        v1 = v;
                    } else if d < f2 {
                        f2 = d;
                    }
                }
            }
            value.push(v1);
            edge.push(f2 - f1);
        }
    }
    (value, edge)
}

/// The procedural recipe of one kind: `(size * size)` RGB texels in [0, 1].
fn procedural_rgb(kind: TerrainKind, size: usize, rng: &mut Xoshiro256PlusPlus) -> Vec<[f32; 3]> {
    let n = size * size;
    // Brightness multiplier field m and base colour; rgb = base * m.
    let (base, m): ([f32; 3], Vec<f32>) = match kind {
        TerrainKind::Asphalt => {
            let fine = value_noise(size, 128, 128, rng);
            let mid = value_noise(size, 16, 16, rng);
            let w = white(n, 0.25, rng);
            let m = (0..n)
                .map(|k| {
                    let speck = if rng.gen::<f32>() < 0.03 { 0.7 } else { 0.0 };
                    1.0 + 0.5 * (fine[k] - 0.5) + 0.15 * (mid[k] - 0.5) + w[k] + speck
                })
                .collect();
            ([0.23, 0.23, 0.24], m)
        }
        TerrainKind::Concrete => {
            let a = value_noise(size, 8, 8, rng);
            let b = value_noise(size, 64, 64, rng);
            let w = white(n, 0.02, rng);
            let m = (0..n)
                .map(|k| 1.0 + 0.08 * (a[k] - 0.5) + 0.05 * (b[k] - 0.5) + w[k])
                .collect();
            ([0.64, 0.63, 0.6], m)
        }
        TerrainKind::Grass => grass(size, rng),
        TerrainKind::Gravel => {
            let (value, edge) = cellular(size, 32, rng);
            let w = white(n, 0.08, rng);
            let m = (0..n)
                .map(|k| {
                    let gap = (edge[k] / 1.5).min(1.0);
                    (0.7 + 0.7 * value[k]) * (0.45 + 0.55 * gap) + w[k]
                })
                .collect();
            ([0.5, 0.46, 0.4], m)
        }
        TerrainKind::Rock => rock(size, rng),
        TerrainKind::Sand => sand(size, rng),
        TerrainKind::DirtMud => {
            let a = value_noise(size, 8, 8, rng);
            let b = value_noise(size, 32, 32, rng);
            let w = white(n, 0.05, rng);
            let m = (0..n)
                .map(|k| 1.0 + 0.6 * (a[k] - 0.5) + 0.2 * (b[k] - 0.5) + w[k])
                .collect();
            ([0.42, 0.31, 0.2], m)
        }
        TerrainKind::SnowIce => {
            let a = value_noise(size, 4, 4, rng);
            let w = white(n, 0.01, rng);
            let m = (0..n).map(|k| 1.0 + 0.04 * (a[k] - 0.5) + w[k]).collect();
            ([0.86, 0.91, 0.97], m)
        }
        TerrainKind::BrickPavers => brick_pavers(size, rng),
    };
    m.iter()
        .map(|&f| [base[0] * f, base[1] * f, base[2] * f])
        .collect()
}

/// Uniform white noise of amplitude `amp` over `n` pixels.
fn white(n: usize, amp: f32, rng: &mut Xoshiro256PlusPlus) -> Vec<f32> {
    (0..n)
        .map(|_| (rng.gen::<f32>() - 0.5) * 2.0 * amp)
        .collect()
}

/// Grass: blades long along y, thin along x, in two layers, and clumps. Base colour and brightness field.
fn grass(size: usize, rng: &mut Xoshiro256PlusPlus) -> ([f32; 3], Vec<f32>) {
    let n = size * size;
    // Blades: long along y, thin along x; two layers at different scales.
    let blades = value_noise(size, 128, 16, rng);
    let blades2 = value_noise(size, 64, 8, rng);
    let clumps = value_noise(size, 8, 8, rng);
    let w = white(n, 0.1, rng);
    let m = (0..n)
        .map(|k| {
            1.0 + 0.9 * (blades[k] - 0.5)
                + 0.5 * (blades2[k] - 0.5)
                + 0.3 * (clumps[k] - 0.5)
                + w[k]
        })
        .collect();
    ([0.17, 0.36, 0.1], m)
}

/// Rock: three scales of relief with dark cracks. Base colour and brightness field.
fn rock(size: usize, rng: &mut Xoshiro256PlusPlus) -> ([f32; 3], Vec<f32>) {
    let n = size * size;
    let a = value_noise(size, 4, 4, rng);
    let b = value_noise(size, 8, 8, rng);
    let c = value_noise(size, 32, 32, rng);
    let crack = value_noise(size, 8, 8, rng);
    let w = white(n, 0.04, rng);
    let m = (0..n)
        .map(|k| {
            let f = 1.0 + 0.9 * (a[k] - 0.5) + 0.5 * (b[k] - 0.5) + 0.25 * (c[k] - 0.5);
            let in_crack = (crack[k] - 0.5).abs() < 0.025;
            (if in_crack { 0.35 * f } else { f }) + w[k]
        })
        .collect();
    ([0.5, 0.49, 0.47], m)
}

/// Sand: ripples warped by a coarse field, and grain. Base colour and brightness field.
fn sand(size: usize, rng: &mut Xoshiro256PlusPlus) -> ([f32; 3], Vec<f32>) {
    let n = size * size;
    let warp = value_noise(size, 4, 4, rng);
    let grain = value_noise(size, 128, 128, rng);
    let w = white(n, 0.02, rng);
    let m = (0..n)
        .map(|k| {
            let x = (k % size) as f32 / size as f32;
            let ripple = (std::f32::consts::TAU * (8.0 * x + 1.5 * warp[k])).sin();
            1.0 + 0.05 * ripple + 0.03 * (grain[k] - 0.5) + w[k]
        })
        .collect();
    ([0.78, 0.7, 0.53], m)
}

/// Brick pavers: bricks in a running bond, each its own shade, in mortar. Base colour and brightness field.
fn brick_pavers(size: usize, rng: &mut Xoshiro256PlusPlus) -> ([f32; 3], Vec<f32>) {
    let n = size * size;
    let fine = value_noise(size, 64, 64, rng);
    let w = white(n, 0.04, rng);
    let (bw, bh) = (size / 8, size / 16);
    let n_bricks = 8 * 16 * 2;
    let shade: Vec<f32> = (0..n_bricks).map(|_| rng.gen_range(0.85..1.15)).collect();
    let mortar_m = 0.68 / 0.56;
    let m = (0..n)
        .map(|k| {
            let (i, j) = (k % size, k / size);
            let row = j / bh;
            let shifted = (i + if row % 2 == 1 { bw / 2 } else { 0 }) % size;
            let col = shifted / bw;
            let in_mortar = j % bh < 2 || shifted % bw < 2;
            if in_mortar {
                mortar_m + w[k]
            } else {
                shade[(row * 8 + col) % n_bricks] * (1.0 + 0.15 * (fine[k] - 0.5)) + w[k]
            }
        })
        .collect();
    ([0.56, 0.28, 0.19], m)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Mean luminance and mean 8×8-window standard deviation of luminance of level 0.
    fn stats(t: &MipTexture) -> (f64, f64) {
        let l0 = &t.levels[0];
        let s = l0.size;
        let lum = |p: [u8; 4]| {
            (0.2126 * f64::from(p[0]) + 0.7152 * f64::from(p[1]) + 0.0722 * f64::from(p[2])) / 255.0
        };
        let mean = l0.texels.iter().map(|&p| lum(p)).sum::<f64>() / (s * s) as f64;
        let mut std_sum = 0.0;
        let mut n_win = 0;
        for wj in (0..s).step_by(8) {
            for wi in (0..s).step_by(8) {
                let v: Vec<f64> = (0..64)
                    .map(|k| lum(l0.texels[(wj + k / 8) * s + wi + k % 8]))
                    .collect();
                let m = v.iter().sum::<f64>() / 64.0;
                std_sum += (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / 64.0).sqrt();
                n_win += 1;
            }
        }
        (mean, std_sum / n_win as f64)
    }

    #[test]
    fn procedural_kinds_are_distinguishable() {
        let set = TextureSet::procedural(1);
        let st: Vec<(TerrainKind, f64, f64)> = TerrainKind::ALL
            .iter()
            .map(|&k| {
                let (m, c) = stats(set.texture(k, 0).unwrap());
                (k, m, c)
            })
            .collect();
        for (k, m, c) in &st {
            eprintln!("{:14} mean L {:.3} local std {:.4}", k.name(), m, c);
        }
        for a in 0..st.len() {
            for b in a + 1..st.len() {
                let (ka, ma, ca) = st[a];
                let (kb, mb, cb) = st[b];
                let brightness_differs = (ma - mb).abs() >= 0.04;
                let contrast_differs = ca.max(cb) / ca.min(cb) >= 1.5;
                assert!(
                    brightness_differs || contrast_differs,
                    "{ka:?} vs {kb:?}: L {ma:.3}/{mb:.3}, std {ca:.4}/{cb:.4}"
                );
            }
        }
    }

    #[test]
    fn fast_helpers_match_std() {
        for k in 0..2000 {
            let x = 1e-6f32 * 1.013f32.powi(k);
            assert!((fast_log2(x) - x.log2()).abs() < 0.0012, "{x}");
        }
        for x in [-3.5, -3.0, -0.2, 0.0, 0.7, 2.0, 1e9, -1e9 - 0.5] {
            assert_eq!(floor_i64(x), x.floor() as i64, "{x}");
        }
    }

    #[test]
    fn pyramid_is_box_filtered_to_one_texel() {
        let set = TextureSet::procedural(3);
        let t = set.texture(TerrainKind::Gravel, 1).unwrap();
        assert_eq!(t.size(), PROCEDURAL_SIZE);
        assert_eq!(t.n_levels(), 9);
        assert_eq!(t.levels.last().unwrap().size, 1);
        // Level 1 texel (0,0) is the rounded mean of the four level-0 texels.
        let l0 = &t.levels[0].texels;
        let want = (u32::from(l0[0][0])
            + u32::from(l0[1][0])
            + u32::from(l0[PROCEDURAL_SIZE][0])
            + u32::from(l0[PROCEDURAL_SIZE + 1][0])
            + 2)
            / 4;
        assert_eq!(u32::from(t.levels[1].texels[0][0]), want);
        // The 1×1 level is close to the mean of level 0.
        let mean0 = l0.iter().map(|p| f64::from(p[1])).sum::<f64>() / l0.len() as f64;
        assert!((f64::from(t.mean_rgb()[1]) * 255.0 - mean0).abs() < 2.0);
    }

    #[test]
    fn mip_level_follows_footprint() {
        let set = TextureSet::procedural(0);
        let k = TerrainKind::Grass; // 1.0 m tile, 256 texels: texel 1/256 m
        let texel = 1.0 / 256.0;
        assert_eq!(set.mip_level(k, 0, texel * 0.5), 0.0);
        assert!((set.mip_level(k, 0, texel * 4.0) - 2.0).abs() < 1e-4);
        assert!((set.mip_level(k, 0, texel * 8.0 * 2f64.sqrt()) - 3.5).abs() < 2e-3);
        assert_eq!(set.mip_level(k, 0, 1e6), 8.0);
        // A huge footprint gives the mean colour everywhere.
        let mean = set.texture(k, 0).unwrap().mean_rgb();
        let s = set.sample(k, 0, 0.37, -12.1, 1e3);
        for c in 0..3 {
            assert!((s[c] - mean[c]).abs() < 1e-6);
        }
    }

    #[test]
    fn sampling_is_bilinear_and_wraps() {
        let set = TextureSet::procedural(0);
        let t = set.texture(TerrainKind::Rock, 0).unwrap();
        let tile = t.tile_m();
        let s = t.size() as f64;
        let texel = |i: usize, j: usize| t.levels[0].texels[j * t.size() + i];
        // At a texel centre the sample equals the texel.
        let (i, j) = (10, 20);
        let x = (i as f64 + 0.5) / s * tile;
        let y = (j as f64 + 0.5) / s * tile;
        let got = t.sample(x, y, 1e-6);
        for (c, g) in got.iter().enumerate() {
            assert!((g * 255.0 - f32::from(texel(i, j)[c])).abs() < 1e-3);
        }
        // Between texel centres: the bilinear mix (8-bit fixed point, so within 1 count).
        for (fu, fv) in [(0.5, 0.0), (0.25, 0.75), (0.9, 0.3)] {
            let got = t.sample(x + fu / s * tile, y + fv / s * tile, 1e-6);
            for (c, g) in got.iter().enumerate() {
                let v = |i: usize, j: usize| f64::from(texel(i, j)[c]);
                let want = (1.0 - fu) * (1.0 - fv) * v(i, j)
                    + fu * (1.0 - fv) * v(i + 1, j)
                    + (1.0 - fu) * fv * v(i, j + 1)
                    + fu * fv * v(i + 1, j + 1);
                assert!((f64::from(*g) * 255.0 - want).abs() <= 1.0, "{fu} {fv}");
            }
        }
        // Wrapping: one tile away (positive and negative) samples the same.
        let a = t.sample(x, y, 1e-6);
        for (dx, dy) in [(tile, 0.0), (-3.0 * tile, 2.0 * tile)] {
            let b = t.sample(x + dx, y + dy, 1e-6);
            for c in 0..3 {
                assert!((a[c] - b[c]).abs() < 1e-4);
            }
        }
    }

    #[test]
    fn dithered_sample_is_one_of_the_two_levels_in_the_trilinear_proportion() {
        let set = TextureSet::procedural(2);
        let t = set.texture(TerrainKind::Gravel, 0).unwrap();
        let texel_m = t.tile_m() / t.size() as f64;
        let (lod, lo) = (2.3f64, 2usize);
        let fp2 = ((texel_m * lod.exp2()).powi(2)) as f32;
        let mut n_hi = 0;
        let n = 4000;
        for k in 0..n {
            // One point per level-0 texel along a diagonal band (distinct dither hashes).
            let x = (k % 200) as f64 * texel_m * 1.37 + 0.1;
            let y = (k / 200) as f64 * texel_m * 2.11 - 0.3;
            let u = floor_i64(x * t.fx_per_m);
            let v = floor_i64(y * t.fx_per_m);
            let got = t.sample_counts_dithered(x, y, fp2);
            let a = t.bilinear(lo, u, v);
            let b = t.bilinear(lo + 1, u, v);
            if got == b && got != a {
                n_hi += 1;
            } else {
                assert_eq!(got, a, "sample {k}");
            }
            // The trilinear sample lies between the two.
            let tri = t.sample_counts(x, y, fp2);
            for c in 0..3 {
                assert!(tri[c] >= a[c].min(b[c]) - 1e-3 && tri[c] <= a[c].max(b[c]) + 1e-3);
            }
        }
        let frac = f64::from(n_hi) / f64::from(n);
        // P(upper level) = fractional part of the level, 0.3 (minus texels equal on both).
        assert!((frac - 0.3).abs() < 0.04, "{frac}");
        // A huge footprint gives the mean colour.
        let mean = t.mean_rgb();
        let s = t.sample_counts_dithered(1.0, 2.0, 1e12);
        for c in 0..3 {
            assert!((s[c] / 255.0 - mean[c]).abs() < 1e-6);
        }
    }

    #[test]
    fn procedural_is_deterministic() {
        let a = TextureSet::procedural(9);
        let b = TextureSet::procedural(9);
        let c = TextureSet::procedural(10);
        let k = TerrainKind::Sand;
        assert_eq!(
            a.texture(k, 0).unwrap().levels[0].texels,
            b.texture(k, 0).unwrap().levels[0].texels
        );
        assert_ne!(
            a.texture(k, 0).unwrap().levels[0].texels,
            c.texture(k, 0).unwrap().levels[0].texels
        );
        assert_eq!(a.n_variants(k), PROCEDURAL_VARIANTS as usize);
        // Variants wrap modulo the count.
        assert_eq!(
            a.sample(k, 0, 0.3, 0.4, 0.01),
            a.sample(k, PROCEDURAL_VARIANTS, 0.3, 0.4, 0.01)
        );
    }

    fn write_png(path: &Path, w: u32, h: u32, rgb: [u8; 3]) {
        let img = image::RgbImage::from_pixel(w, h, image::Rgb(rgb));
        img.save(path).unwrap();
    }

    #[test]
    fn from_dir_loads_sorted_photos_and_reports_missing_kind() {
        let tmp = tempfile::tempdir().unwrap();
        for (n, kind) in TerrainKind::ALL.iter().enumerate() {
            let d = tmp.path().join(kind.name());
            std::fs::create_dir(&d).unwrap();
            let v = (n * 25) as u8;
            // "b.png" sorts after "a.png"; a non-image file is ignored.
            write_png(&d.join("b.png"), 40, 24, [v, 200, 10]);
            write_png(&d.join("a.png"), 16, 16, [v, 100, 50]);
            std::fs::write(d.join("notes.txt"), "x").unwrap();
        }
        let set = TextureSet::from_dir(tmp.path(), 1).unwrap();
        for (n, kind) in TerrainKind::ALL.iter().enumerate() {
            assert_eq!(set.n_variants(*kind), 1);
            let t = set.texture(*kind, 0).unwrap();
            assert_eq!(t.size(), 16);
            let s = set.sample(*kind, 0, 0.1, 0.2, 0.001);
            let want = [(n * 25) as f32, 100.0, 50.0];
            for c in 0..3 {
                assert!((s[c] * 255.0 - want[c]).abs() < 0.5, "{kind:?} {s:?}");
            }
        }
        let all = TextureSet::from_dir(tmp.path(), 0).unwrap();
        let t = all.texture(TerrainKind::Rock, 1).unwrap();
        // 40×24 is cropped to 24×24 and resampled to 16×16.
        assert_eq!(t.size(), 16);
        let s = all.sample(TerrainKind::Rock, 1, 0.5, 0.5, 0.001);
        assert!((s[1] * 255.0 - 200.0).abs() < 0.5);

        std::fs::remove_file(tmp.path().join("sand/a.png")).unwrap();
        std::fs::remove_file(tmp.path().join("sand/b.png")).unwrap();
        let err = TextureSet::from_dir(tmp.path(), 0).unwrap_err();
        match &err {
            TextureError::MissingKind { kind, dir } => {
                assert_eq!(*kind, "sand");
                assert!(dir.ends_with("sand"));
            }
            other => panic!("wrong error {other:?}"),
        }
        assert!(err.to_string().contains("sand"));
    }
}
