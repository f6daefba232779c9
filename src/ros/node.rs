//! `terramem node`: the online agent on live ROS 2 topics. It runs the same agent and drive
//! loop as `run` over a [`LiveSource`], and publishes under its name (`/terramem` by
//! default) what a planner reads: the costmap (Nav2's `StaticLayer`, with its updates), a grid
//! per VTI, a speed-filter mask from resistance, JPEG overlays, the contract's predictions
//! and `/diagnostics`. It checkpoints atomically, and on SIGINT or SIGTERM it writes a last
//! checkpoint and returns.

use super::args::{as_bool, as_f64, RosArgs};
use super::dds::{wall_ns, Participant, Qos, RawWriter};
use super::live::{ros_now, InputStatus, LiveSource, CLOCK_JUMP_S, PROBLEM_WARN_S};
use super::RosError;
use crate::agent::checkpoint::{load_checkpoint, Checkpointer};
use crate::agent::drive::{drive_agent, Observer};
use crate::agent::output::{
    badness, costmap, map_grid, map_layers, overlay_message, CostWeights, OutputParams,
};
use crate::agent::run::LatencyHistogram;
use crate::agent::{Agent, AgentError, AgentParams, FrameOutcome};
use crate::log::msg::{
    CostmapFilterInfo, DiagnosticArray, DiagnosticStatus, Header, OccupancyGrid,
    OccupancyGridUpdate, StringMsg, Time,
};
use crate::predict::fusion::MapLayer;
use crate::robot::Robot;
use crate::vti::{Vti, VtiKind};
use ros2_client::parameters::ParameterValue;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// The node's name when `--ros-args -r __node:=…` does not give one.
pub const DEFAULT_NODE_NAME: &str = "terramem";

/// The full costmap (and the per-VTI grids) go out at least this often (s); in between only
/// the changed window goes to `~/costmap_updates`.
const FULL_MAP_EVERY_S: f64 = 1.0;

/// An input is stale when nothing came for this long (s).
const STALE_S: f64 = 1.0;
/// camera_info may come rarely (some drivers latch it); stale after this long (s).
const STALE_CAMERA_INFO_S: f64 = 10.0;

/// Settings of `terramem node`.
#[derive(Debug, Clone)]
pub struct NodeParams {
    pub robot: Robot,
    /// The bank to start from; started cold when missing (learning on).
    pub bank: PathBuf,
    /// Where the learnt bank goes (default: `bank`).
    pub out_bank: Option<PathBuf>,
    /// Checkpoint every this many seconds of ROS time.
    pub checkpoint_every_s: f64,
    /// Every frame's predictions also go here (JSON Lines), moved into place at the end.
    pub predictions: Option<PathBuf>,
    pub ros: RosArgs,
    pub agent: AgentParams,
    /// Overlay cadence and quality, and the costmap's default blend (the `cost_weight_*`
    /// parameters override it).
    pub outputs: OutputParams,
}

/// What a node's life did.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct NodeSummary {
    pub node: String,
    pub domain_id: u16,
    pub frames: u64,
    pub frames_dropped: u64,
    pub latency_median_ms: Option<f64>,
    pub latency_p99_ms: Option<f64>,
    pub labels_learned: u64,
    pub exemplars: usize,
    pub checkpoints: u64,
    pub clock_resets: u64,
    /// Messages skipped as bad.
    pub problems: u64,
}

/// The parameters the node declares (readable with `ros2 param get`), with `-p` values or
/// their defaults.
fn declared(params: &NodeParams) -> Vec<(String, ParameterValue)> {
    let w = params.outputs.cost.0;
    let mut out = vec![
        ("use_sim_time".to_string(), ParameterValue::Boolean(false)),
        (
            "cost_weight_resistance".into(),
            ParameterValue::Double(w.resistance),
        ),
        (
            "cost_weight_roughness".into(),
            ParameterValue::Double(w.roughness),
        ),
        (
            "cost_weight_friction".into(),
            ParameterValue::Double(w.friction),
        ),
        (
            "overlay_every".into(),
            ParameterValue::Integer(params.outputs.overlay_every as i64),
        ),
        ("learn".into(), ParameterValue::Boolean(params.agent.learn)),
        (
            "checkpoint_every_s".into(),
            ParameterValue::Double(params.checkpoint_every_s),
        ),
        (
            "bank".into(),
            ParameterValue::String(params.bank.display().to_string()),
        ),
    ];
    for (name, value) in &mut out {
        if let Some(v) = params.ros.param(name) {
            *value = v.clone();
        }
    }
    for (name, _) in &params.ros.params {
        if !out.iter().any(|(n, _)| n == name) {
            tracing::warn!("parameter {name} is not one of terramem's: ignored");
        }
    }
    out
}

