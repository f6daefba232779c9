//! `replay`: builds (or extends) an exemplar bank from logged drives. Each drive is walked
//! once: the chips of every `every`-th frame wait for the wheels to cross their ground; once
//! every chip of a frame is resolved, features are computed for its labelled chips only (over
//! their bounding box: most chips are never driven over, so this is most of the saving), and
//! a bounded, seeded reservoir keeps a sample of the labelled chips, so memory does not grow
//! with the length of the drives (frames wait at most `max_wait_s` of log time).
//!
//! Then, optionally, a forward feature selection ([`select`]) picks the features; the
//! features are z-scored, clustered by fuzzy c-means and snapped to exemplars. The
//! confidence is calibrated on the last part of each drive ([`ReplayParams::holdout`]): a
//! bank built without it predicts it, and the errors it makes are the final bank's
//! calibration table. The optional decision tree is fitted on the same sample.

mod build;
pub mod select;

use crate::bank::partial::{PartialBank, PartialDrive};
use crate::bank::Learner;
use crate::bank::{BankParams, ChipLabels, ChipSource, ExemplarBank, ProvenanceEntry, TrainingRow};
use crate::features::{chip_image, ChipBox, FeatureConfig, FeatureExtractor};
use crate::labels::{LabelParams, Labeler};
use crate::log::{Drive, DriveOptions};
use crate::pipeline::drive::{self, Flow, FrameCtx, PassStats, Sink};
use crate::pipeline::PipelineError;
pub use build::{build_bank, holdout_of, Chosen};
use image::RgbImage;
use ndarray::Array2;
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256Plus;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

/// FCM clusters of a bank unless told otherwise; the paper used 40. Measured on ground held
/// out whole (the paper's protocol, new worlds, 30 s drives), 100 clusters score 26.8 / 24.9
/// / 18.0 % against 29.2 / 27.0 / 19.3 % for 200 (the README's sensitivity table), but on
/// 20 s drives the two are even, and 100 calls far fewer chips of kinds absent from training
/// unknown (dirt and mud 0.4 % in its first 10 s, against 20.2 %): 200 stays.
pub const DEFAULT_CLUSTERS: usize = 200;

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
    /// distances are unknown (95).
    pub unknown_percentile: f64,
    /// The share of each drive's time, at its end, held out to calibrate the confidence
    /// (and to score a feature selection): 0.2. 0 turns calibration off.
    pub holdout: f64,
    /// What the confidence is calibrated on ([`CalibrateOn`]): the held-out end of each
    /// drive (the default), or each drive held out whole in turn.
    pub calibrate_on: CalibrateOn,
    /// Exemplars a prediction blends ([`BankParams::blend`]; 1: the nearest).
    pub blend: usize,
    /// Choose the features by forward selection among these candidates.
    pub select: Option<select::SelectParams>,
}

impl Default for ReplayParams {
    fn default() -> Self {
        Self {
            clusters: DEFAULT_CLUSTERS,
            learner: Learner::Fcm,
            seed: 1,
            every: 5,
            max_chips: 40_000,
            features: FeatureConfig::default(),
            labels: LabelParams::default(),
            robot: None,
            threads: rayon::current_num_threads().max(1),
            unknown_percentile: 95.0,
            holdout: 0.2,
            calibrate_on: CalibrateOn::Tail,
            blend: 1,
            select: None,
        }
    }
}

impl ReplayParams {
    /// The speed from which the vehicle's measurements count (the contract's quasi-steady
    /// gate), for messages.
    fn labels_min_speed(&self) -> f64 {
        0.3
    }

    /// The bank settings these replay settings stand for.
    pub fn bank_params(&self) -> BankParams {
        BankParams::new(self.clusters)
            .with_seed(self.seed)
            .with_unknown_percentile(self.unknown_percentile)
            .with_learner(self.learner)
            .with_blend(self.blend)
            .with_max_range(self.labels.max_range_m)
    }
}

