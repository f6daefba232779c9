//! VTI configuration: `VtiParams` (unchecked, with setters) → `check()` → `VtiConfig`
//! (validated, with getters), one `VtiParamsError` variant per rule; and the wheel `Side`.

use serde::{Deserialize, Serialize};
use thiserror::Error;

use super::filters::{odd_window_len, seconds_to_ns};

/// Which side of the vehicle a wheel is on (`base_link` y > 0 is left).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Side {
    /// y > 0 in `base_link`.
    Left,
    /// y < 0 in `base_link`.
    Right,
}

impl Side {
    /// Guesses the side from a wheel joint name: a name containing "left" (case-insensitive)
    /// is `Left`, "right" is `Right`; otherwise a name ending in `_l` / `_r` (also before a
    /// trailing `_joint` or `_wheel`, as in `wheel_l_joint`). `None` when there is no hint or
    /// the hints disagree (`left_right_x`).
    pub fn from_joint_name(name: &str) -> Option<Side> {
        let lower = name.to_ascii_lowercase();
        match (lower.contains("left"), lower.contains("right")) {
            (true, false) => return Some(Side::Left),
            (false, true) => return Some(Side::Right),
            (true, true) => return None,
            (false, false) => {}
        }
        let mut stem = lower.as_str();
        for suffix in ["_joint", "_wheel"] {
            if let Some(s) = stem.strip_suffix(suffix) {
                stem = s;
            }
        }
        if stem.ends_with("_l") {
            Some(Side::Left)
        } else if stem.ends_with("_r") {
            Some(Side::Right)
        } else {
            None
        }
    }
}

/// A broken rule of [`VtiParams::check`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum VtiParamsError {
    /// See [`VtiParams::mass_kg`].
    #[error("mass_kg must be finite and > 0")]
    MassNotPositive,
    /// See [`VtiParams::wheel_radius_m`].
    #[error("wheel_radius_m must be finite and > 0")]
    WheelRadiusNotPositive,
    /// See [`VtiParams::track_width_m`].
    #[error("track_width_m must be finite and > 0")]
    TrackWidthNotPositive,
    /// See [`VtiParams::tire_slip_constant`].
    #[error("tire_slip_constant must be finite and > 0")]
    TireSlipConstantNotPositive,
    /// See [`VtiParams::wheel_sides`].
    #[error("wheel_sides cannot be empty (one side per wheel joint)")]
    NoWheels,
    /// See [`VtiParams::min_speed_mps`].
    #[error("min_speed_mps must be finite and >= 0")]
    MinSpeedNegative,
    /// See [`VtiParams::max_accel_mps2`].
    #[error("max_accel_mps2 must be finite and > 0")]
    MaxAccelNotPositive,
    /// See [`VtiParams::clock_hz`].
    #[error("clock_hz must be finite, > 0 and <= 10000")]
    ClockHzOutOfRange,
    /// See [`VtiParams::window_s`].
    #[error("window_s must be finite and span at least 3 and at most 100001 clock samples")]
    WindowOutOfRange,
    /// See [`VtiParams::max_gap_s`].
    #[error("max_gap_s must be finite and > 0")]
    MaxGapNotPositive,
    /// See [`VtiParams::spike_sigma`].
    #[error("spike_sigma must be finite and > 0")]
    SpikeSigmaNotPositive,
    /// See [`VtiParams::gravity_mps2`].
    #[error("gravity_mps2 must be finite and > 0")]
    GravityNotPositive,
    /// See [`VtiParams::max_topic_lag_s`].
    #[error("max_topic_lag_s must be finite and > 0")]
    MaxTopicLagNotPositive,
}

/// Unchecked VTI parameters. Build with [`VtiParams::new`], adjust with the setters, then
/// [`check`](VtiParams::check) to get a [`VtiConfig`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VtiParams {
    mass_kg: f64,
    wheel_radius_m: f64,
    track_width_m: f64,
    tire_slip_constant: f64,
    wheel_sides: Vec<Side>,
    min_speed_mps: f64,
    max_accel_mps2: f64,
    clock_hz: f64,
    window_s: f64,
    max_gap_s: f64,
    spike_sigma: f64,
    gravity_mps2: f64,
    max_topic_lag_s: f64,
}

