//! SE(2) poses in `odom` ([`Pose2`], read as `odom_from_base`) and the time series of them that
//! odometry gives ([`Trajectory`]), interpolated at camera and wheel times.

use std::collections::VecDeque;
use std::f64::consts::{PI, TAU};

use nalgebra::{Isometry2, Isometry3, Point2, Vector2, Vector3};

use super::GeometryError;

/// How far outside its time range [`Trajectory::pose_at`] still answers, by clamping: 50 ms.
pub const DEFAULT_EXTRAPOLATION_NS: i64 = 50_000_000;

/// Wraps an angle to `(−π, π]` radians.
pub fn wrap_angle(a: f64) -> f64 {
    let w = (a + PI).rem_euclid(TAU) - PI;
    if w <= -PI {
        w + TAU
    } else {
        w
    }
}

/// A planar pose: the base origin at `(x, y)` metres in odom, heading `yaw` radians
/// (counter-clockwise from odom x). As a transform it is `odom_from_base`.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct Pose2 {
    pub x: f64,
    pub y: f64,
    pub yaw: f64,
}

impl Pose2 {
    pub fn new(x: f64, y: f64, yaw: f64) -> Self {
        Self { x, y, yaw }
    }

    pub fn identity() -> Self {
        Self::default()
    }

    pub fn is_finite(&self) -> bool {
        self.x.is_finite() && self.y.is_finite() && self.yaw.is_finite()
    }

    /// The planar part of a 3-D pose: keeps x, y and the heading of the body x axis; drops z,
    /// roll and pitch. (If the body x axis is vertical the heading is undefined and 0 is used.)
    pub fn from_isometry3(iso: &Isometry3<f64>) -> Self {
        let t = iso.translation.vector;
        let forward = iso.rotation * Vector3::x();
        let yaw = if forward.x == 0.0 && forward.y == 0.0 {
            0.0
        } else {
            forward.y.atan2(forward.x)
        };
        Self {
            x: t.x,
            y: t.y,
            yaw,
        }
    }

    pub fn to_isometry2(&self) -> Isometry2<f64> {
        Isometry2::new(Vector2::new(self.x, self.y), self.yaw)
    }

    pub fn from_isometry2(iso: &Isometry2<f64>) -> Self {
        Self {
            x: iso.translation.x,
            y: iso.translation.y,
            yaw: iso.rotation.angle(),
        }
    }

    /// Applies `odom_from_base` to a point given in base: the same point in odom.
    pub fn transform_point(&self, p: Point2<f64>) -> Point2<f64> {
        let (s, c) = self.yaw.sin_cos();
        Point2::new(self.x + c * p.x - s * p.y, self.y + s * p.x + c * p.y)
    }

    /// Rotates a direction given in base into odom.
    pub fn transform_vector(&self, v: Vector2<f64>) -> Vector2<f64> {
        let (s, c) = self.yaw.sin_cos();
        Vector2::new(c * v.x - s * v.y, s * v.x + c * v.y)
    }

    /// `self ∘ other`: if `self` is `a_from_b` and `other` is `b_from_c`, the result is
    /// `a_from_c`. The yaw is wrapped to `(−π, π]`.
    pub fn compose(&self, other: &Pose2) -> Pose2 {
        let p = self.transform_point(Point2::new(other.x, other.y));
        Pose2 {
            x: p.x,
            y: p.y,
            yaw: wrap_angle(self.yaw + other.yaw),
        }
    }

    /// The inverse transform (`base_from_odom` for an `odom_from_base`).
    pub fn inverse(&self) -> Pose2 {
        let (s, c) = self.yaw.sin_cos();
        Pose2 {
            x: -(c * self.x + s * self.y),
            y: s * self.x - c * self.y,
            yaw: wrap_angle(-self.yaw),
        }
    }