/// The held-out chips whose errors calibrate the confidence.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum CalibrateOn {
    /// The last [`ReplayParams::holdout`] of each drive, predicted by a bank of the rest.
    /// Chosen on the paper's protocol, whose drives each cover other kinds: on its new-world
    /// companions the most confident half scores 1.45 / 1.54 / 2.19× better than all chips
    /// (resistance / roughness / friction), against 1.08 / 1.17 / 0.90× with `drives`.
    #[default]
    Tail,
    /// With two drives or more, each drive held out whole in turn and predicted by a bank of
    /// the others (leave one drive out: the error on ground the bank has not seen); with
    /// one, as `tail`. For drives that go over the same kinds at other places.
    Drives,
}

/// A labelled chip: its features, image, labels and where it was seen.
#[derive(Debug, Clone)]
pub struct Sample {
    /// `(n_features,)`, raw (not normalised).
    pub features: Vec<f32>,
    pub chip: RgbImage,
    pub labels: ChipLabels,
    /// The lower bound of friction where the wheels pulled without measurable slip and the
    /// friction label is missing ([`crate::labels::ChipLabel::friction_min`]).
    pub friction_min: Option<f64>,
    pub source: ChipSource,
    /// Frame index in the drive.
    pub frame: u64,
    /// Horizontal range of the chip's ground from base_footprint when it was seen (m).
    pub range_m: f64,
    /// The chip's ground centre in `odom` (m).
    pub centre: [f64; 2],
    /// `(n_features,)` medians of each feature over the frame's region of interest, with
    /// [`FeatureArea::WholeRoi`]; empty otherwise.
    pub frame_median: Vec<f32>,
    /// The true class of the ground under the chip's centre, when the drive has a truth
    /// file beside it (the simulator's terrain kind).
    pub truth: Option<String>,
    /// With [`Gather::relight`], the features of the chip in the frame relit by each of
    /// [`RELIGHTS`]; empty otherwise.
    pub relit: Vec<Vec<f32>>,
}

impl From<Sample> for TrainingRow {
    /// The chip as a bank is built from it (weight 1).
    fn from(s: Sample) -> Self {
        TrainingRow {
            features: s.features,
            chip: s.chip,
            labels: s.labels,
            source: s.source,
            truth: s.truth,
            weight: 1.0,
            friction_min: s.friction_min,
        }
    }
}

/// Lighting changes a feature selection is scored under, besides the light as logged:
/// exposure 25 % lower and 25 % higher, and a warmer white balance. Each multiplies the
/// 8-bit channels (R, G, B), clamped.
pub const RELIGHTS: [[f32; 3]; 3] = [[0.75, 0.75, 0.75], [1.25, 1.25, 1.25], [1.06, 1.0, 0.92]];

/// `frame` with each channel multiplied by `gain` (clamped, rounded).
pub fn relit(frame: &RgbImage, gain: [f32; 3]) -> RgbImage {
    let mut out = frame.clone();
    for px in out.pixels_mut() {
        for (c, g) in px.0.iter_mut().zip(gain) {
            *c = (f32::from(*c) * g + 0.5).clamp(0.0, 255.0) as u8;
        }
    }
    out
}

/// What [`gather`] computes for each frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Gather {
    /// Where the features are computed.
    pub area: FeatureArea,
    /// Also the features under each of [`RELIGHTS`] ([`Sample::relit`]).
    pub relight: bool,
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
    /// The features chosen, when the replay selected them.
    pub selection: Option<select::Selection>,
    /// Held-out chips the confidence was calibrated on (0: not calibrated).
    pub calibration_chips: usize,
}

/// A labelled chip of a waiting frame, before its features are computed.
struct LabelledChip {
    chip: ChipBox,
    labels: ChipLabels,
    friction_min: Option<f64>,
    source: ChipSource,
    range_m: f64,
    centre: [f64; 2],
    truth: Option<String>,
}

