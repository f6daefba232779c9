//! The camera over flat ground: pixel rays in `base_footprint`, pixel ↔ ground projection,
//! the horizon row and the rows of the image whose ground lies within range. A pinhole, or a
//! pinhole behind a lens whose distortion camera_info gives (`plumb_bob`,
//! `rational_polynomial`: OpenCV's model), so `image_raw` straight from a camera is projected
//! right.
//!
//! Pixel coordinates `(u, v)` are continuous, in the OpenCV/CameraInfo convention: the centre
//! of pixel column `i` is at `u = i` (so pixel `i` spans `[i − 0.5, i + 0.5)`), `v` grows down.

use nalgebra::{
    Isometry3, Matrix3, Point2, Point3, Rotation3, Translation3, UnitQuaternion, Vector3,
};

use super::GeometryError;

/// A ray whose unit direction has a z component above `-HORIZON_EPS` is taken as at or above
/// the horizon: it never meets the ground in front.
const HORIZON_EPS: f64 = 1e-9;
/// A point whose camera-frame depth is below this is behind (or on) the image plane.
const MIN_DEPTH_M: f64 = 1e-9;
/// Columns sampled along a row that crosses the horizon (see [`CameraModel::ground_roi_rows`]).
const ROW_SAMPLES: u32 = 65;

/// A rectified pinhole camera mounted on the vehicle, looking at flat ground (z = 0 in base).
///
/// The camera frame is the REP-103 optical frame (z forward, x right, y down);
/// `base_from_camera` maps camera-frame points into `base_footprint`. Build it with
/// [`CameraModel::from_intrinsics`] (checked); fields are read with getters.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CameraModel {
    width: u32,
    height: u32,
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    base_from_camera: Isometry3<f64>,
    #[serde(default)]
    distortion: Distortion,
}

/// Lens distortion, OpenCV's model (camera_info `d`), on normalised image coordinates
/// `(x, y)` (the pinhole's `((u − cx)/fx, (v − cy)/fy)`): with `r² = x² + y²`,
/// `x_d = x·ρ + 2 p1 x y + p2 (r² + 2x²)`, `y_d = y·ρ + p1 (r² + 2y²) + 2 p2 x y`, where
/// `ρ = (1 + k1 r² + k2 r⁴ + k3 r⁶) / (1 + k4 r² + k5 r⁴ + k6 r⁶)` (k4..k6 = 0 for plumb_bob).
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum Distortion {
    /// Rectified images.
    #[default]
    None,
    /// `[k1, k2, p1, p2, k3, k4, k5, k6]`.
    Lens([f64; 8]),
}

impl Distortion {
    /// From camera_info's `distortion_model` and `d`. All-zero (or empty) coefficients are
    /// no distortion whatever the model's name.
    pub fn from_camera_info(model: &str, d: &[f64]) -> Result<Self, GeometryError> {
        if d.iter().all(|&v| v == 0.0) {
            return Ok(Distortion::None);
        }
        let unknown = || GeometryError::UnknownDistortion {
            model: model.to_string(),
            d: d.to_vec(),
        };
        if !d.iter().all(|v| v.is_finite()) {
            return Err(unknown());
        }
        let mut c = [0.0; 8];
        match model {
            "plumb_bob" | "" if d.len() == 5 || d.len() == 4 => c[..d.len()].copy_from_slice(d),
            "rational_polynomial" if d.len() == 8 || d.len() == 5 => {
                c[..d.len()].copy_from_slice(d)
            }
            _ => return Err(unknown()),
        }
        Ok(Distortion::Lens(c))
    }

    /// Distorts normalised coordinates.
    pub fn distort(&self, x: f64, y: f64) -> (f64, f64) {
        match self {
            Distortion::None => (x, y),
            Distortion::Lens([k1, k2, p1, p2, k3, k4, k5, k6]) => {
                let r2 = x * x + y * y;
                let (r4, r6) = (r2 * r2, r2 * r2 * r2);
                let rho = (1.0 + k1 * r2 + k2 * r4 + k3 * r6) / (1.0 + k4 * r2 + k5 * r4 + k6 * r6);
                (
                    x * rho + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
                    y * rho + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
                )
            }
        }
    }

