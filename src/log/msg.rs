//! The seven ROS 2 message types of the contract (section 1), as plain structs with a
//! length-checked CDR decoder and an encoder, plus the `ros2msg` schema text that
//! `ros2 bag record` stores beside them; and `nav_msgs/msg/OccupancyGrid`, which terramem
//! only writes (the predicted VTI map of `terramem run`). Byte arrays (image data) are borrowed from the
//! payload, not copied.

use super::cdr::{CdrError, CdrReader, CdrWriter};

/// `builtin_interfaces/msg/Time`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

impl Time {
    pub fn from_nanos(ns: i64) -> Self {
        Self {
            sec: ns.div_euclid(1_000_000_000) as i32,
            nanosec: ns.rem_euclid(1_000_000_000) as u32,
        }
    }
    pub fn as_nanos(&self) -> i64 {
        i64::from(self.sec) * 1_000_000_000 + i64::from(self.nanosec)
    }
}

/// `std_msgs/msg/Header`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Header {
    pub stamp: Time,
    pub frame_id: String,
}

fn read_header(r: &mut CdrReader<'_>) -> Result<Header, CdrError> {
    let sec = r.i32("header.stamp.sec")?;
    let nanosec = r.u32("header.stamp.nanosec")?;
    let frame_id = r.string("header.frame_id")?.to_owned();
    Ok(Header {
        stamp: Time { sec, nanosec },
        frame_id,
    })
}

fn write_header(w: &mut CdrWriter, h: &Header) {
    w.i32(h.stamp.sec);
    w.u32(h.stamp.nanosec);
    w.string(&h.frame_id);
}

fn read_vec3(r: &mut CdrReader<'_>, field: &'static str) -> Result<[f64; 3], CdrError> {
    r.f64_array::<3>(field)
}

fn read_quat(r: &mut CdrReader<'_>, field: &'static str) -> Result<[f64; 4], CdrError> {
    r.f64_array::<4>(field)
}

/// `sensor_msgs/msg/CompressedImage`.
#[derive(Debug, Clone, PartialEq)]
pub struct CompressedImage<'a> {
    pub header: Header,
    /// `jpeg` or `png` (ROS image_transport may write e.g. `rgb8; jpeg compressed bgr8`).
    pub format: String,
    pub data: &'a [u8],
}

impl<'a> CompressedImage<'a> {
    pub fn decode(payload: &'a [u8]) -> Result<Self, CdrError> {
        let mut r = CdrReader::new(payload)?;
        Ok(Self {
            header: read_header(&mut r)?,
            format: r.string("format")?.to_owned(),
            data: r.bytes("data")?,
        })
    }
    /// The little-endian CDR payload (what ROS 2 writes on x86 and ARM).
    pub fn encode(&self) -> Vec<u8> {
        self.encode_endian(true)
    }
    /// The CDR payload in either byte order.
    pub fn encode_endian(&self, little_endian: bool) -> Vec<u8> {
        let mut w = CdrWriter::new(little_endian);
        write_header(&mut w, &self.header);
        w.string(&self.format);
        w.bytes(self.data);
        w.finish()
    }
}

/// `sensor_msgs/msg/Image`.
#[derive(Debug, Clone, PartialEq)]
pub struct Image<'a> {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    pub encoding: String,
    pub is_bigendian: u8,
    pub step: u32,
    pub data: &'a [u8],
}

impl<'a> Image<'a> {
    pub fn decode(payload: &'a [u8]) -> Result<Self, CdrError> {
        let mut r = CdrReader::new(payload)?;
        Ok(Self {
            header: read_header(&mut r)?,
            height: r.u32("height")?,
            width: r.u32("width")?,
            encoding: r.string("encoding")?.to_owned(),
            is_bigendian: r.u8("is_bigendian")?,
            step: r.u32("step")?,
            data: r.bytes("data")?,
        })
    }
    /// The little-endian CDR payload (what ROS 2 writes on x86 and ARM).
    pub fn encode(&self) -> Vec<u8> {
        self.encode_endian(true)
    }
    /// The CDR payload in either byte order.
    pub fn encode_endian(&self, little_endian: bool) -> Vec<u8> {
        let mut w = CdrWriter::new(little_endian);
        write_header(&mut w, &self.header);
        w.u32(self.height);
        w.u32(self.width);
        w.string(&self.encoding);
        w.u8(self.is_bigendian);
        w.u32(self.step);
        w.bytes(self.data);
        w.finish()
    }
}

