//! `terramem merge`: a fleet's reduce step, partial banks (and banks saved by `run`) into one
//! bank or one partial bank.

use crate::cli::{progress_bar, stop_flag};
use anyhow::{Context, Result};
use std::path::PathBuf;
use std::process::ExitCode;
use terramem::bank::save_bank;
use terramem::pipeline::merge::{bank_from_partial, merge_inputs, MergeInput};
use terramem::pipeline::replay::ReplayParams;
use terramem::predict::Learner;

#[derive(clap::Args, Debug)]
pub(super) struct MergeArgs {
    /// Partial bank files (from `terramem replay --partial` or `merge --partial`) and bank
    /// folders (e.g. saved by `terramem run`, whose exemplars join weighted by their chips).
    #[arg(required = true)]
    inputs: Vec<PathBuf>,
    /// Build the bank into this folder.
    #[arg(long, required_unless_present = "partial", conflicts_with = "partial")]
    bank: Option<PathBuf>,
    /// Write the merged partial bank here instead (a tree reduce's inner step).
    #[arg(long)]
    partial: Option<PathBuf>,
    /// Number of fuzzy c-means clusters (exemplars).
    #[arg(long, default_value_t = terramem::pipeline::replay::DEFAULT_CLUSTERS)]
    clusters: usize,
    #[arg(long, value_enum, default_value_t = Learner::Fcm)]
    learner: Learner,
    /// Seed of the FCM fit (and of the sample of banks merged without partial banks).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// At most this many chips in the merged sample (default: the parts' own bound).
    #[arg(long)]
    max_chips: Option<usize>,
    /// A chip farther from its exemplar than this percentile of that exemplar's training
    /// chips' distances is unknown.
    #[arg(long, default_value_t = 95.0)]
    unknown_percentile: f64,
    /// Share of each drive's time, at its end, held out to calibrate the confidence.
    #[arg(long, default_value_t = 0.2)]
    holdout: f64,
    /// Exemplars each prediction blends (1: the nearest).
    #[arg(long, default_value_t = 1)]
    blend: usize,
}

/// `terramem merge`.
pub(super) fn run(args: MergeArgs) -> Result<ExitCode> {
    if !(0.0..1.0).contains(&args.holdout) {
        anyhow::bail!("--holdout must be in [0, 1), got {}", args.holdout);
    }
    let inputs: Vec<MergeInput> = args.inputs.iter().map(|p| MergeInput::of(p)).collect();
    if let Some(bank) = &args.bank {
        let is_input = inputs.iter().any(|i| i.path() == bank.as_path());
        if bank.join(terramem::bank::store::BANK_FILE).exists() && !is_input {
            anyhow::bail!(
                "{} holds a bank already; to fold it in, name it among the inputs too (`terramem merge {} PARTS... --bank {}`), or choose a new folder",
                bank.display(),
                bank.display(),
                bank.display()
            );
        }
    }
    let stop = stop_flag();
    let started = std::time::Instant::now();
    let pb = progress_bar(inputs.len() as u64, "merge");
    let merged = merge_inputs(&inputs, args.max_chips, args.seed, &stop, &mut |n| {
        pb.set_position(n as u64)
    })
    .context("merging")?;
    pb.finish_and_clear();
    let h = &merged.header;
    eprintln!(
        "merged {} inputs: {} drives ({:.2} h of log), {} banks, {} labelled chips seen, {} in the sample",
        inputs.len(),
        h.drives.len(),
        h.drives.iter().map(|d| d.seconds).sum::<f64>() / 3600.0,
        h.banks.len(),
        h.chips_seen,
        merged.rows().len()
    );
    if let Some(out) = &args.partial {
        terramem::bank::partial::write_partial(&merged, out)
            .with_context(|| format!("saving the partial bank {}", out.display()))?;
        eprintln!("wrote partial bank {}", out.display());
        return Ok(ExitCode::SUCCESS);
    }
    let Some(bank_dir) = &args.bank else {
        anyhow::bail!("give --bank DIR or --partial OUT");
    };
    let params = ReplayParams {
        clusters: args.clusters,
        learner: args.learner,
        seed: args.seed,
        unknown_percentile: args.unknown_percentile,
        holdout: args.holdout,
        blend: args.blend,
        ..ReplayParams::default()
    };
    let Some((bank, report)) = bank_from_partial(merged, &params)
        .with_context(|| format!("building the bank {}", bank_dir.display()))?
    else {
        eprintln!(
            "the inputs hold no labelled chip, so no bank was built; {} was left as it was",
            bank_dir.display()
        );
        return Ok(ExitCode::from(3));
    };
    save_bank(&bank, bank_dir)
        .with_context(|| format!("saving the bank {}", bank_dir.display()))?;
    eprintln!(
        "built bank {}: {} exemplars from a sample of {} chips ({} FCM iterations) in {:.1} s",
        bank_dir.display(),
        report.exemplars,
        report.sample,
        report.fcm_iterations,
        started.elapsed().as_secs_f64()
    );
    Ok(ExitCode::SUCCESS)
}
