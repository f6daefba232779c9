//! `terramem show`: panels of chosen frames, or the bank sheet and plots.

use crate::cli::{parse_seconds, progress_bar, stop_flag};
use anyhow::{Context, Result};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::Ordering;
use terramem::predict::Learner;
use terramem::study::{FrameChoice, ShowParams};
use terramem::viz::SheetSort;

#[derive(clap::Args, Debug)]
pub(super) struct ShowArgs {
    /// The bank folder, e.g. exemplars/NAME.
    #[arg(long)]
    bank: PathBuf,
    /// An MCAP file or rosbag2 folder; without it, pictures of the bank alone.
    #[arg(long)]
    log: Option<String>,
    /// Frame indices to show, e.g. 0,100,200 (default: 4 spread over the drive).
    #[arg(long, value_delimiter = ',', conflicts_with = "every")]
    frames: Option<Vec<u64>>,
    /// Show a frame every this long, e.g. 5s (seconds of log time).
    #[arg(long, value_parser = parse_seconds)]
    every: Option<f64>,
    /// Folder for the PNG files.
    #[arg(long)]
    out: PathBuf,
    #[arg(long)]
    robot: Option<PathBuf>,
    /// Also write the panels to this MCAP (sensor_msgs/msg/Image on /terramem/show/panel).
    #[arg(long)]
    mcap: Option<PathBuf>,
    /// The model to show (default: the one the bank was built with).
    #[arg(long, value_enum)]
    learner: Option<Learner>,
    /// Order of the exemplars on the bank sheet.
    #[arg(long, value_enum, default_value_t = SheetSort::Appearance)]
    sort: SheetSort,
}

/// `terramem show`.
pub(super) fn run(args: ShowArgs) -> Result<ExitCode> {
    let ShowArgs {
        bank,
        log,
        frames,
        every,
        out,
        robot,
        mcap,
        learner,
        sort,
    } = args;
    let choice = match (frames, every) {
        (Some(f), _) => FrameChoice::Indices(f),
        (None, Some(s)) => FrameChoice::Every(s),
        (None, None) => FrameChoice::default(),
    };
    let params = ShowParams {
        frames: choice,
        robot,
        learner,
        ..ShowParams::default()
    };
    cmd_show(&bank, log.as_deref(), &out, &params, mcap.as_deref(), sort)
}

/// `show`: the panels of chosen frames of `log`, or the bank's pictures without a log.
/// Returns the files written.
pub(crate) fn cmd_show(
    bank_dir: &std::path::Path,
    log: Option<&str>,
    out: &std::path::Path,
    params: &ShowParams,
    mcap: Option<&std::path::Path>,
    sort: SheetSort,
) -> Result<ExitCode> {
    use terramem::viz;
    let bank = terramem::bank::ExemplarBank::load(bank_dir)
        .with_context(|| format!("loading the bank {}", bank_dir.display()))?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let save = |name: &str, img: &image::RgbImage| -> Result<PathBuf> {
        let p = out.join(name);
        viz::save_png(&p, img).with_context(|| format!("writing {}", p.display()))?;
        Ok(p)
    };
    let Some(log) = log else {
        let sheet = save("bank_sheet.png", &viz::bank_sheet(&bank, sort))?;
        let dist = save(
            "vti_distribution.png",
            &viz::plot_vti_distribution(&bank).context("drawing the VTI distribution")?,
        )?;
        let cov = save(
            "coverage.png",
            &viz::plot_coverage(&bank).context("drawing the coverage")?,
        )?;
        if mcap.is_some() {
            eprintln!("--mcap needs --log: no MCAP written");
        }
        eprintln!(
            "bank {} ({} exemplars):\n  {}\n  {}\n  {}",
            bank_dir.display(),
            bank.exemplars().len(),
            sheet.display(),
            dist.display(),
            cov.display()
        );
        return Ok(ExitCode::SUCCESS);
    };
    let stop = stop_flag();
    let pb = progress_bar(1000, "show");
    let mut params = params.clone();
    let mut t0_ns = None;
    if log != "-" {
        // One quick pass (nothing decoded) for the length and to turn the choice into indices.
        let stamps = terramem::study::show::frame_stamps(log, params.robot.clone())
            .with_context(|| format!("reading {log}"))?;
        if let (Some(a), Some(b)) = (stamps.first(), stamps.last()) {
            pb.set_length(((b - a) as f64 * 1e-8) as u64 + 1);
            t0_ns = Some(*a);
        }
        params.frames =
            FrameChoice::Indices(terramem::study::choose_frames(&params.frames, &stamps));
    }
    let frames = terramem::study::show_drive(&bank, log, &params, &stop, &mut |s| {
        pb.set_position((s * 10.0) as u64)
    })
    .with_context(|| format!("showing {log}"))?;
    pb.finish_and_clear();
    if frames.is_empty() {
        anyhow::bail!("{log}: none of the chosen frames is in the drive");
    }
    for f in &frames {
        let p = save(&terramem::study::panel_file_name(f.index), &f.panel)?;
        eprintln!(
            "frame {:>6} at {:.1} s: {} chips, {} labelled{} -> {}",
            f.index,
            (f.stamp_ns - t0_ns.unwrap_or(0)) as f64 * 1e-9,
            f.chips,
            f.chips_labelled,
            if f.has_truth { ", with truth" } else { "" },
            p.display()
        );
    }
    if let Some(m) = mcap {
        terramem::study::write_panels_mcap(m, &frames)
            .with_context(|| format!("writing {}", m.display()))?;
        eprintln!(
            "{} panels on {} -> {}",
            frames.len(),
            terramem::study::PANEL_TOPIC,
            m.display()
        );
    }
    Ok(if stop.load(Ordering::Relaxed) {
        ExitCode::from(3)
    } else {
        ExitCode::SUCCESS
    })
}