/// `sensor_msgs/msg/RegionOfInterest`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RegionOfInterest {
    pub x_offset: u32,
    pub y_offset: u32,
    pub height: u32,
    pub width: u32,
    pub do_rectify: bool,
}

/// `sensor_msgs/msg/CameraInfo`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct CameraInfo {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    pub distortion_model: String,
    pub d: Vec<f64>,
    /// Row-major 3×3 intrinsics: fx 0 cx / 0 fy cy / 0 0 1.
    pub k: [f64; 9],
    pub r: [f64; 9],
    pub p: [f64; 12],
    pub binning_x: u32,
    pub binning_y: u32,
    pub roi: RegionOfInterest,
}

impl CameraInfo {
    pub fn decode(payload: &[u8]) -> Result<Self, CdrError> {
        let mut r = CdrReader::new(payload)?;
        Ok(Self {
            header: read_header(&mut r)?,
            height: r.u32("height")?,
            width: r.u32("width")?,
            distortion_model: r.string("distortion_model")?.to_owned(),
            d: r.f64_seq("d")?,
            k: r.f64_array::<9>("k")?,
            r: r.f64_array::<9>("r")?,
            p: r.f64_array::<12>("p")?,
            binning_x: r.u32("binning_x")?,
            binning_y: r.u32("binning_y")?,
            roi: RegionOfInterest {
                x_offset: r.u32("roi.x_offset")?,
                y_offset: r.u32("roi.y_offset")?,
                height: r.u32("roi.height")?,
                width: r.u32("roi.width")?,
                do_rectify: r.bool("roi.do_rectify")?,
            },
        })
    }
    /// The little-endian CDR payload (what ROS 2 writes on x86 and ARM).
    pub fn encode(&self) -> Vec<u8> {
        self.encode_endian(true)
    }
    /// The CDR payload in either byte order.
    pub fn encode_endian(&self, little_endian: bool) -> Vec<u8> {
        let mut w = CdrWriter::new(little_endian);
        write_header(&mut w, &self.header);
        w.u32(self.height);
        w.u32(self.width);
        w.string(&self.distortion_model);
        w.f64_seq(&self.d);
        w.f64_array(&self.k);
        w.f64_array(&self.r);
        w.f64_array(&self.p);
        w.u32(self.binning_x);
        w.u32(self.binning_y);
        w.u32(self.roi.x_offset);
        w.u32(self.roi.y_offset);
        w.u32(self.roi.height);
        w.u32(self.roi.width);
        w.bool(self.roi.do_rectify);
        w.finish()
    }
}

/// `geometry_msgs/msg/TransformStamped`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TransformStamped {
    pub header: Header,
    pub child_frame_id: String,
    pub translation: [f64; 3],
    /// Quaternion x, y, z, w.
    pub rotation: [f64; 4],
}

/// `tf2_msgs/msg/TFMessage`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TfMessage {
    pub transforms: Vec<TransformStamped>,
}

impl TfMessage {
    pub fn decode(payload: &[u8]) -> Result<Self, CdrError> {
        let mut r = CdrReader::new(payload)?;
        // Header (12) + child string (4) + 7 doubles (56): at least 72 bytes each.
        let n = r.seq_len("transforms", 72)?;
        let mut transforms = Vec::with_capacity(n);
        for _ in 0..n {
            transforms.push(TransformStamped {
                header: read_header(&mut r)?,
                child_frame_id: r.string("transforms.child_frame_id")?.to_owned(),
                translation: read_vec3(&mut r, "transforms.transform.translation")?,
                rotation: read_quat(&mut r, "transforms.transform.rotation")?,
            });
        }
        Ok(Self { transforms })
    }
    /// The little-endian CDR payload (what ROS 2 writes on x86 and ARM).
    pub fn encode(&self) -> Vec<u8> {
        self.encode_endian(true)
    }
    /// The CDR payload in either byte order.
    pub fn encode_endian(&self, little_endian: bool) -> Vec<u8> {
        let mut w = CdrWriter::new(little_endian);
        w.u32(self.transforms.len() as u32);
        for t in &self.transforms {
            write_header(&mut w, &t.header);
            w.string(&t.child_frame_id);
            w.f64_array(&t.translation);
            w.f64_array(&t.rotation);
        }
        w.finish()
    }
}

