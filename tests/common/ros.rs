//! Helpers for the ROS 2 tests: a node and a player in this process on a private
//! `ROS_DOMAIN_ID` over loopback, and a listener of `/diagnostics`.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use terramem::log::msg::DiagnosticArray;
use terramem::ros::args::{parse_value, RosArgs};
use terramem::ros::dds::{Participant, Qos};
use terramem::ros::node::{run_node, NodeParams, NodeSummary};
use terramem::ros::play::{play, PlayParams, PlaySummary};

/// A domain for one test: `base` offset by this process's id, so that two test runs on one
/// machine do not hear each other.
pub fn domain(base: u16) -> u16 {
    let spread = (std::process::id() % 8) as u16 * 20;
    40 + spread + base
}

/// ROS arguments on `domain` with `-p name:=value` pairs.
pub fn ros(domain: u16, params: &[(&str, &str)]) -> RosArgs {
    RosArgs {
        domain_id: domain,
        params: params
            .iter()
            .map(|(k, v)| (k.to_string(), parse_value(v)))
            .collect(),
        ..RosArgs::default()
    }
}

/// A node running in a thread.
pub struct RunningNode {
    pub stop: Arc<AtomicBool>,
    handle: Option<JoinHandle<Result<NodeSummary, String>>>,
}

impl RunningNode {
    /// Starts the node and waits until it is up.
    pub fn start(params: NodeParams) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let (tx, rx) = mpsc::channel();
        let s = stop.clone();
        let handle = std::thread::spawn(move || {
            run_node(&params, s, &mut |_| {
                let _ = tx.send(());
            })
            .map_err(|e| e.to_string())
        });
        rx.recv_timeout(Duration::from_secs(30))
            .expect("the node came up");
        RunningNode {
            stop,
            handle: Some(handle),
        }
    }

    /// Stops it (as SIGINT does) and returns what it did.
    pub fn stop(mut self) -> NodeSummary {
        self.stop.store(true, Ordering::SeqCst);
        self.handle
            .take()
            .expect("running")
            .join()
            .expect("node thread")
            .expect("the node ended without an error")
    }
}

impl Drop for RunningNode {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

/// Node settings for `robot`'s drives on `ros`, learning or not.
pub fn node_params(
    bank: &Path,
    ros: RosArgs,
    learn: bool,
    predictions: Option<PathBuf>,
) -> NodeParams {
    NodeParams {
        robot: terramem::robot::Robot::builtin(),
        bank: bank.to_path_buf(),
        out_bank: None,
        checkpoint_every_s: 30.0,
        predictions,
        ros,
        agent: terramem::agent::AgentParams {
            learn,
            ..Default::default()
        },
        outputs: Default::default(),
    }
}

/// Plays `log` on `ros` (blocking).
pub fn play_log(
    log: &Path,
    ros: RosArgs,
    clock: bool,
    looping_for: Option<Duration>,
) -> PlaySummary {
    play_with(log, ros, clock, looping_for, &[], &[])
}

/// Plays `log` with topic filters (blocking); `looping_for` loops it until that time passed.
pub fn play_with(
    log: &Path,
    ros: RosArgs,
    clock: bool,
    looping_for: Option<Duration>,
    topics: &[&str],
    exclude: &[&str],
) -> PlaySummary {
    let params = PlayParams {
        log: log.display().to_string(),
        rate: 1.0,
        clock,
        looping: looping_for.is_some(),
        delay_s: 1.0,
        topics: topics.iter().map(|s| s.to_string()).collect(),
        exclude: exclude.iter().map(|s| s.to_string()).collect(),
        ros,
    };
    let stop = Arc::new(AtomicBool::new(false));
    if let Some(d) = looping_for {
        let s = stop.clone();
        std::thread::spawn(move || {
            std::thread::sleep(d);
            s.store(true, Ordering::SeqCst);
        });
    }
    play(&params, &stop, &mut |_| {}).expect("play")
}

/// One status as heard: level, message and values.
pub type Heard = (u8, String, Vec<(String, String)>);

/// Every `/diagnostics` message heard on `domain`, collected by a thread.
pub struct DiagnosticsListener {
    pub heard: Arc<Mutex<Vec<(Instant, DiagnosticArray)>>>,
    stop: Arc<AtomicBool>,
    handle: Option<JoinHandle<()>>,
}

impl DiagnosticsListener {
    pub fn start(domain: u16) -> Self {
        let heard = Arc::new(Mutex::new(Vec::new()));
        let stop = Arc::new(AtomicBool::new(false));
        let (h, s) = (heard.clone(), stop.clone());
        let handle = std::thread::spawn(move || {
            let p =
                Participant::new(domain, "/", "diagnostics_listener", &[]).expect("participant");
            let r = p
                .reader(
                    "/diagnostics",
                    "diagnostic_msgs/msg/DiagnosticArray",
                    Qos::reader(50, false),
                )
                .expect("reader");
            while !s.load(Ordering::SeqCst) {
                while let Ok(Some(sample)) = r.take() {
                    let d = DiagnosticArray::decode(&sample.payload).expect("diagnostics decode");
                    h.lock().unwrap().push((Instant::now(), d));
                }
                std::thread::sleep(Duration::from_millis(20));
            }
        });
        DiagnosticsListener {
            heard,
            stop,
            handle: Some(handle),
        }
    }

    /// The statuses named `name` heard so far: (level, message, values).
    pub fn statuses(&self, name: &str) -> Vec<Heard> {
        self.heard
            .lock()
            .unwrap()
            .iter()
            .flat_map(|(_, d)| d.status.iter())
            .filter(|s| s.name == name)
            .map(|s| (s.level, s.message.clone(), s.values.clone()))
            .collect()
    }

    pub fn stop(mut self) -> Vec<(Instant, DiagnosticArray)> {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
        std::mem::take(&mut *self.heard.lock().unwrap())
    }
}

/// The JSON lines of a predictions file, by stamp.
pub fn predictions_by_stamp(path: &Path) -> std::collections::BTreeMap<i64, serde_json::Value> {
    std::fs::read_to_string(path)
        .expect("predictions file")
        .lines()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).expect("json line");
            (v["stamp_ns"].as_i64().expect("stamp"), v)
        })
        .collect()
}
