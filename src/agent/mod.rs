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
pub mod drive;
pub mod output;
pub mod run;

pub mod dispute;
mod learn;
use crate::bank::{BankError, ChipLabels, ChipSource, ExemplarBank, TrainingRow};
use crate::features::{chip_image, FeatureConfig, FeatureExtractor, Normalization, Roi};
use crate::geometry::Pose2;
use crate::labels::{LabelError, LabelParams, Labeler, Resolved};
use crate::pipeline::drive::FrameCtx;
use crate::predict::{bank_features, ChipOut, FramePrediction, FramePredictor, Learner};
use image::RgbImage;
use ndarray::Array2;
use rand::SeedableRng;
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
    /// What the caller's [`drive::Observer`] did around the agent failed.
    #[error(transparent)]
    Observer(Box<dyn std::error::Error + Send + Sync>),
    #[error("bad agent setting: {0}")]
    Setting(&'static str),
    #[error("no bank at {0} and learning is off: nothing to predict with (build one with `terramem replay`, or run with `--learn on`)")]
    NoBank(String),
}

/// Where the agent's refits run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Refit {
    /// In a worker thread: prediction goes on with the old bank and the learning queue waits
    /// until the new one is swapped in, which is when the thread happens to finish (so the
    /// online figures move a little from run to run).
    #[default]
    Background,
    /// Inside the step that asks for it: the run is the same every time (tests, `paper`,
    /// the learning curve).
    Sync,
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
    /// Recent labelled chips kept for the next refit (400). More brings an agent learning
    /// from an empty bank closer to `replay` of the same drives (4000: within 1.16 / 1.39 /
    /// 1.27× of replay over 60 s drives, against 1.43 / 1.53 / 1.37× with 400, by `terramem
    /// paper --seconds 60`) but costs an agent that starts from a trained bank (the demo's
    /// online run: 16.7 / 17.3 / 18.1 % against 13.5 / 15.9 / 14.7 %).
    pub recent_chips: usize,
    /// Refit after this much log time (60 s) ...
    pub refit_every_s: f64,
    /// ... or this many learnt labels (1000), whichever comes first.
    pub refit_every_labels: u64,
    /// A full bank with candidates to promote asks for a refit, at most this often (10 s).
    pub min_refit_interval_s: f64,
    /// Where refits run ([`Refit::Background`] on a robot; [`Refit::Sync`] for figures that
    /// repeat).
    pub refit: Refit,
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
    /// `None` ([`crate::labels::DEFAULT_MAX_RANGE_M`] for a cold start).
    pub max_range_m: Option<f64>,
    pub seed: u64,
    /// Name recorded as the source of learnt chips.
    pub log_name: String,
    /// The terrain map predictions are fused into ([`crate::predict::fusion`]); `None`: no fusion.
    pub fusion: Option<crate::predict::fusion::MapParams>,
    /// Dispute exemplars whose tags this drive's labels contradict, re-tag them at once and
    /// report their chips unknown until the new tags are confirmed ([`dispute`]; true).
    pub disputes: bool,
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
            refit: Refit::Background,
            labels: LabelParams {
                max_pending: 20_000,
                ..LabelParams::default()
            },
            features: FeatureConfig::default(),
            learner: None,
            max_range_m: None,
            seed: 1,
            log_name: String::new(),
            fusion: Some(crate::predict::fusion::MapParams::default()),
            disputes: true,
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

/// The first spans of a run over which the online error is also reported (s): how fast the
/// agent adapts to ground its bank lacks.
pub const ONLINE_FIRST_S: [f64; 3] = [10.0, 30.0, 60.0];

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
    /// The same over the chips seen in the first 10, 30 and 60 s ([`ONLINE_FIRST_S`]).
    pub online_first: [OnlineErrors; 3],
    /// The fused values (the terrain map, contract section 4 `fused`) scored the same way.
    pub online_fused: OnlineErrors,
    /// The training-mean baseline on the same chips: the means of the bank the agent
    /// started from (or of its first bank, from a cold start).
    pub online_baseline: OnlineErrors,
    /// Times an exemplar became disputed (its chips' labels in this drive disagreed with its
    /// tags beyond their spread: see [`dispute`]) ...
    pub disputes: u64,
    /// ... tags re-learnt at once from this drive's labels ...
    pub retags: u64,
    /// ... and chips predicted while their exemplar was disputed (reported unknown).
    pub chips_disputed: u64,
    /// Exemplars disputed now.
    pub disputed_exemplars: usize,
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

