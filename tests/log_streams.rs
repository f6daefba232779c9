//! Logs that are not one finished file: a pipe (`-` on stdin, through the real binary), a
//! file still being written (`follow`), and a rosbag2 folder of several MCAP files merged in
//! log-time order.

mod log_common;

use log_common::*;
use std::io::Write;
use std::process::{Command, Stdio};
use std::time::Duration;
use terramem::log::reader::{metadata_files, ReadOptions};
use terramem::log::{Drive, DriveOptions, LogEvent};

fn events_of(path: &str, options: &DriveOptions) -> Vec<(i64, String)> {
    let mut drive = Drive::open(path, options).unwrap();
    let mut out = Vec::new();
    while let Some(e) = drive.next_event().unwrap() {
        let k = match &e {
            LogEvent::Image(_) => "image",
            LogEvent::CameraInfo { .. } => "camera_info",
            LogEvent::Tf { .. } => "tf",
            LogEvent::Imu { .. } => "imu",
            LogEvent::Wheels { .. } => "wheels",
            LogEvent::Odom { .. } => "odom",
        };
        out.push((e.t_ns(), k.to_string()));
    }
    assert_eq!(drive.problems(), 0);
    out
}

#[test]
fn inspect_reads_a_pipe() {
    let bytes = mcap_bytes(&drive(1.0), &Layout::default());
    let mut child = Command::new(env!("CARGO_BIN_EXE_terramem"))
        .args(["inspect", "-", "--json"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdin = child.stdin.take().unwrap();
    // Write in small pieces from a thread, as a pipe delivers them.
    let writer = std::thread::spawn(move || {
        for piece in bytes.chunks(1000) {
            stdin.write_all(piece).unwrap();
        }
    });
    let out = child.wait_with_output().unwrap();
    writer.join().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(report["path"], "-");
    assert!(report["error"].is_null());
    assert_eq!(report["robot"], "the log's robot.toml attachment");
    let expect = drive_counts(1.0);
    let topics = report["topics"].as_array().unwrap();
    assert_eq!(topics.len(), expect.len());
    for t in topics {
        let name = t["topic"].as_str().unwrap();
        assert_eq!(t["messages"].as_u64(), Some(expect[name]), "{name}");
    }
    let imu = topics.iter().find(|t| t["topic"] == "/imu/data").unwrap();
    assert!((imu["rate_hz"].as_f64().unwrap() - 100.0).abs() < 0.5);
    for r in report["roles"].as_array().unwrap() {
        assert_eq!(r["ok"], true, "{r}");
    }
}

#[test]
fn follows_a_file_still_being_written() {
    for compression in [Some(mcap::Compression::Zstd), None] {
        follow(compression);
    }
}

fn follow(compression: Option<mcap::Compression>) {
    let layout = Layout {
        compression,
        chunk_size: Some(16 << 10),
        ..Layout::default()
    };
    let bytes = mcap_bytes(&drive(2.0), &layout);
    let dir = tempfile::tempdir().unwrap();
    let whole = save(dir.path(), "whole.mcap", &bytes);
    let expect = events_of(whole.to_str().unwrap(), &DriveOptions::default());

    let growing = dir.path().join("growing.mcap");
    let mut f = std::fs::File::create(&growing).unwrap();
    let options = DriveOptions {
        robot: None,
        read: ReadOptions {
            follow: true,
            follow_idle: Some(Duration::from_secs(2)),
        },
    };
    let path = growing.to_str().unwrap().to_string();
    let reader = std::thread::spawn(move || events_of(&path, &options));
    // Pieces of odd sizes, so records and chunks are split anywhere.
    let base = bytes.len() / 25;
    let mut at = 0;
    let mut k = 0;
    while at < bytes.len() {
        let n = [1, 7, base / 2, base, 2 * base][k % 5].min(bytes.len() - at);
        f.write_all(&bytes[at..at + n]).unwrap();
        f.flush().unwrap();
        at += n;
        k += 1;
        std::thread::sleep(Duration::from_millis(10));
    }
    drop(f);
    let got = reader.join().unwrap();
    assert!(k >= 10, "only {k} pieces of {} bytes", bytes.len());
    assert_eq!(got.len(), expect.len());
    assert_eq!(got, expect);
}

#[test]
fn follow_gives_up_after_idle_time_with_a_truncation_error() {
    let bytes = mcap_bytes(&drive(1.0), &Layout::default());
    let dir = tempfile::tempdir().unwrap();
    let p = save(dir.path(), "stalled.mcap", &bytes[..bytes.len() / 2]);
    let options = DriveOptions {
        robot: None,
        read: ReadOptions {
            follow: true,
            follow_idle: Some(Duration::from_millis(300)),
        },
    };
    let started = std::time::Instant::now();
    let mut drive = Drive::open(p.to_str().unwrap(), &options).unwrap();
    let mut n = 0;
    let err = loop {
        match drive.next_event() {
            Ok(Some(_)) => n += 1,
            Ok(None) => panic!("a stalled half file cannot end cleanly"),
            Err(e) => break e,
        }
    };
    assert!(n > 0);
    assert!(err.to_string().contains("truncated"), "{err}");
    let waited = started.elapsed();
    assert!(
        waited >= Duration::from_millis(300) && waited < Duration::from_secs(5),
        "{waited:?}"
    );
}

const METADATA: &str = "rosbag2_bagfile_information:
  version: 8
  storage_identifier: mcap
  duration:
    nanoseconds: 2000000000
  starting_time:
    nanoseconds_since_epoch: 1000000000
  message_count: 0
  topics_with_message_count:
    - topic_metadata:
        name: /imu/data
        type: sensor_msgs/msg/Imu
        serialization_format: cdr
        offered_qos_profiles: \"\"
      message_count: 0
  compression_format: \"\"
  compression_mode: \"\"
  relative_file_paths:
    - a.mcap
    - b.mcap
  files:
    - path: a.mcap
      starting_time:
        nanoseconds_since_epoch: 1000000000
      duration:
        nanoseconds: 1000000000
      message_count: 0
    - path: b.mcap
      starting_time:
        nanoseconds_since_epoch: 1000000000
      duration:
        nanoseconds: 1000000000
      message_count: 0
";

#[test]
fn metadata_yaml_lists_storage_files() {
    assert_eq!(metadata_files(METADATA), ["a.mcap", "b.mcap"]);
    assert_eq!(
        metadata_files("relative_file_paths: [\"x_0.mcap\", x_1.mcap]\n"),
        ["x_0.mcap", "x_1.mcap"]
    );
    assert_eq!(
        metadata_files("files:\n  - path: only.mcap\n    message_count: 3\n"),
        ["only.mcap"]
    );
    assert_eq!(
        metadata_files("relative_file_paths:\n- a.mcap\n- b.mcap\n"),
        ["a.mcap", "b.mcap"]
    );
}

#[test]
fn rosbag2_folder_is_merged_in_log_time_order() {
    let msgs = drive(2.0);
    // Interleaved: every other message in each file, so times alternate between files.
    let a: Vec<Msg> = msgs.iter().step_by(2).cloned().collect();
    let b: Vec<Msg> = msgs.iter().skip(1).step_by(2).cloned().collect();
    let dir = tempfile::tempdir().unwrap();
    save(dir.path(), "a.mcap", &mcap_bytes(&a, &Layout::default()));
    let layout_b = Layout {
        robot: false,
        compression: None,
        ..Layout::default()
    };
    save(dir.path(), "b.mcap", &mcap_bytes(&b, &layout_b));
    for (name, meta) in [
        ("simple", "relative_file_paths:\n- a.mcap\n- b.mcap\n"),
        ("ros2", METADATA),
    ] {
        std::fs::write(dir.path().join("metadata.yaml"), meta).unwrap();
        let got = events_of(dir.path().to_str().unwrap(), &DriveOptions::default());
        assert_eq!(got.len(), msgs.len(), "{name}");
        assert!(
            got.windows(2).all(|w| w[0].0 <= w[1].0),
            "{name}: not in log-time order"
        );
        let mut expect: Vec<i64> = msgs.iter().map(|m| m.t_ns as i64).collect();
        expect.sort();
        assert_eq!(
            got.iter().map(|g| g.0).collect::<Vec<_>>(),
            expect,
            "{name}"
        );
    }
    // The same folder read through inspect counts every message once.
    let report = terramem::log::inspect::inspect(dir.path().to_str().unwrap(), None).unwrap();
    let total: u64 = report.topics.iter().map(|t| t.messages).sum();
    assert_eq!(total, msgs.len() as u64);
    assert!(report.roles.iter().all(|r| r.ok), "{:?}", report.roles);
}
