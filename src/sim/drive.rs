//! Recording a simulated drive: the vehicle moves through the world, its sensors are sampled
//! at realistic rates with noise, the camera renders the ground, and everything goes to an
//! MCAP file exactly as `ros2 bag record` would write it, with the robot file attached as
//! `robot.toml`. Beside it goes the truth: the world and the vehicle's true poses.

use super::render::{camera_pose, ExposureDrift, Renderer};
use super::texture::TextureSet;
use super::vehicle::{RouteKind, State, Vehicle, VehicleParams, Wheels, G};
use crate::log::camera::encode_jpeg;
use crate::log::msg::{
    CameraInfo, CompressedImage, Header, Imu, JointState, MsgType, Odometry, TfMessage, Time,
    TransformStamped,
};
use crate::log::write::RosWriter;
use crate::log::LogError;
use crate::robot::Robot;
use crate::truth::world::{TerrainKind, World};
use crate::truth::{Truth, TruthPose};
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use rayon::prelude::*;

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use thiserror::Error;

/// The log time of a simulated drive's start (ns).
pub const T0_NS: i64 = 1_700_000_000_000_000_000;
/// The camera's optical frame name.
pub const CAMERA_FRAME: &str = "camera_optical_frame";

#[derive(Debug, Error)]
pub enum SimError {
    #[error(transparent)]
    Log(#[from] LogError),
    #[error(transparent)]
    Texture(#[from] super::texture::TextureError),
    #[error("rendering: {0}")]
    Render(String),
    #[error("{what} {path}: {source}")]
    Io {
        what: &'static str,
        path: String,
        source: std::io::Error,
    },
    #[error("writing the truth file {path}: {message}")]
    Truth { path: String, message: String },
    #[error("bad simulation setting: {0}")]
    Setting(String),
}

/// What to simulate.
#[derive(Debug, Clone)]
pub struct SimParams {
    pub seconds: f64,
    pub seed: u64,
    /// Real photos in `DIR/<kind>/*.png`; procedural textures when `None`.
    pub textures: Option<PathBuf>,
    pub width: u32,
    pub height: u32,
    pub fps: f64,
    /// Horizontal field of view, degrees.
    pub hfov_deg: f64,
    pub route: RouteKind,
    /// The world; generated from the seed over every terrain kind when `None`.
    pub world: Option<World>,
    /// Overall light level; drawn from the seed (0.85–1.15) when `None`.
    pub lighting: Option<f32>,
    pub jpeg_quality: u8,
    pub robot: Robot,
    /// Seed of the procedural textures; the drive's seed when `None`. Two drives over one
    /// world see the same ground only with the same texture seed.
    pub texture_seed: Option<u64>,
}

impl Default for SimParams {
    fn default() -> Self {
        Self {
            seconds: 60.0,
            seed: 1,
            textures: None,
            width: 640,
            height: 480,
            fps: 15.0,
            hfov_deg: 70.0,
            route: RouteKind::Mixed,
            world: None,
            lighting: None,
            jpeg_quality: 85,
            robot: Robot::builtin(),
            texture_seed: None,
        }
    }
}

impl SimParams {
    /// The pinhole intrinsics (fx, fy, cx, cy) of the simulated camera.
    pub fn intrinsics(&self) -> (f64, f64, f64, f64) {
        let f = f64::from(self.width) / 2.0 / (self.hfov_deg.to_radians() / 2.0).tan();
        (
            f,
            f,
            f64::from(self.width) / 2.0,
            f64::from(self.height) / 2.0,
        )
    }
}

/// What a finished simulation made.
#[derive(Debug, Clone)]
pub struct SimOutcome {
    pub log: PathBuf,
    pub truth: PathBuf,
    pub frames: u64,
    pub messages: u64,
    pub seconds: f64,
    /// Whether it was stopped early (the log is complete up to there).
    pub interrupted: bool,
}

/// Messages ready to write, in time order: (t_ns, topic, payload).
type Batch = Vec<(i64, String, Vec<u8>)>;

enum Pending {
    Ready(String, Vec<u8>),
    Frame {
        pose: nalgebra::Isometry3<f64>,
        exposure: f32,
        seed: u64,
    },
}

fn header(t_ns: i64, frame: &str) -> Header {
    Header {
        stamp: Time::from_nanos(t_ns),
        frame_id: frame.into(),
    }
}

/// The base_footprint → camera optical frame transform of a robot's camera mounting.
pub fn base_from_camera(robot: &Robot) -> nalgebra::Isometry3<f64> {
    let c = robot
        .camera
        .as_ref()
        .unwrap_or(&crate::robot::CameraMount::SIMULATED);
    camera_pose(
        nalgebra::Point3::new(c.forward_m, 0.0, c.height_m),
        0.0,
        c.pitch_deg.to_radians(),
    )
}

/// Records a drive to `out` (and its truth beside it). `stop` ends it early, keeping a
/// complete, shorter log. `progress` gets the fraction done.
/// The world `simulate` drives over by default for a seed: every terrain kind, 300 m across.
pub fn site_world(seed: u64) -> World {
    World::generate(seed, &TerrainKind::ALL, 150.0)
}

pub fn simulate(
    params: &SimParams,
    out: &Path,
    stop: &AtomicBool,
    progress: &mut dyn FnMut(f64),
) -> Result<SimOutcome, SimError> {
    if !(params.seconds > 0.0 && params.seconds.is_finite()) {
        return Err(SimError::Setting("--seconds must be positive".into()));
    }
    if params.width < 32 || params.height < 32 {
        return Err(SimError::Setting("--size must be at least 32x32".into()));
    }
    let robot = &params.robot;
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(params.seed);
    let lighting = params.lighting.unwrap_or_else(|| rng.gen_range(0.85..1.15));
    let world = match &params.world {
        Some(w) => w.clone(),
        None => site_world(params.seed),
    }
    .with_lighting(lighting);
    let textures = match &params.textures {
        Some(dir) => TextureSet::from_dir(dir, 8)?,
        None => TextureSet::procedural(params.texture_seed.unwrap_or(params.seed)),
    };
    let (fx, fy, cx, cy) = params.intrinsics();
    let renderer = Renderer::new(params.width, params.height, fx, fy, cx, cy);
    let mut exposure = ExposureDrift::new(params.seed ^ 0xe7905);
    let vparams = VehicleParams::from_robot(robot);
    let mut vehicle = Vehicle::new(vparams, params.route, params.seed, 150.0);
    let ground_at = |x: f64, y: f64| world.vti_at(x, y);

    let (mut w, joint_topic, info, b_from_c) = start_log(params, out)?;

    let dt_s = 0.01;
    let steps = (params.seconds / dt_s).round() as u64;
    let frame_period_ns = (1e9 / params.fps).round() as i64;
    let mut next_frame_ns = T0_NS;
    let mut pending: Vec<(i64, Pending)> = Vec::new();
    let mut poses = Vec::new();
    let mut frames = 0u64;
    let mut messages = 1u64;
    let mut interrupted = false;
    // The MCAP writer (zstd compression, file output) runs on its own thread, one batch of
    // messages (1 s of driving) at a time, while the next second is simulated and rendered.
    let (tx, rx) = std::sync::mpsc::sync_channel::<Batch>(1);
    let writer = std::thread::spawn(move || -> Result<RosWriter, LogError> {
        for batch in rx {
            for (t_ns, topic, payload) in batch {
                w.write(&topic, t_ns, &payload)?;
            }
        }
        Ok(w)
    });
    for step in 0..steps {
        let wheels = vehicle.step(dt_s, &ground_at);
        let s = *vehicle.state();
        let t_ns = T0_NS + ((step + 1) as f64 * dt_s * 1e9).round() as i64;
        proprio_messages(
            Proprio {
                step,
                t_ns,
                state: &s,
                wheels: &wheels,
                wheel_angles: vehicle.wheel_angles(),
            },
            robot,
            &joint_topic,
            &mut rng,
            &mut pending,
            &mut poses,
        );
        let exp = exposure.step(dt_s);
        if t_ns >= next_frame_ns {
            next_frame_ns += frame_period_ns;
            let base = nalgebra::Isometry3::from_parts(
                nalgebra::Translation3::new(s.x, s.y, 0.0),
                nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.0, s.yaw),
            );
            pending.push((
                t_ns,
                Pending::Frame {
                    pose: base * b_from_c,
                    exposure: exp,
                    seed: params.seed.wrapping_mul(1_000_003).wrapping_add(frames),
                },
            ));
            frames += 1;
        }
        let last = step + 1 == steps;
        if stop.load(Ordering::Relaxed) {
            interrupted = true;
        }
        if (step + 1) % 100 == 0 || last || interrupted {
            let batch = flush(&mut pending, &renderer, &world, &textures, params, &info)?;
            messages += batch.len() as u64;
            if tx.send(batch).is_err() {
                // The writer stopped on an error; it is reported by the join below.
                break;
            }
            progress((step + 1) as f64 / steps as f64);
            if interrupted {
                break;
            }
        }
    }
    drop(tx);
    let w = writer
        .join()
        .map_err(|_| SimError::Render("MCAP writer thread panicked".into()))??;
    let log = w.finish()?;
    let (truth_path, seconds) = save_truth(params, out, world, poses)?;
    Ok(SimOutcome {
        log,
        truth: truth_path,
        frames,
        messages,
        seconds,
        interrupted,
    })
}

/// Creates the log `out` (and its folder): the robot file attached, the topics declared, the
/// camera's mounting on /tf_static. Returns the writer, the joint states' topic, the camera
/// info every frame carries and the camera's pose in base_footprint.
fn start_log(
    params: &SimParams,
    out: &Path,
) -> Result<(RosWriter, String, CameraInfo, nalgebra::Isometry3<f64>), SimError> {
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| SimError::Io {
            what: "creating folder",
            path: dir.display().to_string(),
            source: e,
        })?;
    }
    let robot = &params.robot;
    let topics = &robot.topics;
    let (fx, fy, cx, cy) = params.intrinsics();
    let mut w = RosWriter::create(out)?;
    w.attach(
        "robot.toml",
        "application/toml",
        robot.to_toml().as_bytes(),
        T0_NS,
    )?;
    w.add_topic(&topics.tf_static, MsgType::TfMessage)?;
    w.add_topic(&topics.camera_info, MsgType::CameraInfo)?;
    w.add_topic(&topics.image, MsgType::CompressedImage)?;
    w.add_topic(&topics.imu, MsgType::Imu)?;
    let joint_topic = topics
        .joint_states
        .first()
        .cloned()
        .unwrap_or_else(|| "/joint_states".into());
    w.add_topic(&joint_topic, MsgType::JointState)?;
    w.add_topic(&topics.odom, MsgType::Odometry)?;

    let b_from_c = base_from_camera(robot);
    let tr = b_from_c.translation.vector;
    let q = b_from_c.rotation.coords; // x, y, z, w
    let tf = TfMessage {
        transforms: vec![TransformStamped {
            header: header(T0_NS, "base_footprint"),
            child_frame_id: CAMERA_FRAME.into(),
            translation: [tr.x, tr.y, tr.z],
            rotation: [q.x, q.y, q.z, q.w],
        }],
    };
    w.write(&topics.tf_static, T0_NS, &tf.encode())?;
    let info = CameraInfo {
        header: header(T0_NS, CAMERA_FRAME),
        height: params.height,
        width: params.width,
        distortion_model: "plumb_bob".into(),
        d: vec![0.0; 5],
        k: [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
        ..Default::default()
    };
    Ok((w, joint_topic, info, b_from_c))
}