/// A frame whose chips wait for their labels.
struct WaitingFrame {
    index: u64,
    image: RgbImage,
    /// The frame's region of interest (used when features are computed over all of it).
    roi: crate::features::Roi,
    /// Labelled chips so far.
    labelled: Vec<LabelledChip>,
}

/// The labelled chips of `frame` with their features, in (row, column) order. The features
/// are computed over the chips' bounding box (which starts on the frame's chip grid, so the
/// chips are the same), or over the frame's whole region of interest with `whole_roi`.
fn frame_samples(
    fx: &mut FeatureExtractor,
    frame: WaitingFrame,
    work: Gather,
) -> Result<Vec<Sample>, PipelineError> {
    let whole_roi = work.area == FeatureArea::WholeRoi;
    let WaitingFrame {
        index,
        image,
        roi,
        mut labelled,
    } = frame;
    labelled.sort_by_key(|l| (l.chip.y, l.chip.x));
    let (Some(x0), Some(y0), Some(x1), Some(y1)) = (
        labelled.iter().map(|l| l.chip.x).min(),
        labelled.iter().map(|l| l.chip.y).min(),
        labelled.iter().map(|l| l.chip.x + l.chip.w).max(),
        labelled.iter().map(|l| l.chip.y + l.chip.h).max(),
    ) else {
        return Ok(Vec::new());
    };
    let roi = if whole_roi {
        roi
    } else {
        crate::features::Roi { x0, y0, x1, y1 }
    };
    let mut relit_grids = Vec::new();
    if work.relight {
        for gain in RELIGHTS {
            let g = fx
                .extract(&relit(&image, gain), roi)
                .map_err(PipelineError::from)?;
            relit_grids.push(g.features().clone());
        }
    }
    let grid = fx.extract(&image, roi).map_err(PipelineError::from)?;
    let row_of = |b: &ChipBox| grid.boxes().iter().position(|g| g == b);
    let frame_median: Vec<f32> = if whole_roi {
        grid.features()
            .columns()
            .into_iter()
            .map(|c| {
                let v: Vec<f64> = c.iter().map(|&x| f64::from(x)).collect();
                crate::vti::stats::median(&v).unwrap_or(0.0) as f32
            })
            .collect()
    } else {
        Vec::new()
    };
    let mut out = Vec::with_capacity(labelled.len());
    for l in labelled {
        let Some(i) = row_of(&l.chip) else { continue };
        out.push(Sample {
            features: grid.features().row(i).to_vec(),
            chip: chip_image(&image, l.chip),
            labels: l.labels,
            friction_min: l.friction_min,
            source: l.source,
            frame: index,
            range_m: l.range_m,
            centre: l.centre,
            frame_median: frame_median.clone(),
            truth: l.truth,
            relit: relit_grids.iter().map(|g| g.row(i).to_vec()).collect(),
        });
    }
    Ok(out)
}

/// Frames waiting for labels, and the completed ones waiting for features.
struct Waiting {
    frames: std::collections::VecDeque<WaitingFrame>,
    done: Vec<WaitingFrame>,
    /// Bytes of the decoded images in `frames`.
    bytes: usize,
    /// At most this many bytes of decoded frames wait ([`MAX_WAITING_BYTES`]).
    budget: usize,
}

/// Decoded frames waiting for their chips' labels take at most this much memory: 256 MiB,
/// about 290 frames of 640×480 (a minute and a half of every fifth frame at 15 Hz, more than
/// the 30 s a chip may wait). Beyond it the oldest frame goes on with the labels it has; its
/// chips still waiting lose theirs.
const MAX_WAITING_BYTES: usize = 256 << 20;

impl Waiting {
    fn new(budget: usize) -> Self {
        Waiting {
            frames: std::collections::VecDeque::new(),
            done: Vec::new(),
            bytes: 0,
            budget,
        }
    }

