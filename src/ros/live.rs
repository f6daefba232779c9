//! Live topics as a drive: [`LiveSource`] subscribes to the robot file's topics (remapped by
//! `--ros-args`), stamps each message with the ROS time it arrived (the system clock, or the
//! last `/clock` under `use_sim_time`, as rcl and `ros2 bag record` do), decodes it with the
//! log's [`Decoder`] and hands the events to the one drive loop. When the agent falls behind
//! the camera it drops the oldest waiting frames, never the newest, and counts them; when the
//! clock jumps back (a looping player) it ends the pass so that the node can reset, and gives
//! the next pass the latched inputs again (the last `/tf_static` and camera_info).

use super::dds::{Participant, Qos, RawReader, RawSample};
use super::RosError;
use crate::log::msg::{Clock, CompressedImage, Image, MsgType};
use crate::log::reader::{ChannelInfo, RawMessage};
use crate::log::{Decoder, LogError, LogEvent, Role};
use crate::pipeline::drive::Source;
use crate::robot::Robot;
use ros2_client::dds::rustdds::mio1;
use std::collections::{BTreeMap, VecDeque};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// A clock step back larger than this (s) resets the node's time-dependent state.
pub const CLOCK_JUMP_S: f64 = 1.0;

/// Messages kept while waiting for the first `/clock` under `use_sim_time` (a latched
/// `/tf_static` comes at discovery, often before it).
const BEFORE_CLOCK: usize = 2_000;

/// A skipped message keeps its topic's status at WARN for this long (s).
pub const PROBLEM_WARN_S: f64 = 10.0;

/// How long a wait for messages blocks before the stop flag is looked at again.
const WAIT: Duration = Duration::from_millis(50);

/// What was heard of one subscribed topic (for `/diagnostics`).
#[derive(Debug, Clone, Default)]
pub struct TopicStatus {
    /// The role it is subscribed for.
    pub role: String,
    pub messages: u64,
    /// Wall time (ns) of the last message.
    pub last_wall_ns: Option<i64>,
    /// Samples DDS could not deliver, and the last reason.
    pub transport_errors: u64,
    pub transport_error: Option<String>,
    /// Wall time (ns) of the last message skipped as bad.
    pub last_problem_wall_ns: Option<i64>,
}

/// The inputs as the diagnostics see them, shared with the node's publisher thread.
#[derive(Debug, Clone, Default)]
pub struct InputStatus {
    /// By resolved topic name.
    pub topics: BTreeMap<String, TopicStatus>,
    /// Frames dropped because the agent was still busy with an older one.
    pub frames_dropped: u64,
    /// Messages skipped as bad (undecodable, NaN, unknown encoding), by topic and problem.
    pub problems: BTreeMap<String, BTreeMap<String, u64>>,
    /// Clock jumps back seen.
    pub clock_jumps: u64,
    /// The last image delivered: the wall time (ns) it arrived, its time as an event, and its
    /// header stamp.
    pub last_image: Option<(i64, i64, i64)>,
    /// When the source started (wall, ns).
    pub started_wall_ns: i64,
    /// The latest `/clock` and the wall time it arrived (ns).
    pub sim: Option<(i64, i64)>,
}

/// One subscription.
struct Sub {
    reader: RawReader,
    channel: Arc<ChannelInfo>,
    image: bool,
    /// `/tf_static` or camera_info: kept for after a clock reset.
    latched: Option<Latched>,
}

#[derive(Clone, Copy, PartialEq, Eq)]
enum Latched {
    TfStatic,
    CameraInfo,
}

