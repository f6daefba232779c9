//! The exemplar bank (Karlson & Witus, section II.C): fuzzy c-means over the training chips'
//! features, every centre moved to its nearest real chip (the exemplar), memberships recomputed
//! from the exemplars, and each exemplar tagged with the VTI (resistance, roughness, friction)
//! of the chips assigned to it. Predicts VTI for new chips, flags chips too far from every
//! exemplar as unknown, takes online updates, and is stored in a directory (see [`store`]).
//!
//! One code path ([`ExemplarBank::build`] and [`ExemplarBank::refit`] both go through it)
//! clusters a *pool* of weighted items: training chips (weight 1, one label each) or old
//! exemplars (weight = the chips they stand for, their tag statistics), as in single-pass FCM.

pub mod fcm;
mod fcm_params;
pub mod levels;
pub mod store;

use crate::features::{FeatureConfig, Normalization};
use image::RgbImage;
use ndarray::{Array2, ArrayView1, ArrayView2};
use rand::RngCore;
use rand_xoshiro::Xoshiro256Plus;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use thiserror::Error;

use crate::vti::relative_error;
use fcm::{lane_dot, memberships_from_d2, sq_dist, FcmError, FcmParams};
use levels::{LevelTables, TreeModel};
pub use store::{save_bank, BANK_FORMAT_VERSION};

/// Which model gives the VTI values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Learner {
    /// Fuzzy c-means exemplars (the paper's method).
    #[default]
    Fcm,
    /// A decision tree over the chip features predicting VTI levels.
    Tree,
}

/// Label values kept per exemplar and VTI (the most recent), from which its tag's robust value
/// is the median.
pub const TAG_SAMPLES: usize = 64;

/// The VTI labels of one chip; `None` where nothing was measured.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ChipLabels {
    /// Rolling-resistance coefficient C_rr (no unit).
    pub resistance: Option<f64>,
    /// Vertical disturbance per unit speed ρ (1/s).
    pub roughness: Option<f64>,
    /// Peak friction coefficient μ (no unit).
    pub friction: Option<f64>,
}

/// Where a chip came from.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ChipSource {
    /// The log (drive) it was cut from.
    pub log: String,
    /// Log time of the frame, ns.
    pub stamp_ns: i64,
    /// Top-left pixel of the chip in the frame as logged.
    pub x: u32,
    pub y: u32,
}

/// Chips to build a bank from. All four fields have one entry per chip.
#[derive(Clone, Debug, Default)]
pub struct TrainingSet {
    /// `(n_chips, n_features)`, already normalised.
    pub features: Array2<f32>,
    /// `(n_chips,)` chip images.
    pub chips: Vec<RgbImage>,
    /// `(n_chips,)`
    pub labels: Vec<ChipLabels>,
    /// `(n_chips,)`
    pub sources: Vec<ChipSource>,
    /// `(n_chips,)` or empty: each chip's ground-truth class where one is known (the
    /// simulator's terrain kind), kept per exemplar as a histogram for diagnosis.
    pub truth: Vec<Option<String>>,
}

/// One labelled chip as gathered, its features raw (not normalised).
#[derive(Clone, Debug)]
pub struct TrainingRow {
    /// `(n_features,)`
    pub features: Vec<f32>,
    pub chip: RgbImage,
    pub labels: ChipLabels,
    pub source: ChipSource,
    /// The ground-truth class, where one is known.
    pub truth: Option<String>,
}

impl TrainingSet {
    /// The training set of `rows` (each of `n_features` raw features), normalised by `norm`,
    /// or, when `norm` is `None`, by a normalisation fitted on the rows with `weights`. Returns
    /// the normalisation used with it: the bank keeps it, to describe new chips the same way.
    /// This is how every bank's chips are prepared (`replay`, the agent's first bank).
    pub fn from_rows(
        rows: Vec<TrainingRow>,
        n_features: usize,
        norm: Option<Normalization>,
        weights: Vec<f32>,
    ) -> Result<(TrainingSet, Normalization), BankError> {
        let mut set = Self::from_normalised_rows(rows, n_features)?;
        let norm =
            norm.unwrap_or_else(|| Normalization::fit(set.features.view()).with_weights(weights));
        norm.apply(set.features.view_mut())
            .map_err(|_| BankError::FeatureLength {
                got: n_features,
                expected: norm.mean.len(),
            })?;
        Ok((set, norm))
    }

    /// The training set of `rows` whose features are normalised already (the agent's refits,
    /// from chips it described with its bank's normalisation).
    pub fn from_normalised_rows(
        rows: Vec<TrainingRow>,
        n_features: usize,
    ) -> Result<TrainingSet, BankError> {
        let mut features = Array2::<f32>::zeros((rows.len(), n_features));
        for (mut row, r) in features.rows_mut().into_iter().zip(&rows) {
            if r.features.len() != n_features {
                return Err(BankError::FeatureLength {
                    got: r.features.len(),
                    expected: n_features,
                });
            }
            row.iter_mut().zip(&r.features).for_each(|(d, s)| *d = *s);
        }
        let any_truth = rows.iter().any(|r| r.truth.is_some());
        let mut set = TrainingSet {
            features,
            chips: Vec::with_capacity(rows.len()),
            labels: Vec::with_capacity(rows.len()),
            sources: Vec::with_capacity(rows.len()),
            truth: Vec::new(),
        };
        for r in rows {
            set.chips.push(r.chip);
            set.labels.push(r.labels);
            set.sources.push(r.source);
            if any_truth {
                set.truth.push(r.truth);
            }
        }
        Ok(set)
    }

    /// Number of chips.
    pub fn len(&self) -> usize {
        self.features.nrows()
    }

    /// Whether there are no chips.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The chips at `idx`, in that order.
    pub fn subset(&self, idx: &[usize]) -> TrainingSet {
        TrainingSet {
            features: self.features.select(ndarray::Axis(0), idx),
            chips: idx.iter().map(|&i| self.chips[i].clone()).collect(),
            labels: idx.iter().map(|&i| self.labels[i]).collect(),
            sources: idx.iter().map(|&i| self.sources[i].clone()).collect(),
            truth: if self.truth.is_empty() {
                Vec::new()
            } else {
                idx.iter().map(|&i| self.truth[i].clone()).collect()
            },
        }
    }

    fn validate(&self) -> Result<(), BankError> {
        let n = self.features.nrows();
        if !self.truth.is_empty() && self.truth.len() != n {
            return Err(BankError::TrainingSetShape {
                what: "truth classes",
                got: self.truth.len(),
                expected: n,
            });
        }
        for (what, got) in [
            ("chips", self.chips.len()),
            ("labels", self.labels.len()),
            ("sources", self.sources.len()),
        ] {
            if got != n {
                return Err(BankError::TrainingSetShape {
                    what,
                    got,
                    expected: n,
                });
            }
        }
        Ok(())
    }
}