    /// Adds a frame whose chips wait; the oldest move on while the budget is exceeded.
    fn push(&mut self, frame: WaitingFrame) {
        self.bytes += frame.image.as_raw().len();
        self.frames.push_back(frame);
        while self.bytes > self.budget && self.frames.len() > 1 {
            if let Some(f) = self.frames.pop_front() {
                self.release(f);
            }
        }
    }

    /// A frame stops waiting: to `done` if it has labelled chips.
    fn release(&mut self, f: WaitingFrame) {
        self.bytes -= f.image.as_raw().len();
        if !f.labelled.is_empty() {
            self.done.push(f);
        }
    }

    /// Moves the frames older than `oldest_pending` (all when `None`) to `done`.
    fn complete_up_to(&mut self, oldest_pending: Option<u64>) {
        while let Some(f) = self.frames.front() {
            if oldest_pending.is_some_and(|o| f.index >= o) {
                break;
            }
            if let Some(f) = self.frames.pop_front() {
                self.release(f);
            }
        }
    }
}

/// Computes the features of the completed frames in parallel (one extractor per worker) and
/// hands their samples to `sink` in frame order.
fn flush_done(
    done: &mut Vec<WaitingFrame>,
    workers: &mut [FeatureExtractor],
    work: Gather,
    sink: &mut dyn FnMut(Sample),
) -> Result<(), PipelineError> {
    use rayon::prelude::*;
    if done.is_empty() {
        return Ok(());
    }
    let frames = std::mem::take(done);
    let per_worker = frames.len().div_ceil(workers.len().max(1)).max(1);
    let mut chunks: Vec<Vec<WaitingFrame>> = Vec::new();
    let mut it = frames.into_iter().peekable();
    while it.peek().is_some() {
        chunks.push(it.by_ref().take(per_worker).collect());
    }
    let results: Vec<Result<Vec<Sample>, PipelineError>> = workers
        .par_iter_mut()
        .zip(chunks.into_par_iter())
        .map(|(fx, chunk)| {
            let mut out = Vec::new();
            for f in chunk {
                out.extend(frame_samples(fx, f, work)?);
            }
            Ok(out)
        })
        .collect();
    for r in results {
        r?.into_iter().for_each(&mut *sink);
    }
    Ok(())
}

/// How [`gather`] computes a frame's features.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum FeatureArea {
    /// Over the bounding box of the frame's labelled chips (fast: most chips are never
    /// driven over).
    #[default]
    LabelledChips,
    /// Over the frame's whole region of interest, as prediction sees it.
    WholeRoi,
}

/// Walks one drive (every `params.every`-th frame) and hands each labelled chip, with its
/// features under `params.features`, to `sink` in frame order. Returns the pass's counts and
/// the number of chips labelled.
pub fn gather(
    log: &str,
    params: &ReplayParams,
    work: Gather,
    sink: &mut dyn FnMut(Sample),
    stop: &AtomicBool,
    progress: &mut dyn FnMut(f64),
) -> Result<(PassStats, u64), PipelineError> {
    let mut source = Drive::open(log, &DriveOptions::with_robot(params.robot.clone()))?;
    let truth = crate::truth::Truth::beside(log)?;
    let labeler: Labeler<()> = Labeler::new(source.robot(), params.labels)?;
    let threads = params.threads.max(1);
    let mut decoders = vec![(); threads];
    let extractors: Vec<FeatureExtractor> = (0..threads)
        .map(|_| FeatureExtractor::new(params.features.clone()))
        .collect();
    let mut sink = GatherSink {
        labeler,
        every: params.every.max(1),
        chip_size: params.features.chip_size(),
        waiting: Waiting::new(MAX_WAITING_BYTES),
        extractors,
        work,
        sink,
        labelled: 0,
        log,
        truth: truth.as_ref(),
        progress,
    };
    let stats = drive::run(&mut source, &mut sink, &mut decoders, stop)?;
    let mut w = sink.waiting;
    w.complete_up_to(None);
    flush_done(&mut w.done, &mut sink.extractors, work, sink.sink)?;
    Ok((stats, sink.labelled))
}

