//! Fuzzy c-means (FCM) clustering on `f32` features with the L2 distance, weighted as in
//! single-pass FCM (Hore et al.), shaped like a linfa algorithm: [`FcmParams`] →
//! [`FcmValidParams`] → `Fit`/`FitWith` → [`FuzzyCMeans`], whose `Predict` gives memberships.
//!
//! # Theory
//!
//! FCM (Bezdek 1981) gives every sample `x_i` a membership `u_ij ∈ [0, 1]` in every cluster `j`,
//! with `Σ_j u_ij = 1`, and minimises the weighted objective
//!
//! ```text
//! J_m = Σ_i w_i Σ_j u_ij^m d_ij²,        d_ij = ‖x_i − v_j‖₂
//! ```
//!
//! by alternating the two closed-form minimisers
//!
//! ```text
//! u_ij = 1 / Σ_k (d_ij² / d_ik²)^(1/(m−1))        (for m = 2: u_ij = 1 / Σ_k d_ij²/d_ik²)
//! v_j  = Σ_i w_i u_ij^m x_i / Σ_i w_i u_ij^m
//! ```
//!
//! so `J_m` never rises. A sample lying exactly on a centre (`d_ij = 0`) gets membership 1 in
//! that cluster (the first such cluster if several centres coincide) and 0 elsewhere. The sample
//! weights `w_i` let one weighted point stand for `w_i` identical points, which is how the exemplar
//! bank re-clusters old exemplars (weighted by the chips they stand for) together with new chips
//! (single-pass FCM, Hore, Hall & Goldgof 2007). As m → 1 the memberships become hard and FCM
//! becomes k-means; larger m gives softer clusters.
//!
//! The loop stops when no centre moves more than `tolerance` or when `J_m` falls by less than
//! `tolerance · J_m`; reaching `max_iterations` first is reported by
//! [`FuzzyCMeans::converged`] returning `false`, not by an error.
//!
//! # Example
//!
//! ```
//! use linfa::traits::{Fit, Predict};
//! use linfa::DatasetBase;
//! use ndarray::array;
//! use rand::SeedableRng;
//! use rand_xoshiro::Xoshiro256Plus;
//! use terramem::bank::fcm::FuzzyCMeans;
//!
//! let x = array![[0.0f32, 0.0], [0.1, 0.0], [10.0, 10.0], [10.1, 10.0]];
//! let model = FuzzyCMeans::params(2)
//!     .with_rng(Xoshiro256Plus::seed_from_u64(7))
//!     .fit(&DatasetBase::from(x.clone()))
//!     .unwrap();
//! let u = model.predict(&x); // (n_samples, n_clusters)
//! let (j, _) = model.nearest(x.row(0));
//! assert!(u[[0, j]] > 0.99 && u[[1, j]] > 0.99);
//! assert!((u.row(2).sum() - 1.0).abs() < 1e-6);
//! ```

use linfa::traits::{Fit, FitWith, PredictInplace};
use linfa::DatasetBase;
use ndarray::{Array2, ArrayBase, ArrayView1, ArrayView2, Data, Ix2};
use rand::Rng;
use rand_xoshiro::Xoshiro256Plus;
use serde::{Deserialize, Serialize};

pub use super::fcm_params::{
    FcmError, FcmInit, FcmParams, FcmParamsError, FcmValidParams, FCM_DEFAULT_SEED,
};

/// A fitted fuzzy c-means model: the centres and how the fit went.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FuzzyCMeans {
    /// `(n_clusters, n_features)`
    centres: Array2<f32>,
    fuzzifier: f32,
    objective: f64,
    objective_history: Vec<f64>,
    n_iterations: usize,
    converged: bool,
}

impl FuzzyCMeans {
    /// Hyperparameters for `n_clusters` clusters; see [`FcmParams::new`] for the defaults.
    pub fn params(n_clusters: usize) -> FcmParams {
        FcmParams::new(n_clusters)
    }

    /// The centres, `(n_clusters, n_features)`.
    pub fn centres(&self) -> &Array2<f32> {
        &self.centres
    }

    /// The fuzzifier m the model was fitted with (also used by `predict`).
    pub fn fuzzifier(&self) -> f32 {
        self.fuzzifier
    }

    /// `J_m` for the final centres with their optimal memberships.
    pub fn objective(&self) -> f64 {
        self.objective
    }

    /// `J_m` after every membership update, first to last (the last equals [`Self::objective`]).
    /// Non-increasing up to rounding.
    pub fn objective_history(&self) -> &[f64] {
        &self.objective_history
    }

