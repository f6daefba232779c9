//! `terramem robot`: a draft robot file from what a log holds. The topics of each role, the
//! wheel joints and their sides, the base frame and the camera's tf chain are read from the
//! log; the mass, the wheel radius and the wheel spacing from a URDF on `/robot_description`
//! when the bag has one (else from the wheels' links in the tf tree where that can tell).
//! What the log cannot tell is written as `nan` with a `FILL IN` comment, so the file refuses
//! to load, naming the field, until the user fills it in.

mod urdf;
use crate::geometry::tf::TfTree;
use crate::log::msg::{CameraInfo, CompressedImage, Image, Imu, JointState, Odometry, StringMsg};
use crate::log::msg::{MsgType, TfMessage};
use crate::log::reader::MergedReader;
use crate::log::{open_sources, LogError};
use crate::robot::{Robot, RobotSource, Topics};
use crate::robot_draft::urdf::{parse_urdf, Urdf};
use crate::vti::Side;
use nalgebra::{Isometry3, Point3};
use std::collections::BTreeMap;

/// Log time read after the first message (s): enough for every topic of a drive to show,
/// latched ones (`/tf_static`, `/robot_description`) come first.
pub const SCAN_SECONDS: f64 = 30.0;

/// The topic a URDF is published on by robot_state_publisher.
pub const ROBOT_DESCRIPTION: &str = "/robot_description";

/// The slip constant written when the log cannot tell (contract 3.3: typical 0.05 to 0.2).
const TYPICAL_SLIP_CONSTANT: f64 = 0.08;

/// What one topic showed in the scan.
#[derive(Debug, Default, Clone)]
struct TopicSeen {
    schema: String,
    messages: u64,
    /// Header frame id of the first message that has one.
    frame_id: Option<String>,
    /// CompressedImage format or Image encoding of the first message.
    format: Option<String>,
    /// Odometry child frame.
    child_frame: Option<String>,
}

/// A joint seen in JointState messages.
#[derive(Debug, Default, Clone)]
struct JointSeen {
    /// Topics it came on, in order of first appearance.
    topics: Vec<String>,
    max_abs_velocity: f64,
    has_effort: bool,
}

/// What the scan collected.
#[derive(Default)]
struct Scan {
    topics: BTreeMap<String, TopicSeen>,
    /// Joints in order of first appearance.
    joints: Vec<(String, JointSeen)>,
    tf: TfTree,
    urdf: Option<String>,
}

/// A drafted robot file.
#[derive(Debug, Clone)]
pub struct Draft {
    /// The robot file's text (TOML with comments).
    pub text: String,
    /// What was found, a line each, for the user.
    pub found: Vec<String>,
    /// The fields left for the user (`nan` in the file).
    pub fill_in: Vec<String>,
}

/// One value of the draft and where it came from.
struct Value {
    value: Option<f64>,
    why: String,
}

impl Value {
    fn known(value: f64, why: impl Into<String>) -> Self {
        Self {
            value: Some(value),
            why: why.into(),
        }
    }
    fn unknown(why: impl Into<String>) -> Self {
        Self {
            value: None,
            why: why.into(),
        }
    }
}

/// Reads the first [`SCAN_SECONDS`] of the log at `path` and drafts its robot file.
pub fn draft(path: &str) -> Result<Draft, LogError> {
    let mut reader = MergedReader::new(open_sources(path, Default::default())?);
    let scan = scan(&mut reader)?;
    Ok(draft_from(&scan, path))
}