impl VtiParams {
    /// The vehicle (robot file, contract section 2) and these defaults:
    /// - `min_speed_mps = 0.3`, `max_accel_mps2 = 0.5` (quasi-steady gate, contract 3)
    /// - `clock_hz = 100` (common clock), `window_s = 0.5` (Hamming / derivative window:
    ///   51 samples at 100 Hz), `max_gap_s = 0.2` (longest raw gap bridged by resampling)
    /// - `spike_sigma = 5.0` (wheel-speed spike threshold), `gravity_mps2 = 9.81`
    /// - `max_topic_lag_s = 2.0` (streaming: a topic this far behind the newest message is
    ///   treated as silent rather than waited for)
    ///
    /// `wheel_sides` has one entry per wheel joint, in the robot file's joint order (the
    /// order of `velocities` and `efforts` in `push_joints`).
    pub fn new(
        mass_kg: f64,
        wheel_radius_m: f64,
        track_width_m: f64,
        tire_slip_constant: f64,
        wheel_sides: Vec<Side>,
    ) -> Self {
        VtiParams {
            mass_kg,
            wheel_radius_m,
            track_width_m,
            tire_slip_constant,
            wheel_sides,
            min_speed_mps: 0.3,
            max_accel_mps2: 0.5,
            clock_hz: 100.0,
            window_s: 0.5,
            max_gap_s: 0.2,
            spike_sigma: 5.0,
            gravity_mps2: 9.81,
            max_topic_lag_s: 2.0,
        }
    }

    /// Vehicle mass m (kg), > 0.
    pub fn mass_kg(mut self, v: f64) -> Self {
        self.mass_kg = v;
        self
    }
    /// Wheel radius r (m), > 0.
    pub fn wheel_radius_m(mut self, v: f64) -> Self {
        self.wheel_radius_m = v;
        self
    }
    /// Distance between left and right wheel centres (m), > 0.
    pub fn track_width_m(mut self, v: f64) -> Self {
        self.track_width_m = v;
        self
    }
    /// Tyre slip constant s0 of `ψ = μ (1 − exp(−s / s0))`, > 0.
    pub fn tire_slip_constant(mut self, v: f64) -> Self {
        self.tire_slip_constant = v;
        self
    }
    /// One side per wheel joint, in joint order; not empty.
    pub fn wheel_sides(mut self, v: Vec<Side>) -> Self {
        self.wheel_sides = v;
        self
    }
    /// Slowest ground speed that counts (m/s), >= 0. Default 0.3.
    pub fn min_speed_mps(mut self, v: f64) -> Self {
        self.min_speed_mps = v;
        self
    }
    /// Largest |dv_g/dt| that counts (m/s²), > 0. Default 0.5.
    pub fn max_accel_mps2(mut self, v: f64) -> Self {
        self.max_accel_mps2 = v;
        self
    }
    /// Rate of the common clock (Hz), in (0, 10000]. Default 100.
    pub fn clock_hz(mut self, v: f64) -> Self {
        self.clock_hz = v;
        self
    }
    /// Length of the Hamming and derivative windows (s). Default 0.5. The window in samples
    /// is `2 · round(window_s · clock_hz / 2) + 1`; it must be between 3 and 100001.
    pub fn window_s(mut self, v: f64) -> Self {
        self.window_s = v;
        self
    }
    /// Longest gap between raw readings that resampling bridges (s), > 0. Default 0.2.
    pub fn max_gap_s(mut self, v: f64) -> Self {
        self.max_gap_s = v;
        self
    }
    /// Wheel-speed spike threshold in robust σ, > 0. Default 5.
    pub fn spike_sigma(mut self, v: f64) -> Self {
        self.spike_sigma = v;
        self
    }
    /// Gravity g (m/s²), > 0. Default 9.81.
    pub fn gravity_mps2(mut self, v: f64) -> Self {
        self.gravity_mps2 = v;
        self
    }
    /// Streaming only: how far (s) a topic may lag the newest message of any topic before the
    /// processor stops waiting for it, > 0. Default 2. This bounds the raw buffer when a
    /// sensor goes silent; data that then arrives later than this is used only for samples
    /// not yet emitted.
    pub fn max_topic_lag_s(mut self, v: f64) -> Self {
        self.max_topic_lag_s = v;
        self
    }

