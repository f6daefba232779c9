//! Argument parsing (clap derive) and one function per subcommand.

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use std::io::Write;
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
    // `writeln!`, not `println!`: a closed pipe (`| head`) is an error main handles, not a
    // panic.
    let mut stdout = std::io::stdout().lock();
    if json {
        writeln!(stdout, "{}", serde_json::to_string_pretty(&report)?)?;
    } else {
        write!(stdout, "{}", inspect::render_text(&report))?;
    }
    stdout.flush()?;
    if let Some(e) = &report.error {
        anyhow::bail!("{log}: {e}");
    }
    let bad: Vec<String> = report
        .roles
        .iter()
        .filter(|r| r.required && !r.ok)
        .map(|r| format!("{}: {}", r.role.name(), r.detail))
        .collect();
    if bad.is_empty() {
        return Ok(ExitCode::SUCCESS);
    }
    eprintln!(
        "terramem: {log} cannot be used as a drive:\n  {}",
        bad.join("\n  ")
    );
    Ok(ExitCode::from(3))
}