/// `replay`'s pass: every `every`-th frame decoded in parallel and held until its chips'
/// labels are known, then the labelled chips' features computed in parallel.
struct GatherSink<'a> {
    labeler: Labeler<()>,
    every: u64,
    chip_size: u32,
    waiting: Waiting,
    extractors: Vec<FeatureExtractor>,
    work: Gather,
    sink: &'a mut dyn FnMut(Sample),
    labelled: u64,
    log: &'a str,
    truth: Option<&'a crate::truth::Truth>,
    progress: &'a mut dyn FnMut(f64),
}

impl Sink for GatherSink<'_> {
    type Payload = ();
    type Worker = ();
    type Out = RgbImage;
    type Error = PipelineError;

    fn flow(&self) -> Flow {
        Flow::Batched
    }
    fn labeler(&mut self) -> Option<&mut Labeler<()>> {
        Some(&mut self.labeler)
    }
    fn wants_labels(&self) -> bool {
        true
    }
    fn wants_frame(&mut self, index: u64, _stamp_ns: i64) -> bool {
        index.is_multiple_of(self.every)
    }
    fn work(_: &mut (), image: RgbImage, _ctx: FrameCtx) -> Result<RgbImage, PipelineError> {
        Ok(image)
    }
    fn frame(&mut self, ctx: FrameCtx, image: RgbImage) -> Result<(), PipelineError> {
        let w = &mut self.waiting;
        w.complete_up_to(self.labeler.oldest_pending_frame());
        if w.done.len() >= 2 * self.extractors.len() {
            flush_done(&mut w.done, &mut self.extractors, self.work, self.sink)?;
        }
        let boxes = crate::features::chip_grid(ctx.roi, self.chip_size);
        let kept =
            self.labeler
                .add_frame(ctx.index, ctx.stamp_ns, boxes.into_iter().map(|b| (b, ())));
        if !kept.is_empty() {
            w.push(WaitingFrame {
                index: ctx.index,
                image,
                roi: ctx.roi,
                labelled: Vec::new(),
            });
        }
        Ok(())
    }
    fn resolved(&mut self, chips: Vec<crate::labels::Resolved<()>>) -> Result<(), PipelineError> {
        for r in chips {
            let Some(label) = r.label else { continue };
            self.labelled += 1;
            let w = &mut self.waiting;
            // Frames wait in index order; a chip's frame is still waiting (it had a chip
            // pending until now), unless it was moved on by `MAX_WAITING_BYTES`.
            let Ok(k) = w.frames.binary_search_by_key(&r.seen.frame, |f| f.index) else {
                continue;
            };
            w.frames[k].labelled.push(LabelledChip {
                chip: r.seen.chip,
                labels: label.means(),
                friction_min: label.friction_min.map(|s| s.mean),
                source: ChipSource {
                    log: self.log.to_string(),
                    stamp_ns: r.seen.stamp_ns,
                    x: r.seen.chip.x,
                    y: r.seen.chip.y,
                },
                range_m: r.seen.range_m,
                centre: r.seen.centre,
                truth: self.truth.map(|t| {
                    t.world
                        .region_at(r.seen.centre[0], r.seen.centre[1])
                        .kind
                        .name()
                        .to_string()
                }),
            });
        }
        Ok(())
    }
    fn progress(&mut self, log_s: f64) {
        (self.progress)(log_s)
    }
}

