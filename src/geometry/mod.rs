//! Flat-earth geometry: where a camera pixel lies on the ground, where a wheel touches it, and
//! which wheel contacts fall inside which chip footprint (contract sections 1 and 3.4).
//!
//! Frames and names follow REP 103/105 and the transform naming `target_from_source`:
//! - `base_footprint` (written "base"): x forward, y left, z up, on the ground (z = 0) under the
//!   middle of the axles;
//! - the camera optical frame: z forward, x right, y down;
//! - `odom`: the world frame of the odometry, in which [`Pose2`] is `odom_from_base`.
//!
//! Everything here is SI (metres, seconds), angles are radians, times are `*_ns: i64`, and
//! points ([`nalgebra::Point2`]/[`nalgebra::Point3`]) are kept apart from directions
//! ([`nalgebra::Vector3`]). All functions are pure: no I/O, no clock.
//!
//! - [`camera`]: [`CameraModel`] (pinhole over flat ground), [`base_from_camera_fallback`].
//! - [`pose`]: [`Pose2`] (SE(2)) and [`Trajectory`] (time-interpolated poses).
//! - [`footprint`]: [`chip_footprint`] → [`Footprint`] (a chip's ground quad in odom).
//! - [`wheels`]: [`Side`], [`WheelGeometry`], [`contact_patches`].
//! - [`index`]: [`WheelTrackIndex`], a uniform-grid hash of wheel-track segments answering
//!   "which wheel contacts fall inside this footprint" without an all-pairs search.

pub mod camera;
pub mod chips;
pub mod footprint;
pub mod index;
pub mod pose;
pub mod tf;
pub mod wheels;

pub use camera::{base_from_camera_fallback, CameraModel};
pub use chips::{chip_grid, chip_image, ChipBox, Roi};
pub use footprint::{chip_footprint, Aabb, Footprint};
pub use index::{Contact, WheelTrackIndex, DEFAULT_CELL_SIZE_M};
pub use pose::{wrap_angle, Pose2, Trajectory, DEFAULT_EXTRAPOLATION_NS};
pub use wheels::{
    contact_patch_offsets, contact_patches, Side, WheelGeometry, DEFAULT_CONTACT_LENGTH_M,
};

/// Everything that can be wrong with geometry input. Each variant names the offending value.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum GeometryError {
    #[error("camera image size must be > 0 (got {width}x{height})")]
    ZeroImageSize { width: u32, height: u32 },
    #[error("camera focal lengths must be finite and > 0 (got fx = {fx}, fy = {fy})")]
    BadFocalLength { fx: f64, fy: f64 },
    #[error("camera principal point must be finite (got cx = {cx}, cy = {cy})")]
    BadPrincipalPoint { cx: f64, cy: f64 },
    #[error("camera K is not a pinhole matrix [fx, s, cx, 0, fy, cy, 0, 0, 1] (got {k:?})")]
    NotPinholeK { k: [f64; 9] },
    #[error("base_from_camera must be finite")]
    NonFiniteTransform,
    #[error("camera_info distortion model `{model}` with coefficients {d:?} is not read: plumb_bob and rational_polynomial are; rectify the images (image_proc) or give image_rect")]
    UnknownDistortion { model: String, d: Vec<f64> },
    #[error("camera must be above the ground (base_from_camera z = {height_m} m)")]
    CameraBelowGround { height_m: f64 },
    #[error("times must increase: got {t_ns} ns after {last_ns} ns")]
    OutOfOrder { t_ns: i64, last_ns: i64 },
    #[error("segment ends ({t_b_ns} ns) before it starts ({t_a_ns} ns)")]
    SegmentTimesReversed { t_a_ns: i64, t_b_ns: i64 },
    #[error("pose or point must be finite")]
    NonFinite,
    #[error("cell size must be finite and > 0 (got {cell_size_m} m)")]
    BadCellSize { cell_size_m: f64 },
    #[error("{field} must be finite and >= 0 (got {value})")]
    BadLength { field: &'static str, value: f64 },
    #[error("segment would cover {cells} grid cells (limit {limit}); is the cell size too small or the segment a jump?")]
    SegmentTooLong { cells: u64, limit: u64 },
}