/// Summary statistics of one VTI value over the chips of an exemplar.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Tag {
    /// The value predicted: the (weighted) median of the chips' values, or of the most recent
    /// [`TAG_SAMPLES`] once learning online. The contract's error is relative, so for a
    /// cluster whose chips mix two grounds the median (one of them) scores better than the
    /// mean (between both); it is also what a bank of mixed clusters needs to stay robust
    /// against outlying labels.
    pub value: f64,
    /// Mean value.
    pub mean: f64,
    /// Standard deviation (population, i.e. divided by the total weight).
    pub spread: f64,
    /// Number of labelled chips behind it (≥ 1).
    pub count: u64,
}

/// How the labelled chips assigned to an exemplar are averaged into its [`Tag`]s.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[non_exhaustive]
pub enum TagWeighting {
    /// Every assigned chip counts once (the paper's averaging).
    #[default]
    Hard,
    /// Every assigned chip is weighted by its membership in the exemplar, so chips near a
    /// cluster boundary count less. `count` stays the number of chips.
    Membership,
}

/// One exemplar: a real training chip, its features and its VTI tags.
#[derive(Clone, Debug, PartialEq)]
pub struct Exemplar {
    /// `(n_features,)`
    pub features: Vec<f32>,
    /// The exemplar chip image.
    pub chip: RgbImage,
    pub resistance: Option<Tag>,
    pub roughness: Option<Tag>,
    pub friction: Option<Tag>,
    /// Label values behind each tag (resistance, roughness, friction), oldest first, at most
    /// [`TAG_SAMPLES`]: after a build, quantiles of the assigned chips' values; online, the
    /// most recent values learnt.
    pub recent: [Vec<f32>; 3],
    /// Where the exemplar chip itself came from.
    pub source: ChipSource,
    /// Number of chips assigned to this exemplar (by highest membership).
    pub n_chips: u64,
    /// A chip farther than this from the exemplar (normalised feature units) is not known by
    /// it: `unknown_scale` times the `unknown_percentile` of its own chips' distances (the
    /// bank's threshold for an exemplar of few chips), at least the bank's threshold.
    pub radius: f32,
    /// Ground-truth classes of the chips assigned to it, where the training chips had them.
    pub truth: BTreeMap<String, u64>,
}

impl Exemplar {
    /// The tags in the contract's order.
    pub fn tags(&self) -> [Option<Tag>; 3] {
        [self.resistance, self.roughness, self.friction]
    }

    /// The truth class most of its chips had, if any.
    pub fn majority_truth(&self) -> Option<&str> {
        self.truth
            .iter()
            .max_by(|a, b| a.1.cmp(b.1).then(b.0.cmp(a.0)))
            .map(|(k, _)| k.as_str())
    }

    /// Spread of its tags: the mean over its tags of `spread / |mean|`.
    fn dispersion(&self) -> f64 {
        let cvs: Vec<f64> = self
            .tags()
            .iter()
            .flatten()
            .map(|t| t.spread / t.mean.abs().max(1e-9))
            .collect();
        if cvs.is_empty() {
            1.0
        } else {
            cvs.iter().sum::<f64>() / cvs.len() as f64
        }
    }
}

/// Who went into a bank and when. The caller supplies `added` (e.g. an RFC 3339 string) so that
/// builds stay reproducible: the bank never reads the clock.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ProvenanceEntry {
    pub log: String,
    pub added: String,
    pub n_chips: usize,
}

/// How the bank's chips were described, stored alongside the exemplars: new chips must be
/// described and normalised the same way before they are compared with them.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BankMeta {
    /// The feature extractor's configuration.
    pub feature_config: FeatureConfig,
    /// The feature normalisation (per-feature mean, scale and weight).
    pub normalization: Normalization,
    pub provenance: Vec<ProvenanceEntry>,
}

/// Settings of a bank build, stored in `bank.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BankParams {
    /// Number of FCM clusters (upper bound on the exemplars; duplicates are merged).
    pub n_exemplars: usize,
    /// FCM fuzzifier m (> 1); also used for the memberships behind the confidence.
    pub fuzzifier: f32,
    /// FCM tolerance.
    pub tolerance: f32,
    /// FCM iteration cap.
    pub max_iterations: usize,
    /// FCM seed (k-means++ initialisation).
    pub seed: u64,
    /// Percentile (0, 100] of an exemplar's own chips' distances that, times
    /// `unknown_scale`, is its radius ([`Exemplar::radius`]).
    pub unknown_percentile: f64,
    /// Factor on an exemplar's percentile distance (2): a chip as far as twice the spread of
    /// the exemplar's own chips is still the same ground, seen in another light or region.
    #[serde(default = "two")]
    pub unknown_scale: f32,
    /// Percentile (0, 100] of all training chips' distances to their exemplars that is the
    /// bank's unknown threshold: every radius is at least this (99).
    #[serde(default = "ninety_nine")]
    pub unknown_floor_percentile: f64,
    pub tag_weighting: TagWeighting,
    /// `k` in the count factor `count / (count + k)` of the uncalibrated confidence.
    pub confidence_prior: f64,
    /// The model `eval`, `show` and `run` predict with unless told otherwise.
    #[serde(default)]
    pub learner: Learner,
    /// Exemplars a prediction takes its values from: 1, the nearest; k > 1, the
    /// membership-weighted median of the k nearest exemplars' tags.
    #[serde(default = "one")]
    pub blend: usize,
    /// Chips whose ground lies farther than this were neither labelled nor used to build the
    /// bank, and are not predicted (m).
    #[serde(default = "twelve")]
    pub max_range_m: f64,
}

fn one() -> usize {
    1
}

fn two() -> f32 {
    2.0
}

fn ninety_nine() -> f64 {
    99.0
}

fn twelve() -> f64 {
    12.0
}

impl BankParams {
    /// Defaults: fuzzifier 2, tolerance 1e-4, 100 iterations, seed 42, radius twice the 95th
    /// percentile of an exemplar's own chips' distances and at least the 99th of all,
    /// [`TagWeighting::Hard`], confidence prior 5, [`Learner::Fcm`], blend 1 (the nearest
    /// exemplar), range 12 m.
    pub fn new(n_exemplars: usize) -> Self {
        Self {
            n_exemplars,
            fuzzifier: 2.0,
            tolerance: 1e-4,
            max_iterations: 100,
            seed: fcm::FCM_DEFAULT_SEED,
            unknown_percentile: 95.0,
            unknown_scale: two(),
            unknown_floor_percentile: ninety_nine(),
            tag_weighting: TagWeighting::Hard,
            confidence_prior: 5.0,
            learner: Learner::Fcm,
            blend: 1,
            max_range_m: twelve(),
        }
    }

