//! `merge`: a fleet's reduce step. Partial banks (from `replay --partial` or earlier merges)
//! and banks saved by `run` (their exemplars, each weighted by the chips it stands for) merge
//! into one partial bank, or into a bank built as `replay` builds one ([`build_bank`]). One
//! input is read at a time, so memory stays bounded by the sample, however many parts there are.

use super::replay::{build_bank, holdout_of, Chosen, ReplayParams, ReplayReport};
use crate::bank::partial::{
    read_partial, read_partial_header, PartialBank, PartialBankInput, PartialError,
    DEFAULT_CAPACITY,
};
use crate::bank::{BankError, ChipLabels, ExemplarBank, ProvenanceEntry, TrainingRow};
use crate::pipeline::PipelineError;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};

/// One input of a merge.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum MergeInput {
    /// A partial bank file.
    Partial(PathBuf),
    /// A bank folder (e.g. saved by `run`): its exemplars join as weighted chips.
    Bank(PathBuf),
}

impl MergeInput {
    /// A folder holding `bank.json` is a bank; anything else is read as a partial bank.
    pub fn of(path: &Path) -> Self {
        if path.is_dir() && path.join(crate::bank::store::BANK_FILE).is_file() {
            MergeInput::Bank(path.to_path_buf())
        } else {
            MergeInput::Partial(path.to_path_buf())
        }
    }

    pub fn path(&self) -> &Path {
        match self {
            MergeInput::Partial(p) | MergeInput::Bank(p) => p,
        }
    }
}

/// A bank's exemplars as a partial bank: each exemplar a chip of its raw features, its tags'
/// values as labels and its chip count as weight.
pub fn partial_from_bank(
    bank: &ExemplarBank,
    path: &Path,
    capacity: usize,
    seed: u64,
) -> PartialBank {
    let mut partial = PartialBank::new(
        bank.feature_config().clone(),
        capacity,
        seed,
        bank.params().max_range_m,
    );
    let norm = bank.normalization();
    let mut chips = 0;
    for e in bank.exemplars() {
        let weight = e.n_chips.max(1);
        chips += weight;
        let row = TrainingRow {
            features: norm.invert(&e.features),
            chip: e.chip.clone(),
            labels: ChipLabels {
                resistance: e.tags.resistance.map(|t| t.value),
                roughness: e.tags.roughness.map(|t| t.value),
                friction: e.tags.friction.map(|t| t.value),
            },
            source: e.source.clone(),
            truth: e.majority_truth().map(str::to_string),
            weight: 1.0,
            friction_min: None,
        };
        partial.offer(row, weight as f64);
    }
    partial.add_bank(PartialBankInput {
        path: path.display().to_string(),
        exemplars: bank.exemplars().len(),
        chips,
    });
    partial.finish();
    partial
}

