//! The settings of a bank build (stored in `bank.json`) and their checks.

use crate::bank::{fcm, BankError, FcmParams, TagWeighting};
use serde::{Deserialize, Serialize};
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
    /// The friction tag of ground whose wheels pulled without slipping more than the lower
    /// bounds tell: where most of a cluster's chips carry only lower bounds above every
    /// measured value, the median lies above all the data, and the tag is the larger of the
    /// bounds' 90th percentile and this prior (0.8: the peak friction of dry paved and firm
    /// ground, 0.8–0.9 for dry asphalt and concrete in Wong, *Theory of Ground Vehicles*).
    /// The contract's tyre model cannot measure μ there: the slip stays under its 1 %
    /// threshold.
    #[serde(default = "high_grip")]
    pub high_grip_friction: f64,
}

pub(super) fn high_grip() -> f64 {
    0.8
}

pub(super) fn one() -> usize {
    1
}

pub(super) fn two() -> f32 {
    2.0
}

pub(super) fn ninety_nine() -> f64 {
    99.0
}

pub(super) fn twelve() -> f64 {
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
            high_grip_friction: high_grip(),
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
    pub fn with_high_grip_friction(mut self, mu: f64) -> Self {
        self.high_grip_friction = mu;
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

    pub(super) fn validate(&self) -> Result<(), BankError> {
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
        if !(self.high_grip_friction >= 0.0 && self.high_grip_friction <= 1.5) {
            return Err(BankError::HighGripFriction(self.high_grip_friction));
        }
        Ok(())
    }
}