    pub fn with_fuzzifier(mut self, m: f32) -> Self {
        self.fuzzifier = m;
        self
    }
    pub fn with_seed(mut self, seed: u64) -> Self {
        self.seed = seed;
        self
    }
    pub fn with_unknown_percentile(mut self, p: f64) -> Self {
        self.unknown_percentile = p;
        self
    }
    pub fn with_unknown_scale(mut self, s: f32) -> Self {
        self.unknown_scale = s;
        self
    }
    pub fn with_unknown_floor_percentile(mut self, p: f64) -> Self {
        self.unknown_floor_percentile = p;
        self
    }
    pub fn with_tag_weighting(mut self, w: TagWeighting) -> Self {
        self.tag_weighting = w;
        self
    }
    pub fn with_max_iterations(mut self, n: usize) -> Self {
        self.max_iterations = n;
        self
    }
    pub fn with_learner(mut self, learner: Learner) -> Self {
        self.learner = learner;
        self
    }
    pub fn with_blend(mut self, k: usize) -> Self {
        self.blend = k;
        self
    }
    pub fn with_max_range(mut self, m: f64) -> Self {
        self.max_range_m = m;
        self
    }

    /// The FCM hyperparameters these settings stand for.
    pub fn fcm_params(&self) -> FcmParams {
        fcm::FuzzyCMeans::params(self.n_exemplars)
            .fuzzifier(self.fuzzifier)
            .tolerance(self.tolerance)
            .max_iterations(self.max_iterations)
            .seed(self.seed)
    }

    fn validate(&self) -> Result<(), BankError> {
        for p in [self.unknown_percentile, self.unknown_floor_percentile] {
            if !(p > 0.0 && p <= 100.0) {
                return Err(BankError::UnknownPercentile(p));
            }
        }
        if !(self.unknown_scale.is_finite() && self.unknown_scale > 0.0) {
            return Err(BankError::UnknownScale(self.unknown_scale));
        }
        if !(self.confidence_prior >= 0.0 && self.confidence_prior.is_finite()) {
            return Err(BankError::ConfidencePrior(self.confidence_prior));
        }
        if self.blend == 0 {
            return Err(BankError::Blend);
        }
        if !(self.max_range_m.is_finite() && self.max_range_m > 0.0) {
            return Err(BankError::MaxRange(self.max_range_m));
        }
        Ok(())
    }
}

/// How the last clustering went.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct FitReport {
    pub n_iterations: usize,
    pub converged: bool,
    /// Final J_m of the FCM centres (before snapping).
    pub objective: f64,
    /// Clusters asked for and exemplars kept after merging centres that snapped to one chip.
    pub n_clusters: usize,
    pub n_exemplars: usize,
}

/// The prediction for one chip.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ChipPrediction {
    /// Index of the nearest exemplar.
    pub exemplar: usize,
    /// L2 distance to it in normalised feature units.
    pub distance: f32,
    /// FCM membership of the chip in that exemplar, in (0, 1].
    pub membership: f32,
    /// `distance <= ` the exemplar's radius.
    pub known: bool,
    /// The predicted values (the exemplar's tag values, or a blend of the nearest
    /// exemplars'); `None` where no exemplar holds that label.
    pub resistance: Option<f64>,
    pub roughness: Option<f64>,
    pub friction: Option<f64>,
    /// In [0, 1]; see [`ExemplarBank::predict`].
    pub confidence: f64,
}

/// The confidence of a prediction, calibrated to the error it makes: a table of the mean
/// contract error (over the values predicted) measured on held-out chips, by the chip's
/// membership in its exemplar and by that exemplar's tag dispersion; `confidence =
/// 1 − error` (clamped to [0, 1]). Fitted by [`ExemplarBank::calibrate`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    /// Upper edges of the membership bins (the last is +inf, not stored).
    pub membership_edges: Vec<f32>,
    /// Upper edges of the dispersion bins (the last is +inf, not stored).
    pub dispersion_edges: Vec<f32>,
    /// `(membership bins, dispersion bins)` row-major: mean contract error measured there.
    pub error: Vec<f32>,
    /// Held-out chips the table was measured on.
    pub n_chips: usize,
}

impl Calibration {
    fn bin(edges: &[f32], v: f32) -> usize {
        edges.iter().position(|&e| v <= e).unwrap_or(edges.len())
    }

    /// The error measured for a chip of membership `u` in an exemplar of dispersion `disp`.
    pub fn expected_error(&self, u: f32, disp: f32) -> f32 {
        let i = Self::bin(&self.membership_edges, u);
        let j = Self::bin(&self.dispersion_edges, disp);
        let cols = self.dispersion_edges.len() + 1;
        self.error.get(i * cols + j).copied().unwrap_or(1.0)
    }
}

/// Errors of building, using and storing a bank.
#[derive(Error, Debug)]
pub enum BankError {
    #[error(transparent)]
    Fcm(#[from] FcmError),
    #[error("training set has {got} {what} for {expected} feature rows")]
    TrainingSetShape {
        what: &'static str,
        got: usize,
        expected: usize,
    },
    #[error("training set is empty")]
    EmptyTrainingSet,
    #[error("feature row {row} is not finite")]
    NonFinite { row: usize },
    #[error("feature vector has {got} values, the bank uses {expected}")]
    FeatureLength { got: usize, expected: usize },
    #[error("exemplar {index} does not exist (the bank has {len})")]
    NoSuchExemplar { index: usize, len: usize },
    #[error("unknown percentiles must be in (0, 100], got {0}")]
    UnknownPercentile(f64),
    #[error("unknown_scale must be finite and > 0, got {0}")]
    UnknownScale(f32),
    #[error("confidence_prior must be finite and >= 0, got {0}")]
    ConfidencePrior(f64),
    #[error("max_exemplars cannot be 0")]
    MaxExemplars,
    #[error("blend cannot be 0 (1 takes the nearest exemplar's values)")]
    Blend,
    #[error("max_range_m must be finite and > 0, got {0}")]
    MaxRange(f64),
    #[error("level table {name}: {why}")]
    LevelTable { name: String, why: String },
    #[error("decision tree: {0}")]
    Tree(String),
    #[error("no exemplar bank at {path}: build one with `terramem replay LOG --bank {path}`")]
    NotFound { path: String },
    #[error("{path} is missing from the bank; rebuild it with `terramem replay LOG --bank DIR`")]
    MissingFile { path: String },
    #[error("{path} is corrupt at line {line}, column {column}: {message}")]
    Corrupt {
        path: String,
        line: usize,
        column: usize,
        message: String,
    },
    #[error("{path} has bank format version {found}, expected {expected}; rebuild the bank")]
    FormatVersion {
        path: String,
        found: u64,
        expected: u64,
    },
    #[error("{path} is inconsistent: {why}")]
    Inconsistent { path: String, why: String },
    #[error("chip image {path} is missing; the bank directory is incomplete")]
    MissingChip { path: String },
    #[error("chip image {path}: {source}")]
    Image {
        path: String,
        #[source]
        source: image::ImageError,
    },
    #[error("{path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
}

/// Running statistics (Welford / Chan) of one VTI value, weighted.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Stat {
    count: u64,
    weight: f64,
    mean: f64,
    m2: f64,
}

