//! End-to-end checks of the VTI processor on drives generated here with the contract physics
//! (flat ground, known rolling resistance, tyre model slip, IMU disturbance D = ρ v).

use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

use super::*;

const M: f64 = 50.0;
const R: f64 = 0.12;
const TRACK: f64 = 0.45;
const S0: f64 = 0.08;
const G: f64 = 9.81;
const MS: i64 = 1_000_000;

fn config() -> VtiConfig {
    VtiParams::new(
        M,
        R,
        TRACK,
        S0,
        vec![Side::Left, Side::Right, Side::Left, Side::Right],
    )
    .check()
    .unwrap()
}

fn gauss(rng: &mut Xoshiro256PlusPlus) -> f64 {
    let u1: f64 = rng.gen_range(1e-12..1.0);
    let u2: f64 = rng.gen();
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

/// The drive's truth and sensor noise.
struct Drive {
    duration_s: f64,
    /// Ground speed (m/s) at time t (s), and its derivative.
    speed: fn(f64) -> (f64, f64),
    yaw_rate_rad_s: f64,
    resistance_left: f64,
    resistance_right: f64,
    mu: f64,
    rho: f64,
    /// Noise std: wheel velocity (rad/s), effort (N·m), odom speed (m/s).
    noise: (f64, f64, f64),
    seed: u64,
}

impl Drive {
    fn flat(speed: fn(f64) -> (f64, f64)) -> Self {
        Drive {
            duration_s: 30.0,
            speed,
            yaw_rate_rad_s: 0.0,
            resistance_left: 0.05,
            resistance_right: 0.05,
            mu: 0.3,
            rho: 2.0,
            noise: (0.0, 0.0, 0.0),
            seed: 1,
        }
    }
}

struct Log {
    joints: Vec<JointReading>,
    imu: Vec<ImuReading>,
    odom: Vec<OdomReading>,
}

/// Slip that mobilises traction ψ under friction μ: `s = −s0 ln(1 − ψ/μ)`.
fn slip_for(psi: f64, mu: f64) -> f64 {
    -S0 * (1.0 - psi / mu).ln()
}

/// Joints at 50 Hz (+3 ms), IMU at 100 Hz (+5 ms: off the clock grid), odom at 50 Hz (+7 ms).
fn generate(d: &Drive) -> Log {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(d.seed);
    let t0 = 1_700_000_000_000_000_000i64;
    let n50 = (d.duration_s * 50.0) as i64;
    let mut log = Log {
        joints: vec![],
        imu: vec![],
        odom: vec![],
    };
    for k in 0..n50 {
        let t_ns = t0 + k * 20 * MS + 3 * MS;
        let t = (t_ns - t0) as f64 * 1e-9;
        let (v, a) = (d.speed)(t);
        let mut vel = vec![0.0; 4];
        let mut eff = vec![0.0; 4];
        for (side, c_rr, sign) in [(0, d.resistance_left, -1.0), (1, d.resistance_right, 1.0)] {
            let v_side = v + sign * d.yaw_rate_rad_s * TRACK / 2.0;
            let f_side = 0.5 * M * (G * c_rr + a);
            let psi = f_side / (0.5 * M * G);
            let rim = v_side / (1.0 - slip_for(psi, d.mu));
            for wheel in [side, side + 2] {
                vel[wheel] = rim / R + d.noise.0 * gauss(&mut rng);
                eff[wheel] = f_side * R / 2.0 + d.noise.1 * gauss(&mut rng);
            }
        }
        log.joints.push(JointReading {
            t_ns,
            velocities: vel,
            efforts: eff,
        });
        let t_ns = t0 + k * 20 * MS + 7 * MS;
        let (v, _) = (d.speed)((t_ns - t0) as f64 * 1e-9);
        log.odom.push(OdomReading {
            t_ns,
            speed_mps: v + d.noise.2 * gauss(&mut rng),
            pitch_rad: 0.0,
            yaw_rate_rad_s: d.yaw_rate_rad_s,
        });
    }
    for k in 0..2 * n50 {
        let t_ns = t0 + k * 10 * MS + 5 * MS;
        let (v, _) = (d.speed)((t_ns - t0) as f64 * 1e-9);
        log.imu.push(ImuReading {
            t_ns,
            accel_z_mps2: G + d.rho * v * gauss(&mut rng),
        });
    }
    log
}

fn batch(log: &Log) -> Vec<VtiSample> {
    compute_batch(&config(), &log.joints, &log.imu, &log.odom)
}

/// Mean of a field over the samples from 2 s to 2 s before the end, and how many are `None`.
fn mean_of(out: &[VtiSample], f: impl Fn(&VtiSample) -> Option<f64>) -> (f64, usize, usize) {
    let (t_first, t_last) = (out[0].t_ns, out[out.len() - 1].t_ns);
    let inner: Vec<&VtiSample> = out
        .iter()
        .filter(|s| s.t_ns > t_first + 2_000 * MS && s.t_ns < t_last - 2_000 * MS)
        .collect();
    let vals: Vec<f64> = inner.iter().filter_map(|s| f(s)).collect();
    let mean = vals.iter().sum::<f64>() / vals.len().max(1) as f64;
    (mean, vals.len(), inner.len() - vals.len())
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

#[test]
fn noiseless_wheels_recover_resistance_and_friction_exactly_and_roughness() {
    let log = generate(&Drive::flat(|_| (1.5, 0.0)));
    let out = batch(&log);
    assert!(out.len() > 2900, "{}", out.len());
    let (res, n, missing) = mean_of(&out, |s| s.resistance);
    assert_eq!(missing, 0);
    assert!(n > 2000);
    assert!(rel(res, 0.05) < 1e-9, "{res}");
    let (mu, _, missing) = mean_of(&out, |s| s.friction);
    assert_eq!(missing, 0);
    assert!(rel(mu, 0.3) < 1e-9, "{mu}");
    // every inner sample, not just the mean
    for s in &out[300..out.len() - 300] {
        assert!(rel(s.resistance.unwrap(), 0.05) < 1e-9);
        assert!(rel(s.friction.unwrap(), 0.3) < 1e-9);
        assert!(rel(s.resistance_left.unwrap(), 0.05) < 1e-9);
        assert!(rel(s.friction_right.unwrap(), 0.3) < 1e-9);
        assert!(rel(s.speed_mps.unwrap(), 1.5) < 1e-12);
    }
    let (rough, _, missing) = mean_of(&out, |s| s.roughness);
    assert_eq!(missing, 0);
    assert!(rel(rough, 2.0) < 0.05, "{rough}");
    // samples sit on the absolute 100 Hz grid
    assert!(out.iter().all(|s| s.t_ns % (10 * MS) == 0));
    assert!(out.windows(2).all(|w| w[1].t_ns == w[0].t_ns + 10 * MS));
}

#[test]
fn noisy_sensors_recover_vti_within_tolerance() {
    let mut d = Drive::flat(|_| (1.5, 0.0));
    d.noise = (0.01, 0.02, 0.003);
    d.seed = 11;
    let mut log = generate(&d);
    // one wheel-speed spike of 10x, and some NaN readings on every topic
    log.joints[700].velocities[1] *= 10.0;
    log.joints[300].velocities[0] = f64::NAN;
    log.joints[301].efforts[3] = f64::INFINITY;
    log.imu[1000].accel_z_mps2 = f64::NAN;
    log.odom[900].speed_mps = f64::NAN;
    log.odom[901].pitch_rad = f64::NEG_INFINITY;

    let mut p = VtiProcessor::new(config());
    for j in &log.joints {
        p.push_joints(j.t_ns, &j.velocities, &j.efforts);
    }
    for r in &log.imu {
        p.push_imu(r.t_ns, r.accel_z_mps2);
    }
    for o in &log.odom {
        p.push_odom(o.t_ns, o.speed_mps, o.pitch_rad, o.yaw_rate_rad_s);
    }
    let out = p.finish();
    let st = p.stats();
    assert_eq!(st.nonfinite_joint, 2);
    assert_eq!(st.nonfinite_imu, 1);
    assert_eq!(st.nonfinite_odom, 2);
    assert_eq!(st.nonfinite_skipped(), 5);
    assert!(st.spikes_removed >= 1, "{st:?}");
    assert_eq!(st.samples_emitted, out.len() as u64);

    let (res, _, missing) = mean_of(&out, |s| s.resistance);
    assert_eq!(missing, 0, "NaNs are bridged, nothing goes missing");
    assert!(rel(res, 0.05) < 0.01, "{res}");
    let (mu, _, _) = mean_of(&out, |s| s.friction);
    assert!(rel(mu, 0.3) < 0.02, "{mu}");
    let (rough, _, _) = mean_of(&out, |s| s.roughness);
    assert!(rel(rough, 2.0) < 0.05, "{rough}");
    // the spike at joint message 700 (t ≈ 14 s) leaves no trace around it
    let t_spike = log.joints[700].t_ns;
    for s in out.iter().filter(|s| (s.t_ns - t_spike).abs() < 500 * MS) {
        assert!(rel(s.resistance.unwrap(), 0.05) < 0.05);
        assert!(rel(s.friction.unwrap(), 0.3) < 0.2, "{:?}", s.friction);
    }
}

#[test]
fn gentle_acceleration_is_corrected_by_m_a() {
    // a = 0.2 m/s² from 1 m/s: F = m (g C_rr + a); resistance must still read 0.05
    let mut d = Drive::flat(|t| (1.0 + 0.2 * t, 0.2));
    d.duration_s = 8.0;
    let out = batch(&generate(&d));
    let (res, n, missing) = mean_of(&out, |s| s.resistance);
    assert_eq!(missing, 0);
    assert!(n > 300);
    assert!(rel(res, 0.05) < 1e-6, "{res}");
}

#[test]
fn slow_speed_is_gated_out() {
    let mut d = Drive::flat(|_| (0.2, 0.0));
    d.duration_s = 5.0;
    let out = batch(&generate(&d));
    assert!(out.len() > 400);
    for s in &out {
        assert!(s.resistance.is_none() && s.roughness.is_none() && s.friction.is_none());
        assert!(s.resistance_left.is_none() && s.friction_right.is_none());
    }
    let (v, n, _) = mean_of(&out, |s| s.speed_mps);
    assert!(
        n > 0 && rel(v, 0.2) < 1e-9,
        "speed itself is still reported"
    );
}

#[test]
fn firm_acceleration_is_gated_out() {
    // 1 m/s² between 2 s and 4 s, steady 1.5 m/s before, 3.5 m/s after
    let mut d = Drive::flat(|t| {
        if t < 2.0 {
            (1.5, 0.0)
        } else if t < 4.0 {
            (1.5 + (t - 2.0), 1.0)
        } else {
            (3.5, 0.0)
        }
    });
    d.duration_s = 7.0;
    let out = batch(&generate(&d));
    let t0 = out[0].t_ns;
    let at = |s: f64| {
        out.iter()
            .find(|x| x.t_ns >= t0 + (s * 1e9) as i64)
            .unwrap()
    };
    for t in [2.5, 3.0, 3.5] {
        let s = at(t);
        assert!(s.speed_mps.is_some());
        assert!(s.resistance.is_none() && s.friction.is_none() && s.roughness.is_none());
    }
    for t in [1.0, 5.5] {
        assert!(at(t).resistance.is_some());
    }
}

#[test]
fn per_side_resistance_and_friction_in_a_turn() {
    let mut d = Drive::flat(|_| (1.5, 0.0));
    d.yaw_rate_rad_s = 0.2;
    d.resistance_left = 0.04;
    d.resistance_right = 0.08;
    d.noise = (0.005, 0.01, 0.0);
    d.duration_s = 20.0;
    let out = batch(&generate(&d));
    let (rl, _, ml) = mean_of(&out, |s| s.resistance_left);
    let (rr, _, mr) = mean_of(&out, |s| s.resistance_right);
    assert_eq!((ml, mr), (0, 0));
    assert!(rel(rl, 0.04) < 0.01, "{rl}");
    assert!(rel(rr, 0.08) < 0.01, "{rr}");
    let (r, _, _) = mean_of(&out, |s| s.resistance);
    assert!(rel(r, 0.06) < 0.01, "{r}");
    let (fl, _, _) = mean_of(&out, |s| s.friction_left);
    let (fr, _, _) = mean_of(&out, |s| s.friction_right);
    assert!(rel(fl, 0.3) < 0.02, "{fl}");
    assert!(rel(fr, 0.3) < 0.02, "{fr}");
    // with the wrong yaw sign the left slip comes out negative: friction off or missing
    let mut flipped = generate(&d);
    for o in &mut flipped.odom {
        o.yaw_rate_rad_s = -o.yaw_rate_rad_s;
    }
    let (fl_bad, _, _) = mean_of(&batch(&flipped), |s| s.friction_left);
    assert!(rel(fl_bad, 0.3) > 0.1, "{fl_bad}");
}

/// Pushes events in log order (odom delayed by `odom_delay_ns` in arrival), in random-sized
/// pieces, draining after each piece.
fn stream(log: &Log, seed: u64, odom_delay_ns: i64) -> (Vec<VtiSample>, VtiProcessor, i64) {
    enum Ev<'a> {
        J(&'a JointReading),
        I(&'a ImuReading),
        O(&'a OdomReading),
    }
    let mut evs: Vec<(i64, Ev)> = log.joints.iter().map(|j| (j.t_ns, Ev::J(j))).collect();
    evs.extend(log.imu.iter().map(|r| (r.t_ns, Ev::I(r))));
    evs.extend(log.odom.iter().map(|o| (o.t_ns + odom_delay_ns, Ev::O(o))));
    evs.sort_by_key(|e| e.0);
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let mut p = VtiProcessor::new(config());
    let mut out = Vec::new();
    let mut max_emit_ahead = i64::MIN;
    let mut i = 0;
    while i < evs.len() {
        let piece = rng.gen_range(1..400);
        for (_, ev) in evs.iter().skip(i).take(piece) {
            match ev {
                Ev::J(j) => p.push_joints(j.t_ns, &j.velocities, &j.efforts),
                Ev::I(r) => p.push_imu(r.t_ns, r.accel_z_mps2),
                Ev::O(o) => p.push_odom(o.t_ns, o.speed_mps, o.pitch_rad, o.yaw_rate_rad_s),
            }
        }
        i += piece;
        let newest = evs[i.min(evs.len()) - 1].0;
        let drained = p.drain_ready();
        if let Some(last) = drained.last() {
            max_emit_ahead = max_emit_ahead.max(last.t_ns - newest);
        }
        out.extend(drained);
        assert!(
            p.raw_len() < 4 * 500,
            "raw buffer stays bounded: {}",
            p.raw_len()
        );
    }
    assert!(
        out.len() > 1000,
        "most samples come out before finish: {}",
        out.len()
    );
    out.extend(p.finish());
    (out, p, max_emit_ahead)
}

#[test]
fn streaming_equals_batch_exactly() {
    let mut d = Drive::flat(|t| (1.5 + 0.3 * (0.5 * t).sin(), 0.15 * (0.5 * t).cos()));
    d.noise = (0.01, 0.02, 0.003);
    d.yaw_rate_rad_s = 0.1;
    d.duration_s = 20.0;
    let mut log = generate(&d);
    log.joints[123].velocities[2] *= 8.0;
    log.imu[456].accel_z_mps2 = f64::NAN;
    let want = batch(&log);
    for (seed, delay) in [(1, 0), (2, 0), (3, 400 * MS)] {
        let (got, p, ahead) = stream(&log, seed, delay);
        assert_eq!(got.len(), want.len());
        assert!(got == want, "seed {seed}: streaming differs from batch");
        assert_eq!(p.stats().nonfinite_imu, 1);
        // nothing is emitted later than 0.7 s before the newest pushed message (+ delay)
        assert!(ahead <= -700 * MS + delay, "{ahead}");
    }
}

#[test]
fn silent_topic_does_not_hold_back_output() {
    let mut log = generate(&Drive::flat(|_| (1.5, 0.0)));
    let t_cut = log.imu[1000].t_ns; // IMU stops at ~10 s of 30 s
    log.imu.truncate(1000);
    let mut p = VtiProcessor::new(config());
    let mut drained = Vec::new();
    for (j, o) in log.joints.iter().zip(&log.odom) {
        p.push_joints(j.t_ns, &j.velocities, &j.efforts);
        p.push_odom(o.t_ns, o.speed_mps, o.pitch_rad, o.yaw_rate_rad_s);
        while log.imu.first().is_some_and(|r| r.t_ns <= o.t_ns) {
            let r = log.imu.remove(0);
            p.push_imu(r.t_ns, r.accel_z_mps2);
        }
        drained.extend(p.drain_ready());
    }
    let last = drained.last().unwrap();
    assert!(
        last.t_ns > t_cut + 15_000 * MS,
        "kept emitting after the IMU went silent"
    );
    assert!(p.raw_len() < 2000);
    assert!(last.resistance.is_some() && last.roughness.is_none());
}

#[test]
fn out_of_order_and_malformed_messages_are_counted() {
    let mut p = VtiProcessor::new(config());
    p.push_imu(100, 9.8);
    p.push_imu(100, 9.8);
    p.push_imu(50, 9.8);
    p.push_joints(10, &[1.0; 4], &[]);
    p.push_joints(20, &[1.0; 3], &[0.0; 4]);
    p.push_joints(30, &[1.0; 4], &[0.0; 2]);
    let st = p.stats();
    assert_eq!(st.out_of_order, 2);
    // three wheel velocities for four wheels, two efforts for four
    assert_eq!(st.malformed_joint, 2);
    // no effort at all: not malformed, not measured
    assert_eq!(st.no_effort, 1);
    // empty input: nothing, no panic
    let mut q = VtiProcessor::new(config());
    assert!(q.drain_ready().is_empty());
    assert!(q.finish().is_empty());
}

#[test]
fn time_jump_is_skipped_not_filled() {
    // two 3 s drives 1e6 s apart: output covers only the two drives
    let d = Drive {
        duration_s: 3.0,
        ..Drive::flat(|_| (1.5, 0.0))
    };
    let a = generate(&d);
    let mut b = generate(&d);
    let jump = 1_000_000 * 1_000 * MS;
    b.joints.iter_mut().for_each(|j| j.t_ns += jump);
    b.imu.iter_mut().for_each(|r| r.t_ns += jump);
    b.odom.iter_mut().for_each(|o| o.t_ns += jump);
    let cat = |x: &Log, y: &Log| Log {
        joints: x.joints.iter().chain(&y.joints).cloned().collect(),
        imu: x.imu.iter().chain(&y.imu).copied().collect(),
        odom: x.odom.iter().chain(&y.odom).copied().collect(),
    };
    let out = batch(&cat(&a, &b));
    assert!(out.len() < 700, "{}", out.len());
    let one = batch(&a);
    assert_eq!(&out[..one.len()], &one[..]);
}