    /// Number of centre updates done (the final centres are the result of this many updates).
    pub fn n_iterations(&self) -> usize {
        self.n_iterations
    }

    /// Whether the tolerance was met before `max_iterations`.
    pub fn converged(&self) -> bool {
        self.converged
    }

    /// The closest centre to `x` (`(n_features,)`) and the L2 distance to it (not squared).
    pub fn nearest(&self, x: ArrayView1<f32>) -> (usize, f32) {
        let nf = self.centres.ncols();
        let (mut best, mut best_d2) = (0usize, f32::INFINITY);
        match (x.as_slice(), self.centres.as_slice()) {
            (Some(xs), Some(cs)) if nf > 0 => {
                for (j, c) in cs.chunks_exact(nf).enumerate() {
                    let d2 = sq_dist(xs, c);
                    if d2 < best_d2 {
                        best = j;
                        best_d2 = d2;
                    }
                }
            }
            _ => {
                for (j, c) in self.centres.rows().into_iter().enumerate() {
                    let d2: f32 = x.iter().zip(c.iter()).map(|(a, b)| (a - b) * (a - b)).sum();
                    if d2 < best_d2 {
                        best = j;
                        best_d2 = d2;
                    }
                }
            }
        }
        (best, best_d2.max(0.0).sqrt())
    }

    /// Memberships of one sample `x` (`(n_features,)`) into `u` (`(n_clusters,)`).
    /// `d2` is scratch of length `n_clusters`.
    pub fn memberships_into(&self, x: ArrayView1<f32>, d2: &mut [f32], u: &mut [f32]) {
        let x = x.to_vec();
        let nf = self.centres.ncols();
        for (j, c) in self.centres.rows().into_iter().enumerate() {
            if let Some(slot) = d2.get_mut(j) {
                *slot = match c.as_slice() {
                    Some(c) if nf > 0 => sq_dist(&x, c),
                    _ => x.iter().zip(c.iter()).map(|(a, b)| (a - b) * (a - b)).sum(),
                };
            }
        }
        memberships_from_d2(d2, self.fuzzifier, u);
    }
}

impl<D: Data<Elem = f32>> PredictInplace<ArrayBase<D, Ix2>, Array2<f32>> for FuzzyCMeans {
    /// Memberships of every row of `x` (`(n_samples, n_features)`) into `y`
    /// (`(n_samples, n_clusters)`); each row sums to 1.
    fn predict_inplace(&self, x: &ArrayBase<D, Ix2>, y: &mut Array2<f32>) {
        let c = self.centres.nrows();
        let mut d2 = vec![0.0f32; c];
        for (row, mut out) in x.rows().into_iter().zip(y.rows_mut()) {
            match out.as_slice_mut() {
                Some(u) => self.memberships_into(row, &mut d2, u),
                None => {
                    let mut u = vec![0.0f32; c];
                    self.memberships_into(row, &mut d2, &mut u);
                    for (o, v) in out.iter_mut().zip(u) {
                        *o = v;
                    }
                }
            }
        }
    }

    fn default_target(&self, x: &ArrayBase<D, Ix2>) -> Array2<f32> {
        Array2::zeros((x.nrows(), self.centres.nrows()))
    }
}

impl<T> Fit<Array2<f32>, T, FcmError> for FcmValidParams {
    type Object = FuzzyCMeans;

    /// Fit on `dataset.records` `(n_samples, n_features)`; `dataset.weights`, when not empty,
    /// are sample weights `(n_samples,)`.
    fn fit(&self, dataset: &DatasetBase<Array2<f32>, T>) -> Result<FuzzyCMeans, FcmError> {
        self.fit_weighted(None, dataset.records.view(), dataset.weights())
    }
}

impl<'a, T: 'a> FitWith<'a, Array2<f32>, T, FcmError> for FcmValidParams {
    type ObjectIn = Option<&'a FuzzyCMeans>;
    type ObjectOut = FuzzyCMeans;

    /// Continue from `model`'s centres (warm start) or, with `None`, act like `fit`.
    fn fit_with(
        &self,
        model: Option<&'a FuzzyCMeans>,
        dataset: &'a DatasetBase<Array2<f32>, T>,
    ) -> Result<FuzzyCMeans, FcmError> {
        self.fit_weighted(
            model.map(|m| m.centres.view()),
            dataset.records.view(),
            dataset.weights(),
        )
    }
}

