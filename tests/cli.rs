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
/// tests/show.rs).
const WORKING: [&str; 10] = [
    "curve", "demo", "eval", "inspect", "labels", "paper", "replay", "run", "show", "simulate",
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
    assert!(!dir.path().join("x.mcap.part").exists());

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
