//! Logged drives in: ROS 2 MCAP files and rosbag2 folders, read through a sans-io decoder,
//! mapped through the robot file onto the contract's roles (camera, camera_info, tf, imu,
//! wheels, odom) and decoded into [`LogEvent`]s in log-time order.
//!
//! Bad messages (a short CDR payload, an image whose size does not match, NaN readings, a
//! timestamp that goes backwards within its topic) are counted and skipped, never fatal; a
//! broken file (truncated, bad chunk CRC, unknown compression) ends the stream with an error
//! after every message that could be read.

pub mod camera;
pub mod cdr;
pub mod db3;
pub mod inspect;
pub mod msg;
pub mod reader;
pub mod write;

mod decode;
mod mcap_bounds;
use crate::log::decode::{decode_parts, image_event, Decoded, WheelMerge};
use crate::robot::{Robot, RobotError, RobotSource};
pub use decode::decode_event;
use msg::{CameraInfo, CompressedImage, Image, Imu, JointState, MsgType, Odometry, TfMessage};
use reader::{Input, MergedReader, RawMessage, ReadOptions, Source, Storage, StreamReader};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use thiserror::Error;

/// Why a log could not be read.
#[derive(Debug, Error)]
pub enum LogError {
    #[error("cannot read {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: {source} (at or before byte {offset}, after {messages_read} messages). {hint}", hint = mcap_hint(source))]
    Mcap {
        path: String,
        offset: u64,
        messages_read: u64,
        source: mcap::McapError,
    },
    #[error("{path} is not a drive: {why}")]
    NotADrive { path: String, why: String },
    #[error("{path} has no robot file: pass --robot FILE (see the README for its format), or record a `robot.toml` attachment into the log")]
    NoRobot { path: String },
    #[error("robot.toml attachment of {path}: {source}")]
    AttachedRobot { path: String, source: RobotError },
    #[error(transparent)]
    Robot(#[from] RobotError),
    #[error("{path} has no {role} topic `{topic}` ({hint}); the log has: {available}")]
    MissingTopic {
        path: String,
        role: &'static str,
        topic: String,
        hint: &'static str,
        available: String,
    },
    #[error("{path}: every message on the {role} topic `{topic}` was skipped ({problems}), so the log has no usable {role} data")]
    UnusableTopic {
        path: String,
        role: &'static str,
        topic: String,
        problems: String,
    },
    #[error("{path}: {why}")]
    Storage { path: String, why: String },
    #[error("{path}: wheel joint(s) {missing} never appear in the JointState messages of {topics}, which name {seen}: set [vehicle] wheel_joints in the robot file to the wheels' joint names (`terramem robot LOG` writes a robot file from the log)")]
    MissingJoint {
        path: String,
        missing: String,
        topics: String,
        seen: String,
    },
    #[error("image on {topic} at {t_ns} ns: {why}")]
    Image {
        topic: String,
        t_ns: i64,
        why: String,
    },
}

fn mcap_hint(e: &mcap::McapError) -> &'static str {
    use mcap::McapError as E;
    match e {
        E::UnexpectedEof | E::BadFooter | E::BadMagic => {
            "The file is truncated or not an MCAP: was the recording cut short? Messages before the break were read; `mcap recover` can rebuild the file's end"
        }
        E::BadChunkCrc { .. } | E::BadDataCrc { .. } => {
            "A chunk is corrupt: the file was damaged after it was written"
        }
        E::UnsupportedCompression(_) => {
            "Only zstd, lz4 and uncompressed chunks are read: re-compress with `mcap compress --compression zstd`"
        }
        E::RecordTooLarge { .. } | E::ChunkTooLarge(_) => {
            "A record claims an absurd length: the file is corrupt"
        }
        _ => "The file is not a valid MCAP",
    }
}