/// Walks `logs` in turn, handing every labelled chip to `sink`, and reports each drive in
/// `report` and in the returned provenance. Stops early (with `report.interrupted`) on `stop`.
fn gather_logs(
    logs: &[String],
    params: &ReplayParams,
    work: Gather,
    report: &mut ReplayReport,
    sink: &mut dyn FnMut(Sample),
    stop: &AtomicBool,
    progress: &mut dyn FnMut(usize, f64),
) -> Result<Vec<ProvenanceEntry>, PipelineError> {
    let mut provenance = Vec::new();
    for (i, log) in logs.iter().enumerate() {
        let mut n_chips = 0usize;
        let (stats, labelled) = gather(
            log,
            params,
            work,
            &mut |s| {
                n_chips += 1;
                sink(s)
            },
            stop,
            &mut |s| progress(i, s),
        )?;
        report.chips_labelled += labelled;
        provenance.push(ProvenanceEntry {
            log: log.clone(),
            added: format!(
                "{:.1} s of log, {} frames used",
                stats.log_seconds, stats.frames_processed
            ),
            n_chips,
        });
        let interrupted = stats.interrupted;
        report.logs.push((log.clone(), stats));
        if interrupted {
            report.interrupted = true;
            break;
        }
    }
    Ok(provenance)
}

impl ReplayReport {
    pub(crate) fn new(extended: bool) -> Self {
        ReplayReport {
            logs: Vec::new(),
            chips_labelled: 0,
            chips_used: 0,
            exemplars: 0,
            fcm_iterations: 0,
            interrupted: false,
            extended,
            selection: None,
            calibration_chips: 0,
        }
    }

    /// With no chip labelled, a diagnosis for each drive that has none yet.
    fn diagnose_no_labels(&mut self, params: &ReplayParams) {
        if self.logs.iter().all(|(_, st)| st.no_labels.is_none()) {
            for (log, st) in self.logs.iter_mut() {
                st.no_labels = Some(format!(
                    "no chip of {log} got a label: did the vehicle drive (≥ {} m/s) over ground the camera saw? Check with `terramem labels LOG --out labels.jsonl` and `terramem inspect LOG`",
                    params.labels_min_speed()
                ));
            }
        }
    }
}

/// Builds a bank from `logs` into `bank_dir`, or extends the bank already there. Ctrl-C
/// (`stop`) leaves the previous bank untouched.
pub fn replay(
    logs: &[String],
    bank_dir: &Path,
    params: &ReplayParams,
    stop: &AtomicBool,
    progress: &mut dyn FnMut(usize, f64),
) -> Result<(Option<ExemplarBank>, ReplayReport), PipelineError> {
    let existing = if bank_dir.join(crate::bank::store::BANK_FILE).exists() {
        Some(ExemplarBank::load(bank_dir).map_err(PipelineError::from)?)
    } else {
        None
    };
    // Extending a bank: its chips must be described as the bank describes them.
    let mut params = params.clone();
    if let Some(bank) = &existing {
        let (config, _) = crate::predict::bank_features(bank).map_err(PipelineError::from)?;
        params.features = config;
    }
    let params = &params;
    let mut reservoir = Reservoir::new(params.max_chips, params.seed);
    let mut report = ReplayReport::new(existing.is_some());
    let work = Gather {
        area: FeatureArea::LabelledChips,
        relight: params.select.is_some() && existing.is_none(),
    };
    let provenance = gather_logs(
        logs,
        params,
        work,
        &mut report,
        &mut |s| reservoir.push(s),
        stop,
        progress,
    )?;
    if report.interrupted {
        return Ok((None, report));
    }
    if reservoir.items.is_empty() {
        // nothing to build from: the drives' diagnoses say why (exit 3 in the CLI)
        report.diagnose_no_labels(params);
        return Ok((None, report));
    }
    let mut items = std::mem::take(&mut reservoir.items);
    let held_out = holdout_mask(&items, params.holdout);
    let mut config = params.features.clone();
    let mut weights = config.weights();
    if let (Some(sel), None) = (&params.select, &existing) {
        let raw = raw_matrix(&items, config.n_features());
        let relit: Vec<Array2<f32>> = (0..RELIGHTS.len())
            .map(|k| {
                let mut m = Array2::<f32>::zeros((items.len(), config.n_features()));
                for (mut row, s) in m.rows_mut().into_iter().zip(&items) {
                    if let Some(r) = s.relit.get(k) {
                        row.iter_mut().zip(r).for_each(|(d, &v)| *d = v);
                    }
                }
                m
            })
            .collect();
        let labels: Vec<ChipLabels> = items.iter().map(|s| s.labels).collect();
        let chosen = select::forward(&raw, &relit, &labels, &held_out, &config, sel, params, stop)?;
        for s in items.iter_mut() {
            s.features = chosen.cols.iter().map(|&c| s.features[c]).collect();
        }
        config = chosen.config.clone();
        weights = chosen.weights.clone();
        report.selection = Some(chosen);
    }
    let rows = items.into_iter().map(TrainingRow::from).collect();
    let chosen = Chosen {
        config,
        weights,
        held_out,
    };
    let bank = build_bank(rows, chosen, existing, provenance, params, &mut report)?;
    Ok((Some(bank), report))
}

