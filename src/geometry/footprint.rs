//! A chip's ground patch: the four chip corners projected onto flat ground and placed in odom
//! with the camera-time pose (contract section 3.4).

use nalgebra::{Point2, Vector2};

use super::{CameraModel, Pose2};

/// An axis-aligned box in odom.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Aabb {
    pub min: Point2<f64>,
    pub max: Point2<f64>,
}

impl Aabb {
    pub fn contains(&self, p: &Point2<f64>) -> bool {
        p.x >= self.min.x && p.x <= self.max.x && p.y >= self.min.y && p.y <= self.max.y
    }

    pub fn intersects(&self, other: &Aabb) -> bool {
        self.min.x <= other.max.x
            && other.min.x <= self.max.x
            && self.min.y <= other.max.y
            && other.min.y <= self.max.y
    }
}

/// The ground patch of one chip, in odom.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Footprint {
    /// Ground points under the chip's image corners, in the order top-left, top-right,
    /// bottom-right, bottom-left of the image: a convex quadrilateral.
    pub corners: [Point2<f64>; 4],
    /// Ground point under the chip's centre pixel (not the corners' mean).
    pub centre: Point2<f64>,
    /// Horizontal distance from the base origin to `centre` at the frame's time.
    pub range_m: f64,
}

impl Footprint {
    /// Whether `p` lies inside the quadrilateral or on its boundary. Works for either corner
    /// winding (the winding flips with the camera looking backwards or mirrored).
    pub fn contains(&self, p: &Point2<f64>) -> bool {
        let mut pos = false;
        let mut neg = false;
        for i in 0..4 {
            let a = self.corners[i];
            let b = self.corners[(i + 1) % 4];
            let c = cross(b - a, p - a);
            pos |= c > 0.0;
            neg |= c < 0.0;
        }
        !(pos && neg)
    }

    pub fn aabb(&self) -> Aabb {
        let mut min = self.corners[0];
        let mut max = self.corners[0];
        for c in &self.corners[1..] {
            min = min.inf(c);
            max = max.sup(c);
        }
        Aabb { min, max }
    }

    /// Twice the signed area (positive when the corners run counter-clockwise).
    pub fn signed_area2(&self) -> f64 {
        (0..4)
            .map(|i| {
                let (a, b) = (self.corners[i], self.corners[(i + 1) % 4]);
                a.x * b.y - b.x * a.y
            })
            .sum()
    }
}

pub(crate) fn cross(a: Vector2<f64>, b: Vector2<f64>) -> f64 {
    a.x * b.y - a.y * b.x
}

