//! Labels: ties what the wheels felt to what the camera saw (contract 3.4). Proprioceptive
//! messages feed the VTI processor, the odometry trajectory and the wheel-track index; each
//! chip of a frame gets its flat-earth ground footprint in `odom` and waits until its ground
//! has been crossed (or has fallen behind the vehicle), then takes the VTI samples measured
//! while a contact patch of that side lay inside it, whenever that was.
//!
//! One code path serves a whole log in batch and the online agent message by message: the
//! caller pushes events as they come and collects resolved chips; at the end of input,
//! [`Labeler::finish`] resolves whatever still waits.

mod camera;
mod check;
use crate::geometry::tf::TfTree;
use crate::geometry::{
    chip_footprint, contact_patches, CameraModel, Contact, Footprint, GeometryError, Pose2,
    Trajectory, WheelGeometry, WheelTrackIndex,
};
use crate::geometry::{ChipBox, Roi};
use crate::log::msg::CameraInfo;
use crate::log::LogEvent;
use crate::robot::Robot;
use crate::vti::{Side, Vti, VtiConfig, VtiParams, VtiParamsError, VtiProcessor, VtiSample};
pub use camera::CameraSource;
pub use check::{GeometryCheck, LabelSummary};
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;
use thiserror::Error;

#[derive(Debug, Error)]
pub enum LabelError {
    #[error("robot file does not make a valid VTI configuration: {0}")]
    Vti(#[from] VtiParamsError),
    #[error("geometry: {0}")]
    Geometry(#[from] GeometryError),
    #[error("bad label setting: {0}")]
    Setting(&'static str),
}

/// How far ahead chips are labelled and predicted unless told otherwise (m): chips whose
/// ground lies farther are neither. Beyond it a 24-pixel chip of a 640×480 frame covers more
/// than 2 m of ground in depth (at 320×240, 6 m already covers 4.7 m), so it mixes grounds and
/// the error rises steeply (the README's error by range). Every default range reads this.
pub const DEFAULT_MAX_RANGE_M: f64 = 6.0;

/// Settings of the association.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LabelParams {
    /// Chips whose ground centre lies farther than this are not labelled (m).
    pub max_range_m: f64,
    pub chip_size: u32,
    /// Grid cell of the wheel-track index (m).
    pub cell_size_m: f64,
    /// At most this many chips wait for their ground to be crossed; the oldest go first.
    pub max_pending: usize,
    /// A chip that waited this long (s of log time) is resolved with what it has.
    pub max_wait_s: f64,
    /// VTI samples, wheel tracks and poses older than this (s of log time) are forgotten, so
    /// that memory stays flat however long the drive; a chip crossed longer ago than this
    /// before it was seen gets no label from that crossing (300 s).
    #[serde(default = "default_history_s")]
    pub history_s: f64,
}

fn default_history_s() -> f64 {
    300.0
}

impl Default for LabelParams {
    fn default() -> Self {
        Self {
            max_range_m: DEFAULT_MAX_RANGE_M,
            chip_size: 24,
            cell_size_m: 0.25,
            max_pending: 60_000,
            max_wait_s: 30.0,
            history_s: default_history_s(),
        }
    }
}

/// Mean, spread and count of one VTI value over a chip's samples.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Stat {
    pub mean: f64,
    pub std: f64,
    pub count: u32,
}

fn stat(xs: &[f64]) -> Option<Stat> {
    if xs.is_empty() {
        return None;
    }
    let n = xs.len() as f64;
    let mean = xs.iter().sum::<f64>() / n;
    let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
    Some(Stat {
        mean,
        std: var.sqrt(),
        count: xs.len() as u32,
    })
}

/// Which side's wheels crossed a chip.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Crossed {
    Left,
    Right,
    Both,
}

