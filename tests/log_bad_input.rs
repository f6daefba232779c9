//! Bad input of every kind the log reader meets: each ends in a clear error (naming the
//! problem and the file, offset or topic) or is counted and skipped, never a panic.

mod log_common;

use log_common::*;
use std::sync::Arc;
use terramem::log::cdr::CdrWriter;
use terramem::log::inspect::{inspect, InspectReport};
use terramem::log::msg::{CompressedImage, Header, Image, Imu, JointState, MsgType, Odometry};
use terramem::log::{
    raw_to_rgb, Drive, DriveOptions, ImageKind, ImageMsg, LogError, LogEvent, Role,
};
use terramem::robot::RobotError;

/// Reads a drive to its end: (events by kind name, the error that ended it).
fn read_all(drive: &mut Drive) -> (Vec<LogEvent>, Option<LogError>) {
    let mut events = Vec::new();
    loop {
        match drive.next_event() {
            Ok(Some(e)) => events.push(e),
            Ok(None) => return (events, None),
            Err(e) => return (events, Some(e)),
        }
    }
}

fn open(path: &std::path::Path) -> Drive {
    Drive::open(path.to_str().unwrap(), &DriveOptions::default()).unwrap()
}

fn kind(e: &LogEvent) -> &'static str {
    match e {
        LogEvent::Image(_) => "image",
        LogEvent::CameraInfo { .. } => "camera_info",
        LogEvent::Tf { .. } => "tf",
        LogEvent::Imu { .. } => "imu",
        LogEvent::Wheels { .. } => "wheels",
        LogEvent::Odom { .. } => "odom",
    }
}

fn count(events: &[LogEvent], k: &str) -> usize {
    events.iter().filter(|e| kind(e) == k).count()
}

fn role(r: &InspectReport, role: Role) -> &terramem::log::inspect::RoleReport {
    r.roles.iter().find(|x| x.role == role).unwrap()
}

fn topic<'a>(r: &'a InspectReport, t: &str) -> &'a terramem::log::inspect::TopicReport {
    r.topics.iter().find(|x| x.topic == t).unwrap()
}

/// A fixture drive written to a temp file.
fn fixture(
    dir: &tempfile::TempDir,
    name: &str,
    msgs: &[Msg],
    layout: &Layout,
) -> std::path::PathBuf {
    save(dir.path(), name, &mcap_bytes(msgs, layout))
}

#[test]
fn truncated_file_reads_up_to_the_cut_then_says_so() {
    let full = std::fs::read(simulated()).unwrap();
    let mut whole = open(simulated());
    let (all, err) = read_all(&mut whole);
    assert!(err.is_none());
    let dir = tempfile::tempdir().unwrap();
    let cut = save(dir.path(), "cut.mcap", &full[..full.len() * 6 / 10]);

    let mut drive = open(&cut);
    let (events, err) = read_all(&mut drive);
    let err = err.expect("a truncated file must end in an error");
    assert!(
        events.len() > all.len() / 3 && events.len() < all.len(),
        "{} of {} events before the cut",
        events.len(),
        all.len()
    );
    // What was read is exactly the start of the whole drive.
    for (a, b) in events.iter().zip(&all) {
        assert_eq!((kind(a), a.t_ns()), (kind(b), b.t_ns()));
    }
    let LogError::Mcap {
        messages_read,
        offset,
        ..
    } = &err
    else {
        panic!("expected LogError::Mcap, got {err:?}");
    };
    // Every message read came out: none is lost with the error.
    assert_eq!(*messages_read, events.len() as u64);
    assert!(*offset <= (full.len() * 6 / 10) as u64 && *offset > 0);
    let msg = err.to_string();
    for needle in [
        "cut.mcap",
        "truncated",
        "cut short",
        &format!("after {messages_read} messages"),
    ] {
        assert!(msg.contains(needle), "`{needle}` not in: {msg}");
    }

    let report = inspect(cut.to_str().unwrap(), None).unwrap();
    let e = report.error.as_deref().expect("inspect reports the error");
    assert!(e.contains("truncated"), "{e}");
    let counted: u64 = report.topics.iter().map(|t| t.messages).sum();
    assert_eq!(counted, *messages_read);
    assert!(topic(&report, "/imu/data").messages > 50);
    assert!(report.robot.is_some());
}