    /// Interpolates between two poses, `s = 0` giving `a` and `s = 1` giving `b`.
    ///
    /// Translation is linear in `s`; yaw moves by `s` times the shortest angular difference
    /// `wrap(b.yaw − a.yaw)`, so it takes the short way across ±π, and the result is wrapped
    /// to `(−π, π]`. (This is the usual odometry interpolation; for the ≤ 20 ms steps of
    /// odometry it agrees with the SE(2) geodesic to well under a millimetre.)
    pub fn interpolate(a: &Pose2, b: &Pose2, s: f64) -> Pose2 {
        Pose2 {
            x: (1.0 - s) * a.x + s * b.x,
            y: (1.0 - s) * a.y + s * b.y,
            yaw: wrap_angle(a.yaw + s * wrap_angle(b.yaw - a.yaw)),
        }
    }
}

/// An append-only time series of `odom_from_base` poses, interpolated by [`Self::pose_at`].
/// Times strictly increase. Memory is bounded by [`Self::prune_before`].
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    samples: VecDeque<(i64, Pose2)>,
    extrapolation_ns: i64,
}

impl Default for Trajectory {
    fn default() -> Self {
        Self::new()
    }
}

impl Trajectory {
    /// An empty trajectory answering up to [`DEFAULT_EXTRAPOLATION_NS`] outside its range.
    pub fn new() -> Self {
        Self {
            samples: VecDeque::new(),
            extrapolation_ns: DEFAULT_EXTRAPOLATION_NS,
        }
    }

    /// Sets how far outside its time range `pose_at` answers (with the end pose); negative
    /// values count as 0.
    pub fn with_extrapolation_ns(mut self, extrapolation_ns: i64) -> Self {
        self.extrapolation_ns = extrapolation_ns.max(0);
        self
    }

    /// Appends a pose. Refuses a time not after the last one, and a non-finite pose.
    pub fn push(&mut self, t_ns: i64, pose: Pose2) -> Result<(), GeometryError> {
        if !pose.is_finite() {
            return Err(GeometryError::NonFinite);
        }
        if let Some(&(last_ns, _)) = self.samples.back() {
            if t_ns <= last_ns {
                return Err(GeometryError::OutOfOrder { t_ns, last_ns });
            }
        }
        self.samples.push_back((t_ns, pose));
        Ok(())
    }

    pub fn len(&self) -> usize {
        self.samples.len()
    }

    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// `(first, last)` sample times, if any.
    pub fn time_range_ns(&self) -> Option<(i64, i64)> {
        Some((self.samples.front()?.0, self.samples.back()?.0))
    }

    /// The samples in time order.
    pub fn iter(&self) -> impl Iterator<Item = &(i64, Pose2)> {
        self.samples.iter()
    }

    /// The pose at `t_ns`, interpolated between the neighbouring samples with
    /// [`Pose2::interpolate`]. Outside the covered range it answers with the end pose up to
    /// the extrapolation tolerance (clamping), and `None` beyond it or when empty.
    pub fn pose_at(&self, t_ns: i64) -> Option<Pose2> {
        let (first, last) = self.time_range_ns()?;
        if t_ns < first.saturating_sub(self.extrapolation_ns)
            || t_ns > last.saturating_add(self.extrapolation_ns)
        {
            return None;
        }
        let t = t_ns.clamp(first, last);
        // Index of the first sample with time >= t (exists since t <= last).
        let i = self.samples.partition_point(|&(ts, _)| ts < t);
        let &(t1, p1) = self.samples.get(i)?;
        if t1 == t || i == 0 {
            return Some(p1);
        }
        let &(t0, p0) = self.samples.get(i - 1)?;
        let s = (t - t0) as f64 / (t1 - t0) as f64;
        Some(Pose2::interpolate(&p0, &p1, s))
    }

    /// The pose known at `t_ns` from the samples up to then only: the last sample at or
    /// before `t_ns`, if it is at most the extrapolation tolerance old. What a robot knows of
    /// its pose when a frame arrives, whatever came later.
    pub fn pose_known_at(&self, t_ns: i64) -> Option<Pose2> {
        let i = self.samples.partition_point(|&(ts, _)| ts <= t_ns);
        let &(ts, p) = self.samples.get(i.checked_sub(1)?)?;
        (t_ns - ts <= self.extrapolation_ns).then_some(p)
    }