    /// Undistorts normalised coordinates: the `(x, y)` that [`Self::distort`] maps to
    /// `(xd, yd)`, by OpenCV's fixed-point iteration (to 1e-12, at most 100 steps).
    pub fn undistort(&self, xd: f64, yd: f64) -> (f64, f64) {
        let Distortion::Lens([k1, k2, p1, p2, k3, k4, k5, k6]) = self else {
            return (xd, yd);
        };
        let (mut x, mut y) = (xd, yd);
        for _ in 0..100 {
            let r2 = x * x + y * y;
            let (r4, r6) = (r2 * r2, r2 * r2 * r2);
            let icdist = (1.0 + k4 * r2 + k5 * r4 + k6 * r6) / (1.0 + k1 * r2 + k2 * r4 + k3 * r6);
            let dx = 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
            let dy = p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
            let (nx, ny) = ((xd - dx) * icdist, (yd - dy) * icdist);
            let done = (nx - x).abs() < 1e-12 && (ny - y).abs() < 1e-12;
            (x, y) = (nx, ny);
            if done || !(x.is_finite() && y.is_finite()) {
                break;
            }
        }
        (x, y)
    }
}

/// The robot-file fallback mount (contract section 2, `[camera]`): the optical centre at
/// `(forward_m, 0, height_m)` in base, looking straight ahead and pitched down by `pitch_deg`
/// degrees (positive = down from horizontal), with no roll or yaw.
pub fn base_from_camera_fallback(height_m: f64, pitch_deg: f64, forward_m: f64) -> Isometry3<f64> {
    let p = pitch_deg.to_radians();
    let (s, c) = p.sin_cos();
    // Camera axes written in base: x right, y down (tilted back by the pitch), z forward-down.
    let x_axis = Vector3::new(0.0, -1.0, 0.0);
    let y_axis = Vector3::new(-s, 0.0, -c);
    let z_axis = Vector3::new(c, 0.0, -s);
    let rotation =
        Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x_axis, y_axis, z_axis]));
    Isometry3::from_parts(
        Translation3::new(forward_m, 0.0, height_m),
        UnitQuaternion::from_rotation_matrix(&rotation),
    )
}

impl CameraModel {
    /// Checked constructor from a `sensor_msgs/CameraInfo` `k` (row-major 3×3:
    /// `[fx, s, cx, 0, fy, cy, 0, 0, 1]`; the skew `s` of a rectified image is ignored).
    ///
    /// Refuses a zero image size, non-finite or non-positive focal lengths, a non-finite
    /// principal point, a `k` whose last row is not `[0, 0, 1]`, a non-finite transform, and a
    /// camera at or below the ground.
    pub fn from_intrinsics(
        width: u32,
        height: u32,
        k: [f64; 9],
        base_from_camera: Isometry3<f64>,
    ) -> Result<Self, GeometryError> {
        if k[6] != 0.0 || k[7] != 0.0 || k[8] != 1.0 {
            return Err(GeometryError::NotPinholeK { k });
        }
        Self::new(width, height, k[0], k[4], k[2], k[5], base_from_camera)
    }

    /// Checked constructor from the four intrinsics; same rules as [`Self::from_intrinsics`].
    pub fn new(
        width: u32,
        height: u32,
        fx: f64,
        fy: f64,
        cx: f64,
        cy: f64,
        base_from_camera: Isometry3<f64>,
    ) -> Result<Self, GeometryError> {
        if width == 0 || height == 0 {
            return Err(GeometryError::ZeroImageSize { width, height });
        }
        if !(fx.is_finite() && fy.is_finite() && fx > 0.0 && fy > 0.0) {
            return Err(GeometryError::BadFocalLength { fx, fy });
        }
        if !(cx.is_finite() && cy.is_finite()) {
            return Err(GeometryError::BadPrincipalPoint { cx, cy });
        }
        let t = base_from_camera.translation.vector;
        let q = base_from_camera.rotation.coords;
        if !(t.iter().all(|x| x.is_finite()) && q.iter().all(|x| x.is_finite())) {
            return Err(GeometryError::NonFiniteTransform);
        }
        if t.z <= 0.0 {
            return Err(GeometryError::CameraBelowGround { height_m: t.z });
        }
        Ok(Self {
            width,
            height,
            fx,
            fy,
            cx,
            cy,
            base_from_camera,
            distortion: Distortion::None,
        })
    }

