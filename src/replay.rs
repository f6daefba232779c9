//! `replay`: builds (or extends) an exemplar bank from logged drives. Each drive is walked
//! once: chips of every `every`-th frame get features and, once the wheels have crossed their
//! ground, labels; a bounded, seeded reservoir keeps a sample of the labelled chips, so memory
//! does not grow with the length of the drives. Then the features are z-scored, clustered by
//! fuzzy c-means and snapped to exemplars; the optional decision tree is fitted on the same
//! sample.

use crate::bank::levels::LevelTables;
use crate::bank::{
    BankMeta, BankParams, ChipLabels, ChipSource, ExemplarBank, ProvenanceEntry, TrainingSet,
};
use crate::features::{chip_image, ChipBox, FeatureConfig, FeatureExtractor, Normalization};
use crate::frames::{drive_frames, PassStats};
use crate::labels::{LabelParams, Labeler};
use crate::log::{Drive, DriveOptions};
use crate::predict::Learner;
use crate::Error;
use image::RgbImage;
use ndarray::Array2;
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256Plus;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

/// Settings of a replay.
#[derive(Debug, Clone)]
pub struct ReplayParams {
    pub clusters: usize,
    pub learner: Learner,
    pub seed: u64,
    /// Use every n-th frame (the paper used every fifth).
    pub every: u64,
    /// At most this many labelled chips are kept for the fit.
    pub max_chips: usize,
    pub features: FeatureConfig,
    pub labels: LabelParams,
    pub robot: Option<PathBuf>,
    /// Worker threads for decoding and features.
    pub threads: usize,
    /// Chips farther from every exemplar than this percentile of the training chips'
    /// distances are unknown (99).
    pub unknown_percentile: f64,
}

impl Default for ReplayParams {
    fn default() -> Self {
        Self {
            clusters: 40,
            learner: Learner::Fcm,
            seed: 1,
            every: 5,
            max_chips: 40_000,
            features: FeatureConfig::default(),
            labels: LabelParams::default(),
            robot: None,
            threads: rayon::current_num_threads().max(1),
            unknown_percentile: 99.0,
        }
    }
}

/// A labelled chip kept for the fit.
#[derive(Debug, Clone)]
struct Sample {
    features: Vec<f32>,
    chip: RgbImage,
    labels: ChipLabels,
    source: ChipSource,
}

/// A seeded reservoir (algorithm R): a uniform sample of bounded size.
struct Reservoir {
    cap: usize,
    seen: u64,
    items: Vec<Sample>,
    rng: Xoshiro256Plus,
}

impl Reservoir {
    fn new(cap: usize, seed: u64) -> Self {
        Self {
            cap: cap.max(1),
            seen: 0,
            items: Vec::new(),
            rng: Xoshiro256Plus::seed_from_u64(seed ^ 0x7e5e_7701),
        }
    }
    fn push(&mut self, s: Sample) {
        self.seen += 1;
        if self.items.len() < self.cap {
            self.items.push(s);
        } else {
            let j = self.rng.gen_range(0..self.seen);
            if let Some(slot) = self.items.get_mut(j as usize) {
                *slot = s;
            }
        }
    }
}

/// What a replay did, per drive and in all.
#[derive(Debug, Clone, serde::Serialize)]
pub struct ReplayReport {
    pub logs: Vec<(String, PassStats)>,
    pub chips_labelled: u64,
    pub chips_used: usize,
    pub exemplars: usize,
    pub fcm_iterations: usize,
    pub interrupted: bool,
    pub extended: bool,
}

/// Walks one drive and adds its labelled chips to the reservoir.
fn gather(
    log: &str,
    params: &ReplayParams,
    reservoir: &mut Reservoir,
    stop: &AtomicBool,
    progress: &mut dyn FnMut(f64),
) -> Result<(PassStats, u64), Error> {
    let mut drive = Drive::open(log, &DriveOptions::with_robot(params.robot.clone()))?;
    let mut labeler: Labeler<(Vec<f32>, RgbImage)> = Labeler::new(drive.robot(), params.labels)?;
    let mut workers: Vec<FeatureExtractor> = (0..params.threads.max(1))
        .map(|_| FeatureExtractor::new(params.features.clone()))
        .collect();
    let mut labelled = 0u64;
    let stats = drive_frames(
        &mut drive,
        &mut labeler,
        params.every,
        stop,
        &mut workers,
        |fx: &mut FeatureExtractor, img, ctx| {
            let grid = fx
                .extract(img, ctx.roi)
                .map_err(|e| Error::Other(e.to_string()))?;
            let out: Vec<(ChipBox, Vec<f32>, RgbImage)> = grid
                .boxes()
                .iter()
                .zip(grid.features().rows())
                .map(|(b, row)| (*b, row.to_vec(), chip_image(img, *b)))
                .collect();
            Ok(out)
        },
        |labeler, ctx, chips| {
            labeler.add_frame(
                ctx.index,
                ctx.stamp_ns,
                chips.into_iter().map(|(b, f, img)| (b, (f, img))),
            );
            Ok(())
        },
        |r| {
            let Some(label) = r.label else { return };
            labelled += 1;
            let (features, chip) = r.payload;
            reservoir.push(Sample {
                features,
                chip,
                labels: ChipLabels {
                    resistance: label.resistance.map(|s| s.mean),
                    roughness: label.roughness.map(|s| s.mean),
                    friction: label.friction.map(|s| s.mean),
                },
                source: ChipSource {
                    log: log.to_string(),
                    stamp_ns: r.seen.stamp_ns,
                    x: r.seen.chip.x,
                    y: r.seen.chip.y,
                },
            });
        },
        progress,
    )?;
    Ok((stats, labelled))
}