/// A problem with one message: counted and skipped.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Problem {
    /// The CDR payload could not be decoded (too short, absurd length, bad encapsulation).
    Decode(String),
    /// A reading was NaN, infinite, or beyond any vehicle's ([`decode::MAX_READING`]).
    NonFinite,
    /// The log time went backwards within the topic.
    Backwards,
    /// A wheel joint of the robot file is missing from the JointState.
    MissingJoint(String),
    /// A raw image whose data length is not height × step, or an unknown encoding.
    BadImage(String),
    /// The schema or message encoding is not one this crate reads.
    Unsupported(String),
}

impl std::fmt::Display for Problem {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Problem::Decode(e) => write!(f, "undecodable CDR: {e}"),
            Problem::NonFinite => write!(
                f,
                "NaN, Inf or absurd reading (beyond ±{:e})",
                decode::MAX_READING
            ),
            Problem::Backwards => write!(f, "timestamp goes backwards"),
            Problem::MissingJoint(j) => write!(f, "wheel joint `{j}` missing from JointState"),
            Problem::BadImage(e) => write!(f, "bad image: {e}"),
            Problem::Unsupported(e) => write!(f, "unsupported: {e}"),
        }
    }
}

/// The contract's roles.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Role {
    Camera,
    CameraInfo,
    Tf,
    Imu,
    Wheels,
    Odom,
}

impl Role {
    pub const ALL: [Role; 6] = [
        Role::Camera,
        Role::CameraInfo,
        Role::Tf,
        Role::Imu,
        Role::Wheels,
        Role::Odom,
    ];
    pub fn name(self) -> &'static str {
        match self {
            Role::Camera => "camera",
            Role::CameraInfo => "camera_info",
            Role::Tf => "tf",
            Role::Imu => "imu",
            Role::Wheels => "wheels",
            Role::Odom => "odom",
        }
    }
    /// The message types a topic of this role may carry.
    pub fn accepts(self, t: MsgType) -> bool {
        matches!(
            (self, t),
            (Role::Camera, MsgType::CompressedImage | MsgType::Image)
                | (Role::CameraInfo, MsgType::CameraInfo)
                | (Role::Tf, MsgType::TfMessage)
                | (Role::Imu, MsgType::Imu)
                | (Role::Wheels, MsgType::JointState)
                | (Role::Odom, MsgType::Odometry)
        )
    }
    /// Whether a drive without it is refused (contract section 1).
    pub fn required(self) -> bool {
        matches!(self, Role::Camera | Role::Imu | Role::Wheels | Role::Odom)
    }
}

/// The role of a topic under a robot file, if any.
pub fn role_of(topic: &str, robot: &Robot) -> Option<Role> {
    let t = &robot.topics;
    if topic == t.image || topic == t.image_raw {
        Some(Role::Camera)
    } else if topic == t.camera_info {
        Some(Role::CameraInfo)
    } else if topic == t.tf_static || topic == t.tf {
        Some(Role::Tf)
    } else if topic == t.imu {
        Some(Role::Imu)
    } else if t.joint_states.iter().any(|j| j == topic) {
        Some(Role::Wheels)
    } else if topic == t.odom {
        Some(Role::Odom)
    } else {
        None
    }
}

/// How an image is stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ImageKind {
    Compressed,
    Raw,
}

/// A camera frame, not yet decoded (decoding is the costly part, so callers choose).
#[derive(Debug, Clone)]
pub struct ImageMsg {
    pub t_ns: i64,
    pub topic: std::sync::Arc<str>,
    /// The header's frame: the camera's optical frame, as the tf tree names it.
    pub frame_id: std::sync::Arc<str>,
    pub kind: ImageKind,
    /// The whole CDR payload.
    pub payload: Vec<u8>,
}

impl ImageMsg {
    fn err(&self, why: impl Into<String>) -> LogError {
        LogError::Image {
            topic: self.topic.to_string(),
            t_ns: self.t_ns,
            why: why.into(),
        }
    }

