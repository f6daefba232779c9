//! `terramem curve`: the online agent's learning curve against the offline bank.

use crate::cli::stop_flag;
use anyhow::{Context, Result};
use indicatif::ProgressBar;
use std::path::PathBuf;
use std::process::ExitCode;
use terramem::eval::run::EvalParams;

#[derive(clap::Args, Debug)]
pub(super) struct CurveArgs {
    #[arg(long)]
    train: String,
    #[arg(long)]
    test: String,
    #[arg(long, default_value_t = 30.0)]
    every: f64,
    /// Score every n-th frame of TEST.
    #[arg(long, default_value_t = 3)]
    eval_every: u64,
    #[arg(long)]
    robot: Option<PathBuf>,
    #[arg(long)]
    json: bool,
}

/// `terramem curve`.
pub(super) fn run(args: CurveArgs) -> Result<ExitCode> {
    let CurveArgs {
        train,
        test,
        every,
        eval_every,
        robot,
        json,
    } = args;
    let eval = EvalParams {
        every: eval_every,
        robot,
        ..EvalParams::default()
    };
    let stop = stop_flag();
    let pb = ProgressBar::new_spinner();
    let curve =
        terramem::study::curve::learning_curve(&train, &test, every, &eval, &stop, &mut |s| {
            pb.set_message(format!("curve: scoring the bank after {s:.0} s of driving"));
            pb.tick();
        })
        .context("learning curve")?;
    pb.finish_and_clear();
    if json {
        println!("{}", serde_json::to_string_pretty(&curve)?);
    } else {
        print!("{}", terramem::study::curve::render_markdown(&curve));
    }
    Ok(ExitCode::SUCCESS)
}
