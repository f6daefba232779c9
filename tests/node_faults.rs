//! `terramem node` under faults, each on its own private ROS_DOMAIN_ID in this process: the
//! node never crashes, says what is wrong (in `/diagnostics` and its counts), goes on when the
//! input comes back, and loses nothing already saved.

mod common;

use common::ros::{
    domain, node_params, play_log, play_with, ros, DiagnosticsListener, RunningNode,
};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::time::Duration;
use terramem::log::msg::{Header, Image, Time};
use terramem::ros::dds::{Participant, Qos};

struct Fixture {
    _dir: tempfile::TempDir,
    dir: PathBuf,
    /// 5 s at 320×240.
    short: PathBuf,
    /// 11 s at 320×240.
    long: PathBuf,
    bank: PathBuf,
}

fn fixture() -> &'static Fixture {
    static F: OnceLock<Fixture> = OnceLock::new();
    F.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().to_path_buf();
        let (short, _) = common::drive(&path, "short", common::small(5.0, 41));
        let (long, _) = common::drive(&path, "long", common::small(11.0, 42));
        let bank = common::bank(&path, "bank", &[&long], 10);
        Fixture {
            dir: path,
            short,
            long,
            bank,
            _dir: dir,
        }
    })
}

const PREDICTION: &str = "terramem: prediction";

fn value<'a>(values: &'a [(String, String)], key: &str) -> Option<&'a str> {
    values
        .iter()
        .find(|(k, _)| k == key)
        .map(|(_, v)| v.as_str())
}

#[test]
fn a_publisher_that_stops_and_comes_back() {
    let f = fixture();
    let d = domain(2);
    let diag = DiagnosticsListener::start(d);
    let node = RunningNode::start(node_params(&f.bank, ros(d, &[]), false, None));
    play_log(&f.short, ros(d, &[]), false, None);
    std::thread::sleep(Duration::from_secs(3));
    let during_gap = diag.statuses("terramem: input camera");
    play_log(&f.short, ros(d, &[]), false, None);
    let heard = diag.statuses("terramem: input camera");
    std::thread::sleep(Duration::from_millis(1500));
    let summary = node.stop();
    diag.stop();
    // the camera went stale in the gap, and came back
    assert!(
        during_gap
            .iter()
            .any(|(level, msg, _)| *level == 1 && msg.starts_with("stale")),
        "no stale camera reported in the gap: {during_gap:?}"
    );
    assert_eq!(
        heard.last().map(|h| h.0),
        Some(0),
        "camera not ok once back: {:?}",
        heard.last()
    );
    // both plays were predicted (75 frames each at 15 Hz)
    assert!(summary.frames >= 140, "{} frames predicted", summary.frames);
}

