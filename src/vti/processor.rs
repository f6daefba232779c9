//! The streaming VTI processor: raw wheel, IMU and odometry readings in, [`VtiSample`]s on the
//! common clock out. Batch use ([`compute_batch`]) is the same code: push everything, then
//! [`VtiProcessor::finish`].
//!
//! # How streaming stays identical to batch
//! The clock is absolute: sample `k` is at `k · dt_ns` log time. Every filter output depends
//! only on the raw readings within `support_samples()` clock samples (0.5 s by default) plus
//! `max_gap_s` of it, and is computed directly from its window (see `filters`). So
//! [`VtiProcessor::drain_ready`] emits sample `k` once every topic has a message at or after
//! `k · dt + emit_lag_ns()` (0.7 s by default behind the slowest topic's newest message); it
//! recomputes the filters over the block of new samples with `support_samples()` of margin on
//! each side, and the values equal those of a single pass over the whole log, bit for bit.
//! Raw readings older than the next block's margin are dropped, so the buffer stays bounded.
//!
//! Topics may interleave in any order (each topic must be in time order: a message that does
//! not move its topic's time forward is dropped and counted). A topic lagging the newest
//! message of any topic by more than `max_topic_lag_s` is no longer waited for (a sensor that
//! went silent must not hold everything back); only then can streaming differ from batch.
//!
//! Samples in which every field is `None` (no data within reach) are not emitted.

use serde::{Deserialize, Serialize};

use super::filters::{
    derivative, hamming_smooth, hamming_std, remove_spikes, resample, resample_nearest,
    seconds_to_ns, Clock,
};
use super::params::{Side, VtiConfig};
use super::physics::{
    friction_coefficient, friction_lower_bound, resistance_coefficient, slip_ratio,
    traction_coefficient,
};

/// VTI on the common clock at one instant. `None` = not measured (gated out, missing data, or
/// outside a formula's domain), never zero-filled.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct VtiSample {
    /// Log time of the clock sample (ns).
    pub t_ns: i64,
    /// Smoothed ground speed v_g from `/odom` (m/s), given whenever known (not gated).
    pub speed_mps: Option<f64>,
    /// Rolling-resistance coefficient C_rr, whole vehicle (no unit).
    pub resistance: Option<f64>,
    /// Vertical disturbance per unit speed D / v_g (1/s), whole vehicle.
    pub roughness: Option<f64>,
    /// Peak friction coefficient μ, whole vehicle (no unit).
    pub friction: Option<f64>,
    /// C_rr of the left wheels (half the vehicle weight on each side).
    pub resistance_left: Option<f64>,
    /// C_rr of the right wheels.
    pub resistance_right: Option<f64>,
    /// μ under the left wheels.
    pub friction_left: Option<f64>,
    /// μ under the right wheels.
    pub friction_right: Option<f64>,
    /// Lower bound of μ where the wheels pulled without measurable slip, whole vehicle
    /// ([`friction_lower_bound`]); `None` wherever `friction` is measured.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub friction_min: Option<f64>,
    /// Lower bound of μ under the left wheels.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub friction_min_left: Option<f64>,
    /// Lower bound of μ under the right wheels.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub friction_min_right: Option<f64>,
}

impl VtiSample {
    fn empty(t_ns: i64) -> Self {
        VtiSample {
            t_ns,
            speed_mps: None,
            resistance: None,
            roughness: None,
            friction: None,
            resistance_left: None,
            resistance_right: None,
            friction_left: None,
            friction_right: None,
            friction_min: None,
            friction_min_left: None,
            friction_min_right: None,
        }
    }

    fn is_empty(&self) -> bool {
        *self == VtiSample::empty(self.t_ns)
    }
}