    /// The compressed bytes and format, for a compressed image.
    pub fn compressed(&self) -> Result<CompressedImage<'_>, LogError> {
        CompressedImage::decode(&self.payload).map_err(|e| self.err(e.to_string()))
    }

    /// Decodes to RGB.
    pub fn decode(&self) -> Result<image::RgbImage, LogError> {
        match self.kind {
            ImageKind::Compressed => {
                let c = self.compressed()?;
                let format = camera::compressed_format(&c.format).map_err(|e| self.err(e))?;
                let img = image::load_from_memory_with_format(c.data, format)
                    .map_err(|e| self.err(format!("cannot decode {:?}: {e}", format)))?;
                Ok(img.into_rgb8())
            }
            ImageKind::Raw => {
                let raw = Image::decode(&self.payload).map_err(|e| self.err(e.to_string()))?;
                camera::raw_to_rgb(&raw).map_err(|why| self.err(why))
            }
        }
    }
}

pub use camera::{raw_to_rgb, RAW_ENCODINGS};

/// A decoded message, by role. Times are the log time in nanoseconds.
// CameraInfo is stored inline: events are moved once each, and boxing would change the API.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone)]
pub enum LogEvent {
    Image(ImageMsg),
    CameraInfo {
        t_ns: i64,
        info: CameraInfo,
    },
    Tf {
        t_ns: i64,
        tf: TfMessage,
        /// From the static topic (`/tf_static`) rather than `/tf`.
        is_static: bool,
    },
    Imu {
        t_ns: i64,
        /// The frame the readings are in (`header.frame_id`; the labeler rotates them into
        /// the base frame through the tf tree).
        frame_id: String,
        /// m/s², gravity included, in `frame_id`'s axes.
        linear_acceleration: [f64; 3],
        angular_velocity: [f64; 3],
    },
    /// Wheel velocities (rad/s) and efforts (N·m), in the robot file's `wheel_joints` order;
    /// the latest of each wheel where they come in several messages or topics. `effort` is
    /// empty where the log gives none (or only zeros): resistance and friction then cannot
    /// be measured.
    Wheels {
        t_ns: i64,
        velocity: Vec<f64>,
        effort: Vec<f64>,
    },
    Odom {
        t_ns: i64,
        /// The frame whose pose this is (`child_frame_id`: base_footprint, or base_link,
        /// which the labeler brings to the base frame through the tf tree).
        child_frame_id: String,
        /// Pose of `child_frame_id` in odom.
        position: [f64; 3],
        /// Quaternion x, y, z, w.
        orientation: [f64; 4],
        /// Forward ground speed, m/s.
        speed_mps: f64,
        /// Yaw rate, rad/s.
        yaw_rate: f64,
    },
}

impl LogEvent {
    pub fn t_ns(&self) -> i64 {
        match self {
            LogEvent::Image(m) => m.t_ns,
            LogEvent::CameraInfo { t_ns, .. }
            | LogEvent::Tf { t_ns, .. }
            | LogEvent::Imu { t_ns, .. }
            | LogEvent::Wheels { t_ns, .. }
            | LogEvent::Odom { t_ns, .. } => *t_ns,
        }
    }
}

/// Counts of what was read and skipped, per topic.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct TopicCounts {
    pub messages: u64,
    pub problems: BTreeMap<String, u64>,
    pub last_time_ns: Option<u64>,
}

/// Opening options for a drive.
#[derive(Debug, Clone, Default)]
pub struct DriveOptions {
    /// The robot file; without it the log's `robot.toml` attachment is used.
    pub robot: Option<PathBuf>,
    pub read: ReadOptions,
}

impl DriveOptions {
    /// Default reading with an optional robot file.
    pub fn with_robot(robot: Option<PathBuf>) -> Self {
        Self {
            robot,
            ..Default::default()
        }
    }
}

/// An open drive: its inputs and the [`Decoder`] that turns their messages into events.
pub struct Drive {
    reader: MergedReader,
    decoder: Decoder,
    robot_source: RobotSource,
}