#[test]
fn truncated_multi_chunk_file_loses_nothing_before_the_cut() {
    // many small chunks: the complete ones are CRC-checked, the cut one is recovered (its
    // records can be read up to the break because it is not compressed)
    let layout = Layout {
        chunk_size: Some(4096),
        compression: None,
        ..Layout::default()
    };
    let full = mcap_bytes(&drive(3.0), &layout);
    let dir = tempfile::tempdir().unwrap();
    let whole = save(dir.path(), "whole.mcap", &full);
    let (all, err) = read_all(&mut open(&whole));
    assert!(err.is_none(), "{err:?}");
    // every message of this fixture becomes one event
    let stream_messages = |bytes: &[u8]| {
        mcap::MessageStream::new(bytes)
            .unwrap()
            .take_while(Result::is_ok)
            .count()
    };
    assert_eq!(stream_messages(&full), all.len());
    for frac in [0.35, 0.5, 0.7] {
        let cut_at = (full.len() as f64 * frac) as usize;
        let cut = save(dir.path(), "cut.mcap", &full[..cut_at]);
        let (events, err) = read_all(&mut open(&cut));
        let err = err.expect("a truncated file must end in an error");
        assert!(err.to_string().contains("truncated"), "{err}");
        assert!(
            !events.is_empty() && events.len() <= all.len(),
            "cut at {frac}: {} of {} events ({} bytes): {err}",
            events.len(),
            all.len(),
            full.len()
        );
        // in order, none twice, none skipped: exactly the start of the whole drive
        for (a, b) in events.iter().zip(&all) {
            assert_eq!((kind(a), a.t_ns()), (kind(b), b.t_ns()));
        }
        // the messages of the cut chunk came out too: as many as the mcap crate's own
        // reader (which does not check CRCs) finds before the break
        assert_eq!(
            events.len(),
            stream_messages(&full[..cut_at]),
            "cut at {frac}"
        );
    }
}

#[test]
fn bad_chunk_crc_is_reported_as_corruption() {
    let mut msgs = drive(1.0);
    // A message whose payload holds a value found nowhere else in the file.
    let marker = 12345.678_f64;
    msgs.insert(50, imu(T0 + 505_000_000, [0.0, marker, 9.81]));
    let layout = Layout {
        compression: None,
        ..Layout::default()
    };
    let mut bytes = mcap_bytes(&msgs, &layout);
    let at = find(&bytes, &marker.to_le_bytes()).unwrap();
    bytes[at + 3] ^= 0x40;
    let dir = tempfile::tempdir().unwrap();
    let path = save(dir.path(), "crc.mcap", &bytes);
    let mut drive = open(&path);
    let (events, err) = read_all(&mut drive);
    let err = err.expect("a bad CRC must end in an error");
    // The bad chunk's messages never come out: the CRC is checked before any is yielded,
    // so the flipped value (and everything else in that chunk) is not passed on as data.
    let corrupted = events.iter().any(|e| match e {
        LogEvent::Imu {
            linear_acceleration,
            ..
        } => (linear_acceleration[1] - marker).abs() < 0.01 * marker,
        _ => false,
    });
    assert!(!corrupted, "a message from the corrupt chunk was yielded");
    let LogError::Mcap { messages_read, .. } = &err else {
        panic!("expected LogError::Mcap, got {err:?}");
    };
    assert_eq!(*messages_read, events.len() as u64);
    assert!(
        matches!(
            &err,
            LogError::Mcap {
                source: mcap::McapError::BadChunkCrc { .. },
                ..
            }
        ),
        "{err:?}"
    );
    let msg = err.to_string();
    assert!(msg.contains("corrupt") && msg.contains("crc.mcap"), "{msg}");
    let report = inspect(path.to_str().unwrap(), None).unwrap();
    assert!(report.error.unwrap().contains("corrupt"));
}