/// The robot's live topics as a [`Source`].
pub struct LiveSource {
    name: String,
    decoder: Decoder,
    subs: Vec<Sub>,
    clock: Option<RawReader>,
    poll: mio1::Poll,
    events: mio1::Events,
    use_sim_time: bool,
    /// The latest `/clock` and the wall time it arrived.
    sim: Option<(i64, i64)>,
    pending: VecDeque<LogEvent>,
    /// Time of the latest event delivered.
    last_t_ns: Option<i64>,
    /// Set when the clock jumped back: the pass ends; [`LiveSource::take_jump`] clears it.
    jumped: Option<(i64, i64)>,
    /// Messages heard before the first `/clock` (under `use_sim_time`).
    before_clock: Vec<(usize, RawSample)>,
    /// The latest `/tf_static` messages (one per distinct payload, a few) and camera_info,
    /// given again after a clock reset: their publishers send them once.
    latched_tf: Vec<Vec<u8>>,
    latched_info: Option<Vec<u8>>,
    status: Arc<Mutex<InputStatus>>,
    stop: Arc<AtomicBool>,
}

/// The topics a robot file names, by role, with their types and reader QoS.
fn subscriptions(robot: &Robot) -> Vec<(String, Role, MsgType, Qos)> {
    let t = &robot.topics;
    // the image topics keep 2 s of frames at 15 Hz, so that a busy agent drops the oldest
    // itself (and counts them) rather than DDS dropping them silently
    let mut subs = vec![
        (
            t.image.clone(),
            Role::Camera,
            MsgType::CompressedImage,
            Qos::reader(30, false),
        ),
        (
            t.image_raw.clone(),
            Role::Camera,
            MsgType::Image,
            Qos::reader(30, false),
        ),
        (
            t.camera_info.clone(),
            Role::CameraInfo,
            MsgType::CameraInfo,
            Qos::reader(10, false),
        ),
        (
            t.tf_static.clone(),
            Role::Tf,
            MsgType::TfMessage,
            Qos::reader(100, true),
        ),
        (
            t.tf.clone(),
            Role::Tf,
            MsgType::TfMessage,
            Qos::reader(100, false),
        ),
        (
            t.imu.clone(),
            Role::Imu,
            MsgType::Imu,
            Qos::reader(400, false),
        ),
        (
            t.odom.clone(),
            Role::Odom,
            MsgType::Odometry,
            Qos::reader(200, false),
        ),
    ];
    for js in &t.joint_states {
        subs.push((
            js.clone(),
            Role::Wheels,
            MsgType::JointState,
            Qos::reader(400, false),
        ));
    }
    subs
}

impl LiveSource {
    /// Subscribes to `robot`'s topics on `participant`, each renamed by `resolve` (the node's
    /// remapping); `/clock` too under `use_sim_time`.
    pub fn new(
        participant: &Participant,
        robot: Robot,
        resolve: &dyn Fn(&str) -> String,
        use_sim_time: bool,
        stop: Arc<AtomicBool>,
    ) -> Result<Self, RosError> {
        let name = participant.fully_qualified_name();
        let poll = mio1::Poll::new().map_err(|e| RosError::Dds {
            what: "creating a poll".into(),
            why: e.to_string(),
        })?;
        let mut subs = Vec::new();
        let mut status = InputStatus {
            started_wall_ns: super::dds::wall_ns(),
            ..Default::default()
        };
        for (i, (topic, role, ty, qos)) in subscriptions(&robot).into_iter().enumerate() {
            let resolved = resolve(&topic);
            let mut reader = participant.reader(&resolved, ty.schema_name(), qos)?;
            reader
                .register(poll.registry(), mio1::Token(i))
                .map_err(|e| RosError::Dds {
                    what: format!("waiting on {resolved}"),
                    why: e.to_string(),
                })?;
            status.topics.insert(
                resolved.clone(),
                TopicStatus {
                    role: role.name().to_string(),
                    ..Default::default()
                },
            );
            subs.push(Sub {
                reader,
                // the decoder knows the robot file's names: roles go by them
                channel: Arc::new(ChannelInfo {
                    topic: topic.as_str().into(),
                    message_encoding: "cdr".into(),
                    schema_name: ty.schema_name().into(),
                    schema_encoding: "ros2msg".into(),
                }),
                image: role == Role::Camera,
                latched: if topic == robot.topics.tf_static {
                    Some(Latched::TfStatic)
                } else if role == Role::CameraInfo {
                    Some(Latched::CameraInfo)
                } else {
                    None
                },
            });
        }
        let clock = if use_sim_time {
            let resolved = resolve("/clock");
            let mut r =
                participant.reader(&resolved, "rosgraph_msgs/msg/Clock", Qos::reader(10, false))?;
            r.register(poll.registry(), mio1::Token(subs.len()))
                .map_err(|e| RosError::Dds {
                    what: format!("waiting on {resolved}"),
                    why: e.to_string(),
                })?;
            status.topics.insert(
                resolved,
                TopicStatus {
                    role: "clock".into(),
                    ..Default::default()
                },
            );
            Some(r)
        } else {
            None
        };
        Ok(Self {
            decoder: Decoder::new(&name, robot),
            name,
            subs,
            clock,
            poll,
            events: mio1::Events::with_capacity(64),
            use_sim_time,
            sim: None,
            pending: VecDeque::new(),
            last_t_ns: None,
            jumped: None,
            before_clock: Vec::new(),
            latched_tf: Vec::new(),
            latched_info: None,
            status: Arc::new(Mutex::new(status)),
            stop,
        })
    }

