//! Argument parsing (clap derive) and one function per subcommand.

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use terramem::log::inspect;
use terramem::sim::drive::{simulate, SimParams};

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
fn stop_flag() -> Arc<AtomicBool> {
    static FLAG: std::sync::OnceLock<Arc<AtomicBool>> = std::sync::OnceLock::new();
    FLAG.get_or_init(|| {
        let flag = Arc::new(AtomicBool::new(false));
        let f = flag.clone();
        let _ = ctrlc::set_handler(move || {
            if f.swap(true, Ordering::SeqCst) {
                std::process::exit(130);
            }
            eprintln!("\nterramem: stopping after saving (Ctrl-C again to abort)");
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

fn cmd_simulate(params: &SimParams, out: &std::path::Path) -> Result<ExitCode> {
    let stop = stop_flag();
    let pb = progress_bar(1000, "simulate");
    let started = std::time::Instant::now();
    let outcome = simulate(params, out, &stop, &mut |f| {
        pb.set_position((f * 1000.0) as u64)
    })
    .with_context(|| format!("simulating {}", out.display()))?;
    pb.finish_and_clear();
    let wall = started.elapsed().as_secs_f64();
    eprintln!(
        "simulated {:.1} s of driving in {:.1} s ({:.1}x real time): {} frames, {} messages\n  log:   {}\n  truth: {}",
        outcome.seconds,
        wall,
        outcome.seconds / wall.max(1e-9),
        outcome.frames,
        outcome.messages,
        outcome.log.display(),
        outcome.truth.display()
    );
    Ok(if outcome.interrupted {
        ExitCode::from(3)
    } else {
        ExitCode::SUCCESS
    })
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

#[derive(Subcommand, Debug)]
enum Command {
    /// Label chips with what the wheels felt when they crossed that ground (JSON Lines).
    Labels {
        /// An MCAP file, a rosbag2 folder, or `-` for stdin.
        log: String,
        #[arg(long)]
        robot: Option<PathBuf>,
        /// Output JSON Lines file, one line per labelled chip.
        #[arg(long)]
        out: PathBuf,
        /// Chips whose ground lies farther than this are not labelled (m).
        #[arg(long, default_value_t = 12.0)]
        max_range: f64,
    },
    /// Record a simulated drive (MCAP, as `ros2 bag record` writes it) and its truth file.
    Simulate {
        /// Output MCAP file; the truth goes beside it as NAME.truth.json.
        #[arg(long)]
        out: PathBuf,
        /// Length of the drive in seconds.
        #[arg(long, default_value_t = 60.0)]
        seconds: f64,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Real terrain photos in DIR/<kind>/*.png (default: procedural textures).
        #[arg(long)]
        textures: Option<PathBuf>,
        /// Image size, WIDTHxHEIGHT.
        #[arg(long, default_value = "640x480", value_parser = parse_size)]
        size: (u32, u32),
    },
    /// Show each topic of a log and whether the log satisfies every role of the contract.
    Inspect {
        /// An MCAP file, a rosbag2 folder, or `-` for stdin.
        log: String,
        /// The robot file (TOML); default: the log's robot.toml attachment.
        #[arg(long)]
        robot: Option<PathBuf>,
        /// Print JSON instead of text.
        #[arg(long)]
        json: bool,
    },
}

pub fn run() -> Result<ExitCode> {
    let cli = Cli::parse();
    match cli.command {
        Command::Inspect { log, robot, json } => cmd_inspect(&log, robot, json),
        Command::Labels {
            log,
            robot,
            out,
            max_range,
        } => cmd_labels(&log, robot, &out, max_range),
        Command::Simulate {
            out,
            seconds,
            seed,
            textures,
            size,
        } => {
            let params = SimParams {
                seconds,
                seed,
                textures,
                width: size.0,
                height: size.1,
                ..SimParams::default()
            };
            cmd_simulate(&params, &out)
        }
    }
}

fn cmd_inspect(log: &str, robot: Option<PathBuf>, json: bool) -> Result<ExitCode> {
    let report =
        inspect::inspect(log, robot.as_deref()).with_context(|| format!("inspecting {log}"))?;
    if json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", inspect::render_text(&report));
    }
    if let Some(e) = &report.error {
        anyhow::bail!("{log}: {e}");
    }
    let bad = report.roles.iter().any(|r| r.required && !r.ok);
    Ok(if bad {
        ExitCode::from(3)
    } else {
        ExitCode::SUCCESS
    })
}

fn cmd_labels(
    log: &str,
    robot: Option<PathBuf>,
    out: &std::path::Path,
    max_range: f64,
) -> Result<ExitCode> {
    use std::io::Write;
    use terramem::labels::{label_drive, LabelParams};
    let mut drive = terramem::log::Drive::open(
        log,
        &terramem::log::DriveOptions {
            robot,
            ..Default::default()
        },
    )
    .with_context(|| format!("opening {log}"))?;
    let params = LabelParams {
        max_range_m: max_range,
        ..LabelParams::default()
    };
    let tmp = out.with_extension("jsonl.part");
    let file =
        std::fs::File::create(&tmp).with_context(|| format!("creating {}", tmp.display()))?;
    let mut w = std::io::BufWriter::new(file);
    let (mut n, mut n_res, mut n_rough, mut n_fric) = (0u64, 0u64, 0u64, 0u64);
    let mut delays = Vec::new();
    let mut write_err = None;
    let stop = stop_flag();
    let spinner = ProgressBar::new_spinner();
    spinner.set_message("labelling");
    let stats = label_drive(&mut drive, params, &stop, |r| {
        let Some(label) = r.label else { return };
        n += 1;
        n_res += u64::from(label.resistance.is_some());
        n_rough += u64::from(label.roughness.is_some());
        n_fric += u64::from(label.friction.is_some());
        delays.push(label.delay_s);
        if n % 5000 == 0 {
            spinner.set_message(format!("{n} chips labelled"));
        }
        let line = serde_json::json!({
            "stamp_ns": r.seen.stamp_ns, "frame": r.seen.frame,
            "x": r.seen.chip.x, "y": r.seen.chip.y, "w": r.seen.chip.w, "h": r.seen.chip.h,
            "centre": r.seen.centre, "range_m": r.seen.range_m, "side": label.side,
            "resistance": label.resistance.map(|s| s.mean),
            "roughness": label.roughness.map(|s| s.mean),
            "friction": label.friction.map(|s| s.mean),
            "samples": label.contacts, "delay_s": label.delay_s,
        });
        if write_err.is_none() {
            if let Err(e) = writeln!(w, "{line}") {
                write_err = Some(e);
            }
        }
    })
    .with_context(|| format!("labelling {log}"))?;
    spinner.finish_and_clear();
    if let Some(e) = write_err {
        return Err(e).with_context(|| format!("writing {}", tmp.display()));
    }
    let file = w.into_inner().map_err(|e| e.into_error())?;
    file.sync_all()?;
    std::fs::rename(&tmp, out).with_context(|| format!("moving into place {}", out.display()))?;
    let share = |k: u64| 100.0 * k as f64 / stats.chips_resolved.max(1) as f64;
    eprintln!(
        "frames: {} ({} before the camera model, {} without a pose)\nchips: {} in range of {} seen\nlabelled: {} chips ({:.1} %): resistance {:.1} %, roughness {:.1} %, friction {:.1} %",
        stats.frames, stats.frames_without_camera, stats.frames_without_pose,
        stats.chips_resolved, stats.chips_seen, n, share(n), share(n_res), share(n_rough), share(n_fric)
    );
    let q = |p| terramem::eval::quantile(&delays, p).unwrap_or(f64::NAN);
    eprintln!(
        "sight-to-contact delay (s): min {:.2}, p10 {:.2}, median {:.2}, p90 {:.2}, max {:.2}",
        q(0.0),
        q(0.1),
        q(0.5),
        q(0.9),
        q(1.0)
    );
    if drive.problems() > 0 {
        eprintln!(
            "skipped {} bad messages (see `terramem inspect {log}`)",
            drive.problems()
        );
    }
    eprintln!("wrote {}", out.display());
    Ok(if drive.problems() > 0 || stop.load(Ordering::Relaxed) {
        ExitCode::from(3)
    } else {
        ExitCode::SUCCESS
    })
}
