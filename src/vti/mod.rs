//! Vehicle-terrain interaction (VTI) from the robot's own sensors (contract section 3):
//! wheel joint velocities and efforts, IMU z acceleration and odometry speed / pitch / yaw
//! rate become resistance (C_rr), roughness (1/s) and friction (μ) series on one uniform
//! clock, with `None` wherever a value is not measured.
//!
//! - `filters`: plain slice filters (resample, spike removal, Hamming smooth / std,
//!   derivative), each written once.
//! - `physics`: the contract's formulas at one instant.
//! - `params`: `VtiParams` → `check()` → `VtiConfig`, and the wheel `Side`.
//! - `processor`: `VtiProcessor`, one streaming code path for online and batch use
//!   (`compute_batch`).
//!
//! Choices the contract leaves open, made here:
//! - The clock is absolute: sample k sits at `k · dt_ns` log time (100 Hz: every 10 ms).
//! - Wheel-speed spikes are set to `None` (then bridged by the smoothing), not to the median.
//! - a = dv_g/dt is the least-squares slope over the 0.5 s window of the resampled (not
//!   smoothed) odometry speed.
//! - D is the Hamming-weighted std with the effective-sample correction, over the IMU z
//!   readings resampled to the nearest reading (interpolation would lower the variance).
//! - Per side: the side's efforts and wheels, half the vehicle mass, ground speed
//!   `v_g − ω·track/2` (left) / `v_g + ω·track/2` (right), the vehicle's a and θ (yaw
//!   acceleration neglected); a side slower than `min_speed_mps` is gated out.
//! - The speed gate is signed: reversing is gated out.

pub mod filters;
pub mod params;
pub mod physics;
pub mod processor;
pub mod stats;
#[cfg(test)]
mod synthetic_tests;
mod triple;

pub use filters::{
    derivative, hamming_smooth, hamming_std, hamming_window, remove_spikes, resample,
    resample_nearest, Clock,
};
pub use params::{Side, VtiConfig, VtiParams, VtiParamsError};
pub use triple::{Vti, VtiKind};

/// The contract's error of a prediction `p` against a measurement or truth `q` (section 5):
/// `|p − q| / ((|p| + |q|) / 2)`, 0 when both are 0.
pub fn relative_error(p: f64, q: f64) -> f64 {
    let denom = (p.abs() + q.abs()) / 2.0;
    if denom == 0.0 {
        0.0
    } else {
        (p - q).abs() / denom
    }
}
pub use processor::{
    compute_batch, ImuReading, JointReading, OdomReading, VtiProcessor, VtiSample, VtiStats,
};
