//! The exemplar bank (Karlson & Witus, section II.C): fuzzy c-means over the training chips'
//! features, every centre moved to its nearest real chip (the exemplar), memberships recomputed
//! from the exemplars, and each exemplar tagged with the VTI (resistance, roughness, friction)
//! of the chips assigned to it. Predicts VTI for new chips, flags chips too far from every
//! exemplar as unknown, takes online updates, and is stored in a directory (see [`store`]).
//!
//! One code path ([`ExemplarBank::build`] and [`ExemplarBank::refit`] both go through it)
//! clusters a *pool* of weighted items: training chips (weight 1, one label each) or old
//! exemplars (weight = the chips they stand for, their tag statistics), as in single-pass FCM.

mod cluster;
mod error;
pub mod fcm;
mod fcm_params;
pub mod levels;
mod params;
pub mod partial;
pub mod store;
mod training;

use crate::features::{FeatureConfig, Normalization};
use image::RgbImage;
use ndarray::{Array2, ArrayView1, ArrayView2};
use rand::RngCore;
use rand_xoshiro::Xoshiro256Plus;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

use crate::vti::{relative_error, Vti};

use crate::bank::cluster::{
    bound_tag, censored_median, cluster_pool, recent_median, weighted_median, Clustered, Pool, Stat,
};
pub use error::BankError;
use fcm::{lane_dot, memberships_from_d2, sq_dist, FcmError, FcmParams};
use levels::{LevelTables, TreeModel};
pub use params::{BankParams, Learner};
pub use store::{save_bank, BANK_FORMAT_VERSION};
pub use training::{ChipLabels, ChipSource, TrainingRow, TrainingSet};

/// Label values kept per exemplar and VTI (the most recent), from which its tag's robust value
/// is the median.
pub const TAG_SAMPLES: usize = 64;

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
    /// Number of chips with a measured value behind it (≥ 1), or 0 for a friction tag from
    /// lower bounds alone (ground the wheels pulled on without slipping: see
    /// [`Exemplar::friction_min`]).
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
    /// The tags of resistance, roughness and friction (`None` where no chip had that label).
    pub tags: Vti<Option<Tag>>,
    /// Label values behind each tag (resistance, roughness, friction), oldest first, at most
    /// [`TAG_SAMPLES`]: after a build, quantiles of the assigned chips' values; online, the
    /// most recent values learnt.
    pub recent: [Vec<f32>; 3],
    /// Lower bounds of friction behind the friction tag, from its chips whose wheels pulled
    /// without measurable slip (censored values; see `censored_median`), at most
    /// [`TAG_SAMPLES`], kept as `recent` is.
    pub friction_min: Vec<f32>,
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
    pub fn tags(&self) -> Vti<Option<Tag>> {
        self.tags
    }

    /// The truth class most of its chips had, if any.
    pub fn majority_truth(&self) -> Option<&str> {
        self.truth
            .iter()
            .max_by(|a, b| a.1.cmp(b.1).then(b.0.cmp(a.0)))
            .map(|(k, _)| k.as_str())
    }

    /// The friction tag's value from its recent measured values and its bounds (the censored
    /// median); a tag of bounds alone where nothing was measured.
    fn retag_friction(&mut self, high_grip: f64) {
        let unit =
            |v: &[f32]| -> Vec<(f64, f64)> { v.iter().map(|&x| (f64::from(x), 1.0)).collect() };
        let bounds = unit(&self.friction_min);
        match self.tags.friction.as_mut() {
            Some(t) => {
                let mut exact = unit(&self.recent[2]);
                if let Some(v) = censored_median(&mut exact, &bounds, high_grip) {
                    t.value = v;
                }
            }
            None => self.tags.friction = bound_tag(&bounds, high_grip),
        }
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
    pub vti: Vti<Option<f64>>,
    /// In [0, 1]; see [`ExemplarBank::predict`].
    pub confidence: f64,
}