#[test]
fn unknown_compression_tells_to_recompress() {
    let mut bytes = std::fs::read(simulated()).unwrap();
    let n = replace_all(&mut bytes, b"\x04\x00\x00\x00zstd", b"\x04\x00\x00\x00zzzz");
    assert!(n >= 1);
    let dir = tempfile::tempdir().unwrap();
    let path = save(dir.path(), "zzzz.mcap", &bytes);
    let mut drive = open(&path);
    let (events, err) = read_all(&mut drive);
    assert!(events.is_empty());
    let err = err.expect("unknown compression must end in an error");
    assert!(matches!(
        &err,
        LogError::Mcap {
            source: mcap::McapError::UnsupportedCompression(c),
            ..
        } if c == "zzzz"
    ));
    let msg = err.to_string();
    for needle in ["zzzz", "re-compress", "zzzz.mcap"] {
        assert!(msg.contains(needle), "`{needle}` not in: {msg}");
    }
}

#[test]
fn message_encoding_we_do_not_read_is_skipped_and_reported() {
    let mut msgs = drive(1.0);
    for m in &mut msgs {
        if m.topic == "/imu/data" {
            m.encoding = "protobuf".into();
        }
    }
    let dir = tempfile::tempdir().unwrap();
    let path = fixture(&dir, "proto.mcap", &msgs, &Layout::default());
    let mut drive = open(&path);
    let (events, err) = read_all(&mut drive);
    assert!(err.is_none());
    assert_eq!(count(&events, "imu"), 0);
    assert_eq!(count(&events, "odom"), 50);
    let c = &drive.counts()["/imu/data"];
    assert_eq!(c.messages, 100);
    assert_eq!(c.problems.len(), 1);
    let (problem, n) = c.problems.iter().next().unwrap();
    assert_eq!(*n, 100);
    assert!(problem.contains("protobuf"), "{problem}");
    let e = drive.check_roles().unwrap_err().to_string();
    assert!(e.contains("/imu/data") && e.contains("protobuf"), "{e}");

    let report = inspect(path.to_str().unwrap(), None).unwrap();
    let imu = role(&report, Role::Imu);
    assert!(!imu.ok);
    assert!(
        imu.detail.contains("wrong encoding") && imu.detail.contains("protobuf"),
        "{}",
        imu.detail
    );
    assert!(role(&report, Role::Odom).ok);
}

#[test]
fn schema_we_do_not_read_is_skipped_and_reported() {
    let mut msgs = drive(1.0);
    for m in &mut msgs {
        if m.topic == "/imu/data" {
            m.schema = "std_msgs/msg/String".into();
        }
    }
    let dir = tempfile::tempdir().unwrap();
    let path = fixture(&dir, "string.mcap", &msgs, &Layout::default());
    let mut drive = open(&path);
    let (events, _) = read_all(&mut drive);
    assert_eq!(count(&events, "imu"), 0);
    let c = &drive.counts()["/imu/data"];
    let (problem, n) = c.problems.iter().next().unwrap();
    assert_eq!(*n, 100);
    assert!(
        problem.contains("std_msgs/msg/String") && problem.contains("imu"),
        "{problem}"
    );
    let report = inspect(path.to_str().unwrap(), None).unwrap();
    let imu = role(&report, Role::Imu);
    assert!(!imu.ok);
    assert!(
        imu.detail.contains("wrong type") && imu.detail.contains("std_msgs/msg/String"),
        "{}",
        imu.detail
    );
}

