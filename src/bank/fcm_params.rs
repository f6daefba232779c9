//! Hyperparameters and errors of fuzzy c-means ([`super::fcm::FuzzyCMeans`]): the unchecked
//! builder [`FcmParams`], the checked [`FcmValidParams`] (only it has getters and can be fitted),
//! one [`FcmParamsError`] variant per rule, and the fitting error [`FcmError`].

use linfa::ParamGuard;
use ndarray::Array2;
use rand::SeedableRng;
use rand_xoshiro::Xoshiro256Plus;
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Default seed used by [`FcmParams::new`] when no generator is given.
pub const FCM_DEFAULT_SEED: u64 = 42;

/// How the first centres are chosen.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
pub enum FcmInit {
    /// Weighted k-means++ (Arthur & Vassilvitskii 2007): each new centre is drawn with
    /// probability proportional to `w_i · d_i²`, the squared distance to the closest centre
    /// chosen so far. Prefer this: it needs fewer iterations and rarely leaves a centre stranded.
    KMeansPlusPlus,
    /// Distinct samples picked uniformly at random. Only useful to compare against other tools.
    Random,
    /// Given centres, `(n_clusters, n_features)`. Used for warm starts and reference tests.
    Precomputed(Array2<f32>),
}

/// The checked hyperparameters of fuzzy c-means. Obtain them with [`FcmParams::check`].
#[derive(Clone, Debug, PartialEq)]
pub struct FcmValidParams {
    n_clusters: usize,
    fuzzifier: f32,
    tolerance: f32,
    max_iterations: usize,
    init: FcmInit,
    rng: Xoshiro256Plus,
    seed: Option<u64>,
}

/// Builder for the hyperparameters of fuzzy c-means; see [`FcmParams::new`] for defaults.
#[derive(Clone, Debug, PartialEq)]
pub struct FcmParams(FcmValidParams);

impl FcmParams {
    /// Fuzzy c-means looking for `n_clusters` clusters.
    ///
    /// Defaults:
    /// * `fuzzifier` m = 2.0 (the usual choice; m → 1 approaches k-means);
    /// * `tolerance` = 1e-4: stop when no centre moves farther than this (L2, feature units),
    ///   or when the objective J_m falls by less than this fraction of itself;
    /// * `max_iterations` = 100;
    /// * `init` = [`FcmInit::KMeansPlusPlus`];
    /// * generator = `Xoshiro256Plus::seed_from_u64(42)` ([`FCM_DEFAULT_SEED`]).
    pub fn new(n_clusters: usize) -> Self {
        Self(FcmValidParams {
            n_clusters,
            fuzzifier: 2.0,
            tolerance: 1e-4,
            max_iterations: 100,
            init: FcmInit::KMeansPlusPlus,
            rng: Xoshiro256Plus::seed_from_u64(FCM_DEFAULT_SEED),
            seed: Some(FCM_DEFAULT_SEED),
        })
    }

    /// Change the fuzzifier m (must be > 1).
    pub fn fuzzifier(mut self, m: f32) -> Self {
        self.0.fuzzifier = m;
        self
    }

    /// Change the convergence tolerance (must be > 0).
    pub fn tolerance(mut self, tolerance: f32) -> Self {
        self.0.tolerance = tolerance;
        self
    }

    /// Change the iteration cap (cannot be 0).
    pub fn max_iterations(mut self, max_iterations: usize) -> Self {
        self.0.max_iterations = max_iterations;
        self
    }

    /// Change the initialisation strategy.
    pub fn init_method(mut self, init: FcmInit) -> Self {
        self.0.init = init;
        self
    }

    /// Use this generator (its seed is then unknown to [`FcmValidParams::seed`]).
    pub fn with_rng(mut self, rng: Xoshiro256Plus) -> Self {
        self.0.rng = rng;
        self.0.seed = None;
        self
    }

    /// Use `Xoshiro256Plus::seed_from_u64(seed)`.
    pub fn seed(mut self, seed: u64) -> Self {
        self.0.rng = Xoshiro256Plus::seed_from_u64(seed);
        self.0.seed = Some(seed);
        self
    }
}

impl ParamGuard for FcmParams {
    type Checked = FcmValidParams;
    type Error = FcmParamsError;

    fn check_ref(&self) -> Result<&FcmValidParams, FcmParamsError> {
        let p = &self.0;
        if p.n_clusters == 0 {
            Err(FcmParamsError::NClusters)
        } else if !(p.fuzzifier > 1.0 && p.fuzzifier.is_finite()) {
            Err(FcmParamsError::Fuzzifier)
        } else if p.tolerance.is_nan() || p.tolerance <= 0.0 {
            Err(FcmParamsError::Tolerance)
        } else if p.max_iterations == 0 {
            Err(FcmParamsError::MaxIterations)
        } else {
            Ok(p)
        }
    }

    fn check(self) -> Result<FcmValidParams, FcmParamsError> {
        self.check_ref()?;
        Ok(self.0)
    }
}

impl FcmValidParams {
    /// Number of clusters c.
    pub fn n_clusters(&self) -> usize {
        self.n_clusters
    }
    /// Fuzzifier m (> 1).
    pub fn fuzzifier(&self) -> f32 {
        self.fuzzifier
    }
    /// Convergence tolerance on centre movement or relative objective decrease.
    pub fn tolerance(&self) -> f32 {
        self.tolerance
    }
    /// Iteration cap.
    pub fn max_iterations(&self) -> usize {
        self.max_iterations
    }
    /// Initialisation strategy.
    pub fn init(&self) -> &FcmInit {
        &self.init
    }
    /// The generator (cloned at every fit, so fitting twice gives the same model).
    pub fn rng(&self) -> &Xoshiro256Plus {
        &self.rng
    }
    /// The seed, when the generator was made from one.
    pub fn seed(&self) -> Option<u64> {
        self.seed
    }
}

/// An invalid hyperparameter; one variant per rule.
#[derive(Error, Debug, Clone, Copy, PartialEq, Eq)]
pub enum FcmParamsError {
    #[error("n_clusters cannot be 0")]
    NClusters,
    #[error("fuzzifier must be greater than 1")]
    Fuzzifier,
    #[error("tolerance must be greater than 0")]
    Tolerance,
    #[error("max_iterations cannot be 0")]
    MaxIterations,
}

/// Fitting fuzzy c-means failed.
#[derive(Error, Debug)]
pub enum FcmError {
    #[error("invalid hyperparameter: {0}")]
    InvalidParams(#[from] FcmParamsError),
    #[error("fuzzy c-means needs at least n_clusters = {n_clusters} samples, got {n_samples}")]
    NotEnoughSamples { n_samples: usize, n_clusters: usize },
    #[error("sample {row} has a non-finite feature value")]
    NonFinite { row: usize },
    #[error("{n_weights} weights for {n_samples} samples")]
    WeightsLength { n_weights: usize, n_samples: usize },
    #[error("weight {index} is {value}; weights must be finite and >= 0 with a positive sum")]
    BadWeight { index: usize, value: f32 },
    #[error("initial centres are {got_rows}x{got_cols}, expected {n_clusters}x{n_features}")]
    InitShape {
        got_rows: usize,
        got_cols: usize,
        n_clusters: usize,
        n_features: usize,
    },
    #[error(transparent)]
    Linfa(#[from] linfa::Error),
}