/// What the diagnostics report of the agent, shared with their thread.
#[derive(Debug, Clone, Default)]
struct AgentStatus {
    latencies: Option<LatencyHistogram>,
    frames: u64,
    frames_skipped: u64,
    labels_learned: u64,
    exemplars: usize,
    learning: bool,
    last_checkpoint: Option<(String, Instant)>,
    checkpoint_error: Option<String>,
    clock_resets: u64,
}

/// The node's publishers.
struct Publishers {
    costmap: RawWriter,
    updates: RawWriter,
    grids: Vec<RawWriter>,
    overlays: Vec<RawWriter>,
    predictions: RawWriter,
    speed_mask: RawWriter,
    filter_info: RawWriter,
}

impl Publishers {
    fn new(p: &Participant, resolve: &dyn Fn(&str) -> String) -> Result<Self, RosError> {
        let grid_t = "nav_msgs/msg/OccupancyGrid";
        let grids = VtiKind::ALL
            .iter()
            .map(|k| p.writer(&resolve(&format!("~/{}", k.name())), grid_t, Qos::LATCHED))
            .collect::<Result<_, _>>()?;
        let overlays = VtiKind::ALL
            .iter()
            .map(|k| {
                p.writer(
                    &resolve(&format!("~/overlay/{}/compressed", k.name())),
                    "sensor_msgs/msg/CompressedImage",
                    Qos::SENSOR,
                )
            })
            .collect::<Result<_, _>>()?;
        Ok(Self {
            costmap: p.writer(&resolve("~/costmap"), grid_t, Qos::LATCHED)?,
            updates: p.writer(
                &resolve("~/costmap_updates"),
                "map_msgs/msg/OccupancyGridUpdate",
                Qos::DEFAULT,
            )?,
            grids,
            overlays,
            predictions: p.writer(
                &resolve("~/predictions"),
                "std_msgs/msg/String",
                Qos::DEFAULT,
            )?,
            speed_mask: p.writer(&resolve("~/speed_mask"), grid_t, Qos::LATCHED)?,
            filter_info: p.writer(
                &resolve("~/costmap_filter_info"),
                "nav2_msgs/msg/CostmapFilterInfo",
                Qos::LATCHED,
            )?,
        })
    }
}

/// Nav2's speed filter mask from resistance: each cell's speed limit in % of the maximum,
/// `100 − 70 × badness` (30 % on the worst ground), read with base 0 and multiplier 1
/// ([`CostmapFilterInfo`] type 1); 0 (Nav2's "no limit") where resistance is unknown (Nav2
/// takes −1 as invalid in a filter mask).
pub fn speed_mask(layers: &[MapLayer; 3], stamp_ns: i64) -> OccupancyGrid {
    let layer = &layers[VtiKind::Resistance as usize];
    let mut g = map_grid(layer, VtiKind::Resistance, stamp_ns);
    for (c, v) in g.data.iter_mut().zip(&layer.values) {
        *c = match v {
            Some(v) => (100.0 - 70.0 * badness(VtiKind::Resistance, *v)).round() as i8,
            None => 0,
        };
    }
    g
}

/// The window of `new` that differs from `old` (same geometry), as an update; `None` when
/// nothing changed.
pub fn changed_window(old: &OccupancyGrid, new: &OccupancyGrid) -> Option<OccupancyGridUpdate> {
    let (w, h) = (new.info.width as usize, new.info.height as usize);
    let (mut x0, mut y0, mut x1, mut y1) = (usize::MAX, usize::MAX, 0, 0);
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            if old.data.get(i) != new.data.get(i) {
                x0 = x0.min(x);
                y0 = y0.min(y);
                x1 = x1.max(x);
                y1 = y1.max(y);
            }
        }
    }
    if x0 == usize::MAX {
        return None;
    }
    let mut data = Vec::with_capacity((x1 - x0 + 1) * (y1 - y0 + 1));
    for y in y0..=y1 {
        data.extend_from_slice(&new.data[y * w + x0..=y * w + x1]);
    }
    Some(OccupancyGridUpdate {
        header: new.header.clone(),
        x: x0 as i32,
        y: y0 as i32,
        width: (x1 - x0 + 1) as u32,
        height: (y1 - y0 + 1) as u32,
        data,
    })
}

