//! Argument parsing (clap derive) and one function per subcommand.

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use terramem::pipeline::replay::replay;
use terramem::sim::drive::simulate;

mod chips;
mod curve;
mod demo;
mod eval;
mod inspect;
mod labels;
mod merge;
mod node;
mod paper;
mod replay;
mod robot;
mod run;
mod show;
mod simulate;

fn parse_seconds(s: &str) -> Result<f64, String> {
    let t = s.trim();
    let t = t.strip_suffix('s').unwrap_or(t);
    match t.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
        _ => Err(format!(
            "`{s}` is not a positive duration in seconds, e.g. 5s"
        )),
    }
}

fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let (w, h) = s
        .split_once(['x', 'X'])
        .ok_or_else(|| format!("`{s}` is not WIDTHxHEIGHT, e.g. 640x480"))?;
    let w: u32 = w
        .trim()
        .parse()
        .map_err(|_| format!("bad width in `{s}`"))?;
    let h: u32 = h
        .trim()
        .parse()
        .map_err(|_| format!("bad height in `{s}`"))?;
    Ok((w, h))
}

/// A flag set by Ctrl-C: long work checks it and stops after saving what it has.
pub(crate) fn stop_flag() -> Arc<AtomicBool> {
    static FLAG: std::sync::OnceLock<Arc<AtomicBool>> = std::sync::OnceLock::new();
    FLAG.get_or_init(|| {
        let flag = Arc::new(AtomicBool::new(false));
        let f = flag.clone();
        // a second signal aborts, but not in the first 10 s: `ros2 launch` sends SIGINT, then
        // SIGTERM 5 s later, and the last checkpoint must not be cut short by the second
        let first: std::sync::OnceLock<std::time::Instant> = std::sync::OnceLock::new();
        let _ = ctrlc::set_handler(move || {
            if f.swap(true, Ordering::SeqCst) {
                if first.get().is_some_and(|t| t.elapsed().as_secs() >= 10) {
                    std::process::exit(130);
                }
                eprintln!("terramem: still saving (a signal 10 s after the first aborts)");
                return;
            }
            let _ = first.set(std::time::Instant::now());
            eprintln!("\nterramem: stopping after saving (Ctrl-C again after 10 s to abort)");
        });
        flag
    })
    .clone()
}

