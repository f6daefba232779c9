//! Decoding one raw message into a [`LogEvent`]: the CDR types by topic role, the checks on
//! their values, and wheel readings merged across JointState messages.

use crate::log::{
    camera, cdr, role_of, CameraInfo, CompressedImage, Image, ImageKind, ImageMsg, Imu, JointState,
    LogEvent, MsgType, Odometry, Problem, RawMessage, TfMessage,
};
use crate::robot::Robot;
use std::sync::Arc;

/// The largest magnitude a reading may have (wheel velocity, effort, acceleration, pose, twist):
/// far beyond any vehicle, and small enough that sums of squares of readings cannot overflow
/// (a damaged message with 1e300 in it is refused as a NaN is, rather than poisoning a bank).
pub const MAX_READING: f64 = 1e9;

/// Whether a reading is a number within [`MAX_READING`].
fn sane(x: f64) -> bool {
    x.is_finite() && x.abs() <= MAX_READING
}

pub(super) fn finite(xs: &[f64]) -> bool {
    xs.iter().all(|&x| sane(x))
}

/// Decodes one raw message for its role, on its own. `Ok(None)` for topics without a role,
/// and for a JointState that gives only some of the wheels ([`Drive`] merges those).
pub fn decode_event(raw: &RawMessage, robot: &Robot) -> Result<Option<LogEvent>, Problem> {
    Ok(match decode_parts(raw, robot)? {
        None => None,
        Some(Decoded::Event(e)) => Some(e),
        Some(Decoded::Image(kind, frame)) => Some(image_event(raw, kind, frame, raw.data.clone())),
        Some(Decoded::Wheels(t, readings)) => {
            WheelMerge::default().push(robot.vehicle.wheel_joints.len(), t, readings)
        }
    })
}

pub(super) fn image_event(
    raw: &RawMessage,
    kind: ImageKind,
    frame: Arc<str>,
    payload: Vec<u8>,
) -> LogEvent {
    LogEvent::Image(ImageMsg {
        t_ns: raw.log_time_ns as i64,
        topic: raw.channel.topic.clone(),
        frame_id: frame,
        kind,
        payload,
    })
}

/// The wheels a JointState message gives, by index into the robot file's `wheel_joints`:
/// velocity and effort (`None` without an effort entry).
type WheelReadings = Vec<(usize, f64, Option<f64>)>;

/// A decoded message, or a checked image whose payload the caller attaches.
#[allow(clippy::large_enum_variant)] // returned once per message, never stored
pub(super) enum Decoded {
    Event(LogEvent),
    Image(ImageKind, Arc<str>),
    /// Some or all wheels of a JointState, to merge ([`WheelMerge`]).
    Wheels(i64, WheelReadings),
}

/// Wheel readings merged across JointState messages and topics: the latest velocity and
/// effort of each wheel; a `Wheels` event once every wheel has been updated since the last.
#[derive(Debug, Clone, Default)]
pub(super) struct WheelMerge {
    pub(super) latest: Vec<Option<(f64, Option<f64>)>>,
    pub(super) updated: Vec<bool>,
}

impl WheelMerge {
    /// The wheels (by index) no message has given yet.
    pub(super) fn never_seen(&self, n: usize) -> Vec<usize> {
        (0..n)
            .filter(|&i| self.latest.get(i).is_none_or(Option::is_none))
            .collect()
    }
}

impl WheelMerge {
    pub(super) fn push(
        &mut self,
        n: usize,
        t_ns: i64,
        readings: WheelReadings,
    ) -> Option<LogEvent> {
        if self.latest.len() != n {
            self.latest = vec![None; n];
            self.updated = vec![false; n];
        }
        for (i, v, e) in readings {
            if let Some(slot) = self.latest.get_mut(i) {
                *slot = Some((v, e));
                self.updated[i] = true;
            }
        }
        if !self.updated.iter().all(|&u| u) {
            return None;
        }
        self.updated.iter_mut().for_each(|u| *u = false);
        let velocity: Vec<f64> = self.latest.iter().map(|l| l.map_or(0.0, |l| l.0)).collect();
        let effort: Option<Vec<f64>> = self.latest.iter().map(|l| l.and_then(|l| l.1)).collect();
        // all zeros: a driver that fills the field without measuring it
        let effort = effort
            .filter(|e| e.iter().any(|&x| x != 0.0))
            .unwrap_or_default();
        Some(LogEvent::Wheels {
            t_ns,
            velocity,
            effort,
        })
    }
}

