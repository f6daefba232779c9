//! `terramem run`: the online agent over a drive: predict every frame, learn, checkpoint.

use crate::cli::{stop_flag, OnOff};
use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args, Debug)]
pub(super) struct RunArgs {
    /// An MCAP file, a rosbag2 folder, or `-` for stdin.
    log: String,
    /// The bank folder to start from; started cold (empty) when it does not exist.
    #[arg(long)]
    bank: PathBuf,
    #[arg(long)]
    robot: Option<PathBuf>,
    /// Keep reading a log that is still being written.
    #[arg(long)]
    follow: bool,
    /// `off` freezes the bank: prediction only.
    #[arg(long, value_enum, default_value_t = OnOff::On)]
    learn: OnOff,
    /// `off`: exemplars whose tags this drive's labels contradict are not disputed (nor
    /// re-tagged at once, nor reported unknown); their tags follow the labels as any do.
    #[arg(long, value_enum, default_value_t = OnOff::On)]
    disputes: OnOff,
    /// Where refits run: `background` (a worker thread, the default on a robot: prediction
    /// goes on meanwhile) or `sync` (inside the step: the run's figures repeat exactly).
    #[arg(long, value_enum, default_value_t = RefitMode::Background)]
    refit: RefitMode,
    /// Where the learnt bank goes (default: --bank, updated in place atomically).
    #[arg(long)]
    out_bank: Option<PathBuf>,
    #[arg(long, default_value_t = 200)]
    max_exemplars: usize,
    /// Checkpoint the bank every this many seconds of log time.
    #[arg(long, default_value_t = 30.0)]
    checkpoint_every: f64,
    /// Seconds of wheel tracks and VTI samples kept for labelling chips: memory stays
    /// flat however long the drive; a chip gets no label from a crossing older than this.
    #[arg(long, default_value_t = 300.0)]
    label_history: f64,
    /// Every frame's predictions (JSON Lines, contract section 4).
    #[arg(long)]
    predictions: Option<PathBuf>,
    /// An MCAP for Foxglove: overlays (JPEG), ground grids, the costmap and predictions.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Draw the overlays of every Nth predicted frame only (1: every frame).
    #[arg(long, default_value_t = terramem::agent::output::DEFAULT_OVERLAY_EVERY, value_parser = clap::value_parser!(u64).range(1..))]
    overlay_every: u64,
    /// Print the summary as JSON on stdout.
    #[arg(long)]
    json: bool,
    /// Draw the learning curve (the online error before learning over drive time) here.
    #[arg(long)]
    plot: Option<PathBuf>,
}

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
enum RefitMode {
    Background,
    Sync,
}

/// `terramem run`.
pub(super) fn run(args: RunArgs) -> Result<ExitCode> {
    let RunArgs {
        log,
        bank,
        robot,
        follow,
        learn,
        disputes,
        refit,
        out_bank,
        max_exemplars,
        checkpoint_every,
        label_history,
        predictions,
        out,
        overlay_every,
        json,
        plot,
    } = args;
    let defaults = terramem::agent::AgentParams::default();
    let params = terramem::agent::run::RunParams {
        log,
        robot,
        follow,
        bank,
        out_bank,
        checkpoint_every_s: checkpoint_every,
        predictions,
        out_mcap: out,
        outputs: terramem::agent::output::OutputParams {
            overlay_every,
            ..Default::default()
        },
        agent: terramem::agent::AgentParams {
            learn: learn == OnOff::On,
            disputes: disputes == OnOff::On,
            refit: match refit {
                RefitMode::Background => terramem::agent::Refit::Background,
                RefitMode::Sync => terramem::agent::Refit::Sync,
            },
            max_exemplars,
            labels: terramem::labels::LabelParams {
                history_s: label_history,
                ..defaults.labels
            },
            ..defaults
        },
    };
    cmd_run(&params, json, plot.as_deref()).map(|(code, _)| code)
}

pub(crate) fn cmd_run(
    params: &terramem::agent::run::RunParams,
    json: bool,
    plot: Option<&std::path::Path>,
) -> Result<(ExitCode, terramem::agent::run::RunSummary)> {
    let stop = stop_flag();
    let spinner = ProgressBar::new_spinner();
    spinner.set_style(
        ProgressStyle::with_template("{spinner} run {msg} ({elapsed})")
            .unwrap_or_else(|_| ProgressStyle::default_spinner()),
    );
    // (log s, online error of each VTI), sampled whenever the run reports progress.
    let mut curve: Vec<(f64, [Option<f64>; 3])> = Vec::new();
    let summary = terramem::agent::run::run(params, &stop, &mut |s, log_s| {
        curve.push((log_s, s.online_error));
        spinner.set_message(format!(
            "{}: {:.0} s of log, {} frames, {} labels learned, {} exemplars",
            params.log, log_s, s.frames, s.labels_learned, s.exemplars
        ));
        spinner.tick();
    })
    .with_context(|| format!("running on {}", params.log))?;
    spinner.finish_and_clear();
    curve.push((summary.log_seconds, summary.agent.online_error));
    if json {
        let mut stdout = std::io::stdout().lock();
        writeln!(stdout, "{}", serde_json::to_string_pretty(&summary)?)?;
    }
    eprintln!("{}", summary.render());
    if let Some(p) = plot {
        save_learning_curve(p, &curve)?;
    }
    if let Some(why) = &summary.no_labels {
        eprintln!("warning: {}: {why}", params.log);
    }
    let code = if summary.interrupted
        || summary.problems > 0
        || summary.input_error.is_some()
        || summary.no_labels.is_some()
    {
        ExitCode::from(3)
    } else {
        ExitCode::SUCCESS
    };
    Ok((code, summary))
}

/// The learning curve of a run: one plot per VTI (stacked) of the online error against log
/// time; skipped with a message when the run never measured one.
fn save_learning_curve(path: &std::path::Path, curve: &[(f64, [Option<f64>; 3])]) -> Result<()> {
    use terramem::viz::{self, Tile, VtiKind};
    let mut plots = Vec::new();
    for (k, kind) in VtiKind::ALL.iter().enumerate() {
        let pts: Vec<(f64, f64)> = curve
            .iter()
            .filter_map(|(t, e)| e[k].map(|v| (*t, 100.0 * v)))
            .collect();
        if pts.is_empty() {
            continue;
        }
        let title = format!("online {} error (%) before learning", kind.name());
        plots.push((
            kind.name().to_string(),
            viz::plot_learning_curve(&pts, None, &title).context("drawing the learning curve")?,
        ));
    }
    if plots.is_empty() {
        eprintln!("no online error was measured: no learning curve drawn");
        return Ok(());
    }
    let rows: Vec<Vec<Option<Tile>>> = plots
        .iter()
        .map(|(name, img)| {
            vec![Some(Tile {
                title: name.as_str(),
                image: img,
            })]
        })
        .collect();
    viz::save_png(path, &viz::grid(&rows))
        .with_context(|| format!("writing {}", path.display()))?;
    eprintln!("learning curve: {}", path.display());
    Ok(())
}
