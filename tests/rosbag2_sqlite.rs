//! rosbag2 sqlite3 storage (the default of ROS 2 Humble): a simulated drive's messages written
//! into `.db3` files with rosbag2's schema (one file, a bag split in two, zstd per message and
//! per file, a bare `.db3`) read back as the same events as the MCAP, in the same order; and
//! labelled the same. CI also reads bags written by Python's `rosbags` (an independent
//! rosbag2 writer; `tests/interop/make_ros_fixtures.py`).

#[path = "db3_common/mod.rs"]
mod db3_common;

use db3_common::write_db3;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use terramem::log::reader::{MergedReader, RawMessage};
use terramem::log::{open_sources, Drive, DriveOptions, LogEvent};
use terramem::sim::drive::{simulate, SimParams};

/// A simulated drive and its robot file.
fn drive(dir: &Path) -> (PathBuf, PathBuf) {
    let log = dir.join("sim.mcap");
    let params = SimParams {
        seconds: 6.0,
        width: 320,
        height: 240,
        seed: 4,
        ..SimParams::default()
    };
    simulate(&params, &log, &AtomicBool::new(false), &mut |_| {}).expect("simulate");
    let robot = terramem::log::reader::find_attachment(&log, "robot.toml")
        .expect("attachment")
        .expect("robot.toml");
    let robot_path = dir.join("robot.toml");
    std::fs::write(&robot_path, robot).expect("robot file");
    (log, robot_path)
}

fn raw_messages(log: &Path) -> Vec<RawMessage> {
    let mut r = MergedReader::new(
        open_sources(log.to_str().expect("utf-8"), Default::default()).expect("open"),
    );
    let mut out = Vec::new();
    while let Some(m) = r.next_message().expect("message") {
        out.push(m);
    }
    out
}

fn metadata(files: &[&str], mode: &str) -> String {
    let list: String = files.iter().map(|f| format!("    - {f}\n")).collect();
    format!(
        "rosbag2_bagfile_information:\n  version: 5\n  storage_identifier: sqlite3\n  \
         compression_format: {}\n  compression_mode: {mode}\n  relative_file_paths:\n{list}",
        if mode.is_empty() { "\"\"" } else { "zstd" }
    )
}

/// `(time, kind, payload bytes of images)` of every event of a drive.
fn events(path: &str, robot: &Path) -> Vec<(i64, &'static str, usize)> {
    let mut d = Drive::open(path, &DriveOptions::with_robot(Some(robot.to_path_buf())))
        .unwrap_or_else(|e| panic!("{path}: {e}"));
    let mut out = Vec::new();
    while let Some(e) = d.next_event().expect("event") {
        let (k, n) = match &e {
            LogEvent::Image(m) => ("image", m.payload.len()),
            LogEvent::CameraInfo { .. } => ("camera_info", 0),
            LogEvent::Tf { .. } => ("tf", 0),
            LogEvent::Imu { .. } => ("imu", 0),
            LogEvent::Wheels { .. } => ("wheels", 0),
            LogEvent::Odom { .. } => ("odom", 0),
        };
        out.push((e.t_ns(), k, n));
    }
    assert_eq!(d.problems(), 0, "{path}");
    out
}