/// Builds a bank from `logs` into `bank_dir`, or extends the bank already there. Ctrl-C
/// (`stop`) leaves the previous bank untouched.
pub fn replay(
    logs: &[String],
    bank_dir: &Path,
    params: &ReplayParams,
    stop: &AtomicBool,
    progress: &mut dyn FnMut(usize, f64),
) -> Result<(Option<ExemplarBank>, ReplayReport), Error> {
    let existing = if bank_dir.join(crate::bank::store::BANK_FILE).exists() {
        Some(ExemplarBank::load(bank_dir).map_err(|e| Error::Other(e.to_string()))?)
    } else {
        None
    };
    // Extending a bank: its chips must be described as the bank describes them.
    let mut params = params.clone();
    if let Some(bank) = &existing {
        let (config, _) =
            crate::predict::bank_features(bank).map_err(|e| Error::Other(e.to_string()))?;
        params.features = config;
    }
    let params = &params;
    let mut reservoir = Reservoir::new(params.max_chips, params.seed);
    let mut report = ReplayReport {
        logs: Vec::new(),
        chips_labelled: 0,
        chips_used: 0,
        exemplars: 0,
        fcm_iterations: 0,
        interrupted: false,
        extended: existing.is_some(),
    };
    let mut provenance = Vec::new();
    for (i, log) in logs.iter().enumerate() {
        let before = reservoir.seen;
        let (stats, labelled) = gather(log, params, &mut reservoir, stop, &mut |s| progress(i, s))?;
        report.chips_labelled += labelled;
        provenance.push(ProvenanceEntry {
            log: log.clone(),
            added: format!(
                "{:.1} s of log, {} frames used",
                stats.log_seconds, stats.frames_processed
            ),
            n_chips: (reservoir.seen - before) as usize,
        });
        let interrupted = stats.interrupted;
        report.logs.push((log.clone(), stats));
        if interrupted {
            report.interrupted = true;
            return Ok((None, report));
        }
    }
    if reservoir.items.is_empty() {
        return Err(Error::Other(format!(
            "no chip of {} got a label: did the vehicle drive (≥ {} m/s) over ground the camera saw? Check with `terramem labels LOG --out labels.jsonl`",
            logs.join(", "),
            0.3
        )));
    }
    let n = reservoir.items.len();
    let d = params.features.n_features();
    let mut features = Array2::<f32>::zeros((n, d));
    for (mut row, s) in features.rows_mut().into_iter().zip(&reservoir.items) {
        for (dst, src) in row.iter_mut().zip(&s.features) {
            *dst = *src;
        }
    }
    let norm = match &existing {
        Some(bank) => {
            crate::predict::bank_features(bank)
                .map_err(|e| Error::Other(e.to_string()))?
                .1
        }
        None => Normalization::fit(features.view()),
    };
    norm.apply(features.view_mut())
        .map_err(|e| Error::Other(e.to_string()))?;
    let items = std::mem::take(&mut reservoir.items);
    let training = TrainingSet {
        features,
        chips: items.iter().map(|s| s.chip.clone()).collect(),
        labels: items.iter().map(|s| s.labels).collect(),
        sources: items.into_iter().map(|s| s.source).collect(),
    };
    let bank_err = |e: crate::bank::BankError| Error::Other(e.to_string());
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
                feature_config: serde_json::to_value(&params.features)
                    .map_err(|e| Error::Other(e.to_string()))?,
                normalization: serde_json::to_value(&norm)
                    .map_err(|e| Error::Other(e.to_string()))?,
                provenance,
            };
            ExemplarBank::build(
                &training,
                &BankParams::new(params.clusters)
                    .with_seed(params.seed)
                    .with_unknown_percentile(params.unknown_percentile),
                meta,
            )
            .map_err(bank_err)?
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
    report.chips_used = training.len();
    report.exemplars = bank.exemplars().len();
    report.fcm_iterations = bank.fit_report().n_iterations;
    Ok((Some(bank), report))
}

/// Saves a bank so that a reader sees the old bank or the new one, never a mix: the new one
/// is written beside the old, then the folders are swapped.
pub fn save_bank(bank: &ExemplarBank, dir: &Path) -> Result<(), Error> {
    let name = dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "bank".into());
    let parent = dir
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(parent)
        .map_err(|e| Error::Other(format!("creating {}: {e}", parent.display())))?;
    let tmp = parent.join(format!(".{name}.new-{}", std::process::id()));
    let old = parent.join(format!(".{name}.old-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    bank.save(&tmp).map_err(|e| Error::Other(e.to_string()))?;
    let io = |what: &str, e: std::io::Error| Error::Other(format!("{what} {}: {e}", dir.display()));
    if dir.exists() {
        std::fs::rename(dir, &old).map_err(|e| io("moving aside", e))?;
    }
    if let Err(e) = std::fs::rename(&tmp, dir) {
        let _ = std::fs::rename(&old, dir);
        return Err(io("moving into place", e));
    }
    let _ = std::fs::remove_dir_all(&old);
    Ok(())
}
