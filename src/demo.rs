//! `terramem demo`: the first minutes of a new user, on a fresh machine.

use crate::cli;
use anyhow::{Context, Result};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use terramem::eval::run::EvalParams;
use terramem::replay::ReplayParams;
use terramem::sim::drive::SimParams;

pub fn run(
    logs: &Path,
    bank: &Path,
    out: &Path,
    seconds: f64,
    textures: Option<PathBuf>,
) -> Result<ExitCode> {
    let started = std::time::Instant::now();
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let train = logs.join("sample-train.mcap");
    let test = logs.join("sample-test.mcap");
    for (i, (path, seed)) in [(&train, 1u64), (&test, 2u64)].into_iter().enumerate() {
        if path.exists() {
            eprintln!(
                "[1/4] using {} (delete it to simulate a new one)",
                path.display()
            );
            continue;
        }
        eprintln!(
            "[1/4] simulating {} ({} of 2, {seconds:.0} s of driving)",
            path.display(),
            i + 1
        );
        let params = SimParams {
            seconds,
            seed,
            textures: textures.clone(),
            ..SimParams::default()
        };
        cli::cmd_simulate(&params, path)?;
    }
    eprintln!(
        "[2/4] building the bank {} from {}",
        bank.display(),
        train.display()
    );
    let replay = ReplayParams::default();
    let _ = std::fs::remove_dir_all(bank);
    if cli::cmd_replay(&[train.display().to_string()], bank, &replay)? != ExitCode::SUCCESS {
        anyhow::bail!("replay was stopped");
    }
    let predictions = out.join("predictions.jsonl");
    eprintln!(
        "[3/4] predicting every frame of {} and scoring it",
        test.display()
    );
    cli::cmd_eval(
        bank,
        &[train.display().to_string(), test.display().to_string()],
        &EvalParams::default(),
        Some(&predictions),
        false,
    )?;
    eprintln!("[4/4] results");
    eprintln!(
        "  bank:        {} (contact sheet: {}/contact_sheet.png)",
        bank.display(),
        bank.display()
    );
    eprintln!("  predictions: {}", predictions.display());
    eprintln!("demo finished in {:.0} s", started.elapsed().as_secs_f64());
    Ok(ExitCode::SUCCESS)
}