/// Walks `logs` into a partial bank (see [`crate::bank::partial`]) of at most `params.max_chips`
/// chips, for a fleet's map step: the chips' raw features under `params.features`, their
/// labels and images, each drive's counts. `None` when stopped.
pub fn replay_partial(
    logs: &[String],
    params: &ReplayParams,
    stop: &AtomicBool,
    progress: &mut dyn FnMut(usize, f64),
) -> Result<(Option<PartialBank>, ReplayReport), PipelineError> {
    let mut partial = PartialBank::new(
        params.features.clone(),
        params.max_chips,
        params.seed,
        params.labels.max_range_m,
    );
    let mut report = ReplayReport::new(false);
    let provenance = gather_logs(
        logs,
        params,
        Gather::default(),
        &mut report,
        &mut |s| partial.offer(TrainingRow::from(s), 1.0),
        stop,
        progress,
    )?;
    if report.interrupted {
        return Ok((None, report));
    }
    for ((log, st), p) in report.logs.iter().zip(&provenance) {
        partial.add_drive(PartialDrive {
            log: log.clone(),
            seconds: st.log_seconds,
            frames: st.frames_processed,
            chips_labelled: p.n_chips as u64,
        });
    }
    partial.finish();
    report.chips_used = partial.rows().len();
    if partial.rows().is_empty() {
        report.diagnose_no_labels(params);
    }
    Ok((Some(partial), report))
}

/// `(n_samples, nf)` raw features of the samples.
fn raw_matrix(items: &[Sample], nf: usize) -> Array2<f32> {
    let mut m = Array2::<f32>::zeros((items.len(), nf));
    for (mut row, s) in m.rows_mut().into_iter().zip(items) {
        for (dst, src) in row.iter_mut().zip(&s.features) {
            *dst = *src;
        }
    }
    m
}