impl Stat {
    fn from_value(v: Option<f64>) -> Self {
        match v.filter(|v| v.is_finite()) {
            Some(v) => Self {
                count: 1,
                weight: 1.0,
                mean: v,
                m2: 0.0,
            },
            None => Self::default(),
        }
    }

    fn from_tag(t: Option<Tag>) -> Self {
        match t {
            Some(t) if t.count > 0 => Self {
                count: t.count,
                weight: t.count as f64,
                mean: t.mean,
                m2: t.spread * t.spread * t.count as f64,
            },
            _ => Self::default(),
        }
    }

    fn tag(&self) -> Option<Tag> {
        (self.count > 0 && self.weight > 0.0).then(|| Tag {
            value: self.mean,
            mean: self.mean,
            spread: (self.m2 / self.weight).max(0.0).sqrt(),
            count: self.count,
        })
    }

    fn scaled(mut self, u: f64) -> Self {
        self.weight *= u;
        self.m2 *= u;
        self
    }

    /// Chan et al.'s parallel merge.
    fn merge(&mut self, o: &Stat) {
        if o.count == 0 || o.weight <= 0.0 {
            return;
        }
        if self.count == 0 || self.weight <= 0.0 {
            *self = *o;
            return;
        }
        let w = self.weight + o.weight;
        let delta = o.mean - self.mean;
        self.mean += delta * o.weight / w;
        self.m2 += o.m2 + delta * delta * self.weight * o.weight / w;
        self.weight = w;
        self.count += o.count;
    }

    /// Welford's update with one new value of weight 1.
    fn push(&mut self, v: f64) {
        self.merge(&Stat::from_value(Some(v)));
    }
}

/// The smallest value whose cumulative weight reaches half the total, of `(value, weight)`
/// pairs (sorted here); `None` when empty.
fn weighted_median(vw: &mut [(f64, f64)]) -> Option<f64> {
    vw.sort_by(|a, b| a.0.total_cmp(&b.0));
    let total: f64 = vw.iter().map(|p| p.1).sum();
    let mut acc = 0.0;
    for &(v, w) in vw.iter() {
        acc += w;
        if acc >= total / 2.0 * (1.0 - 1e-12) {
            return Some(v);
        }
    }
    vw.last().map(|p| p.0)
}

/// [`TAG_SAMPLES`] (or fewer, for fewer values) evenly spaced weighted quantiles of sorted
/// `(value, weight)` pairs: a summary of their distribution for later online updates.
fn quantile_summary(sorted: &[(f64, f64)]) -> Vec<f32> {
    let n = sorted.len().min(TAG_SAMPLES);
    if n == 0 {
        return Vec::new();
    }
    let total: f64 = sorted.iter().map(|p| p.1).sum();
    let mut out = Vec::with_capacity(n);
    let (mut acc, mut i) = (0.0, 0usize);
    for q in 0..n {
        let target = total * (q as f64 + 0.5) / n as f64;
        while i + 1 < sorted.len() && acc + sorted[i].1 < target {
            acc += sorted[i].1;
            i += 1;
        }
        out.push(sorted[i].0 as f32);
    }
    out
}

/// The median of the recent values, as f64; `None` when empty.
fn recent_median(values: &[f32]) -> Option<f64> {
    let mut vw: Vec<(f64, f64)> = values.iter().map(|&v| (f64::from(v), 1.0)).collect();
    weighted_median(&mut vw)
}

/// What one pool item brings to the tags of the exemplar it is assigned.
enum ItemLabels<'a> {
    /// A training chip: its labels and truth class.
    Chip(&'a ChipLabels, Option<&'a str>),
    /// An old exemplar: its recent values and truth histogram.
    Exemplar(&'a Exemplar),
}

/// Items to cluster: `(n_items, n_features)` features plus a weight, a chip, a source and
/// label statistics per item.
struct Pool<'a> {
    features: Array2<f32>,
    weights: Vec<f32>,
    chips: Vec<&'a RgbImage>,
    sources: Vec<&'a ChipSource>,
    stats: Vec<[Stat; 3]>,
    items: Vec<ItemLabels<'a>>,
    /// Per item, the distance within which its own chips lay (0 for a chip; an old
    /// exemplar's radius).
    spreads: Vec<f32>,
}

impl<'a> Pool<'a> {
    fn new(features: Array2<f32>, capacity: usize) -> Self {
        Pool {
            features,
            weights: Vec::with_capacity(capacity),
            chips: Vec::with_capacity(capacity),
            sources: Vec::with_capacity(capacity),
            stats: Vec::with_capacity(capacity),
            items: Vec::with_capacity(capacity),
            spreads: Vec::with_capacity(capacity),
        }
    }

    fn with_training(mut self, t: &'a TrainingSet) -> Self {
        for i in 0..t.len() {
            let l = &t.labels[i];
            self.weights.push(1.0);
            self.chips.push(&t.chips[i]);
            self.sources.push(&t.sources[i]);
            self.stats.push([
                Stat::from_value(l.resistance),
                Stat::from_value(l.roughness),
                Stat::from_value(l.friction),
            ]);
            let truth = t.truth.get(i).and_then(|c| c.as_deref());
            self.items.push(ItemLabels::Chip(l, truth));
            self.spreads.push(0.0);
        }
        self
    }

    fn with_exemplar(&mut self, e: &'a Exemplar) {
        self.weights.push(e.n_chips.max(1) as f32);
        self.chips.push(&e.chip);
        self.sources.push(&e.source);
        self.stats.push([
            Stat::from_tag(e.resistance),
            Stat::from_tag(e.roughness),
            Stat::from_tag(e.friction),
        ]);
        self.items.push(ItemLabels::Exemplar(e));
        self.spreads.push(e.radius);
    }
}

/// The outcome of clustering a pool.
struct Clustered {
    exemplars: Vec<Exemplar>,
    threshold: f32,
    report: FitReport,
}

/// Per exemplar, what its assigned pool items add up to.
#[derive(Default)]
struct Assigned {
    stats: [Stat; 3],
    /// `(value, weight)` per VTI
    values: [Vec<(f64, f64)>; 3],
    /// `(distance, weight)` of the items
    dists: Vec<(f32, f32)>,
    /// weighted mean of the items' own spreads
    spread_sum: f64,
    weight: f64,
    truth: BTreeMap<String, u64>,
}