/// What the processor skipped or removed so far.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct VtiStats {
    /// NaN / infinite wheel velocities and efforts skipped (one per value).
    pub nonfinite_joint: u64,
    /// NaN / infinite IMU z accelerations skipped.
    pub nonfinite_imu: u64,
    /// NaN / infinite odometry speeds, pitches and yaw rates skipped (one per value).
    pub nonfinite_odom: u64,
    /// Messages dropped because they did not move their topic's time forward.
    pub out_of_order: u64,
    /// Joint messages whose `velocities` or `efforts` did not have one entry per wheel joint
    /// (that array was ignored).
    pub malformed_joint: u64,
    /// Joint messages without efforts (the log gives none): resistance and friction cannot be
    /// measured from them.
    pub no_effort: u64,
    /// Wheel-speed samples removed as spikes (on the common clock, in emitted samples).
    pub spikes_removed: u64,
    /// Samples emitted.
    pub samples_emitted: u64,
}

impl VtiStats {
    /// All NaN / infinite readings skipped.
    pub fn nonfinite_skipped(&self) -> u64 {
        self.nonfinite_joint + self.nonfinite_imu + self.nonfinite_odom
    }
}

/// One `/joint_states` message, wheel joints only, in the robot file's joint order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JointReading {
    /// Log time (ns).
    pub t_ns: i64,
    /// Wheel angular velocities (rad/s), `(n_wheels,)`.
    pub velocities: Vec<f64>,
    /// Wheel torques (N·m), `(n_wheels,)`.
    pub efforts: Vec<f64>,
}

/// One `/imu/data` message.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ImuReading {
    /// Log time (ns).
    pub t_ns: i64,
    /// `linear_acceleration.z` in `base_link` (m/s², gravity included).
    pub accel_z_mps2: f64,
}

/// One `/odom` message.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct OdomReading {
    /// Log time (ns).
    pub t_ns: i64,
    /// `twist.linear.x` (m/s), the true ground speed.
    pub speed_mps: f64,
    /// Pitch of `base_footprint` in `odom` (rad, nose up positive: uphill).
    pub pitch_rad: f64,
    /// Yaw rate (rad/s, counter-clockwise / to the left positive).
    pub yaw_rate_rad_s: f64,
}

/// Raw readings of one scalar channel, finite and in time order.
#[derive(Debug, Clone, Default)]
struct RawChannel {
    t_ns: Vec<i64>,
    v: Vec<f64>,
}

impl RawChannel {
    fn push(&mut self, t_ns: i64, v: f64) {
        self.t_ns.push(t_ns);
        self.v.push(v);
    }

    /// Drops readings before `keep_from_ns`, except the last one before it (it brackets the
    /// first clock sample of the next block).
    fn trim_before(&mut self, keep_from_ns: i64) {
        let n_before = self.t_ns.partition_point(|&t| t < keep_from_ns);
        let drop = n_before.saturating_sub(1);
        if drop > 0 {
            self.t_ns.drain(..drop);
            self.v.drain(..drop);
        }
    }

    /// The first reading time at or after `t_ns`.
    fn first_at_or_after(&self, t_ns: i64) -> Option<i64> {
        let i = self.t_ns.partition_point(|&t| t < t_ns);
        self.t_ns.get(i).copied()
    }
}

/// First and newest message time of one topic.
#[derive(Debug, Clone, Copy, Default)]
struct TopicSpan {
    first_ns: Option<i64>,
    last_ns: Option<i64>,
}

impl TopicSpan {
    /// Records a message; false when it does not move the topic's time forward.
    fn advance(&mut self, t_ns: i64) -> bool {
        if self.last_ns.is_some_and(|last| t_ns <= last) {
            return false;
        }
        self.first_ns.get_or_insert(t_ns);
        self.last_ns = Some(t_ns);
        true
    }
}

const JOINTS: usize = 0;
const IMU: usize = 1;
const ODOM: usize = 2;

/// Longest block computed at once (clock samples, margins excluded).
const MAX_BLOCK: i64 = 4096;