fn scan(reader: &mut MergedReader) -> Result<Scan, LogError> {
    let mut s = Scan::default();
    let mut first_ns = None;
    while let Some(raw) = reader.next_message()? {
        let t0 = *first_ns.get_or_insert(raw.log_time_ns);
        if raw.log_time_ns.saturating_sub(t0) as f64 * 1e-9 > SCAN_SECONDS {
            break;
        }
        let topic = raw.channel.topic.to_string();
        let schema = raw.channel.schema_name.to_string();
        let seen = s.topics.entry(topic.clone()).or_insert_with(|| TopicSeen {
            schema: schema.clone(),
            ..Default::default()
        });
        seen.messages += 1;
        if &*raw.channel.message_encoding != "cdr" {
            continue;
        }
        if schema.ends_with("std_msgs/msg/String") || schema == "std_msgs/String" {
            if topic == ROBOT_DESCRIPTION && s.urdf.is_none() {
                s.urdf = StringMsg::decode(&raw.data).ok().map(|m| m.data);
            }
            continue;
        }
        let first = seen.messages == 1;
        match MsgType::from_schema_name(&schema) {
            Some(MsgType::CompressedImage) if first => {
                if let Ok(m) = CompressedImage::decode(&raw.data) {
                    seen.frame_id = Some(m.header.frame_id);
                    seen.format = Some(m.format);
                }
            }
            Some(MsgType::Image) if first => {
                if let Ok(m) = Image::decode(&raw.data) {
                    seen.frame_id = Some(m.header.frame_id);
                    seen.format = Some(m.encoding);
                }
            }
            Some(MsgType::CameraInfo) if first => {
                if let Ok(m) = CameraInfo::decode(&raw.data) {
                    seen.frame_id = Some(m.header.frame_id);
                }
            }
            Some(MsgType::Imu) if first => {
                if let Ok(m) = Imu::decode(&raw.data) {
                    seen.frame_id = Some(m.header.frame_id);
                }
            }
            Some(MsgType::Odometry) if first => {
                if let Ok(m) = Odometry::decode(&raw.data) {
                    seen.frame_id = Some(m.header.frame_id);
                    seen.child_frame = Some(m.child_frame_id);
                }
            }
            Some(MsgType::TfMessage) => {
                if let Ok(m) = TfMessage::decode(&raw.data) {
                    s.tf.add_message(&m, topic.contains("static"));
                }
            }
            Some(MsgType::JointState) => {
                let Ok(m) = JointState::decode(&raw.data) else {
                    continue;
                };
                for (i, name) in m.name.iter().enumerate() {
                    let j = match s.joints.iter_mut().find(|(n, _)| n == name) {
                        Some((_, j)) => j,
                        None => {
                            s.joints.push((name.clone(), JointSeen::default()));
                            &mut s.joints.last_mut().expect("just pushed").1
                        }
                    };
                    if !j.topics.contains(&topic) {
                        j.topics.push(topic.clone());
                    }
                    if let Some(v) = m.velocity.get(i).filter(|v| v.is_finite()) {
                        j.max_abs_velocity = j.max_abs_velocity.max(v.abs());
                    }
                    j.has_effort |= m.effort.get(i).is_some_and(|e| e.is_finite() && *e != 0.0);
                }
            }
            _ => {}
        }
    }
    Ok(s)
}

/// The topics of a type, most messages first.
fn topics_of(scan: &Scan, ty: MsgType) -> Vec<(&String, &TopicSeen)> {
    let mut v: Vec<_> = scan
        .topics
        .iter()
        .filter(|(_, t)| MsgType::from_schema_name(&t.schema) == Some(ty))
        .collect();
    v.sort_by_key(|(name, t)| (std::cmp::Reverse(t.messages), name.len()));
    v
}

/// A topic or its image is a depth map (not a camera image).
fn is_depth(topic: &str, format: Option<&str>) -> bool {
    let f = format.unwrap_or("").to_ascii_lowercase();
    topic.to_ascii_lowercase().contains("depth")
        || f.contains("compresseddepth")
        || f.starts_with("16uc1")
        || f.starts_with("32fc1")
}

/// Prefers colour cameras' topics (`color`, `rgb`), then the most messages.
fn camera_rank(topic: &str) -> u8 {
    let t = topic.to_ascii_lowercase();
    if t.contains("color") || t.contains("rgb") {
        0
    } else if t.contains("infra") || t.contains("ir/") {
        2
    } else {
        1
    }
}

