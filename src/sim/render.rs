//! The simulated camera: renders the flat ground of a [`World`] as a pinhole camera sees it
//! (rectified, no distortion), with a sky above the horizon, mip-mapped texture filtering
//! from exact per-pixel ray differentials (bilinear on a level dithered between the two
//! nearest, fixed on the ground: trilinear in expectation at half the texture reads),
//! region tint, lighting, exposure and sensor noise.
//! Also a JPEG encoder helper and a slowly drifting exposure.
//!
//! Frames: the camera optical frame is z forward, x right, y down (REP 103); the world is
//! odom: x, y on the ground, z up, ground at z = 0. `odom_from_camera` maps optical-frame
//! points to odom.

use crate::hash::splitmix64;
use image::RgbImage;
use nalgebra::{Isometry3, Point3, Vector3};
use rand::SeedableRng;
use rand_distr_free::standard_normal;
use rand_xoshiro::Xoshiro256PlusPlus;
use rayon::prelude::*;

use super::texture::TextureSet;
use crate::truth::world::World;

/// Sensor noise standard deviation, in 8-bit counts.
pub const NOISE_SIGMA_COUNTS: f32 = 2.0;

/// Rays (a, b, 1) rotated to odom whose downward component −d_z is at most this are sky.
const HORIZON_EPS: f64 = 1e-9;

/// Ground points further than this (metres) are drawn with the coarsest mip level.
const MAX_RANGE_M: f64 = 5_000.0;

/// Why a frame could not be encoded.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    #[error("JPEG encoding failed")]
    Jpeg(#[from] image::ImageError),
    #[error(transparent)]
    Encode(#[from] crate::log::camera::JpegError),
}

/// A pinhole camera renderer with precomputed rays (one per row; rays are affine along a
/// row) and a tabulated sensor-noise stream.
#[derive(Debug, Clone)]
pub struct Renderer {
    width: u32,
    height: u32,
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    /// (height) optical-frame rays ((0 − cx)/fx, (v − cy)/fy, 1) of the first pixel of each
    /// row; pixel centres at integer (u, v) (the ROS/OpenCV convention). Along a row the ray
    /// is affine in u (+1/fx in optical x per pixel), so one ray per row is exact.
    row_rays: Vec<[f64; 2]>,
    /// (NOISE_TABLE_LEN + 3·width) Gaussian sensor-noise samples in counts, σ =
    /// NOISE_SIGMA_COUNTS (the last 3·width repeat the first); each image row reads a
    /// window at a random (seeded) offset below NOISE_TABLE_LEN.
    noise: Vec<f32>,
}

/// Pixels per chunk of a row (the colour buffer before gain and noise).
const CHUNK: usize = 64;

/// Length of the noise table (a power of two, ≥ 3 × the widest row we expect).
const NOISE_TABLE_LEN: usize = 1 << 16;

/// Per-frame constants: the camera pose and the ray-differential directions in odom.
struct Frame {
    /// Rotation odom_from_camera, row-major.
    r: [[f64; 3]; 3],
    /// Camera centre in odom.
    c: [f64; 3],
    /// d(ray)/du and d(ray)/dv in odom (the first and second rotation columns / fx, fy).
    du: [f64; 3],
    dv: [f64; 3],
}

/// The ground hit of one pixel ray.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroundHit {
    /// Ground point in odom (z = 0).
    pub x_m: f64,
    pub y_m: f64,
    /// Distance from the camera centre along the ray.
    pub range_m: f64,
    /// Pixel footprint on the ground: the larger of |∂P/∂u| and |∂P/∂v| (one-pixel steps).
    pub footprint_m: f64,
}

impl Frame {
    fn new(r: &Renderer, odom_from_camera: &Isometry3<f64>) -> Frame {
        let m = odom_from_camera.rotation.to_rotation_matrix();
        let m = m.matrix();
        let t = odom_from_camera.translation.vector;
        let row = |i: usize| [m[(i, 0)], m[(i, 1)], m[(i, 2)]];
        Frame {
            r: [row(0), row(1), row(2)],
            c: [t.x, t.y, t.z],
            du: [m[(0, 0)] / r.fx, m[(1, 0)] / r.fx, m[(2, 0)] / r.fx],
            dv: [m[(0, 1)] / r.fy, m[(1, 1)] / r.fy, m[(2, 1)] / r.fy],
        }
    }