    /// Checks every rule, in field order, and returns the first one broken.
    pub fn check_ref(&self) -> Result<(), VtiParamsError> {
        let pos = |v: f64| v.is_finite() && v > 0.0;
        let window_len = window_len_for(self.window_s, self.clock_hz);
        if !pos(self.mass_kg) {
            Err(VtiParamsError::MassNotPositive)
        } else if !pos(self.wheel_radius_m) {
            Err(VtiParamsError::WheelRadiusNotPositive)
        } else if !pos(self.track_width_m) {
            Err(VtiParamsError::TrackWidthNotPositive)
        } else if !pos(self.tire_slip_constant) {
            Err(VtiParamsError::TireSlipConstantNotPositive)
        } else if self.wheel_sides.is_empty() {
            Err(VtiParamsError::NoWheels)
        } else if !(self.min_speed_mps.is_finite() && self.min_speed_mps >= 0.0) {
            Err(VtiParamsError::MinSpeedNegative)
        } else if !pos(self.max_accel_mps2) {
            Err(VtiParamsError::MaxAccelNotPositive)
        } else if !(pos(self.clock_hz) && self.clock_hz <= 10_000.0) {
            Err(VtiParamsError::ClockHzOutOfRange)
        } else if !(self.window_s.is_finite() && (3..=100_001).contains(&window_len)) {
            Err(VtiParamsError::WindowOutOfRange)
        } else if !pos(self.max_gap_s) {
            Err(VtiParamsError::MaxGapNotPositive)
        } else if !pos(self.spike_sigma) {
            Err(VtiParamsError::SpikeSigmaNotPositive)
        } else if !pos(self.gravity_mps2) {
            Err(VtiParamsError::GravityNotPositive)
        } else if !pos(self.max_topic_lag_s) {
            Err(VtiParamsError::MaxTopicLagNotPositive)
        } else {
            Ok(())
        }
    }

    /// Validates into a [`VtiConfig`].
    pub fn check(self) -> Result<VtiConfig, VtiParamsError> {
        self.check_ref()?;
        Ok(VtiConfig(self))
    }
}

/// Window length in samples for a window in seconds (odd, >= 1); 0 for nonsense input.
fn window_len_for(window_s: f64, clock_hz: f64) -> usize {
    let half = (window_s * clock_hz / 2.0).round();
    if (0.0..1e9).contains(&half) {
        odd_window_len(2 * half as usize)
    } else {
        0
    }
}

/// Checked VTI parameters (see [`VtiParams`] for the meaning and defaults of each).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct VtiConfig(VtiParams);

