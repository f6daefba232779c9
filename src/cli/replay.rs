//! `terramem replay`: builds or extends a bank from logged drives.

use crate::cli::stop_flag;
use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::PathBuf;
use std::process::ExitCode;
use terramem::bank::save_bank;
use terramem::pipeline::replay::{replay, ReplayParams};
use terramem::predict::Learner;

#[derive(clap::Args, Debug)]
pub(super) struct ReplayArgs {
    /// MCAP files or rosbag2 folders.
    #[arg(required = true)]
    logs: Vec<String>,
    /// The bank folder, e.g. exemplars/NAME.
    #[arg(long, required_unless_present = "partial", conflicts_with = "partial")]
    bank: Option<PathBuf>,
    /// Write a partial bank (the labelled chips' sample, for `terramem merge`) instead of a
    /// bank: a fleet's map step, e.g. OUT.tmpart.
    #[arg(long)]
    partial: Option<PathBuf>,
    #[arg(long)]
    robot: Option<PathBuf>,
    /// Number of fuzzy c-means clusters (exemplars; the paper used 40).
    #[arg(long, default_value_t = terramem::pipeline::replay::DEFAULT_CLUSTERS)]
    clusters: usize,
    #[arg(long, value_enum, default_value_t = Learner::Fcm)]
    learner: Learner,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Use every n-th camera frame (the paper used every fifth).
    #[arg(long, default_value_t = 5)]
    every: u64,
    /// At most this many labelled chips are sampled for the fit.
    #[arg(long, default_value_t = 40_000)]
    max_chips: usize,
    /// Chip features by name or preset (`paper`: the paper's five; default: `default`,
    /// brightness-invariant colour and multi-scale texture).
    #[arg(long, value_delimiter = ',')]
    features: Option<Vec<String>>,
    /// A chip farther from its exemplar than this percentile of that exemplar's training
    /// chips' distances is unknown.
    #[arg(long, default_value_t = 95.0)]
    unknown_percentile: f64,
    /// Choose the features by forward selection, scored on the held-out end of each
    /// drive, among these candidates (`--features` gives them; the built-in candidate
    /// list when `--features` is not given).
    #[arg(long)]
    select_features: bool,
    /// Share of each drive's time, at its end, held out to calibrate the confidence and
    /// to score a feature selection.
    #[arg(long, default_value_t = 0.2)]
    holdout: f64,
    /// What calibrates the confidence: the held-out end of each drive, or each drive held
    /// out whole in turn (leave one drive out).
    #[arg(long, value_enum, default_value = "tail")]
    calibrate_on: terramem::pipeline::replay::CalibrateOn,
    /// Exemplars each prediction blends (1: the nearest).
    #[arg(long, default_value_t = 1)]
    blend: usize,
    /// Chips whose ground lies farther than this are neither labelled nor predicted (m;
    /// default 6).
    #[arg(long)]
    max_range: Option<f64>,
}

/// `terramem replay`.
pub(super) fn run(args: ReplayArgs) -> Result<ExitCode> {
    let ReplayArgs {
        logs,
        bank,
        partial,
        robot,
        clusters,
        learner,
        seed,
        every,
        max_chips,
        features,
        unknown_percentile,
        select_features,
        holdout,
        calibrate_on,
        blend,
        max_range,
    } = args;
    if !(0.0..1.0).contains(&holdout) {
        anyhow::bail!("--holdout must be in [0, 1), got {holdout}");
    }
    let mut params = ReplayParams {
        unknown_percentile,
        clusters,
        learner,
        seed,
        every,
        max_chips,
        robot,
        holdout,
        calibrate_on,
        blend,
        ..ReplayParams::default()
    };
    if let Some(r) = max_range {
        params.labels.max_range_m = r;
    }
    let names = match (features, select_features) {
        (Some(n), _) => Some(n),
        (None, true) => Some(
            terramem::pipeline::replay::select::CANDIDATES
                .iter()
                .map(|s| s.to_string())
                .collect(),
        ),
        (None, false) => None,
    };
    if let Some(names) = names {
        params.features = terramem::features::FeatureParams::default()
            .feature_names(&names)
            .check()
            .context("--features")?;
    }
    if select_features {
        if partial.is_some() {
            anyhow::bail!(
                "--select-features needs every drive's chips together: choose the features on one machine (`terramem replay LOGS --bank DIR --select-features`), then map with the `--features` it prints"
            );
        }
        params.select = Some(terramem::pipeline::replay::select::SelectParams::default());
    }
    match (partial, bank) {
        (Some(out), _) => cmd_replay_partial(&logs, &out, &params),
        (None, Some(bank)) => cmd_replay(&logs, &bank, &params),
        (None, None) => anyhow::bail!("give --bank DIR or --partial OUT"),
    }
}