/// The confidence of a prediction, calibrated to the error it makes: a table of the mean
/// contract error (over the values predicted) measured on held-out chips, by the chip's
/// membership in its exemplar, by that exemplar's tag dispersion and by the chip's
/// *novelty* (its distance to the exemplar over the exemplar's radius: how far its
/// appearance lies from what the exemplar's own chips looked like); `confidence =
/// 1 − error` (clamped to [0, 1]). Fitted by [`Calibration::fit`] on the rows of
/// [`ExemplarBank::calibration_rows`]: `replay` holds out whole drives when it has several,
/// so that the table measures the error on ground the bank has not seen.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    /// Upper edges of the membership bins (the last is +inf, not stored).
    pub membership_edges: Vec<f32>,
    /// Upper edges of the dispersion bins (the last is +inf, not stored).
    pub dispersion_edges: Vec<f32>,
    /// Upper edges of the novelty bins (the last is +inf, not stored); empty in banks made
    /// before novelty was measured (one bin).
    #[serde(default)]
    pub novelty_edges: Vec<f32>,
    /// `(membership bins, dispersion bins, novelty bins)` row-major: mean contract error
    /// measured there.
    pub error: Vec<f32>,
    /// Held-out chips the table was measured on.
    pub n_chips: usize,
}

/// One held-out chip for the calibration: where it falls in the table, and its error.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CalibrationRow {
    pub membership: f32,
    pub dispersion: f32,
    pub novelty: f32,
    /// Mean contract error over the values predicted and measured.
    pub error: f32,
}

/// Held-out chips a calibration needs at least.
pub const MIN_CALIBRATION_CHIPS: usize = 20;

impl Calibration {
    fn bin(edges: &[f32], v: f32) -> usize {
        edges.iter().position(|&e| v <= e).unwrap_or(edges.len())
    }

    fn cell(&self, u: f32, disp: f32, novelty: f32) -> usize {
        let i = Self::bin(&self.membership_edges, u);
        let j = Self::bin(&self.dispersion_edges, disp);
        let k = Self::bin(&self.novelty_edges, novelty);
        let (nd, nn) = (
            self.dispersion_edges.len() + 1,
            self.novelty_edges.len() + 1,
        );
        (i * nd + j) * nn + k
    }

    /// The error measured for a chip of membership `u` and novelty `novelty` in an exemplar
    /// of dispersion `disp`.
    pub fn expected_error(&self, u: f32, disp: f32, novelty: f32) -> f32 {
        self.error
            .get(self.cell(u, disp, novelty))
            .copied()
            .unwrap_or(1.0)
    }

    /// The table of `rows`: quantile bins (5 of membership, 3 of dispersion, 3 of novelty),
    /// each cell's mean error shrunk towards the overall mean by 10 chips' worth of prior.
    /// `None` for fewer than [`MIN_CALIBRATION_CHIPS`] rows.
    pub fn fit(rows: &[CalibrationRow]) -> Option<Calibration> {
        if rows.len() < MIN_CALIBRATION_CHIPS {
            return None;
        }
        let edges = |vals: Vec<f32>, bins: usize| -> Vec<f32> {
            let mut v = vals;
            v.sort_by(f32::total_cmp);
            let mut e: Vec<f32> = (1..bins).map(|q| v[q * (v.len() - 1) / bins]).collect();
            e.dedup();
            e
        };
        let mut c = Calibration {
            membership_edges: edges(rows.iter().map(|r| r.membership).collect(), 5),
            dispersion_edges: edges(rows.iter().map(|r| r.dispersion).collect(), 3),
            novelty_edges: edges(rows.iter().map(|r| r.novelty).collect(), 3),
            error: Vec::new(),
            n_chips: rows.len(),
        };
        let cells = (c.membership_edges.len() + 1)
            * (c.dispersion_edges.len() + 1)
            * (c.novelty_edges.len() + 1);
        let mut sum = vec![0.0f64; cells];
        let mut cnt = vec![0u64; cells];
        for r in rows {
            let i = c.cell(r.membership, r.dispersion, r.novelty);
            sum[i] += f64::from(r.error);
            cnt[i] += 1;
        }
        let all = rows.iter().map(|r| f64::from(r.error)).sum::<f64>() / rows.len() as f64;
        c.error = sum
            .iter()
            .zip(&cnt)
            .map(|(&s, &n)| ((s + 10.0 * all) / (n as f64 + 10.0)) as f32)
            .collect();
        Some(c)
    }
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
                let fs: Vec<f64> = e
                    .tags
                    .to_array()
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