/// Whether two grids cover the same cells.
fn same_geometry(a: &OccupancyGrid, b: &OccupancyGrid) -> bool {
    a.info.width == b.info.width
        && a.info.height == b.info.height
        && a.info.resolution == b.info.resolution
        && a.info.origin_position == b.info.origin_position
        && a.header.frame_id == b.header.frame_id
}

/// The node's work around the agent: publishing, checkpoints, latencies.
struct NodeObserver<'a> {
    participant: &'a Participant,
    pubs: &'a Publishers,
    checkpoints: &'a mut Checkpointer,
    status: Arc<Mutex<AgentStatus>>,
    inputs: Arc<Mutex<InputStatus>>,
    latencies: &'a mut LatencyHistogram,
    /// The latencies of the current 10 s window (what `/diagnostics` reports), and when it began.
    window: &'a mut (LatencyHistogram, Instant),
    outputs: OutputParams,
    /// The costmap as last published in full, and when (wall).
    last_full: &'a mut Option<(OccupancyGrid, Instant)>,
    /// The costmap with the updates published since applied.
    current: &'a mut Option<OccupancyGrid>,
    frames: &'a mut u64,
    jsonl: &'a mut Option<crate::fsio::AtomicFile>,
    /// Checkpoint period (s).
    every_s: f64,
    use_sim_time: bool,
    /// Labels learnt by the agents before the last clock reset.
    labels_before: u64,
}

impl NodeObserver<'_> {
    fn weights(&self) -> CostWeights {
        let get = |name: &str, default: f64| match self.participant.parameter(name) {
            Some(v) => as_f64(name, &v).unwrap_or(default),
            None => default,
        };
        let d = self.outputs.cost.0;
        CostWeights(Vti {
            resistance: get("cost_weight_resistance", d.resistance),
            roughness: get("cost_weight_roughness", d.roughness),
            friction: get("cost_weight_friction", d.friction),
        })
    }

    fn overlay_every(&self) -> u64 {
        match self.participant.parameter("overlay_every") {
            Some(ParameterValue::Integer(n)) if n >= 1 => n as u64,
            _ => self.outputs.overlay_every.max(1),
        }
    }

    fn publish_maps(&mut self, agent: &Agent, stamp_ns: i64) -> Result<(), RosError> {
        let Some(map) = agent.map() else {
            return Ok(());
        };
        let layers = map_layers(map);
        let cm = costmap(&layers, self.weights(), stamp_ns);
        let full_due = match &*self.last_full {
            None => true,
            Some((last, at)) => {
                !same_geometry(last, &cm) || at.elapsed().as_secs_f64() >= FULL_MAP_EVERY_S
            }
        };
        if full_due {
            self.pubs.costmap.write(cm.encode())?;
            for ((k, w), layer) in VtiKind::ALL.iter().zip(&self.pubs.grids).zip(&layers) {
                w.write(map_grid(layer, *k, stamp_ns).encode())?;
            }
            self.pubs
                .speed_mask
                .write(speed_mask(&layers, stamp_ns).encode())?;
            *self.current = Some(cm.clone());
            *self.last_full = Some((cm, Instant::now()));
        } else if let Some((full, _)) = self.last_full.as_ref() {
            // each update covers every cell changed since the latched full map, so that a
            // subscriber that missed one (or joined late) is whole again with the next
            if self.current.as_ref() != Some(&cm) {
                if let Some(update) = changed_window(full, &cm) {
                    self.pubs.updates.write(update.encode())?;
                }
                *self.current = Some(cm);
            }
        }
        Ok(())
    }

    /// ROS time now, for the latency from an image's stamp.
    fn ros_now(&self) -> Option<i64> {
        let sim = self.inputs.lock().ok().and_then(|s| s.sim);
        ros_now(self.use_sim_time, sim, wall_ns())
    }
}

fn agent_err(e: RosError) -> AgentError {
    AgentError::Output {
        what: "ROS 2 topics".into(),
        why: e.to_string(),
    }
}

