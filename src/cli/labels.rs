//! `terramem labels`: what the wheels measured on each chip, as JSON Lines.

use crate::cli::{camera_source_text, drive_for_labels, stop_flag};
use anyhow::{Context, Result};
use indicatif::ProgressBar;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::Ordering;

#[derive(clap::Args, Debug)]
pub(super) struct LabelsArgs {
    /// An MCAP file, a rosbag2 folder, or `-` for stdin.
    log: String,
    #[arg(long)]
    robot: Option<PathBuf>,
    /// Output JSON Lines file, one line per labelled chip.
    #[arg(long)]
    out: PathBuf,
    /// Chips whose ground lies farther than this are not labelled (m).
    #[arg(long, default_value_t = terramem::labels::DEFAULT_MAX_RANGE_M)]
    max_range: f64,
}

/// `terramem labels`.
pub(super) fn run(args: LabelsArgs) -> Result<ExitCode> {
    let LabelsArgs {
        log,
        robot,
        out,
        max_range,
    } = args;
    cmd_labels(&log, robot, &out, max_range)
}

fn cmd_labels(
    log: &str,
    robot: Option<PathBuf>,
    out: &std::path::Path,
    max_range: f64,
) -> Result<ExitCode> {
    use std::io::Write;
    use terramem::pipeline::labels::label_drive;
    let (mut drive, params) = drive_for_labels(log, robot, max_range)?;
    let mut w = terramem::fsio::AtomicFile::create(out)
        .with_context(|| format!("creating {}", out.display()))?;
    let (mut n, mut n_res, mut n_rough, mut n_fric) = (0u64, 0u64, 0u64, 0u64);
    let mut n_fric_min = 0u64;
    let mut delays = Vec::new();
    let mut write_err = None;
    let stop = stop_flag();
    let spinner = ProgressBar::new_spinner();
    spinner.set_message("labelling");
    let summary = label_drive(&mut drive, params, &stop, |r| {
        let Some(label) = r.label else { return };
        n += 1;
        n_res += u64::from(label.vti.resistance.is_some());
        n_rough += u64::from(label.vti.roughness.is_some());
        n_fric += u64::from(label.vti.friction.is_some());
        n_fric_min += u64::from(label.friction_min.is_some());
        delays.push(label.delay_s);
        if n % 5000 == 0 {
            spinner.set_message(format!("{n} chips labelled"));
        }
        let line = serde_json::json!({
            "stamp_ns": r.seen.stamp_ns, "frame": r.seen.frame,
            "x": r.seen.chip.x, "y": r.seen.chip.y, "w": r.seen.chip.w, "h": r.seen.chip.h,
            "centre": r.seen.centre, "range_m": r.seen.range_m, "side": label.side,
            "resistance": label.vti.resistance.map(|s| s.mean),
            "roughness": label.vti.roughness.map(|s| s.mean),
            "friction": label.vti.friction.map(|s| s.mean),
            "friction_min": label.friction_min.map(|s| s.mean),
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
        return Err(e).with_context(|| format!("writing {}", out.display()));
    }
    w.commit()
        .with_context(|| format!("moving into place {}", out.display()))?;
    let stats = summary.stats;
    let share = |k: u64| 100.0 * k as f64 / stats.chips_resolved.max(1) as f64;
    eprintln!("camera mounting: {}", camera_source_text(&summary.camera));
    eprintln!(
        "frames: {} ({} before the camera model, {} without a pose)\nchips: {} in range of {} seen\nlabelled: {} chips ({:.1} %): resistance {:.1} %, roughness {:.1} %, friction {:.1} % (a lower bound where the wheels did not slip: {:.1} %)",
        stats.frames, stats.frames_without_camera, stats.frames_without_pose,
        stats.chips_resolved, stats.chips_seen, n, share(n), share(n_res), share(n_rough), share(n_fric),
        share(n_fric_min)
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
    for note in &summary.notes {
        eprintln!("note: {log}: {note}");
    }
    if let Some(why) = &summary.no_labels {
        eprintln!("warning: {log}: {why}");
    }
    Ok(
        if drive.problems() > 0 || stop.load(Ordering::Relaxed) || summary.no_labels.is_some() {
            ExitCode::from(3)
        } else {
            ExitCode::SUCCESS
        },
    )
}
