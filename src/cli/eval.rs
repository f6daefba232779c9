//! `terramem eval`: predicts every chip of held-out drives and scores it.

use crate::cli::stop_flag;
use anyhow::{Context, Result};
use indicatif::ProgressBar;
use std::path::PathBuf;
use std::process::ExitCode;
use terramem::eval::run::{evaluate_drive, render_table, DriveScore, EvalParams};
use terramem::predict::Learner;

#[derive(clap::Args, Debug)]
pub(super) struct EvalArgs {
    #[arg(long)]
    bank: PathBuf,
    #[arg(required = true)]
    logs: Vec<String>,
    #[arg(long)]
    robot: Option<PathBuf>,
    /// The model to score (default: the one the bank was built with).
    #[arg(long, value_enum)]
    learner: Option<Learner>,
    /// Chips farther than this are not predicted (m; default: the bank's range).
    #[arg(long)]
    max_range: Option<f64>,
    /// Write every frame's predictions here (JSON Lines, contract section 4).
    #[arg(long)]
    predictions: Option<PathBuf>,
    /// Predict every n-th frame only.
    #[arg(long, default_value_t = 1)]
    every: u64,
    #[arg(long)]
    json: bool,
    /// Also draw the error table as bar charts (error vs baseline per VTI) into this PNG.
    #[arg(long)]
    plot: Option<PathBuf>,
}

/// `terramem eval`.
pub(super) fn run(args: EvalArgs) -> Result<ExitCode> {
    let EvalArgs {
        bank,
        logs,
        robot,
        learner,
        max_range,
        predictions,
        every,
        json,
        plot,
    } = args;
    let params = EvalParams {
        learner,
        max_range_m: max_range,
        every,
        robot,
        ..EvalParams::default()
    };
    let scores = cmd_eval(&bank, &logs, &params, predictions.as_deref(), json)?;
    if let Some(p) = plot {
        save_eval_plot(&p, &scores)?;
    }
    if scores.iter().any(|d| d.pass.interrupted) {
        eprintln!("stopped: the scores above are partial");
        return Ok(ExitCode::from(3));
    }
    let mut code = ExitCode::SUCCESS;
    for d in &scores {
        if let Some(why) = &d.pass.no_labels {
            eprintln!("warning: {}: {why}", d.log);
            code = ExitCode::from(3);
        }
    }
    Ok(code)
}

pub(crate) fn cmd_eval(
    bank_dir: &std::path::Path,
    logs: &[String],
    params: &EvalParams,
    predictions: Option<&std::path::Path>,
    json: bool,
) -> Result<Vec<DriveScore>> {
    use std::io::Write;
    let bank = terramem::bank::ExemplarBank::load(bank_dir)
        .with_context(|| format!("loading the bank {}", bank_dir.display()))?;
    let stop = stop_flag();
    let mut out = match predictions {
        Some(p) => Some(
            terramem::fsio::AtomicFile::create(p)
                .with_context(|| format!("creating {}", p.display()))?,
        ),
        None => None,
    };
    let mut scores = Vec::new();
    let pb = ProgressBar::new_spinner();
    for log in logs {
        pb.set_message(format!("eval {log}"));
        let score = evaluate_drive(
            &bank,
            log,
            params,
            &stop,
            &mut |frame| {
                if let Some(w) = out.as_mut() {
                    let io = |source| terramem::eval::EvalError::Io {
                        what: "writing",
                        path: predictions
                            .unwrap_or(std::path::Path::new("-"))
                            .to_path_buf(),
                        source,
                    };
                    serde_json::to_writer(&mut *w, frame)?;
                    writeln!(w).map_err(io)?;
                }
                Ok(())
            },
            &mut |s| {
                pb.set_message(format!("eval {log}: {s:.0} s"));
                pb.tick();
            },
        )
        .with_context(|| format!("evaluating {log}"))?;
        scores.push(score);
    }
    pb.finish_and_clear();
    if let Some(w) = out {
        let path = w.path().display().to_string();
        w.commit().with_context(|| format!("writing {path}"))?;
    }
    if json {
        let total = terramem::eval::run::total(&scores);
        println!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({"drives": scores, "all": total}))?
        );
    } else {
        println!(
            "learner: {:?}, bank: {} ({} exemplars, chips up to {} m)",
            params.learner.unwrap_or(bank.learner()),
            bank_dir.display(),
            bank.exemplars().len(),
            params.max_range_m.unwrap_or(bank.params().max_range_m)
        );
        print!("{}", render_table(&scores));
    }
    Ok(scores)
}

/// The error table of `scores` (each drive, and all when there are several) as bar charts.
pub(crate) fn save_eval_plot(path: &std::path::Path, scores: &[DriveScore]) -> Result<()> {
    let mut rows: Vec<&DriveScore> = scores.iter().collect();
    let all = terramem::eval::run::total(scores);
    if scores.len() > 1 {
        rows.push(&all);
    }
    let rows: Vec<terramem::viz::ErrorRow> = rows
        .iter()
        .map(|d| terramem::viz::ErrorRow {
            name: std::path::Path::new(&d.log)
                .file_stem()
                .map_or(d.log.clone(), |n| n.to_string_lossy().into_owned()),
            error: d.measured.map(|s| s.error),
            baseline: d.measured.map(|s| s.baseline),
        })
        .collect();
    let img = terramem::viz::plot_eval_errors(&rows).context("drawing the error plot")?;
    terramem::viz::save_png(path, &img).with_context(|| format!("writing {}", path.display()))?;
    eprintln!("error plot: {}", path.display());
    Ok(())
}