/// Streaming VTI: push readings as they come (any interleaving of topics), call
/// [`drain_ready`](Self::drain_ready) whenever convenient and [`finish`](Self::finish) at the
/// end. See the module doc for latency and the batch-equality guarantee.
#[derive(Debug, Clone)]
pub struct VtiProcessor {
    config: VtiConfig,
    /// Per wheel joint: angular velocity (rad/s), `(n_wheels,)` channels.
    velocity: Vec<RawChannel>,
    /// Per wheel joint: effort (N·m), `(n_wheels,)` channels.
    effort: Vec<RawChannel>,
    accel_z: RawChannel,
    speed: RawChannel,
    pitch: RawChannel,
    yaw_rate: RawChannel,
    topics: [TopicSpan; 3],
    /// Next clock index to emit, fixed by the first emission.
    next_k: Option<i64>,
    stats: VtiStats,
}

impl VtiProcessor {
    /// A processor for the vehicle in `config`.
    pub fn new(config: VtiConfig) -> Self {
        let n = config.n_wheels();
        VtiProcessor {
            config,
            velocity: vec![RawChannel::default(); n],
            effort: vec![RawChannel::default(); n],
            accel_z: RawChannel::default(),
            speed: RawChannel::default(),
            pitch: RawChannel::default(),
            yaw_rate: RawChannel::default(),
            topics: [TopicSpan::default(); 3],
            next_k: None,
            stats: VtiStats::default(),
        }
    }

    /// Raw readings held (all channels), to check that the buffer stays bounded.
    #[cfg(test)]
    pub(crate) fn raw_len(&self) -> usize {
        self.velocity
            .iter()
            .chain(&self.effort)
            .chain([&self.accel_z, &self.speed, &self.pitch, &self.yaw_rate])
            .map(|c| c.t_ns.len())
            .sum()
    }

    /// The configuration.
    pub fn config(&self) -> &VtiConfig {
        &self.config
    }

    /// Counts of skipped readings and emitted samples so far.
    pub fn stats(&self) -> VtiStats {
        self.stats
    }

    /// A `/joint_states` message: wheel velocities (rad/s) and efforts (N·m), one per wheel
    /// joint in `config.wheel_sides()` order. NaN / infinite values are skipped one by one;
    /// an array of the wrong length is ignored (counted in `malformed_joint`); an empty
    /// `efforts` means the log has none (counted in `no_effort`).
    pub fn push_joints(&mut self, t_ns: i64, velocities: &[f64], efforts: &[f64]) {
        if !self.topics[JOINTS].advance(t_ns) {
            self.stats.out_of_order += 1;
            return;
        }
        let n = self.config.n_wheels();
        for (is_effort, values, channels) in [
            (false, velocities, &mut self.velocity),
            (true, efforts, &mut self.effort),
        ] {
            if is_effort && values.is_empty() {
                // no effort in the log: resistance and friction cannot be measured
                self.stats.no_effort += 1;
                continue;
            }
            if values.len() != n {
                self.stats.malformed_joint += 1;
                continue;
            }
            for (ch, &v) in channels.iter_mut().zip(values) {
                if v.is_finite() {
                    ch.push(t_ns, v);
                } else {
                    self.stats.nonfinite_joint += 1;
                }
            }
        }
    }

    /// An `/imu/data` message: `linear_acceleration.z` (m/s², gravity included).
    pub fn push_imu(&mut self, t_ns: i64, accel_z_mps2: f64) {
        if !self.topics[IMU].advance(t_ns) {
            self.stats.out_of_order += 1;
            return;
        }
        if accel_z_mps2.is_finite() {
            self.accel_z.push(t_ns, accel_z_mps2);
        } else {
            self.stats.nonfinite_imu += 1;
        }
    }

    /// An `/odom` message: ground speed `twist.linear.x` (m/s), pitch (rad, nose up) and yaw
    /// rate (rad/s, to the left positive).
    pub fn push_odom(&mut self, t_ns: i64, speed_mps: f64, pitch_rad: f64, yaw_rate_rad_s: f64) {
        if !self.topics[ODOM].advance(t_ns) {
            self.stats.out_of_order += 1;
            return;
        }
        for (ch, v) in [
            (&mut self.speed, speed_mps),
            (&mut self.pitch, pitch_rad),
            (&mut self.yaw_rate, yaw_rate_rad_s),
        ] {
            if v.is_finite() {
                ch.push(t_ns, v);
            } else {
                self.stats.nonfinite_odom += 1;
            }
        }
    }

