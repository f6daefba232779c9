//! Fixtures for the log tests, built in memory with `mcap::Writer` (no binary files are
//! committed): a small valid drive on the default topics, messages to spoil it with, and one
//! simulated drive shared by the tests of a binary.
#![allow(dead_code)]

use std::collections::{BTreeMap, HashMap};
use std::io::Cursor;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::sync::OnceLock;
use terramem::log::msg::{
    CameraInfo, CompressedImage, Header, Imu, JointState, MsgType, Odometry, TfMessage, Time,
    TransformStamped,
};
use terramem::robot::Robot;
use terramem::sim::drive::{simulate, SimParams};

/// Log time of the first message of a fixture drive (ns).
pub const T0: u64 = 1_000_000_000;

pub const WHEELS: [&str; 4] = [
    "front_left_wheel",
    "front_right_wheel",
    "rear_left_wheel",
    "rear_right_wheel",
];

/// One message to write.
#[derive(Debug, Clone)]
pub struct Msg {
    pub topic: String,
    pub schema: String,
    pub encoding: String,
    pub t_ns: u64,
    pub payload: Vec<u8>,
}

impl Msg {
    pub fn cdr(topic: &str, ty: MsgType, t_ns: u64, payload: Vec<u8>) -> Self {
        Self {
            topic: topic.into(),
            schema: ty.schema_name().into(),
            encoding: "cdr".into(),
            t_ns,
            payload,
        }
    }
}

/// How to write a fixture.
#[derive(Debug, Clone)]
pub struct Layout {
    pub compression: Option<mcap::Compression>,
    /// Attach the built-in robot as `robot.toml`.
    pub robot: bool,
    pub chunk_size: Option<u64>,
}

impl Default for Layout {
    fn default() -> Self {
        Self {
            compression: Some(mcap::Compression::Zstd),
            robot: true,
            chunk_size: Some(64 << 10),
        }
    }
}

/// Writes messages (in the order given) to MCAP bytes, as `ros2 bag record` would.
pub fn mcap_bytes(msgs: &[Msg], layout: &Layout) -> Vec<u8> {
    let mut w = mcap::WriteOptions::new()
        .profile("ros2")
        .compression(layout.compression)
        .chunk_size(layout.chunk_size)
        .create(Cursor::new(Vec::new()))
        .unwrap();
    if layout.robot {
        let toml = Robot::builtin().to_toml();
        w.attach(&mcap::Attachment {
            log_time: T0,
            create_time: T0,
            name: "robot.toml".into(),
            media_type: "application/toml".into(),
            data: std::borrow::Cow::Borrowed(toml.as_bytes()),
        })
        .unwrap();
    }
    let mut channels: HashMap<(String, String, String), u16> = HashMap::new();
    for (seq, m) in (1u32..).zip(msgs) {
        let key = (m.topic.clone(), m.schema.clone(), m.encoding.clone());
        let id = match channels.get(&key) {
            Some(id) => *id,
            None => {
                let text = MsgType::from_schema_name(&m.schema)
                    .map_or_else(|| "string data\n".to_string(), |t| t.schema_text());
                let schema = w.add_schema(&m.schema, "ros2msg", text.as_bytes()).unwrap();
                let id = w
                    .add_channel(schema, &m.topic, &m.encoding, &BTreeMap::new())
                    .unwrap();
                channels.insert(key, id);
                id
            }
        };
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: id,
                sequence: seq,
                log_time: m.t_ns,
                publish_time: m.t_ns,
            },
            &m.payload,
        )
        .unwrap();
    }
    w.finish().unwrap();
    w.into_inner().into_inner()
}

pub fn save(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

fn header(t_ns: u64, frame: &str) -> Header {
    Header {
        stamp: Time::from_nanos(t_ns as i64),
        frame_id: frame.into(),
    }
}

pub fn imu(t_ns: u64, acc: [f64; 3]) -> Msg {
    let m = Imu {
        header: header(t_ns, "base_link"),
        orientation: [0.0, 0.0, 0.0, 1.0],
        linear_acceleration: acc,
        ..Default::default()
    };
    Msg::cdr("/imu/data", MsgType::Imu, t_ns, m.encode())
}

pub fn joints(t_ns: u64, names: &[&str], velocity: f64, effort: f64) -> Msg {
    let n = names.len();
    let m = JointState {
        header: header(t_ns, ""),
        name: names.iter().map(|s| s.to_string()).collect(),
        position: vec![0.0; n],
        velocity: vec![velocity; n],
        effort: vec![effort; n],
    };
    Msg::cdr("/joint_states", MsgType::JointState, t_ns, m.encode())
}

pub fn odom(t_ns: u64, x: f64, speed: f64) -> Msg {
    let m = Odometry {
        header: header(t_ns, "odom"),
        child_frame_id: "base_footprint".into(),
        position: [x, 0.0, 0.0],
        linear: [speed, 0.0, 0.0],
        ..Default::default()
    };
    Msg::cdr("/odom", MsgType::Odometry, t_ns, m.encode())
}

/// A 32×24 JPEG of a gradient.
pub fn jpeg() -> &'static [u8] {
    static JPEG: OnceLock<Vec<u8>> = OnceLock::new();
    JPEG.get_or_init(|| {
        let img =
            image::RgbImage::from_fn(32, 24, |x, y| image::Rgb([x as u8 * 8, y as u8 * 10, 90]));
        let mut out = Cursor::new(Vec::new());
        img.write_to(&mut out, image::ImageFormat::Jpeg).unwrap();
        out.into_inner()
    })
}