impl Assigned {
    /// Adds pool item `i`, of membership `u` and distance `d` to the exemplar.
    fn add(&mut self, pool: &Pool, i: usize, u: f32, d: f32, tw: TagWeighting) {
        let (item, stats, w, spread) = (
            &pool.items[i],
            &pool.stats[i],
            pool.weights[i],
            pool.spreads[i],
        );
        let scale = match tw {
            TagWeighting::Hard => 1.0,
            TagWeighting::Membership => f64::from(u),
        };
        for (s, o) in self.stats.iter_mut().zip(stats) {
            s.merge(&o.scaled(scale));
        }
        match item {
            ItemLabels::Chip(l, truth) => {
                for (vals, v) in self
                    .values
                    .iter_mut()
                    .zip([l.resistance, l.roughness, l.friction])
                {
                    if let Some(v) = v.filter(|v| v.is_finite()) {
                        vals.push((v, scale));
                    }
                }
                if let Some(t) = truth {
                    *self.truth.entry((*t).to_string()).or_default() += 1;
                }
            }
            ItemLabels::Exemplar(e) => {
                for (vals, (rec, tag)) in self.values.iter_mut().zip(e.recent.iter().zip(e.tags()))
                {
                    let count = tag.map_or(0, |t| t.count) as f64;
                    if rec.is_empty() || count == 0.0 {
                        continue;
                    }
                    let each = scale * count / rec.len() as f64;
                    vals.extend(rec.iter().map(|&v| (f64::from(v), each)));
                }
                for (k, n) in &e.truth {
                    *self.truth.entry(k.clone()).or_default() += n;
                }
            }
        }
        self.dists.push((d, w));
        self.spread_sum += f64::from(spread) * f64::from(w);
        self.weight += f64::from(w);
    }

    /// The tag of VTI `k`: statistics from the merged stats, the value the weighted median.
    fn tag(&mut self, k: usize) -> (Option<Tag>, Vec<f32>) {
        let Some(mut t) = self.stats[k].tag() else {
            return (None, Vec::new());
        };
        let vals = &mut self.values[k];
        if let Some(m) = weighted_median(vals) {
            t.value = m;
        }
        (Some(t), quantile_summary(vals))
    }
}

/// Chips an exemplar needs before its own radius is trusted; below, the bank's threshold.
const MIN_CHIPS_FOR_RADIUS: f64 = 10.0;

fn cluster_pool(pool: &Pool, params: &BankParams) -> Result<Clustered, BankError> {
    params.validate()?;
    let (n, nf) = pool.features.dim();
    if n == 0 {
        return Err(BankError::EmptyTrainingSet);
    }
    let nc = params.n_exemplars.min(n);
    let mut p = params.clone();
    p.n_exemplars = nc;
    let fcm_params = linfa::ParamGuard::check(p.fcm_params()).map_err(FcmError::from)?;
    let model = fcm_params.fit_weighted(None, pool.features.view(), Some(&pool.weights))?;
    let x = pool.features.as_standard_layout();
    let xs = x.as_slice().unwrap_or(&[]);
    let rows = || xs.chunks_exact(nf.max(1));

    // Snap each centre to its nearest pool item; merge centres that snap to the same item.
    let mut chosen: Vec<usize> = Vec::with_capacity(nc);
    for c in model.centres().rows() {
        let c = c.to_vec();
        let best = rows()
            .enumerate()
            .map(|(i, r)| (i, sq_dist(r, &c)))
            .fold(
                (0usize, f32::INFINITY),
                |a, b| if b.1 < a.1 { b } else { a },
            )
            .0;
        if !chosen.contains(&best) {
            chosen.push(best);
        }
    }
    let k = chosen.len();
    let ex: Vec<f32> = chosen
        .iter()
        .flat_map(|&i| xs[i * nf..(i + 1) * nf].iter().copied())
        .collect();

    // Memberships from the exemplar positions; assign by highest membership.
    let mut d2 = vec![0.0f32; k];
    let mut u = vec![0.0f32; k];
    let mut assigned: Vec<Assigned> = (0..k).map(|_| Assigned::default()).collect();
    let mut dists: Vec<(f32, f32)> = Vec::with_capacity(n);
    for (i, r) in rows().enumerate().take(n) {
        for (dk, e) in d2.iter_mut().zip(ex.chunks_exact(nf.max(1))) {
            *dk = if nf == 0 { 0.0 } else { sq_dist(r, e) };
        }
        memberships_from_d2(&d2, params.fuzzifier, &mut u);
        let j = u
            .iter()
            .enumerate()
            .fold((0usize, f32::NEG_INFINITY), |a, (j, &v)| {
                if v > a.1 {
                    (j, v)
                } else {
                    a
                }
            })
            .0;
        let w = pool.weights[i];
        let d = d2[j].max(0.0).sqrt();
        dists.push((d, w));
        assigned[j].add(pool, i, u[j], d, params.tag_weighting);
    }
    let threshold = weighted_percentile(&mut dists, params.unknown_floor_percentile);
    let exemplars = chosen
        .iter()
        .zip(assigned.iter_mut())
        .map(|(&i, a)| {
            let (resistance, r0) = a.tag(0);
            let (roughness, r1) = a.tag(1);
            let (friction, r2) = a.tag(2);
            let own = if a.weight >= MIN_CHIPS_FOR_RADIUS {
                params.unknown_scale * weighted_percentile(&mut a.dists, params.unknown_percentile)
            } else {
                threshold
            };
            let carried = if a.weight > 0.0 {
                (a.spread_sum / a.weight) as f32
            } else {
                0.0
            };
            Exemplar {
                features: xs[i * nf..(i + 1) * nf].to_vec(),
                chip: pool.chips[i].clone(),
                resistance,
                roughness,
                friction,
                recent: [r0, r1, r2],
                source: pool.sources[i].clone(),
                n_chips: a.weight.round() as u64,
                radius: own.max(carried).max(threshold),
                truth: std::mem::take(&mut a.truth),
            }
        })
        .collect();
    Ok(Clustered {
        exemplars,
        threshold,
        report: FitReport {
            n_iterations: model.n_iterations(),
            converged: model.converged(),
            objective: model.objective(),
            n_clusters: nc,
            n_exemplars: k,
        },
    })
}

/// Smallest `d` whose cumulative weight reaches `p`% of the total (nearest rank for unit
/// weights). Sorts `dw` (`(distance, weight)`).
fn weighted_percentile(dw: &mut [(f32, f32)], p: f64) -> f32 {
    dw.sort_by(|a, b| a.0.total_cmp(&b.0));
    let total: f64 = dw.iter().map(|&(_, w)| f64::from(w)).sum();
    let target = total * p / 100.0;
    let mut acc = 0.0f64;
    for &(d, w) in dw.iter() {
        acc += f64::from(w);
        if acc >= target * (1.0 - 1e-12) {
            return d;
        }
    }
    dw.last().map_or(0.0, |&(d, _)| d)
}