impl Observer for NodeObserver<'_> {
    fn frame(
        &mut self,
        agent: &Agent,
        f: &FrameOutcome,
        _latency_s: f64,
    ) -> Result<(), AgentError> {
        let n = *self.frames;
        *self.frames += 1;
        let pred = &f.prediction;
        let json = serde_json::to_string(pred).map_err(|e| AgentError::Output {
            what: "predictions".into(),
            why: e.to_string(),
        })?;
        if let Some(w) = self.jsonl.as_mut() {
            use std::io::Write;
            let path = w.path().display().to_string();
            writeln!(w, "{json}").map_err(|e| AgentError::Output {
                what: path,
                why: e.to_string(),
            })?;
        }
        self.pubs
            .predictions
            .write(StringMsg { data: json }.encode())
            .map_err(agent_err)?;
        self.publish_maps(agent, pred.stamp_ns).map_err(agent_err)?;
        // the latency: from the image's header stamp (on the ROS clock) to the costmap's
        // publication; from its arrival when the camera stamps on another clock
        let image = self
            .inputs
            .lock()
            .ok()
            .and_then(|s| s.last_image)
            .filter(|(_, t, _)| *t == pred.stamp_ns);
        let stamp_latency = image.and_then(|(_, _, stamp)| {
            self.ros_now()
                .map(|now| (now - stamp) as f64 * 1e-6)
                .filter(|ms| (0.0..10_000.0).contains(ms))
        });
        let arrival_latency = image.map(|(wall, _, _)| (wall_ns() - wall) as f64 * 1e-6);
        if let Some(ms) = stamp_latency.or(arrival_latency) {
            self.latencies.add(ms);
            self.window.0.add(ms);
        }
        let every = self.overlay_every();
        if n.is_multiple_of(every) {
            for (k, w) in VtiKind::ALL.iter().zip(&self.pubs.overlays) {
                let msg = overlay_message(&f.image, pred, *k, self.outputs.jpeg_quality)?;
                w.write(msg).map_err(agent_err)?;
            }
        }
        if let Ok(mut s) = self.status.lock() {
            s.latencies = Some(self.window.0.clone());
            if self.window.1.elapsed() >= Duration::from_secs(10) {
                *self.window = (LatencyHistogram::new(), Instant::now());
            }
            s.frames = *self.frames;
            s.labels_learned = self.labels_before + agent.stats().labels_learned;
            s.exemplars = agent.stats().exemplars;
            s.frames_skipped = agent.stats().frames_undecodable;
        }
        Ok(())
    }
    fn skipped(&mut self, why: &str) {
        tracing::warn!("{why}: frame skipped");
        if let Ok(mut s) = self.status.lock() {
            s.frames_skipped += 1;
        }
    }
    fn stepped(&mut self, agent: &Agent) -> Result<(), AgentError> {
        if agent.params().learn {
            match self
                .checkpoints
                .maybe_save(agent.bank(), agent.bank_version(), agent.now_ns())
            {
                Ok(true) => {
                    if let Ok(mut s) = self.status.lock() {
                        s.last_checkpoint =
                            Some((self.checkpoints.dir().display().to_string(), Instant::now()));
                    }
                }
                Ok(false) => {}
                Err(e) => {
                    // a robot keeps driving: the error is reported, the node goes on and tries
                    // again at the next checkpoint (a full disk may be freed)
                    tracing::error!("{e}; trying again in {:.0} s", self.every_s);
                    if let Ok(mut s) = self.status.lock() {
                        s.checkpoint_error = Some(e.to_string());
                    }
                    let dir = self.checkpoints.dir().to_path_buf();
                    *self.checkpoints = Checkpointer::new(&dir, self.every_s, u64::MAX);
                }
            }
        }
        Ok(())
    }
    fn keeps_input_errors(&self) -> bool {
        true
    }
}

