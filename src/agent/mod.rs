//! The online agent behind `terramem run`: learning while driving. It eats log events in
//! log-time order (camera, IMU, joints, odometry, tf) from any source, one [`Agent::step`] at
//! a time, with no I/O and no clock (the caller measures latency and writes outputs):
//!
//! * every camera frame is predicted through the shared [`FramePredictor`] (the same path as
//!   `eval`), giving each chip's VTI, confidence and known flag (contract section 4);
//! * chips of every `learn_every`-th frame wait in the [`Labeler`] (bounded) until the wheels
//!   cross their ground; a labelled chip goes to a bounded learning queue, of which at most
//!   `learn_per_step` are learnt per step (overflow is dropped and counted, never a
//!   prediction);
//! * a known labelled chip updates its nearest exemplar's tags (running statistics); an
//!   unknown one becomes a candidate, and `promote_count` candidates within the bank's unknown
//!   threshold of each other are promoted to an exemplar (their medoid);
//! * every `refit_every_s` of log time (or `refit_every_labels` labels) the exemplars plus the
//!   recent chips are re-clustered by weighted single-pass FCM ([`ExemplarBank::refit`]),
//!   keeping at most `max_exemplars`;
//! * cold start: without a bank, predictions carry null values and `known: false` until
//!   `cold_start_chips` labelled chips exist, then the first bank is built from them.

pub mod checkpoint;
pub mod output;
pub mod run;

use crate::bank::{
    BankError, BankMeta, BankParams, ChipLabels, ChipSource, ExemplarBank, ProvenanceEntry,
    TrainingRow, TrainingSet,
};
use crate::features::{chip_image, FeatureConfig, FeatureExtractor, Normalization, Roi};
use crate::geometry::Pose2;
use crate::labels::{LabelError, LabelParams, Labeler, Resolved};
use crate::log::{ImageMsg, LogEvent};
use crate::predict::{bank_features, ChipOut, FramePrediction, FramePredictor, Learner};
use image::RgbImage;
use ndarray::{Array2, ArrayView1};
use rand::{RngCore, SeedableRng};
use rand_xoshiro::Xoshiro256Plus;
use serde::Serialize;
use std::collections::VecDeque;
use thiserror::Error;