#[test]
fn sqlite3_bags_read_as_the_mcap_does() {
    let dir = tempfile::tempdir().expect("tmp");
    let (log, robot) = drive(dir.path());
    let msgs = raw_messages(&log);
    assert!(msgs.len() > 1000, "{}", msgs.len());
    let want = events(log.to_str().expect("utf-8"), &robot);

    // one file
    let one = dir.path().join("one");
    std::fs::create_dir(&one).expect("dir");
    write_db3(&one.join("one_0.db3"), &msgs, false);
    std::fs::write(one.join("metadata.yaml"), metadata(&["one_0.db3"], "")).expect("yaml");
    // split in two at the middle of the drive
    let split = dir.path().join("split");
    std::fs::create_dir(&split).expect("dir");
    let half = msgs.len() / 2;
    write_db3(&split.join("split_0.db3"), &msgs[..half], false);
    write_db3(&split.join("split_1.db3"), &msgs[half..], false);
    std::fs::write(
        split.join("metadata.yaml"),
        metadata(&["split_0.db3", "split_1.db3"], ""),
    )
    .expect("yaml");
    // zstd per message
    let per_msg = dir.path().join("message");
    std::fs::create_dir(&per_msg).expect("dir");
    write_db3(&per_msg.join("m_0.db3"), &msgs, true);
    std::fs::write(
        per_msg.join("metadata.yaml"),
        metadata(&["m_0.db3"], "MESSAGE"),
    )
    .expect("yaml");
    // zstd per file
    let per_file = dir.path().join("file");
    std::fs::create_dir(&per_file).expect("dir");
    let plain = dir.path().join("f_0.db3");
    write_db3(&plain, &msgs, false);
    let packed =
        zstd::stream::encode_all(std::fs::File::open(&plain).expect("open"), 3).expect("zstd");
    std::fs::write(per_file.join("f_0.db3.zstd"), packed).expect("write");
    std::fs::write(
        per_file.join("metadata.yaml"),
        metadata(&["f_0.db3.zstd"], "FILE"),
    )
    .expect("yaml");

    for (name, path) in [
        ("one file", one.display().to_string()),
        ("split", split.display().to_string()),
        ("zstd messages", per_msg.display().to_string()),
        ("zstd file", per_file.display().to_string()),
        ("bare .db3", plain.display().to_string()),
    ] {
        let got = events(&path, &robot);
        assert_eq!(got.len(), want.len(), "{name}");
        assert_eq!(got, want, "{name}: events differ");
    }

    // labels: the same chips and values
    let label = |path: &str| {
        let mut d =
            Drive::open(path, &DriveOptions::with_robot(Some(robot.clone()))).expect("open");
        let mut out = Vec::new();
        terramem::pipeline::labels::label_drive(
            &mut d,
            Default::default(),
            &AtomicBool::new(false),
            |r| {
                if let Some(l) = r.label {
                    out.push((
                        r.seen.frame,
                        r.seen.chip.x,
                        r.seen.chip.y,
                        l.vti.resistance.map(|s| s.mean),
                    ));
                }
            },
        )
        .expect("labels");
        out
    };
    let a = label(log.to_str().expect("utf-8"));
    assert!(a.len() > 100, "{}", a.len());
    assert_eq!(label(&split.display().to_string()), a);
}

#[test]
fn sqlite3_errors_name_the_file_and_what_to_do() {
    let dir = tempfile::tempdir().expect("tmp");
    let bag = dir.path().join("bag");
    std::fs::create_dir(&bag).expect("dir");
    // not a database
    std::fs::write(bag.join("b_0.db3"), b"this is not sqlite").expect("write");
    std::fs::write(bag.join("metadata.yaml"), metadata(&["b_0.db3"], "")).expect("yaml");
    let e = Drive::open(bag.to_str().expect("utf-8"), &DriveOptions::default())
        .err()
        .expect("refused");
    let msg = e.to_string();
    assert!(msg.contains("b_0.db3"), "{msg}");
    // an unknown compression
    std::fs::write(
        bag.join("metadata.yaml"),
        "rosbag2_bagfile_information:\n  version: 5\n  storage_identifier: sqlite3\n  compression_format: lz4\n  compression_mode: FILE\n  relative_file_paths:\n    - b_0.db3\n",
    )
    .expect("yaml");
    let e = Drive::open(bag.to_str().expect("utf-8"), &DriveOptions::default())
        .err()
        .expect("refused");
    assert!(e.to_string().contains("only zstd"), "{e}");
    // a metadata version this crate does not know
    std::fs::write(
        bag.join("metadata.yaml"),
        "rosbag2_bagfile_information:\n  version: 42\n  storage_identifier: sqlite3\n",
    )
    .expect("yaml");
    let e = Drive::open(bag.to_str().expect("utf-8"), &DriveOptions::default())
        .err()
        .expect("refused");
    assert!(e.to_string().contains("version 42"), "{e}");
}