    /// World ray (not normalised) for an optical ray (a, b, 1).
    #[inline]
    fn ray(&self, a: f64, b: f64) -> [f64; 3] {
        let r = &self.r;
        [
            r[0][0] * a + r[0][1] * b + r[0][2],
            r[1][0] * a + r[1][1] * b + r[1][2],
            r[2][0] * a + r[2][1] * b + r[2][2],
        ]
    }

    /// Ground intersection and ray-differential footprint of world ray `d`, or `None` for
    /// sky (ray not going down) or a camera at or below the ground.
    ///
    /// P = C + t·d with t = h / (−d_z); differentiating, ∂P = t·(∂d + d·∂d_z / (−d_z)).
    ///
    /// Rays are (a, b, 1) rotated, so |d| ≥ 1 and an absolute horizon threshold suffices.
    /// `range_m` is filled by [`Frame::hit`]; this hot version leaves it at `t` (≤ range).
    #[inline(always)]
    fn hit_fast(&self, d: [f64; 3]) -> Option<GroundHit> {
        let h = self.c[2];
        if h <= 0.0 || -d[2] <= HORIZON_EPS {
            return None;
        }
        let inv = 1.0 / -d[2];
        let t = h * inv;
        let diff2 = |e: [f64; 3]| {
            let k = e[2] * inv;
            let px = e[0] + d[0] * k;
            let py = e[1] + d[1] * k;
            px * px + py * py
        };
        let footprint_m = t * diff2(self.du).max(diff2(self.dv)).sqrt();
        Some(GroundHit {
            x_m: self.c[0] + t * d[0],
            y_m: self.c[1] + t * d[1],
            range_m: t,
            footprint_m,
        })
    }

    fn hit(&self, d: [f64; 3]) -> Option<GroundHit> {
        let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        self.hit_fast(d).map(|h| GroundHit {
            range_m: h.range_m * len,
            ..h
        })
    }
}

/// Approximately Gaussian noise, unit standard deviation, from 32 random bits: the sum of
/// four uniform bytes (Irwin–Hall, mean 510, σ = √(4·(256² − 1)/12) ≈ 147.8).
/// The renderer tabulates it once (see `Renderer::noise`).
#[inline]
fn gauss_from_bits(bits: u32) -> f32 {
    let s = (bits & 0xFF) + ((bits >> 8) & 0xFF) + ((bits >> 16) & 0xFF) + (bits >> 24);
    (s as f32 - 510.0) * (1.0 / 147.801_22)
}

/// Sky colour for a unit-free elevation `s` = d_z / |d| (0 at the horizon, 1 at zenith):
/// pale near the horizon, deeper blue above.
#[inline]
fn sky_rgb(s: f64) -> [f32; 3] {
    let t = (s.clamp(0.0, 1.0) as f32).sqrt();
    let horizon = [0.86f32, 0.89, 0.93];
    let zenith = [0.38f32, 0.55, 0.84];
    [
        horizon[0] + t * (zenith[0] - horizon[0]),
        horizon[1] + t * (zenith[1] - horizon[1]),
        horizon[2] + t * (zenith[2] - horizon[2]),
    ]
}

impl Renderer {
    /// A renderer for `width × height` images with pinhole intrinsics (pixels).
    pub fn new(width: u32, height: u32, fx: f64, fy: f64, cx: f64, cy: f64) -> Renderer {
        let row_rays = (0..height)
            .map(|v| [-cx / fx, (f64::from(v) - cy) / fy])
            .collect();
        // Irwin–Hall sums of four uniform bytes from a fixed hash stream: mean 510,
        // σ = √(4·(256² − 1)/12) ≈ 147.8.
        let mut noise: Vec<f32> = (0..NOISE_TABLE_LEN as u64)
            .map(|k| {
                NOISE_SIGMA_COUNTS * gauss_from_bits(splitmix64(k ^ 0xA5A5_5A5A_0F0F_F0F0) as u32)
            })
            .collect();
        let mean = noise.iter().sum::<f32>() / NOISE_TABLE_LEN as f32;
        noise.iter_mut().for_each(|n| *n -= mean);
        // Padded with a copy of its start, so that a row's window (3·width values from any
        // offset) is one contiguous slice that wraps like the table.
        let pad: Vec<f32> = (0..3 * width as usize)
            .map(|k| noise[k % NOISE_TABLE_LEN])
            .collect();
        noise.extend(pad);
        Renderer {
            width,
            height,
            fx,
            fy,
            cx,
            cy,
            row_rays,
            noise,
        }
    }