/// Errors of setting up or running the agent.
#[derive(Debug, Error)]
pub enum AgentError {
    #[error("bank: {0}")]
    Bank(#[from] BankError),
    #[error("prediction: {0}")]
    Predict(#[from] crate::predict::PredictError),
    #[error("labels: {0}")]
    Labels(#[from] LabelError),
    #[error(transparent)]
    Log(#[from] crate::log::LogError),
    #[error("checkpoint: {0}")]
    Checkpoint(#[from] checkpoint::CheckpointError),
    #[error("{what}: {why}")]
    Output { what: String, why: String },
    #[error("bad agent setting: {0}")]
    Setting(&'static str),
    #[error("no bank at {0} and learning is off: nothing to predict with (build one with `terramem replay`, or run with `--learn on`)")]
    NoBank(String),
}

/// Settings of the agent. [`AgentParams::default`] lists every default.
#[derive(Debug, Clone)]
pub struct AgentParams {
    /// Learn from the wheels (false: the bank is frozen, prediction only).
    pub learn: bool,
    /// The bank never holds more exemplars (200).
    pub max_exemplars: usize,
    /// Chips of every n-th frame wait for labels (5, as the paper's replay); every frame is
    /// predicted.
    pub learn_every: u64,
    /// Cold start: the first bank is built once this many labelled chips exist (200).
    pub cold_start_chips: usize,
    /// Cold start: FCM clusters of the first bank (40).
    pub cold_start_clusters: usize,
    /// Unknown labelled chips within the unknown threshold of each other that make an
    /// exemplar (3).
    pub promote_count: usize,
    /// Candidates kept at most; the oldest go first (400).
    pub max_candidates: usize,
    /// Labelled chips waiting to be learnt at most; the oldest are dropped (2000).
    pub learn_queue: usize,
    /// Labelled chips learnt per step at most (64).
    pub learn_per_step: usize,
    /// Recent labelled chips kept for the next refit (400).
    pub recent_chips: usize,
    /// Refit after this much log time (60 s) ...
    pub refit_every_s: f64,
    /// ... or this many learnt labels (1000), whichever comes first.
    pub refit_every_labels: u64,
    /// A full bank with candidates to promote asks for a refit, at most this often (10 s).
    pub min_refit_interval_s: f64,
    /// Refit in a worker thread (true): prediction goes on with the old bank and the
    /// learning queue waits until the new one is swapped in. Off: refits run inside `step`
    /// (deterministic, for tests).
    pub background_refit: bool,
    /// Association settings; `max_pending` bounds the chips waiting for labels (20 000) and
    /// `history_s` the wheel tracks and VTI samples kept (300 s: memory stays flat however
    /// long the drive; a chip gets no label from a crossing more than 5 minutes before it was
    /// seen).
    pub labels: LabelParams,
    /// Feature configuration for a cold start (the default set); a loaded bank brings its own.
    pub features: FeatureConfig,
    /// The model to predict with; the bank's own when `None` (a cold start predicts with
    /// FCM).
    pub learner: Option<Learner>,
    /// Chips farther than this are not predicted nor learnt (m); the bank's range when
    /// `None` ([`crate::pipeline::replay::DEFAULT_MAX_RANGE_M`] for a cold start).
    pub max_range_m: Option<f64>,
    pub seed: u64,
    /// Name recorded as the source of learnt chips.
    pub log_name: String,
    /// The terrain map predictions are fused into ([`crate::predict::fusion`]); `None`: no fusion.
    pub fusion: Option<crate::predict::fusion::MapParams>,
}

impl Default for AgentParams {
    fn default() -> Self {
        Self {
            learn: true,
            max_exemplars: 200,
            learn_every: 5,
            cold_start_chips: 200,
            cold_start_clusters: 40,
            promote_count: 3,
            max_candidates: 400,
            learn_queue: 2000,
            learn_per_step: 64,
            recent_chips: 400,
            refit_every_s: 60.0,
            refit_every_labels: 1000,
            min_refit_interval_s: 10.0,
            background_refit: true,
            labels: LabelParams {
                max_pending: 20_000,
                ..LabelParams::default()
            },
            features: crate::pipeline::replay::ReplayParams::default().features,
            learner: None,
            max_range_m: None,
            seed: 1,
            log_name: String::new(),
            fusion: Some(crate::predict::fusion::MapParams::default()),
        }
    }
}

impl AgentParams {
    fn check(&self) -> Result<(), AgentError> {
        if self.max_exemplars == 0 {
            return Err(AgentError::Setting("max_exemplars cannot be 0"));
        }
        if self.learn_every == 0 {
            return Err(AgentError::Setting("learn_every cannot be 0"));
        }
        if self.promote_count == 0 {
            return Err(AgentError::Setting("promote_count cannot be 0"));
        }
        if self.cold_start_chips == 0 || self.cold_start_clusters == 0 {
            return Err(AgentError::Setting(
                "cold_start_chips and cold_start_clusters cannot be 0",
            ));
        }
        if self.refit_every_s.is_nan() || self.refit_every_s <= 0.0 {
            return Err(AgentError::Setting("refit_every_s must be positive"));
        }
        Ok(())
    }
}

/// The online error is also reported for the chips seen before and after this much of the
/// run (s): learning takes time, and what a robot feels after the first minute matters most.
pub const ONLINE_SPLIT_S: f64 = 60.0;

/// Mean contract errors per VTI (resistance, roughness, friction) and their chip counts.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct OnlineErrors {
    pub error: [Option<f64>; 3],
    pub n: [u64; 3],
}

/// Running sums of the contract's error per VTI.
#[derive(Debug, Clone, Copy, Default)]
struct ErrorSums {
    sum: [f64; 3],
    n: [u64; 3],
}

impl ErrorSums {
    fn summary(&self) -> OnlineErrors {
        OnlineErrors {
            error: self.errors(),
            n: self.n,
        }
    }
    fn add(&mut self, predicted: [Option<f64>; 3], measured: [Option<f64>; 3]) {
        for k in 0..3 {
            if let (Some(p), Some(m)) = (predicted[k], measured[k]) {
                self.sum[k] += crate::vti::relative_error(p, m);
                self.n[k] += 1;
            }
        }
    }
    fn errors(&self) -> [Option<f64>; 3] {
        std::array::from_fn(|k| (self.n[k] > 0).then(|| self.sum[k] / self.n[k] as f64))
    }
}

/// What the agent did so far (all counts since start).
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct AgentStats {
    pub frames: u64,
    pub frames_undecodable: u64,
    pub chips_predicted: u64,
    pub chips_unknown: u64,
    /// Frames predicted before the first bank existed (null values).
    pub frames_without_bank: u64,
    /// Labelled chips that came back from the labeler.
    pub labels_received: u64,
    /// Labelled chips the bank learnt from (tags, candidates or the cold-start build).
    pub labels_learned: u64,
    pub tags_updated: u64,
    pub candidates: u64,
    pub exemplars_added: u64,
    /// Exemplars absorbed by a refit (a new exemplar lies within the unknown threshold).
    pub exemplars_merged: u64,
    /// Exemplars a refit removed with nothing new near them.
    pub exemplars_retired: u64,
    pub refits: u64,
    /// Learning work dropped: labelled chips over the queue bound ...
    pub dropped_labels: u64,
    /// ... candidates pushed out of their bound ...
    pub dropped_candidates: u64,
    /// ... refits put off because the learning queue was backlogged ...
    pub refits_deferred: u64,
    /// ... and refits skipped because the previous one was still running.
    pub refits_skipped: u64,
    /// Learning steps that failed (logged; prediction goes on).
    pub learn_errors: u64,
    /// Log time at which the cold-start bank was built.
    pub bank_built_ns: Option<i64>,
    /// Online error (contract section 5) of the predictions of the chips that got labels,
    /// before learning from them: resistance, roughness, friction, with counts.
    pub online_error: [Option<f64>; 3],
    pub online_n: [u64; 3],
    /// The same over the chips seen in the first [`ONLINE_SPLIT_S`] of the run, and after.
    pub online_early: OnlineErrors,
    pub online_late: OnlineErrors,
    /// The fused values (the terrain map, contract section 4 `fused`) scored the same way.
    pub online_fused: OnlineErrors,
    /// The training-mean baseline on the same chips: the means of the bank the agent
    /// started from (or of its first bank, from a cold start).
    pub online_baseline: OnlineErrors,
    /// Most chips that waited for labels at once.
    pub max_pending: usize,
    /// Exemplars now.
    pub exemplars: usize,
}

impl AgentStats {
    /// All learning work that was dropped.
    pub fn dropped(&self) -> u64 {
        self.dropped_labels + self.dropped_candidates + self.refits_deferred + self.refits_skipped
    }
}

/// One predicted frame.
#[derive(Debug, Clone)]
pub struct FrameOutcome {
    /// The contract's section 4 line.
    pub prediction: FramePrediction,
    /// The decoded frame (for overlays).
    pub image: RgbImage,
    /// Each chip's centre pixel on the flat ground in `odom` (m), where the camera model and
    /// the pose at frame time are known and the pixel lies below the horizon.
    pub ground: Vec<Option<[f64; 2]>>,
    /// base_footprint in `odom` at frame time.
    pub pose: Option<Pose2>,
}

/// What one step did.
#[derive(Debug)]
pub enum StepOutcome {
    /// A proprioceptive (or camera-info, tf) message was taken in.
    Consumed,
    /// A camera frame was predicted.
    Frame(Box<FrameOutcome>),
    /// A camera frame could not be decoded or predicted; counted and skipped.
    Skipped { why: String },
}

/// What waits in the labeler with each chip.
#[derive(Debug, Clone)]
pub struct ChipPayload {
    /// `(n_features,)`: normalised with the bank's normalisation, or raw (cold start).
    pub features: Vec<f32>,
    pub normalised: bool,
    pub chip: RgbImage,
    pub prediction: ChipOut,
}

/// A labelled chip ready to learn from.
#[derive(Debug, Clone)]
struct Labelled {
    /// `(n_features,)`, normalised (raw while warming up).
    features: Vec<f32>,
    chip: RgbImage,
    labels: ChipLabels,
    source: ChipSource,
}

/// A refit running in a worker thread, with the exemplars it started from.
struct RefitJob {
    handle: std::thread::JoinHandle<Result<(ExemplarBank, crate::bank::FitReport), BankError>>,
    old: Vec<Vec<f32>>,
}

/// The agent state machine.
pub struct Agent {
    params: AgentParams,
    bank: Option<ExemplarBank>,
    norm: Option<Normalization>,
    predictor: Option<FramePredictor>,
    /// Feature extractor for frames before the first bank (cold start).
    cold: Option<FeatureExtractor>,
    labeler: Labeler<ChipPayload>,
    map: Option<crate::predict::fusion::TerrainMap>,
    queue: VecDeque<Resolved<ChipPayload>>,
    warmup: Vec<Labelled>,
    candidates: VecDeque<Labelled>,
    recent: VecDeque<Labelled>,
    rng: Xoshiro256Plus,
    stats: AgentStats,
    last_refit_ns: Option<i64>,
    labels_since_refit: u64,
    refit_forced: bool,
    job: Option<RefitJob>,
    now_ns: i64,
    version: u64,
    /// Online errors: all, early, late, fused, baseline.
    online: [ErrorSums; 5],
    /// The training means the baseline predicts (fixed with the first bank).
    baseline: Option<[Option<f64>; 3]>,
    first_frame_ns: Option<i64>,
}

fn labels_of(r: &Resolved<ChipPayload>) -> Option<ChipLabels> {
    r.label.map(|l| ChipLabels {
        resistance: l.resistance.map(|s| s.mean),
        roughness: l.roughness.map(|s| s.mean),
        friction: l.friction.map(|s| s.mean),
    })
}

fn sq_dist(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

impl Agent {
    /// An agent predicting with `bank`, or starting cold when `bank` is `None` (then
    /// `params.learn` must be on).
    pub fn new(
        bank: Option<ExemplarBank>,
        robot: &crate::robot::Robot,
        params: AgentParams,
    ) -> Result<Self, AgentError> {
        params.check()?;
        let mut params = params;
        let (predictor, norm, cold) = match &bank {
            Some(b) => {
                let (learner, labels) = crate::predict::bank_settings(
                    b,
                    params.learner,
                    params.labels,
                    params.max_range_m,
                );
                params.learner = Some(learner);
                params.labels = labels;
                (
                    Some(FramePredictor::new(b, learner)?),
                    Some(bank_features(b)?.1),
                    None,
                )
            }
            None => {
                if !params.learn {
                    return Err(AgentError::NoBank("(none given)".into()));
                }
                params.labels.max_range_m = params
                    .max_range_m
                    .unwrap_or(crate::pipeline::replay::DEFAULT_MAX_RANGE_M);
                if params.learner == Some(Learner::Tree) {
                    return Err(AgentError::Setting(
                        "a cold start has no decision tree: use --learner fcm",
                    ));
                }
                (
                    None,
                    None,
                    Some(FeatureExtractor::new(params.features.clone())),
                )
            }
        };
        let stats = AgentStats {
            exemplars: bank.as_ref().map_or(0, |b| b.exemplars().len()),
            ..Default::default()
        };
        let baseline = bank.as_ref().map(|b| b.training_means());
        Ok(Self {
            labeler: Labeler::new(robot, params.labels)?,
            map: params.fusion.map(crate::predict::fusion::TerrainMap::new),
            rng: Xoshiro256Plus::seed_from_u64(params.seed ^ 0xa6e7_0001),
            params,
            bank,
            norm,
            predictor,
            cold,
            queue: VecDeque::new(),
            warmup: Vec::new(),
            candidates: VecDeque::new(),
            recent: VecDeque::new(),
            stats,
            last_refit_ns: None,
            labels_since_refit: 0,
            refit_forced: false,
            job: None,
            now_ns: i64::MIN,
            version: 0,
            online: [ErrorSums::default(); 5],
            baseline,
            first_frame_ns: None,
        })
    }

    /// The bank now (`None` before the cold-start bank is built).
    pub fn bank(&self) -> Option<&ExemplarBank> {
        self.bank.as_ref()
    }
    /// Takes the bank out.
    pub fn into_bank(self) -> Option<ExemplarBank> {
        self.bank
    }
    pub fn stats(&self) -> &AgentStats {
        &self.stats
    }
    pub fn params(&self) -> &AgentParams {
        &self.params
    }
    /// Grows by one whenever the bank changes (for checkpoints).
    pub fn bank_version(&self) -> u64 {
        self.version
    }
    /// Latest log time seen (ns).
    pub fn now_ns(&self) -> i64 {
        self.now_ns
    }
    /// Chips waiting for their ground to be crossed.
    pub fn pending(&self) -> usize {
        self.labeler.pending()
    }
    /// Labelled chips waiting to be learnt.
    pub fn queued(&self) -> usize {
        self.queue.len()
    }
    /// The labeler's own counters.
    pub fn label_stats(&self) -> crate::labels::LabelStats {
        self.labeler.stats()
    }
    /// Why no chip got a label although the vehicle drove ([`Labeler::diagnosis`]).
    pub fn no_labels(&self) -> Option<String> {
        self.labeler.diagnosis()
    }
    /// Where the camera's mounting came from.
    pub fn camera_source(&self) -> &crate::labels::CameraSource {
        self.labeler.camera_source()
    }
    /// The terrain map the predictions are fused into (`None` with fusion off).
    pub fn map(&self) -> Option<&crate::predict::fusion::TerrainMap> {
        self.map.as_ref()
    }

    /// Takes one log event.
    pub fn step(&mut self, event: LogEvent) -> StepOutcome {
        self.now_ns = self.now_ns.max(event.t_ns());
        match event {
            LogEvent::Image(msg) => self.frame(&msg),
            other => {
                self.labeler.push(&other);
                StepOutcome::Consumed
            }
        }
    }

    fn frame(&mut self, msg: &ImageMsg) -> StepOutcome {
        self.first_frame_ns.get_or_insert(msg.t_ns);
        let index = self.stats.frames;
        self.stats.frames += 1;
        let image = match msg.decode() {
            Ok(img) => img,
            Err(e) => {
                self.stats.frames_undecodable += 1;
                return StepOutcome::Skipped { why: e.to_string() };
            }
        };
        let (width, height) = image.dimensions();
        self.labeler.set_image_frame(&msg.frame_id);
        let roi = self.labeler.roi(width, height);
        let predicted = match (&self.bank, self.predictor.as_mut()) {
            (Some(bank), Some(p)) => p
                .predict(bank, &image, roi, msg.t_ns, index)
                .map(|pred| (pred, p.features().clone(), true))
                .map_err(|e| e.to_string()),
            _ => self.cold_frame(&image, roi, msg.t_ns, index),
        };
        let (mut prediction, features, normalised) = match predicted {
            Ok(x) => x,
            Err(why) => {
                self.stats.frames_undecodable += 1;
                return StepOutcome::Skipped { why };
            }
        };
        if !normalised {
            self.stats.frames_without_bank += 1;
        }
        if let Some(map) = self.map.as_mut() {
            crate::predict::fusion::fuse_frame(map, &self.labeler, msg.t_ns, &mut prediction);
        }
        self.stats.chips_predicted += prediction.chips.len() as u64;
        self.stats.chips_unknown += prediction.chips.iter().filter(|c| !c.known).count() as u64;
        let pose = self.labeler.pose_at(msg.t_ns);
        let camera = self
            .labeler
            .camera()
            .filter(|c| c.width() == width && c.height() == height);
        let ground = prediction
            .chips
            .iter()
            .map(|c| {
                let (cam, pose) = (camera?, pose?);
                let u = f64::from(c.x) + f64::from(c.w) / 2.0;
                let v = f64::from(c.y) + f64::from(c.h) / 2.0;
                let p = pose.transform_point(cam.pixel_to_ground(u, v)?);
                Some([p.x, p.y])
            })
            .collect();
        if self.params.learn {
            if index.is_multiple_of(self.params.learn_every) {
                let chips = prediction.chips.iter().enumerate().map(|(i, c)| {
                    let f = features.row(i).to_vec();
                    (
                        c.chip(),
                        ChipPayload {
                            features: f,
                            normalised,
                            chip: chip_image(&image, c.chip()),
                            prediction: *c,
                        },
                    )
                });
                self.labeler.add_frame(index, msg.t_ns, chips);
                self.stats.max_pending = self.stats.max_pending.max(self.labeler.pending());
                let resolved = self.labeler.pop_resolved();
                self.enqueue(resolved);
            }
            self.learn(self.params.learn_per_step);
        }
        StepOutcome::Frame(Box::new(FrameOutcome {
            prediction,
            image,
            ground,
            pose,
        }))
    }

    /// A frame before the first bank: features only, values null, every chip unknown.
    #[allow(clippy::type_complexity)]
    fn cold_frame(
        &mut self,
        image: &RgbImage,
        roi: Roi,
        stamp_ns: i64,
        index: u64,
    ) -> Result<(FramePrediction, Array2<f32>, bool), String> {
        let fx = self
            .cold
            .get_or_insert_with(|| FeatureExtractor::new(self.params.features.clone()));
        let grid = fx.extract(image, roi).map_err(|e| e.to_string())?;
        let chips = grid
            .boxes()
            .iter()
            .map(|b| ChipOut {
                x: b.x,
                y: b.y,
                w: b.w,
                h: b.h,
                resistance: None,
                roughness: None,
                friction: None,
                confidence: 0.0,
                exemplar: 0,
                known: false,
                fused: None,
            })
            .collect();
        Ok((
            FramePrediction {
                stamp_ns,
                frame: index,
                width: image.width(),
                height: image.height(),
                chips,
            },
            grid.features().clone(),
            false,
        ))
    }

    fn enqueue(&mut self, resolved: Vec<Resolved<ChipPayload>>) {
        for r in resolved {
            if r.label.is_none() {
                continue;
            }
            self.stats.labels_received += 1;
            if self.queue.len() >= self.params.learn_queue {
                self.queue.pop_front();
                self.stats.dropped_labels += 1;
            }
            self.queue.push_back(r);
        }
    }

    /// Learns from at most `budget` queued chips, then refits if due. While a background
    /// refit runs, the queue waits (the refit would overwrite what is learnt meanwhile).
    fn learn(&mut self, budget: usize) {
        self.poll_refit(false);
        if self.job.is_none() {
            for _ in 0..budget {
                let Some(r) = self.queue.pop_front() else {
                    break;
                };
                self.learn_one(r);
            }
        }
        self.maybe_refit();
    }

    fn learn_one(&mut self, r: Resolved<ChipPayload>) {
        let Some(labels) = labels_of(&r) else { return };
        let source = ChipSource {
            log: self.params.log_name.clone(),
            stamp_ns: r.seen.stamp_ns,
            x: r.seen.chip.x,
            y: r.seen.chip.y,
        };
        let mut features = r.payload.features;
        if !r.payload.normalised {
            if let Some(norm) = &self.norm {
                let n = features.len();
                let ok = ndarray::ArrayViewMut2::from_shape((1, n), &mut features[..])
                    .ok()
                    .is_some_and(|a| norm.apply(a).is_ok());
                if !ok {
                    self.stats.learn_errors += 1;
                    return;
                }
            }
        }
        let chip = Labelled {
            features,
            chip: r.payload.chip,
            labels,
            source,
        };
        self.stats.labels_learned += 1;
        self.labels_since_refit += 1;
        let Some(bank) = self.bank.as_mut() else {
            self.warmup.push(chip);
            if self.warmup.len() >= self.params.cold_start_chips {
                self.build_first_bank();
            }
            return;
        };
        let p = bank.predict(ArrayView1::from(&chip.features));
        // Online error of what was predicted when the chip was seen.
        let pred = &r.payload.prediction;
        let predicted = [pred.resistance, pred.roughness, pred.friction];
        let measured = [labels.resistance, labels.roughness, labels.friction];
        let fused = pred
            .fused
            .map_or([None; 3], |f| [f.resistance, f.roughness, f.friction]);
        let since_s = self
            .first_frame_ns
            .map_or(0.0, |t0| (r.seen.stamp_ns - t0) as f64 * 1e-9);
        self.online[0].add(predicted, measured);
        self.online[if since_s < ONLINE_SPLIT_S { 1 } else { 2 }].add(predicted, measured);
        self.online[3].add(fused, measured);
        let baseline = *self.baseline.get_or_insert_with(|| bank.training_means());
        self.online[4].add(baseline, measured);
        self.stats.online_baseline = self.online[4].summary();
        self.stats.online_error = self.online[0].errors();
        self.stats.online_n = self.online[0].n;
        self.stats.online_early = self.online[1].summary();
        self.stats.online_late = self.online[2].summary();
        self.stats.online_fused = self.online[3].summary();
        if p.known {
            match bank.update_tags(p.exemplar, &labels) {
                Ok(()) => {
                    self.stats.tags_updated += 1;
                    self.version += 1;
                }
                Err(e) => {
                    tracing::warn!("tag update failed: {e}");
                    self.stats.learn_errors += 1;
                }
            }
        } else {
            self.candidate(chip.clone());
        }
        if self.recent.len() >= self.params.recent_chips {
            self.recent.pop_front();
        }
        self.recent.push_back(chip);
    }

    /// An unknown labelled chip: promoted with its near neighbours once there are enough.
    fn candidate(&mut self, chip: Labelled) {
        self.stats.candidates += 1;
        let Some(bank) = self.bank.as_mut() else {
            return;
        };
        let t = bank.unknown_threshold();
        let t2 = t * t;
        let near: Vec<usize> = self
            .candidates
            .iter()
            .enumerate()
            .filter(|(_, c)| sq_dist(&c.features, &chip.features) <= t2)
            .map(|(i, _)| i)
            .collect();
        if near.len() + 1 < self.params.promote_count {
            if self.candidates.len() >= self.params.max_candidates {
                self.candidates.pop_front();
                self.stats.dropped_candidates += 1;
            }
            self.candidates.push_back(chip);
            return;
        }
        if bank.exemplars().len() >= self.params.max_exemplars {
            // Full: the group goes to the next refit, which decides what to keep.
            for &i in near.iter().rev() {
                if let Some(c) = self.candidates.remove(i) {
                    self.recent.push_back(c);
                }
            }
            self.refit_forced = true;
            return;
        }
        let mut group: Vec<Labelled> = near
            .iter()
            .rev()
            .filter_map(|&i| self.candidates.remove(i))
            .collect();
        group.push(chip);
        // The medoid stands for the group.
        let medoid = (0..group.len())
            .min_by(|&a, &b| {
                let sa: f32 = group
                    .iter()
                    .map(|g| sq_dist(&g.features, &group[a].features))
                    .sum();
                let sb: f32 = group
                    .iter()
                    .map(|g| sq_dist(&g.features, &group[b].features))
                    .sum();
                sa.total_cmp(&sb)
            })
            .unwrap_or(0);
        let m = group.swap_remove(medoid);
        match bank.add_exemplar(ArrayView1::from(&m.features), m.chip, &m.labels, m.source) {
            Ok(idx) => {
                for g in &group {
                    if let Err(e) = bank.update_tags(idx, &g.labels) {
                        tracing::warn!("tag update failed: {e}");
                        self.stats.learn_errors += 1;
                    }
                }
                self.stats.exemplars_added += 1;
                self.stats.exemplars = bank.exemplars().len();
                self.version += 1;
                tracing::info!(
                    exemplar = idx,
                    chips = group.len() + 1,
                    exemplars = bank.exemplars().len(),
                    "exemplar added"
                );
            }
            Err(e) => {
                tracing::warn!("promoting a candidate failed: {e}");
                self.stats.learn_errors += 1;
            }
        }
    }

    fn build_first_bank(&mut self) {
        let chips = std::mem::take(&mut self.warmup);
        let n = chips.len();
        let nf = self.params.features.n_features();
        if n == 0 {
            return;
        }
        let rows = chips
            .into_iter()
            .map(|c| TrainingRow {
                features: c.features,
                chip: c.chip,
                labels: c.labels,
                source: c.source,
                truth: None,
            })
            .collect();
        let weights = self.params.features.weights();
        let Ok((training, norm)) = TrainingSet::from_rows(rows, nf, None, weights) else {
            self.stats.learn_errors += 1;
            return;
        };
        let meta = BankMeta {
            feature_config: self.params.features.clone(),
            normalization: norm.clone(),
            provenance: vec![ProvenanceEntry {
                log: self.params.log_name.clone(),
                added: "terramem run: cold start".into(),
                n_chips: n,
            }],
        };
        let clusters = self
            .params
            .cold_start_clusters
            .min(self.params.max_exemplars);
        let params = BankParams::new(clusters)
            .with_seed(self.params.seed)
            .with_max_range(self.params.labels.max_range_m);
        let built = ExemplarBank::build(&training, &params, meta).and_then(|bank| {
            let p = FramePredictor::new(&bank, Learner::Fcm)
                .map_err(|e| BankError::Tree(e.to_string()))?;
            Ok((bank, p))
        });
        match built {
            Ok((bank, predictor)) => {
                self.stats.exemplars_added += bank.exemplars().len() as u64;
                self.stats.exemplars = bank.exemplars().len();
                self.stats.bank_built_ns = Some(self.now_ns);
                tracing::info!(
                    chips = n,
                    exemplars = bank.exemplars().len(),
                    "cold start: first bank built"
                );
                self.bank = Some(bank);
                self.norm = Some(norm);
                self.predictor = Some(predictor);
                self.cold = None;
                self.last_refit_ns = Some(self.now_ns);
                self.labels_since_refit = 0;
                self.version += 1;
            }
            Err(e) => {
                tracing::warn!("cold start: building the first bank failed: {e}");
                self.stats.learn_errors += 1;
            }
        }
    }

    fn maybe_refit(&mut self) {
        if self.bank.is_none() || self.recent.is_empty() {
            return;
        }
        let last = *self.last_refit_ns.get_or_insert(self.now_ns);
        let since_s = (self.now_ns - last) as f64 * 1e-9;
        let due = (self.refit_forced && since_s >= self.params.min_refit_interval_s)
            || since_s >= self.params.refit_every_s
            || self.labels_since_refit >= self.params.refit_every_labels;
        if !due {
            return;
        }
        if self.job.is_some() {
            // The previous refit is still running: this one is skipped.
            self.stats.refits_skipped += 1;
            self.last_refit_ns = Some(self.now_ns);
            return;
        }
        if self.queue.len() > self.params.learn_per_step {
            // Learning is behind: labelled chips come first, the refit waits.
            self.stats.refits_deferred += 1;
            return;
        }
        self.start_refit();
    }

    /// Re-clusters the exemplars and the recent chips: in a worker thread with
    /// `background_refit` (swapped in by a later step once done), else right now.
    fn start_refit(&mut self) {
        let Some(bank) = self.bank.as_ref() else {
            return;
        };
        let rows = self
            .recent
            .drain(..)
            .map(|c| TrainingRow {
                features: c.features,
                chip: c.chip,
                labels: c.labels,
                source: c.source,
                truth: None,
            })
            .collect();
        let Ok(training) = TrainingSet::from_normalised_rows(rows, bank.n_features()) else {
            self.stats.learn_errors += 1;
            return;
        };
        let old: Vec<Vec<f32>> = bank
            .exemplars()
            .iter()
            .map(|e| e.features.clone())
            .collect();
        let target = self
            .params
            .max_exemplars
            .min(old.len().max(self.params.cold_start_clusters));
        let mut next = bank.clone();
        let mut rng = Xoshiro256Plus::seed_from_u64(self.rng.next_u64());
        let work = move || {
            next.refit(&training, target, &mut rng)
                .map(|report| (next, report))
        };
        self.last_refit_ns = Some(self.now_ns);
        self.labels_since_refit = 0;
        self.refit_forced = false;
        if self.params.background_refit {
            match std::thread::Builder::new()
                .name("terramem-refit".into())
                .spawn(work)
            {
                Ok(handle) => self.job = Some(RefitJob { handle, old }),
                Err(e) => {
                    tracing::warn!("cannot start a refit thread: {e}");
                    self.stats.learn_errors += 1;
                }
            }
        } else {
            let result = work();
            self.apply_refit(old, result);
        }
    }

    /// Swaps in a finished background refit (`wait`: wait for it).
    fn poll_refit(&mut self, wait: bool) {
        let done = self
            .job
            .as_ref()
            .is_some_and(|j| wait || j.handle.is_finished());
        if !done {
            return;
        }
        let Some(job) = self.job.take() else { return };
        match job.handle.join() {
            Ok(result) => self.apply_refit(job.old, result),
            Err(_) => {
                tracing::warn!("the refit thread panicked; bank kept as it was");
                self.stats.learn_errors += 1;
            }
        }
    }

    fn apply_refit(
        &mut self,
        old: Vec<Vec<f32>>,
        result: Result<(ExemplarBank, crate::bank::FitReport), BankError>,
    ) {
        match result {
            Ok((bank, report)) => {
                let t2 = bank.unknown_threshold().powi(2);
                let new = bank.exemplars();
                let (mut merged, mut retired) = (0u64, 0u64);
                for (i, o) in old.iter().enumerate() {
                    if new.iter().any(|e| e.features == *o) {
                        continue;
                    }
                    let d2 = new
                        .iter()
                        .map(|e| sq_dist(&e.features, o))
                        .fold(f32::INFINITY, f32::min);
                    if d2 <= t2 {
                        merged += 1;
                        tracing::debug!(exemplar = i, "exemplar merged");
                    } else {
                        retired += 1;
                        tracing::debug!(exemplar = i, "exemplar retired");
                    }
                }
                let added = new.iter().filter(|e| !old.contains(&e.features)).count() as u64;
                self.stats.exemplars_merged += merged;
                self.stats.exemplars_retired += retired;
                self.stats.exemplars_added += added;
                self.stats.refits += 1;
                self.stats.exemplars = new.len();
                tracing::info!(
                    exemplars = new.len(),
                    added,
                    merged,
                    retired,
                    iterations = report.n_iterations,
                    "bank refitted"
                );
                self.bank = Some(bank);
                self.version += 1;
            }
            Err(e) => {
                tracing::warn!("refit failed, bank kept as it was: {e}");
                self.stats.learn_errors += 1;
            }
        }
    }

    /// Ends the input: resolves every waiting chip, learns everything queued (no budget: no
    /// frame waits any more), builds the cold-start bank from what there is (at least
    /// `promote_count` chips), and refits once if anything was learnt since the last refit.
    pub fn finish(&mut self) {
        if !self.params.learn {
            return;
        }
        let resolved = self.labeler.finish();
        self.enqueue(resolved);
        self.poll_refit(true);
        while !self.queue.is_empty() {
            self.learn(usize::MAX);
            self.poll_refit(true);
        }
        if self.bank.is_none() && self.warmup.len() >= self.params.promote_count.max(2) {
            self.build_first_bank();
        }
        if !self.recent.is_empty() {
            self.start_refit();
            self.poll_refit(true);
        }
    }
}