    /// The samples whose whole filter support has arrived: every sample at least
    /// `config.emit_lag_ns()` older than the newest message of the slowest topic (or of the
    /// newest message overall minus `max_topic_lag_s`, whichever is later). Their values are
    /// final and equal to batch values.
    pub fn drain_ready(&mut self) -> Vec<VtiSample> {
        let Some(newest) = self.topics.iter().filter_map(|t| t.last_ns).max() else {
            return Vec::new();
        };
        let stalled = newest.saturating_sub(seconds_to_ns(self.config.max_topic_lag_s()));
        let slowest = self
            .topics
            .iter()
            .map(|t| t.last_ns)
            .collect::<Option<Vec<_>>>()
            .and_then(|l| l.into_iter().min());
        let watermark = slowest.map_or(stalled, |s| s.max(stalled));
        let k_ready = watermark
            .saturating_sub(self.config.emit_lag_ns())
            .div_euclid(self.config.dt_ns());
        self.emit_through(k_ready)
    }

    /// Everything not yet emitted, up to the newest message, at the end of input. Samples
    /// near the end have `None` where their windows run past the data.
    pub fn finish(&mut self) -> Vec<VtiSample> {
        let Some(newest) = self.topics.iter().filter_map(|t| t.last_ns).max() else {
            return Vec::new();
        };
        self.emit_through(newest.div_euclid(self.config.dt_ns()))
    }

    /// Emits clock samples `next_k ..= k_to`.
    fn emit_through(&mut self, k_to: i64) -> Vec<VtiSample> {
        let dt = self.config.dt_ns();
        let k_from = match self.next_k {
            Some(k) => k,
            None => {
                let Some(first) = self.topics.iter().filter_map(|t| t.first_ns).min() else {
                    return Vec::new();
                };
                // ceil(first / dt)
                -((-first).div_euclid(dt))
            }
        };
        if k_to < k_from {
            return Vec::new();
        }
        let support = i64::try_from(self.config.support_samples()).unwrap_or(i64::MAX);
        let gap_ns = seconds_to_ns(self.config.max_gap_s());
        let mut out = Vec::new();
        let mut k = k_from;
        while k <= k_to {
            let k_end = k.saturating_add(MAX_BLOCK - 1).min(k_to);
            // skip a stretch with no raw reading within reach: all its samples are empty
            let reach_from = k
                .saturating_sub(support)
                .saturating_mul(dt)
                .saturating_sub(gap_ns);
            let reach_to = k_end
                .saturating_add(support)
                .saturating_mul(dt)
                .saturating_add(gap_ns);
            match self.first_reading_at_or_after(reach_from) {
                Some(t) if t <= reach_to => {
                    out.extend(self.compute_block(k, k_end));
                    k = k_end.saturating_add(1);
                }
                Some(t) => {
                    // next sample that can see the reading at t
                    let k_next = t
                        .saturating_sub(gap_ns)
                        .div_euclid(dt)
                        .saturating_sub(support);
                    k = k_next.max(k_end.saturating_add(1));
                }
                None => break,
            }
            if k_end == i64::MAX {
                break;
            }
        }
        self.next_k = Some(k_to.saturating_add(1));
        let keep_from = k_to
            .saturating_add(1)
            .saturating_sub(support)
            .saturating_mul(dt);
        for ch in self.channels_mut() {
            ch.trim_before(keep_from);
        }
        self.stats.samples_emitted += out.len() as u64;
        out
    }

    fn channels_mut(&mut self) -> impl Iterator<Item = &mut RawChannel> {
        self.velocity
            .iter_mut()
            .chain(self.effort.iter_mut())
            .chain([
                &mut self.accel_z,
                &mut self.speed,
                &mut self.pitch,
                &mut self.yaw_rate,
            ])
    }