    pub fn width(&self) -> u32 {
        self.width
    }

    pub fn height(&self) -> u32 {
        self.height
    }

    /// (fx, fy, cx, cy) in pixels.
    pub fn intrinsics(&self) -> (f64, f64, f64, f64) {
        (self.fx, self.fy, self.cx, self.cy)
    }

    /// Where the ray of pixel (u, v) (pixel centres at integers, may be fractional) meets
    /// the ground, or `None` above the horizon.
    pub fn ground_hit(
        &self,
        u: f64,
        v: f64,
        odom_from_camera: &Isometry3<f64>,
    ) -> Option<GroundHit> {
        let f = Frame::new(self, odom_from_camera);
        f.hit(f.ray((u - self.cx) / self.fx, (v - self.cy) / self.fy))
    }

    /// The ground point of pixel (u, v) in odom, or `None` above the horizon.
    pub fn ground_point(
        &self,
        u: f64,
        v: f64,
        odom_from_camera: &Isometry3<f64>,
    ) -> Option<Point3<f64>> {
        self.ground_hit(u, v, odom_from_camera)
            .map(|h| Point3::new(h.x_m, h.y_m, 0.0))
    }

    /// Renders one frame. `exposure` multiplies every colour (1 = nominal; see
    /// [`ExposureDrift`]), as does `world.lighting`; sensor noise (σ =
    /// [`NOISE_SIGMA_COUNTS`] counts per channel) is deterministic in `rng_seed`.
    ///
    /// Pixel colour = texture(kind, variant, dithered-mip bilinear at the ray-differential
    /// footprint)
    /// × region tint × lighting × exposure + noise, clamped and rounded to u8.
    pub fn render(
        &mut self,
        world: &World,
        textures: &TextureSet,
        odom_from_camera: &Isometry3<f64>,
        exposure: f32,
        rng_seed: u64,
    ) -> RgbImage {
        self.render_frame(world, textures, odom_from_camera, exposure, rng_seed)
    }