/// The exemplar bank. Build with [`ExemplarBank::build`], store with [`ExemplarBank::save`].
#[derive(Clone, Debug, PartialEq)]
pub struct ExemplarBank {
    params: BankParams,
    n_features: usize,
    exemplars: Vec<Exemplar>,
    unknown_threshold: f32,
    feature_config: FeatureConfig,
    normalization: Normalization,
    tree: Option<TreeModel>,
    provenance: Vec<ProvenanceEntry>,
    report: FitReport,
    calibration: Option<Calibration>,
    /// `(n_features, n_exemplars)`, derived from `exemplars`.
    centres_t: Vec<f32>,
    /// `(n_exemplars,)` label factor of the uncalibrated confidence, derived from the tags.
    label_factor: Vec<f64>,
    /// `(n_exemplars,)` tag dispersion ([`Exemplar::dispersion`]), derived from the tags.
    dispersion: Vec<f32>,
}

impl ExemplarBank {
    /// Builds a bank from `training`: FCM with `params`, centres snapped to their nearest chips,
    /// tags averaged over the chips assigned to each exemplar, and the unknown threshold set to
    /// the `unknown_percentile` of the chips' distances to their nearest exemplar.
    pub fn build(
        training: &TrainingSet,
        params: &BankParams,
        meta: BankMeta,
    ) -> Result<Self, BankError> {
        training.validate()?;
        let pool = Pool::new(training.features.clone(), training.len()).with_training(training);
        let c = cluster_pool(&pool, params)?;
        tracing::info!(
            n_chips = training.len(),
            n_exemplars = c.exemplars.len(),
            unknown_threshold = c.threshold,
            converged = c.report.converged,
            "exemplar bank built"
        );
        Ok(Self::assemble(
            params.clone(),
            training.features.ncols(),
            c,
            meta,
            None,
        ))
    }

    fn assemble(
        params: BankParams,
        n_features: usize,
        c: Clustered,
        meta: BankMeta,
        tree: Option<TreeModel>,
    ) -> Self {
        let mut bank = Self {
            params,
            n_features,
            exemplars: c.exemplars,
            unknown_threshold: c.threshold,
            feature_config: meta.feature_config,
            normalization: meta.normalization,
            tree,
            provenance: meta.provenance,
            report: c.report,
            calibration: None,
            centres_t: Vec::new(),
            label_factor: Vec::new(),
            dispersion: Vec::new(),
        };
        bank.refresh();
        bank
    }

    /// Recomputes the derived prediction tables.
    fn refresh(&mut self) {
        let (k, nf) = (self.exemplars.len(), self.n_features);
        self.centres_t = vec![0.0; k * nf];
        for (j, e) in self.exemplars.iter().enumerate() {
            for (f, &v) in e.features.iter().enumerate().take(nf) {
                self.centres_t[f * k + j] = v;
            }
        }
        let prior = self.params.confidence_prior;
        self.label_factor = self
            .exemplars
            .iter()
            .map(|e| {
                let fs: Vec<f64> = [e.resistance, e.roughness, e.friction]
                    .iter()
                    .flatten()
                    .map(|t| {
                        let n = t.count as f64;
                        let cv = t.spread / t.mean.abs().max(1e-9);
                        n / (n + prior) / (1.0 + cv)
                    })
                    .collect();
                if fs.is_empty() {
                    0.0
                } else {
                    fs.iter().sum::<f64>() / fs.len() as f64
                }
            })
            .collect();
        self.dispersion = self
            .exemplars
            .iter()
            .map(|e| e.dispersion() as f32)
            .collect();
    }

    /// Number of features per chip.
    pub fn n_features(&self) -> usize {
        self.n_features
    }
    /// The exemplars.
    pub fn exemplars(&self) -> &[Exemplar] {
        &self.exemplars
    }
    /// Distance beyond which a chip is unknown.
    pub fn unknown_threshold(&self) -> f32 {
        self.unknown_threshold
    }
    /// The build settings.
    pub fn params(&self) -> &BankParams {
        &self.params
    }
    /// How the last clustering went.
    pub fn fit_report(&self) -> &FitReport {
        &self.report
    }
    /// How the bank's chips were described.
    pub fn feature_config(&self) -> &FeatureConfig {
        &self.feature_config
    }
    /// How the bank's chip features were normalised.
    pub fn normalization(&self) -> &Normalization {
        &self.normalization
    }
    /// The decision-tree variant, if fitted.
    pub fn tree(&self) -> Option<&TreeModel> {
        self.tree.as_ref()
    }
    /// Logs that went into the bank.
    pub fn provenance(&self) -> &[ProvenanceEntry] {
        &self.provenance
    }
    /// The confidence calibration, if fitted ([`Self::calibrate`]).
    pub fn calibration(&self) -> Option<&Calibration> {
        self.calibration.as_ref()
    }
    /// Replaces the confidence calibration (e.g. one measured on another bank of the same
    /// settings).
    pub fn set_calibration(&mut self, c: Option<Calibration>) {
        self.calibration = c;
    }
    /// The training-mean baseline (contract section 5): each VTI's mean over the labelled
    /// chips the bank's tags were built from.
    pub fn training_means(&self) -> [Option<f64>; 3] {
        let mut out = [None; 3];
        for (k, slot) in out.iter_mut().enumerate() {
            let (mut s, mut n) = (0.0, 0u64);
            for e in &self.exemplars {
                if let Some(t) = e.tags()[k] {
                    s += t.mean * t.count as f64;
                    n += t.count;
                }
            }
            *slot = (n > 0).then(|| s / n as f64);
        }
        out
    }

    /// The model predictions come from unless the caller asks for another.
    pub fn learner(&self) -> Learner {
        self.params.learner
    }
    /// Sets the default model.
    pub fn set_learner(&mut self, learner: Learner) {
        self.params.learner = learner;
    }