/// The `/diagnostics` message: the agent's figures, then one status per input role.
fn diagnostics(
    node: &str,
    robot: &Robot,
    resolve: &dyn Fn(&str) -> String,
    agent: &AgentStatus,
    inputs: &InputStatus,
    stamp_ns: i64,
) -> DiagnosticArray {
    let now = wall_ns();
    let ms = |x: Option<f64>| x.map_or("-".to_string(), |v| format!("{v:.1}"));
    let median = agent.latencies.as_ref().and_then(|h| h.quantile_ms(0.5));
    let p99 = agent.latencies.as_ref().and_then(|h| h.quantile_ms(0.99));
    let period_ms = 1000.0 / 15.0;
    let (level, message) = match (&agent.checkpoint_error, p99) {
        (Some(e), _) => (2, format!("checkpoint failed: {e}")),
        (None, Some(p)) if p > period_ms => (
            1,
            format!("p99 latency {p:.1} ms is above a 15 Hz camera's frame period"),
        ),
        (None, _) if agent.frames == 0 => (1, "no frame predicted yet".to_string()),
        _ => (0, "predicting".to_string()),
    };
    let mut status = vec![DiagnosticStatus {
        level,
        name: format!("{}: prediction", node.trim_start_matches('/')),
        message,
        hardware_id: node.to_string(),
        values: vec![
            ("latency_median_ms (last 10 s)".into(), ms(median)),
            ("latency_p99_ms (last 10 s)".into(), ms(p99)),
            ("frames".into(), agent.frames.to_string()),
            ("frames_dropped".into(), inputs.frames_dropped.to_string()),
            ("frames_skipped".into(), agent.frames_skipped.to_string()),
            ("labels_learned".into(), agent.labels_learned.to_string()),
            ("bank_exemplars".into(), agent.exemplars.to_string()),
            ("learning".into(), agent.learning.to_string()),
            (
                "last_checkpoint".into(),
                agent
                    .last_checkpoint
                    .as_ref()
                    .map_or("none".into(), |(p, at)| {
                        format!("{p} ({:.0} s ago)", at.elapsed().as_secs_f64())
                    }),
            ),
            ("clock_resets".into(), agent.clock_resets.to_string()),
        ],
    }];
    let t = &robot.topics;
    let roles: Vec<(&str, Vec<String>, f64)> = vec![
        (
            "camera",
            vec![t.image.clone(), t.image_raw.clone()],
            STALE_S,
        ),
        (
            "camera_info",
            vec![t.camera_info.clone()],
            STALE_CAMERA_INFO_S,
        ),
        // /tf_static is latched: heard once is enough
        ("tf", vec![t.tf_static.clone(), t.tf.clone()], f64::INFINITY),
        ("imu", vec![t.imu.clone()], STALE_S),
        ("wheels", t.joint_states.clone(), STALE_S),
        ("odom", vec![t.odom.clone()], STALE_S),
    ];
    for (role, topics, stale_s) in roles {
        let resolved: Vec<String> = topics.iter().map(|x| resolve(x)).collect();
        let heard: Vec<(&String, i64, u64)> = resolved
            .iter()
            .filter_map(|r| {
                let s = inputs.topics.get(r)?;
                Some((r, s.last_wall_ns?, s.messages))
            })
            .collect();
        let freshest = heard.iter().max_by_key(|(_, t, _)| *t);
        let since_start = (now - inputs.started_wall_ns) as f64 * 1e-9;
        let (level, message) = match freshest {
            None => (
                if since_start > 2.0 { 2 } else { 1 },
                format!(
                    "missing: nothing heard on {} in {since_start:.0} s",
                    resolved.join(" or ")
                ),
            ),
            Some((topic, last, _)) => {
                let age = (now - last) as f64 * 1e-9;
                if age > stale_s {
                    (1, format!("stale: last message on {topic} {age:.1} s ago"))
                } else {
                    (0, format!("ok: {topic}"))
                }
            }
        };
        let mut values: Vec<(String, String)> = heard
            .iter()
            .map(|(topic, _, n)| (format!("{topic} messages"), n.to_string()))
            .collect();
        for r in &resolved {
            if let Some(p) = inputs.problems.get(r) {
                for (why, n) in p {
                    values.push((format!("{r} skipped"), format!("{n} × {why}")));
                }
            }
        }
        let recent_problem = resolved.iter().any(|r| {
            inputs
                .topics
                .get(r)
                .and_then(|t| t.last_problem_wall_ns)
                .is_some_and(|at| ((now - at) as f64) * 1e-9 < PROBLEM_WARN_S)
        });
        for r in &resolved {
            if let Some(t) = inputs.topics.get(r) {
                if let Some(e) = &t.transport_error {
                    values.push((
                        format!("{r} undeliverable"),
                        format!("{} × {e}", t.transport_errors),
                    ));
                }
            }
        }
        let (level, message) = if level == 0 && recent_problem {
            (
                1,
                format!("{message}; messages skipped in the last {PROBLEM_WARN_S:.0} s"),
            )
        } else {
            (level, message)
        };
        status.push(DiagnosticStatus {
            level,
            name: format!("{}: input {role}", node.trim_start_matches('/')),
            message,
            hardware_id: node.to_string(),
            values,
        });
    }
    DiagnosticArray {
        header: Header {
            stamp: Time::from_nanos(stamp_ns),
            frame_id: String::new(),
        },
        status,
    }
}