/// `sensor_msgs/msg/Imu`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Imu {
    pub header: Header,
    pub orientation: [f64; 4],
    pub orientation_covariance: [f64; 9],
    pub angular_velocity: [f64; 3],
    pub angular_velocity_covariance: [f64; 9],
    /// m/s², gravity included, `base_link` axes.
    pub linear_acceleration: [f64; 3],
    pub linear_acceleration_covariance: [f64; 9],
}

impl Imu {
    pub fn decode(payload: &[u8]) -> Result<Self, CdrError> {
        let mut r = CdrReader::new(payload)?;
        Ok(Self {
            header: read_header(&mut r)?,
            orientation: read_quat(&mut r, "orientation")?,
            orientation_covariance: r.f64_array::<9>("orientation_covariance")?,
            angular_velocity: read_vec3(&mut r, "angular_velocity")?,
            angular_velocity_covariance: r.f64_array::<9>("angular_velocity_covariance")?,
            linear_acceleration: read_vec3(&mut r, "linear_acceleration")?,
            linear_acceleration_covariance: r.f64_array::<9>("linear_acceleration_covariance")?,
        })
    }
    /// The little-endian CDR payload (what ROS 2 writes on x86 and ARM).
    pub fn encode(&self) -> Vec<u8> {
        self.encode_endian(true)
    }
    /// The CDR payload in either byte order.
    pub fn encode_endian(&self, little_endian: bool) -> Vec<u8> {
        let mut w = CdrWriter::new(little_endian);
        write_header(&mut w, &self.header);
        w.f64_array(&self.orientation);
        w.f64_array(&self.orientation_covariance);
        w.f64_array(&self.angular_velocity);
        w.f64_array(&self.angular_velocity_covariance);
        w.f64_array(&self.linear_acceleration);
        w.f64_array(&self.linear_acceleration_covariance);
        w.finish()
    }
}

/// `sensor_msgs/msg/JointState`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct JointState {
    pub header: Header,
    pub name: Vec<String>,
    pub position: Vec<f64>,
    /// rad/s.
    pub velocity: Vec<f64>,
    /// N·m at the wheel.
    pub effort: Vec<f64>,
}

impl JointState {
    pub fn decode(payload: &[u8]) -> Result<Self, CdrError> {
        let mut r = CdrReader::new(payload)?;
        Ok(Self {
            header: read_header(&mut r)?,
            name: r
                .string_seq("name")?
                .into_iter()
                .map(str::to_owned)
                .collect(),
            position: r.f64_seq("position")?,
            velocity: r.f64_seq("velocity")?,
            effort: r.f64_seq("effort")?,
        })
    }
    /// The little-endian CDR payload (what ROS 2 writes on x86 and ARM).
    pub fn encode(&self) -> Vec<u8> {
        self.encode_endian(true)
    }
    /// The CDR payload in either byte order.
    pub fn encode_endian(&self, little_endian: bool) -> Vec<u8> {
        let mut w = CdrWriter::new(little_endian);
        write_header(&mut w, &self.header);
        w.string_seq(&self.name);
        w.f64_seq(&self.position);
        w.f64_seq(&self.velocity);
        w.f64_seq(&self.effort);
        w.finish()
    }
}

/// `nav_msgs/msg/Odometry`.
#[derive(Debug, Clone, PartialEq)]
pub struct Odometry {
    pub header: Header,
    pub child_frame_id: String,
    pub position: [f64; 3],
    /// Quaternion x, y, z, w.
    pub orientation: [f64; 4],
    pub pose_covariance: [f64; 36],
    /// Twist in the child frame: `linear[0]` is the forward ground speed.
    pub linear: [f64; 3],
    pub angular: [f64; 3],
    pub twist_covariance: [f64; 36],
}