    /// The calibration rows of held-out chips `features` (normalised) with their `labels`:
    /// each chip predicted by this bank, its membership, its exemplar's dispersion, its
    /// novelty and its mean error over the values predicted and measured.
    pub fn calibration_rows(
        &self,
        features: ArrayView2<f32>,
        labels: &[ChipLabels],
    ) -> Result<Vec<CalibrationRow>, BankError> {
        self.check_len(features.ncols())?;
        if features.nrows() != labels.len() {
            return Err(BankError::TrainingSetShape {
                what: "labels",
                got: labels.len(),
                expected: features.nrows(),
            });
        }
        let mut preds = Vec::new();
        self.predict_batch(features, &mut preds);
        let mut rows = Vec::new();
        for (p, l) in preds.iter().zip(labels) {
            let mut e = Vec::new();
            for (pv, lv) in p.vti.to_array().into_iter().zip(l.to_array()) {
                if let (Some(a), Some(b)) = (pv, lv.filter(|v| v.is_finite())) {
                    e.push(relative_error(a, b));
                }
            }
            if !e.is_empty() && p.membership.is_finite() && p.distance.is_finite() {
                let radius = self.exemplars.get(p.exemplar).map_or(1.0, |x| x.radius);
                rows.push(CalibrationRow {
                    membership: p.membership,
                    dispersion: self.dispersion.get(p.exemplar).copied().unwrap_or(1.0),
                    novelty: p.distance / radius.max(1e-6),
                    error: (e.iter().sum::<f64>() / e.len() as f64) as f32,
                });
            }
        }
        Ok(rows)
    }