    /// From a camera_info (its size, `k`, and its lens distortion) and the mounting.
    pub fn from_camera_info(
        info: &crate::log::msg::CameraInfo,
        base_from_camera: Isometry3<f64>,
    ) -> Result<Self, GeometryError> {
        let mut cam = Self::from_intrinsics(info.width, info.height, info.k, base_from_camera)?;
        cam.distortion = Distortion::from_camera_info(&info.distortion_model, &info.d)?;
        Ok(cam)
    }

    /// The same camera behind a lens with `distortion`.
    pub fn with_distortion(mut self, distortion: Distortion) -> Self {
        self.distortion = distortion;
        self
    }

    pub fn distortion(&self) -> &Distortion {
        &self.distortion
    }

    pub fn width(&self) -> u32 {
        self.width
    }
    pub fn height(&self) -> u32 {
        self.height
    }
    pub fn fx(&self) -> f64 {
        self.fx
    }
    pub fn fy(&self) -> f64 {
        self.fy
    }
    pub fn cx(&self) -> f64 {
        self.cx
    }
    pub fn cy(&self) -> f64 {
        self.cy
    }
    pub fn base_from_camera(&self) -> &Isometry3<f64> {
        &self.base_from_camera
    }
    /// The optical centre in base.
    pub fn centre_in_base(&self) -> Point3<f64> {
        Point3::from(self.base_from_camera.translation.vector)
    }

    /// Unit direction, in base, of the ray through pixel `(u, v)` (undistorted first).
    pub fn pixel_ray(&self, u: f64, v: f64) -> Vector3<f64> {
        let (x, y) = self
            .distortion
            .undistort((u - self.cx) / self.fx, (v - self.cy) / self.fy);
        let ray_camera = Vector3::new(x, y, 1.0);
        (self.base_from_camera.rotation * ray_camera).normalize()
    }

    /// Where the ray through `(u, v)` meets the flat ground (z = 0), as `(x, y)` in base.
    /// `None` when the ray is at or above the horizon (it never meets the ground in front).
    pub fn pixel_to_ground(&self, u: f64, v: f64) -> Option<Point2<f64>> {
        let d = self.pixel_ray(u, v);
        if d.z.is_nan() || d.z >= -HORIZON_EPS {
            return None; // also catches NaN
        }
        let c = self.centre_in_base();
        let s = -c.z / d.z; // > 0: the camera is above ground (checked at construction)
        let hit = c + d * s;
        Some(Point2::new(hit.x, hit.y))
    }

    /// Projects a point given in base to pixel `(u, v)`; `None` if it is behind (or on) the
    /// camera's image plane. The pixel may lie outside the image.
    pub fn ground_to_pixel(&self, p: Point3<f64>) -> Option<Point2<f64>> {
        let q = self.base_from_camera.inverse_transform_point(&p);
        if q.z.is_nan() || q.z <= MIN_DEPTH_M {
            return None;
        }
        let (x, y) = self.distortion.distort(q.x / q.z, q.y / q.z);
        Some(Point2::new(self.fx * x + self.cx, self.fy * y + self.cy))
    }

    /// The image row of the horizon (rays parallel to the ground) at the principal column
    /// `u = cx`. With no roll the horizon is that row across the whole image; with roll it is
    /// a tilted line through this row. `None` if the horizon is vertical in the image.
    /// For [`base_from_camera_fallback`] this is `cy − fy·tan(pitch)`.
    pub fn horizon_row(&self) -> Option<f64> {
        // z (in base) of the camera ray (0, (v − cy)/fy, 1) is r21·(v − cy)/fy + r22 = 0.
        let r = self.base_from_camera.rotation.to_rotation_matrix();
        let (r21, r22) = (r[(2, 1)], r[(2, 2)]);
        if r21.abs() < 1e-12 {
            return None;
        }
        let v = self.cy - self.fy * r22 / r21;
        v.is_finite().then_some(v)
    }

    /// The smallest horizontal range (from the base origin) of the ground seen along image
    /// row `v` (pixel centres `u = 0 ..= width − 1`); `None` if no part of the row sees ground.
    pub fn row_min_range_m(&self, v: f64) -> Option<f64> {
        let u_last = f64::from(self.width - 1);
        match (
            self.pixel_to_ground(0.0, v),
            self.pixel_to_ground(u_last, v),
        ) {
            // Both ends below the horizon: the whole row is (the below-horizon set is convex),
            // and its ground is the straight segment between the two end points.
            (Some(a), Some(b)) => Some(distance_origin_to_segment(a, b)),
            // The row crosses the horizon (camera roll): sample it.
            _ => (0..ROW_SAMPLES)
                .filter_map(|i| {
                    let u = u_last * f64::from(i) / f64::from(ROW_SAMPLES - 1);
                    self.pixel_to_ground(u, v).map(|p| p.coords.norm())
                })
                .min_by(f64::total_cmp),
        }
    }