    /// The inputs' status, shared (the diagnostics read it).
    pub fn status(&self) -> Arc<Mutex<InputStatus>> {
        self.status.clone()
    }

    /// The clock jump (from, to, ns) that ended the last pass, if one did; cleared.
    pub fn take_jump(&mut self) -> Option<(i64, i64)> {
        self.jumped.take()
    }

    /// Whether the sim clock has been heard (always true without `use_sim_time`).
    pub fn has_time(&self) -> bool {
        !self.use_sim_time || self.sim.is_some()
    }

    /// The ROS time now (ns): the system clock, or the last `/clock` carried forward by the
    /// wall time since it arrived; `None` before the first `/clock`.
    pub fn now_ns(&self) -> Option<i64> {
        ros_now(self.use_sim_time, self.sim, super::dds::wall_ns())
    }

    /// The ROS time of a message that arrives now: the system clock, or the last `/clock`
    /// (held, as rcl holds it, so that times never run ahead of the clock).
    fn ros_time(&self, wall_ns: i64) -> Option<i64> {
        if self.use_sim_time {
            self.sim.map(|(clock, _)| clock)
        } else {
            Some(wall_ns)
        }
    }

    /// Takes every waiting sample of every topic, in arrival order, into `pending`.
    fn drain(&mut self) {
        let mut batch: Vec<(i64, Option<usize>, RawSample)> = Vec::new();
        if let Some(clock) = &self.clock {
            clock.drain_notifications();
            loop {
                match clock.take() {
                    Ok(Some(s)) => batch.push((s.received_ns, None, s)),
                    Ok(None) => break,
                    Err(e) => {
                        tracing::warn!("/clock: {e}");
                        break;
                    }
                }
            }
        }
        for (i, sub) in self.subs.iter().enumerate() {
            sub.reader.drain_notifications();
            loop {
                match sub.reader.take() {
                    Ok(Some(s)) => batch.push((s.received_ns, Some(i), s)),
                    Ok(None) => break,
                    Err(e) => {
                        tracing::warn!(topic = %sub.reader.topic, "sample lost: {e}");
                        if let Ok(mut st) = self.status.lock() {
                            if let Some(t) = st.topics.get_mut(&sub.reader.topic) {
                                t.transport_errors += 1;
                                t.transport_error = Some(e.clone());
                            }
                        }
                        break;
                    }
                }
            }
        }
        if batch.is_empty() {
            return;
        }
        batch.sort_by_key(|(t, i, _)| (*t, i.map_or(0, |i| i + 1)));
        let shared = self.status.clone();
        let mut status = shared.lock().ok();
        for (wall, idx, sample) in batch {
            let Some(i) = idx else {
                match Clock::decode(&sample.payload) {
                    Ok(c) => {
                        self.sim = Some((c.clock.as_nanos(), wall));
                        if let Some(st) = status.as_mut() {
                            st.sim = self.sim;
                        }
                    }
                    Err(e) => tracing::warn!("/clock: undecodable message skipped: {e}"),
                }
                if let Some(st) = status.as_mut() {
                    if let Some(t) = st.topics.values_mut().find(|t| t.role == "clock") {
                        t.messages += 1;
                        t.last_wall_ns = Some(wall);
                    }
                }
                continue;
            };
            if let Some(st) = status.as_mut() {
                if let Some(t) = st.topics.get_mut(&self.subs[i].reader.topic) {
                    t.messages += 1;
                    t.last_wall_ns = Some(wall);
                }
            }
            let Some(t_ns) = self.ros_time(wall) else {
                // under use_sim_time nothing has a time before the first /clock: kept (a few)
                // and stamped with it
                if self.before_clock.len() < BEFORE_CLOCK {
                    self.before_clock.push((i, sample));
                }
                continue;
            };
            for (j, early) in std::mem::take(&mut self.before_clock) {
                self.accept(j, early, t_ns, &mut status);
            }
            self.accept(i, sample, t_ns, &mut status);
        }
    }