/// The namespace of an image topic: `/camera/color/image_raw/compressed` → `/camera/color`.
fn camera_namespace(topic: &str) -> &str {
    let t = topic.strip_suffix("/compressed").unwrap_or(topic);
    t.rsplit_once('/').map_or("", |(ns, _)| ns)
}

/// A wheel: its joint, side, and (where known) its centre in the base frame and its radius.
struct Wheel {
    joint: String,
    side: Option<Side>,
    centre: Option<Point3<f64>>,
    radius: Option<f64>,
}

fn side_name(s: Option<Side>) -> &'static str {
    match s {
        Some(Side::Left) => "left",
        Some(Side::Right) => "right",
        None => "side unknown",
    }
}

/// The camera topics a draft names: the colour image (compressed or raw), camera_info, and
/// the frame the images are in.
struct CameraTopics {
    image: Option<(String, TopicSeen)>,
    image_raw: Option<(String, TopicSeen)>,
    info: Option<String>,
    frame: Option<String>,
}

fn find_camera(scan: &Scan, found: &mut Vec<String>) -> CameraTopics {
    let compressed: Vec<_> = topics_of(scan, MsgType::CompressedImage)
        .into_iter()
        .filter(|(n, t)| !is_depth(n, t.format.as_deref()))
        .collect();
    let raw: Vec<_> = topics_of(scan, MsgType::Image)
        .into_iter()
        .filter(|(n, t)| !is_depth(n, t.format.as_deref()))
        .collect();
    let pick = |v: &[(&String, &TopicSeen)]| {
        v.iter()
            .min_by_key(|(n, t)| (camera_rank(n), std::cmp::Reverse(t.messages)))
            .map(|(n, t)| ((*n).clone(), (*t).clone()))
    };
    let image = pick(&compressed);
    let ns = image.as_ref().map(|(n, _)| camera_namespace(n).to_string());
    let image_raw = raw
        .iter()
        .find(|(n, _)| Some(camera_namespace(n)) == ns.as_deref())
        .map(|(n, t)| ((*n).clone(), (*t).clone()))
        .or_else(|| pick(&raw));
    let camera = image.clone().or_else(|| image_raw.clone());
    match &camera {
        Some((n, t)) => found.push(format!(
            "camera: {n} ({}, {} messages, frame `{}`)",
            t.format.as_deref().unwrap_or("?"),
            t.messages,
            t.frame_id.as_deref().unwrap_or("")
        )),
        None => found.push("camera: no colour image topic (CompressedImage or Image) found".into()),
    }
    let cam_ns = camera
        .as_ref()
        .map(|(n, _)| camera_namespace(n).to_string());
    let infos = topics_of(scan, MsgType::CameraInfo);
    let camera_frame = camera.as_ref().and_then(|(_, t)| t.frame_id.clone());
    let info = infos
        .iter()
        .find(|(n, _)| Some(camera_namespace(n)) == cam_ns.as_deref())
        .or_else(|| {
            infos
                .iter()
                .find(|(_, t)| t.frame_id.is_some() && t.frame_id == camera_frame)
        })
        .or(infos.first());
    if let Some((n, _)) = info {
        found.push(format!("camera_info: {n}"));
    }
    let camera_frame = camera_frame
        .filter(|f| !f.is_empty())
        .or_else(|| info.and_then(|(_, t)| t.frame_id.clone()));

    CameraTopics {
        image,
        image_raw,
        info: info.map(|(n, _)| (*n).clone()),
        frame: camera_frame,
    }
}

