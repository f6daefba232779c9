//! The command line, run as a user runs it: the help lists only commands that work,
//! `simulate` makes a drive and its truth, `inspect` reports on it (text and JSON) and
//! refuses a log that lacks a required topic.

mod log_common;

use log_common::*;
use std::process::{Command, Output};

fn terramem(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_terramem"))
        .args(args)
        .output()
        .unwrap()
}

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// Every command that `--help` lists; each is exercised by a test (`run`: tests/agent.rs, `show`:
/// tests/show.rs, `robot`: tests/robot_draft.rs, `merge`: here and tests/fleet.rs, `node` and
/// `play`: tests/node.rs, tests/node_faults.rs).
const WORKING: [&str; 15] = [
    "chips", "curve", "demo", "eval", "inspect", "labels", "merge", "node", "paper", "play",
    "replay", "robot", "run", "show", "simulate",
];

#[test]
fn help_lists_only_working_commands() {
    let out = terramem(&["--help"]);
    assert!(out.status.success());
    let help = String::from_utf8_lossy(&out.stdout).to_string();
    let commands: Vec<String> = help
        .lines()
        .skip_while(|l| !l.starts_with("Commands:"))
        .skip(1)
        .take_while(|l| l.starts_with("  "))
        .filter_map(|l| l.split_whitespace().next().map(str::to_string))
        .collect();
    let mut sorted = commands.clone();
    sorted.sort();
    let mut expected = WORKING.to_vec();
    expected.push("help");
    expected.sort();
    assert_eq!(sorted, expected, "{help}");
    for c in WORKING {
        let o = terramem(&[c, "--help"]);
        assert!(o.status.success(), "{c} --help: {}", text(&o));
    }
    let o = terramem(&["frobnicate"]);
    assert_eq!(o.status.code(), Some(2));
    // ROS arguments belong to the ROS commands, and bad ones are named
    let o = terramem(&["inspect", "x.mcap", "--ros-args", "-p", "a:=1"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(text(&o).contains("--ros-args is for"), "{}", text(&o));
    let o = terramem(&["node", "--bank", "nowhere", "--ros-args", "-p", "oops"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(text(&o).contains("name:=value"), "{}", text(&o));
}

#[test]
fn simulate_then_inspect() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("x.mcap");
    let o = terramem(&[
        "simulate",
        "--out",
        out.to_str().unwrap(),
        "--seconds",
        "2",
        "--size",
        "160x120",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(out.is_file());
    assert!(dir.path().join("x.truth.json").is_file());
    assert_eq!(
        std::fs::read_dir(dir.path()).unwrap().count(),
        2,
        "a temporary file was left"
    );

    let o = terramem(&["inspect", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o));
    let t = String::from_utf8_lossy(&o.stdout);
    for needle in [
        "/imu/data",
        "/odom",
        "/joint_states",
        "sensor_msgs/msg/CompressedImage",
        "160×120",
    ] {
        assert!(t.contains(needle), "`{needle}` not in:\n{t}");
    }
    assert!(!t.contains("MISSING"), "{t}");

    let o = terramem(&["inspect", out.to_str().unwrap(), "--json"]);
    assert!(o.status.success(), "{}", text(&o));
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let roles = r["roles"].as_array().unwrap();
    assert_eq!(roles.len(), 6);
    assert!(roles.iter().all(|x| x["ok"] == true), "{roles:?}");
    let imu = r["topics"]
        .as_array()
        .unwrap()
        .iter()
        .find(|t| t["topic"] == "/imu/data")
        .unwrap();
    assert_eq!(imu["messages"], 200);
    assert!((r["duration_s"].as_f64().unwrap() - 2.0).abs() < 0.05);

    // The geometry check, against the simulator's mounting (0.8 m up, pitched 20° down,
    // 0.25 m ahead) and intrinsics written out: the horizon at v = cy − fy·tan 20°, and the
    // ground of row v (centre column) at 0.25 + 0.8 / tan(20° + atan((v − cy)/fy)).
    assert_eq!(r["storage"]["storage"], "mcap");
    let check = &r["check"]["summary"];
    assert_eq!(
        check["camera"]["tf"],
        serde_json::json!(["base_footprint", "camera_optical_frame"])
    );
    let g = &check["geometry"];
    let (_, fy, _, cy) = terramem::sim::drive::SimParams {
        width: 160,
        height: 120,
        ..Default::default()
    }
    .intrinsics();
    let pitch = 20f64.to_radians();
    let horizon = g["horizon_row"].as_f64().unwrap();
    assert!((horizon - (cy - fy * pitch.tan())).abs() < 1e-6, "{g}");
    assert!((g["camera_height_m"].as_f64().unwrap() - 0.8).abs() < 1e-9);
    let ground = |v: f64| 0.25 + 0.8 / (pitch + ((v - cy) / fy).atan()).tan();
    let (y0, y1) = (
        g["roi_rows"][0].as_u64().unwrap() as f64,
        g["roi_rows"][1].as_u64().unwrap() as f64,
    );
    let lowest = y0 + 24.0 * (((y1 - y0) / 24.0).floor() - 1.0);
    for (key, y) in [("lowest_chip_row_m", lowest), ("highest_chip_row_m", y0)] {
        let m = g[key].as_f64().unwrap();
        assert!(
            (m - ground(y + 11.5)).abs() < 1e-6,
            "{key}: {m} vs {}",
            ground(y + 11.5)
        );
    }
    assert!(
        ground(y0 - 1.0) >= 6.0 - 1e-9 || y0 == 0.0,
        "row above the region is in range"
    );
    assert_eq!(g["chips_per_frame"], 30); // (160 / 24) × (120 / 24) = 6 × 5
    let o = terramem(&["inspect", out.to_str().unwrap()]);
    let t = String::from_utf8_lossy(&o.stdout);
    assert!(
        t.contains("camera mounting  the log's tf tree: base_footprint → camera_optical_frame"),
        "{t}"
    );
}

#[test]
fn inspect_refuses_a_log_without_odom() {
    let msgs: Vec<Msg> = drive(0.5)
        .into_iter()
        .filter(|m| m.topic != "/odom")
        .collect();
    let dir = tempfile::tempdir().unwrap();
    let p = save(
        dir.path(),
        "noodom.mcap",
        &mcap_bytes(&msgs, &Layout::default()),
    );
    let o = terramem(&["inspect", p.to_str().unwrap()]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("/odom"), "stderr: {err}");
    assert!(String::from_utf8_lossy(&o.stdout).contains("/odom"));
    let o = terramem(&["inspect", p.to_str().unwrap(), "--json"]);
    assert!(!o.status.success());
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let odom = r["roles"]
        .as_array()
        .unwrap()
        .iter()
        .find(|x| x["role"] == "odom")
        .unwrap();
    assert_eq!(odom["ok"], false);
    assert!(odom["detail"].as_str().unwrap().contains("/odom"));
}

#[test]
fn inspect_errors_name_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let o = terramem(&["inspect", dir.path().join("nope.mcap").to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    assert!(text(&o).contains("nope.mcap"));
    let bytes = mcap_bytes(&drive(1.0), &Layout::default());
    let cut = save(dir.path(), "cut.mcap", &bytes[..bytes.len() / 2]);
    let o = terramem(&["inspect", cut.to_str().unwrap()]);
    assert!(!o.status.success());
    assert!(text(&o).contains("truncated"), "{}", text(&o));
}

/// `chips` writes one row per labelled chip, about as many as `labels` finds on every frame
/// (within 2 %: `labels` walks the drive without images, `chips` through the batched frame walk
/// of `replay`, which resolves a few chips differently near the end of the drive), with the
/// truth of a simulated drive and the features asked for; a `/L` feature is its base divided by
/// the chip's mean L*.
#[test]
fn chips_table_matches_labels_and_divides_by_l() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("c.mcap");
    let o = terramem(&[
        "simulate",
        "--out",
        log.to_str().unwrap(),
        "--seconds",
        "8",
        "--size",
        "320x240",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let labels = dir.path().join("l.jsonl");
    // `chips` labels as `replay` does: up to 6 m
    let o = terramem(&[
        "labels",
        log.to_str().unwrap(),
        "--out",
        labels.to_str().unwrap(),
        "--max-range",
        "6",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let n_labels = std::fs::read_to_string(&labels).unwrap().lines().count();
    assert!(n_labels > 50, "{n_labels}");
    let csv = dir.path().join("c.csv");
    let o = terramem(&[
        "chips",
        log.to_str().unwrap(),
        "--out",
        csv.to_str().unwrap(),
        "--every",
        "1",
        "--features",
        "L_mean,a_mean,a_mean/L,std5_mean/L",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let table = std::fs::read_to_string(&csv).unwrap();
    let mut lines = table.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (l, a, al, kind) = (
        col("L_mean"),
        col("a_mean"),
        col("a_mean/L"),
        col("truth_kind"),
    );
    let rows: Vec<Vec<&str>> = lines.map(|r| r.split(',').collect()).collect();
    assert!(
        rows.len().abs_diff(n_labels) * 50 <= n_labels,
        "{} rows, {n_labels} labels",
        rows.len()
    );
    for r in &rows {
        assert!(!r[kind].is_empty(), "a simulated drive has truth");
        let lv: f64 = r[l].parse().unwrap();
        let av: f64 = r[a].parse().unwrap();
        let alv: f64 = r[al].parse().unwrap();
        assert!(
            (alv - av / lv.max(1.0)).abs() < 1e-5 * (1.0 + alv.abs()),
            "{r:?}"
        );
    }
}

/// A fleet's steps from the command line: `replay --partial`, then `merge` into a partial and
/// into a bank; a truncated part and a bank folder that is not an input are refused, by name,
/// and nothing is written.
#[test]
fn partial_then_merge() {
    let dir = tempfile::tempdir().unwrap();
    let d = |n: &str| dir.path().join(n).display().to_string();
    let o = terramem(&[
        "simulate",
        "--out",
        &d("a.mcap"),
        "--seconds",
        "8",
        "--seed",
        "5",
        "--size",
        "320x240",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let o = terramem(&["replay", &d("a.mcap"), "--partial", &d("a.tmpart")]);
    assert!(o.status.success(), "{}", text(&o));
    let o = terramem(&["merge", &d("a.tmpart"), "--partial", &d("m.tmpart")]);
    assert!(o.status.success(), "{}", text(&o));
    let o = terramem(&[
        "merge",
        &d("m.tmpart"),
        "--bank",
        &d("bank"),
        "--clusters",
        "10",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(dir.path().join("bank/bank.json").is_file());
    // a part cut short (a copy interrupted mid-way)
    let bytes = std::fs::read(dir.path().join("a.tmpart")).unwrap();
    std::fs::write(dir.path().join("cut.tmpart"), &bytes[..bytes.len() / 2]).unwrap();
    let o = terramem(&[
        "merge",
        &d("a.tmpart"),
        &d("cut.tmpart"),
        "--bank",
        &d("bank2"),
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(text(&o).contains("cut.tmpart is truncated"), "{}", text(&o));
    assert!(!dir.path().join("bank2").exists());
    // not a partial at all
    let o = terramem(&["merge", &d("a.mcap"), "--bank", &d("bank2")]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(
        text(&o).contains("a.mcap is not a partial bank"),
        "{}",
        text(&o)
    );
    // the output holds a bank that is not among the inputs
    let before = std::fs::read(dir.path().join("bank/bank.json")).unwrap();
    let o = terramem(&["merge", &d("a.tmpart"), "--bank", &d("bank")]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(text(&o).contains("holds a bank already"), "{}", text(&o));
    assert_eq!(
        std::fs::read(dir.path().join("bank/bank.json")).unwrap(),
        before
    );
    // named among the inputs, it is folded in and rebuilt in place
    let o = terramem(&[
        "merge",
        &d("bank"),
        &d("a.tmpart"),
        "--bank",
        &d("bank"),
        "--clusters",
        "10",
    ]);
    assert!(o.status.success(), "{}", text(&o));
}