    /// One message at ROS time `t_ns`: the clock-jump check, decoding, and the frame policy.
    fn accept(
        &mut self,
        i: usize,
        sample: RawSample,
        t_ns: i64,
        status: &mut Option<std::sync::MutexGuard<'_, InputStatus>>,
    ) {
        let wall = sample.received_ns;
        if let Some(last) = self.last_t_ns {
            if ((last - t_ns) as f64) * 1e-9 > CLOCK_JUMP_S {
                self.pending.clear();
                self.decoder.reset_time();
                self.jumped = Some((last, t_ns));
                self.last_t_ns = None;
                if let Some(st) = status.as_mut() {
                    st.clock_jumps += 1;
                }
                // the latched inputs again, at the new time (their publishers send them once)
                let again: Vec<(usize, Vec<u8>)> = self
                    .subs
                    .iter()
                    .enumerate()
                    .flat_map(|(j, s)| match s.latched {
                        Some(Latched::TfStatic) => self
                            .latched_tf
                            .iter()
                            .map(|p| (j, p.clone()))
                            .collect::<Vec<_>>(),
                        Some(Latched::CameraInfo) => {
                            self.latched_info.iter().map(|p| (j, p.clone())).collect()
                        }
                        None => Vec::new(),
                    })
                    .collect();
                for (j, payload) in again {
                    self.decode(j, payload, t_ns, wall, status);
                }
            }
        }
        match self.subs[i].latched {
            Some(Latched::TfStatic) if !self.latched_tf.contains(&sample.payload) => {
                if self.latched_tf.len() >= 16 {
                    self.latched_tf.remove(0);
                }
                self.latched_tf.push(sample.payload.clone());
            }
            Some(Latched::CameraInfo) => self.latched_info = Some(sample.payload.clone()),
            _ => {}
        }
        self.decode(i, sample.payload, t_ns, wall, status);
    }

    /// Decodes one payload of subscription `i` into `pending`.
    fn decode(
        &mut self,
        i: usize,
        payload: Vec<u8>,
        t_ns: i64,
        wall: i64,
        status: &mut Option<std::sync::MutexGuard<'_, InputStatus>>,
    ) {
        let sub = &self.subs[i];
        let stamp = if sub.image {
            image_stamp(&payload)
        } else {
            None
        };
        let before = self.decoder.problems();
        let event = self.decoder.push(RawMessage {
            channel: sub.channel.clone(),
            log_time_ns: t_ns.max(0) as u64,
            data: payload,
            file_index: 0,
            offset: 0,
        });
        if self.decoder.problems() > before {
            if let Some(st) = status.as_mut() {
                if let Some(c) = self.decoder.counts().get(&*sub.channel.topic) {
                    st.problems.insert(
                        sub.reader.topic.clone(),
                        c.problems.clone().into_iter().collect(),
                    );
                }
                if let Some(t) = st.topics.get_mut(&sub.reader.topic) {
                    t.last_problem_wall_ns = Some(wall);
                }
            }
        }
        let Some(event) = event else { return };
        if let LogEvent::Image(_) = event {
            // the newest frame replaces any still waiting: never queue behind the camera
            let before = self.pending.len();
            self.pending.retain(|e| !matches!(e, LogEvent::Image(_)));
            let dropped = (before - self.pending.len()) as u64;
            if let Some(st) = status.as_mut() {
                st.frames_dropped += dropped;
                st.last_image = Some((wall, t_ns, stamp.unwrap_or(t_ns)));
            }
        }
        self.pending.push_back(event);
    }