/// Merges `inputs` into one partial bank of at most `capacity` chips (default: the smallest
/// capacity among the parts, else [`DEFAULT_CAPACITY`]). Every part's header is checked
/// first, so a part made with other settings is refused, by name, before any work. Banks
/// among the inputs are sampled with the parts' seed (`seed` when there are no parts).
/// `progress` gets the number of inputs merged.
pub fn merge_inputs(
    inputs: &[MergeInput],
    capacity: Option<usize>,
    seed: u64,
    stop: &AtomicBool,
    progress: &mut dyn FnMut(usize),
) -> Result<PartialBank, PipelineError> {
    let mut headers = Vec::new();
    for input in inputs {
        if let MergeInput::Partial(p) = input {
            headers.push((p, read_partial_header(p).map_err(BankError::from)?));
        }
    }
    let mut banks = Vec::new();
    let mut acc: Option<PartialBank> = None;
    if let Some((_, first)) = headers.first() {
        let cap = headers
            .iter()
            .map(|(_, h)| h.capacity)
            .chain(capacity)
            .min()
            .unwrap_or(DEFAULT_CAPACITY);
        let empty = PartialBank::new(
            first.feature_config.clone(),
            cap,
            first.seed,
            first.max_range_m,
        );
        for (p, h) in &headers {
            empty
                .check_compatible(h, &p.display().to_string())
                .map_err(BankError::from)?;
        }
        acc = Some(empty);
    }
    for (i, input) in inputs.iter().enumerate() {
        if stop.load(Ordering::Relaxed) {
            return Err(PipelineError::Stopped("merging: nothing was written"));
        }
        let name = input.path().display().to_string();
        let part = match input {
            MergeInput::Partial(p) => read_partial(p).map_err(BankError::from)?,
            MergeInput::Bank(p) => {
                let bank = ExemplarBank::load(p)?;
                let (cap, seed) = acc
                    .as_ref()
                    .map_or((capacity.unwrap_or(DEFAULT_CAPACITY), seed), |a| {
                        (a.header.capacity, a.header.seed)
                    });
                if let Some(a) = &acc {
                    if a.header.feature_config != *bank.feature_config() {
                        return Err(BankError::from(PartialError::Mismatch {
                            path: name,
                            what: "the features",
                            found: bank.feature_config().weighted_names().join(","),
                            expected: a.header.feature_config.weighted_names().join(","),
                        })
                        .into());
                    }
                }
                banks.push(p.clone());
                partial_from_bank(&bank, p, cap, seed)
            }
        };
        match acc.as_mut() {
            Some(a) => a.merge(part, &name).map_err(BankError::from)?,
            None => acc = Some(part),
        }
        progress(i + 1);
    }
    acc.ok_or(PipelineError::Bank(BankError::EmptyTrainingSet))
}

/// What a merge into a bank did.
#[derive(Debug, Clone, serde::Serialize)]
pub struct MergeReport {
    pub drives: usize,
    pub banks: usize,
    /// Seconds of log behind the drives.
    pub log_seconds: f64,
    /// Labelled chips (and exemplars) the parts saw.
    pub chips_seen: u64,
    /// Chips in the merged sample.
    pub sample: usize,
    pub exemplars: usize,
    pub fcm_iterations: usize,
    pub calibration_chips: usize,
}

