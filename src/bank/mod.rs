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

use image::RgbImage;
use ndarray::{Array2, ArrayView1, ArrayView2};
use rand::RngCore;
use rand_xoshiro::Xoshiro256Plus;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use fcm::{lane_dot, memberships_from_d2, sq_dist, FcmError, FcmParams};
use levels::{LevelTables, TreeModel};
pub use store::BANK_FORMAT_VERSION;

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
}

impl TrainingSet {
    /// Number of chips.
    pub fn len(&self) -> usize {
        self.features.nrows()
    }

    /// Whether there are no chips.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    fn validate(&self) -> Result<(), BankError> {
        let n = self.features.nrows();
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
    /// Where the exemplar chip itself came from.
    pub source: ChipSource,
    /// Number of chips assigned to this exemplar (by highest membership).
    pub n_chips: u64,
}

/// Who went into a bank and when. The caller supplies `added` (e.g. an RFC 3339 string) so that
/// builds stay reproducible: the bank never reads the clock.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ProvenanceEntry {
    pub log: String,
    pub added: String,
    pub n_chips: usize,
}

/// What the caller stores alongside the exemplars, opaque to the bank.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BankMeta {
    /// The feature extractor's configuration.
    pub feature_config: serde_json::Value,
    /// The feature normalisation (e.g. per-feature mean and scale).
    pub normalization: serde_json::Value,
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
    /// Percentile (0, 100] of the training chips' distances to their nearest exemplar that
    /// becomes the unknown threshold.
    pub unknown_percentile: f64,
    pub tag_weighting: TagWeighting,
    /// `k` in the count factor `count / (count + k)` of the confidence.
    pub confidence_prior: f64,
}

