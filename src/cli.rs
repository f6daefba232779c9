//! Argument parsing (clap derive) and one function per subcommand.

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;
use terramem::log::inspect;

#[derive(Parser, Debug)]
#[command(name = "terramem", version, about = "Predict how the terrain ahead will treat a ground robot, learned from its own wheels and IMU")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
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
    }
}

fn cmd_inspect(log: &str, robot: Option<PathBuf>, json: bool) -> Result<ExitCode> {
    let report = inspect::inspect(log, robot.as_deref()).with_context(|| format!("inspecting {log}"))?;
    if json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", inspect::render_text(&report));
    }
    if let Some(e) = &report.error {
        anyhow::bail!("{log}: {e}");
    }
    let bad = report.roles.iter().any(|r| r.required && !r.ok);
    Ok(if bad { ExitCode::from(3) } else { ExitCode::SUCCESS })
}