/// The measured label of one chip.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ChipLabel {
    pub side: Crossed,
    /// The measured resistance, roughness and friction (`None` where not measured).
    #[serde(flatten)]
    pub vti: Vti<Option<Stat>>,
    /// Lower bounds of μ from the samples where the wheels pulled without measurable slip
    /// (`vti::physics::friction_lower_bound`): censored observations, the true friction lies
    /// above them. Kept apart from `friction`, which is the contract's measured label; present
    /// only where `friction` is not.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub friction_min: Option<Stat>,
    /// Contacts between a wheel patch and the footprint.
    pub contacts: u32,
    /// Mean time from the frame to the contacts (s; negative when crossed before it was seen).
    pub delay_s: f64,
}

impl ChipLabel {
    /// The mean of each measured value.
    pub fn means(&self) -> Vti<Option<f64>> {
        self.vti.map(|s| s.map(|s| s.mean))
    }

    /// Whether any VTI value is known.
    pub fn any(&self) -> bool {
        self.vti.to_array().iter().any(Option::is_some)
    }
}

/// Where a chip was seen.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ChipSeen {
    pub frame: u64,
    pub stamp_ns: i64,
    pub chip: ChipBox,
    /// Footprint centre in `odom` (m).
    pub centre: [f64; 2],
    /// Horizontal range from base_footprint at frame time (m).
    pub range_m: f64,
}

/// A chip whose label is final.
#[derive(Debug, Clone)]
pub struct Resolved<T> {
    pub seen: ChipSeen,
    /// `None` when no wheel crossed it (or no sample counted where it did).
    pub label: Option<ChipLabel>,
    pub payload: T,
}

struct Pending<T> {
    seen: ChipSeen,
    footprint: Footprint,
    /// Farthest corner from the footprint centre (m).
    radius_m: f64,
    payload: T,
}

/// A drive that moved this long (s) and labelled no chip gets a diagnosis
/// ([`Labeler::diagnosis`]).
pub const MIN_DRIVEN_S: f64 = 10.0;

/// Counters for the summary.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct LabelStats {
    /// Log time the odometry said the vehicle moved at the quasi-steady gate's speed or more.
    pub moving_s: f64,
    /// Log time the wheels turned that fast (radius × mean wheel speed).
    pub wheels_turning_s: f64,
    pub frames: u64,
    pub frames_without_camera: u64,
    pub frames_without_pose: u64,
    pub chips_seen: u64,
    pub chips_out_of_range: u64,
    pub chips_dropped_full: u64,
    pub chips_resolved: u64,
    pub chips_labelled: u64,
}

/// The camera model and range that decide which part of a frame gets chips.
#[derive(Debug, Clone)]
pub struct RoiModel {
    pub camera: Option<CameraModel>,
    pub max_range_m: f64,
}

impl RoiModel {
    /// The rows below the horizon whose ground is nearer than the labelling range, across the
    /// full width; the paper's crop when there is no camera model for this frame size.
    pub fn roi(&self, width: u32, height: u32) -> Roi {
        let Some(cam) = self
            .camera
            .as_ref()
            .filter(|c| c.width() == width && c.height() == height)
        else {
            return Roi::paper_crop(width, height);
        };
        match cam.ground_roi_rows(self.max_range_m) {
            Some((y0, y1)) if y1 > y0 => Roi {
                x0: 0,
                y0,
                x1: width,
                y1: y1.min(height),
            },
            _ => Roi::paper_crop(width, height),
        }
    }
}

/// The four wheels' contact patch centres in `odom`, with their sides.
type Patches = [(Side, nalgebra::Point2<f64>); 4];

/// The association state machine.
pub struct Labeler<T> {
    params: LabelParams,
    robot: Robot,
    wheels: WheelGeometry,
    vti: VtiProcessor,
    samples: VecDeque<VtiSample>,
    trajectory: Trajectory,
    index: WheelTrackIndex,
    last_patches: Option<(i64, Patches)>,
    intrinsics: Option<CameraInfo>,
    base_from_camera: Option<Isometry3<f64>>,
    camera: Option<CameraModel>,
    /// The log's transforms.
    tf: TfTree,
    /// The camera's frame: the images' `frame_id`, else camera_info's.
    image_frame: Option<String>,
    /// Where the camera's mounting came from.
    camera_source: CameraSource,
    pending: VecDeque<Pending<T>>,
    stats: LabelStats,
    contacts_buf: Vec<Contact>,
    latest_pose: Option<(i64, Pose2)>,
    last_scan: Option<(i64, Pose2)>,
    last_drain_ns: Option<i64>,
    last_prune_ns: Option<i64>,
    frame_size: Option<(u32, u32)>,
    /// Time and "moving" of the last odometry and wheel messages, for the diagnosis.
    last_odom_motion: Option<(i64, bool)>,
    last_wheel_motion: Option<(i64, bool)>,
}