    fn first_reading_at_or_after(&self, t_ns: i64) -> Option<i64> {
        self.velocity
            .iter()
            .chain(&self.effort)
            .chain([&self.accel_z, &self.speed, &self.pitch, &self.yaw_rate])
            .filter_map(|ch| ch.first_at_or_after(t_ns))
            .min()
    }

    /// Computes samples `k_from ..= k_to` from the raw buffer with full margins.
    fn compute_block(&mut self, k_from: i64, k_to: i64) -> Vec<VtiSample> {
        let cfg = &self.config;
        let dt = cfg.dt_ns();
        let support = cfg.support_samples();
        let n_out = usize::try_from(k_to - k_from + 1).unwrap_or(0);
        let clock = Clock {
            t0_ns: k_from.saturating_sub(support as i64).saturating_mul(dt),
            dt_ns: dt,
            len: n_out + 2 * support,
        };
        let (wl, hw, gap_s, dt_s) = (
            cfg.window_len(),
            cfg.half_window(),
            cfg.max_gap_s(),
            clock.dt_s(),
        );
        let resampled = |ch: &RawChannel| resample(&ch.t_ns, &ch.v, &clock, gap_s);

        // wheel speeds: resample -> spikes out -> smooth; `(n_wheels, clock.len)`
        let mut spikes = 0u64;
        let wheel_speed: Vec<Vec<Option<f64>>> = self
            .velocity
            .iter()
            .map(|ch| {
                let raw = resampled(ch);
                let mut despiked = raw.clone();
                remove_spikes(&mut despiked, hw, cfg.spike_sigma());
                spikes += raw
                    .iter()
                    .zip(&despiked)
                    .skip(support)
                    .take(n_out)
                    .filter(|(a, b)| a.is_some() && b.is_none())
                    .count() as u64;
                hamming_smooth(&despiked, wl)
            })
            .collect();
        // `(n_wheels, clock.len)`
        let wheel_effort: Vec<Vec<Option<f64>>> = self
            .effort
            .iter()
            .map(|ch| hamming_smooth(&resampled(ch), wl))
            .collect();
        let disturbance = hamming_std(
            &resample_nearest(&self.accel_z.t_ns, &self.accel_z.v, &clock, gap_s),
            wl,
        );
        let speed_raw = resampled(&self.speed);
        let speed = hamming_smooth(&speed_raw, wl);
        let accel = derivative(&speed_raw, wl, dt_s);
        let pitch = hamming_smooth(&resampled(&self.pitch), wl);
        let yaw_rate = hamming_smooth(&resampled(&self.yaw_rate), wl);
        self.stats.spikes_removed += spikes;

        let at = |series: &[Option<f64>], i: usize| series.get(i).copied().flatten();
        let sides = cfg.wheel_sides();
        let mut out = Vec::with_capacity(n_out);
        for i in support..support + n_out {
            let mut s = VtiSample::empty(clock.time_ns(i));
            s.speed_mps = at(&speed, i);
            let inst = AtSample {
                speed_mps: s.speed_mps,
                accel_mps2: at(&accel, i),
                pitch_rad: at(&pitch, i),
                yaw_rate_rad_s: at(&yaw_rate, i),
                disturbance_mps2: at(&disturbance, i),
            };
            let wheel: Vec<(Side, Option<f64>, Option<f64>)> = sides
                .iter()
                .zip(wheel_speed.iter().zip(&wheel_effort))
                .map(|(&side, (w, e))| (side, at(w, i), at(e, i)))
                .collect();
            inst.fill(cfg, &wheel, &mut s);
            if !s.is_empty() {
                out.push(s);
            }
        }
        out
    }
}

/// The filtered odometry and IMU values at one clock sample.
struct AtSample {
    speed_mps: Option<f64>,
    accel_mps2: Option<f64>,
    pitch_rad: Option<f64>,
    yaw_rate_rad_s: Option<f64>,
    disturbance_mps2: Option<f64>,
}

