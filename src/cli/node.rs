//! `terramem node` and `terramem play`: the agent on live ROS 2 topics, and a log played onto
//! them.

use crate::cli::{stop_flag, OnOff};
use anyhow::{Context, Result};
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args, Debug)]
pub(super) struct NodeArgs {
    /// The robot file (topics, wheels, camera), or a log whose `robot.toml` attachment to use;
    /// default: `robot.toml` in the bank folder, else the contract's example robot (its
    /// default topics), with a warning.
    #[arg(long)]
    robot: Option<PathBuf>,
    /// The bank folder to start from; started cold (empty) when it does not exist.
    #[arg(long)]
    bank: PathBuf,
    /// `off` freezes the bank: prediction only (the `learn` parameter).
    #[arg(long, value_enum, default_value_t = OnOff::On)]
    learn: OnOff,
    /// Where the learnt bank goes (default: --bank, updated in place atomically).
    #[arg(long)]
    out_bank: Option<PathBuf>,
    #[arg(long, default_value_t = 200)]
    max_exemplars: usize,
    /// Checkpoint the bank every this many seconds of ROS time.
    #[arg(long, default_value_t = 30.0)]
    checkpoint_every: f64,
    /// Publish the overlays of every Nth predicted frame (the `overlay_every` parameter).
    #[arg(long, default_value_t = terramem::agent::output::DEFAULT_OVERLAY_EVERY, value_parser = clap::value_parser!(u64).range(1..))]
    overlay_every: u64,
    /// Also write every frame's predictions here (JSON Lines, contract section 4), moved into
    /// place when the node stops.
    #[arg(long)]
    predictions: Option<PathBuf>,
    /// Print what the node did as JSON on stdout when it stops.
    #[arg(long)]
    json: bool,
}

#[derive(clap::Args, Debug)]
pub(super) struct PlayArgs {
    /// An MCAP file or a rosbag2 folder.
    log: String,
    /// Speed against the log's own (1: real time).
    #[arg(long, default_value_t = 1.0)]
    rate: f64,
    /// Publish /clock with the log time (for nodes with use_sim_time).
    #[arg(long)]
    clock: bool,
    /// Play again from the start at the end (the clock jumps back).
    #[arg(long = "loop")]
    looping: bool,
    /// Seconds to wait after advertising the topics, for subscribers to discover them.
    #[arg(long, default_value_t = 1.0)]
    delay: f64,
    /// Play only these topics (comma-separated; default: all).
    #[arg(long, value_delimiter = ',')]
    topics: Vec<String>,
    /// Never play these topics (comma-separated).
    #[arg(long, value_delimiter = ',')]
    exclude_topics: Vec<String>,
}

/// Splits `--ros-args …` (to the end, or to a `--`) off the command line, as rcl does.
pub(super) fn split_ros_args(argv: &mut Vec<String>) -> Vec<String> {
    let Some(start) = argv.iter().position(|a| a == "--ros-args") else {
        return Vec::new();
    };
    let end = argv[start..]
        .iter()
        .position(|a| a == "--")
        .map_or(argv.len(), |i| start + i + 1);
    argv.drain(start..end).collect()
}

/// A robot file, or the `robot.toml` attachment of a log.
fn robot_from(path: &std::path::Path) -> Result<terramem::robot::Robot> {
    let is_log = path.is_dir() || path.extension().is_some_and(|e| e == "mcap" || e == "db3");
    if is_log {
        let log = path.display().to_string();
        terramem::log::Drive::open(&log, &Default::default())
            .map(|d| d.robot().clone())
            .with_context(|| format!("taking the robot file from {log}"))
    } else {
        terramem::robot::Robot::from_file(path)
            .with_context(|| format!("reading the robot file {}", path.display()))
    }
}

fn ros_args(args: &[String]) -> Result<terramem::ros::args::RosArgs> {
    let domain = std::env::var("ROS_DOMAIN_ID").ok();
    terramem::ros::args::RosArgs::parse(args, domain.as_deref()).context("reading --ros-args")
}

/// `terramem node`.
pub(super) fn node(args: NodeArgs, ros: &[String]) -> Result<ExitCode> {
    let robot = match &args.robot {
        Some(p) => robot_from(p)?,
        None if args.bank.join("robot.toml").exists() => robot_from(&args.bank.join("robot.toml"))?,
        None => {
            eprintln!(
                "terramem: no --robot and no {}: using the contract's example robot (its default topics and vehicle); pass --robot FILE for yours",
                args.bank.join("robot.toml").display()
            );
            terramem::robot::Robot::builtin()
        }
    };
    let defaults = terramem::agent::AgentParams::default();
    let params = terramem::ros::node::NodeParams {
        robot,
        bank: args.bank,
        out_bank: args.out_bank,
        checkpoint_every_s: args.checkpoint_every,
        predictions: args.predictions,
        ros: ros_args(ros)?,
        agent: terramem::agent::AgentParams {
            learn: args.learn == OnOff::On,
            max_exemplars: args.max_exemplars,
            ..defaults
        },
        outputs: terramem::agent::output::OutputParams {
            overlay_every: args.overlay_every,
            ..Default::default()
        },
    };
    let stop = stop_flag();
    let summary = terramem::ros::node::run_node(&params, stop, &mut |name| {
        eprintln!(
            "terramem: node {name} up on ROS_DOMAIN_ID {} (Ctrl-C to stop)",
            params.ros.domain_id
        );
    })
    .context("running the node")?;
    if args.json {
        writeln!(
            std::io::stdout().lock(),
            "{}",
            serde_json::to_string_pretty(&summary)?
        )?;
    }
    let ms = |x: Option<f64>| x.map_or("–".into(), |v| format!("{v:.1} ms"));
    eprintln!(
        "node {}: {} frames predicted, {} dropped; latency median {}, p99 {}; {} labels learned, {} exemplars, {} checkpoints, {} clock resets, {} bad messages skipped",
        summary.node,
        summary.frames,
        summary.frames_dropped,
        ms(summary.latency_median_ms),
        ms(summary.latency_p99_ms),
        summary.labels_learned,
        summary.exemplars,
        summary.checkpoints,
        summary.clock_resets,
        summary.problems
    );
    Ok(ExitCode::SUCCESS)
}

/// `terramem play`.
pub(super) fn play(args: PlayArgs, ros: &[String]) -> Result<ExitCode> {
    let params = terramem::ros::play::PlayParams {
        log: args.log.clone(),
        rate: args.rate,
        clock: args.clock,
        looping: args.looping,
        delay_s: args.delay,
        topics: args.topics,
        exclude: args.exclude_topics,
        ros: ros_args(ros)?,
    };
    let stop = stop_flag();
    let spinner = indicatif::ProgressBar::new_spinner();
    let summary = terramem::ros::play::play(&params, &stop, &mut |log_s| {
        spinner.set_message(format!("playing {}: {log_s:.0} s", args.log));
        spinner.tick();
    })
    .with_context(|| format!("playing {}", args.log))?;
    spinner.finish_and_clear();
    eprintln!(
        "played {} messages ({:.1} s of log, {} passes) in {:.1} s",
        summary.messages, summary.log_seconds, summary.passes, summary.wall_seconds
    );
    Ok(ExitCode::SUCCESS)
}