/// The VTI configuration of a robot.
pub fn vti_config(robot: &Robot) -> Result<VtiConfig, LabelError> {
    let v = &robot.vehicle;
    let sides: Vec<Side> = v
        .wheel_joints
        .iter()
        .enumerate()
        .map(|(i, j)| {
            Side::from_joint_name(j).unwrap_or(if i % 2 == 0 { Side::Left } else { Side::Right })
        })
        .collect();
    Ok(VtiParams::new(
        v.mass_kg,
        v.wheel_radius_m,
        v.track_width_m,
        v.tire_slip_constant,
        sides,
    )
    .min_speed_mps(v.min_speed_mps)
    .max_accel_mps2(v.max_accel_mps2)
    .check()?)
}

/// Pitch (rad) of an x, y, z, w quaternion, positive nose-down as REP 103's rotation about
/// +y. The VTI formulas take θ nose-up positive (uphill), so they get `-pitch_of(q)`.
pub fn pitch_of(q: [f64; 4]) -> f64 {
    let [x, y, z, w] = q;
    (2.0 * (w * y - z * x)).clamp(-1.0, 1.0).asin()
}

/// The pose of base_footprint in odom from an Odometry message.
pub fn pose_of(position: [f64; 3], orientation: [f64; 4]) -> Pose2 {
    Pose2::from_isometry3(&odom_isometry(position, orientation))
}

/// An Odometry pose as an isometry (x, y, z, w quaternion).
fn odom_isometry(position: [f64; 3], orientation: [f64; 4]) -> Isometry3<f64> {
    let q = UnitQuaternion::from_quaternion(Quaternion::new(
        orientation[3],
        orientation[0],
        orientation[1],
        orientation[2],
    ));
    Isometry3::from_parts(Translation3::new(position[0], position[1], position[2]), q)
}

impl<T> Labeler<T> {
    pub fn new(robot: &Robot, params: LabelParams) -> Result<Self, LabelError> {
        if params.max_range_m.is_nan() || params.max_range_m <= 0.0 {
            return Err(LabelError::Setting("max_range_m must be positive"));
        }
        if params.chip_size == 0 {
            return Err(LabelError::Setting("chip_size cannot be 0"));
        }
        if params.history_s.is_nan() || params.history_s <= 0.0 {
            return Err(LabelError::Setting("history_s must be positive"));
        }
        let v = &robot.vehicle;
        let mut wheels = WheelGeometry::new(v.track_width_m, v.wheelbase_m, v.wheel_radius_m)?;
        wheels.contact_length_m = v.contact_length_m;
        let wheels = wheels.checked()?;
        Ok(Self {
            params,
            robot: robot.clone(),
            wheels,
            vti: VtiProcessor::new(vti_config(robot)?),
            samples: VecDeque::new(),
            trajectory: Trajectory::new(),
            index: WheelTrackIndex::new(params.cell_size_m)?
                .with_contact_length_m(v.contact_length_m)?,
            last_patches: None,
            intrinsics: None,
            base_from_camera: None,
            camera: None,
            tf: TfTree::new(),
            image_frame: None,
            camera_source: CameraSource::None,
            last_odom_motion: None,
            last_wheel_motion: None,
            pending: VecDeque::new(),
            stats: LabelStats::default(),
            contacts_buf: Vec::new(),
            latest_pose: None,
            last_scan: None,
            last_drain_ns: None,
            last_prune_ns: None,
            frame_size: None,
        })
    }