impl FcmValidParams {
    /// The centres the iteration starts from: given, precomputed, drawn at random, or by
    /// weighted k-means++ (the default).
    fn initial_centres(
        &self,
        init_centres: Option<ArrayView2<f32>>,
        xs: &[f32],
        (n, nf): (usize, usize),
        w: Option<&[f32]>,
        rng: &mut Xoshiro256Plus,
    ) -> Result<Vec<f32>, FcmError> {
        let c = self.n_clusters();
        let precomputed = match self.init() {
            FcmInit::Precomputed(a) => Some(a.view()),
            _ => None,
        };
        let given = match init_centres {
            Some(v) => Some(v.reborrow()),
            None => precomputed,
        };
        let centres: Vec<f32> = if let Some(v) = given {
            if v.dim() != (c, nf) {
                return Err(FcmError::InitShape {
                    got_rows: v.nrows(),
                    got_cols: v.ncols(),
                    n_clusters: c,
                    n_features: nf,
                });
            }
            v.iter().copied().collect()
        } else if matches!(self.init(), FcmInit::Random) {
            let idx = rand::seq::index::sample(rng, n, c).into_vec();
            let mut v = Vec::with_capacity(c * nf);
            for i in idx {
                v.extend_from_slice(&xs[i * nf..(i + 1) * nf]);
            }
            v
        } else {
            kmeans_plusplus(xs, nf, w, c, rng)
        };
        Ok(centres)
    }

    /// The one fitting path behind `fit` and `fit_with`.
    ///
    /// * `init_centres`: `(n_clusters, n_features)` warm start; overrides [`FcmInit`].
    /// * `records`: `(n_samples, n_features)`.
    /// * `weights`: `(n_samples,)` sample weights, or `None` for all ones.
    pub fn fit_weighted(
        &self,
        init_centres: Option<ArrayView2<f32>>,
        records: ArrayView2<f32>,
        weights: Option<&[f32]>,
    ) -> Result<FuzzyCMeans, FcmError> {
        let (n, nf) = records.dim();
        let c = self.n_clusters();
        if n < c {
            return Err(FcmError::NotEnoughSamples {
                n_samples: n,
                n_clusters: c,
            });
        }
        let x = records.as_standard_layout();
        let xs: &[f32] = x.as_slice().unwrap_or(&[]);
        if let Some(row) = (0..n).find(|&i| {
            xs.get(i * nf..(i + 1) * nf)
                .is_none_or(|r| r.iter().any(|v| !v.is_finite()))
        }) {
            return Err(FcmError::NonFinite { row });
        }
        let w = check_weights(weights, n)?;
        let m = self.fuzzifier();

        let mut rng = self.rng().clone();
        let mut centres =
            self.initial_centres(init_centres, xs, (n, nf), w.as_deref(), &mut rng)?;

        let mut pass = Pass::new(c, nf);
        let mut history: Vec<f64> = Vec::new();
        let mut converged = false;
        let mut n_iterations = 0;
        // Whether `history.last()` is J_m of the current centres.
        let mut objective_current = false;
        let tol = f64::from(self.tolerance());
        while n_iterations < self.max_iterations() {
            let j = pass.run(xs, w.as_deref(), &centres, m, true);
            let objective_settled = history
                .last()
                .is_some_and(|&prev| prev - j <= tol * j.abs());
            history.push(j);
            objective_current = true;
            if objective_settled {
                // J_m barely moved: keep these centres, whose objective is known.
                converged = true;
                break;
            }
            let mut movement2 = 0.0f64;
            for k in 0..c {
                let den = pass.den[k];
                if den > 0.0 {
                    let mut mv = 0.0f64;
                    for f in 0..nf {
                        let new = (pass.num_t[f * c + k] / den) as f32;
                        let diff = f64::from(new - centres[k * nf + f]);
                        mv += diff * diff;
                        centres[k * nf + f] = new;
                    }
                    movement2 = movement2.max(mv);
                }
            }
            n_iterations += 1;
            objective_current = false;
            if movement2.sqrt() <= tol {
                converged = true;
                break;
            }
        }
        if !objective_current {
            history.push(pass.run(xs, w.as_deref(), &centres, m, false));
        }
        let objective = history.last().copied().unwrap_or(0.0);
        let centres =
            Array2::from_shape_vec((c, nf), centres).map_err(|_| FcmError::InitShape {
                got_rows: 0,
                got_cols: 0,
                n_clusters: c,
                n_features: nf,
            })?;
        tracing::debug!(
            n_samples = n,
            n_clusters = c,
            n_iterations,
            converged,
            objective,
            "fuzzy c-means fitted"
        );
        Ok(FuzzyCMeans {
            centres,
            fuzzifier: m,
            objective,
            objective_history: history,
            n_iterations,
            converged,
        })
    }
}