impl BankParams {
    /// Defaults: fuzzifier 2, tolerance 1e-4, 100 iterations, seed 42, 95th percentile,
    /// [`TagWeighting::Hard`], confidence prior 5.
    pub fn new(n_exemplars: usize) -> Self {
        Self {
            n_exemplars,
            fuzzifier: 2.0,
            tolerance: 1e-4,
            max_iterations: 100,
            seed: fcm::FCM_DEFAULT_SEED,
            unknown_percentile: 95.0,
            tag_weighting: TagWeighting::Hard,
            confidence_prior: 5.0,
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
    pub fn with_tag_weighting(mut self, w: TagWeighting) -> Self {
        self.tag_weighting = w;
        self
    }
    pub fn with_max_iterations(mut self, n: usize) -> Self {
        self.max_iterations = n;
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
        if !(self.unknown_percentile > 0.0 && self.unknown_percentile <= 100.0) {
            return Err(BankError::UnknownPercentile(self.unknown_percentile));
        }
        if !(self.confidence_prior >= 0.0 && self.confidence_prior.is_finite()) {
            return Err(BankError::ConfidencePrior(self.confidence_prior));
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
    /// `distance <= unknown_threshold`.
    pub known: bool,
    /// The exemplar's tag means; `None` where it holds no label.
    pub resistance: Option<f64>,
    pub roughness: Option<f64>,
    pub friction: Option<f64>,
    /// In [0, 1]; see [`ExemplarBank::predict`].
    pub confidence: f64,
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
    #[error("unknown_percentile must be in (0, 100], got {0}")]
    UnknownPercentile(f64),
    #[error("confidence_prior must be finite and >= 0, got {0}")]
    ConfidencePrior(f64),
    #[error("max_exemplars cannot be 0")]
    MaxExemplars,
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

/// Items to cluster: `(n_items, n_features)` features plus a weight, a chip, a source and
/// label statistics per item.
struct Pool<'a> {
    features: Array2<f32>,
    weights: Vec<f32>,
    chips: Vec<&'a RgbImage>,
    sources: Vec<&'a ChipSource>,
    stats: Vec<[Stat; 3]>,
}

impl<'a> Pool<'a> {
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
        }
        self
    }
}

/// The outcome of clustering a pool.
struct Clustered {
    exemplars: Vec<Exemplar>,
    threshold: f32,
    report: FitReport,
}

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
    let mut stats = vec![[Stat::default(); 3]; k];
    let mut n_chips = vec![0.0f64; k];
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
        n_chips[j] += f64::from(w);
        dists.push((d2[j].max(0.0).sqrt(), w));
        for (s, o) in stats[j].iter_mut().zip(&pool.stats[i]) {
            match params.tag_weighting {
                TagWeighting::Hard => s.merge(o),
                TagWeighting::Membership => s.merge(&o.scaled(f64::from(u[j]))),
            }
        }
    }
    let threshold = weighted_percentile(&mut dists, params.unknown_percentile);
    let exemplars = chosen
        .iter()
        .enumerate()
        .map(|(j, &i)| Exemplar {
            features: xs[i * nf..(i + 1) * nf].to_vec(),
            chip: pool.chips[i].clone(),
            resistance: stats[j][0].tag(),
            roughness: stats[j][1].tag(),
            friction: stats[j][2].tag(),
            source: pool.sources[i].clone(),
            n_chips: n_chips[j].round() as u64,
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
    feature_config: serde_json::Value,
    normalization: serde_json::Value,
    tree: Option<TreeModel>,
    provenance: Vec<ProvenanceEntry>,
    report: FitReport,
    /// `(n_features, n_exemplars)`, derived from `exemplars`.
    centres_t: Vec<f32>,
    /// `(n_exemplars,)` label factor of the confidence, derived from the tags.
    label_factor: Vec<f64>,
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
        let pool = Pool {
            features: training.features.clone(),
            weights: Vec::with_capacity(training.len()),
            chips: Vec::with_capacity(training.len()),
            sources: Vec::with_capacity(training.len()),
            stats: Vec::with_capacity(training.len()),
        }
        .with_training(training);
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
            centres_t: Vec::new(),
            label_factor: Vec::new(),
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
    /// The caller's feature configuration, as given.
    pub fn feature_config(&self) -> &serde_json::Value {
        &self.feature_config
    }
    /// The caller's normalisation, as given.
    pub fn normalization(&self) -> &serde_json::Value {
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
    /// The values are the nearest exemplar's tag means. The confidence is
    /// `u · L · K`, where
    /// * `u` is the FCM membership of the chip in that exemplar (fuzzifier m of the build);
    /// * `L` is the mean over the exemplar's tags of `count / (count + k) · 1 / (1 + cv)`, with
    ///   `k = confidence_prior` (5) and `cv = spread / |mean|`; 0 when it has no tag;
    /// * `K` is 1 for a known chip and `0.5 · threshold / distance` (< 0.5) for an unknown one.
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
        let known = distance <= self.unknown_threshold;
        let e = &self.exemplars[j];
        let scale = if known {
            1.0
        } else {
            0.5 * f64::from(self.unknown_threshold) / f64::from(distance)
        };
        let confidence = (f64::from(u) * self.label_factor[j] * scale).clamp(0.0, 1.0);
        ChipPrediction {
            exemplar: j,
            distance,
            known,
            resistance: e.resistance.map(|t| t.mean),
            roughness: e.roughness.map(|t| t.mean),
            friction: e.friction.map(|t| t.mean),
            confidence,
        }
    }

    /// Online: folds one chip's labels into `exemplar`'s tags (Welford's running mean and
    /// variance; a missing label leaves that tag alone) and counts the chip.
    pub fn update_tags(&mut self, exemplar: usize, labels: &ChipLabels) -> Result<(), BankError> {
        let len = self.exemplars.len();
        let e = self
            .exemplars
            .get_mut(exemplar)
            .ok_or(BankError::NoSuchExemplar {
                index: exemplar,
                len,
            })?;
        for (tag, v) in [
            (&mut e.resistance, labels.resistance),
            (&mut e.roughness, labels.roughness),
            (&mut e.friction, labels.friction),
        ] {
            if let Some(v) = v.filter(|v| v.is_finite()) {
                let mut s = Stat::from_tag(*tag);
                s.push(v);
                *tag = s.tag();
            }
        }
        e.n_chips += 1;
        self.refresh();
        Ok(())
    }

    /// Online: adds a chip as a new exemplar of its own; returns its index. The unknown
    /// threshold is unchanged.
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
        self.exemplars.push(Exemplar {
            features: features.to_vec(),
            chip,
            resistance: Stat::from_value(labels.resistance).tag(),
            roughness: Stat::from_value(labels.roughness).tag(),
            friction: Stat::from_value(labels.friction).tag(),
            source,
            n_chips: 1,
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
        let mut pool = Pool {
            features: Array2::zeros((0, nf)),
            weights: Vec::with_capacity(n),
            chips: Vec::with_capacity(n),
            sources: Vec::with_capacity(n),
            stats: Vec::with_capacity(n),
        };
        for e in &self.exemplars {
            flat.extend_from_slice(&e.features);
            pool.weights.push(e.n_chips.max(1) as f32);
            pool.chips.push(&e.chip);
            pool.sources.push(&e.source);
            pool.stats.push([
                Stat::from_tag(e.resistance),
                Stat::from_tag(e.roughness),
                Stat::from_tag(e.friction),
            ]);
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