#[test]
fn malformed_cdr_bytes_on_every_subscribed_topic() {
    let f = fixture();
    let d = domain(3);
    let diag = DiagnosticsListener::start(d);
    let node = RunningNode::start(node_params(&f.bank, ros(d, &[]), false, None));
    let robot = terramem::robot::Robot::builtin();
    let t = &robot.topics;
    let topics = [
        (t.image.as_str(), "sensor_msgs/msg/CompressedImage"),
        (t.camera_info.as_str(), "sensor_msgs/msg/CameraInfo"),
        (t.tf_static.as_str(), "tf2_msgs/msg/TFMessage"),
        (t.tf.as_str(), "tf2_msgs/msg/TFMessage"),
        (t.imu.as_str(), "sensor_msgs/msg/Imu"),
        (t.joint_states[0].as_str(), "sensor_msgs/msg/JointState"),
        (t.odom.as_str(), "nav_msgs/msg/Odometry"),
    ];
    {
        let p = Participant::new(d, "/", "garbage", &[]).unwrap();
        let writers: Vec<_> = topics
            .iter()
            .map(|(topic, ty)| {
                let qos = if *topic == t.tf_static {
                    Qos::LATCHED
                } else {
                    Qos::DEFAULT
                };
                p.writer(topic, ty, qos).unwrap()
            })
            .collect();
        std::thread::sleep(Duration::from_secs(2));
        for i in 0..10u8 {
            for w in &writers {
                // a valid encapsulation header, then a length that runs past the end
                w.write(vec![0, 1, 0, 0, 1, 0, 0, 0, 0xff, 0xff, 0xff, 0x7f, i])
                    .unwrap();
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        std::thread::sleep(Duration::from_secs(1));
    }
    // then a good drive: it is predicted
    play_log(&f.short, ros(d, &[]), false, None);
    std::thread::sleep(Duration::from_millis(1500));
    let summary = node.stop();
    let inputs: Vec<_> = ["camera", "camera_info", "tf", "imu", "wheels", "odom"]
        .iter()
        .map(|r| diag.statuses(&format!("terramem: input {r}")))
        .collect();
    diag.stop();
    assert!(
        summary.problems >= 7,
        "{} bad messages counted",
        summary.problems
    );
    for (role, heard) in ["camera", "camera_info", "tf", "imu", "wheels", "odom"]
        .iter()
        .zip(&inputs)
    {
        assert!(
            heard.iter().any(|(_, _, values)| values
                .iter()
                .any(|(k, v)| k.ends_with("skipped") && v.contains("undecodable CDR"))),
            "the {role} input never reported its undecodable messages: {:?}",
            heard.last()
        );
    }
    assert!(
        summary.frames >= 60,
        "{} frames predicted after the garbage",
        summary.frames
    );
}

#[test]
fn an_image_encoding_it_cannot_read() {
    let f = fixture();
    let d = domain(4);
    let diag = DiagnosticsListener::start(d);
    let node = RunningNode::start(node_params(&f.bank, ros(d, &[]), false, None));
    let robot = terramem::robot::Robot::builtin();
    {
        let p = Participant::new(d, "/", "camera", &[]).unwrap();
        let w = p
            .writer(
                &robot.topics.image_raw,
                "sensor_msgs/msg/Image",
                Qos::DEFAULT,
            )
            .unwrap();
        std::thread::sleep(Duration::from_secs(2));
        let data = vec![7u8; 8 * 8 * 2];
        for i in 0..10 {
            let img = Image {
                header: Header {
                    stamp: Time::from_nanos(1_000_000_000 * i),
                    frame_id: "camera_optical_frame".into(),
                },
                height: 8,
                width: 8,
                encoding: "yuv_mystery".into(),
                is_bigendian: 0,
                step: 16,
                data: &data,
            };
            w.write(img.encode()).unwrap();
            std::thread::sleep(Duration::from_millis(66));
        }
        std::thread::sleep(Duration::from_millis(1500));
    }
    let summary = node.stop();
    let camera = diag.statuses("terramem: input camera");
    diag.stop();
    assert!(
        summary.problems >= 10,
        "{} bad frames counted",
        summary.problems
    );
    assert_eq!(summary.frames, 0);
    let (level, _, values) = camera.last().expect("camera status").clone();
    assert!(level >= 1, "camera status level {level}");
    assert!(
        values
            .iter()
            .any(|(k, v)| k == "/camera/image_raw skipped" && v.contains("yuv_mystery")),
        "the encoding is not named: {values:?}"
    );
}

#[test]
fn camera_info_and_tf_missing_for_10_seconds() {
    let f = fixture();
    let d = domain(5);
    let diag = DiagnosticsListener::start(d);
    let node = RunningNode::start(node_params(&f.bank, ros(d, &[]), false, None));
    // 11 s of drive without camera_info and tf
    play_with(
        &f.long,
        ros(d, &[]),
        false,
        None,
        &[],
        &["/camera/camera_info", "/tf_static", "/tf"],
    );
    let missing_info = diag.statuses("terramem: input camera_info");
    let missing_tf = diag.statuses("terramem: input tf");
    // then everything
    play_log(&f.short, ros(d, &[]), false, None);
    std::thread::sleep(Duration::from_millis(1500));
    let summary = node.stop();
    diag.stop();
    for (what, heard) in [("camera_info", &missing_info), ("tf", &missing_tf)] {
        assert!(
            heard
                .iter()
                .any(|(level, msg, _)| *level == 2 && msg.starts_with("missing")),
            "{what} was never reported missing: {:?}",
            heard.last()
        );
    }
    assert!(
        summary.frames >= 60,
        "{} frames predicted once everything came",
        summary.frames
    );
}

#[test]
fn the_clock_jumping_back_resets_the_time_dependent_state() {
    let f = fixture();
    let d = domain(6);
    let diag = DiagnosticsListener::start(d);
    let node = RunningNode::start(node_params(
        &f.bank,
        ros(d, &[("use_sim_time", "true")]),
        false,
        None,
    ));
    // a looping player: the 5 s drive twice and a bit, /clock jumping back at each loop
    let played = play_log(&f.short, ros(d, &[]), true, Some(Duration::from_secs(13)));
    std::thread::sleep(Duration::from_millis(1500));
    let summary = node.stop();
    let prediction = diag.statuses(PREDICTION);
    diag.stop();
    assert!(played.passes >= 2, "{} passes", played.passes);
    assert!(summary.clock_resets >= 1, "no reset: {summary:?}");
    assert!(
        prediction
            .iter()
            .any(|(_, _, v)| value(v, "clock_resets").is_some_and(|n| n != "0")),
        "the diagnostics never said the clock was reset"
    );
    // both passes were predicted
    assert!(summary.frames >= 140, "{} frames", summary.frames);
}

/// Loads the bank folder, failing with its error.
fn loads(bank: &Path) -> usize {
    terramem::agent::checkpoint::load_checkpoint(bank)
        .expect("the bank loads")
        .expect("a bank is there")
        .exemplars()
        .len()
}

#[test]
fn sigkill_during_a_checkpoint_leaves_a_loadable_bank() {
    let f = fixture();
    let d = domain(7);
    let bank = f.dir.join("kill-bank");
    copy_dir(&f.bank, &bank);
    let robot = f.dir.join("robot.toml");
    std::fs::write(&robot, terramem::robot::Robot::builtin().to_toml()).unwrap();
    // the player loops the drive for the whole test
    let player = {
        let long = f.long.clone();
        std::thread::spawn(move || {
            play_log(&long, ros(d, &[]), false, Some(Duration::from_secs(22)))
        })
    };
    let mut rng = 0x9e37_79b9u64;
    let mtime = |b: &Path| {
        std::fs::metadata(b.join("bank.json"))
            .and_then(|m| m.modified())
            .ok()
    };
    let mut saved_rounds = 0;
    for round in 0..5 {
        let before = mtime(&bank);
        let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_terramem"))
            .args(["node", "--robot"])
            .arg(&robot)
            .arg("--bank")
            .arg(&bank)
            .args(["--checkpoint-every", "0.2"])
            .env("ROS_DOMAIN_ID", d.to_string())
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .expect("spawn the node");
        rng = rng
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let ms = 2500 + (rng >> 33) % 1500;
        std::thread::sleep(Duration::from_millis(ms));
        child.kill().expect("SIGKILL");
        let _ = child.wait();
        let n = loads(&bank);
        assert!(n > 0, "round {round}: empty bank");
        if mtime(&bank) != before {
            saved_rounds += 1;
        }
    }
    player.join().unwrap();
    eprintln!("the node checkpointed in {saved_rounds} of 5 rounds before its SIGKILL");
    // the kills fell among checkpoints, not before any
    assert!(saved_rounds >= 1, "no checkpoint in any round");
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let p = e.path();
        if p.is_dir() {
            copy_dir(&p, &to.join(e.file_name()));
        } else {
            std::fs::copy(&p, to.join(e.file_name())).unwrap();
        }
    }
}