/// The wheels' readings in a JointState, by index in the robot file's `wheel_joints`: joints it
/// does not name are skipped; a named joint without a velocity, or with an effort array shorter
/// than its names, is malformed; an empty effort array means effort was not measured.
fn wheel_readings(
    m: &JointState,
    joints: &[String],
) -> Result<Vec<(usize, f64, Option<f64>)>, Problem> {
    let mut readings = Vec::with_capacity(joints.len());
    for (k, j) in joints.iter().enumerate() {
        let Some(i) = m.name.iter().position(|n| n == j) else {
            continue;
        };
        let Some(&v) = m.velocity.get(i) else {
            return Err(Problem::Decode(format!(
                "joint `{j}` has no velocity entry ({} velocities for {} names)",
                m.velocity.len(),
                m.name.len()
            )));
        };
        // an empty effort array: not measured; a shorter one: malformed
        let e = match m.effort.get(i) {
            Some(&e) => Some(e),
            None if m.effort.is_empty() => None,
            None => {
                return Err(Problem::Decode(format!(
                    "joint `{j}` has no effort entry ({} efforts for {} names)",
                    m.effort.len(),
                    m.name.len()
                )))
            }
        };
        if !sane(v) || e.is_some_and(|e| !sane(e)) {
            return Err(Problem::NonFinite);
        }
        readings.push((k, v, e));
    }
    Ok(readings)
}

pub(super) fn decode_parts(raw: &RawMessage, robot: &Robot) -> Result<Option<Decoded>, Problem> {
    let Some(role) = role_of(&raw.channel.topic, robot) else {
        return Ok(None);
    };
    if &*raw.channel.message_encoding != "cdr" {
        return Err(Problem::Unsupported(format!(
            "message encoding `{}` (only cdr is read)",
            raw.channel.message_encoding
        )));
    }
    let ty = MsgType::from_schema_name(&raw.channel.schema_name)
        .filter(|t| role.accepts(*t))
        .ok_or_else(|| {
            Problem::Unsupported(format!(
                "schema `{}` for the {} role",
                raw.channel.schema_name,
                role.name()
            ))
        })?;
    let t_ns = raw.log_time_ns as i64;
    let d = |e: cdr::CdrError| Problem::Decode(e.to_string());
    let event = match ty {
        MsgType::CompressedImage | MsgType::Image => {
            let (kind, frame) = if ty == MsgType::Image {
                // Check the encoding and size now, so bad frames are counted where they are
                // read.
                let img = Image::decode(&raw.data).map_err(d)?;
                camera::check_raw(&img).map_err(Problem::BadImage)?;
                (ImageKind::Raw, img.header.frame_id)
            } else {
                let c = CompressedImage::decode(&raw.data).map_err(d)?;
                camera::compressed_format(&c.format).map_err(Problem::BadImage)?;
                (ImageKind::Compressed, c.header.frame_id)
            };
            return Ok(Some(Decoded::Image(kind, frame.into())));
        }
        MsgType::CameraInfo => {
            let info = CameraInfo::decode(&raw.data).map_err(d)?;
            let max = camera::MAX_IMAGE_SIDE;
            if info.width > max || info.height > max {
                return Err(Problem::BadImage(format!(
                    "camera_info claims {}×{} pixels, more than the {max} a side of any camera",
                    info.width, info.height
                )));
            }
            LogEvent::CameraInfo { t_ns, info }
        }
        MsgType::TfMessage => LogEvent::Tf {
            t_ns,
            tf: TfMessage::decode(&raw.data).map_err(d)?,
            is_static: *raw.channel.topic == *robot.topics.tf_static,
        },
        MsgType::Imu => {
            let m = Imu::decode(&raw.data).map_err(d)?;
            if !finite(&m.linear_acceleration) || !finite(&m.angular_velocity) {
                return Err(Problem::NonFinite);
            }
            LogEvent::Imu {
                t_ns,
                frame_id: m.header.frame_id,
                linear_acceleration: m.linear_acceleration,
                angular_velocity: m.angular_velocity,
            }
        }
        MsgType::JointState => {
            let m = JointState::decode(&raw.data).map_err(d)?;
            let joints = &robot.vehicle.wheel_joints;
            let readings = wheel_readings(&m, joints)?;
            if readings.is_empty() {
                return Err(Problem::MissingJoint(joints.join(", ")));
            }
            return Ok(Some(Decoded::Wheels(t_ns, readings)));
        }
        MsgType::Odometry => {
            let m = Odometry::decode(&raw.data).map_err(d)?;
            if !finite(&m.position)
                || !finite(&m.orientation)
                || !finite(&m.linear)
                || !finite(&m.angular)
            {
                return Err(Problem::NonFinite);
            }
            LogEvent::Odom {
                t_ns,
                child_frame_id: m.child_frame_id,
                position: m.position,
                orientation: m.orientation,
                speed_mps: m.linear[0],
                yaw_rate: m.angular[2],
            }
        }
        // Written by `run`, never accepted by a role (filtered above).
        MsgType::OccupancyGrid | MsgType::String => {
            return Err(Problem::Unsupported(format!(
                "schema `{}` for the {} role",
                raw.channel.schema_name,
                role.name()
            )))
        }
    };
    Ok(Some(Decoded::Event(event)))
}