#[test]
fn short_and_absurd_joint_states_are_counted_not_fatal() {
    let mut msgs = drive(1.0);
    let mut spoiled = 0;
    for m in msgs.iter_mut().filter(|m| m.topic == "/joint_states") {
        spoiled += 1;
        match spoiled {
            // cut short
            1 => m.payload.truncate(m.payload.len() - 5),
            2 => m.payload.truncate(3),
            // a name list claiming u32::MAX entries
            3 => {
                let mut w = CdrWriter::new(true);
                w.i32(1);
                w.u32(0);
                w.string("");
                w.u32(u32::MAX);
                m.payload = w.finish();
            }
            _ => break,
        }
    }
    let dir = tempfile::tempdir().unwrap();
    let path = fixture(&dir, "js.mcap", &msgs, &Layout::default());
    let mut drive = open(&path);
    let (events, err) = read_all(&mut drive);
    assert!(err.is_none());
    assert_eq!(count(&events, "wheels"), 50 - 3);
    let c = &drive.counts()["/joint_states"];
    assert_eq!(c.messages, 50);
    assert_eq!(c.problems.values().sum::<u64>(), 3);
    let keys: Vec<&String> = c.problems.keys().collect();
    assert!(
        keys.iter().all(|k| k.starts_with("undecodable CDR")),
        "{keys:?}"
    );
    // The count of `name` sits at payload offset 20: header 4 + stamp 8 + frame_id 5,
    // aligned to 4.
    assert!(
        keys.iter()
            .any(|k| k.contains("4294967295") && k.contains("`name` at offset 20")),
        "{keys:?}"
    );
    assert!(
        keys.iter()
            .any(|k| k.contains("shorter than the 4-byte encapsulation header")),
        "{keys:?}"
    );
    assert!(keys.iter().any(|k| k.contains("`effort`")), "{keys:?}");
    drive.check_roles().unwrap();
    let report = inspect(path.to_str().unwrap(), None).unwrap();
    let w = role(&report, Role::Wheels);
    assert!(w.ok, "{}", w.detail);
    assert!(w.detail.contains("skipped"), "{}", w.detail);
    assert_eq!(
        topic(&report, "/joint_states")
            .problems
            .values()
            .sum::<u64>(),
        3
    );
}

fn raw_image(encoding: &str, width: u32, height: u32, step: u32, data: &[u8]) -> Vec<u8> {
    Image {
        header: Header::default(),
        height,
        width,
        encoding: encoding.into(),
        is_bigendian: 0,
        step,
        data,
    }
    .encode()
}

#[test]
fn raw_image_with_wrong_size_or_encoding_is_counted() {
    let good = vec![7u8; 8 * 4 * 3];
    let mut msgs: Vec<Msg> = drive(1.0)
        .into_iter()
        .filter(|m| m.topic != "/camera/image_raw/compressed")
        .collect();
    for k in 0..10u64 {
        let t = T0 + k * 100_000_000 + 1;
        let payload = match k {
            3 => raw_image("rgb8", 8, 4, 24, &good[..95]),
            5 => raw_image("nv12", 8, 4, 16, &good[..64]),
            _ => raw_image("rgb8", 8, 4, 24, &good),
        };
        msgs.push(Msg::cdr("/camera/image_raw", MsgType::Image, t, payload));
    }
    msgs.sort_by_key(|m| m.t_ns);
    let dir = tempfile::tempdir().unwrap();
    let path = fixture(&dir, "raw.mcap", &msgs, &Layout::default());
    let mut drive = open(&path);
    let (events, err) = read_all(&mut drive);
    assert!(err.is_none());
    assert_eq!(count(&events, "image"), 8);
    for e in &events {
        if let LogEvent::Image(img) = e {
            assert_eq!(img.kind, ImageKind::Raw);
            let rgb = img.decode().unwrap();
            assert_eq!(rgb.dimensions(), (8, 4));
            assert_eq!(rgb.get_pixel(7, 3).0, [7, 7, 7]);
        }
    }
    let c = &drive.counts()["/camera/image_raw"];
    assert_eq!(c.problems.len(), 2, "{:?}", c.problems);
    assert!(c
        .problems
        .keys()
        .any(|k| k.starts_with("bad image") && k.contains("95") && k.contains("96")));
    assert!(c
        .problems
        .keys()
        .any(|k| k.contains("nv12") && k.contains("mono8")));
    let report = inspect(path.to_str().unwrap(), None).unwrap();
    assert_eq!(
        topic(&report, "/camera/image_raw")
            .problems
            .values()
            .sum::<u64>(),
        2
    );
    assert!(role(&report, Role::Camera).ok);
}