pub fn camera(t_ns: u64, format: &str) -> Msg {
    let m = CompressedImage {
        header: header(t_ns, "camera_optical_frame"),
        format: format.into(),
        data: jpeg(),
    };
    Msg::cdr(
        "/camera/image_raw/compressed",
        MsgType::CompressedImage,
        t_ns,
        m.encode(),
    )
}

pub fn camera_info(t_ns: u64) -> Msg {
    let m = CameraInfo {
        header: header(t_ns, "camera_optical_frame"),
        width: 32,
        height: 24,
        distortion_model: "plumb_bob".into(),
        d: vec![0.0; 5],
        k: [30.0, 0.0, 16.0, 0.0, 30.0, 12.0, 0.0, 0.0, 1.0],
        ..Default::default()
    };
    Msg::cdr("/camera/camera_info", MsgType::CameraInfo, t_ns, m.encode())
}

pub fn tf(t_ns: u64) -> Msg {
    let m = TfMessage {
        transforms: vec![TransformStamped {
            header: header(t_ns, "base_footprint"),
            child_frame_id: "camera_optical_frame".into(),
            translation: [0.25, 0.0, 0.8],
            rotation: [0.0, 0.0, 0.0, 1.0],
        }],
    };
    Msg::cdr("/tf_static", MsgType::TfMessage, t_ns, m.encode())
}

/// A valid drive: tf once, IMU at 100 Hz, joints and odometry at 50 Hz, camera and
/// camera_info at 10 Hz, for `seconds`, in log-time order.
pub fn drive(seconds: f64) -> Vec<Msg> {
    let steps = (seconds * 100.0).round() as u64;
    let mut out = vec![tf(T0)];
    for k in 0..steps {
        let t = T0 + k * 10_000_000;
        out.push(imu(t, [0.0, 0.0, 9.81]));
        if k % 2 == 0 {
            out.push(joints(t, &WHEELS, 10.0, 1.5));
            out.push(odom(t, k as f64 * 0.012, 1.2));
        }
        if k % 10 == 0 {
            out.push(camera_info(t));
            out.push(camera(t, "jpeg"));
        }
    }
    out
}

/// Counts of a `drive(seconds)` by topic.
pub fn drive_counts(seconds: f64) -> BTreeMap<String, u64> {
    let mut c = BTreeMap::new();
    for m in drive(seconds) {
        *c.entry(m.topic).or_default() += 1;
    }
    c
}

/// A 3 s simulated drive at 160×120, made once per test binary.
pub fn simulated() -> &'static Path {
    static DRIVE: OnceLock<(tempfile::TempDir, PathBuf)> = OnceLock::new();
    let (_, p) = DRIVE.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("sim.mcap");
        let params = SimParams {
            seconds: 3.0,
            width: 160,
            height: 120,
            ..Default::default()
        };
        simulate(&params, &out, &AtomicBool::new(false), &mut |_| {}).unwrap();
        (dir, out)
    });
    p
}

/// Replaces every occurrence of `from` with `to` (same length); returns how many.
pub fn replace_all(bytes: &mut [u8], from: &[u8], to: &[u8]) -> usize {
    assert_eq!(from.len(), to.len());
    let mut n = 0;
    let mut i = 0;
    while i + from.len() <= bytes.len() {
        if &bytes[i..i + from.len()] == from {
            bytes[i..i + from.len()].copy_from_slice(to);
            n += 1;
            i += from.len();
        } else {
            i += 1;
        }
    }
    n
}

pub fn find(bytes: &[u8], needle: &[u8]) -> Option<usize> {
    bytes.windows(needle.len()).position(|w| w == needle)
}