impl Default for Odometry {
    fn default() -> Self {
        Self {
            header: Header::default(),
            child_frame_id: String::new(),
            position: [0.0; 3],
            orientation: [0.0, 0.0, 0.0, 1.0],
            pose_covariance: [0.0; 36],
            linear: [0.0; 3],
            angular: [0.0; 3],
            twist_covariance: [0.0; 36],
        }
    }
}

impl Odometry {
    pub fn decode(payload: &[u8]) -> Result<Self, CdrError> {
        let mut r = CdrReader::new(payload)?;
        Ok(Self {
            header: read_header(&mut r)?,
            child_frame_id: r.string("child_frame_id")?.to_owned(),
            position: read_vec3(&mut r, "pose.pose.position")?,
            orientation: read_quat(&mut r, "pose.pose.orientation")?,
            pose_covariance: r.f64_array::<36>("pose.covariance")?,
            linear: read_vec3(&mut r, "twist.twist.linear")?,
            angular: read_vec3(&mut r, "twist.twist.angular")?,
            twist_covariance: r.f64_array::<36>("twist.covariance")?,
        })
    }
    /// The little-endian CDR payload (what ROS 2 writes on x86 and ARM).
    pub fn encode(&self) -> Vec<u8> {
        self.encode_endian(true)
    }
    /// The CDR payload in either byte order.
    pub fn encode_endian(&self, little_endian: bool) -> Vec<u8> {
        let mut w = CdrWriter::new(little_endian);
        write_header(&mut w, &self.header);
        w.string(&self.child_frame_id);
        w.f64_array(&self.position);
        w.f64_array(&self.orientation);
        w.f64_array(&self.pose_covariance);
        w.f64_array(&self.linear);
        w.f64_array(&self.angular);
        w.f64_array(&self.twist_covariance);
        w.finish()
    }
}

/// `std_msgs/msg/String` (terramem writes its JSON predictions in it, so that every ROS 2
/// reader can decode them).
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct StringMsg {
    pub data: String,
}

impl StringMsg {
    pub fn decode(payload: &[u8]) -> Result<Self, CdrError> {
        let mut r = CdrReader::new(payload)?;
        Ok(Self {
            data: r.string("data")?.to_owned(),
        })
    }
    /// The little-endian CDR payload.
    pub fn encode(&self) -> Vec<u8> {
        let mut w = CdrWriter::new(true);
        w.string(&self.data);
        w.finish()
    }
}

/// `nav_msgs/msg/MapMetaData`.
#[derive(Debug, Clone, PartialEq)]
pub struct MapMetaData {
    pub map_load_time: Time,
    /// Cell size (m).
    pub resolution: f32,
    /// Cells along x.
    pub width: u32,
    /// Cells along y.
    pub height: u32,
    /// Pose of cell (0, 0)'s corner in the header's frame.
    pub origin_position: [f64; 3],
    /// Quaternion x, y, z, w.
    pub origin_orientation: [f64; 4],
}

impl Default for MapMetaData {
    fn default() -> Self {
        Self {
            map_load_time: Time::default(),
            resolution: 0.0,
            width: 0,
            height: 0,
            origin_position: [0.0; 3],
            origin_orientation: [0.0, 0.0, 0.0, 1.0],
        }
    }
}

/// `nav_msgs/msg/OccupancyGrid`: row-major cells (row = y), 0–100, −1 unknown.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct OccupancyGrid {
    pub header: Header,
    pub info: MapMetaData,
    /// `(height, width)` row-major.
    pub data: Vec<i8>,
}