/// One simulation step's vehicle state, for its sensor messages.
struct Proprio<'a> {
    step: u64,
    t_ns: i64,
    state: &'a State,
    wheels: &'a Wheels,
    wheel_angles: &'a [f64],
}

/// A standard normal draw (Box–Muller).
fn normal(rng: &mut Xoshiro256PlusPlus) -> f64 {
    let u1: f64 = 1.0 - rng.gen::<f64>();
    let u2: f64 = rng.gen();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// The step's IMU message (100 Hz) and, every other step, JointState and Odometry (50 Hz)
/// with the truth pose, each with its sensor noise.
fn proprio_messages(
    p: Proprio,
    robot: &Robot,
    joint_topic: &str,
    rng: &mut Xoshiro256PlusPlus,
    pending: &mut Vec<(i64, Pending)>,
    poses: &mut Vec<TruthPose>,
) {
    let (step, t_ns, s, wheels) = (p.step, p.t_ns, p.state, p.wheels);
    let topics = &robot.topics;
    let joints = &robot.vehicle.wheel_joints;
    let rho = wheels.ground.iter().map(|g| g.roughness).sum::<f64>() / 4.0;
    // IMU, 100 Hz: vertical disturbance D = ρ v, plus sensor noise.
    let imu = Imu {
        header: header(t_ns, "base_link"),
        orientation: [0.0, 0.0, (s.yaw / 2.0).sin(), (s.yaw / 2.0).cos()],
        angular_velocity: [0.0, 0.0, s.yaw_rate + 0.002 * normal(rng)],
        linear_acceleration: [
            s.accel + 0.02 * normal(rng),
            s.speed * s.yaw_rate + 0.02 * normal(rng),
            G + rho * s.speed * normal(rng) + 0.02 * normal(rng),
        ],
        ..Default::default()
    };
    pending.push((t_ns, Pending::Ready(topics.imu.clone(), imu.encode())));
    if step % 2 == 1 {
        // JointState and Odometry, 50 Hz.
        let n = joints.len();
        let js = JointState {
            header: header(t_ns, ""),
            name: joints.clone(),
            position: (0..n).map(|i| p.wheel_angles[i % 4]).collect(),
            velocity: (0..n)
                .map(|i| wheels.velocity[i % 4] + 0.005 * normal(rng))
                .collect(),
            effort: (0..n)
                .map(|i| wheels.effort[i % 4] + 0.005 * normal(rng))
                .collect(),
        };
        pending.push((t_ns, Pending::Ready(joint_topic.to_string(), js.encode())));
        let odom = Odometry {
            header: header(t_ns, "odom"),
            child_frame_id: "base_footprint".into(),
            position: [s.x, s.y, 0.0],
            orientation: [0.0, 0.0, (s.yaw / 2.0).sin(), (s.yaw / 2.0).cos()],
            linear: [s.speed + 0.002 * normal(rng), 0.0, 0.0],
            angular: [0.0, 0.0, s.yaw_rate],
            ..Default::default()
        };
        pending.push((t_ns, Pending::Ready(topics.odom.clone(), odom.encode())));
        poses.push(TruthPose {
            t_ns,
            x: s.x,
            y: s.y,
            yaw: s.yaw,
            speed: s.speed,
        });
    }
}

/// Writes the truth file beside `out`: the world and the poses driven. Returns its path and
/// the seconds driven.
fn save_truth(
    params: &SimParams,
    out: &Path,
    world: World,
    poses: Vec<TruthPose>,
) -> Result<(std::path::PathBuf, f64), SimError> {
    let truth = Truth {
        format: 1,
        seed: params.seed,
        seconds: poses.last().map_or(0.0, |p| (p.t_ns - T0_NS) as f64 * 1e-9),
        textures: params.textures.as_ref().map(|p| p.display().to_string()),
        world,
        poses,
    };
    let truth_path = Truth::path_for(out);
    let json = serde_json::to_vec(&truth).map_err(|e| SimError::Truth {
        path: truth_path.display().to_string(),
        message: e.to_string(),
    })?;
    crate::fsio::write(&truth_path, &json).map_err(|e| SimError::Io {
        what: "writing truth file",
        path: truth_path.display().to_string(),
        source: e,
    })?;
    Ok((truth_path, truth.seconds))
}

/// Renders and JPEG-encodes the pending frames (several frames at once, each row-parallel
/// inside) and returns every message in time order as (t_ns, topic, payload).
fn flush(
    pending: &mut Vec<(i64, Pending)>,
    renderer: &Renderer,
    world: &World,
    textures: &TextureSet,
    params: &SimParams,
    info: &CameraInfo,
) -> Result<Batch, SimError> {
    let topics = &params.robot.topics;
    let drained: Vec<(i64, Pending)> = std::mem::take(pending);
    let out: Vec<Result<Batch, SimError>> = drained
        .into_par_iter()
        .with_max_len(1)
        .map(|(t_ns, p)| match p {
            Pending::Ready(topic, payload) => Ok(vec![(t_ns, topic, payload)]),
            Pending::Frame {
                pose,
                exposure,
                seed,
            } => {
                let img = renderer.render_frame(world, textures, &pose, exposure, seed);
                let jpeg = encode_jpeg(&img, params.jpeg_quality)
                    .map_err(|e| SimError::Render(e.to_string()))?;
                let mut ci = info.clone();
                ci.header = header(t_ns, CAMERA_FRAME);
                let msg = CompressedImage {
                    header: header(t_ns, CAMERA_FRAME),
                    format: "jpeg".into(),
                    data: &jpeg,
                };
                Ok(vec![
                    (t_ns, topics.camera_info.clone(), ci.encode()),
                    (t_ns, topics.image.clone(), msg.encode()),
                ])
            }
        })
        .collect();
    let mut batch = Vec::with_capacity(out.len() + 32);
    for r in out {
        batch.extend(r?);
    }
    Ok(batch)
}
