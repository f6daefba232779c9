//! `terramem inspect`: what a log holds (topics, types, counts, rates, times) and whether it
//! satisfies each role of the contract, or what is missing or wrong.

use super::msg::MsgType;
use super::reader::MergedReader;
use super::{
    decode_event, open_sources, resolve_robot, role_of, LogError, LogEvent, Problem, Role,
};
use crate::robot::Robot;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::Path;

/// One topic's summary.
#[derive(Debug, Clone, Serialize)]
pub struct TopicReport {
    pub topic: String,
    pub schema: String,
    pub message_encoding: String,
    pub role: Option<Role>,
    pub messages: u64,
    pub rate_hz: Option<f64>,
    pub first_ns: u64,
    pub last_ns: u64,
    pub bytes: u64,
    /// Skipped messages by problem.
    pub problems: BTreeMap<String, u64>,
}

/// Whether a role is satisfied.
#[derive(Debug, Clone, Serialize)]
pub struct RoleReport {
    pub role: Role,
    pub required: bool,
    pub ok: bool,
    pub detail: String,
}

/// How the log is stored.
#[derive(Debug, Clone, Serialize)]
pub struct StorageReport {
    pub storage: super::reader::Storage,
    /// rosbag2's `compression_mode` (zstd).
    pub compression: super::db3::Compression,
    /// `metadata.yaml`'s version, for a rosbag2 folder.
    pub metadata_version: Option<u32>,
    /// The storage files, in reading order.
    pub files: Vec<String>,
    pub bytes: u64,
}

impl StorageReport {
    fn of(path: &str) -> Result<Self, LogError> {
        let bag = super::storage_of(path)?;
        Ok(Self {
            storage: bag.storage,
            compression: bag.compression,
            metadata_version: bag.version,
            bytes: bag
                .files
                .iter()
                .filter_map(|f| std::fs::metadata(f).ok())
                .map(|m| m.len())
                .sum(),
            files: bag.files.iter().map(|f| f.display().to_string()).collect(),
        })
    }

    /// One line for people: `sqlite3, 2 files, 41.2 MB, zstd per message, metadata v5`.
    pub fn text(&self) -> String {
        let mut s = match self.storage {
            super::reader::Storage::Mcap => "mcap".to_string(),
            super::reader::Storage::Sqlite3 => "sqlite3".to_string(),
        };
        if self.files.len() != 1 {
            s.push_str(&format!(", {} files", self.files.len()));
        }
        if self.bytes > 0 {
            s.push_str(&format!(", {:.1} MB", self.bytes as f64 / 1e6));
        }
        match self.compression {
            super::db3::Compression::None => {}
            super::db3::Compression::Message => s.push_str(", zstd per message"),
            super::db3::Compression::File => s.push_str(", zstd per file"),
        }
        if let Some(v) = self.metadata_version {
            s.push_str(&format!(", metadata.yaml version {v}"));
        }
        s
    }
}

/// The whole report.
#[derive(Debug, Clone, Serialize)]
pub struct InspectReport {
    pub path: String,
    /// `None` for standard input.
    pub storage: Option<StorageReport>,
    pub robot: Option<String>,
    pub topics: Vec<TopicReport>,
    pub duration_s: f64,
    pub roles: Vec<RoleReport>,
    /// The error that ended reading early, if any (what came before it is reported).
    pub error: Option<String>,
}

#[derive(Default)]
struct RoleFacts {
    image_size: Option<(u32, u32)>,
    info_size: Option<(u32, u32)>,
    info_k_ok: Option<bool>,
    tf_frames: std::collections::BTreeSet<(String, String)>,
    /// Every joint name the wheel topics carry, in order of first appearance.
    joint_names: Vec<String>,
    wheel_messages_decoded: bool,
}