impl OccupancyGrid {
    pub fn decode(payload: &[u8]) -> Result<Self, CdrError> {
        let mut r = CdrReader::new(payload)?;
        let header = read_header(&mut r)?;
        let sec = r.i32("info.map_load_time.sec")?;
        let nanosec = r.u32("info.map_load_time.nanosec")?;
        // float32 has the size and alignment of uint32.
        let resolution = f32::from_bits(r.u32("info.resolution")?);
        let width = r.u32("info.width")?;
        let height = r.u32("info.height")?;
        let origin_position = read_vec3(&mut r, "info.origin.position")?;
        let origin_orientation = read_quat(&mut r, "info.origin.orientation")?;
        let data = r.bytes("data")?.iter().map(|&b| b as i8).collect();
        Ok(Self {
            header,
            info: MapMetaData {
                map_load_time: Time { sec, nanosec },
                resolution,
                width,
                height,
                origin_position,
                origin_orientation,
            },
            data,
        })
    }
    /// The little-endian CDR payload (what ROS 2 writes on x86 and ARM).
    pub fn encode(&self) -> Vec<u8> {
        self.encode_endian(true)
    }
    /// The CDR payload in either byte order.
    pub fn encode_endian(&self, little_endian: bool) -> Vec<u8> {
        let mut w = CdrWriter::new(little_endian);
        write_header(&mut w, &self.header);
        w.i32(self.info.map_load_time.sec);
        w.u32(self.info.map_load_time.nanosec);
        w.u32(self.info.resolution.to_bits());
        w.u32(self.info.width);
        w.u32(self.info.height);
        w.f64_array(&self.info.origin_position);
        w.f64_array(&self.info.origin_orientation);
        let bytes: Vec<u8> = self.data.iter().map(|&v| v as u8).collect();
        w.bytes(&bytes);
        w.finish()
    }
}

/// `map_msgs/msg/OccupancyGridUpdate`: a window of an OccupancyGrid that changed (Nav2's
/// `StaticLayer` reads it on `<map_topic>_updates`).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct OccupancyGridUpdate {
    pub header: Header,
    /// The window's first cell (column, row) in the grid.
    pub x: i32,
    pub y: i32,
    pub width: u32,
    pub height: u32,
    /// `(height, width)` row-major.
    pub data: Vec<i8>,
}

impl OccupancyGridUpdate {
    pub fn decode(payload: &[u8]) -> Result<Self, CdrError> {
        let mut r = CdrReader::new(payload)?;
        Ok(Self {
            header: read_header(&mut r)?,
            x: r.i32("x")?,
            y: r.i32("y")?,
            width: r.u32("width")?,
            height: r.u32("height")?,
            data: r.bytes("data")?.iter().map(|&b| b as i8).collect(),
        })
    }
    /// The little-endian CDR payload.
    pub fn encode(&self) -> Vec<u8> {
        let mut w = CdrWriter::new(true);
        write_header(&mut w, &self.header);
        w.i32(self.x);
        w.i32(self.y);
        w.u32(self.width);
        w.u32(self.height);
        let bytes: Vec<u8> = self.data.iter().map(|&v| v as u8).collect();
        w.bytes(&bytes);
        w.finish()
    }
}

/// `diagnostic_msgs/msg/DiagnosticStatus`.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct DiagnosticStatus {
    /// 0 OK, 1 WARN, 2 ERROR, 3 STALE.
    pub level: u8,
    pub name: String,
    pub message: String,
    pub hardware_id: String,
    /// `diagnostic_msgs/msg/KeyValue` pairs.
    pub values: Vec<(String, String)>,
}

/// `diagnostic_msgs/msg/DiagnosticArray`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct DiagnosticArray {
    pub header: Header,
    pub status: Vec<DiagnosticStatus>,
}

impl DiagnosticArray {
    pub fn decode(payload: &[u8]) -> Result<Self, CdrError> {
        let mut r = CdrReader::new(payload)?;
        let header = read_header(&mut r)?;
        let n = r.seq_len("status", 1)?;
        let mut status = Vec::with_capacity(n);
        for _ in 0..n {
            let level = r.u8("status.level")?;
            let name = r.string("status.name")?.to_owned();
            let message = r.string("status.message")?.to_owned();
            let hardware_id = r.string("status.hardware_id")?.to_owned();
            let k = r.seq_len("status.values", 8)?;
            let mut values = Vec::with_capacity(k);
            for _ in 0..k {
                let key = r.string("status.values.key")?.to_owned();
                let value = r.string("status.values.value")?.to_owned();
                values.push((key, value));
            }
            status.push(DiagnosticStatus {
                level,
                name,
                message,
                hardware_id,
                values,
            });
        }
        Ok(Self { header, status })
    }
    /// The little-endian CDR payload.
    pub fn encode(&self) -> Vec<u8> {
        let mut w = CdrWriter::new(true);
        write_header(&mut w, &self.header);
        w.u32(u32::try_from(self.status.len()).unwrap_or(u32::MAX));
        for s in &self.status {
            w.u8(s.level);
            w.string(&s.name);
            w.string(&s.message);
            w.string(&s.hardware_id);
            w.u32(u32::try_from(s.values.len()).unwrap_or(u32::MAX));
            for (k, v) in &s.values {
                w.string(k);
                w.string(v);
            }
        }
        w.finish()
    }
}