/// The base frame (base_footprint, else base_link) and the tf chain from it to the camera.
fn find_chain(
    scan: &Scan,
    camera_frame: &Option<String>,
    found: &mut Vec<String>,
) -> (String, Option<Vec<String>>) {
    let base_frame = ["base_footprint", "base_link"]
        .into_iter()
        .find(|f| scan.tf.has_frame(f))
        .unwrap_or("base_footprint")
        .to_string();
    let chain = camera_frame
        .as_deref()
        .and_then(|f| scan.tf.chain(&base_frame, f));
    match (&chain, &camera_frame) {
        (Some(c), _) => found.push(format!("camera chain: {}", c.join(" → "))),
        (None, Some(f)) => found.push(format!(
            "camera chain: none from `{base_frame}` to `{f}` in the tf tree: [camera] must be measured"
        )),
        (None, None) => {}
    }

    (base_frame, chain)
}

/// The IMU and odometry topics.
fn find_imu_odom(scan: &Scan, found: &mut Vec<String>) -> (Option<String>, Option<String>) {
    let defaults = Topics::default();
    let imus = topics_of(scan, MsgType::Imu);
    let imu = imus
        .iter()
        .find(|(n, _)| n.as_str() == defaults.imu)
        .or_else(|| imus.iter().find(|(n, _)| n.contains("data")))
        .or(imus.first());
    if let Some((n, t)) = imu {
        found.push(format!(
            "imu: {n} (frame `{}`)",
            t.frame_id.as_deref().unwrap_or("")
        ));
    }
    let odoms = topics_of(scan, MsgType::Odometry);
    let odom = odoms
        .iter()
        .find(|(n, _)| n.contains("filtered"))
        .or_else(|| odoms.iter().find(|(n, _)| n.as_str() == defaults.odom))
        .or(odoms.first());
    if let Some((n, t)) = odom {
        found.push(format!(
            "odometry: {n} (child frame `{}`){}",
            t.child_frame.as_deref().unwrap_or(""),
            if odoms.len() > 1 {
                format!(
                    "; also {}",
                    odoms
                        .iter()
                        .filter(|(o, _)| o != n)
                        .map(|(o, _)| o.as_str())
                        .collect::<Vec<_>>()
                        .join(", ")
                )
            } else {
                String::new()
            }
        ));
    }

    (
        imu.map(|(n, _)| (*n).clone()),
        odom.map(|(n, _)| (*n).clone()),
    )
}

