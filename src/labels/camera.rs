//! Where the camera sits: its mounting from the tf chain (or the robot file's `[camera]`), the
//! model rebuilt from camera_info, and what `inspect` reports of them.

use crate::geometry::tf::TfTree;
use crate::geometry::{base_from_camera_fallback, CameraModel};
use crate::labels::Labeler;
use crate::log::msg::CameraInfo;
use nalgebra::Isometry3;
use serde::Serialize;

impl<T> Labeler<T> {
    /// The camera model, once CameraInfo has been seen.
    pub fn camera(&self) -> Option<&CameraModel> {
        self.camera.as_ref()
    }

    /// Where the camera's mounting came from (for `inspect`).
    pub fn camera_source(&self) -> &CameraSource {
        &self.camera_source
    }

    /// The log's tf tree so far.
    pub fn tf(&self) -> &TfTree {
        &self.tf
    }

    /// The camera's frame (the images' `frame_id`, else camera_info's), once known.
    pub fn camera_frame(&self) -> Option<&str> {
        self.image_frame.as_deref().or(self
            .intrinsics
            .as_ref()
            .map(|i| i.header.frame_id.as_str())
            .filter(|f| !f.is_empty()))
    }

    /// Declares the frame of the images that follow (their header's `frame_id`).
    pub fn set_image_frame(&mut self, frame: &str) {
        if frame.is_empty() || self.image_frame.as_deref() == Some(frame) {
            return;
        }
        self.image_frame = Some(frame.trim_start_matches('/').to_string());
        self.rebuild_camera();
    }

    /// The camera's mounting: the tf chain from the base frame to the camera's frame, else
    /// the robot file's `[camera]`.
    pub(super) fn mounting(&mut self) -> Option<Isometry3<f64>> {
        let base = self.robot.vehicle.base_frame.clone();
        if let Some(frame) = self.camera_frame().map(str::to_string) {
            if let Some(b) = self.tf.lookup(&base, &frame) {
                let chain = self.tf.chain(&base, &frame).unwrap_or_default();
                self.camera_source = CameraSource::Tf(chain);
                return Some(b);
            }
        }
        match &self.robot.camera {
            Some(c) => {
                self.camera_source = CameraSource::RobotFile;
                Some(base_from_camera_fallback(
                    c.height_m,
                    c.pitch_deg,
                    c.forward_m,
                ))
            }
            None => {
                self.camera_source = CameraSource::None;
                None
            }
        }
    }

    pub(super) fn rebuild_camera(&mut self) {
        let Some(info) = self.intrinsics.clone() else {
            return;
        };
        let Some(b) = self.mounting() else {
            self.camera = None;
            return;
        };
        if self.base_from_camera == Some(b) && self.camera.is_some() {
            return;
        }
        self.base_from_camera = Some(b);
        match CameraModel::from_camera_info(&info, b) {
            Ok(cam) => self.camera = Some(cam),
            Err(e) => tracing::warn!("camera model not usable: {e}"),
        }
    }

    pub(super) fn camera_info(&mut self, info: &CameraInfo) {
        let changed = self.intrinsics.as_ref().is_none_or(|old| {
            (
                old.width,
                old.height,
                old.k,
                &old.d,
                &old.distortion_model,
                &old.header.frame_id,
            ) != (
                info.width,
                info.height,
                info.k,
                &info.d,
                &info.distortion_model,
                &info.header.frame_id,
            )
        });
        if changed {
            self.intrinsics = Some(info.clone());
            self.camera = None;
            self.rebuild_camera();
        }
    }

    /// `base_from_frame` for a sensor's frame, through the tf tree; `None` when the frame is
    /// the base frame, empty, or not in the tree (the readings are then taken as they are).
    pub(super) fn base_from(&self, frame: &str) -> Option<Isometry3<f64>> {
        let base = &self.robot.vehicle.base_frame;
        let frame = frame.trim_start_matches('/');
        if frame.is_empty() || frame == base {
            return None;
        }
        self.tf.lookup(base, frame)
    }
}

/// Where the camera's mounting (base_from_camera) came from.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum CameraSource {
    /// Not known yet (no camera_info, or no chain and no `[camera]`).
    None,
    /// The log's tf tree: the chain of frames from the base frame to the camera's.
    Tf(Vec<String>),
    /// The robot file's `[camera]` section (no tf chain to the camera's frame).
    RobotFile,
}