/// Reads the whole log and reports. A broken file still gives the report of what was read
/// before the break, with the error in `error`.
pub fn inspect(path: &str, robot_file: Option<&Path>) -> Result<InspectReport, LogError> {
    let storage = if path == "-" {
        None
    } else {
        Some(StorageReport::of(path)?)
    };
    let mut reader = MergedReader::new(open_sources(path, Default::default())?);
    let robot: Option<(Robot, String)> = match resolve_robot(path, robot_file, &mut reader) {
        Ok((r, src)) => Some((r, src.to_string())),
        Err(LogError::NoRobot { .. }) => None,
        Err(e @ LogError::Mcap { .. }) => {
            return Ok(InspectReport {
                path: path.into(),
                storage,
                robot: None,
                topics: vec![],
                duration_s: 0.0,
                roles: vec![],
                error: Some(e.to_string()),
            })
        }
        Err(e) => return Err(e),
    };
    let mut topics: BTreeMap<String, TopicReport> = BTreeMap::new();
    let mut facts = RoleFacts::default();
    let mut error = None;
    loop {
        let raw = match reader.next_message() {
            Ok(Some(raw)) => raw,
            Ok(None) => break,
            Err(e) => {
                error = Some(e.to_string());
                break;
            }
        };
        let role = robot
            .as_ref()
            .and_then(|(r, _)| role_of(&raw.channel.topic, r));
        let t = topics
            .entry(raw.channel.topic.to_string())
            .or_insert_with(|| TopicReport {
                topic: raw.channel.topic.to_string(),
                schema: raw.channel.schema_name.to_string(),
                message_encoding: raw.channel.message_encoding.to_string(),
                role,
                messages: 0,
                rate_hz: None,
                first_ns: raw.log_time_ns,
                last_ns: raw.log_time_ns,
                bytes: 0,
                problems: BTreeMap::new(),
            });
        t.messages += 1;
        t.bytes += raw.data.len() as u64;
        if raw.log_time_ns < t.last_ns {
            *t.problems
                .entry(Problem::Backwards.to_string())
                .or_default() += 1;
            continue;
        }
        t.last_ns = raw.log_time_ns;
        let Some((robot, _)) = &robot else { continue };
        if role.is_none() {
            continue;
        }
        if let Err(p) = note_facts(&raw, robot, role, &mut facts) {
            *t.problems.entry(p.to_string()).or_default() += 1;
        }
    }
    let mut topics: Vec<TopicReport> = topics.into_values().collect();
    for t in &mut topics {
        if t.messages > 1 && t.last_ns > t.first_ns {
            t.rate_hz = Some((t.messages - 1) as f64 / ((t.last_ns - t.first_ns) as f64 * 1e-9));
        }
    }
    let first = topics.iter().map(|t| t.first_ns).min().unwrap_or(0);
    let last = topics.iter().map(|t| t.last_ns).max().unwrap_or(0);
    let roles = match &robot {
        Some((r, _)) => role_reports(r, &topics, &facts),
        None => Role::ALL
            .into_iter()
            .map(|role| RoleReport {
                role,
                required: role.required(),
                ok: false,
                detail: "unknown: no robot file (pass --robot FILE)".into(),
            })
            .collect(),
    };
    Ok(InspectReport {
        path: path.into(),
        storage,
        robot: robot.map(|(_, s)| s),
        topics,
        duration_s: last.saturating_sub(first) as f64 * 1e-9,
        roles,
        error,
    })
}

/// What one message of a role tells the role checks (image and camera_info sizes, tf frames,
/// wheel joint names), or the problem decoding it.
fn note_facts(
    raw: &super::RawMessage,
    robot: &Robot,
    role: Option<Role>,
    facts: &mut RoleFacts,
) -> Result<(), Problem> {
    // Joint names are looked at before decoding, so a missing joint is reported by name;
    // drivers split the wheels over several messages and topics, so all are collected.
    if role == Some(Role::Wheels) {
        if let Ok(js) = super::msg::JointState::decode(&raw.data) {
            facts.wheel_messages_decoded = true;
            for n in js.name {
                if !facts.joint_names.contains(&n) {
                    facts.joint_names.push(n);
                }
            }
        }
    }
    match decode_event(raw, robot) {
        Ok(Some(LogEvent::Image(img))) => {
            if facts.image_size.is_none() {
                facts.image_size = image_size(&img);
            }
        }
        Ok(Some(LogEvent::CameraInfo { info, .. })) => {
            facts.info_size.get_or_insert((info.width, info.height));
            facts.info_k_ok.get_or_insert(
                info.k[0] > 0.0 && info.k[4] > 0.0 && info.k.iter().all(|k| k.is_finite()),
            );
        }
        Ok(Some(LogEvent::Tf { tf, .. })) => {
            for tr in tf.transforms {
                facts
                    .tf_frames
                    .insert((tr.header.frame_id, tr.child_frame_id));
            }
        }
        Ok(_) => {}
        Err(p) => return Err(p),
    }
    Ok(())
}

fn image_size(img: &super::ImageMsg) -> Option<(u32, u32)> {
    match img.kind {
        super::ImageKind::Compressed => {
            let c = img.compressed().ok()?;
            let r = image::ImageReader::new(std::io::Cursor::new(c.data))
                .with_guessed_format()
                .ok()?;
            r.into_dimensions().ok()
        }
        super::ImageKind::Raw => {
            let raw = super::msg::Image::decode(&img.payload).ok()?;
            Some((raw.width, raw.height))
        }
    }
}

fn role_reports(robot: &Robot, topics: &[TopicReport], facts: &RoleFacts) -> Vec<RoleReport> {
    Role::ALL
        .into_iter()
        .map(|role| {
            let mine: Vec<&TopicReport> = topics.iter().filter(|t| t.role == Some(role)).collect();
            let (ok, detail) = role_detail(robot, role, &mine, facts);
            RoleReport {
                role,
                required: role.required(),
                ok,
                detail,
            }
        })
        .collect()
}