/// `rosgraph_msgs/msg/Clock`: the simulated time (`/clock`, read when `use_sim_time` is set).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Clock {
    pub clock: Time,
}

impl Clock {
    pub fn decode(payload: &[u8]) -> Result<Self, CdrError> {
        let mut r = CdrReader::new(payload)?;
        Ok(Self {
            clock: Time {
                sec: r.i32("clock.sec")?,
                nanosec: r.u32("clock.nanosec")?,
            },
        })
    }
    /// The little-endian CDR payload.
    pub fn encode(&self) -> Vec<u8> {
        let mut w = CdrWriter::new(true);
        w.i32(self.clock.sec);
        w.u32(self.clock.nanosec);
        w.finish()
    }
}

/// `nav2_msgs/msg/CostmapFilterInfo`: tells Nav2's speed filter where its mask is and how
/// to read it (`speed = base + multiplier × mask value`).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct CostmapFilterInfo {
    pub header: Header,
    /// 1: speed limit in % of the maximum speed; 2: in m/s.
    pub filter_type: u8,
    pub filter_mask_topic: String,
    pub base: f32,
    pub multiplier: f32,
}

impl CostmapFilterInfo {
    pub fn decode(payload: &[u8]) -> Result<Self, CdrError> {
        let mut r = CdrReader::new(payload)?;
        Ok(Self {
            header: read_header(&mut r)?,
            filter_type: r.u8("type")?,
            filter_mask_topic: r.string("filter_mask_topic")?.to_owned(),
            base: f32::from_bits(r.u32("base")?),
            multiplier: f32::from_bits(r.u32("multiplier")?),
        })
    }
    /// The little-endian CDR payload.
    pub fn encode(&self) -> Vec<u8> {
        let mut w = CdrWriter::new(true);
        write_header(&mut w, &self.header);
        w.u8(self.filter_type);
        w.string(&self.filter_mask_topic);
        w.u32(self.base.to_bits());
        w.u32(self.multiplier.to_bits());
        w.finish()
    }
}

/// The message types this crate reads, by their ROS 2 name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum MsgType {
    CompressedImage,
    Image,
    CameraInfo,
    TfMessage,
    Imu,
    JointState,
    Odometry,
    /// Written only (not in [`MsgType::ALL`], which lists what is read).
    OccupancyGrid,
    /// Written only: `std_msgs/msg/String`.
    String,
}

impl MsgType {
    pub const ALL: [MsgType; 7] = [
        MsgType::CompressedImage,
        MsgType::Image,
        MsgType::CameraInfo,
        MsgType::TfMessage,
        MsgType::Imu,
        MsgType::JointState,
        MsgType::Odometry,
    ];