/// Builds a bank from a merged partial as `replay` builds one from its drives: the features
/// the parts were made with, each chip weighted by the chips it stands for, the last
/// `params.holdout` of each drive held out to calibrate the confidence. `None` when the
/// partial holds no chip.
pub fn bank_from_partial(
    partial: PartialBank,
    params: &ReplayParams,
) -> Result<Option<(ExemplarBank, MergeReport)>, PipelineError> {
    let h = partial.header.clone();
    let rows = partial.into_training_rows();
    if rows.is_empty() {
        return Ok(None);
    }
    let mut params = params.clone();
    params.features = h.feature_config.clone();
    params.labels.max_range_m = h.max_range_m;
    let sources: Vec<_> = rows.iter().map(|r| &r.source).collect();
    let held_out = holdout_of(&sources, params.holdout);
    let chosen = Chosen {
        weights: h.feature_config.weights(),
        config: h.feature_config.clone(),
        held_out,
    };
    let mut provenance: Vec<ProvenanceEntry> = h
        .drives
        .iter()
        .map(|d| ProvenanceEntry {
            log: d.log.clone(),
            added: format!(
                "{:.1} s of log, {} frames used (merged)",
                d.seconds, d.frames
            ),
            n_chips: d.chips_labelled as usize,
        })
        .collect();
    provenance.extend(h.banks.iter().map(|b| ProvenanceEntry {
        log: b.path.clone(),
        added: format!("{} exemplars of a bank (merged)", b.exemplars),
        n_chips: b.chips as usize,
    }));
    let mut report = ReplayReport::new(false);
    let bank = build_bank(rows, chosen, None, provenance, &params, &mut report)?;
    Ok(Some((
        bank,
        MergeReport {
            drives: h.drives.len(),
            banks: h.banks.len(),
            log_seconds: h.drives.iter().map(|d| d.seconds).sum(),
            chips_seen: h.chips_seen,
            sample: report.chips_used,
            exemplars: report.exemplars,
            fcm_iterations: report.fcm_iterations,
            calibration_chips: report.calibration_chips,
        },
    )))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bank::partial::{write_partial, PartialDrive};
    use crate::bank::ChipSource;
    use crate::features::FeatureConfig;
    use image::RgbImage;

    fn part(dir: &Path, name: &str, n: u32, seed: u64) -> PathBuf {
        let config = FeatureConfig::default();
        let nf = config.n_features();
        let mut p = PartialBank::new(config, 500, seed, 6.0);
        for i in 0..n {
            let kind = i % 2;
            let mut f = vec![kind as f32 * 4.0; nf];
            f[0] += (i % 7) as f32 * 0.01;
            p.offer(
                TrainingRow {
                    features: f,
                    chip: RgbImage::new(24, 24),
                    labels: ChipLabels {
                        resistance: Some(if kind == 0 { 0.05 } else { 0.2 }),
                        roughness: None,
                        friction: None,
                    },
                    source: ChipSource {
                        log: name.into(),
                        stamp_ns: i64::from(i) * 1_000_000,
                        x: 0,
                        y: 0,
                    },
                    truth: None,
                    weight: 1.0,
                    friction_min: None,
                },
                1.0,
            );
        }
        p.add_drive(PartialDrive {
            log: name.into(),
            seconds: 10.0,
            frames: 30,
            chips_labelled: u64::from(n),
        });
        p.finish();
        let path = dir.join(format!("{name}.tmpart"));
        write_partial(&p, &path).unwrap();
        path
    }

    #[test]
    fn parts_merge_into_a_bank_that_knows_both_kinds() {
        let dir = tempfile::tempdir().unwrap();
        let inputs: Vec<MergeInput> = (0..3)
            .map(|k| MergeInput::of(&part(dir.path(), &format!("d{k}"), 200, 1)))
            .collect();
        let stop = AtomicBool::new(false);
        let merged = merge_inputs(&inputs, None, 1, &stop, &mut |_| {}).unwrap();
        assert_eq!(merged.header.drives.len(), 3);
        assert_eq!(merged.header.chips_seen, 600);
        assert_eq!(merged.rows().len(), 500);
        let params = ReplayParams {
            clusters: 4,
            ..ReplayParams::default()
        };
        let (bank, report) = bank_from_partial(merged, &params).unwrap().unwrap();
        assert_eq!(report.drives, 3);
        // the exemplars' chips stand for all 600 chips seen
        let n: u64 = bank.exemplars().iter().map(|e| e.n_chips).sum();
        assert!((n as f64 / 600.0 - 1.0).abs() < 0.05, "{n}");
        let nf = bank.n_features();
        for (x, want) in [(0.0f32, 0.05), (4.0, 0.2)] {
            let mut z = vec![x; nf];
            bank.normalization()
                .apply(ndarray::ArrayViewMut2::from_shape((1, nf), &mut z).unwrap())
                .unwrap();
            let p = bank.predict(ndarray::ArrayView1::from(&z));
            assert_eq!(p.vti.resistance, Some(want), "{x}");
        }
    }

    /// A part written with another seed is refused before anything is read, by name.
    #[test]
    fn a_part_of_other_settings_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let a = part(dir.path(), "a", 20, 1);
        let b = part(dir.path(), "b", 20, 2);
        let stop = AtomicBool::new(false);
        let err = merge_inputs(
            &[MergeInput::of(&a), MergeInput::of(&b)],
            None,
            1,
            &stop,
            &mut |_| {},
        )
        .unwrap_err();
        assert!(err.to_string().contains("b.tmpart"), "{err}");
    }
}