#[test]
fn image_decoders_name_what_is_wrong() {
    let data = vec![1u8; 95];
    let raw = Image {
        header: Header::default(),
        height: 4,
        width: 8,
        encoding: "rgb8".into(),
        is_bigendian: 0,
        step: 24,
        data: &data,
    };
    let e = raw_to_rgb(&raw).unwrap_err();
    assert!(e.contains("95") && e.contains("96"), "{e}");
    let msg = ImageMsg {
        frame_id: "camera_optical_frame".into(),
        t_ns: 42,
        topic: Arc::from("/camera/image_raw"),
        kind: ImageKind::Raw,
        payload: raw.encode(),
    };
    let e = msg.decode().unwrap_err().to_string();
    assert!(
        e.contains("95") && e.contains("96") && e.contains("/camera/image_raw") && e.contains("42"),
        "{e}"
    );

    let yuv = Image {
        encoding: "nv12".into(),
        step: 16,
        data: &data[..64],
        ..raw.clone()
    };
    let e = raw_to_rgb(&yuv).unwrap_err();
    for enc in [
        "nv12",
        "rgb8",
        "bgr8",
        "rgba8",
        "bgra8",
        "mono8",
        "bayer_rggb8",
        "yuv422",
    ] {
        assert!(e.contains(enc), "`{enc}` not in: {e}");
    }
    // Step shorter than a row.
    let narrow = Image {
        step: 10,
        data: &data[..40],
        ..raw.clone()
    };
    assert!(raw_to_rgb(&narrow).unwrap_err().contains("step 10"));

    let tiff = CompressedImage {
        header: Header::default(),
        format: "tiff".into(),
        data: jpeg(),
    };
    let msg = ImageMsg {
        frame_id: "camera_optical_frame".into(),
        t_ns: 7,
        topic: Arc::from("/cam"),
        kind: ImageKind::Compressed,
        payload: tiff.encode(),
    };
    let e = msg.decode().unwrap_err().to_string();
    assert!(
        e.contains("tiff") && e.contains("jpeg") && e.contains("/cam"),
        "{e}"
    );
    // A JPEG label on bytes that are not a JPEG.
    let junk = CompressedImage {
        header: Header::default(),
        format: "jpeg".into(),
        data: &[1, 2, 3],
    };
    let msg = ImageMsg {
        frame_id: "camera_optical_frame".into(),
        payload: junk.encode(),
        ..msg
    };
    assert!(msg.decode().is_err());
}

#[test]
fn compressed_image_with_unknown_format_is_counted() {
    let mut msgs = drive(1.0);
    let mut n = 0;
    for m in msgs
        .iter_mut()
        .filter(|m| m.topic == "/camera/image_raw/compressed")
        .take(2)
    {
        *m = camera(m.t_ns, "tiff");
        n += 1;
    }
    assert_eq!(n, 2);
    let dir = tempfile::tempdir().unwrap();
    let path = fixture(&dir, "tiff.mcap", &msgs, &Layout::default());
    let mut drive = open(&path);
    let (events, _) = read_all(&mut drive);
    assert_eq!(count(&events, "image"), 8);
    let c = &drive.counts()["/camera/image_raw/compressed"];
    assert_eq!(
        c.problems
            .iter()
            .map(|(k, v)| (k.contains("tiff"), *v))
            .collect::<Vec<_>>(),
        vec![(true, 2)]
    );
}