    /// [`Renderer::render`] through a shared reference, so that several frames can be
    /// rendered at once.
    pub fn render_frame(
        &self,
        world: &World,
        textures: &TextureSet,
        odom_from_camera: &Isometry3<f64>,
        exposure: f32,
        rng_seed: u64,
    ) -> RgbImage {
        let frame = Frame::new(self, odom_from_camera);
        let width = self.width as usize;
        let gain = (exposure * world.lighting).max(0.0) * 255.0;
        let noise_seed = splitmix64(rng_seed ^ 0x5EED_CA3E_7A5E_u64);
        let mut buf = vec![0u8; width * self.height as usize * 3];
        if width == 0 {
            return RgbImage::new(self.width, self.height);
        }
        let h = frame.c[2];
        let (du, dv) = (frame.du, frame.dv);
        buf.par_chunks_mut(width * 3)
            .zip(self.row_rays.par_iter())
            .enumerate()
            .for_each(|(v, (row, row_ray))| {
                // Each row reads 3·width consecutive noise values from a seeded offset.
                let offset =
                    (splitmix64(noise_seed ^ (v as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15))
                        as usize)
                        & (NOISE_TABLE_LEN - 1);
                let noise = self.noise.get(offset..offset + 3 * width).unwrap_or(&[]);
                let mut last_region = usize::MAX;
                let mut tex = None;
                // Region tint / 255 (textures are sampled in counts).
                let mut tint = [1.0f32 / 255.0; 3];
                // Along a row the odom ray is affine in u: d(u) = d(0) + u·∂d/∂u.
                let d0 = frame.ray(row_ray[0], row_ray[1]);
                // Colour before gain and noise: (3·CHUNK) RGB, 1.0 = full scale.
                let mut col = [0.0f32; 3 * CHUNK];
                for (c, (out, nz)) in row
                    .chunks_mut(3 * CHUNK)
                    .zip(noise.chunks(3 * CHUNK))
                    .enumerate()
                {
                    let u0 = c * CHUNK;
                    for (k, rgb) in col.chunks_exact_mut(3).take(out.len() / 3).enumerate() {
                        let uf = (u0 + k) as f64;
                        let d = [d0[0] + uf * du[0], d0[1] + uf * du[1], d0[2] + uf * du[2]];
                        let c = if h > 0.0 && -d[2] > HORIZON_EPS {
                            // P = C + t·d with t = h / (−d_z); ∂P = t·(∂d + d·∂d_z / (−d_z)).
                            let inv = -1.0 / d[2];
                            let t = h * inv;
                            let x = frame.c[0] + t * d[0];
                            let y = frame.c[1] + t * d[1];
                            let diff2 = |e: [f64; 3]| {
                                let k = e[2] * inv;
                                let px = e[0] + d[0] * k;
                                let py = e[1] + d[1] * k;
                                px * px + py * py
                            };
                            // Squared footprint; beyond MAX_RANGE_M (t ≤ range) the coarsest
                            // level.
                            let fp2 = if t > MAX_RANGE_M {
                                1e12
                            } else {
                                (t * t * diff2(du).max(diff2(dv))) as f32
                            };
                            let ri = world.region_index_at(x, y);
                            if ri != last_region {
                                let region = world.regions().get(ri);
                                tex = region
                                    .and_then(|r| textures.texture(r.kind, r.texture_variant));
                                tint = region
                                    .map_or([1.0; 3], |r| r.tint)
                                    .map(|t| t * (1.0 / 255.0));
                                last_region = ri;
                            }
                            let s = tex.map_or([127.5; 3], |t| t.sample_counts_dithered(x, y, fp2));
                            [s[0] * tint[0], s[1] * tint[1], s[2] * tint[2]]
                        } else {
                            let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
                            sky_rgb(d[2] / len)
                        };
                        rgb.copy_from_slice(&c);
                    }
                    // Gain, noise, rounding: straight-line code over the chunk.
                    for ((o, &cv), &n) in out.iter_mut().zip(col.iter()).zip(nz) {
                        // `as` saturates to 0..=255 (NaN → 0), which is the clamp.
                        *o = (cv * gain + n + 0.5) as u8;
                    }
                }
            });
        RgbImage::from_raw(self.width, self.height, buf)
            .unwrap_or_else(|| RgbImage::new(self.width, self.height))
    }
}

/// A slowly drifting camera exposure: 1 + x where x is a seeded Ornstein–Uhlenbeck random
/// walk with time constant `tau_s` and stationary standard deviation `amplitude / 2`,
/// clamped to ±`amplitude` (default: ±10 % over ~20 s).
#[derive(Debug, Clone)]
pub struct ExposureDrift {
    rng: Xoshiro256PlusPlus,
    x: f64,
    amplitude: f64,
    tau_s: f64,
}

impl ExposureDrift {
    /// ±10 % drift with a 20 s time constant.
    pub fn new(seed: u64) -> ExposureDrift {
        ExposureDrift::with_params(seed, 0.10, 20.0)
    }

    /// Drift of at most ±`amplitude` (fraction) with time constant `tau_s` seconds.
    pub fn with_params(seed: u64, amplitude: f64, tau_s: f64) -> ExposureDrift {
        ExposureDrift {
            rng: Xoshiro256PlusPlus::seed_from_u64(seed),
            x: 0.0,
            amplitude: amplitude.abs(),
            tau_s: tau_s.max(1e-3),
        }
    }

    /// Current exposure multiplier.
    pub fn exposure(&self) -> f32 {
        (1.0 + self.x) as f32
    }

