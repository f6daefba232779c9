//! The one bank builder: labelled chips (as `replay` gathers them or `merge` samples them)
//! to a bank, with the held-out part that calibrates its confidence.

use crate::bank::levels::LevelTables;
use crate::bank::BankMeta;
use crate::bank::Learner;
use crate::bank::ProvenanceEntry;
use crate::bank::{ChipSource, ExemplarBank};
use crate::bank::{TrainingRow, TrainingSet};
use crate::features::FeatureConfig;
use crate::pipeline::replay::CalibrateOn;
use crate::pipeline::replay::{ReplayParams, ReplayReport};
use crate::pipeline::PipelineError;
use rand::SeedableRng;
use rand_xoshiro::Xoshiro256Plus;
/// The features a bank is built on, and which of its chips are held out to calibrate it.
pub struct Chosen {
    pub config: FeatureConfig,
    /// The features' weights in the distances between chips.
    pub weights: Vec<f32>,
    /// Per row, whether it is held out ([`holdout_of`]).
    pub held_out: Vec<bool>,
}

/// Builds a bank from labelled chips (or extends `existing` with them): the chips are
/// normalised (as `existing` does, or by a normalisation fitted on them), clustered by FCM and
/// snapped to exemplars; a bank built on the rows outside `chosen.held_out` calibrates the
/// confidence on the held-out ones; the tree is fitted when the learner is the tree. The one
/// bank builder of `replay` and `merge`.
pub fn build_bank(
    rows: Vec<TrainingRow>,
    chosen: Chosen,
    existing: Option<ExemplarBank>,
    provenance: Vec<ProvenanceEntry>,
    params: &ReplayParams,
    report: &mut ReplayReport,
) -> Result<ExemplarBank, PipelineError> {
    let Chosen {
        config,
        weights,
        held_out,
    } = chosen;
    let existing_norm = existing.as_ref().map(|b| b.normalization().clone());
    let (training, norm) =
        TrainingSet::from_rows(rows, config.n_features(), existing_norm, weights)?;
    let bank_err = PipelineError::Bank;
    let mut bank = match existing {
        Some(mut bank) => {
            let mut rng = Xoshiro256Plus::seed_from_u64(params.seed);
            bank.refit(&training, params.clusters, &mut rng)
                .map_err(bank_err)?;
            for p in provenance {
                bank.add_provenance(p);
            }
            bank
        }
        None => {
            let meta = BankMeta {
                feature_config: config.clone(),
                normalization: norm.clone(),
                provenance,
            };
            let bank_params = params.bank_params();
            let mut bank =
                ExemplarBank::build(&training, &bank_params, meta.clone()).map_err(bank_err)?;
            if params.holdout > 0.0 {
                let rows = calibration_rows(
                    &training,
                    &held_out,
                    params.calibrate_on,
                    &bank_params,
                    &meta,
                )?;
                report.calibration_chips = rows.len();
                if let Some(c) = crate::bank::Calibration::fit(&rows) {
                    bank.set_calibration(Some(c));
                }
            }
            bank
        }
    };
    if params.learner == Learner::Tree {
        bank.fit_tree(
            &training,
            &LevelTables::default(),
            crate::bank::levels::TreeModel::DEFAULT_MAX_DEPTH,
        )
        .map_err(bank_err)?;
    }
    bank.set_learner(params.learner);
    report.chips_used = training.len();
    report.exemplars = bank.exemplars().len();
    report.fcm_iterations = bank.fit_report().n_iterations;
    Ok(bank)
}

/// At most this many chips build each bank whose held-out errors calibrate the confidence.
pub(super) const CALIBRATION_CHIPS: usize = 8000;

/// At most `n` of `idx`, evenly spread.
fn spread(idx: Vec<usize>, n: usize) -> Vec<usize> {
    let step = idx.len().div_ceil(n).max(1);
    idx.into_iter().step_by(step).collect()
}

/// The held-out errors that calibrate the confidence ([`CalibrateOn`]): the last part of
/// each drive (`held_out`) predicted by a bank of the rest, or, with chips from two drives or
/// more and [`CalibrateOn::Drives`], each drive held out whole in turn and predicted by a
/// bank of the others. Each of those banks is built from at most [`CALIBRATION_CHIPS`]
/// chips, evenly spread, with the final bank's settings.
fn calibration_rows(
    training: &TrainingSet,
    held_out: &[bool],
    on: CalibrateOn,
    bank_params: &crate::bank::BankParams,
    meta: &BankMeta,
) -> Result<Vec<crate::bank::CalibrationRow>, PipelineError> {
    let mut logs: Vec<&str> = training.sources.iter().map(|s| s.log.as_str()).collect();
    logs.sort_unstable();
    logs.dedup();
    let folds: Vec<(Vec<usize>, Vec<usize>)> = if logs.len() >= 2 && on == CalibrateOn::Drives {
        logs.iter()
            .map(|log| {
                let (check, fit): (Vec<usize>, Vec<usize>) =
                    (0..training.len()).partition(|&i| training.sources[i].log == *log);
                (fit, check)
            })
            .collect()
    } else {
        vec![split(held_out)]
    };
    let mut rows = Vec::new();
    for (fit, check) in folds {
        let fit = spread(fit, CALIBRATION_CHIPS);
        if fit.is_empty() || check.is_empty() {
            continue;
        }
        let part = ExemplarBank::build(&training.subset(&fit), bank_params, meta.clone())
            .map_err(PipelineError::Bank)?;
        let held = training.subset(&check);
        rows.extend(
            part.calibration_rows(held.features.view(), &held.labels)
                .map_err(PipelineError::Bank)?,
        );
    }
    Ok(rows)
}

/// Per chip, whether it was seen in the last `share` of its drive's time (among the chips of
/// that drive): the held-out part.
pub fn holdout_of(sources: &[&ChipSource], share: f64) -> Vec<bool> {
    if share <= 0.0 {
        return vec![false; sources.len()];
    }
    let mut span: std::collections::HashMap<&str, (i64, i64)> = std::collections::HashMap::new();
    for s in sources {
        let e = span
            .entry(s.log.as_str())
            .or_insert((s.stamp_ns, s.stamp_ns));
        e.0 = e.0.min(s.stamp_ns);
        e.1 = e.1.max(s.stamp_ns);
    }
    sources
        .iter()
        .map(|s| {
            let (t0, t1) = span
                .get(s.log.as_str())
                .copied()
                .unwrap_or((s.stamp_ns, s.stamp_ns));
            let cut = t1 as f64 - share.min(1.0) * (t1 - t0) as f64;
            (s.stamp_ns as f64) > cut
        })
        .collect()
}

/// The indices outside and inside the held-out part.
pub(super) fn split(held_out: &[bool]) -> (Vec<usize>, Vec<usize>) {
    let (mut fit, mut check) = (Vec::new(), Vec::new());
    for (i, &h) in held_out.iter().enumerate() {
        if h {
            check.push(i);
        } else {
            fit.push(i);
        }
    }
    (fit, check)
}