#[test]
fn non_finite_readings_are_counted_and_skipped() {
    let mut msgs = drive(1.0);
    let mut imu_n = 0;
    let mut js_n = 0;
    let mut odom_n = 0;
    for m in &mut msgs {
        match m.topic.as_str() {
            "/imu/data" if imu_n < 4 => {
                imu_n += 1;
                // the last: finite, and beyond any vehicle (a damaged payload)
                let v = [f64::NAN, f64::INFINITY, f64::NEG_INFINITY, 1e300][imu_n - 1];
                *m = imu(m.t_ns, [0.0, v, 9.81]);
            }
            "/joint_states" if js_n < 2 => {
                js_n += 1;
                let mut js = JointState::decode(&m.payload).unwrap();
                js.effort[js_n] = f64::NAN;
                m.payload = js.encode();
            }
            "/odom" if odom_n < 1 => {
                odom_n += 1;
                let mut o = Odometry::decode(&m.payload).unwrap();
                o.position[1] = f64::INFINITY;
                m.payload = o.encode();
            }
            _ => {}
        }
    }
    // A NaN in a field the reader does not use (orientation covariance) is not a problem.
    let mut spare = Imu::decode(&imu(T0, [0.0; 3]).payload).unwrap();
    spare.orientation_covariance[0] = f64::NAN;
    let last = msgs.iter().rposition(|m| m.topic == "/imu/data").unwrap();
    msgs[last].payload = spare.encode();
    let dir = tempfile::tempdir().unwrap();
    let path = fixture(&dir, "nan.mcap", &msgs, &Layout::default());
    let mut drive = open(&path);
    let (events, _) = read_all(&mut drive);
    assert_eq!(count(&events, "imu"), 96);
    assert_eq!(count(&events, "wheels"), 48);
    assert_eq!(count(&events, "odom"), 49);
    for e in &events {
        match e {
            LogEvent::Imu {
                linear_acceleration,
                angular_velocity,
                ..
            } => assert!(linear_acceleration
                .iter()
                .chain(angular_velocity)
                .all(|x| x.is_finite())),
            LogEvent::Wheels {
                velocity, effort, ..
            } => {
                assert!(velocity.iter().chain(effort).all(|x| x.is_finite()))
            }
            _ => {}
        }
    }
    let nan = "NaN, Inf or absurd reading (beyond ±1e9)";
    assert_eq!(drive.counts()["/imu/data"].problems[nan], 4);
    assert_eq!(drive.counts()["/joint_states"].problems[nan], 2);
    assert_eq!(drive.counts()["/odom"].problems[nan], 1);
    let report = inspect(path.to_str().unwrap(), None).unwrap();
    assert_eq!(topic(&report, "/imu/data").problems[nan], 4);
    assert_eq!(topic(&report, "/joint_states").problems[nan], 2);
    assert_eq!(topic(&report, "/odom").problems[nan], 1);
    assert!(role(&report, Role::Imu).detail.contains(nan));
}

/// A CameraInfo claiming a size no camera has (a damaged message) is counted and skipped: the
/// chip grid of a 100000-pixel-wide frame would not fit in memory.
#[test]
fn a_camera_info_of_absurd_size_is_counted_and_skipped() {
    let mut msgs = drive(1.0);
    let mut n = 0;
    for m in &mut msgs {
        if m.topic == "/camera/camera_info" && n < 2 {
            n += 1;
            let mut info = terramem::log::msg::CameraInfo::decode(&m.payload).unwrap();
            info.width = 100_000;
            m.payload = info.encode();
        }
    }
    let dir = tempfile::tempdir().unwrap();
    let path = fixture(&dir, "huge-info.mcap", &msgs, &Layout::default());
    let mut drive = open(&path);
    let (events, _) = read_all(&mut drive);
    assert!(count(&events, "camera_info") > 0);
    let problems = &drive.counts()["/camera/camera_info"].problems;
    let (why, k) = problems.iter().next().expect("a problem");
    assert_eq!(*k, 2);
    assert!(why.contains("camera_info claims 100000×"), "{why}");
}

#[test]
fn timestamps_going_backwards_are_skipped() {
    let mut msgs = drive(1.0);
    // Two IMU messages stamped before their predecessor (written in file order).
    let idx: Vec<usize> = msgs
        .iter()
        .enumerate()
        .filter(|(_, m)| m.topic == "/imu/data")
        .map(|(i, _)| i)
        .collect();
    for &i in &[idx[40], idx[70]] {
        let t = msgs[i].t_ns - 25_000_000;
        msgs[i] = imu(t, [0.0, 0.0, 9.81]);
    }
    let dir = tempfile::tempdir().unwrap();
    let path = fixture(&dir, "back.mcap", &msgs, &Layout::default());
    let mut drive = open(&path);
    let (events, _) = read_all(&mut drive);
    assert_eq!(count(&events, "imu"), 98);
    let mut last = 0;
    for e in events.iter().filter(|e| kind(e) == "imu") {
        assert!(e.t_ns() > last);
        last = e.t_ns();
    }
    assert_eq!(
        drive.counts()["/imu/data"].problems["timestamp goes backwards"],
        2
    );
    let report = inspect(path.to_str().unwrap(), None).unwrap();
    assert_eq!(
        topic(&report, "/imu/data").problems["timestamp goes backwards"],
        2
    );
}