/// The footprint in odom of the chip with top-left pixel `(x, y)` and size `w × h` pixels, seen
/// with the vehicle at `odom_from_base`.
///
/// The chip covers the continuous pixel rectangle `[x − ½, x + w − ½] × [y − ½, y + h − ½]`
/// (pixel centres at integers); its corners are projected to the ground, and its centre is the
/// projection of `(x + w/2 − ½, y + h/2 − ½)`. `None` if `w` or `h` is 0, if any corner is at
/// or above the horizon, or if the **centre** lies farther than `max_range_m` (horizontal
/// range from the base origin; `crate::labels::DEFAULT_MAX_RANGE_M` is the usual value). Far corners of a
/// chip whose centre is in range are kept.
pub fn chip_footprint(
    camera: &CameraModel,
    odom_from_base: &Pose2,
    x: u32,
    y: u32,
    w: u32,
    h: u32,
    max_range_m: f64,
) -> Option<Footprint> {
    if w == 0 || h == 0 {
        return None;
    }
    let (u0, v0) = (f64::from(x) - 0.5, f64::from(y) - 0.5);
    let (u1, v1) = (u0 + f64::from(w), v0 + f64::from(h));
    let centre_base = camera.pixel_to_ground(0.5 * (u0 + u1), 0.5 * (v0 + v1))?;
    let range_m = centre_base.coords.norm();
    if range_m.is_nan() || max_range_m.is_nan() || range_m > max_range_m {
        return None;
    }
    let pixel_corners = [(u0, v0), (u1, v0), (u1, v1), (u0, v1)];
    let mut corners = [Point2::origin(); 4];
    for (out, (u, v)) in corners.iter_mut().zip(pixel_corners) {
        *out = odom_from_base.transform_point(camera.pixel_to_ground(u, v)?);
    }
    Some(Footprint {
        corners,
        centre: odom_from_base.transform_point(centre_base),
        range_m,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The range of these tests (m).
    const DEFAULT_MAX_RANGE_M: f64 = 12.0;
    use crate::geometry::base_from_camera_fallback;
    use proptest::prelude::*;

    fn camera() -> CameraModel {
        let k = [500.0, 0.0, 320.0, 0.0, 500.0, 240.0, 0.0, 0.0, 1.0];
        CameraModel::from_intrinsics(640, 480, k, base_from_camera_fallback(0.8, 20.0, 0.25))
            .unwrap()
    }

    #[test]
    fn below_horizon_gets_a_footprint_above_none() {
        let cam = camera();
        let horizon = cam.horizon_row().unwrap(); // 240 − 500·tan 20° ≈ 58
        assert!((horizon - (240.0 - 500.0 * 20f64.to_radians().tan())).abs() < 1e-9);
        let pose = Pose2::new(3.0, -2.0, 0.7);
        assert!(chip_footprint(&cam, &pose, 300, 400, 24, 24, DEFAULT_MAX_RANGE_M).is_some());
        assert!(chip_footprint(&cam, &pose, 300, 10, 24, 24, DEFAULT_MAX_RANGE_M).is_none());
        // Straddling the horizon: a corner is above it.
        assert!(chip_footprint(&cam, &pose, 300, 50, 24, 24, 1e9).is_none());
        // Below the horizon but beyond range.
        let far = chip_footprint(&cam, &pose, 300, 70, 24, 24, 1e9).unwrap();
        assert!(far.range_m > 12.0);
        assert!(chip_footprint(&cam, &pose, 300, 70, 24, 24, DEFAULT_MAX_RANGE_M).is_none());
        assert!(chip_footprint(&cam, &pose, 300, 400, 0, 24, DEFAULT_MAX_RANGE_M).is_none());
    }

    #[test]
    fn footprint_known_values() {
        // The chip centred on the principal point (319.5, 239.5: the middle of a 640×480
        // image with pixel centres at integers), vehicle at the origin facing +x: the centre
        // lies 0.25 + 0.8 / tan 20° ahead, the near edge nearer than the far edge.
        let k = [500.0, 0.0, 319.5, 0.0, 500.0, 239.5, 0.0, 0.0, 1.0];
        let cam =
            CameraModel::from_intrinsics(640, 480, k, base_from_camera_fallback(0.8, 20.0, 0.25))
                .unwrap();
        let fp = chip_footprint(
            &cam,
            &Pose2::identity(),
            308,
            228,
            24,
            24,
            DEFAULT_MAX_RANGE_M,
        )
        .unwrap();
        assert!((fp.centre.x - (0.25 + 0.8 / 20f64.to_radians().tan())).abs() < 1e-9);
        assert!(fp.centre.y.abs() < 1e-12);
        assert!((fp.range_m - fp.centre.x).abs() < 1e-12);
        assert!(fp.corners[3].x < fp.centre.x && fp.corners[0].x > fp.centre.x);
        // Top-left of the image is ahead-left of the vehicle.
        assert!(fp.corners[0].y > 0.0 && fp.corners[1].y < 0.0);
        // The same chip with the vehicle at (5, 1) facing +y is rotated and shifted.
        let pose = Pose2::new(5.0, 1.0, std::f64::consts::FRAC_PI_2);
        let fq = chip_footprint(&cam, &pose, 308, 228, 24, 24, DEFAULT_MAX_RANGE_M).unwrap();
        assert!((fq.centre - Point2::new(5.0, 1.0 + fp.centre.x)).norm() < 1e-9);
        assert_eq!(fq.range_m, fp.range_m);
    }

    #[test]
    fn contains_and_aabb() {
        let fp = Footprint {
            corners: [
                Point2::new(0.0, 0.0),
                Point2::new(2.0, 0.0),
                Point2::new(2.0, 1.0),
                Point2::new(0.0, 1.0),
            ],
            centre: Point2::new(1.0, 0.5),
            range_m: 1.0,
        };
        assert!(fp.contains(&Point2::new(1.0, 0.5)));
        assert!(fp.contains(&Point2::new(2.0, 1.0)));
        assert!(!fp.contains(&Point2::new(2.1, 0.5)));
        let mut rev = fp;
        rev.corners.reverse();
        assert!(rev.contains(&Point2::new(1.9, 0.9)) && !rev.contains(&Point2::new(-0.1, 0.5)));
        assert_eq!(
            fp.aabb(),
            Aabb {
                min: Point2::new(0.0, 0.0),
                max: Point2::new(2.0, 1.0)
            }
        );
    }

    proptest! {
        #[test]
        fn footprint_contains_its_centre_not_a_far_point(
            x in 0u32..600, y in 100u32..440, w in 4u32..40, h in 4u32..40,
            px in -50.0f64..50.0, py in -50.0f64..50.0, yaw in -3.2f64..3.2,
        ) {
            let cam = camera();
            let pose = Pose2::new(px, py, yaw);
            let fp = chip_footprint(&cam, &pose, x, y, w, h, DEFAULT_MAX_RANGE_M);
            prop_assume!(fp.is_some());
            let fp = fp.unwrap();
            prop_assert!(fp.contains(&fp.centre));
            prop_assert!(fp.aabb().contains(&fp.centre));
            // Convex, non-degenerate, and the mean of the corners is inside too.
            prop_assert!(fp.signed_area2().abs() > 0.0);
            let mean = Point2::from((fp.corners[0].coords + fp.corners[1].coords + fp.corners[2].coords + fp.corners[3].coords) / 4.0);
            prop_assert!(fp.contains(&mean));
            // A point 100 m away, or behind the vehicle, is not inside.
            prop_assert!(!fp.contains(&Point2::new(px + 100.0, py)));
            prop_assert!(!fp.contains(&pose.transform_point(Point2::new(-1.0, 0.0))));
            // Corners lie on the ground rays of the chip corners: re-project them.
            let base = pose.inverse();
            let tl = base.transform_point(fp.corners[0]);
            let px_tl = cam.ground_to_pixel(nalgebra::Point3::new(tl.x, tl.y, 0.0)).unwrap();
            prop_assert!((px_tl.x - (f64::from(x) - 0.5)).abs() < 1e-6 && (px_tl.y - (f64::from(y) - 0.5)).abs() < 1e-6);
        }
    }
}