/// `None` when all weights are 1 (or none were given), else the checked weights.
fn check_weights(weights: Option<&[f32]>, n: usize) -> Result<Option<Vec<f32>>, FcmError> {
    let Some(w) = weights.filter(|w| !w.is_empty()) else {
        return Ok(None);
    };
    if w.len() != n {
        return Err(FcmError::WeightsLength {
            n_weights: w.len(),
            n_samples: n,
        });
    }
    if let Some((index, &value)) = w
        .iter()
        .enumerate()
        .find(|(_, v)| !v.is_finite() || **v < 0.0)
    {
        return Err(FcmError::BadWeight { index, value });
    }
    if w.iter().map(|&v| f64::from(v)).sum::<f64>() <= 0.0 {
        return Err(FcmError::BadWeight {
            index: 0,
            value: 0.0,
        });
    }
    Ok(Some(w.to_vec()))
}

/// `Σ a_k b_k` (or `Σ a_k` without `b`) with eight independent partial sums, so that the
/// reduction is not one serial chain of dependent adds.
#[inline]
pub(crate) fn lane_dot(a: &[f32], b: Option<&[f32]>) -> f32 {
    let mut acc = [0.0f32; 8];
    let ca = a.chunks_exact(8);
    let ra = ca.remainder();
    let mut tail = 0.0f32;
    match b {
        Some(b) => {
            let cb = b.chunks_exact(8);
            let rb = cb.remainder();
            for (x, y) in ca.zip(cb) {
                for l in 0..8 {
                    acc[l] += x[l] * y[l];
                }
            }
            tail = ra.iter().zip(rb).map(|(x, y)| x * y).sum();
        }
        None => {
            for x in ca {
                for l in 0..8 {
                    acc[l] += x[l];
                }
            }
            tail += ra.iter().sum::<f32>();
        }
    }
    acc.iter().sum::<f32>() + tail
}