/// Raw messages to [`LogEvent`]s, whatever carries them (a log's reader, live topics): the
/// roles by the robot file, the per-topic counts and problems, time order within a topic, the
/// compressed topic preferred over the raw one, wheel readings merged across JointState
/// messages, and the end-of-drive check that every role was there.
pub struct Decoder {
    name: String,
    robot: Robot,
    counts: BTreeMap<String, TopicCounts>,
    saw_compressed: bool,
    wheels: WheelMerge,
    /// Every joint name the JointState messages gave.
    joint_names: std::collections::BTreeSet<String>,
}

pub fn storage_of(path: &str) -> Result<reader::Bag, LogError> {
    let p = Path::new(path);
    if path != "-" && p.is_dir() {
        return reader::rosbag2_folder(p);
    }
    let storage = if path == "-" {
        Storage::Mcap
    } else {
        Storage::of_file(p).unwrap_or(Storage::Mcap)
    };
    let compression = if p
        .file_name()
        .is_some_and(|n| n.to_string_lossy().ends_with(".zstd"))
    {
        db3::Compression::File
    } else {
        db3::Compression::None
    };
    Ok(reader::Bag {
        files: vec![p.to_path_buf()],
        storage,
        compression,
        version: None,
    })
}

/// The inputs behind a path: `-` is stdin, a folder is a rosbag2 folder (MCAP or sqlite3
/// storage), a `.db3` file is one sqlite3 storage file, else one MCAP file.
pub fn open_sources(path: &str, read: ReadOptions) -> Result<Vec<Input>, LogError> {
    if path == "-" {
        let stdin = StreamReader::open(Source::Stdin, 0, read)?;
        return Ok(vec![Input::Mcap(Box::new(stdin))]);
    }
    let bag = storage_of(path)?;
    bag.files
        .into_iter()
        .enumerate()
        .map(|(i, f)| match bag.storage {
            Storage::Mcap => {
                StreamReader::open(Source::File(f), i, read).map(|r| Input::Mcap(Box::new(r)))
            }
            Storage::Sqlite3 => {
                db3::Db3Reader::open(&f, i, bag.compression).map(|r| Input::Db3(Box::new(r)))
            }
        })
        .collect()
}

/// Finds the robot: the `--robot` file, else a `robot.toml` attachment.
pub fn resolve_robot(
    path: &str,
    robot: Option<&Path>,
    reader: &mut MergedReader,
) -> Result<(Robot, RobotSource), LogError> {
    if let Some(file) = robot {
        return Ok((
            Robot::from_file(file)?,
            RobotSource::File(file.display().to_string()),
        ));
    }
    let from_attachment = |bytes: &[u8]| -> Result<(Robot, RobotSource), LogError> {
        let text = String::from_utf8_lossy(bytes);
        Robot::from_toml(&text, RobotSource::Attachment)
            .map(|r| (r, RobotSource::Attachment))
            .map_err(|source| LogError::AttachedRobot {
                path: path.to_string(),
                source,
            })
    };
    // Seekable files: look in the summary's attachment index first.
    for src in reader.sources() {
        if let Source::File(f) = src {
            if let Some(bytes) = reader::find_attachment(f, "robot.toml")? {
                return from_attachment(&bytes);
            }
        }
    }
    // Streams: an attachment recorded at the start.
    reader.prime()?;
    if let Some((_, bytes)) = reader.attachments().iter().find(|(n, _)| n == "robot.toml") {
        return from_attachment(bytes);
    }
    Err(LogError::NoRobot {
        path: path.to_string(),
    })
}

impl Drive {
    /// Opens a drive (file, rosbag2 folder or `-`) and finds its robot.
    pub fn open(path: &str, options: &DriveOptions) -> Result<Self, LogError> {
        let mut reader = MergedReader::new(open_sources(path, options.read)?);
        let (robot, robot_source) = resolve_robot(path, options.robot.as_deref(), &mut reader)?;
        let mut decoder = Decoder::new(path, robot);
        // Seekable files say up front whether the compressed image topic is there: then the
        // raw topic is not used at all (contract section 1). Streams learn it as they read.
        for src in reader.sources() {
            if let Source::File(f) = src {
                if let Some(topics) = reader::summary_topics(f)? {
                    if topics.contains(&decoder.robot.topics.image) {
                        decoder.saw_compressed = true;
                    }
                }
            }
        }
        Ok(Self {
            reader,
            decoder,
            robot_source,
        })
    }