    /// Frames dropped so far.
    pub fn frames_dropped(&self) -> u64 {
        self.status.lock().map_or(0, |s| s.frames_dropped)
    }
}

/// ROS time at wall time `wall_ns`: the system clock, or the last `/clock` plus the wall
/// time since it arrived.
pub(super) fn ros_now(use_sim_time: bool, sim: Option<(i64, i64)>, wall_ns: i64) -> Option<i64> {
    if !use_sim_time {
        return Some(wall_ns);
    }
    let (clock, at) = sim?;
    Some(clock + (wall_ns - at).max(0))
}

/// The header stamp of an image payload (raw or compressed), if it decodes.
fn image_stamp(payload: &[u8]) -> Option<i64> {
    if let Ok(c) = CompressedImage::decode(payload) {
        if camera_format_plausible(&c.format) {
            return Some(c.header.stamp.as_nanos());
        }
    }
    Image::decode(payload)
        .ok()
        .map(|i| i.header.stamp.as_nanos())
}

/// A CompressedImage's format names an image codec (a raw Image payload can decode as a
/// CompressedImage by chance; its `format` would then be nonsense).
fn camera_format_plausible(format: &str) -> bool {
    let f = format.to_ascii_lowercase();
    f.contains("jpeg") || f.contains("jpg") || f.contains("png")
}

impl Source for LiveSource {
    fn name(&self) -> &str {
        &self.name
    }
    fn robot(&self) -> &Robot {
        self.decoder.robot()
    }
    /// The next event as it arrives; `None` once stopped, or when the clock jumped back.
    fn next_event(&mut self) -> Result<Option<LogEvent>, LogError> {
        loop {
            if self.jumped.is_some() {
                return Ok(None);
            }
            if let Some(e) = self.pending.pop_front() {
                let t = e.t_ns();
                self.last_t_ns = Some(self.last_t_ns.map_or(t, |l| l.max(t)));
                return Ok(Some(e));
            }
            if self.stop.load(Ordering::Relaxed) {
                return Ok(None);
            }
            self.drain();
            if self.pending.is_empty() && self.jumped.is_none() {
                // woken by a sample, or after WAIT to look at the stop flag
                let _ = self.poll.poll(&mut self.events, Some(WAIT));
            }
        }
    }
    fn check_roles(&self) -> Result<(), LogError> {
        self.decoder.check_roles()
    }
    fn problems(&self) -> u64 {
        self.decoder.problems()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sim_time_runs_on_from_the_last_clock() {
        assert_eq!(ros_now(false, None, 7), Some(7));
        assert_eq!(ros_now(true, None, 7), None);
        assert_eq!(ros_now(true, Some((100, 1_000)), 1_250), Some(350));
        // a message that arrived just before the clock sample it is sorted after
        assert_eq!(ros_now(true, Some((100, 1_000)), 990), Some(100));
    }

    #[test]
    fn image_stamps_are_read_from_either_kind() {
        use crate::log::msg::{Header, Time};
        let header = Header {
            stamp: Time::from_nanos(1_500_000_000),
            frame_id: "cam".into(),
        };
        let c = CompressedImage {
            header: header.clone(),
            format: "jpeg".into(),
            data: &[1, 2, 3],
        };
        assert_eq!(image_stamp(&c.encode()), Some(1_500_000_000));
        let data = vec![0u8; 2 * 2 * 3];
        let i = Image {
            header,
            height: 2,
            width: 2,
            encoding: "rgb8".into(),
            is_bigendian: 0,
            step: 6,
            data: &data,
        };
        assert_eq!(image_stamp(&i.encode()), Some(1_500_000_000));
        assert_eq!(image_stamp(&[0, 1, 0, 0, 9]), None);
    }
}