/// Runs the node until `stop` is raised (SIGINT, SIGTERM). `ready` is called once it is
/// subscribed and advertised.
pub fn run_node(
    params: &NodeParams,
    stop: Arc<AtomicBool>,
    ready: &mut dyn FnMut(&str),
) -> Result<NodeSummary, RosError> {
    let params = &NodeParams {
        ros: params.ros.for_node(DEFAULT_NODE_NAME),
        ..params.clone()
    };
    let name = params
        .ros
        .node_name
        .clone()
        .unwrap_or_else(|| DEFAULT_NODE_NAME.to_string());
    let decl = declared(params);
    let use_sim_time = decl
        .iter()
        .find(|(n, _)| n == "use_sim_time")
        .map(|(n, v)| as_bool(n, v))
        .transpose()?
        .unwrap_or(false);
    let learn = decl
        .iter()
        .find(|(n, _)| n == "learn")
        .map(|(n, v)| as_bool(n, v))
        .transpose()?
        .unwrap_or(params.agent.learn);
    let participant = Participant::new(params.ros.domain_id, params.ros.namespace(), &name, &decl)?;
    let fq = participant.fully_qualified_name();
    let ros = params.ros.clone();
    let node_name = name.clone();
    let resolve = move |t: &str| ros.resolve(&node_name, t);
    let pubs = Publishers::new(&participant, &resolve)?;
    pubs.filter_info.write(
        CostmapFilterInfo {
            header: Header {
                stamp: Time::from_nanos(0),
                frame_id: "odom".into(),
            },
            filter_type: 1,
            filter_mask_topic: resolve("~/speed_mask"),
            base: 0.0,
            multiplier: 1.0,
        }
        .encode(),
    )?;
    let mut source = LiveSource::new(
        &participant,
        params.robot.clone(),
        &resolve,
        use_sim_time,
        stop.clone(),
    )?;

    let bank = load_checkpoint(&params.bank).map_err(|e| RosError::Agent(e.into()))?;
    if bank.is_none() && !learn {
        return Err(RosError::Agent(AgentError::NoBank(
            params.bank.display().to_string(),
        )));
    }
    let mut agent_params = params.agent.clone();
    agent_params.learn = learn;
    agent_params.log_name = fq.clone();
    let mut agent = Agent::new(bank, &params.robot, agent_params.clone())?;
    let out_bank = params
        .out_bank
        .clone()
        .unwrap_or_else(|| params.bank.clone());
    let mut checkpoints = Checkpointer::new(&out_bank, params.checkpoint_every_s, 0);

    let status = Arc::new(Mutex::new(AgentStatus {
        learning: learn,
        ..Default::default()
    }));
    let inputs = source.status();
    // /diagnostics at 1 Hz, from its own thread: inputs that stop are reported while the
    // drive loop waits for them
    let diag_writer = participant.writer(
        "/diagnostics",
        "diagnostic_msgs/msg/DiagnosticArray",
        Qos::DEFAULT,
    )?;
    let diag_stop = Arc::new(AtomicBool::new(false));
    let diag_thread = {
        let (status, inputs, stop) = (status.clone(), inputs.clone(), diag_stop.clone());
        let robot = params.robot.clone();
        let (fq, ros, node_name) = (fq.clone(), params.ros.clone(), name.clone());
        std::thread::Builder::new()
            .name("diagnostics".into())
            .spawn(move || {
                let resolve = |t: &str| ros.resolve(&node_name, t);
                while !stop.load(Ordering::Relaxed) {
                    let a = status.lock().map(|s| s.clone()).unwrap_or_default();
                    let i = inputs.lock().map(|s| s.clone()).unwrap_or_default();
                    let msg = diagnostics(&fq, &robot, &resolve, &a, &i, wall_ns());
                    if let Err(e) = diag_writer.write(msg.encode()) {
                        tracing::warn!("{e}");
                    }
                    for _ in 0..10 {
                        if stop.load(Ordering::Relaxed) {
                            break;
                        }
                        std::thread::sleep(Duration::from_millis(100));
                    }
                }
            })
            .map_err(|e| RosError::Dds {
                what: "starting the diagnostics thread".into(),
                why: e.to_string(),
            })?
    };
    tracing::info!(
        node = %fq,
        domain = params.ros.domain_id,
        use_sim_time,
        learn,
        "node up: subscribed to the robot's topics, publishing {}",
        resolve("~/costmap")
    );
    ready(&fq);

    let mut latencies = LatencyHistogram::new();
    let mut window = (LatencyHistogram::new(), Instant::now());
    let mut last_full = None;
    let mut current = None;
    let mut frames = 0u64;
    let mut jsonl = match &params.predictions {
        Some(p) => Some(crate::fsio::AtomicFile::create(p).map_err(|e| {
            RosError::Agent(AgentError::Output {
                what: p.display().to_string(),
                why: e.to_string(),
            })
        })?),
        None => None,
    };
    let mut clock_resets = 0u64;
    let mut labels_before = 0u64;
    let result: Result<(), RosError> = (|| {
        loop {
            let pass = {
                let mut observer = NodeObserver {
                    participant: &participant,
                    pubs: &pubs,
                    checkpoints: &mut checkpoints,
                    status: status.clone(),
                    inputs: inputs.clone(),
                    latencies: &mut latencies,
                    window: &mut window,
                    outputs: params.outputs,
                    last_full: &mut last_full,
                    current: &mut current,
                    frames: &mut frames,
                    jsonl: &mut jsonl,
                    every_s: params.checkpoint_every_s,
                    use_sim_time,
                    labels_before,
                };
                drive_agent(&mut agent, &mut source, &mut observer, &stop)?
            };
            if let Some(e) = pass.input_error {
                tracing::warn!("{e}");
            }
            match source.take_jump() {
                Some((from, to)) if !stop.load(Ordering::Relaxed) => {
                    clock_resets += 1;
                    tracing::warn!(
                        "the clock jumped back {:.1} s (from {:.3} s to {:.3} s, more than {CLOCK_JUMP_S} s): \
                         the labels waiting were learnt, then poses, wheel tracks and the terrain map were reset; the bank is kept",
                        (from - to) as f64 * 1e-9,
                        from as f64 * 1e-9,
                        to as f64 * 1e-9
                    );
                    agent.finish();
                    if learn {
                        save_now(&mut checkpoints, &agent, &status);
                    }
                    labels_before += agent.stats().labels_learned;
                    let bank = agent.bank().cloned();
                    agent = Agent::new(bank, &params.robot, agent_params.clone())?;
                    checkpoints = Checkpointer::new(
                        &out_bank,
                        params.checkpoint_every_s,
                        agent.bank_version(),
                    );
                    last_full = None;
                    current = None;
                    if let Ok(mut s) = status.lock() {
                        s.clock_resets = clock_resets;
                    }
                }
                _ => break,
            }
        }
        Ok(())
    })();
    // the last checkpoint, whatever ended the loop
    if learn {
        if let Err(e) = checkpoints.finish(agent.bank(), agent.bank_version(), agent.now_ns()) {
            tracing::error!("last checkpoint: {e}");
        }
    }
    diag_stop.store(true, Ordering::Relaxed);
    let _ = diag_thread.join();
    result?;
    if let Some(w) = jsonl {
        let path = w.path().display().to_string();
        w.commit().map_err(|e| {
            RosError::Agent(AgentError::Output {
                what: path,
                why: e.to_string(),
            })
        })?;
    }
    let summary = NodeSummary {
        node: fq,
        domain_id: params.ros.domain_id,
        frames,
        frames_dropped: source.frames_dropped(),
        latency_median_ms: latencies.quantile_ms(0.5),
        latency_p99_ms: latencies.quantile_ms(0.99),
        labels_learned: labels_before + agent.stats().labels_learned,
        exemplars: agent.stats().exemplars,
        checkpoints: checkpoints.saves(),
        clock_resets,
        problems: source_problems(&source),
    };
    Ok(summary)
}

fn source_problems(source: &LiveSource) -> u64 {
    use crate::pipeline::drive::Source;
    source.problems()
}

fn save_now(checkpoints: &mut Checkpointer, agent: &Agent, status: &Arc<Mutex<AgentStatus>>) {
    match checkpoints.save(agent.bank(), agent.bank_version(), agent.now_ns()) {
        Ok(true) => {
            if let Ok(mut s) = status.lock() {
                s.last_checkpoint = Some((checkpoints.dir().display().to_string(), Instant::now()));
            }
        }
        Ok(false) => {}
        Err(e) => tracing::error!("{e}"),
    }
}