fn role_detail(
    robot: &Robot,
    role: Role,
    mine: &[&TopicReport],
    facts: &RoleFacts,
) -> (bool, String) {
    let Some(t) = mine.first() else {
        let topic = match role {
            Role::Camera => format!("{} or {}", robot.topics.image, robot.topics.image_raw),
            Role::CameraInfo => robot.topics.camera_info.clone(),
            Role::Tf => robot.topics.tf_static.clone(),
            Role::Imu => robot.topics.imu.clone(),
            Role::Wheels => robot.topics.joint_states.join(" or "),
            Role::Odom => robot.topics.odom.clone(),
        };
        let fallback = match role {
            Role::CameraInfo => "; intrinsics cannot be known",
            Role::Tf => "; the robot file's [camera] mounting will be used",
            _ => "",
        };
        return (false, format!("missing: no topic {topic}{fallback}"));
    };
    let accepted = MsgType::from_schema_name(&t.schema).is_some_and(|ty| role.accepts(ty));
    if !accepted {
        return (
            false,
            format!("wrong type: {} carries `{}`", t.topic, t.schema),
        );
    }
    if t.message_encoding != "cdr" {
        return (
            false,
            format!(
                "wrong encoding: {} is `{}`, not cdr",
                t.topic, t.message_encoding
            ),
        );
    }
    let skipped: u64 = t.problems.values().sum();
    let mut notes = vec![format!("{} ({} messages", t.topic, t.messages)];
    if let Some(hz) = t.rate_hz {
        notes.push(format!(", {hz:.1} Hz"));
    }
    notes.push(")".into());
    if skipped > 0 {
        let list: Vec<String> = t
            .problems
            .iter()
            .map(|(p, n)| format!("{n} × {p}"))
            .collect();
        notes.push(format!("; skipped {}", list.join(", ")));
    }
    let mut ok = skipped < t.messages;
    match role {
        Role::Wheels if facts.wheel_messages_decoded => {
            let names = &facts.joint_names;
            let missing: Vec<&String> = robot
                .vehicle
                .wheel_joints
                .iter()
                .filter(|j| !names.contains(j))
                .collect();
            if !missing.is_empty() {
                ok = false;
                notes.push(format!(
                    "; wheel joint(s) {} missing from JointState, which names {}",
                    missing
                        .iter()
                        .map(|s| format!("`{s}`"))
                        .collect::<Vec<_>>()
                        .join(", "),
                    names.join(", ")
                ));
            }
        }
        Role::CameraInfo => {
            if facts.info_k_ok == Some(false) {
                ok = false;
                notes.push("; K has no valid focal length".into());
            }
            if let (Some(info), Some(img)) = (facts.info_size, facts.image_size) {
                if info != img {
                    ok = false;
                    notes.push(format!(
                        "; size {}×{} does not match the images' {}×{}",
                        info.0, info.1, img.0, img.1
                    ));
                }
            }
        }
        Role::Tf => {
            // Whether the links chain the base frame to the camera is the geometry check's
            // (`terramem inspect` runs it after this report): here, what the tree holds.
            let mut frames: Vec<&str> = facts
                .tf_frames
                .iter()
                .flat_map(|(p, c)| [p.as_str(), c.as_str()])
                .collect();
            frames.sort_unstable();
            frames.dedup();
            notes.push(format!(
                "; {} links between {} frames",
                facts.tf_frames.len(),
                frames.len()
            ));
        }
        Role::Camera => {
            if let Some((w, h)) = facts.image_size {
                notes.push(format!("; {w}×{h}"));
            }
        }
        _ => {}
    }
    (ok, notes.concat())
}

fn fmt_time(ns: u64) -> String {
    format!("{:.3}", ns as f64 * 1e-9)
}

/// The human-readable form of a report.
pub fn render_text(r: &InspectReport) -> String {
    let mut s = String::new();
    s.push_str(&format!("log: {}\n", r.path));
    if let Some(st) = &r.storage {
        s.push_str(&format!("storage: {}\n", st.text()));
    }
    s.push_str(&format!(
        "robot: {}\n",
        r.robot.as_deref().unwrap_or("none (pass --robot FILE)")
    ));
    s.push_str(&format!("duration: {:.2} s\n\n", r.duration_s));
    s.push_str(&format!(
        "{:<32} {:<34} {:<6} {:>8} {:>8} {:>16} {:>16} {:>9}\n",
        "topic", "type", "enc", "count", "Hz", "first (s)", "last (s)", "dur (s)"
    ));
    for t in &r.topics {
        s.push_str(&format!(
            "{:<32} {:<34} {:<6} {:>8} {:>8} {:>16} {:>16} {:>9.2}\n",
            t.topic,
            t.schema,
            t.message_encoding,
            t.messages,
            t.rate_hz.map_or("-".into(), |h| format!("{h:.1}")),
            fmt_time(t.first_ns),
            fmt_time(t.last_ns),
            (t.last_ns - t.first_ns) as f64 * 1e-9
        ));
        for (p, n) in &t.problems {
            s.push_str(&format!("    skipped {n} × {p}\n"));
        }
    }
    s.push_str("\nroles:\n");
    for role in &r.roles {
        let mark = if role.ok {
            "ok"
        } else if role.required {
            "MISSING/WRONG"
        } else {
            "warning"
        };
        s.push_str(&format!(
            "  {:<12} {:<14} {}\n",
            role.role.name(),
            mark,
            role.detail
        ));
    }
    if let Some(e) = &r.error {
        s.push_str(&format!("\nreading stopped early: {e}\n"));
    }
    s
}
