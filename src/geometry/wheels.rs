//! Where the wheels touch the ground: the four contact patches of the robot file's geometry
//! (contract section 2, `[vehicle]`), placed in odom with an odometry pose.

use nalgebra::Point2;

use super::{GeometryError, Pose2};

/// Length of a tyre contact patch along the direction of travel, when not given: 0.1 m.
pub const DEFAULT_CONTACT_LENGTH_M: f64 = 0.1;

/// Left or right side of the vehicle: the same type the `vti` module labels with.
pub use crate::vti::Side;

/// The wheel layout of a four-wheeled vehicle whose base origin lies midway between the axles
/// and midway between the left and right wheels.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct WheelGeometry {
    /// Distance between the left and right wheel centres.
    pub track_width_m: f64,
    /// Distance between the front and rear axles.
    pub wheelbase_m: f64,
    /// Length of one contact patch along the direction of travel.
    pub contact_length_m: f64,
    pub wheel_radius_m: f64,
}

impl WheelGeometry {
    /// Checked layout with the default contact length ([`DEFAULT_CONTACT_LENGTH_M`]).
    pub fn new(
        track_width_m: f64,
        wheelbase_m: f64,
        wheel_radius_m: f64,
    ) -> Result<Self, GeometryError> {
        Self {
            track_width_m,
            wheelbase_m,
            contact_length_m: DEFAULT_CONTACT_LENGTH_M,
            wheel_radius_m,
        }
        .checked()
    }

    /// Returns `self` if every length is finite and ≥ 0 (the wheel radius > 0).
    pub fn checked(self) -> Result<Self, GeometryError> {
        let fields = [
            ("track_width_m", self.track_width_m),
            ("wheelbase_m", self.wheelbase_m),
            ("contact_length_m", self.contact_length_m),
            ("wheel_radius_m", self.wheel_radius_m),
        ];
        for (field, value) in fields {
            if !(value.is_finite() && value >= 0.0) {
                return Err(GeometryError::BadLength { field, value });
            }
        }
        if self.wheel_radius_m == 0.0 {
            return Err(GeometryError::BadLength {
                field: "wheel_radius_m",
                value: 0.0,
            });
        }
        Ok(self)
    }
}

/// The four patch centres in base, in robot-file order: front-left, front-right, rear-left,
/// rear-right (front at `+wheelbase/2`, left at `+track/2`).
pub fn contact_patch_offsets(wheels: &WheelGeometry) -> [(Side, Point2<f64>); 4] {
    let (hx, hy) = (wheels.wheelbase_m / 2.0, wheels.track_width_m / 2.0);
    [
        (Side::Left, Point2::new(hx, hy)),
        (Side::Right, Point2::new(hx, -hy)),
        (Side::Left, Point2::new(-hx, hy)),
        (Side::Right, Point2::new(-hx, -hy)),
    ]
}

/// The four patch centres in odom for the vehicle at `pose` (`odom_from_base`), in the order
/// of [`contact_patch_offsets`]: front-left, front-right, rear-left, rear-right.
pub fn contact_patches(wheels: &WheelGeometry, pose: &Pose2) -> [(Side, Point2<f64>); 4] {
    contact_patch_offsets(wheels).map(|(side, p)| (side, pose.transform_point(p)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn placement_at_yaw_0_and_90() {
        let w = WheelGeometry::new(0.45, 0.50, 0.12).unwrap();
        let p = contact_patches(&w, &Pose2::new(10.0, 5.0, 0.0));
        assert_eq!(p[0].0, Side::Left);
        assert!((p[0].1 - Point2::new(10.25, 5.225)).norm() < 1e-12);
        assert!((p[3].1 - Point2::new(9.75, 4.775)).norm() < 1e-12);
        // Facing +y (yaw 90°): forward is +y, left is −x.
        let p = contact_patches(&w, &Pose2::new(10.0, 5.0, PI / 2.0));
        let expect = [
            (Side::Left, Point2::new(10.0 - 0.225, 5.25)),
            (Side::Right, Point2::new(10.0 + 0.225, 5.25)),
            (Side::Left, Point2::new(10.0 - 0.225, 4.75)),
            (Side::Right, Point2::new(10.0 + 0.225, 4.75)),
        ];
        for ((side, got), (want_side, want)) in p.iter().zip(expect) {
            assert_eq!(*side, want_side);
            assert!((got - want).norm() < 1e-12, "{got} vs {want}");
        }
    }

    #[test]
    fn left_wheels_run_on_the_inside_of_a_left_turn() {
        // Counter-clockwise circle of radius 3 m about the origin: the left wheels stay nearer.
        let w = WheelGeometry::new(0.45, 0.50, 0.12).unwrap();
        for k in 0..16 {
            let th = f64::from(k) * PI / 8.0;
            let pose = Pose2::new(3.0 * th.cos(), 3.0 * th.sin(), th + PI / 2.0);
            let p = contact_patches(&w, &pose);
            let r = |q: Point2<f64>| q.coords.norm();
            // Rear-left sits at radius 3 − 0.225 exactly-ish (offset along the radius only
            // after accounting for the 0.25 m axle offset): sqrt((3 − 0.225)² + 0.25²).
            assert!(
                (r(p[2].1) - ((3.0f64 - 0.225).powi(2) + 0.25f64.powi(2)).sqrt()).abs() < 1e-12
            );
            assert!(r(p[0].1) < r(p[1].1) && r(p[2].1) < r(p[3].1));
        }
    }

    #[test]
    fn checked_rules() {
        assert!(WheelGeometry::new(f64::NAN, 0.5, 0.1).is_err());
        assert!(WheelGeometry::new(0.4, -0.5, 0.1).is_err());
        assert!(WheelGeometry::new(0.4, 0.5, 0.0).is_err());
        assert_eq!(
            WheelGeometry::new(0.4, 0.5, 0.1).unwrap().contact_length_m,
            DEFAULT_CONTACT_LENGTH_M
        );
    }
}