#[test]
fn log_without_imu_is_refused_naming_it() {
    let msgs: Vec<Msg> = drive(1.0)
        .into_iter()
        .filter(|m| m.topic != "/imu/data")
        .collect();
    let dir = tempfile::tempdir().unwrap();
    let path = fixture(&dir, "noimu.mcap", &msgs, &Layout::default());
    let mut drive = open(&path);
    let (events, _) = read_all(&mut drive);
    assert!(!events.is_empty());
    let e = drive.check_roles().unwrap_err();
    assert!(matches!(e, LogError::MissingTopic { role: "imu", .. }));
    let msg = e.to_string();
    for needle in [
        "/imu/data",
        "noimu.mcap",
        "/odom",
        "/joint_states",
        "/camera/image_raw/compressed",
        "/tf_static",
    ] {
        assert!(msg.contains(needle), "`{needle}` not in: {msg}");
    }
    let report = inspect(path.to_str().unwrap(), None).unwrap();
    let imu = role(&report, Role::Imu);
    assert!(!imu.ok && imu.required && imu.detail.contains("/imu/data"));
}

#[test]
fn no_robot_anywhere_asks_for_robot_flag() {
    let layout = Layout {
        robot: false,
        ..Layout::default()
    };
    let dir = tempfile::tempdir().unwrap();
    let path = fixture(&dir, "norobot.mcap", &drive(0.2), &layout);
    let e = Drive::open(path.to_str().unwrap(), &DriveOptions::default())
        .err()
        .unwrap();
    assert!(matches!(e, LogError::NoRobot { .. }));
    let msg = e.to_string();
    assert!(
        msg.contains("--robot") && msg.contains("norobot.mcap"),
        "{msg}"
    );
    // inspect still lists the topics, and says the roles are unknown.
    let report = inspect(path.to_str().unwrap(), None).unwrap();
    assert!(report.robot.is_none());
    assert_eq!(report.topics.len(), 6);
    assert!(report
        .roles
        .iter()
        .all(|r| !r.ok && r.detail.contains("--robot")));
}

const ROBOT: &str = r#"
[vehicle]
mass_kg = 50.0
wheel_radius_m = 0.12
track_width_m = 0.45
wheelbase_m = 0.50
wheel_joints = ["front_left_wheel", "front_right_wheel", "rear_left_wheel", "rear_right_wheel"]
tire_slip_constant = 0.08

[camera]
height_m = 0.80
pitch_deg = 20.0
forward_m = 0.25
"#;

#[test]
fn wrong_robot_files_name_field_and_file() {
    let dir = tempfile::tempdir().unwrap();
    let log = fixture(&dir, "ok.mcap", &drive(0.2), &Layout::default());
    let cases = [
        ("missing.toml", ROBOT.replace("mass_kg = 50.0\n", ""), "mass_kg"),
        ("negative.toml", ROBOT.replace("mass_kg = 50.0", "mass_kg = -3.0"), "vehicle.mass_kg"),
        ("unknown.toml", ROBOT.replace("wheelbase_m = 0.50", "wheelbase_m = 0.50\ncolour = \"red\""), "colour"),
        ("nojoints.toml", ROBOT.replace("wheel_joints = [\"front_left_wheel\", \"front_right_wheel\", \"rear_left_wheel\", \"rear_right_wheel\"]", "wheel_joints = []"), "vehicle.wheel_joints"),
    ];
    for (name, text, field) in cases {
        let robot = dir.path().join(name);
        std::fs::write(&robot, text).unwrap();
        let options = DriveOptions {
            robot: Some(robot.clone()),
            ..Default::default()
        };
        let e = Drive::open(log.to_str().unwrap(), &options).err().unwrap();
        assert!(matches!(e, LogError::Robot(_)), "{e:?}");
        let msg = e.to_string();
        assert!(msg.contains(field) && msg.contains(name), "{name}: {msg}");
        let e = inspect(log.to_str().unwrap(), Some(&robot))
            .unwrap_err()
            .to_string();
        assert!(e.contains(field) && e.contains(name), "{name}: {e}");
    }
    // A robot file that does not exist.
    let options = DriveOptions {
        robot: Some(dir.path().join("absent.toml")),
        ..Default::default()
    };
    let e = Drive::open(log.to_str().unwrap(), &options).err().unwrap();
    assert!(matches!(e, LogError::Robot(RobotError::Io { .. })));
    assert!(e.to_string().contains("absent.toml"));
    // The good file works and overrides the attachment.
    let robot = dir.path().join("good.toml");
    std::fs::write(&robot, ROBOT).unwrap();
    let options = DriveOptions {
        robot: Some(robot),
        ..Default::default()
    };
    let d = Drive::open(log.to_str().unwrap(), &options).unwrap();
    assert!(d.robot_source().to_string().contains("good.toml"));
}