    pub fn stats(&self) -> LabelStats {
        self.stats
    }
    pub fn vti_stats(&self) -> crate::vti::VtiStats {
        self.vti.stats()
    }
    pub fn params(&self) -> &LabelParams {
        &self.params
    }
    /// Chips waiting for their ground to be crossed.
    pub fn pending(&self) -> usize {
        self.pending.len()
    }
    /// The oldest frame that still has a chip waiting (chips wait in frame order), or `None`
    /// when none waits: every chip of an older frame has been resolved or dropped.
    pub fn oldest_pending_frame(&self) -> Option<u64> {
        self.pending.front().map(|p| p.seen.frame)
    }
    /// The odometry pose at a time, if known.
    pub fn pose_at(&self, t_ns: i64) -> Option<Pose2> {
        self.trajectory.pose_at(t_ns)
    }

    /// Feeds one non-image event (images go through [`Labeler::add_frame`]).
    pub fn push(&mut self, event: &LogEvent) {
        match event {
            LogEvent::CameraInfo { info, .. } => self.camera_info(info),
            LogEvent::Tf { tf, is_static, .. } => {
                if self.tf.add_message(tf, *is_static) > 0 {
                    self.rebuild_camera();
                }
            }
            LogEvent::Imu {
                t_ns,
                frame_id,
                linear_acceleration,
                ..
            } => {
                // into the base frame's axes (a rotation: the lever arm is left out)
                let a = nalgebra::Vector3::from(*linear_acceleration);
                let z = match self.base_from(frame_id) {
                    Some(b) => (b.rotation * a).z,
                    None => a.z,
                };
                self.vti.push_imu(*t_ns, z);
            }
            LogEvent::Wheels {
                t_ns,
                velocity,
                effort,
            } => {
                let rim = self.robot.vehicle.wheel_radius_m * velocity.iter().sum::<f64>().abs()
                    / velocity.len().max(1) as f64;
                let moving = rim >= self.robot.vehicle.min_speed_mps.max(0.05);
                if let Some((t, was)) = self.last_wheel_motion {
                    if was && moving {
                        self.stats.wheels_turning_s +=
                            (*t_ns - t).clamp(0, 1_000_000_000) as f64 * 1e-9;
                    }
                }
                self.last_wheel_motion = Some((*t_ns, moving));
                self.vti.push_joints(*t_ns, velocity, effort)
            }
            LogEvent::Odom {
                t_ns,
                child_frame_id,
                position,
                orientation,
                speed_mps,
                yaw_rate,
            } => {
                // the pose of the base frame: odom_from_base = odom_from_child · child_from_base
                let (position, orientation) = match self.base_from(child_frame_id) {
                    Some(base_from_child) => {
                        let odom_from_child = odom_isometry(*position, *orientation);
                        let odom_from_base = odom_from_child * base_from_child.inverse();
                        let t = odom_from_base.translation.vector;
                        let q = odom_from_base.rotation.coords;
                        ([t.x, t.y, t.z], [q.x, q.y, q.z, q.w])
                    }
                    None => (*position, *orientation),
                };
                self.vti
                    .push_odom(*t_ns, *speed_mps, -pitch_of(orientation), *yaw_rate);
                let moving = speed_mps.abs() >= self.robot.vehicle.min_speed_mps.max(0.05);
                if let Some((t, was)) = self.last_odom_motion {
                    if was && moving {
                        self.stats.moving_s += (*t_ns - t).clamp(0, 1_000_000_000) as f64 * 1e-9;
                    }
                }
                self.last_odom_motion = Some((*t_ns, moving));
                let pose = pose_of(position, orientation);
                if self.trajectory.push(*t_ns, pose).is_ok() {
                    self.latest_pose = Some((*t_ns, pose));
                    let patches = contact_patches(&self.wheels, &pose);
                    if let Some((t_prev, prev)) = self.last_patches {
                        for (p, c) in prev.iter().zip(patches.iter()) {
                            let _ = self.index.insert_span(t_prev, *t_ns, c.0, p.1, c.1);
                        }
                    }
                    self.last_patches = Some((*t_ns, patches));
                }
                // memory stays flat whether or not anyone collects resolved chips (a frozen
                // agent never does); rate-limited to every 10 s of log time
                self.prune();
            }
            LogEvent::Image(_) => {}
        }
        // Each drain recomputes the filters over its block plus margins: do it a few times a
        // second, not per message.
        let t = event.t_ns();
        if self
            .last_drain_ns
            .is_none_or(|last| t - last >= 250_000_000)
        {
            self.last_drain_ns = Some(t);
            self.samples.extend(self.vti.drain_ready());
        }
    }