/// The wheel joints, each with its side, centre and radius (from the URDF or the tf tree),
/// ordered as the robot file wants them, and the JointState topics they came on.
fn find_wheels(
    scan: &Scan,
    base_frame: &str,
    found: &mut Vec<String>,
    fill_in: &mut Vec<String>,
) -> (Option<Urdf>, Vec<Wheel>, Vec<String>) {
    let defaults = Topics::default();
    let urdf = scan.urdf.as_deref().map(parse_urdf);
    match &urdf {
        Some(Ok(u)) => found.push(format!(
            "URDF on {ROBOT_DESCRIPTION}: {} links, {} with a mass",
            u.link_pose.len(),
            u.links_with_mass
        )),
        Some(Err(e)) => found.push(format!("URDF on {ROBOT_DESCRIPTION} not used: {e}")),
        None => {}
    }
    let urdf = urdf.and_then(Result::ok);
    let named_wheel: Vec<&(String, JointSeen)> = scan
        .joints
        .iter()
        .filter(|(n, _)| n.to_ascii_lowercase().contains("wheel"))
        .collect();
    let wheel_joints: Vec<&(String, JointSeen)> = if named_wheel.is_empty() {
        // no joint says "wheel": those that turned
        scan.joints
            .iter()
            .filter(|(_, j)| j.max_abs_velocity > 0.5)
            .collect()
    } else {
        named_wheel
    };
    let base_in_urdf = urdf
        .as_ref()
        .and_then(|u| u.link_pose.get(base_frame).copied());
    let mut wheels: Vec<Wheel> = wheel_joints
        .iter()
        .map(|(name, _)| wheel_of(scan, base_frame, urdf.as_ref(), base_in_urdf, name))
        .collect();
    // Where names do not give the side, the robot file's rule is left, right, left, right
    // in the order listed: order by position (front first, left before right).
    if wheels
        .iter()
        .any(|w| Side::from_joint_name(&w.joint).is_none())
        && wheels
            .iter()
            .all(|w| w.centre.is_some() && w.side.is_some())
    {
        wheels.sort_by(|a, b| {
            let (ca, cb) = (a.centre.expect("checked"), b.centre.expect("checked"));
            cb.x.total_cmp(&ca.x).then(cb.y.total_cmp(&ca.y))
        });
    }
    let joint_topics: Vec<String> = {
        let mut t: Vec<String> = Vec::new();
        for (_, j) in &wheel_joints {
            for topic in &j.topics {
                if !t.contains(topic) {
                    t.push(topic.clone());
                }
            }
        }
        if t.is_empty() {
            t = defaults.joint_states.clone();
        }
        t
    };
    if wheels.is_empty() {
        found.push(format!(
            "wheels: no JointState joint named *wheel* or turning (joints seen: {})",
            scan.joints
                .iter()
                .map(|(n, _)| n.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        ));
        fill_in.push("vehicle.wheel_joints: the driven wheels' joint names".into());
    } else {
        found.push(format!(
            "wheels: {} on {}",
            wheels
                .iter()
                .map(|w| format!("{} ({})", w.joint, side_name(w.side)))
                .collect::<Vec<_>>()
                .join(", "),
            joint_topics.join(", ")
        ));
        if wheel_joints.iter().all(|(_, j)| !j.has_effort) {
            found.push(
                "wheel effort: none recorded (resistance and friction cannot be measured, only roughness)"
                    .into(),
            );
        }
    }

    (urdf, wheels, joint_topics)
}

/// A wheel joint's side (from its name, else its position), centre in the base frame and
/// radius, from the URDF where it has the joint's link, else from the tf tree.
fn wheel_of(
    scan: &Scan,
    base_frame: &str,
    urdf: Option<&Urdf>,
    base_in_urdf: Option<Isometry3<f64>>,
    name: &str,
) -> Wheel {
    let urdf_link = urdf.and_then(|u| u.joint_child.get(name));
    let from_urdf = urdf.zip(urdf_link).and_then(|(u, link)| {
        let pose = u.link_pose.get(link)?;
        let base = base_in_urdf?;
        Some(base.inverse() * pose * Point3::origin())
    });
    // robot_state_publisher's wheel links, by the joint's name without `_joint`
    let stem = name.strip_suffix("_joint").unwrap_or(name);
    let from_tf = [stem.to_string(), format!("{stem}_link")]
        .iter()
        .chain(urdf_link)
        .find_map(|link| scan.tf.lookup(base_frame, link))
        .map(|iso| iso * Point3::origin());
    let centre = from_urdf.or(from_tf);
    let side =
        Side::from_joint_name(name).or_else(|| {
            centre.filter(|c| c.y.abs() > 0.01).map(|c| {
                if c.y > 0.0 {
                    Side::Left
                } else {
                    Side::Right
                }
            })
        });
    Wheel {
        joint: name.to_string(),
        side,
        centre,
        radius: urdf
            .as_ref()
            .zip(urdf_link)
            .and_then(|(u, l)| u.link_radius.get(l).copied()),
    }
}

/// Mass, wheel radius, track and wheelbase, each known (and from where) or left to fill in.
fn vehicle_values(urdf: &Option<Urdf>, wheels: &[Wheel], base_frame: &str) -> [Value; 4] {
    let mass = match &urdf {
        Some(u) if u.links_with_mass > 0 => Value::known(
            u.mass_kg,
            format!(
                "the URDF's {} link masses summed; add the payload",
                u.links_with_mass
            ),
        ),
        _ => Value::unknown("the vehicle's mass (kg), with its usual payload"),
    };
    let radii: Vec<f64> = wheels.iter().filter_map(|w| w.radius).collect();
    let heights: Vec<f64> = wheels
        .iter()
        .filter_map(|w| w.centre.map(|c| c.z))
        .filter(|z| *z > 0.01)
        .collect();
    let radius = if !radii.is_empty() {
        Value::known(mean(&radii), "the URDF's wheel cylinders")
    } else if base_frame == "base_footprint" && heights.len() == wheels.len() && !heights.is_empty()
    {
        Value::known(
            mean(&heights),
            "the wheel centres' height above base_footprint; check it",
        )
    } else {
        Value::unknown("the wheels' rolling radius (m)")
    };
    let centres = |side: Side| -> Vec<Point3<f64>> {
        wheels
            .iter()
            .filter(|w| w.side == Some(side))
            .filter_map(|w| w.centre)
            .collect()
    };
    let (left, right) = (centres(Side::Left), centres(Side::Right));
    let origin = if urdf.is_some() {
        "the URDF"
    } else {
        "the tf tree"
    };
    let track = if !left.is_empty() && !right.is_empty() {
        let y = |c: &[Point3<f64>]| mean(&c.iter().map(|p| p.y).collect::<Vec<_>>());
        Value::known(
            (y(&left) - y(&right)).abs(),
            format!("the wheel centres in {origin}"),
        )
    } else {
        Value::unknown("the distance between the left and right wheel centres (m)")
    };
    let xs: Vec<f64> = wheels
        .iter()
        .filter_map(|w| w.centre.map(|c| c.x))
        .collect();
    let spread = xs.iter().cloned().fold(f64::NEG_INFINITY, f64::max)
        - xs.iter().cloned().fold(f64::INFINITY, f64::min);
    let wheelbase = if xs.len() == wheels.len() && spread > 0.02 {
        Value::known(spread, format!("the wheel centres in {origin}"))
    } else {
        Value::unknown("the distance between the front and rear axles (m)")
    };

    [mass, radius, track, wheelbase]
}

/// A topic found in the log, with what was seen on it.
type FoundTopic = Option<(String, TopicSeen)>;

/// The robot file's `[topics]`: each role's topic found in the log, else the default.
fn render_topics(
    t: &mut String,
    scan: &Scan,
    (image, image_raw, info): (&FoundTopic, &FoundTopic, Option<&String>),
    (imu, odom): (Option<&String>, Option<&String>),
    joint_topics: &[String],
) {
    let defaults = Topics::default();
    t.push_str("\n[topics]\n");
    let topic = |t: &mut String, key: &str, v: Option<&String>, default: &str| {
        let value = v.map_or(default, String::as_str);
        let note = if v.is_none() {
            "  # not in the log: the default"
        } else {
            ""
        };
        t.push_str(&format!("{key} = {}{note}\n", toml_str(value)));
    };
    let image_topic = image.as_ref().map(|(n, _)| n.clone()).or_else(|| {
        // only a raw camera: keep the compressed default beside it, as the robot file wants both
        image_raw
            .as_ref()
            .map(|(n, _)| format!("{}/compressed", n.trim_end_matches('/')))
    });
    topic(t, "image", image_topic.as_ref(), &defaults.image);
    let raw_topic = image_raw.as_ref().map(|(n, _)| n.clone()).or_else(|| {
        image
            .as_ref()
            .map(|(n, _)| n.strip_suffix("/compressed").unwrap_or(n).to_string())
    });
    topic(t, "image_raw", raw_topic.as_ref(), &defaults.image_raw);
    topic(t, "camera_info", info, &defaults.camera_info);
    let tfs = topics_of(scan, MsgType::TfMessage);
    let tf_static = tfs
        .iter()
        .find(|(n, _)| n.contains("static"))
        .map(|(n, _)| *n);
    let tf_dynamic = tfs
        .iter()
        .find(|(n, _)| !n.contains("static"))
        .map(|(n, _)| *n);
    topic(t, "tf_static", tf_static, &defaults.tf_static);
    topic(t, "tf", tf_dynamic, &defaults.tf);
    topic(t, "imu", imu, &defaults.imu);
    t.push_str(&format!(
        "joint_states = {}\n",
        match joint_topics {
            [one] => toml_str(one),
            many => format!(
                "[{}]",
                many.iter()
                    .map(|s| toml_str(s))
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        }
    ));
    topic(t, "odom", odom, &defaults.odom);
}

fn draft_from(scan: &Scan, path: &str) -> Draft {
    let mut found = Vec::new();
    let mut fill_in = Vec::new();
    let CameraTopics {
        image,
        image_raw,
        info,
        frame: camera_frame,
    } = find_camera(scan, &mut found);
    let (base_frame, chain) = find_chain(scan, &camera_frame, &mut found);
    let (imu, odom) = find_imu_odom(scan, &mut found);
    let (urdf, wheels, joint_topics) = find_wheels(scan, &base_frame, &mut found, &mut fill_in);
    let [mass, radius, track, wheelbase] = vehicle_values(&urdf, &wheels, &base_frame);
    // ---- the file
    let mut t = String::new();
    t.push_str(&format!(
        "# robot file drafted by `terramem robot` from {path}\n"
    ));
    t.push_str("# Check every value. FILL IN marks what the log could not tell: it reads nan, and the\n# file is refused, naming the field, until it is filled in.\n\n[vehicle]\n");
    let line = |t: &mut String, key: &str, v: &Value, fill: &mut Vec<String>| match v.value {
        Some(x) => t.push_str(&format!("{key} = {}  # from {}\n", fmt_f64(x), v.why)),
        None => {
            t.push_str(&format!("{key} = nan  # FILL IN: {}\n", v.why));
            fill.push(format!("vehicle.{key}: {}", v.why));
        }
    };
    line(&mut t, "mass_kg", &mass, &mut fill_in);
    line(&mut t, "wheel_radius_m", &radius, &mut fill_in);
    line(&mut t, "track_width_m", &track, &mut fill_in);
    line(&mut t, "wheelbase_m", &wheelbase, &mut fill_in);
    t.push_str(&format!(
        "wheel_joints = [{}]  # {}\n",
        wheels
            .iter()
            .map(|w| toml_str(&w.joint))
            .collect::<Vec<_>>()
            .join(", "),
        if wheels.is_empty() {
            "FILL IN: the driven wheels' JointState names".to_string()
        } else {
            format!(
                "sides: {}",
                wheels
                    .iter()
                    .map(|w| side_name(w.side))
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        }
    ));
    t.push_str(&format!(
        "tire_slip_constant = {TYPICAL_SLIP_CONSTANT}  # s0 of contract 3.3: a typical value (0.05 to 0.2); tune it for the tyres\n"
    ));
    t.push_str(&format!("base_frame = {}\n", toml_str(&base_frame)));
    match (&chain, &camera_frame) {
        (Some(c), _) => t.push_str(&format!(
            "\n# no [camera]: the log's tf tree chains {}\n",
            c.join(" -> ")
        )),
        (None, f) => {
            t.push_str(&format!(
                "\n[camera]  # the log's tf tree has no chain from {base_frame} to the camera's frame{}: measure the mounting\n",
                f.as_deref().map(|f| format!(" `{f}`")).unwrap_or_default()
            ));
            t.push_str("height_m = nan  # FILL IN: the camera's height above the ground (m)\n");
            t.push_str("pitch_deg = nan  # FILL IN: downward from horizontal (degrees)\n");
            t.push_str(&format!(
                "forward_m = nan  # FILL IN: the camera ahead of {base_frame} (m)\n"
            ));
            fill_in.push("camera.height_m, camera.pitch_deg, camera.forward_m: the camera's mounting (or record its transforms in /tf_static)".into());
        }
    }
    render_topics(
        &mut t,
        scan,
        (&image, &image_raw, info.as_ref()),
        (imu.as_ref(), odom.as_ref()),
        &joint_topics,
    );
    Draft {
        text: t,
        found,
        fill_in,
    }
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

/// A float as TOML writes it, to the millimetre or gram.
fn fmt_f64(x: f64) -> String {
    let r = (x * 1000.0).round() / 1000.0;
    if r.fract() == 0.0 {
        format!("{r:.1}")
    } else {
        format!("{r}")
    }
}

/// A TOML basic string.
fn toml_str(s: &str) -> String {
    toml::Value::String(s.to_string()).to_string()
}

impl Draft {
    /// The drafted robot, when nothing is left to fill in.
    pub fn robot(&self) -> Result<Robot, crate::robot::RobotError> {
        Robot::from_toml(&self.text, RobotSource::Builtin)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const URDF: &str = r#"<?xml version="1.0"?>
<robot name="husky">
  <link name="base_footprint"/>
  <link name="base_link"><inertial><mass value="33.455"/></inertial></link>
  <joint name="base_footprint_joint" type="fixed">
    <parent link="base_footprint"/><child link="base_link"/><origin xyz="0 0 0.13228" rpy="0 0 0"/>
  </joint>
  <link name="front_left_wheel_link">
    <inertial><mass value="2.637"/></inertial>
    <collision><geometry><cylinder radius="0.1651" length="0.1143"/></geometry></collision>
  </link>
  <joint name="front_left_wheel" type="continuous">
    <parent link="base_link"/><child link="front_left_wheel_link"/>
    <origin xyz="0.256 0.2854 0.03282" rpy="0 0 0"/>
  </joint>
</robot>"#;

    #[test]
    fn urdf_masses_poses_and_radii() {
        let u = parse_urdf(URDF).unwrap();
        assert!((u.mass_kg - (33.455 + 2.637)).abs() < 1e-9);
        assert_eq!(u.links_with_mass, 2);
        assert_eq!(u.joint_child["front_left_wheel"], "front_left_wheel_link");
        let p = u.link_pose["front_left_wheel_link"] * Point3::origin();
        assert!((p - Point3::new(0.256, 0.2854, 0.13228 + 0.03282)).norm() < 1e-12);
        assert_eq!(u.link_radius["front_left_wheel_link"], 0.1651);
        // a rotated joint moves its child's offset: yaw 90° maps x to y
        let rotated = URDF.replace(
            r#"<origin xyz="0 0 0.13228" rpy="0 0 0"/>"#,
            r#"<origin xyz="0 0 0" rpy="0 0 1.5707963267948966"/>"#,
        );
        let u = parse_urdf(&rotated).unwrap();
        let p = u.link_pose["front_left_wheel_link"] * Point3::origin();
        assert!(
            (p - Point3::new(-0.2854, 0.256, 0.03282)).norm() < 1e-9,
            "{p}"
        );
        assert!(parse_urdf("<robot").unwrap_err().contains("not valid XML"));
        assert!(parse_urdf("<sdf/>").unwrap_err().contains("<robot>"));
    }

    #[test]
    fn namespaces_and_depth() {
        assert_eq!(
            camera_namespace("/camera/color/image_raw/compressed"),
            "/camera/color"
        );
        assert_eq!(camera_namespace("/camera/color/image_raw"), "/camera/color");
        assert!(is_depth("/camera/depth/image_rect_raw", None));
        assert!(is_depth("/cam/x", Some("16UC1; compressedDepth png")));
        assert!(!is_depth(
            "/camera/color/image_raw",
            Some("rgb8; jpeg compressed bgr8")
        ));
        assert!(
            camera_rank("/camera/color/image_raw") < camera_rank("/camera/infra1/image_rect_raw")
        );
    }
}