impl VtiConfig {
    /// m (kg).
    pub fn mass_kg(&self) -> f64 {
        self.0.mass_kg
    }
    /// r (m).
    pub fn wheel_radius_m(&self) -> f64 {
        self.0.wheel_radius_m
    }
    /// Track width (m).
    pub fn track_width_m(&self) -> f64 {
        self.0.track_width_m
    }
    /// s0.
    pub fn tire_slip_constant(&self) -> f64 {
        self.0.tire_slip_constant
    }
    /// One side per wheel joint.
    pub fn wheel_sides(&self) -> &[Side] {
        &self.0.wheel_sides
    }
    /// Number of wheel joints.
    pub fn n_wheels(&self) -> usize {
        self.0.wheel_sides.len()
    }
    /// Quasi-steady speed gate (m/s).
    pub fn min_speed_mps(&self) -> f64 {
        self.0.min_speed_mps
    }
    /// Quasi-steady acceleration gate (m/s²).
    pub fn max_accel_mps2(&self) -> f64 {
        self.0.max_accel_mps2
    }
    /// Common clock rate (Hz).
    pub fn clock_hz(&self) -> f64 {
        self.0.clock_hz
    }
    /// Common clock spacing (ns), `round(1e9 / clock_hz)`.
    pub fn dt_ns(&self) -> i64 {
        ((1e9 / self.0.clock_hz).round() as i64).max(1)
    }
    /// Window length (s).
    pub fn window_s(&self) -> f64 {
        self.0.window_s
    }
    /// Window length in clock samples (odd): 51 for the defaults.
    pub fn window_len(&self) -> usize {
        window_len_for(self.0.window_s, self.0.clock_hz)
    }
    /// Half window (samples): 25 for the defaults. Also the half width of the spike median.
    pub fn half_window(&self) -> usize {
        self.window_len() / 2
    }
    /// Longest bridged raw gap (s).
    pub fn max_gap_s(&self) -> f64 {
        self.0.max_gap_s
    }
    /// Spike threshold (robust σ).
    pub fn spike_sigma(&self) -> f64 {
        self.0.spike_sigma
    }
    /// g (m/s²).
    pub fn gravity_mps2(&self) -> f64 {
        self.0.gravity_mps2
    }
    /// Streaming topic lag bound (s).
    pub fn max_topic_lag_s(&self) -> f64 {
        self.0.max_topic_lag_s
    }
    /// Samples on each side of an output that its value depends on: the longest filter chain
    /// is speed → Hamming smooth (half window) and the wheel speeds → spike median (half
    /// window) → Hamming smooth (half window), so 2 half windows (50 samples = 0.5 s).
    pub fn support_samples(&self) -> usize {
        2 * self.half_window()
    }
    /// How far behind the slowest topic's newest message a sample is emitted by
    /// `drain_ready` (ns): the support plus `max_gap_s` (0.7 s for the defaults).
    pub fn emit_lag_ns(&self) -> i64 {
        let s = i64::try_from(self.support_samples()).unwrap_or(i64::MAX);
        self.dt_ns()
            .saturating_mul(s)
            .saturating_add(seconds_to_ns(self.0.max_gap_s))
    }
    /// The parameters back, e.g. to change one and check again.
    pub fn params(&self) -> &VtiParams {
        &self.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn base() -> VtiParams {
        VtiParams::new(50.0, 0.12, 0.45, 0.08, vec![Side::Left, Side::Right])
    }

    #[test]
    fn defaults_check() {
        let c = base().check().unwrap();
        assert_eq!(c.window_len(), 51);
        assert_eq!(c.half_window(), 25);
        assert_eq!(c.dt_ns(), 10_000_000);
        assert_eq!(c.support_samples(), 50);
        assert_eq!(c.emit_lag_ns(), 700_000_000);
        assert_eq!(c.min_speed_mps(), 0.3);
        assert_eq!(c.max_accel_mps2(), 0.5);
        assert_eq!(c.gravity_mps2(), 9.81);
        assert_eq!(c.spike_sigma(), 5.0);
        assert_eq!(c.max_gap_s(), 0.2);
    }

    #[test]
    fn one_error_per_rule() {
        type E = VtiParamsError;
        let table: Vec<(VtiParams, E)> = vec![
            (base().mass_kg(0.0), E::MassNotPositive),
            (base().mass_kg(f64::NAN), E::MassNotPositive),
            (base().wheel_radius_m(-0.1), E::WheelRadiusNotPositive),
            (base().track_width_m(0.0), E::TrackWidthNotPositive),
            (
                base().tire_slip_constant(0.0),
                E::TireSlipConstantNotPositive,
            ),
            (base().wheel_sides(vec![]), E::NoWheels),
            (base().min_speed_mps(-1.0), E::MinSpeedNegative),
            (base().max_accel_mps2(0.0), E::MaxAccelNotPositive),
            (base().clock_hz(0.0), E::ClockHzOutOfRange),
            (base().clock_hz(1e6), E::ClockHzOutOfRange),
            (base().window_s(0.001), E::WindowOutOfRange),
            (base().window_s(f64::INFINITY), E::WindowOutOfRange),
            (base().window_s(1e6), E::WindowOutOfRange),
            (base().max_gap_s(0.0), E::MaxGapNotPositive),
            (base().spike_sigma(-5.0), E::SpikeSigmaNotPositive),
            (base().gravity_mps2(0.0), E::GravityNotPositive),
            (base().max_topic_lag_s(0.0), E::MaxTopicLagNotPositive),
        ];
        for (p, e) in table {
            assert_eq!(p.check(), Err(e));
        }
        assert!(base().min_speed_mps(0.0).check().is_ok());
    }

    #[test]
    fn side_from_joint_name() {
        let cases = [
            ("front_left_wheel", Some(Side::Left)),
            ("REAR_RIGHT_WHEEL_JOINT", Some(Side::Right)),
            ("LeftWheel", Some(Side::Left)),
            ("wheel_l", Some(Side::Left)),
            ("wheel_r", Some(Side::Right)),
            ("wheel_l_joint", Some(Side::Left)),
            ("fr_wheel", None),
            ("left_right", None),
            ("caster", None),
            ("", None),
        ];
        for (name, want) in cases {
            assert_eq!(Side::from_joint_name(name), want, "{name}");
        }
        assert!(Side::Left < Side::Right);
        assert_eq!(serde_json::to_string(&Side::Left).unwrap(), "\"left\"");
    }

    #[test]
    fn autotraits() {
        fn is_send_sync<T: Send + Sync>() {}
        is_send_sync::<VtiConfig>();
        is_send_sync::<VtiParamsError>();
    }
}
