//! `terramem play`: a logged drive's topics published live, at the log's pace (or `--rate`
//! times it), each with the QoS a robot's driver gives it, with `/clock` on `--clock`, over and
//! over on `--loop`: what `ros2 bag play` does, for a user (or a test) without ROS.

use super::args::RosArgs;
use super::dds::{Participant, Qos, RawWriter};
use super::RosError;
use crate::log::msg::{Clock, Time};
use crate::log::open_sources;
use crate::log::reader::{MergedReader, ReadOptions};
use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// The player's node name.
pub const PLAYER_NODE_NAME: &str = "terramem_player";

/// Settings of `terramem play`.
#[derive(Debug, Clone)]
pub struct PlayParams {
    /// An MCAP file or a rosbag2 folder.
    pub log: String,
    /// Speed against the log's own (1: real time).
    pub rate: f64,
    /// Publish `/clock` (the log time) for nodes with `use_sim_time`.
    pub clock: bool,
    /// Start again from the beginning at the end (the clock jumps back).
    pub looping: bool,
    /// Wait this long (s) after advertising, so that subscribers discover the topics.
    pub delay_s: f64,
    /// Only these topics (all when empty).
    pub topics: Vec<String>,
    /// Never these topics.
    pub exclude: Vec<String>,
    pub ros: RosArgs,
}

impl PlayParams {
    /// Whether `topic` is played.
    pub fn plays(&self, topic: &str) -> bool {
        (self.topics.is_empty() || self.topics.iter().any(|t| t == topic))
            && !self.exclude.iter().any(|t| t == topic)
    }
}

/// What a play published.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct PlaySummary {
    pub messages: u64,
    pub passes: u64,
    pub log_seconds: f64,
    pub wall_seconds: f64,
}

/// The QoS a driver gives a topic: `/tf_static` latched, everything else ROS 2's default
/// (reliable, volatile), as most drivers and `ros2 bag record` offer.
pub fn driver_qos(topic: &str) -> Qos {
    if topic == "/tf_static" || topic.ends_with("/tf_static") {
        Qos {
            depth: 100,
            ..Qos::LATCHED
        }
    } else {
        Qos {
            depth: 50,
            ..Qos::DEFAULT
        }
    }
}

/// Publishes the log until its end (or forever on `looping`), or until `stop`.
pub fn play(
    params: &PlayParams,
    stop: &AtomicBool,
    progress: &mut dyn FnMut(f64),
) -> Result<PlaySummary, RosError> {
    if !(params.rate.is_finite() && params.rate > 0.0) {
        return Err(RosError::Args {
            why: format!("--rate {}: expected a positive number", params.rate),
        });
    }
    let params = &PlayParams {
        ros: params.ros.for_node(PLAYER_NODE_NAME),
        ..params.clone()
    };
    let name = params
        .ros
        .node_name
        .clone()
        .unwrap_or_else(|| PLAYER_NODE_NAME.to_string());
    let participant = Participant::new(params.ros.domain_id, params.ros.namespace(), &name, &[])?;
    let resolve = |t: &str| params.ros.resolve(&name, t);
    let clock = if params.clock {
        Some(participant.writer(&resolve("/clock"), "rosgraph_msgs/msg/Clock", Qos::DEFAULT)?)
    } else {
        None
    };
    let mut writers: HashMap<String, RawWriter> = HashMap::new();
    let started = Instant::now();
    let mut summary = PlaySummary::default();
    // advertise the topics of the drive's first seconds before the first message, then wait
    // for discovery (a topic that starts later is advertised when it does)
    {
        let mut reader = MergedReader::new(open_sources(&params.log, ReadOptions::default())?);
        let mut first = None;
        while let Some(raw) = reader.next_message()? {
            let t0 = *first.get_or_insert(raw.log_time_ns);
            let topic = raw.channel.topic.to_string();
            if params.plays(&topic) && !writers.contains_key(&topic) {
                let w = participant.writer(
                    &resolve(&topic),
                    &raw.channel.schema_name,
                    driver_qos(&topic),
                )?;
                writers.insert(topic, w);
            }
            if raw.log_time_ns.saturating_sub(t0) > 2_000_000_000 {
                break;
            }
        }
    }
    sleep_until(
        started + Duration::from_secs_f64(params.delay_s.max(0.0)),
        stop,
    );
    loop {
        summary.passes += 1;
        let mut reader = MergedReader::new(open_sources(&params.log, ReadOptions::default())?);
        let wall0 = Instant::now();
        let mut log0: Option<u64> = None;
        let mut last_clock: Option<u64> = None;
        let mut last_progress = Instant::now();
        while let Some(raw) = reader.next_message()? {
            if stop.load(Ordering::Relaxed) {
                break;
            }
            if !params.plays(&raw.channel.topic) {
                continue;
            }
            let t0 = *log0.get_or_insert(raw.log_time_ns);
            let dt = raw.log_time_ns.saturating_sub(t0) as f64 * 1e-9;
            sleep_until(wall0 + Duration::from_secs_f64(dt / params.rate), stop);
            if let Some(c) = &clock {
                if last_clock.is_none_or(|l| raw.log_time_ns > l) {
                    c.write(
                        Clock {
                            clock: Time::from_nanos(raw.log_time_ns as i64),
                        }
                        .encode(),
                    )?;
                    last_clock = Some(raw.log_time_ns);
                }
            }
            let topic = raw.channel.topic.to_string();
            let writer = match writers.get(&topic) {
                Some(w) => w,
                None => {
                    let w = participant.writer(
                        &resolve(&topic),
                        &raw.channel.schema_name,
                        driver_qos(&topic),
                    )?;
                    writers.entry(topic).or_insert(w)
                }
            };
            // a payload DDS cannot carry (big-endian CDR) is reported and skipped
            if let Err(e) = writer.write(raw.data) {
                tracing::warn!("{e}: message skipped");
                continue;
            }
            summary.messages += 1;
            summary.log_seconds = summary.log_seconds.max(dt);
            if last_progress.elapsed() >= Duration::from_millis(200) {
                progress(dt);
                last_progress = Instant::now();
            }
        }
        if !params.looping || stop.load(Ordering::Relaxed) {
            break;
        }
        tracing::info!(
            "end of {}: playing it again (the clock jumps back)",
            params.log
        );
    }
    summary.wall_seconds = started.elapsed().as_secs_f64();
    Ok(summary)
}

/// Sleeps until `when`, waking every 50 ms to look at `stop`.
fn sleep_until(when: Instant, stop: &AtomicBool) {
    loop {
        let now = Instant::now();
        if now >= when || stop.load(Ordering::Relaxed) {
            return;
        }
        std::thread::sleep((when - now).min(Duration::from_millis(50)));
    }
}