    /// The canonical schema name, `pkg/msg/Type`.
    pub fn schema_name(self) -> &'static str {
        match self {
            MsgType::CompressedImage => "sensor_msgs/msg/CompressedImage",
            MsgType::Image => "sensor_msgs/msg/Image",
            MsgType::CameraInfo => "sensor_msgs/msg/CameraInfo",
            MsgType::TfMessage => "tf2_msgs/msg/TFMessage",
            MsgType::Imu => "sensor_msgs/msg/Imu",
            MsgType::JointState => "sensor_msgs/msg/JointState",
            MsgType::Odometry => "nav_msgs/msg/Odometry",
            MsgType::OccupancyGrid => "nav_msgs/msg/OccupancyGrid",
            MsgType::String => "std_msgs/msg/String",
        }
    }

    /// Accepts both `pkg/msg/Type` and `pkg/Type`.
    pub fn from_schema_name(name: &str) -> Option<Self> {
        let mut parts = name.split('/');
        let pkg = parts.next()?;
        let second = parts.next()?;
        let (mid, ty) = match parts.next() {
            Some(ty) => (Some(second), ty),
            None => (None, second),
        };
        if parts.next().is_some() || mid.is_some_and(|m| m != "msg") {
            return None;
        }
        Self::ALL
            .into_iter()
            .find(|t| t.schema_name() == format!("{pkg}/msg/{ty}"))
    }

    /// The `ros2msg` schema text, with its dependencies appended as `ros2 bag record`
    /// writes them.
    pub fn schema_text(self) -> String {
        let (main, deps): (&str, &[&str]) = match self {
            MsgType::CompressedImage => (COMPRESSED_IMAGE, &[HEADER, TIME]),
            MsgType::Image => (IMAGE, &[HEADER, TIME]),
            MsgType::CameraInfo => (CAMERA_INFO, &[HEADER, TIME, ROI]),
            MsgType::TfMessage => (
                TF_MESSAGE,
                &[
                    TRANSFORM_STAMPED,
                    HEADER,
                    TIME,
                    TRANSFORM,
                    VECTOR3,
                    QUATERNION,
                ],
            ),
            MsgType::Imu => (IMU, &[HEADER, TIME, QUATERNION, VECTOR3]),
            MsgType::JointState => (JOINT_STATE, &[HEADER, TIME]),
            MsgType::Odometry => (
                ODOMETRY,
                &[
                    HEADER,
                    TIME,
                    POSE_WITH_COV,
                    POSE,
                    POINT,
                    QUATERNION,
                    TWIST_WITH_COV,
                    TWIST,
                    VECTOR3,
                ],
            ),
            MsgType::OccupancyGrid => (
                OCCUPANCY_GRID,
                &[HEADER, TIME, MAP_META_DATA, POSE, POINT, QUATERNION],
            ),
            MsgType::String => ("string data\n", &[]),
        };
        let mut text = main.to_owned();
        for dep in deps {
            text.push_str("\n================================================================================\n");
            text.push_str(dep);
        }
        text
    }
}

const TIME: &str = "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n";
const HEADER: &str = "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n";
const ROI: &str = "MSG: sensor_msgs/RegionOfInterest\nuint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify\n";
const VECTOR3: &str = "MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n";
const POINT: &str = "MSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z\n";
const QUATERNION: &str =
    "MSG: geometry_msgs/Quaternion\nfloat64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n";
const TRANSFORM: &str =
    "MSG: geometry_msgs/Transform\ngeometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation\n";
const TRANSFORM_STAMPED: &str = "MSG: geometry_msgs/TransformStamped\nstd_msgs/Header header\nstring child_frame_id\ngeometry_msgs/Transform transform\n";
const POSE: &str =
    "MSG: geometry_msgs/Pose\ngeometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n";
const POSE_WITH_COV: &str =
    "MSG: geometry_msgs/PoseWithCovariance\ngeometry_msgs/Pose pose\nfloat64[36] covariance\n";
const TWIST: &str =
    "MSG: geometry_msgs/Twist\ngeometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular\n";
const TWIST_WITH_COV: &str =
    "MSG: geometry_msgs/TwistWithCovariance\ngeometry_msgs/Twist twist\nfloat64[36] covariance\n";
const COMPRESSED_IMAGE: &str = "std_msgs/Header header\nstring format\nuint8[] data\n";
const IMAGE: &str = "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\nuint32 step\nuint8[] data\n";
const CAMERA_INFO: &str = "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\nfloat64[] d\nfloat64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\nuint32 binning_y\nsensor_msgs/RegionOfInterest roi\n";
const TF_MESSAGE: &str = "geometry_msgs/TransformStamped[] transforms\n";
const IMU: &str = "std_msgs/Header header\ngeometry_msgs/Quaternion orientation\nfloat64[9] orientation_covariance\ngeometry_msgs/Vector3 angular_velocity\nfloat64[9] angular_velocity_covariance\ngeometry_msgs/Vector3 linear_acceleration\nfloat64[9] linear_acceleration_covariance\n";
const JOINT_STATE: &str =
    "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n";