    /// Fits the confidence calibration on held-out chips `features` (`(n_chips, n_features)`,
    /// normalised) with their measured `labels`: the mean contract error of this bank's
    /// predictions, over the values predicted and measured, by membership and tag dispersion
    /// (quantile bins, 5 × 3; a bin with few chips takes the error of all). Chips without any
    /// label are left out. Returns the number of chips used.
    pub fn calibrate(
        &mut self,
        features: ArrayView2<f32>,
        labels: &[ChipLabels],
    ) -> Result<usize, BankError> {
        self.check_len(features.ncols())?;
        if features.nrows() != labels.len() {
            return Err(BankError::TrainingSetShape {
                what: "labels",
                got: labels.len(),
                expected: features.nrows(),
            });
        }
        let saved = self.calibration.take();
        let mut preds = Vec::new();
        self.predict_batch(features, &mut preds);
        let mut rows: Vec<(f32, f32, f32)> = Vec::new();
        for (p, l) in preds.iter().zip(labels) {
            let mut e = Vec::new();
            for (pv, lv) in [
                (p.resistance, l.resistance),
                (p.roughness, l.roughness),
                (p.friction, l.friction),
            ] {
                if let (Some(a), Some(b)) = (pv, lv.filter(|v| v.is_finite())) {
                    e.push(relative_error(a, b));
                }
            }
            if !e.is_empty() && p.membership.is_finite() {
                let disp = self.dispersion.get(p.exemplar).copied().unwrap_or(1.0);
                rows.push((
                    p.membership,
                    disp,
                    (e.iter().sum::<f64>() / e.len() as f64) as f32,
                ));
            }
        }
        if rows.len() < 20 {
            self.calibration = saved;
            return Ok(0);
        }
        let edges = |vals: Vec<f32>, bins: usize| -> Vec<f32> {
            let mut v = vals;
            v.sort_by(f32::total_cmp);
            let mut e: Vec<f32> = (1..bins).map(|q| v[q * (v.len() - 1) / bins]).collect();
            e.dedup();
            e
        };
        let membership_edges = edges(rows.iter().map(|r| r.0).collect(), 5);
        let dispersion_edges = edges(rows.iter().map(|r| r.1).collect(), 3);
        let cols = dispersion_edges.len() + 1;
        let cells = (membership_edges.len() + 1) * cols;
        let mut sum = vec![0.0f64; cells];
        let mut cnt = vec![0u64; cells];
        for &(u, d, e) in &rows {
            let i = Calibration::bin(&membership_edges, u) * cols
                + Calibration::bin(&dispersion_edges, d);
            sum[i] += f64::from(e);
            cnt[i] += 1;
        }
        let all = rows.iter().map(|r| f64::from(r.2)).sum::<f64>() / rows.len() as f64;
        // a few chips' mean is shrunk towards the overall mean (10 chips' worth of prior)
        let error = sum
            .iter()
            .zip(&cnt)
            .map(|(&s, &c)| ((s + 10.0 * all) / (c as f64 + 10.0)) as f32)
            .collect();
        self.calibration = Some(Calibration {
            membership_edges,
            dispersion_edges,
            error,
            n_chips: rows.len(),
        });
        Ok(rows.len())
    }

    /// Records a log that went into the bank (`added` supplied by the caller).
    pub fn add_provenance(&mut self, entry: ProvenanceEntry) {
        self.provenance.push(entry);
    }

    /// Fits the decision-tree variant on `training` and keeps it in the bank.
    pub fn fit_tree(
        &mut self,
        training: &TrainingSet,
        tables: &LevelTables,
        max_depth: usize,
    ) -> Result<(), BankError> {
        training.validate()?;
        self.check_len(training.features.ncols())?;
        self.tree = Some(TreeModel::fit(
            training.features.view(),
            &training.labels,
            tables,
            max_depth,
        )?);
        Ok(())
    }

    fn check_len(&self, got: usize) -> Result<(), BankError> {
        if got == self.n_features {
            Ok(())
        } else {
            Err(BankError::FeatureLength {
                got,
                expected: self.n_features,
            })
        }
    }

    /// Prediction for one chip `x` (`(n_features,)`, normalised like the training set).
    ///
    /// The values are the nearest exemplar's tag values ([`Tag::value`]), or with
    /// [`BankParams::blend`] `k > 1` the membership-weighted median of the `k` nearest
    /// exemplars' values. The chip is known when it lies within the nearest exemplar's
    /// [`Exemplar::radius`]. The confidence is, with a [`Calibration`],
    /// `1 − expected error` for the chip's membership and the exemplar's tag dispersion;
    /// without one, `u · L`, where
    /// * `u` is the FCM membership of the chip in that exemplar (fuzzifier m of the build);
    /// * `L` is the mean over the exemplar's tags of `count / (count + k) · 1 / (1 + cv)`, with
    ///   `k = confidence_prior` (5) and `cv = spread / |mean|`; 0 when it has no tag.
    ///
    /// Either is multiplied by `0.5 · radius / distance` (< 0.5) for an unknown chip.
    ///
    /// A vector of the wrong length or with non-finite values gets exemplar 0, infinite
    /// distance, no values and confidence 0.
    pub fn predict(&self, x: ArrayView1<f32>) -> ChipPrediction {
        let mut d2 = vec![0.0f32; self.exemplars.len()];
        match x.as_slice() {
            Some(xs) => self.predict_one(xs, &mut d2),
            None => self.predict_one(&x.to_vec(), &mut d2),
        }
    }

    /// Predictions for every row of `xs` (`(n_chips, n_features)`) into `out` (cleared first).
    /// Allocates only when `out` must grow.
    pub fn predict_batch(&self, xs: ArrayView2<f32>, out: &mut Vec<ChipPrediction>) {
        out.clear();
        out.reserve(xs.nrows());
        let mut d2 = vec![0.0f32; self.exemplars.len()];
        let mut row = vec![0.0f32; xs.ncols()];
        for r in xs.rows() {
            let p = match r.as_slice() {
                Some(s) => self.predict_one(s, &mut d2),
                None => {
                    row.iter_mut().zip(r.iter()).for_each(|(a, &b)| *a = b);
                    self.predict_one(&row, &mut d2)
                }
            };
            out.push(p);
        }
    }

    fn predict_one(&self, x: &[f32], d2: &mut [f32]) -> ChipPrediction {
        let k = self.exemplars.len();
        let invalid = ChipPrediction {
            exemplar: 0,
            distance: f32::INFINITY,
            membership: 0.0,
            known: false,
            resistance: None,
            roughness: None,
            friction: None,
            confidence: 0.0,
        };
        if k == 0 || x.len() != self.n_features || x.iter().any(|v| !v.is_finite()) {
            return invalid;
        }
        d2.iter_mut().for_each(|v| *v = 0.0);
        for (&xf, ct) in x.iter().zip(self.centres_t.chunks_exact(k)) {
            for (d, &cv) in d2.iter_mut().zip(ct) {
                let t = xf - cv;
                *d += t * t;
            }
        }
        // the nearest: the least distance in eight lanes (vectorises; NaN never wins), then
        // the first exemplar at it
        let mut lanes = [f32::INFINITY; 8];
        let mut chunks = d2.chunks_exact(8);
        for c in &mut chunks {
            for (l, &d) in lanes.iter_mut().zip(c) {
                *l = if d < *l { d } else { *l };
            }
        }
        for (l, &d) in lanes.iter_mut().zip(chunks.remainder()) {
            *l = if d < *l { d } else { *l };
        }
        let dmin = lanes
            .iter()
            .fold(f32::INFINITY, |a, &b| if b < a { b } else { a });
        let j = if dmin < f32::INFINITY {
            d2.iter().position(|&d| d == dmin).unwrap_or(0)
        } else {
            0
        };
        let e = &self.exemplars[j];
        let mut values = e.tags().map(|t| t.map(|t| t.value));
        let blend = self.params.blend.min(k);
        if blend > 1 {
            values = self.blend(d2, dmin, blend);
        }
        let m = self.params.fuzzifier;
        let u = if dmin.is_nan() || dmin <= 0.0 {
            1.0
        } else if m == 2.0 {
            d2.iter_mut().for_each(|v| *v = dmin / *v);
            1.0 / lane_dot(d2, None)
        } else {
            let p = 1.0 / (m - 1.0);
            d2.iter_mut().for_each(|v| *v = (dmin / *v).powf(p));
            1.0 / lane_dot(d2, None)
        };
        let distance = dmin.max(0.0).sqrt();
        let known = distance <= e.radius;
        let scale = if known {
            1.0
        } else {
            0.5 * f64::from(e.radius) / f64::from(distance)
        };
        let base = match &self.calibration {
            Some(c) => 1.0 - f64::from(c.expected_error(u, self.dispersion[j])),
            None => f64::from(u) * self.label_factor[j],
        };
        let confidence = (base * scale).clamp(0.0, 1.0);
        ChipPrediction {
            exemplar: j,
            distance,
            membership: u,
            known,
            resistance: values[0],
            roughness: values[1],
            friction: values[2],
            confidence,
        }
    }