/// Squared L2 distance of two equally long slices.
#[inline]
pub(crate) fn sq_dist(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

/// FCM memberships `u` (`(n_clusters,)`) from squared distances `d2` (`(n_clusters,)`).
///
/// Computed relative to the smallest distance, `a_k = (d²_min / d²_k)^(1/(m−1))`,
/// `u_k = a_k / Σ a`, which is the textbook formula without overflow for m near 1; m = 2 skips
/// `powf`. A zero distance gives membership 1 to the first cluster at distance 0.
#[inline]
pub(crate) fn memberships_from_d2(d2: &[f32], m: f32, u: &mut [f32]) {
    let dmin = d2
        .iter()
        .fold(f32::INFINITY, |a, &b| if b < a { b } else { a });
    if dmin.is_nan() || dmin <= 0.0 {
        let imin = d2.iter().position(|&d| d <= dmin).unwrap_or(0);
        u.iter_mut().for_each(|v| *v = 0.0);
        if let Some(v) = u.get_mut(imin) {
            *v = 1.0;
        }
        return;
    }
    if m == 2.0 {
        for (uk, &d) in u.iter_mut().zip(d2) {
            *uk = dmin / d;
        }
    } else {
        let p = 1.0 / (m - 1.0);
        for (uk, &d) in u.iter_mut().zip(d2) {
            *uk = (dmin / d).powf(p);
        }
    }
    let inv = 1.0 / lane_dot(u, None);
    u.iter_mut().for_each(|v| *v *= inv);
}

/// Scratch and accumulators for one pass over the samples. Centres and sums are kept
/// feature-major, `(n_features, n_clusters)`, so the inner loops run over the clusters and
/// vectorise; sums go through f32 blocks of [`Pass::BLOCK`] samples into f64.
struct Pass {
    c: usize,
    nf: usize,
    /// `(n_features, n_clusters)`
    centres_t: Vec<f32>,
    /// `(n_clusters,)`
    d2: Vec<f32>,
    /// `(n_clusters,)`
    u: Vec<f32>,
    /// `(n_features, n_clusters)`, block sums of `w u^m x`
    block_num: Vec<f32>,
    /// `(n_clusters,)`, block sums of `w u^m`
    block_den: Vec<f32>,
    /// `(n_features, n_clusters)`, Σ_i w_i u_ij^m x_if
    num_t: Vec<f64>,
    /// `(n_clusters,)`, Σ_i w_i u_ij^m
    den: Vec<f64>,
}

impl Pass {
    const BLOCK: usize = 256;

    fn new(c: usize, nf: usize) -> Self {
        Self {
            c,
            nf,
            centres_t: vec![0.0; c * nf],
            d2: vec![0.0; c],
            u: vec![0.0; c],
            block_num: vec![0.0; c * nf],
            block_den: vec![0.0; c],
            num_t: vec![0.0; c * nf],
            den: vec![0.0; c],
        }
    }

    fn flush(&mut self) {
        for (a, b) in self.num_t.iter_mut().zip(self.block_num.iter_mut()) {
            *a += f64::from(*b);
            *b = 0.0;
        }
        for (a, b) in self.den.iter_mut().zip(self.block_den.iter_mut()) {
            *a += f64::from(*b);
            *b = 0.0;
        }
    }

    /// Memberships of every sample of `xs` (`(n_samples, n_features)` flat) for `centres`
    /// (`(n_clusters, n_features)` flat); returns `J_m`, and with `accumulate` leaves the sums
    /// of the next centres in `num_t` / `den`.
    fn run(
        &mut self,
        xs: &[f32],
        w: Option<&[f32]>,
        centres: &[f32],
        m: f32,
        accumulate: bool,
    ) -> f64 {
        let (c, nf) = (self.c, self.nf);
        for k in 0..c {
            for f in 0..nf {
                self.centres_t[f * c + k] = centres[k * nf + f];
            }
        }
        self.num_t.iter_mut().for_each(|v| *v = 0.0);
        self.den.iter_mut().for_each(|v| *v = 0.0);
        if nf == 0 {
            return 0.0;
        }
        let mut objective = 0.0f64;
        for (i, x) in xs.chunks_exact(nf).enumerate() {
            self.d2.iter_mut().for_each(|v| *v = 0.0);
            for (&xf, ct) in x.iter().zip(self.centres_t.chunks_exact(c)) {
                for (d, &cv) in self.d2.iter_mut().zip(ct) {
                    let t = xf - cv;
                    *d += t * t;
                }
            }
            let wi = w.map_or(1.0, |w| w[i]);
            // After this block `u` holds w_i u_ij^m.
            let dmin = self
                .d2
                .iter()
                .fold(f32::INFINITY, |a, &b| if b < a { b } else { a });
            if m == 2.0 && dmin > 0.0 {
                // a_k = d²_min / d²_k, s = Σ a: u_k = a_k / s, and J_i = Σ u_k² d²_k = d²_min / s.
                for (uk, &d) in self.u.iter_mut().zip(&self.d2) {
                    *uk = dmin / d;
                }
                let sum = lane_dot(&self.u, None);
                objective += f64::from(wi) * f64::from(dmin / sum);
                let scale = wi / (sum * sum);
                self.u.iter_mut().for_each(|v| *v = *v * *v * scale);
            } else {
                memberships_from_d2(&self.d2, m, &mut self.u);
                if m == 2.0 {
                    self.u.iter_mut().for_each(|v| *v *= *v);
                } else {
                    self.u.iter_mut().for_each(|v| *v = v.powf(m));
                }
                let ji = lane_dot(&self.u, Some(&self.d2));
                objective += f64::from(wi) * f64::from(ji);
                self.u.iter_mut().for_each(|v| *v *= wi);
            }
            if accumulate {
                for (b, &um) in self.block_den.iter_mut().zip(&self.u) {
                    *b += um;
                }
                for (&xf, bn) in x.iter().zip(self.block_num.chunks_exact_mut(c)) {
                    for (b, &um) in bn.iter_mut().zip(&self.u) {
                        *b += um * xf;
                    }
                }
                if (i + 1) % Self::BLOCK == 0 {
                    self.flush();
                }
            }
        }
        if accumulate {
            self.flush();
        }
        objective
    }
}

/// Seeded weighted k-means++: the first centre drawn by weight, each next one with probability
/// proportional to `w_i · d_i²`. Returns `(n_clusters, n_features)` flat.
fn kmeans_plusplus(
    xs: &[f32],
    nf: usize,
    w: Option<&[f32]>,
    c: usize,
    rng: &mut Xoshiro256Plus,
) -> Vec<f32> {
    let n = xs.len().checked_div(nf).unwrap_or(0);
    let mut centres = Vec::with_capacity(c * nf);
    if n == 0 {
        return vec![0.0; c * nf];
    }
    let weight = |i: usize| f64::from(w.map_or(1.0, |w| w[i]));
    // Draw an index with probability proportional to `scores`; `None` if they are all 0.
    let draw = |rng: &mut Xoshiro256Plus, scores: &[f64], total: f64| -> Option<usize> {
        if total.is_nan() || total <= 0.0 {
            return None;
        }
        let r = rng.gen::<f64>() * total;
        let mut acc = 0.0;
        let mut last = None;
        for (i, &s) in scores.iter().enumerate() {
            if s > 0.0 {
                acc += s;
                last = Some(i);
                if acc > r {
                    return Some(i);
                }
            }
        }
        last
    };
    let mut scores: Vec<f64> = (0..n).map(weight).collect();
    let total: f64 = scores.iter().sum();
    let first = draw(rng, &scores, total).unwrap_or(0);
    centres.extend_from_slice(&xs[first * nf..(first + 1) * nf]);
    let mut mind2 = vec![f32::INFINITY; n];
    for k in 1..c {
        let last = &centres[(k - 1) * nf..k * nf];
        let mut total = 0.0f64;
        for (i, (md, x)) in mind2.iter_mut().zip(xs.chunks_exact(nf)).enumerate() {
            *md = md.min(sq_dist(x, last));
            scores[i] = weight(i) * f64::from(*md);
            total += scores[i];
        }
        // All points sit on chosen centres: any point will do.
        let next = draw(rng, &scores, total).unwrap_or_else(|| rng.gen_range(0..n));
        let row = xs[next * nf..(next + 1) * nf].to_vec();
        centres.extend_from_slice(&row);
    }
    centres
}

#[cfg(test)]
mod tests {
    use super::*;
    use linfa::traits::Predict;
    use linfa::ParamGuard;
    use linfa_clustering::KMeans;
    use ndarray::{array, Array1, Axis};
    use rand::SeedableRng;

    /// `n_per` points around each centre, uniform noise of half-width `spread`.
    fn blobs(centres: &[[f32; 2]], n_per: usize, spread: f32, seed: u64) -> Array2<f32> {
        let mut rng = Xoshiro256Plus::seed_from_u64(seed);
        let mut v = Vec::new();
        for c in centres {
            for _ in 0..n_per {
                for &cf in c {
                    v.push(cf + rng.gen_range(-spread..spread));
                }
            }
        }
        Array2::from_shape_vec((centres.len() * n_per, 2), v).unwrap()
    }

    const CENTRES: [[f32; 2]; 3] = [[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]];

    /// Plain textbook FCM in f64, fixed number of iterations, no tricks.
    fn reference_fcm(x: &Array2<f32>, init: &Array2<f32>, m: f64, iters: usize) -> Array2<f64> {
        let x = x.mapv(f64::from);
        let mut v = init.mapv(f64::from);
        let (n, c) = (x.nrows(), v.nrows());
        for _ in 0..iters {
            let mut u = Array2::<f64>::zeros((n, c));
            for i in 0..n {
                let d: Vec<f64> = (0..c)
                    .map(|j| (&x.row(i) - &v.row(j)).mapv(|a| a * a).sum())
                    .collect();
                for j in 0..c {
                    let s: f64 = (0..c).map(|k| (d[j] / d[k]).powf(1.0 / (m - 1.0))).sum();
                    u[[i, j]] = 1.0 / s;
                }
            }
            for j in 0..c {
                let um: Vec<f64> = (0..n).map(|i| u[[i, j]].powf(m)).collect();
                let s: f64 = um.iter().sum();
                for f in 0..x.ncols() {
                    v[[j, f]] = (0..n).map(|i| um[i] * x[[i, f]]).sum::<f64>() / s;
                }
            }
        }
        v
    }

    #[test]
    fn objective_never_rises() {
        let x = blobs(&CENTRES, 50, 3.0, 1);
        for m in [1.5f32, 2.0, 3.0] {
            let model = FuzzyCMeans::params(4)
                .fuzzifier(m)
                .tolerance(1e-7)
                .fit(&DatasetBase::from(x.clone()))
                .unwrap();
            let h = model.objective_history();
            assert!(h.len() >= 3);
            for pair in h.windows(2) {
                assert!(pair[1] <= pair[0] * (1.0 + 1e-5), "m={m}: {pair:?}");
            }
            assert_eq!(*h.last().unwrap(), model.objective());
        }
    }

    #[test]
    fn memberships_sum_to_one() {
        let x = blobs(&CENTRES, 30, 4.0, 2);
        for m in [1.3f32, 2.0] {
            let model = FuzzyCMeans::params(5)
                .fuzzifier(m)
                .fit(&DatasetBase::from(x.clone()))
                .unwrap();
            let u = model.predict(&x);
            assert_eq!(u.dim(), (x.nrows(), 5));
            for row in u.rows() {
                assert!((row.sum() - 1.0).abs() < 1e-5);
                assert!(row.iter().all(|&v| (0.0..=1.0 + 1e-6).contains(&v)));
            }
        }
    }

    #[test]
    fn zero_distance_gives_full_membership() {
        let x = blobs(&CENTRES, 20, 1.0, 3);
        let model = FuzzyCMeans::params(3)
            .fit(&DatasetBase::from(x.clone()))
            .unwrap();
        let u = model.predict(model.centres());
        for (j, row) in u.rows().into_iter().enumerate() {
            for (k, &v) in row.iter().enumerate() {
                assert_eq!(v, if k == j { 1.0 } else { 0.0 });
            }
        }
        // A training sample on an initial centre (k-means++ picks samples) must not give NaN.
        let init = x.select(Axis(0), &[0, 20, 40]);
        let model = FuzzyCMeans::params(3)
            .init_method(FcmInit::Precomputed(init))
            .fit(&DatasetBase::from(x.clone()))
            .unwrap();
        assert!(model.centres().iter().all(|v| v.is_finite()));
        assert!(model.objective().is_finite());
    }

    #[test]
    fn recovers_separated_blobs() {
        let x = blobs(&CENTRES, 40, 1.0, 4);
        let model = FuzzyCMeans::params(3)
            .fit(&DatasetBase::from(x.clone()))
            .unwrap();
        assert!(model.converged());
        let mut seen = Vec::new();
        for b in 0..3 {
            let (j0, _) = model.nearest(x.row(b * 40));
            for i in 0..40 {
                assert_eq!(model.nearest(x.row(b * 40 + i)).0, j0);
            }
            // centre close to the blob mean (FCM pulls slightly toward the other blobs)
            let mean = x
                .slice(ndarray::s![b * 40..(b + 1) * 40, ..])
                .mean_axis(Axis(0))
                .unwrap();
            let d = (&model.centres().row(j0) - &mean)
                .mapv(|a| a * a)
                .sum()
                .sqrt();
            assert!(d < 0.1, "blob {b}: centre off by {d}");
            seen.push(j0);
        }
        seen.sort();
        assert_eq!(seen, vec![0, 1, 2]);
    }

    #[test]
    fn matches_reference_implementation() {
        let x = blobs(&CENTRES, 25, 4.0, 5);
        let init = x.select(Axis(0), &[3, 30, 60, 7]);
        // a tiny shift so that no sample sits exactly on a centre (the reference would divide by 0)
        let init = init.mapv(|v| v + 0.01);
        for m in [2.0f32, 1.7] {
            let iters = 15;
            let model = FuzzyCMeans::params(4)
                .fuzzifier(m)
                .tolerance(1e-12)
                .max_iterations(iters)
                .init_method(FcmInit::Precomputed(init.clone()))
                .fit(&DatasetBase::from(x.clone()))
                .unwrap();
            assert_eq!(model.n_iterations(), iters);
            assert!(!model.converged());
            let reference = reference_fcm(&x, &init, f64::from(m), iters);
            for (a, b) in model.centres().iter().zip(reference.iter()) {
                assert!((f64::from(*a) - b).abs() < 1e-4, "m={m}: {a} vs {b}");
            }
        }
    }

    #[test]
    fn duplicate_equals_weight_two() {
        let x = blobs(&CENTRES, 10, 3.0, 6);
        let init = x.select(Axis(0), &[0, 10, 20]).mapv(|v| v + 0.05);
        let params = FuzzyCMeans::params(3)
            .init_method(FcmInit::Precomputed(init))
            .tolerance(1e-9)
            .max_iterations(30)
            .check()
            .unwrap();
        let mut dup = x.clone();
        dup.push_row(x.row(5)).unwrap();
        dup.push_row(x.row(17)).unwrap();
        let a = params.fit(&DatasetBase::from(dup)).unwrap();
        let mut w = Array1::<f32>::ones(x.nrows());
        w[5] = 2.0;
        w[17] = 2.0;
        let b = params
            .fit(&DatasetBase::from(x.clone()).with_weights(w))
            .unwrap();
        for (p, q) in a.centres().iter().zip(b.centres().iter()) {
            assert!((p - q).abs() < 1e-5, "{p} vs {q}");
        }
        assert!((a.objective() - b.objective()).abs() < 1e-6 * a.objective());
    }

    #[test]
    fn near_one_fuzzifier_approaches_kmeans() {
        let x = blobs(
            &[[0.0, 0.0], [6.0, 0.0], [0.0, 6.0], [6.0, 6.0]],
            40,
            2.5,
            7,
        );
        let km = KMeans::params_with_rng(4, Xoshiro256Plus::seed_from_u64(3))
            .fit(&DatasetBase::from(x.clone()))
            .unwrap();
        let kc = km.centroids().clone();
        let fcm = FuzzyCMeans::params(4)
            .fuzzifier(1.05)
            .init_method(FcmInit::Precomputed(kc.clone()))
            .tolerance(1e-7)
            .max_iterations(300)
            .fit(&DatasetBase::from(x.clone()))
            .unwrap();
        let labels: Array1<usize> = km.predict(&x);
        let mut agree = 0;
        for (i, &l) in labels.iter().enumerate() {
            if fcm.nearest(x.row(i)).0 == l {
                agree += 1;
            }
        }
        assert!(agree as f64 >= 0.98 * x.nrows() as f64, "agree {agree}");
        for (a, b) in fcm.centres().iter().zip(kc.iter()) {
            assert!((a - b).abs() < 0.15, "{a} vs {b}");
        }
        // and from its own k-means++ start it finds the same 4 centres (up to order)
        let fcm2 = FuzzyCMeans::params(4)
            .fuzzifier(1.05)
            .max_iterations(300)
            .fit(&DatasetBase::from(x.clone()))
            .unwrap();
        for c in kc.rows() {
            let (_, d) = fcm2.nearest(c);
            assert!(d < 0.3, "k-means centre {c} unmatched ({d})");
        }
    }

    #[test]
    fn warm_start_goes_through_fit_with() {
        let x = blobs(&CENTRES, 30, 2.0, 8);
        let ds = DatasetBase::from(x.clone());
        let p = FuzzyCMeans::params(3).check().unwrap();
        let first = p.fit(&ds).unwrap();
        let again = p.fit_with(Some(&first), &ds).unwrap();
        assert!(again.n_iterations() <= 2);
        for (a, b) in first.centres().iter().zip(again.centres().iter()) {
            assert!((a - b).abs() < 1e-3);
        }
        let cold = p.fit_with(None, &ds).unwrap();
        assert_eq!(cold, first);
        let wrong = FuzzyCMeans::params(2).check().unwrap();
        assert!(matches!(
            wrong.fit_with(Some(&first), &ds),
            Err(FcmError::InitShape { .. })
        ));
    }

    #[test]
    fn n_clusters_cannot_be_zero() {
        assert_eq!(
            FuzzyCMeans::params(0).check().unwrap_err(),
            FcmParamsError::NClusters
        );
    }

    #[test]
    fn fuzzifier_must_exceed_one() {
        for m in [1.0f32, 0.5, f32::NAN] {
            assert_eq!(
                FuzzyCMeans::params(2).fuzzifier(m).check().unwrap_err(),
                FcmParamsError::Fuzzifier
            );
        }
    }

    #[test]
    fn tolerance_must_be_positive() {
        assert_eq!(
            FuzzyCMeans::params(2).tolerance(0.0).check().unwrap_err(),
            FcmParamsError::Tolerance
        );
    }

    #[test]
    fn max_iterations_cannot_be_zero() {
        assert_eq!(
            FuzzyCMeans::params(2)
                .max_iterations(0)
                .check()
                .unwrap_err(),
            FcmParamsError::MaxIterations
        );
    }

    #[test]
    fn bad_data_is_an_error_not_a_panic() {
        let p = FuzzyCMeans::params(3);
        let x = array![[0.0f32, 1.0], [1.0, 2.0]];
        assert!(matches!(
            p.fit(&DatasetBase::from(x)),
            Err(FcmError::NotEnoughSamples { .. })
        ));
        let x = array![[0.0f32, 1.0], [f32::NAN, 2.0], [3.0, 3.0]];
        assert!(matches!(
            p.fit(&DatasetBase::from(x)),
            Err(FcmError::NonFinite { row: 1 })
        ));
        let x = array![[0.0f32, 1.0], [1.0, 2.0], [3.0, 3.0]];
        let ds = DatasetBase::from(x).with_weights(array![1.0, -1.0, 1.0]);
        assert!(matches!(
            p.fit(&ds),
            Err(FcmError::BadWeight { index: 1, .. })
        ));
    }

    #[test]
    fn autotraits() {
        fn has_autotraits<T: Send + Sync + Sized + Unpin>() {}
        has_autotraits::<FuzzyCMeans>();
        has_autotraits::<FcmParams>();
        has_autotraits::<FcmValidParams>();
        has_autotraits::<FcmParamsError>();
        has_autotraits::<FcmError>();
    }
}