    /// Drops samples no longer needed to answer `pose_at(t)` for `t >= t_ns`: all samples
    /// before `t_ns` except the last one of them.
    pub fn prune_before(&mut self, t_ns: i64) {
        let n_before = self.samples.partition_point(|&(ts, _)| ts < t_ns);
        let drop = n_before.saturating_sub(1);
        self.samples.drain(..drop);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};
    use proptest::prelude::*;

    fn angle_close(a: f64, b: f64, tol: f64) -> bool {
        wrap_angle(a - b).abs() <= tol
    }

    #[test]
    fn wrap_angle_range() {
        assert_eq!(wrap_angle(PI), PI);
        assert_eq!(wrap_angle(-PI), PI);
        assert!((wrap_angle(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(0.5 + 4.0 * TAU) - 0.5).abs() < 1e-9);
        assert!((wrap_angle(-0.5 - TAU) + 0.5).abs() < 1e-12);
    }

    #[test]
    fn interpolation_across_the_wrap_goes_the_short_way() {
        let a = Pose2::new(0.0, 0.0, 170f64.to_radians());
        let b = Pose2::new(2.0, 0.0, -170f64.to_radians());
        let mid = Pose2::interpolate(&a, &b, 0.5);
        assert!(angle_close(mid.yaw, PI, 1e-12), "mid yaw {}", mid.yaw);
        assert!((mid.x - 1.0).abs() < 1e-12);
        let q = Pose2::interpolate(&a, &b, 0.25);
        assert!(angle_close(q.yaw, 175f64.to_radians(), 1e-12));
        let q = Pose2::interpolate(&b, &a, 0.25);
        assert!(angle_close(q.yaw, -175f64.to_radians(), 1e-12));
    }

    #[test]
    fn from_isometry3_drops_roll_pitch() {
        let rot = UnitQuaternion::from_euler_angles(0.1, -0.2, 2.5);
        let iso = Isometry3::from_parts(Translation3::new(1.0, 2.0, 3.0), rot);
        let p = Pose2::from_isometry3(&iso);
        assert!((p.x - 1.0).abs() < 1e-12 && (p.y - 2.0).abs() < 1e-12);
        assert!((p.yaw - 2.5).abs() < 1e-12);
    }

    #[test]
    fn yaw_90_maps_base_axes() {
        let p = Pose2::new(1.0, 2.0, PI / 2.0);
        let q = p.transform_point(Point2::new(1.0, 0.0)); // 1 m ahead → +y in odom
        assert!((q - Point2::new(1.0, 3.0)).norm() < 1e-12);
        let q = p.transform_point(Point2::new(0.0, 1.0)); // 1 m left → −x in odom
        assert!((q - Point2::new(0.0, 2.0)).norm() < 1e-12);
    }

    #[test]
    fn trajectory_rules() {
        let mut t = Trajectory::new();
        assert!(t.pose_at(0).is_none());
        t.push(100, Pose2::new(0.0, 0.0, 0.0)).unwrap();
        assert_eq!(
            t.push(100, Pose2::identity()),
            Err(GeometryError::OutOfOrder {
                t_ns: 100,
                last_ns: 100
            })
        );
        assert_eq!(
            t.push(50, Pose2::identity()),
            Err(GeometryError::OutOfOrder {
                t_ns: 50,
                last_ns: 100
            })
        );
        assert_eq!(
            t.push(200, Pose2::new(f64::NAN, 0.0, 0.0)),
            Err(GeometryError::NonFinite)
        );
        t.push(1_000_000_100, Pose2::new(1.0, 0.0, 0.0)).unwrap();
        assert_eq!(t.pose_at(100).unwrap().x, 0.0);
        assert!((t.pose_at(500_000_100).unwrap().x - 0.5).abs() < 1e-12);
        // Clamped within 50 ms, None beyond.
        assert_eq!(t.pose_at(1_000_000_100 + 40_000_000).unwrap().x, 1.0);
        assert!(t.pose_at(1_000_000_100 + 60_000_000).is_none());
        assert_eq!(t.pose_at(100 - 50_000_000).unwrap().x, 0.0);
        assert!(t.pose_at(100 - 50_000_001).is_none());
        // Pruning keeps what is needed for later queries.
        t.push(2_000_000_100, Pose2::new(2.0, 0.0, 0.0)).unwrap();
        t.prune_before(1_500_000_000);
        assert_eq!(t.len(), 2);
        assert!((t.pose_at(1_500_000_100).unwrap().x - 1.5).abs() < 1e-12);
    }

    #[test]
    fn trajectory_on_a_circle() {
        // Radius 5 m, counter-clockwise at 0.2 rad/s, sampled at 50 Hz for 60 s (> one turn,
        // so the yaw wraps). Heading is tangent: yaw = θ + π/2.
        let (r, w) = (5.0, 0.2);
        let truth = |t_s: f64| {
            let th = w * t_s;
            Pose2::new(r * th.cos(), r * th.sin(), wrap_angle(th + PI / 2.0))
        };
        let mut traj = Trajectory::new();
        for i in 0..=3000i64 {
            traj.push(i * 20_000_000, truth(i as f64 * 0.02)).unwrap();
        }
        for k in 0..997i64 {
            let t_ns = k * 60_180_007 + 3_000;
            let got = traj.pose_at(t_ns).unwrap();
            let want = truth(t_ns as f64 * 1e-9);
            // Chord error of linear interpolation: r·(wΔt)²/8 = 5·(0.004)²/8 = 1e-5 m.
            assert!(
                ((got.x - want.x).powi(2) + (got.y - want.y).powi(2)).sqrt() < 2e-5,
                "t {t_ns}"
            );
            assert!(angle_close(got.yaw, want.yaw, 1e-9), "t {t_ns}");
        }
    }

    fn pose() -> impl Strategy<Value = Pose2> {
        (-100.0f64..100.0, -100.0f64..100.0, -PI..PI).prop_map(|(x, y, yaw)| Pose2::new(x, y, yaw))
    }

    proptest! {
        #[test]
        fn interpolate_ends_and_short_way(a in pose(), b in pose(), s in 0.0f64..1.0) {
            let p0 = Pose2::interpolate(&a, &b, 0.0);
            prop_assert_eq!(p0.x, a.x);
            prop_assert_eq!(p0.y, a.y);
            prop_assert!(angle_close(p0.yaw, a.yaw, 1e-12));
            let p1 = Pose2::interpolate(&a, &b, 1.0);
            prop_assert_eq!(p1.x, b.x);
            prop_assert_eq!(p1.y, b.y);
            prop_assert!(angle_close(p1.yaw, b.yaw, 1e-12));
            // The short way: the yaw never strays more than |shortest difference| from a.
            let ps = Pose2::interpolate(&a, &b, s);
            let d = wrap_angle(b.yaw - a.yaw).abs();
            prop_assert!(wrap_angle(ps.yaw - a.yaw).abs() <= s * d + 1e-12);
            prop_assert!(wrap_angle(ps.yaw - b.yaw).abs() <= (1.0 - s) * d + 1e-12);
        }

        #[test]
        fn compose_inverse_round_trip(a in pose(), b in pose(), px in -10.0f64..10.0, py in -10.0f64..10.0) {
            let id = a.compose(&a.inverse());
            prop_assert!(id.x.abs() < 1e-9 && id.y.abs() < 1e-9 && angle_close(id.yaw, 0.0, 1e-12));
            let back = a.inverse().compose(&a.compose(&b));
            prop_assert!((back.x - b.x).abs() < 1e-9 && (back.y - b.y).abs() < 1e-9);
            prop_assert!(angle_close(back.yaw, b.yaw, 1e-12));
            // Composition agrees with nalgebra's Isometry2 and with applying one after the other.
            let ab = a.compose(&b);
            let iso = a.to_isometry2() * b.to_isometry2();
            let n = Pose2::from_isometry2(&iso);
            prop_assert!((n.x - ab.x).abs() < 1e-9 && (n.y - ab.y).abs() < 1e-9 && angle_close(n.yaw, ab.yaw, 1e-12));
            let p = Point2::new(px, py);
            prop_assert!((ab.transform_point(p) - a.transform_point(b.transform_point(p))).norm() < 1e-9);
            prop_assert!((a.inverse().transform_point(a.transform_point(p)) - p).norm() < 1e-9);
        }
    }
}