/// The spinner a replay shows while it walks its drives.
fn replay_spinner() -> ProgressBar {
    let pb = ProgressBar::new_spinner();
    pb.set_style(
        ProgressStyle::with_template("{spinner} replay {msg} ({elapsed})")
            .unwrap_or_else(|_| ProgressStyle::default_spinner()),
    );
    pb
}

/// Drive `i` of `logs` at `seconds` of its log, on the spinner.
fn show_drive(pb: &ProgressBar, logs: &[String], i: usize, seconds: f64) {
    pb.set_message(format!(
        "{} [{}/{}]: {seconds:.0} s of log",
        logs[i],
        i + 1,
        logs.len()
    ));
    pb.tick();
}

/// `terramem replay --partial`: a fleet's map step.
fn cmd_replay_partial(
    logs: &[String],
    out: &std::path::Path,
    params: &ReplayParams,
) -> Result<ExitCode> {
    let stop = stop_flag();
    let started = std::time::Instant::now();
    let pb = replay_spinner();
    let (partial, report) =
        terramem::pipeline::replay::replay_partial(logs, params, &stop, &mut |i, s| {
            show_drive(&pb, logs, i, s)
        })
        .with_context(|| format!("writing the partial bank {}", out.display()))?;
    pb.finish_and_clear();
    let Some(partial) = partial else {
        eprintln!("stopped: {} was not written", out.display());
        return Ok(ExitCode::from(130));
    };
    terramem::bank::partial::write_partial(&partial, out)
        .with_context(|| format!("saving the partial bank {}", out.display()))?;
    let mut code = ExitCode::SUCCESS;
    for (log, st) in &report.logs {
        if let Some(w) = &st.no_labels {
            eprintln!("warning: {log}: {w}");
            code = ExitCode::from(3);
        }
    }
    let log_s: f64 = report.logs.iter().map(|(_, s)| s.log_seconds).sum();
    let wall = started.elapsed().as_secs_f64();
    eprintln!(
        "wrote partial bank {}: {} labelled chips, {} kept\nreplayed {:.1} s of log in {:.1} s ({:.1}x real time)",
        out.display(),
        partial.header.chips_seen,
        partial.rows().len(),
        log_s,
        wall,
        log_s / wall.max(1e-9)
    );
    Ok(code)
}

pub(crate) fn cmd_replay(
    logs: &[String],
    bank_dir: &std::path::Path,
    params: &ReplayParams,
) -> Result<ExitCode> {
    let stop = stop_flag();
    let started = std::time::Instant::now();
    let pb = replay_spinner();
    let (bank, report) = replay(logs, bank_dir, params, &stop, &mut |i, s| {
        show_drive(&pb, logs, i, s)
    })
    .with_context(|| format!("building the bank {}", bank_dir.display()))?;
    pb.finish_and_clear();
    let diagnoses: Vec<String> = report
        .logs
        .iter()
        .filter_map(|(log, st)| st.no_labels.as_ref().map(|w| format!("{log}: {w}")))
        .collect();
    for d in &diagnoses {
        eprintln!("warning: {d}");
    }
    let Some(bank) = bank else {
        if report.interrupted {
            eprintln!(
                "stopped: the bank {} was left as it was",
                bank_dir.display()
            );
        } else {
            eprintln!(
                "no chip got a label, so no bank was built; {} was left as it was",
                bank_dir.display()
            );
        }
        return Ok(ExitCode::from(3));
    };
    save_bank(&bank, bank_dir)
        .with_context(|| format!("saving the bank {}", bank_dir.display()))?;
    if let Some(sel) = &report.selection {
        eprintln!("features chosen (held-out error after each step, res / rough / fric):");
        let pct = |x: Option<f64>| x.map_or("–".into(), |v| format!("{:.1} %", 100.0 * v));
        for s in &sel.steps {
            eprintln!(
                "  {:<16} weight {:<4} {} / {} / {}",
                s.feature,
                s.weight,
                pct(s.held_out[0]),
                pct(s.held_out[1]),
                pct(s.held_out[2])
            );
        }
        eprintln!("  --features {}", sel.names.join(","));
    }
    let wall = started.elapsed().as_secs_f64();
    let log_s: f64 = report.logs.iter().map(|(_, s)| s.log_seconds).sum();
    let code = if diagnoses.is_empty() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(3)
    };
    eprintln!(
        "{} bank {}: {} exemplars from {} labelled chips (sample of {}; {} FCM iterations)\nreplayed {:.1} s of log in {:.1} s ({:.1}x real time)",
        if report.extended { "extended" } else { "built" },
        bank_dir.display(),
        report.exemplars,
        report.chips_used,
        report.chips_labelled,
        report.fcm_iterations,
        log_s,
        wall,
        log_s / wall.max(1e-9)
    );
    Ok(code)
}