/// What the agent made of a frame.
#[derive(Debug)]
pub enum StepOutcome {
    /// A camera frame was predicted.
    Frame(Box<FrameOutcome>),
    /// A camera frame could not be predicted; counted and skipped.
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
    /// The lower bound of friction where the wheels did not slip (friction label missing).
    friction_min: Option<f64>,
    source: ChipSource,
}

impl From<Labelled> for TrainingRow {
    fn from(c: Labelled) -> Self {
        TrainingRow {
            features: c.features,
            chip: c.chip,
            labels: c.labels,
            source: c.source,
            truth: None,
            weight: 1.0,
            friction_min: c.friction_min,
        }
    }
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
    /// Online errors over the first [`ONLINE_FIRST_S`] of the run.
    online_first: [ErrorSums; 3],
    /// The training means the baseline predicts (fixed with the first bank).
    baseline: Option<[Option<f64>; 3]>,
    first_frame_ns: Option<i64>,
    disputes: dispute::Disputes,
}

fn labels_of(r: &Resolved<ChipPayload>) -> Option<ChipLabels> {
    r.label.map(|l| l.means())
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
                    .unwrap_or(crate::labels::DEFAULT_MAX_RANGE_M);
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
            online_first: [ErrorSums::default(); 3],
            baseline,
            first_frame_ns: None,
            disputes: dispute::Disputes::default(),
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

    /// Log time went on to `t_ns` (every event, before the labeler takes it).
    fn see(&mut self, t_ns: i64) {
        self.now_ns = self.now_ns.max(t_ns);
    }

    /// A camera frame that did not decode: counted and skipped.
    fn skip_frame(&mut self, stamp_ns: i64) {
        self.first_frame_ns.get_or_insert(stamp_ns);
        self.stats.frames += 1;
        self.stats.frames_undecodable += 1;
    }

    /// Predicts a decoded frame (the drive loop set the labeler's image frame and size) and,
    /// on every `learn_every`-th frame, hands its chips to the labeler to wait for the wheels.
    fn frame(&mut self, image: RgbImage, ctx: FrameCtx) -> StepOutcome {
        self.first_frame_ns.get_or_insert(ctx.stamp_ns);
        let index = ctx.index;
        self.stats.frames += 1;
        let (width, height) = (ctx.width, ctx.height);
        let (roi, stamp_ns) = (ctx.roi, ctx.stamp_ns);
        let predicted = match (&self.bank, self.predictor.as_mut()) {
            (Some(bank), Some(p)) => p
                .predict(bank, &image, roi, stamp_ns, index)
                .map(|pred| (pred, p.features().clone(), true))
                .map_err(|e| e.to_string()),
            _ => self.cold_frame(&image, roi, stamp_ns, index),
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
        if normalised {
            self.mark_disputed(&mut prediction);
        }
        if let Some(map) = self.map.as_mut() {
            crate::predict::fusion::fuse_frame(map, &self.labeler, stamp_ns, &mut prediction);
        }
        self.stats.chips_predicted += prediction.chips.len() as u64;
        self.stats.chips_unknown += prediction.chips.iter().filter(|c| !c.known).count() as u64;
        let pose = self.labeler.pose_at(stamp_ns);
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
        if self.params.learn && index.is_multiple_of(self.params.learn_every) {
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
            self.labeler.add_frame(index, stamp_ns, chips);
            self.stats.max_pending = self.stats.max_pending.max(self.labeler.pending());
        }
        StepOutcome::Frame(Box::new(FrameOutcome {
            prediction,
            image,
            ground,
            pose,
        }))
    }

    /// Chips the wheels resolved, after each frame: queued, and a step's worth learnt.
    fn take_resolved(&mut self, chips: Vec<Resolved<ChipPayload>>) {
        if !self.params.learn {
            return;
        }
        self.enqueue(chips);
        self.learn(self.params.learn_per_step);
    }

    /// Chips whose exemplar is disputed are reported unknown (reason `disputed`), their
    /// confidence scaled by `0.5 / excess` (< 0.5), as a chip far from its exemplar is.
    fn mark_disputed(&mut self, prediction: &mut FramePrediction) {
        if self.disputes.n_disputed() == 0 {
            return;
        }
        for c in prediction.chips.iter_mut() {
            if c.known && self.disputes.is_disputed(c.exemplar) {
                c.known = false;
                c.reason = Some(crate::predict::UnknownReason::Disputed);
                c.confidence *= 0.5 / self.disputes.excess(c.exemplar);
                self.stats.chips_disputed += 1;
            }
        }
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
                vti: crate::vti::Vti {
                    resistance: None,
                    roughness: None,
                    friction: None,
                },
                confidence: 0.0,
                exemplar: 0,
                known: false,
                reason: Some(crate::predict::UnknownReason::NoBank),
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