    /// The region of interest for chips (see [`RoiModel::roi`]).
    pub fn roi(&self, width: u32, height: u32) -> Roi {
        self.roi_model().roi(width, height)
    }

    /// What the region of interest depends on, detached from the labeler.
    pub fn roi_model(&self) -> RoiModel {
        RoiModel {
            camera: self.camera.clone(),
            max_range_m: self.params.max_range_m,
        }
    }

    /// Declares the size of the frames that follow, so that a CameraInfo of another size is
    /// not used to project their chips.
    pub fn set_frame_size(&mut self, width: u32, height: u32) {
        self.frame_size = Some((width, height));
    }

    /// The odometry pose known at `t_ns` from the messages up to then only
    /// ([`Trajectory::pose_known_at`]): the same whether later messages were read or not.
    pub fn pose_known_at(&self, t_ns: i64) -> Option<Pose2> {
        self.trajectory.pose_known_at(t_ns)
    }

    /// The ground footprints of `chips` seen at `t_ns` with the pose known then
    /// ([`Self::pose_known_at`]); `None` for a chip out of range or above the horizon, and for
    /// all of them without a camera model (of this frame size) or a pose.
    pub fn footprints(&self, t_ns: i64, chips: &[ChipBox]) -> Vec<Option<Footprint>> {
        let camera = self.camera.as_ref().filter(|c| {
            self.frame_size
                .is_none_or(|(w, h)| c.width() == w && c.height() == h)
        });
        let (Some(camera), Some(pose)) = (camera, self.trajectory.pose_known_at(t_ns)) else {
            return vec![None; chips.len()];
        };
        chips
            .iter()
            .map(|c| chip_footprint(camera, &pose, c.x, c.y, c.w, c.h, self.params.max_range_m))
            .collect()
    }

    /// Adds a frame's chips; each gets its footprint or is dropped (out of range, above the
    /// horizon, no camera or pose yet). Returns the chips kept (as indices into `chips`).
    pub fn add_frame(
        &mut self,
        frame: u64,
        t_ns: i64,
        chips: impl IntoIterator<Item = (ChipBox, T)>,
    ) -> Vec<usize> {
        self.stats.frames += 1;
        let mut kept = Vec::new();
        let size_ok = |c: &CameraModel| {
            self.frame_size
                .is_none_or(|(w, h)| c.width() == w && c.height() == h)
        };
        let Some(camera) = self.camera.clone().filter(size_ok) else {
            // No intrinsics yet, or intrinsics for another image size: footprints would be wrong.
            self.stats.frames_without_camera += 1;
            return kept;
        };
        let Some(pose) = self.trajectory.pose_at(t_ns) else {
            self.stats.frames_without_pose += 1;
            return kept;
        };
        for (i, (chip, payload)) in chips.into_iter().enumerate() {
            self.stats.chips_seen += 1;
            let Some(footprint) = chip_footprint(
                &camera,
                &pose,
                chip.x,
                chip.y,
                chip.w,
                chip.h,
                self.params.max_range_m,
            ) else {
                self.stats.chips_out_of_range += 1;
                continue;
            };
            if self.pending.len() >= self.params.max_pending {
                self.pending.pop_front();
                self.stats.chips_dropped_full += 1;
            }
            let radius_m = footprint
                .corners
                .iter()
                .map(|c| (c - footprint.centre).norm())
                .fold(0.0, f64::max);
            self.pending.push_back(Pending {
                radius_m,
                seen: ChipSeen {
                    frame,
                    stamp_ns: t_ns,
                    chip,
                    centre: [footprint.centre.x, footprint.centre.y],
                    range_m: footprint.range_m,
                },
                footprint,
                payload,
            });
            kept.push(i);
        }
        kept
    }