/// Rim speed (m/s) and drive force (N) of a group of wheels: `r · mean ω`, `Σ effort / r`.
/// `None` unless every wheel of the group has both values and the group is not empty.
fn group_rim_and_force<'a>(
    wheels: impl Iterator<Item = &'a (Side, Option<f64>, Option<f64>)>,
    radius_m: f64,
) -> (Option<f64>, Option<f64>) {
    let (mut n, mut sum_w, mut sum_e) = (0usize, Some(0.0), Some(0.0));
    for (_, w, e) in wheels {
        n += 1;
        sum_w = sum_w.zip(*w).map(|(a, b)| a + b);
        sum_e = sum_e.zip(*e).map(|(a, b)| a + b);
    }
    if n == 0 {
        return (None, None);
    }
    (
        sum_w.map(|s| radius_m * s / n as f64),
        sum_e.map(|s| s / radius_m),
    )
}

impl AtSample {
    /// Fills the gated VTI fields of `s` (contract 3.1–3.3, per side as in 3.4).
    fn fill(
        &self,
        cfg: &VtiConfig,
        wheels: &[(Side, Option<f64>, Option<f64>)],
        s: &mut VtiSample,
    ) {
        let (Some(v_g), Some(a)) = (self.speed_mps, self.accel_mps2) else {
            return;
        };
        if !(v_g >= cfg.min_speed_mps() && a.abs() <= cfg.max_accel_mps2()) {
            return;
        }
        let (m, g, r, s0) = (
            cfg.mass_kg(),
            cfg.gravity_mps2(),
            cfg.wheel_radius_m(),
            cfg.tire_slip_constant(),
        );
        // v_g > 0 here: min_speed_mps >= 0, and a zero speed gives an infinite roughness
        s.roughness = self.disturbance_mps2.filter(|_| v_g > 0.0).map(|d| d / v_g);
        let Some(theta) = self.pitch_rad else {
            return;
        };
        let measure = |mass: f64, ground: f64, (rim, force): (Option<f64>, Option<f64>)| {
            let resistance = force.and_then(|f| resistance_coefficient(f, mass, a, theta, g));
            let pulled = force
                .and_then(|f| traction_coefficient(f, mass, theta, g))
                .zip(rim.and_then(|w| slip_ratio(w, ground)));
            let friction = pulled.and_then(|(psi, slip)| friction_coefficient(psi, slip, s0));
            let bound = pulled.and_then(|(psi, slip)| friction_lower_bound(psi, slip, s0));
            (resistance, friction, bound)
        };
        (s.resistance, s.friction, s.friction_min) =
            measure(m, v_g, group_rim_and_force(wheels.iter(), r));

        // per side: half the weight, side ground speed v_g ∓ ω · track / 2
        let Some(omega) = self.yaw_rate_rad_s else {
            return;
        };
        let half_track = 0.5 * cfg.track_width_m();
        for side in [Side::Left, Side::Right] {
            let v_side = match side {
                Side::Left => v_g - omega * half_track,
                Side::Right => v_g + omega * half_track,
            };
            if v_side < cfg.min_speed_mps() {
                continue;
            }
            let group = group_rim_and_force(wheels.iter().filter(|w| w.0 == side), r);
            let m_side = measure(0.5 * m, v_side, group);
            match side {
                Side::Left => {
                    (s.resistance_left, s.friction_left, s.friction_min_left) = m_side;
                }
                Side::Right => {
                    (s.resistance_right, s.friction_right, s.friction_min_right) = m_side;
                }
            }
        }
    }
}

/// Batch VTI over a whole drive: pushes every reading into a [`VtiProcessor`] and finishes it.
/// Each slice must be in time order; the topics need not be interleaved.
pub fn compute_batch(
    config: &VtiConfig,
    joints: &[JointReading],
    imu: &[ImuReading],
    odom: &[OdomReading],
) -> Vec<VtiSample> {
    let mut p = VtiProcessor::new(config.clone());
    for j in joints {
        p.push_joints(j.t_ns, &j.velocities, &j.efforts);
    }
    for r in imu {
        p.push_imu(r.t_ns, r.accel_z_mps2);
    }
    for o in odom {
        p.push_odom(o.t_ns, o.speed_mps, o.pitch_rad, o.yaw_rate_rad_s);
    }
    p.finish()
}