/// Per sample, whether it lies in the last `share` of its drive's time (among the samples
/// of that drive): the held-out part.
pub fn holdout_mask(items: &[Sample], share: f64) -> Vec<bool> {
    holdout_of(&items.iter().map(|s| &s.source).collect::<Vec<_>>(), share)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::features::{FeatureParams, Roi};
    use rand::Rng;

    fn textured(w: u32, h: u32) -> RgbImage {
        let mut rng = Xoshiro256Plus::seed_from_u64(3);
        RgbImage::from_fn(w, h, |x, y| {
            let base = if (x / 37 + y / 29) % 2 == 0 {
                70.0
            } else {
                150.0
            };
            let v = (base + 40.0 * ((x as f32) * 0.11).sin() + rng.gen_range(-25.0..25.0f32))
                .clamp(0.0, 255.0) as u8;
            image::Rgb([v, v / 2 + 40, 255 - v])
        })
    }

    /// However long the chips wait (a long stop), the decoded frames held stay within the
    /// byte budget; the ones moved on keep the labels they had.
    #[test]
    fn waiting_frames_stay_bounded() {
        let frame_bytes = 24 * 24 * 3;
        let cap = 64;
        let mut w = Waiting::new(cap * frame_bytes);
        let labels = ChipLabels {
            resistance: Some(0.1),
            roughness: None,
            friction: None,
        };
        for index in 0..200u64 {
            let labelled = if index % 2 == 0 {
                let b = ChipBox {
                    x: 0,
                    y: 0,
                    w: 24,
                    h: 24,
                };
                vec![LabelledChip {
                    chip: b,
                    labels,
                    friction_min: None,
                    source: ChipSource::default(),
                    range_m: 1.0,
                    centre: [0.0, 0.0],
                    truth: None,
                }]
            } else {
                Vec::new()
            };
            w.push(WaitingFrame {
                index,
                image: RgbImage::new(24, 24),
                roi: Roi::full(24, 24),
                labelled,
            });
            assert!(w.frames.len() <= cap);
            assert_eq!(w.bytes, w.frames.len() * frame_bytes);
        }
        // the frames moved on: the even (labelled) ones are kept for features, in order
        let moved = 200 - cap as u64;
        let done: Vec<u64> = w.done.iter().map(|f| f.index).collect();
        assert_eq!(done, (0..moved).step_by(2).collect::<Vec<_>>());
        assert_eq!(w.frames.front().map(|f| f.index), Some(moved));
        // completion still goes by the oldest pending frame
        w.complete_up_to(Some(moved + 10));
        assert_eq!(w.frames.front().map(|f| f.index), Some(moved + 10));
        w.complete_up_to(None);
        assert!(w.frames.is_empty());
    }

    /// A frame's labelled chips get the features the whole-ROI pass gives them: exactly with
    /// edge suppression off; with it on, Canny sees only the chips' work rectangle, so a chip
    /// may differ where an edge links to one outside it (rare).
    #[test]
    fn labelled_chips_get_the_whole_roi_features() {
        let img = textured(320, 240);
        let roi = Roi::paper_crop(320, 240);
        let meta = ChipSource {
            log: "x".into(),
            stamp_ns: 0,
            x: 0,
            y: 0,
        };
        let labels = ChipLabels {
            resistance: Some(0.1),
            roughness: None,
            friction: None,
        };
        for suppress in [false, true] {
            let config = FeatureParams::new()
                .suppress_edges(suppress)
                .check()
                .unwrap();
            let mut full = FeatureExtractor::new(config.clone());
            let grid = full.extract(&img, roi).unwrap().clone();
            // a block in the middle with holes, as the wheels would label them: its bounding
            // box is a third of the ROI
            let (cx, cy) = (roi.x0 + 2 * 24, roi.y0 + 24);
            let picked: Vec<usize> = (0..grid.len())
                .filter(|&i| {
                    let b = grid.boxes()[i];
                    (cx..cx + 4 * 24).contains(&b.x)
                        && (cy..cy + 3 * 24).contains(&b.y)
                        && i % 4 != 0
                })
                .collect();
            assert!(picked.len() >= 6, "{}", picked.len());
            let frame = WaitingFrame {
                index: 0,
                image: img.clone(),
                roi,
                labelled: picked
                    .iter()
                    .rev()
                    .map(|&i| LabelledChip {
                        chip: grid.boxes()[i],
                        labels,
                        friction_min: None,
                        source: meta.clone(),
                        range_m: 1.0,
                        centre: [0.0, 0.0],
                        truth: None,
                    })
                    .collect(),
            };
            let mut fx = FeatureExtractor::new(config);
            let samples = frame_samples(&mut fx, frame, Gather::default()).unwrap();
            assert_eq!(samples.len(), picked.len());
            let mut same = 0;
            for (s, &i) in samples.iter().zip(&picked) {
                // in (row, column) order, as the picked indices are
                assert_eq!(s.chip, chip_image(&img, grid.boxes()[i]));
                let want = grid.features().row(i).to_vec();
                if s.features == want {
                    same += 1;
                } else {
                    assert!(suppress, "chip {i}: {:?} vs {want:?}", s.features);
                }
            }
            assert!(same * 10 >= picked.len() * 9, "{same} of {}", picked.len());
        }
    }
}