    /// Whether a chip can no longer be crossed: its ground lies behind the rear wheels (with
    /// a margin for its size), or it waited too long.
    fn passed(&self, p: &Pending<T>, now_ns: i64, pose: &Pose2, (cos, sin): (f64, f64)) -> bool {
        if (now_ns - p.seen.stamp_ns) as f64 * 1e-9 > self.params.max_wait_s {
            return true;
        }
        // The footprint's farthest-forward point, in the vehicle's frame now.
        let (dx, dy) = (p.footprint.centre.x - pose.x, p.footprint.centre.y - pose.y);
        let ahead = dx * cos + dy * sin + p.radius_m;
        ahead < -(self.wheels.wheelbase_m / 2.0 + self.wheels.contact_length_m + 0.3)
    }

    /// Chips whose labels are final now: those that have passed, once the VTI samples up to
    /// their last contact have been computed. Call it once per frame or so (it scans every
    /// waiting chip).
    pub fn pop_resolved(&mut self) -> Vec<Resolved<T>> {
        let mut out = Vec::new();
        let Some((now_ns, pose)) = self.latest_pose else {
            return out;
        };
        // Nothing can have passed unless the vehicle moved or time went on.
        if let Some((t, p)) = self.last_scan {
            let moved = (pose.x - p.x).hypot(pose.y - p.y);
            if moved < 0.2 && now_ns - t < 1_000_000_000 {
                return out;
            }
        }
        self.last_scan = Some((now_ns, pose));
        let heading = (pose.yaw.cos(), pose.yaw.sin());
        let vti_until = self.samples.back().map_or(i64::MIN, |s| s.t_ns);
        let max_wait_ns = (self.params.max_wait_s * 1e9) as i64;
        let waiting = std::mem::take(&mut self.pending);
        let mut keep = VecDeque::with_capacity(waiting.len());
        for p in waiting {
            if !self.passed(&p, now_ns, &pose, heading) {
                keep.push_back(p);
                continue;
            }
            // Resolve only once the VTI samples of its last contact exist.
            self.index.query_into(&p.footprint, &mut self.contacts_buf);
            let last_contact = self.contacts_buf.last().map_or(i64::MIN, |c| c.t_ns);
            if last_contact <= vti_until || now_ns - p.seen.stamp_ns >= max_wait_ns {
                out.push(self.resolve_queried(p));
            } else {
                keep.push_back(p);
            }
        }
        self.pending = keep;
        self.prune();
        out
    }

    /// Ends the input: computes the last VTI samples and resolves every waiting chip.
    pub fn finish(&mut self) -> Vec<Resolved<T>> {
        self.samples.extend(self.vti.finish());
        let pending = std::mem::take(&mut self.pending);
        pending.into_iter().map(|p| self.resolve(p)).collect()
    }

    fn prune(&mut self) {
        // Keep `history_s` of samples and wheel tracks: chips may be crossed long before they
        // are seen, but memory must not grow without bound on endless drives. Pruned every
        // 10 s of log time, whether or not any VTI sample counted.
        let Some((now, _)) = self.latest_pose else {
            return;
        };
        if self.last_prune_ns.is_some_and(|t| now - t < 10_000_000_000) {
            return;
        }
        self.last_prune_ns = Some(now);
        let horizon = now.saturating_sub((self.params.history_s.max(0.0) * 1e9) as i64);
        while self.samples.front().is_some_and(|s| s.t_ns < horizon) {
            self.samples.pop_front();
        }
        self.index.prune_before(horizon);
        self.trajectory.prune_before(horizon);
    }

    fn sample_at(&self, t_ns: i64) -> Option<&VtiSample> {
        let i = self.samples.partition_point(|s| s.t_ns < t_ns);
        let a = i.checked_sub(1).and_then(|j| self.samples.get(j));
        let b = self.samples.get(i);
        let best = match (a, b) {
            (Some(a), Some(b)) => {
                if (t_ns - a.t_ns) <= (b.t_ns - t_ns) {
                    a
                } else {
                    b
                }
            }
            (Some(a), None) => a,
            (None, Some(b)) => b,
            (None, None) => return None,
        };
        ((best.t_ns - t_ns).abs() <= 20_000_000).then_some(best)
    }