    pub fn name(&self) -> &str {
        &self.decoder.name
    }
    pub fn robot(&self) -> &Robot {
        &self.decoder.robot
    }
    pub fn robot_source(&self) -> &RobotSource {
        &self.robot_source
    }
    /// What was read and skipped so far, per topic.
    pub fn counts(&self) -> &BTreeMap<String, TopicCounts> {
        &self.decoder.counts
    }
    /// Total messages skipped for a problem.
    pub fn problems(&self) -> u64 {
        self.decoder.problems()
    }

    /// The next event with a role, in log-time order. Bad messages are counted, logged and
    /// skipped; an error ends the stream.
    pub fn next_event(&mut self) -> Result<Option<LogEvent>, LogError> {
        while let Some(raw) = self.reader.next_message()? {
            if let Some(event) = self.decoder.push(raw) {
                return Ok(Some(event));
            }
        }
        Ok(None)
    }

    /// Checks that every required role was seen, naming what is missing.
    pub fn check_roles(&self) -> Result<(), LogError> {
        self.decoder.check_roles()
    }
}

impl Decoder {
    /// A decoder for the drive called `name` (a path, or a node's name), read with `robot`.
    pub fn new(name: &str, robot: Robot) -> Self {
        Self {
            name: name.to_string(),
            robot,
            counts: BTreeMap::new(),
            saw_compressed: false,
            wheels: WheelMerge::default(),
            joint_names: Default::default(),
        }
    }

    pub fn robot(&self) -> &Robot {
        &self.robot
    }
    /// What was read and skipped so far, per topic.
    pub fn counts(&self) -> &BTreeMap<String, TopicCounts> {
        &self.counts
    }
    /// Total messages skipped for a problem.
    pub fn problems(&self) -> u64 {
        self.counts.values().flat_map(|c| c.problems.values()).sum()
    }

    /// Forgets the times seen and the wheels merged so far (a clock that jumped back, as a
    /// looping player's does), keeping the counts.
    pub fn reset_time(&mut self) {
        for c in self.counts.values_mut() {
            c.last_time_ns = None;
        }
        self.wheels = WheelMerge::default();
    }

    /// Decodes one message: the event it completes, if any. A bad message is counted under
    /// its topic, logged and skipped.
    pub fn push(&mut self, raw: RawMessage) -> Option<LogEvent> {
        let counts = self
            .counts
            .entry(raw.channel.topic.to_string())
            .or_default();
        counts.messages += 1;
        if counts
            .last_time_ns
            .is_some_and(|last| raw.log_time_ns < last)
        {
            *counts
                .problems
                .entry(Problem::Backwards.to_string())
                .or_default() += 1;
            tracing::warn!(topic = %raw.channel.topic, t_ns = raw.log_time_ns, "timestamp goes backwards: message skipped");
            return None;
        }
        counts.last_time_ns = Some(raw.log_time_ns);
        let topic = raw.channel.clone();
        let t_ns = raw.log_time_ns;
        if role_of(&topic.topic, &self.robot) == Some(Role::Wheels) && self.joint_names.len() < 256
        {
            if let Ok(js) = JointState::decode(&raw.data) {
                self.joint_names.extend(js.name);
            }
        }
        match decode_parts(&raw, &self.robot) {
            Ok(Some(Decoded::Image(kind, frame))) => {
                // The raw topic is used only when the compressed one is absent (contract
                // section 1): known from the summary for files, from the first compressed
                // frame for streams and live topics.
                if kind == ImageKind::Compressed {
                    self.saw_compressed = true;
                } else if self.saw_compressed {
                    return None;
                }
                let mut raw = raw;
                let data = std::mem::take(&mut raw.data);
                Some(image_event(&raw, kind, frame, data))
            }
            Ok(Some(Decoded::Wheels(t, readings))) => {
                let n = self.robot.vehicle.wheel_joints.len();
                self.wheels.push(n, t, readings)
            }
            Ok(Some(Decoded::Event(event))) => Some(event),
            Ok(None) => None,
            Err(problem) => {
                tracing::debug!(topic = %topic.topic, t_ns, %problem, "message skipped");
                let counts = self.counts.entry(topic.topic.to_string()).or_default();
                *counts.problems.entry(problem.to_string()).or_default() += 1;
                None
            }
        }
    }