    /// Calibrates the confidence on held-out chips `features` (normalised) with their
    /// `labels` ([`Self::calibration_rows`], [`Calibration::fit`]). Returns the chips the
    /// table was measured on; 0 (and the calibration as it was) for fewer than
    /// [`MIN_CALIBRATION_CHIPS`].
    pub fn calibrate(
        &mut self,
        features: ArrayView2<f32>,
        labels: &[ChipLabels],
    ) -> Result<usize, BankError> {
        let rows = self.calibration_rows(features, labels)?;
        match Calibration::fit(&rows) {
            Some(c) => {
                self.calibration = Some(c);
                Ok(rows.len())
            }
            None => Ok(0),
        }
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
            vti: Vti::default(),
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
            Some(c) => {
                let novelty = distance / e.radius.max(1e-6);
                1.0 - f64::from(c.expected_error(u, self.dispersion[j], novelty))
            }
            None => f64::from(u) * self.label_factor[j],
        };
        let confidence = (base * scale).clamp(0.0, 1.0);
        ChipPrediction {
            exemplar: j,
            distance,
            membership: u,
            known,
            vti: values,
            confidence,
        }
    }

    /// The membership-weighted median of the `n` nearest exemplars' tag values, from the
    /// squared distances `d2` (least `dmin`).
    fn blend(&self, d2: &[f32], dmin: f32, n: usize) -> Vti<Option<f64>> {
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
        Vti::from_array(out)
    }

    fn exemplar_mut(&mut self, index: usize) -> Result<&mut Exemplar, BankError> {
        let len = self.exemplars.len();
        self.exemplars
            .get_mut(index)
            .ok_or(BankError::NoSuchExemplar { index, len })
    }

    /// Online: folds one chip's labels into `exemplar`'s tags (Welford's running mean and
    /// variance; the value is the median of the [`TAG_SAMPLES`] most recent values, so the tag
    /// follows the ground it meets; a missing label leaves that tag alone) and counts the chip.
    pub fn update_tags(&mut self, exemplar: usize, labels: &ChipLabels) -> Result<(), BankError> {
        let high_grip = self.params.high_grip_friction;
        let e = self.exemplar_mut(exemplar)?;
        for ((tag, recent), v) in e
            .tags
            .each_mut()
            .into_iter()
            .zip(e.recent.iter_mut())
            .zip(labels.to_array())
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
        if labels.friction.is_some_and(f64::is_finite) && !e.friction_min.is_empty() {
            e.retag_friction(high_grip);
        }
        e.n_chips += 1;
        self.refresh();
        Ok(())
    }

    /// Online: replaces `exemplar`'s tag of `kind` by one of `values` alone (the labels of
    /// this drive that disputed the old tag), so that its chips take what the wheels measure
    /// now without waiting for a refit; for friction, `bounds` replace its lower bounds too.
    /// Empty `values` (and, for friction, empty `bounds`) leave the tag as it was.
    pub fn retag(
        &mut self,
        exemplar: usize,
        kind: crate::vti::VtiKind,
        values: &[f64],
        bounds: &[f64],
    ) -> Result<(), BankError> {
        let high_grip = self.params.high_grip_friction;
        let e = self.exemplar_mut(exemplar)?;
        let k = kind as usize;
        let is_friction = kind == crate::vti::VtiKind::Friction;
        let finite = |v: &[f64]| -> Vec<f64> {
            let from = v.len().saturating_sub(TAG_SAMPLES);
            v[from..]
                .iter()
                .copied()
                .filter(|x| x.is_finite())
                .collect()
        };
        let (values, bounds) = (
            finite(values),
            if is_friction {
                finite(bounds)
            } else {
                Vec::new()
            },
        );
        if values.is_empty() && bounds.is_empty() {
            return Ok(());
        }
        let mut stat = Stat::default();
        values.iter().for_each(|&v| stat.push(v));
        e.recent[k] = values.iter().map(|&v| v as f32).collect();
        let tag = match stat.tag() {
            Some(mut t) => {
                let mut unit: Vec<(f64, f64)> = values.iter().map(|&v| (v, 1.0)).collect();
                let b: Vec<(f64, f64)> = bounds.iter().map(|&v| (v, 1.0)).collect();
                t.value = censored_median(&mut unit, &b, high_grip).unwrap_or(t.mean);
                Some(t)
            }
            None => {
                let b: Vec<(f64, f64)> = bounds.iter().map(|&v| (v, 1.0)).collect();
                bound_tag(&b, high_grip)
            }
        };
        *e.tags.get_mut(kind) = tag;
        if kind == crate::vti::VtiKind::Friction {
            e.friction_min = bounds.iter().map(|&v| v as f32).collect();
        }
        self.refresh();
        Ok(())
    }

    /// Online: folds one chip's lower bound of friction (its wheels pulled without measurable
    /// slip) into `exemplar`'s friction tag, as a censored value beside the measured ones. The
    /// chip itself is counted by [`Self::update_tags`].
    pub fn update_friction_bound(&mut self, exemplar: usize, bound: f64) -> Result<(), BankError> {
        let high_grip = self.params.high_grip_friction;
        let e = self.exemplar_mut(exemplar)?;
        if !bound.is_finite() {
            return Ok(());
        }
        if e.friction_min.len() >= TAG_SAMPLES {
            e.friction_min.remove(0);
        }
        e.friction_min.push(bound as f32);
        e.retag_friction(high_grip);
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
        let recent = labels.to_array().map(|v| {
            v.filter(|v| v.is_finite())
                .map(|v| vec![v as f32])
                .unwrap_or_default()
        });
        self.exemplars.push(Exemplar {
            features: features.to_vec(),
            chip,
            tags: crate::vti::Vti {
                resistance: Stat::from_value(labels.resistance).tag(),
                roughness: Stat::from_value(labels.roughness).tag(),
                friction: Stat::from_value(labels.friction).tag(),
            },
            recent,
            friction_min: Vec::new(),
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