fn progress_bar(len: u64, what: &str) -> ProgressBar {
    let pb = ProgressBar::new(len);
    pb.set_style(
        ProgressStyle::with_template(
            "{prefix:>10} [{bar:30}] {percent:>3}% {msg} ({elapsed}, eta {eta})",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    pb.set_prefix(what.to_string());
    pb
}

/// Opens `log` for labelling, with the labelling range `max_range_m`.
fn drive_for_labels(
    log: &str,
    robot: Option<PathBuf>,
    max_range_m: f64,
) -> Result<(terramem::log::Drive, terramem::labels::LabelParams)> {
    let drive = terramem::log::Drive::open(
        log,
        &terramem::log::DriveOptions {
            robot,
            ..Default::default()
        },
    )
    .with_context(|| format!("opening {log}"))?;
    let params = terramem::labels::LabelParams {
        max_range_m,
        ..terramem::labels::LabelParams::default()
    };
    Ok((drive, params))
}

/// Where the camera's mounting came from, for people.
pub(crate) fn camera_source_text(c: &terramem::labels::CameraSource) -> String {
    use terramem::labels::CameraSource;
    match c {
        CameraSource::Tf(chain) => format!("the log's tf tree: {}", chain.join(" → ")),
        CameraSource::RobotFile => {
            "the robot file's [camera] (no tf chain to the camera's frame)".into()
        }
        CameraSource::None => "none: no camera_info, or no tf chain and no [camera]".into(),
    }
}

#[derive(Parser, Debug)]
#[command(
    name = "terramem",
    version,
    about = "Predict how the terrain ahead will treat a ground robot, learned from its own wheels and IMU"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum OnOff {
    On,
    Off,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Label chips with what the wheels felt when they crossed that ground (JSON Lines).
    Labels(labels::LabelsArgs),
    /// Write the labelled chips of drives as a table (CSV): where each was seen, its
    /// labels, the simulator's truth when the drive has it, and its appearance features.
    Chips(chips::ChipsArgs),
    /// Build (or extend) an exemplar bank from logged drives.
    Replay(replay::ReplayArgs),
    /// Merge partial banks (from `replay --partial`) and banks saved by `run` into one bank,
    /// or into one partial bank: a fleet's reduce step.
    Merge(merge::MergeArgs),
    /// Predict every chip of held-out drives with a bank and score it (contract section 5).
    Eval(eval::EvalArgs),
    /// On a fresh machine: simulate a training and a test drive (if logs/ lacks them), build a
    /// bank from the first, run the learning agent on the second, score the bank on it, draw a
    /// few frames and the bank, and say where the results are.
    Demo(demo::DemoArgs),
    /// Reproduce the paper's protocol on simulated drives: train on 5 drives, test on 5
    /// companion drives, for each cluster count and learner.
    Paper(paper::PaperArgs),
    /// Learning curve: the online agent drives TRAIN from an empty bank; every --every
    /// seconds its bank is scored on TEST, next to the offline replay bank of TRAIN.
    Curve(curve::CurveArgs),
    /// Record a simulated drive (MCAP, as `ros2 bag record` writes it) and its truth file.
    Simulate(simulate::SimulateArgs),
    /// Learn while driving: predict every frame of a drive (file, rosbag2 folder, `-` for
    /// stdin, or a file still being written with --follow) and learn from what the wheels
    /// feel, checkpointing the bank as it goes.
    Run(run::RunArgs),
    /// Pictures: panels of chosen frames of a drive (frame, exemplar reconstruction, predicted
    /// VTI maps, measured labels, simulator truth), or without --log the bank's contact sheet
    /// and plots.
    Show(show::ShowArgs),
    /// Draft a robot file from a log: the topics, the wheel joints and their sides, the base
    /// frame and the camera's tf chain; the mass, wheel radius and spacing from a URDF on
    /// /robot_description, else marked FILL IN.
    Robot(robot::RobotArgs),
    /// Show each topic of a log and whether the log satisfies every role of the contract.
    Inspect(inspect::InspectArgs),
    /// A ROS 2 node: predict and learn from the robot's live topics, and publish a costmap
    /// for Nav2 (`~/costmap`), a grid per VTI, overlays, predictions and /diagnostics.
    /// ROS arguments follow `--ros-args` (-r from:=to, -p name:=value, -r __node:=name).
    Node(node::NodeArgs),
    /// Publish a log's topics live, at its pace, as `ros2 bag play` does (no ROS needed).
    Play(node::PlayArgs),
}

pub fn run() -> Result<ExitCode> {
    let mut argv: Vec<String> = std::env::args().collect();
    let ros = node::split_ros_args(&mut argv);
    let cli = Cli::parse_from(argv);
    if !ros.is_empty() && !matches!(cli.command, Command::Node(_) | Command::Play(_)) {
        anyhow::bail!("--ros-args is for `terramem node` and `terramem play`");
    }
    match cli.command {
        Command::Node(args) => node::node(args, &ros),
        Command::Play(args) => node::play(args, &ros),
        Command::Labels(args) => labels::run(args),
        Command::Chips(args) => chips::run(args),
        Command::Replay(args) => replay::run(args),
        Command::Merge(args) => merge::run(args),
        Command::Eval(args) => eval::run(args),
        Command::Demo(args) => demo::run(args),
        Command::Paper(args) => paper::run(args),
        Command::Curve(args) => curve::run(args),
        Command::Simulate(args) => simulate::run(args),
        Command::Run(args) => run::run(args),
        Command::Show(args) => show::run(args),
        Command::Robot(args) => robot::run(args),
        Command::Inspect(args) => inspect::run(args),
    }
}
