//! What to tell the user about a drive's labelling: the no-label diagnosis, notes on what
//! cannot be measured, the geometry check, and the summary of labelling a whole drive.

use crate::geometry::{chip_footprint, CameraModel};
use crate::geometry::{Pose2, Roi};
use crate::labels::{CameraSource, LabelParams, LabelStats, Labeler};
use crate::labels::{RoiModel, MIN_DRIVEN_S};
use serde::Serialize;

impl<T> Labeler<T> {
    /// Why no chip got a label, when the vehicle drove for [`MIN_DRIVEN_S`] and none did: the
    /// likely cause and what to do. `None` when chips were labelled or the vehicle did not
    /// drive that long.
    pub fn diagnosis(&self) -> Option<String> {
        let st = &self.stats;
        let driven = st.moving_s.max(st.wheels_turning_s);
        if st.chips_labelled > 0 || driven < MIN_DRIVEN_S {
            return None;
        }
        let base = &self.robot.vehicle.base_frame;
        let why = if self.intrinsics.is_none() {
            format!(
                "no camera_info was read on {}: the chips' ground cannot be found without the intrinsics; set [topics] camera_info in the robot file",
                self.robot.topics.camera_info
            )
        } else if self.camera.is_none() || (st.frames > 0 && st.frames_without_camera == st.frames)
        {
            match self.camera_frame() {
                Some(f) if self.robot.camera.is_none() => format!(
                    "the camera chain: the tf tree has no chain from `{base}` to the camera's frame `{f}`, and the robot file has no [camera]; record the camera's transforms in /tf_static, set [vehicle] base_frame, or add [camera] (height_m, pitch_deg, forward_m) to the robot file"
                ),
                Some(f) => format!(
                    "the camera chain: no usable camera model for frame `{f}` (its images are {} and camera_info's size differs, or the mounting puts the camera at or below the ground)",
                    self.frame_size.map_or("of no known size".into(), |(w, h)| format!("{w}×{h}"))
                ),
                None => "the camera chain: neither the images nor camera_info name a frame, and the robot file has no [camera]".into(),
            }
        } else if st.chips_seen == 0 || st.chips_out_of_range == st.chips_seen {
            format!(
                "no chip in range: every chip's ground lies beyond {:.0} m or above the horizon (is the camera pitched up, or the tf chain's rotation wrong? `terramem inspect` shows the rows in range)",
                self.params.max_range_m
            )
        } else if st.moving_s < 1.0 {
            format!(
                "no motion: the wheels turned for {:.0} s but the odometry ({}) never reported a speed of {} m/s or more, so no measurement counts (contract section 3: the odometry is the true ground speed)",
                st.wheels_turning_s, self.robot.topics.odom, self.robot.vehicle.min_speed_mps
            )
        } else if self.vti.stats().no_effort > 0 && self.vti.stats().samples_emitted == 0 {
            "no effort: the JointState messages carry no wheel effort, so resistance and friction cannot be measured, and no roughness was measured either".into()
        } else {
            "no wheel crossed the ground the camera saw: check that the camera looks forward (the tf chain) and that the wheel joints in the robot file are the driven wheels".into()
        };
        Some(format!(
            "the vehicle drove for {driven:.0} s and no chip was labelled; likely cause: {why}"
        ))
    }

    /// What the drive could not measure although chips were labelled: today, resistance and
    /// friction when the wheel driver records no effort. Empty when everything was measured.
    pub fn notes(&self) -> Vec<String> {
        let vti = self.vti.stats();
        let mut notes = Vec::new();
        if vti.no_effort > 0 {
            notes.push(format!(
                "{} JointState messages carried no wheel effort: resistance and friction were not measured from them (contract section 3 needs effort in N·m); record effort in the wheel driver's JointState, or expect only roughness labels",
                vti.no_effort
            ));
        }
        notes
    }
}

/// Where a frame's chips see the ground, from the camera model the drive ended with: what
/// `inspect` shows to check the geometry before a bank is built on it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GeometryCheck {
    pub width: u32,
    pub height: u32,
    /// Height (m) of the camera's centre above the base frame's ground plane.
    pub camera_height_m: f64,
    /// The image row of the horizon (`None` for a camera looking straight down or up).
    pub horizon_row: Option<f64>,
    /// The labelling range (m).
    pub max_range_m: f64,
    /// The rows `[first, last)` that see ground within the range: the chips' region.
    pub roi_rows: Option<(u32, u32)>,
    /// Range (m) of the ground at the centre of the lowest chip row (the nearest ground).
    pub lowest_chip_row_m: Option<f64>,
    /// Range (m) of the ground at the centre of the highest chip row (the farthest).
    pub highest_chip_row_m: Option<f64>,
    /// Chips a frame has over the whole image, and those whose footprint lies within range.
    pub chips_per_frame: usize,
    pub chips_in_range_per_frame: usize,
}

impl GeometryCheck {
    /// The check for `camera` with the chips of `params`.
    pub fn of(camera: &CameraModel, params: &LabelParams) -> Self {
        let (w, h) = (camera.width(), camera.height());
        let roi_model = RoiModel {
            camera: Some(camera.clone()),
            max_range_m: params.max_range_m,
        };
        let roi_rows = camera.ground_roi_rows(params.max_range_m);
        let chips = crate::geometry::chip_grid(roi_model.roi(w, h), params.chip_size);
        let in_range = chips
            .iter()
            .filter(|c| {
                chip_footprint(
                    camera,
                    &Pose2::identity(),
                    c.x,
                    c.y,
                    c.w,
                    c.h,
                    params.max_range_m,
                )
                .is_some()
            })
            .count();
        let row_range = |y: Option<u32>| {
            y.and_then(|y| {
                camera.row_min_range_m(f64::from(y) + f64::from(params.chip_size) / 2.0 - 0.5)
            })
        };
        Self {
            width: w,
            height: h,
            camera_height_m: camera.centre_in_base().z,
            horizon_row: camera.horizon_row(),
            max_range_m: params.max_range_m,
            roi_rows,
            lowest_chip_row_m: row_range(chips.iter().map(|c| c.y).max()),
            highest_chip_row_m: row_range(chips.iter().map(|c| c.y).min()),
            chips_per_frame: crate::geometry::chip_grid(Roi::full(w, h), params.chip_size).len(),
            chips_in_range_per_frame: in_range,
        }
    }
}

/// What labelling a whole drive did (`pipeline::labels::label_drive`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LabelSummary {
    pub stats: LabelStats,
    /// Where the camera's mounting came from.
    pub camera: CameraSource,
    /// Why no chip got a label although the vehicle drove ([`Labeler::diagnosis`]).
    pub no_labels: Option<String>,
    /// What could not be measured ([`Labeler::notes`]).
    pub notes: Vec<String>,
    /// Where the chips see the ground (`None` when no camera model was found).
    pub geometry: Option<GeometryCheck>,
}