const OCCUPANCY_GRID: &str = "std_msgs/Header header\nnav_msgs/MapMetaData info\nint8[] data\n";
const MAP_META_DATA: &str = "MSG: nav_msgs/MapMetaData\nbuiltin_interfaces/Time map_load_time\nfloat32 resolution\nuint32 width\nuint32 height\ngeometry_msgs/Pose origin\n";
const ODOMETRY: &str = "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist\n";

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schema_names_both_forms() {
        assert_eq!(
            MsgType::from_schema_name("sensor_msgs/msg/Imu"),
            Some(MsgType::Imu)
        );
        assert_eq!(
            MsgType::from_schema_name("sensor_msgs/Imu"),
            Some(MsgType::Imu)
        );
        assert_eq!(
            MsgType::from_schema_name("tf2_msgs/TFMessage"),
            Some(MsgType::TfMessage)
        );
        assert_eq!(MsgType::from_schema_name("sensor_msgs/srv/Imu"), None);
        assert_eq!(MsgType::from_schema_name("std_msgs/msg/String"), None);
        assert_eq!(MsgType::from_schema_name("Imu"), None);
    }

    #[test]
    fn occupancy_grid_round_trip_and_layout() {
        let g = OccupancyGrid {
            header: Header {
                stamp: Time { sec: 3, nanosec: 4 },
                frame_id: "odom".into(),
            },
            info: MapMetaData {
                map_load_time: Time { sec: 3, nanosec: 4 },
                resolution: 0.25,
                width: 2,
                height: 1,
                origin_position: [1.0, -2.0, 0.0],
                origin_orientation: [0.0, 0.0, 0.0, 1.0],
            },
            data: vec![-1, 100],
        };
        for le in [true, false] {
            let bytes = g.encode_endian(le);
            assert_eq!(OccupancyGrid::decode(&bytes).unwrap(), g);
        }
        let b = g.encode();
        // Body offsets: stamp 0..8, frame_id length 8, "odom\0" 12..17, pad to 20, map load
        // time 20..28, resolution 28 (file offset 32, after the 4-byte encapsulation).
        assert_eq!(&b[32..36], &0.25f32.to_le_bytes());
        // data: length 2 then the two bytes, at the very end.
        assert_eq!(&b[b.len() - 2..], &[0xff, 100]);
        assert!(MsgType::from_schema_name("nav_msgs/msg/OccupancyGrid").is_none());
        let m = StringMsg {
            data: "{\"a\": 1}".into(),
        };
        assert_eq!(StringMsg::decode(&m.encode()).unwrap(), m);
        assert!(MsgType::OccupancyGrid
            .schema_text()
            .contains("MSG: nav_msgs/MapMetaData"));
    }

    #[test]
    fn time_nanos_round_trip() {
        for ns in [0i64, 1, 999_999_999, 1_700_000_000_123_456_789, -5] {
            assert_eq!(Time::from_nanos(ns).as_nanos(), ns);
        }
    }

    #[test]
    fn joint_state_wire_layout() {
        // Written out by hand: header(sec=1, nsec=2, frame "") then name ["a"], then three
        // empty-or-one float sequences.
        let js = JointState {
            header: Header {
                stamp: Time { sec: 1, nanosec: 2 },
                frame_id: String::new(),
            },
            name: vec!["a".into()],
            position: vec![],
            velocity: vec![2.5],
            effort: vec![],
        };
        let bytes = js.encode();
        let mut expect = vec![0u8, 1, 0, 0];
        expect.extend_from_slice(&1i32.to_le_bytes());
        expect.extend_from_slice(&2u32.to_le_bytes());
        expect.extend_from_slice(&1u32.to_le_bytes()); // frame_id length incl. NUL
        expect.extend_from_slice(&[0, 0, 0, 0]); // NUL + pad to 4
        expect.extend_from_slice(&1u32.to_le_bytes()); // one name
        expect.extend_from_slice(&2u32.to_le_bytes());
        expect.extend_from_slice(&[b'a', 0, 0, 0]);
        expect.extend_from_slice(&0u32.to_le_bytes()); // position: empty
        expect.extend_from_slice(&1u32.to_le_bytes()); // velocity: one (body offset 32)
        expect.extend_from_slice(&[0, 0, 0, 0]); // pad: the double goes to body offset 40
        expect.extend_from_slice(&2.5f64.to_le_bytes());
        expect.extend_from_slice(&0u32.to_le_bytes());
        assert_eq!(bytes, expect);
        assert_eq!(JointState::decode(&bytes).unwrap(), js);
    }
}