    /// Advances by `dt_s` seconds and returns the new exposure multiplier.
    pub fn step(&mut self, dt_s: f64) -> f32 {
        let dt = dt_s.max(0.0);
        let sigma_stationary = self.amplitude / 2.0;
        // Exact OU update: x ← x·e^(−dt/τ) + σ·√(1 − e^(−2dt/τ))·N(0, 1).
        let decay = (-dt / self.tau_s).exp();
        let n = standard_normal(&mut self.rng);
        self.x = self.x * decay + sigma_stationary * (1.0 - decay * decay).sqrt() * n;
        self.x = self.x.clamp(-self.amplitude, self.amplitude);
        self.exposure()
    }
}

/// A standard normal draw without the `rand_distr` crate (Box–Muller).
mod rand_distr_free {
    use rand::Rng;

    pub fn standard_normal<R: Rng>(rng: &mut R) -> f64 {
        let u1: f64 = 1.0 - rng.gen::<f64>(); // (0, 1]
        let u2: f64 = rng.gen();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

/// The optical-frame pose of a camera at `position` (odom), looking along the ground
/// heading `yaw_rad` (from +x, counter-clockwise) and pitched down by `pitch_down_rad`,
/// with no roll: optical z forward, x right, y down.
pub fn camera_pose(position: Point3<f64>, yaw_rad: f64, pitch_down_rad: f64) -> Isometry3<f64> {
    let (sy, cy) = yaw_rad.sin_cos();
    let (sp, cp) = pitch_down_rad.sin_cos();
    let z = Vector3::new(cp * cy, cp * sy, -sp); // forward, tilted down
    let x = Vector3::new(sy, -cy, 0.0); // right
    let y = z.cross(&x); // down-ish
    let m = nalgebra::Matrix3::from_columns(&[x, y, z]);
    let rot = nalgebra::UnitQuaternion::from_rotation_matrix(
        &nalgebra::Rotation3::from_matrix_unchecked(m),
    );
    Isometry3::from_parts(position.coords.into(), rot)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::truth::world::TerrainKind;

    const W: u32 = 640;
    const H: u32 = 480;
    const F: f64 = 500.0;
    const CX: f64 = 319.5;
    const CY: f64 = 239.5;

    fn pose() -> Isometry3<f64> {
        camera_pose(Point3::new(0.0, 0.0, 0.8), 0.0, 20f64.to_radians())
    }

    fn px(img: &RgbImage, u: u32, v: u32) -> [f64; 3] {
        let p = img.get_pixel(u, v);
        [f64::from(p[0]), f64::from(p[1]), f64::from(p[2])]
    }

    fn mean_lum(img: &RgbImage, u0: u32, u1: u32, v0: u32, v1: u32) -> f64 {
        let mut s = 0.0;
        let mut n = 0.0;
        for v in v0..v1 {
            for u in u0..u1 {
                let p = px(img, u, v);
                s += (p[0] + p[1] + p[2]) / 3.0;
                n += 1.0;
            }
        }
        s / n
    }

    #[test]
    fn camera_pose_axes() {
        let p = pose();
        let r = p.rotation;
        let pitch = 20f64.to_radians();
        let z = r * Vector3::z();
        assert!((z - Vector3::new(pitch.cos(), 0.0, -pitch.sin())).norm() < 1e-12);
        let x = r * Vector3::x();
        assert!((x - Vector3::new(0.0, -1.0, 0.0)).norm() < 1e-12);
        let y = r * Vector3::y();
        assert!(y.z < 0.0, "optical y points down");
    }

    #[test]
    fn principal_point_hits_ground_at_h_over_tan_pitch() {
        let r = Renderer::new(W, H, F, F, CX, CY);
        let pitch = 20f64.to_radians();
        let g = r.ground_point(CX, CY, &pose()).unwrap();
        assert!((g.x - 0.8 / pitch.tan()).abs() < 1e-9, "{g}");
        assert!(g.y.abs() < 1e-9);
        // A pixel right of centre lands at negative y (the vehicle's right).
        let g = r.ground_point(CX + 100.0, CY, &pose()).unwrap();
        assert!(g.y < 0.0);
        // Row v: depression angle pitch + atan((v − cy)/fy), range h / tan(depression).
        let v = CY + 120.0;
        let dep = pitch + (120.0 / F).atan();
        let g = r.ground_point(CX, v, &pose()).unwrap();
        assert!((g.x - 0.8 / dep.tan()).abs() < 1e-9);
        // Above the horizon row there is no ground.
        let horizon_v = CY - F * pitch.tan();
        assert!(r.ground_point(CX, horizon_v - 0.5, &pose()).is_none());
        assert!(r.ground_point(CX, horizon_v + 0.5, &pose()).is_some());
    }

    #[test]
    fn footprint_matches_formula_and_grows_with_range() {
        let r = Renderer::new(W, H, F, F, CX, CY);
        let pitch = 20f64.to_radians();
        let h = 0.8;
        // At the principal point: across-track h/(f sin p), along-track h/(f sin² p).
        let hit = r.ground_hit(CX, CY, &pose()).unwrap();
        let want = h / (F * pitch.sin().powi(2));
        assert!((hit.footprint_m - want).abs() / want < 1e-9, "{hit:?}");
        assert!((hit.range_m - h / pitch.sin()).abs() < 1e-9);
        // Numerical check: distance between the ground points of v and v + 1.
        let v = CY + 100.0;
        let a = r.ground_point(CX, v - 0.5, &pose()).unwrap();
        let b = r.ground_point(CX, v + 0.5, &pose()).unwrap();
        let fp = r.ground_hit(CX, v, &pose()).unwrap().footprint_m;
        assert!(((a - b).norm() - fp).abs() / fp < 1e-3);
        // Mip level increases with range (rows towards the horizon).
        let tex = TextureSet::procedural(0);
        let mut last = (0.0, -1.0f32);
        let mut rows = Vec::new();
        for v in (60..H).rev().step_by(20) {
            let hit = r.ground_hit(CX, f64::from(v), &pose()).unwrap();
            let lod = tex.mip_level(TerrainKind::Grass, 0, hit.footprint_m);
            assert!(hit.range_m > last.0);
            assert!(lod >= last.1);
            last = (hit.range_m, lod);
            rows.push(lod);
        }
        assert!(
            rows.last().unwrap() - rows.first().unwrap() > 3.0,
            "{rows:?}"
        );
    }

    #[test]
    fn split_world_left_kind_on_left_of_image_and_sky_above_horizon() {
        let mut r = Renderer::new(W, H, F, F, CX, CY);
        let tex = TextureSet::procedural(2);
        // Bright ice on the left (y > 0), dark asphalt on the right.
        let world = World::split(TerrainKind::SnowIce, TerrainKind::Asphalt);
        let img = r.render(&world, &tex, &pose(), 1.0, 1);
        let (v0, v1) = (CY as u32, CY as u32 + 200);
        let left = mean_lum(&img, 200, 310, v0, v1);
        let right = mean_lum(&img, 330, 440, v0, v1);
        assert!(left > 180.0 && right < 110.0, "left {left} right {right}");
        // The boundary is exactly the column through cx: the y = 0 line projects there
        // for a camera on y = 0 with no roll. Columns 319 and 320 straddle cx = 319.5.
        for v in (v0..v1).step_by(10) {
            let l = px(&img, 318, v);
            let rr = px(&img, 321, v);
            assert!(l[0] > rr[0] + 80.0, "row {v}: {l:?} vs {rr:?}");
        }
        // Sky rows (above horizon row cy − fy tan(pitch) ≈ 57.5) are sky: blue ≥ red,
        // brighter near the horizon than at the top.
        let horizon_v = CY - F * 20f64.to_radians().tan();
        let top = px(&img, 100, 0);
        let near = px(&img, 100, (horizon_v - 3.0) as u32);
        assert!(top[2] > top[0] + 30.0, "{top:?}");
        assert!(near[0] + near[1] > top[0] + top[1], "{near:?} {top:?}");
        // Just below the horizon on the right: far asphalt, darker than sky.
        let below = px(&img, 500, (horizon_v + 3.0) as u32);
        assert!(below[0] < near[0] - 60.0, "{below:?}");
    }

    #[test]
    fn step_world_boundary_row() {
        let mut r = Renderer::new(W, H, F, F, CX, CY);
        let tex = TextureSet::procedural(2);
        let x_step = 0.8 / 20f64.to_radians().tan(); // the principal point's ground range
        let world = World::step(TerrainKind::Asphalt, TerrainKind::SnowIce, x_step);
        let img = r.render(&world, &tex, &pose(), 1.0, 5);
        // Nearer rows (below cy) are asphalt, further rows (above cy) are ice.
        let near = mean_lum(&img, 200, 440, CY as u32 + 2, CY as u32 + 20);
        let far = mean_lum(&img, 200, 440, CY as u32 - 20, CY as u32 - 2);
        assert!(far > near + 80.0, "near {near} far {far}");
    }

    #[test]
    fn distant_ground_is_blurred_not_aliased() {
        let mut r = Renderer::new(W, H, F, F, CX, CY);
        let tex = TextureSet::procedural(4);
        let world = World::uniform(TerrainKind::BrickPavers);
        let img = r.render(&world, &tex, &pose(), 1.0, 0);
        let local_std = |v0: u32| {
            let mut s = 0.0;
            let mut n = 0.0;
            for v in v0..v0 + 8 {
                let m = mean_lum(&img, 100, 540, v, v + 1);
                for u in 100..540 {
                    let p = px(&img, u, v);
                    s += ((p[0] + p[1] + p[2]) / 3.0 - m).powi(2);
                    n += 1.0;
                }
            }
            (s / n).sqrt()
        };
        let near = local_std(440);
        let far = local_std(62);
        // Far rows are nearly the mean colour (plus noise ≈ 2/√3 counts), near rows are not.
        assert!(far < 4.0, "far std {far}");
        assert!(near > 3.0 * far, "near {near} far {far}");
    }

    #[test]
    fn render_is_deterministic_and_noise_has_the_right_sigma() {
        let mut r = Renderer::new(160, 120, 125.0, 125.0, 79.5, 59.5);
        let tex = TextureSet::procedural(0);
        let world = World::generate(1, &[], 40.0);
        let a = r.render(&world, &tex, &pose(), 1.0, 77);
        let b = r.render(&world, &tex, &pose(), 1.0, 77);
        let c = r.render(&world, &tex, &pose(), 1.0, 78);
        assert_eq!(a.as_raw(), b.as_raw());
        assert_ne!(a.as_raw(), c.as_raw());
        // Same scene, two noise seeds: the difference has std √2·σ.
        let diffs: Vec<f64> = a
            .as_raw()
            .iter()
            .zip(c.as_raw())
            .map(|(&x, &y)| f64::from(x) - f64::from(y))
            .collect();
        let m = diffs.iter().sum::<f64>() / diffs.len() as f64;
        let sd = (diffs.iter().map(|d| (d - m).powi(2)).sum::<f64>() / diffs.len() as f64).sqrt();
        let want = 2f64.sqrt() * f64::from(NOISE_SIGMA_COUNTS);
        assert!((sd - want).abs() < 0.25, "sd {sd} want {want}");
        assert!(m.abs() < 0.05);
    }

    #[test]
    fn exposure_and_lighting_scale_brightness() {
        let mut r = Renderer::new(160, 120, 125.0, 125.0, 79.5, 59.5);
        let tex = TextureSet::procedural(0);
        let world = World::uniform(TerrainKind::Concrete);
        let base = r.render(&world, &tex, &pose(), 1.0, 3);
        let dim = r.render(&world.clone().with_lighting(0.8), &tex, &pose(), 1.0, 3);
        let bright = r.render(&world, &tex, &pose(), 1.2, 3);
        let lb = mean_lum(&base, 0, 160, 70, 120);
        let ld = mean_lum(&dim, 0, 160, 70, 120);
        let lbr = mean_lum(&bright, 0, 160, 70, 120);
        assert!((ld / lb - 0.8).abs() < 0.01, "{ld} {lb}");
        assert!((lbr / lb - 1.2).abs() < 0.01, "{lbr} {lb}");
    }

    /// Manual timing (not a check): `cargo test --release --lib timing_report -- --ignored
    /// --nocapture`; the criterion bench `sim_render` is the real measurement.
    #[test]
    #[ignore]
    fn timing_report() {
        let world = World::generate(1, &[], 150.0);
        let tex = TextureSet::procedural(1);
        let mut r = Renderer::new(W, H, F, F, CX, CY);
        let p = camera_pose(Point3::new(3.0, 1.0, 0.8), 0.3, 20f64.to_radians());
        let n: u64 = std::env::var("TIMING_N")
            .ok()
            .and_then(|s| s.parse().ok())
            .unwrap_or(30);
        let t0 = std::time::Instant::now();
        for k in 0..n {
            std::hint::black_box(r.render(&world, &tex, &p, 1.0, k));
        }
        let dt = t0.elapsed().as_secs_f64() / n as f64;
        if let Ok(path) = std::env::var("TIMING_PNG") {
            let img = r.render(&world, &tex, &p, 1.0, 0);
            img.save(&path).unwrap();
            if let Ok(photos) =
                TextureSet::from_dir(std::path::Path::new("/work/shared/textures"), 2)
            {
                let img = r.render(&world, &photos, &p, 1.0, 0);
                img.save(format!("{path}.photos.png")).unwrap();
            }
        }
        let uni = World::uniform(TerrainKind::Grass);
        let t1 = std::time::Instant::now();
        for k in 0..n {
            std::hint::black_box(r.render(&uni, &tex, &p, 1.0, k));
        }
        let sky = camera_pose(Point3::new(3.0, 1.0, 0.8), 0.3, -60f64.to_radians());
        let t2 = std::time::Instant::now();
        for k in 0..n {
            std::hint::black_box(r.render(&uni, &tex, &sky, 1.0, k));
        }
        let t3 = std::time::Instant::now();
        eprintln!(
            "uniform {:.2} ms, sky {:.2} ms",
            (t2 - t1).as_secs_f64() * 1e3 / n as f64,
            (t3 - t2).as_secs_f64() * 1e3 / n as f64
        );
        eprintln!(
            "render {:.2} ms/frame, {:.1} ns/pixel·thread",
            dt * 1e3,
            dt * 1e9 / f64::from(W * H) * rayon::current_num_threads() as f64
        );
    }

    #[test]
    fn jpeg_round_trip() {
        let mut r = Renderer::new(160, 120, 125.0, 125.0, 79.5, 59.5);
        let tex = TextureSet::procedural(0);
        let img = r.render(&World::uniform(TerrainKind::Grass), &tex, &pose(), 1.0, 0);
        let jpg = crate::log::camera::encode_jpeg(&img, 90).unwrap();
        assert_eq!(&jpg[..2], &[0xFF, 0xD8]);
        let back = image::load_from_memory(&jpg).unwrap().to_rgb8();
        assert_eq!(back.dimensions(), (160, 120));
        let err: f64 = img
            .as_raw()
            .iter()
            .zip(back.as_raw())
            .map(|(&a, &b)| (f64::from(a) - f64::from(b)).abs())
            .sum::<f64>()
            / img.as_raw().len() as f64;
        assert!(err < 12.0, "mean abs JPEG error {err}");
    }

    #[test]
    fn exposure_drift_stays_bounded_and_moves_slowly() {
        let mut d = ExposureDrift::new(5);
        let mut min = f32::MAX;
        let mut max = f32::MIN;
        let mut max_step = 0.0f32;
        let mut prev = d.exposure();
        for _ in 0..(15 * 600) {
            let e = d.step(1.0 / 15.0);
            min = min.min(e);
            max = max.max(e);
            max_step = max_step.max((e - prev).abs());
            prev = e;
        }
        assert!(min >= 0.9 - 1e-6 && max <= 1.1 + 1e-6, "{min} {max}");
        assert!(max - min > 0.05, "should drift: {min} {max}");
        assert!(max_step < 0.02, "per-frame step {max_step}");
        let mut a = ExposureDrift::new(9);
        let mut b = ExposureDrift::new(9);
        assert_eq!(a.step(0.1), b.step(0.1));
    }
}