#[test]
fn wrong_attached_robot_names_the_field() {
    // An attachment that is not a valid robot: written by hand.
    let mut w = mcap::WriteOptions::new()
        .create(std::io::Cursor::new(Vec::new()))
        .unwrap();
    let bad = ROBOT.replace("tire_slip_constant = 0.08", "tire_slip_constant = 0.0");
    w.attach(&mcap::Attachment {
        log_time: 0,
        create_time: 0,
        name: "robot.toml".into(),
        media_type: "application/toml".into(),
        data: std::borrow::Cow::Borrowed(bad.as_bytes()),
    })
    .unwrap();
    w.finish().unwrap();
    let bytes = w.into_inner().into_inner();
    let dir = tempfile::tempdir().unwrap();
    let path = save(dir.path(), "badatt.mcap", &bytes);
    let e = Drive::open(path.to_str().unwrap(), &DriveOptions::default())
        .err()
        .unwrap();
    assert!(matches!(e, LogError::AttachedRobot { .. }));
    let msg = e.to_string();
    assert!(
        msg.contains("tire_slip_constant")
            && msg.contains("badatt.mcap")
            && msg.contains("attachment"),
        "{msg}"
    );
}

#[test]
fn missing_wheel_joint_is_named() {
    let names = ["front_left_wheel", "front_right_wheel", "rear_right_wheel"];
    let msgs: Vec<Msg> = drive(1.0)
        .into_iter()
        .map(|m| {
            if m.topic == "/joint_states" {
                joints(m.t_ns, &names, 10.0, 1.0)
            } else {
                m
            }
        })
        .collect();
    let dir = tempfile::tempdir().unwrap();
    let path = fixture(&dir, "joints.mcap", &msgs, &Layout::default());
    let mut drive = open(&path);
    let (events, _) = read_all(&mut drive);
    // messages that give some of the wheels are merged, not errors; a wheel that never
    // appears is named once the drive is read
    assert_eq!(count(&events, "wheels"), 0);
    let e = drive.check_roles().unwrap_err().to_string();
    assert!(
        e.contains("`rear_left_wheel`")
            && e.contains("never appear")
            && e.contains("`rear_right_wheel`")
            && e.contains("terramem robot"),
        "{e}"
    );
    let report = inspect(path.to_str().unwrap(), None).unwrap();
    let w = role(&report, Role::Wheels);
    assert!(!w.ok);
    assert!(
        w.detail.contains("`rear_left_wheel`") && w.detail.contains("missing"),
        "{}",
        w.detail
    );
    assert!(w.detail.contains("rear_right_wheel"), "{}", w.detail);
}

#[test]
fn not_an_mcap_at_all() {
    let dir = tempfile::tempdir().unwrap();
    let path = save(
        dir.path(),
        "notes.mcap",
        b"these are not the bytes you are looking for",
    );
    let e = Drive::open(path.to_str().unwrap(), &DriveOptions::default())
        .err()
        .unwrap();
    let msg = e.to_string();
    assert!(matches!(e, LogError::Mcap { .. }), "{e:?}");
    assert!(
        msg.contains("notes.mcap") && msg.contains("not an MCAP"),
        "{msg}"
    );
    let e = Drive::open(
        dir.path().join("absent.mcap").to_str().unwrap(),
        &DriveOptions::default(),
    )
    .err()
    .unwrap();
    assert!(matches!(e, LogError::Io { .. }) && e.to_string().contains("absent.mcap"));
    // A folder without metadata.yaml is not a drive.
    let e = Drive::open(dir.path().to_str().unwrap(), &DriveOptions::default())
        .err()
        .unwrap();
    assert!(e.to_string().contains("metadata.yaml"), "{e}");
}
