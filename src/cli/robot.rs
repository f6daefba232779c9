//! `terramem robot`: drafts a robot file from a log.

use anyhow::{Context, Result};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args, Debug)]
pub(super) struct RobotArgs {
    /// An MCAP file or a rosbag2 folder.
    log: String,
    /// Where to write the robot file (refused if it exists, unless --force).
    #[arg(long, default_value = "robot.toml")]
    out: PathBuf,
    /// Overwrite --out.
    #[arg(long)]
    force: bool,
}

/// `terramem robot`.
pub(super) fn run(args: RobotArgs) -> Result<ExitCode> {
    let RobotArgs { log, out, force } = args;
    cmd_robot(&log, &out, force)
}

/// `robot`: drafts a robot file from a log and writes it atomically.
fn cmd_robot(log: &str, out: &std::path::Path, force: bool) -> Result<ExitCode> {
    if out.exists() && !force {
        anyhow::bail!(
            "{} exists: pass --force to overwrite it, or --out another file",
            out.display()
        );
    }
    let draft = terramem::robot_draft::draft(log).with_context(|| format!("reading {log}"))?;
    for line in &draft.found {
        eprintln!("{line}");
    }
    if draft.fill_in.is_empty() {
        // a complete draft must load: anything else is a bug worth a clear error
        draft
            .robot()
            .with_context(|| format!("the robot file drafted from {log} does not load"))?;
    }
    terramem::fsio::write(out, draft.text.as_bytes())
        .with_context(|| format!("writing {}", out.display()))?;
    eprintln!("wrote {}", out.display());
    if draft.fill_in.is_empty() {
        eprintln!(
            "check its values, then: terramem inspect {log} --robot {}",
            out.display()
        );
    } else {
        eprintln!(
            "fill in before use (the file is refused until then):\n  {}",
            draft.fill_in.join("\n  ")
        );
    }
    Ok(ExitCode::SUCCESS)
}