    pub fn check_roles(&self) -> Result<(), LogError> {
        let seen: Vec<&String> = self.counts.keys().collect();
        let joints = &self.robot.vehicle.wheel_joints;
        let has_wheel_topic = self
            .counts
            .keys()
            .any(|t| role_of(t, &self.robot) == Some(Role::Wheels));
        let never = self.wheels.never_seen(joints.len());
        if has_wheel_topic && !never.is_empty() {
            let list = |v: Vec<String>| {
                v.iter()
                    .map(|n| format!("`{n}`"))
                    .collect::<Vec<_>>()
                    .join(", ")
            };
            return Err(LogError::MissingJoint {
                path: self.name.clone(),
                missing: list(never.iter().map(|&i| joints[i].clone()).collect()),
                topics: self.robot.topics.joint_states.join(", "),
                seen: if self.joint_names.is_empty() {
                    "no joint".into()
                } else {
                    list(self.joint_names.iter().cloned().collect())
                },
            });
        }
        for role in Role::ALL.into_iter().filter(|r| r.required()) {
            let has = self
                .counts
                .keys()
                .any(|t| role_of(t, &self.robot) == Some(role));
            if !has {
                return Err(missing_topic(&self.name, role, &self.robot, &seen));
            }
            // Present but nothing usable (wrong type or encoding, every message bad).
            let mine: Vec<(&String, &TopicCounts)> = self
                .counts
                .iter()
                .filter(|(t, _)| role_of(t, &self.robot) == Some(role))
                .collect();
            let usable = mine
                .iter()
                .any(|(_, c)| c.problems.values().sum::<u64>() < c.messages);
            if let (false, Some(&(topic, c))) = (usable, mine.first()) {
                let problems = c
                    .problems
                    .iter()
                    .map(|(p, n)| format!("{n} × {p}"))
                    .collect::<Vec<_>>()
                    .join(", ");
                return Err(LogError::UnusableTopic {
                    path: self.name.clone(),
                    role: role.name(),
                    topic: topic.clone(),
                    problems,
                });
            }
        }
        Ok(())
    }
}

/// The error for a drive lacking a role.
pub fn missing_topic(path: &str, role: Role, robot: &Robot, seen: &[&String]) -> LogError {
    let t = &robot.topics;
    let (topic, hint) = match role {
        Role::Camera => (
            format!("{} (or {})", t.image, t.image_raw),
            "set [topics] image or image_raw in the robot file",
        ),
        Role::CameraInfo => (t.camera_info.clone(), "set [topics] camera_info"),
        Role::Tf => (
            format!("{} (or {})", t.tf_static, t.tf),
            "set [topics] tf_static",
        ),
        Role::Imu => (t.imu.clone(), "set [topics] imu in the robot file"),
        Role::Wheels => (
            t.joint_states.join(" or "),
            "set [topics] joint_states in the robot file",
        ),
        Role::Odom => (t.odom.clone(), "set [topics] odom in the robot file"),
    };
    LogError::MissingTopic {
        path: path.to_string(),
        role: role.name(),
        topic,
        hint,
        available: if seen.is_empty() {
            "no topics at all".into()
        } else {
            seen.iter()
                .map(|s| s.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        },
    }
}