    /// The membership-weighted median of the `n` nearest exemplars' tag values, from the
    /// squared distances `d2` (least `dmin`).
    fn blend(&self, d2: &[f32], dmin: f32, n: usize) -> [Option<f64>; 3] {
        let mut order: Vec<usize> = (0..d2.len()).collect();
        order.select_nth_unstable_by(n - 1, |&a, &b| d2[a].total_cmp(&d2[b]));
        order.truncate(n);
        let p = 1.0 / (f64::from(self.params.fuzzifier) - 1.0);
        let mut out = [None; 3];
        for (k, slot) in out.iter_mut().enumerate() {
            let mut vw: Vec<(f64, f64)> = order
                .iter()
                .filter_map(|&i| {
                    let t = self.exemplars[i].tags()[k]?;
                    let w = if d2[i] <= 0.0 || dmin <= 0.0 {
                        if d2[i] <= dmin {
                            1.0
                        } else {
                            0.0
                        }
                    } else {
                        f64::from(dmin / d2[i]).powf(p)
                    };
                    Some((t.value, w))
                })
                .collect();
            *slot = weighted_median(&mut vw);
        }
        out
    }

    /// Online: folds one chip's labels into `exemplar`'s tags (Welford's running mean and
    /// variance; the value is the median of the [`TAG_SAMPLES`] most recent values, so the tag
    /// follows the ground it meets; a missing label leaves that tag alone) and counts the chip.
    pub fn update_tags(&mut self, exemplar: usize, labels: &ChipLabels) -> Result<(), BankError> {
        let len = self.exemplars.len();
        let e = self
            .exemplars
            .get_mut(exemplar)
            .ok_or(BankError::NoSuchExemplar {
                index: exemplar,
                len,
            })?;
        let [r0, r1, r2] = &mut e.recent;
        for ((tag, recent), v) in [
            (&mut e.resistance, r0),
            (&mut e.roughness, r1),
            (&mut e.friction, r2),
        ]
        .into_iter()
        .zip([labels.resistance, labels.roughness, labels.friction])
        {
            if let Some(v) = v.filter(|v| v.is_finite()) {
                let mut s = Stat::from_tag(*tag);
                s.push(v);
                if recent.len() >= TAG_SAMPLES {
                    recent.remove(0);
                }
                recent.push(v as f32);
                *tag = s.tag().map(|mut t| {
                    t.value = recent_median(recent).unwrap_or(t.mean);
                    t
                });
            }
        }
        e.n_chips += 1;
        self.refresh();
        Ok(())
    }

    /// Online: adds a chip as a new exemplar of its own, with the bank's unknown threshold as
    /// its radius; returns its index.
    pub fn add_exemplar(
        &mut self,
        features: ArrayView1<f32>,
        chip: RgbImage,
        labels: &ChipLabels,
        source: ChipSource,
    ) -> Result<usize, BankError> {
        self.check_len(features.len())?;
        if features.iter().any(|v| !v.is_finite()) {
            return Err(BankError::NonFinite { row: 0 });
        }
        let recent = [labels.resistance, labels.roughness, labels.friction].map(|v| {
            v.filter(|v| v.is_finite())
                .map(|v| vec![v as f32])
                .unwrap_or_default()
        });
        self.exemplars.push(Exemplar {
            features: features.to_vec(),
            chip,
            resistance: Stat::from_value(labels.resistance).tag(),
            roughness: Stat::from_value(labels.roughness).tag(),
            friction: Stat::from_value(labels.friction).tag(),
            recent,
            source,
            n_chips: 1,
            radius: self.unknown_threshold,
            truth: BTreeMap::new(),
        });
        self.refresh();
        Ok(self.exemplars.len() - 1)
    }

    /// Online: re-clusters the current exemplars (each weighted by its chip count, carrying its
    /// tag statistics) together with the `recent` chips into at most `max_exemplars` exemplars,
    /// through the same code as [`Self::build`] (weighted FCM, snap, tag). The FCM seed is
    /// drawn from `rng` and recorded in [`Self::params`]. The new unknown threshold is the
    /// larger of the old one and the weighted percentile over the pool. The tree variant, if
    /// any, is kept unchanged.
    pub fn refit(
        &mut self,
        recent: &TrainingSet,
        max_exemplars: usize,
        rng: &mut Xoshiro256Plus,
    ) -> Result<FitReport, BankError> {
        if max_exemplars == 0 {
            return Err(BankError::MaxExemplars);
        }
        recent.validate()?;
        if !recent.is_empty() {
            self.check_len(recent.features.ncols())?;
        }
        let nf = self.n_features;
        let n = self.exemplars.len() + recent.len();
        let mut flat = Vec::with_capacity(n * nf);
        let mut pool = Pool::new(Array2::zeros((0, nf)), n);
        for e in &self.exemplars {
            flat.extend_from_slice(&e.features);
            pool.with_exemplar(e);
        }
        flat.extend(recent.features.iter().copied());
        pool.features =
            Array2::from_shape_vec((n, nf), flat).map_err(|_| BankError::FeatureLength {
                got: recent.features.ncols(),
                expected: nf,
            })?;
        let pool = pool.with_training(recent);
        let mut params = self.params.clone();
        params.n_exemplars = max_exemplars;
        params.seed = rng.next_u64();
        let c = cluster_pool(&pool, &params)?;
        let threshold = c.threshold.max(self.unknown_threshold);
        let report = c.report;
        self.exemplars = c.exemplars;
        self.unknown_threshold = threshold;
        self.params = params;
        self.report = report;
        self.refresh();
        tracing::info!(
            n_recent = recent.len(),
            n_exemplars = self.exemplars.len(),
            "exemplar bank refitted"
        );
        Ok(report)
    }
}

#[cfg(test)]
mod tests;