    fn resolve(&mut self, p: Pending<T>) -> Resolved<T> {
        self.index.query_into(&p.footprint, &mut self.contacts_buf);
        self.resolve_queried(p)
    }

    /// Resolves a chip whose contacts are in `contacts_buf`.
    fn resolve_queried(&mut self, p: Pending<T>) -> Resolved<T> {
        self.stats.chips_resolved += 1;
        let contacts = std::mem::take(&mut self.contacts_buf);
        let label = self.label_from(&p.seen, &contacts);
        self.contacts_buf = contacts;
        if label.is_some() {
            self.stats.chips_labelled += 1;
        }
        Resolved {
            seen: p.seen,
            label,
            payload: p.payload,
        }
    }

    fn label_from(&self, seen: &ChipSeen, contacts: &[Contact]) -> Option<ChipLabel> {
        if contacts.is_empty() {
            return None;
        }
        let (mut res, mut rough, mut fric) = (Vec::new(), Vec::new(), Vec::new());
        let mut fric_min = Vec::new();
        let (mut left, mut right) = (0u32, 0u32);
        let mut delay = 0.0;
        let mut last_rough_t = i64::MIN;
        for c in contacts {
            match c.side {
                Side::Left => left += 1,
                Side::Right => right += 1,
            }
            delay += (c.t_ns - seen.stamp_ns) as f64 * 1e-9;
            let Some(s) = self.sample_at(c.t_ns) else {
                continue;
            };
            let (r, f, f_min) = match c.side {
                Side::Left => (
                    s.resistance_left.or(s.resistance),
                    s.friction_left.or(s.friction),
                    s.friction_min_left.or(s.friction_min),
                ),
                Side::Right => (
                    s.resistance_right.or(s.resistance),
                    s.friction_right.or(s.friction),
                    s.friction_min_right.or(s.friction_min),
                ),
            };
            res.extend(r);
            fric.extend(f);
            fric_min.extend(f_min);
            // Roughness belongs to the whole vehicle: count each sample time once.
            if s.t_ns != last_rough_t {
                rough.extend(s.roughness);
                last_rough_t = s.t_ns;
            }
        }
        let label = ChipLabel {
            side: match (left > 0, right > 0) {
                (true, false) => Crossed::Left,
                (false, true) => Crossed::Right,
                _ => Crossed::Both,
            },
            vti: crate::vti::Vti {
                resistance: stat(&res),
                roughness: stat(&rough),
                friction: stat(&fric),
            },
            // a measured friction supersedes the bounds
            friction_min: if fric.is_empty() {
                stat(&fric_min)
            } else {
                None
            },
            contacts: contacts.len() as u32,
            delay_s: delay / contacts.len() as f64,
        };
        label.any().then_some(label)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn uphill_is_positive_theta_for_the_vti_formulas() {
        // base_footprint rotated about +y by a = −0.1 rad: its x axis (cos a, 0, −sin a)
        // points up, the vehicle faces uphill.
        let a: f64 = -0.1;
        let q = [0.0, (a / 2.0).sin(), 0.0, (a / 2.0).cos()];
        let rot = UnitQuaternion::from_quaternion(Quaternion::new(q[3], q[0], q[1], q[2]));
        assert!((rot * nalgebra::Vector3::x()).z > 0.0, "nose up");
        assert!(
            (pitch_of(q) - a).abs() < 1e-12,
            "REP 103 pitch, nose-down positive"
        );
        // What push() hands to the VTI processor: θ nose-up positive.
        assert!((-pitch_of(q) - 0.1).abs() < 1e-12);
    }

    #[test]
    fn pose_of_takes_yaw_from_the_quaternion() {
        let yaw: f64 = 2.0;
        let p = pose_of(
            [1.0, 2.0, 0.0],
            [0.0, 0.0, (yaw / 2.0).sin(), (yaw / 2.0).cos()],
        );
        assert!((p.x - 1.0).abs() < 1e-12 && (p.y - 2.0).abs() < 1e-12);
        assert!((p.yaw - yaw).abs() < 1e-12);
    }
}