    /// The image rows `[first, last)` containing ground nearer than `max_range_m` (horizontal
    /// range from the base origin) in at least one column: the caller's chip region of
    /// interest. Row `r` is judged at its pixel centre `v = r`. `None` if no row qualifies.
    pub fn ground_roi_rows(&self, max_range_m: f64) -> Option<(u32, u32)> {
        let mut rows = (0..self.height).filter(|&r| {
            self.row_min_range_m(f64::from(r))
                .is_some_and(|d| d < max_range_m)
        });
        let first = rows.next()?;
        let last = rows.next_back().unwrap_or(first);
        Some((first, last + 1))
    }
}

/// Distance from the origin to segment `ab`.
fn distance_origin_to_segment(a: Point2<f64>, b: Point2<f64>) -> f64 {
    let ab = b - a;
    let len2 = ab.norm_squared();
    let s = if len2 > 0.0 {
        (-a.coords.dot(&ab) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (a.coords + ab * s).norm()
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn camera(height_m: f64, pitch_deg: f64, forward_m: f64) -> CameraModel {
        let k = [500.0, 0.0, 320.0, 0.0, 480.0, 240.0, 0.0, 0.0, 1.0];
        CameraModel::from_intrinsics(
            640,
            480,
            k,
            base_from_camera_fallback(height_m, pitch_deg, forward_m),
        )
        .unwrap()
    }

    #[test]
    fn from_intrinsics_rules() {
        let iso = base_from_camera_fallback(0.8, 20.0, 0.25);
        let good = [500.0, 0.0, 320.0, 0.0, 500.0, 240.0, 0.0, 0.0, 1.0];
        assert!(CameraModel::from_intrinsics(640, 480, good, iso).is_ok());
        let mut k = good;
        k[0] = 0.0;
        assert!(matches!(
            CameraModel::from_intrinsics(640, 480, k, iso),
            Err(GeometryError::BadFocalLength { .. })
        ));
        k = good;
        k[4] = f64::NAN;
        assert!(matches!(
            CameraModel::from_intrinsics(640, 480, k, iso),
            Err(GeometryError::BadFocalLength { .. })
        ));
        k = good;
        k[2] = f64::INFINITY;
        assert!(matches!(
            CameraModel::from_intrinsics(640, 480, k, iso),
            Err(GeometryError::BadPrincipalPoint { .. })
        ));
        k = good;
        k[8] = 0.0;
        assert!(matches!(
            CameraModel::from_intrinsics(640, 480, k, iso),
            Err(GeometryError::NotPinholeK { .. })
        ));
        assert!(matches!(
            CameraModel::from_intrinsics(0, 480, good, iso),
            Err(GeometryError::ZeroImageSize { .. })
        ));
        let below = base_from_camera_fallback(-0.1, 20.0, 0.25);
        assert!(matches!(
            CameraModel::from_intrinsics(640, 480, good, below),
            Err(GeometryError::CameraBelowGround { .. })
        ));
        let nan = base_from_camera_fallback(0.8, f64::NAN, 0.25);
        assert!(matches!(
            CameraModel::from_intrinsics(640, 480, good, nan),
            Err(GeometryError::NonFiniteTransform)
        ));
    }

    #[test]
    fn fallback_axes_are_optical() {
        // Level camera (pitch 0): optical z = base x, optical x = −base y, optical y = −base z.
        let iso = base_from_camera_fallback(1.0, 0.0, 0.5);
        let r = iso.rotation;
        assert!((r * Vector3::z() - Vector3::x()).norm() < 1e-12);
        assert!((r * Vector3::x() + Vector3::y()).norm() < 1e-12);
        assert!((r * Vector3::y() + Vector3::z()).norm() < 1e-12);
        assert!((iso.translation.vector - Vector3::new(0.5, 0.0, 1.0)).norm() < 1e-12);
        // Pitched down 30°: the optical axis points forward and down at 30°.
        let iso = base_from_camera_fallback(1.0, 30.0, 0.0);
        let z = iso.rotation * Vector3::z();
        assert!(
            (z - Vector3::new(30f64.to_radians().cos(), 0.0, -30f64.to_radians().sin())).norm()
                < 1e-12
        );
    }

    #[test]
    fn pixel_to_ground_known_values() {
        // h = 0.8, pitch 20°, forward 0.25: the principal ray lands at 0.25 + 0.8/tan 20°.
        let cam = camera(0.8, 20.0, 0.25);
        let p = cam.pixel_to_ground(320.0, 240.0).unwrap();
        assert!((p.x - (0.25 + 0.8 / 20f64.to_radians().tan())).abs() < 1e-9);
        assert!(p.y.abs() < 1e-12);
        // Pixels to the right of centre land to the right (negative y).
        assert!(cam.pixel_to_ground(600.0, 400.0).unwrap().y < 0.0);
        // Rows at or above the horizon see no ground.
        let h = cam.horizon_row().unwrap();
        assert!(cam.pixel_to_ground(320.0, h).is_none());
        assert!(cam.pixel_to_ground(320.0, h - 1.0).is_none());
        assert!(cam.pixel_to_ground(320.0, h + 1.0).is_some());
        // Behind the camera does not project.
        assert!(cam.ground_to_pixel(Point3::new(-3.0, 0.0, 0.0)).is_none());
    }

    #[test]
    fn roi_rows_match_a_plain_scan() {
        let cam = camera(0.8, 15.0, 0.25);
        let (first, last) = cam.ground_roi_rows(12.0).unwrap();
        assert_eq!(last, 480);
        // Plain reference: a row is in if any of its pixel centres hits ground within 12 m.
        let in_roi = |r: u32| {
            (0..640).any(|u| {
                cam.pixel_to_ground(f64::from(u), f64::from(r))
                    .is_some_and(|p| p.coords.norm() < 12.0)
            })
        };
        assert!(in_roi(first));
        assert!(!in_roi(first - 1));
        // The first row's nearest ground is within range, just: check against the formula
        // for the centre column, range grows away from it.
        let h = cam.horizon_row().unwrap();
        assert!(f64::from(first) > h);
        assert!(cam.ground_roi_rows(0.01).is_none());
    }

    proptest! {
        #[test]
        fn ground_pixel_round_trip(
            height_m in 0.3f64..3.0,
            pitch_deg in 5.0f64..60.0,
            forward_m in -0.5f64..1.0,
            f in 200.0f64..1500.0,
            aspect in 0.9f64..1.1,
            (width, height) in (200u32..1920, 200u32..1200),
            du in -0.5f64..0.5,
            dv in 0.0f64..0.5,
            su in 0.0f64..1.0,
            sv in 0.0f64..1.0,
        ) {
            let cx = f64::from(width) * (0.5 + du * 0.2);
            let cy = f64::from(height) * (0.5 + dv * 0.2);
            let iso = base_from_camera_fallback(height_m, pitch_deg, forward_m);
            let cam = CameraModel::new(width, height, f, f * aspect, cx, cy, iso).unwrap();
            // Pick a pixel in the image below the horizon, take its ground point as the
            // random "ground point in view".
            let horizon = cam.horizon_row().unwrap();
            let v_min = horizon.max(0.0) + 1.0;
            prop_assume!(v_min < f64::from(height - 1));
            let u = su * f64::from(width - 1);
            let v = v_min + sv * (f64::from(height - 1) - v_min);
            let g = cam.pixel_to_ground(u, v).unwrap();
            let range = g.coords.norm();
            prop_assume!(range > 0.05 && range < 100.0);
            let px = cam.ground_to_pixel(Point3::new(g.x, g.y, 0.0)).unwrap();
            prop_assert!((px.x - u).abs() < 1e-6 && (px.y - v).abs() < 1e-6);
            let back = cam.pixel_to_ground(px.x, px.y).unwrap();
            prop_assert!((back - g).norm() <= 0.01 * range);
        }

        #[test]
        fn principal_point_range(height_m in 0.2f64..3.0, pitch_deg in 3.0f64..80.0, forward_m in -1.0f64..1.0) {
            let cam = camera(height_m, pitch_deg, forward_m);
            let p = cam.pixel_to_ground(cam.cx(), cam.cy()).unwrap();
            let expected = height_m / pitch_deg.to_radians().tan() + forward_m;
            prop_assert!((p.x - expected).abs() < 1e-9 * expected.abs().max(1.0));
            prop_assert!(p.y.abs() < 1e-9);
        }

        #[test]
        fn horizon_row_formula(pitch_deg in -60.0f64..60.0, height_m in 0.2f64..3.0) {
            let cam = camera(height_m, pitch_deg, 0.0);
            let expected = cam.cy() - cam.fy() * pitch_deg.to_radians().tan();
            let h = cam.horizon_row().unwrap();
            prop_assert!((h - expected).abs() < 1e-6);
            // The ray through the horizon row is horizontal.
            prop_assert!(cam.pixel_ray(cam.cx(), h).z.abs() < 1e-9);
        }
    }

    /// OpenCV's distortion written out independently (cv::projectPoints' formula).
    fn distort_reference(d: [f64; 8], x: f64, y: f64) -> (f64, f64) {
        let [k1, k2, p1, p2, k3, k4, k5, k6] = d;
        let r2 = x * x + y * y;
        let radial =
            (1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1.0 + r2 * (k4 + r2 * (k5 + r2 * k6)));
        let xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
        let yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
        (xd, yd)
    }

    const PLUMB_BOB: [f64; 8] = [-0.28, 0.07, 0.0008, -0.0005, 0.0, 0.0, 0.0, 0.0];
    const RATIONAL: [f64; 8] = [0.4, -0.05, 0.0006, 0.0003, 0.01, 0.7, 0.02, 0.002];

    #[test]
    fn distortion_models_come_from_camera_info() {
        assert_eq!(
            Distortion::from_camera_info("plumb_bob", &[0.0; 5]).unwrap(),
            Distortion::None
        );
        assert_eq!(
            Distortion::from_camera_info("", &[]).unwrap(),
            Distortion::None
        );
        assert_eq!(
            Distortion::from_camera_info("plumb_bob", &PLUMB_BOB[..5]).unwrap(),
            Distortion::Lens(PLUMB_BOB)
        );
        assert_eq!(
            Distortion::from_camera_info("rational_polynomial", &RATIONAL).unwrap(),
            Distortion::Lens(RATIONAL)
        );
        let e = Distortion::from_camera_info("equidistant", &[0.1, 0.0, 0.0, 0.0]).unwrap_err();
        assert!(e.to_string().contains("equidistant"), "{e}");
    }

    proptest! {
        /// Distortion is the formula written out; undistortion inverts it; a pixel of a
        /// distorted camera projects to the ground point that projects back onto it.
        #[test]
        fn lens_distortion_matches_the_model(
            x in -0.6f64..0.6, y in -0.45f64..0.45, rational in proptest::bool::ANY,
        ) {
            let d = if rational { RATIONAL } else { PLUMB_BOB };
            let lens = Distortion::Lens(d);
            let (xd, yd) = lens.distort(x, y);
            let (rx, ry) = distort_reference(d, x, y);
            prop_assert!((xd - rx).abs() < 1e-12 && (yd - ry).abs() < 1e-12);
            let (ux, uy) = lens.undistort(xd, yd);
            prop_assert!((ux - x).abs() < 1e-9 && (uy - y).abs() < 1e-9, "{ux} {uy} vs {x} {y}");
            let cam = camera(0.8, 20.0, 0.25).with_distortion(lens);
            let (u, v) = (cam.fx() * xd + cam.cx(), cam.fy() * yd + cam.cy());
            if let Some(g) = cam.pixel_to_ground(u, v) {
                let back = cam.ground_to_pixel(Point3::new(g.x, g.y, 0.0)).unwrap();
                prop_assert!((back.x - u).abs() < 1e-6 && (back.y - v).abs() < 1e-6);
                // and the undistorted ray is the pinhole camera's through the ideal pixel
                let pin = camera(0.8, 20.0, 0.25);
                let g2 = pin.pixel_to_ground(cam.fx() * x + cam.cx(), cam.fy() * y + cam.cy()).unwrap();
                // the ground point's error grows as range² / height for a ray error, so
                // near the horizon the tolerance scales with the range squared
                prop_assert!((g - g2).norm() < 1e-6 * (1.0 + g.coords.norm_squared()), "{g} vs {g2}");
            }
        }
    }
}
