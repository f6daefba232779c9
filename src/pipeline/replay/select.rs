//! Forward feature selection (`replay --select-features`), as the paper chose its five
//! features out of a larger set: starting from none, each step adds the candidate that most
//! lowers the held-out error, until no candidate lowers it by [`SelectParams::min_gain`] or
//! [`SelectParams::max_features`] are chosen; then each chosen feature's weight is tried at
//! ½ and 2 and kept where that lowers the error too.
//!
//! The error of a set is measured the way users are scored: a bank is built from the chips
//! of the first part of each drive (in time) and predicts the chips of its last part
//! ([`super::ReplayParams::holdout`]), as logged and relit by each of [`super::RELIGHTS`]
//! (exposure and white balance drift between drives, which a time split of one drive
//! cannot show); the score is the mean over those four lightings and over resistance,
//! roughness and friction of the mean contract error. The banks here differ from the final one only in
//! the chips they see (at most [`SelectParams::max_chips`], evenly spread) and carry tiny
//! stand-in chip images.

use super::ReplayParams;
use crate::bank::{ChipLabels, ChipSource, ExemplarBank, TrainingSet};
use crate::features::{FeatureConfig, FeatureParams, Normalization};
use crate::pipeline::PipelineError;
use crate::vti::relative_error;
use image::RgbImage;
use ndarray::{Array2, Axis};
use rayon::prelude::*;
use serde::Serialize;
use std::sync::atomic::{AtomicBool, Ordering};

/// The candidates `--select-features` chooses from unless given others: brightness and the
/// brightness-invariant colour of L\*a\*b\*, and std and entropy textures at several window
/// sizes, raw and divided by the chip's L\*.
pub const CANDIDATES: [&str; 24] = [
    "L_mean",
    "L_std/L",
    "a_mean",
    "b_mean",
    "a_mean/L",
    "b_mean/L",
    "a_std/L",
    "b_std/L",
    "std3_mean",
    "std5_mean",
    "std11_mean",
    "std21_mean",
    "std3_mean/L",
    "std5_mean/L",
    "std11_mean/L",
    "std21_mean/L",
    "ent5_mean",
    "ent11_mean",
    "ent21_mean",
    "ent5_std",
    "ent11_std",
    "stdh11_mean/L",
    "stdv11_mean/L",
    "grad_mean/L",
];

/// Settings of a selection.
#[derive(Debug, Clone, PartialEq)]
pub struct SelectParams {
    /// Stop after this many features (8).
    pub max_features: usize,
    /// A step must lower the score by at least this much (0.005, half a point of error).
    pub min_gain: f64,
    /// At most this many chips build each trial bank (12 000).
    pub max_chips: usize,
}

impl Default for SelectParams {
    fn default() -> Self {
        Self {
            max_features: 8,
            min_gain: 0.005,
            max_chips: 12_000,
        }
    }
}

/// One step of the selection: the feature added (or reweighted) and the held-out error after.
#[derive(Debug, Clone, Serialize)]
pub struct Step {
    pub feature: String,
    pub weight: f32,
    /// Held-out mean contract error: resistance, roughness, friction.
    pub held_out: [Option<f64>; 3],
    /// Their mean, the score minimised.
    pub score: f64,
}

/// The outcome: the features chosen, their columns among the candidates, their weights.
#[derive(Debug, Clone, Serialize)]
pub struct Selection {
    #[serde(skip)]
    pub config: FeatureConfig,
    /// Column of each chosen feature among the candidates.
    #[serde(skip)]
    pub cols: Vec<usize>,
    pub names: Vec<String>,
    pub weights: Vec<f32>,
    pub steps: Vec<Step>,
}

/// The rows used to fit and to check, fixed for the whole selection.
struct Split<'a> {
    raw: &'a Array2<f32>,
    /// The same chips' features under each relighting.
    relit: &'a [Array2<f32>],
    labels: &'a [ChipLabels],
    fit: Vec<usize>,
    check: Vec<usize>,
}

impl Split<'_> {
    /// Held-out errors of the columns `cols` with weights `w`.
    fn score(
        &self,
        cols: &[usize],
        w: &[f32],
        params: &ReplayParams,
    ) -> Result<Step, PipelineError> {
        let fit = self.raw.select(Axis(0), &self.fit).select(Axis(1), cols);
        let norm = Normalization::fit(fit.view()).with_weights(w.to_vec());
        let mut x = fit;
        norm.apply(x.view_mut()).map_err(PipelineError::from)?;
        let n = x.nrows();
        let training = TrainingSet {
            features: x,
            chips: vec![RgbImage::new(1, 1); n],
            labels: self.fit.iter().map(|&i| self.labels[i]).collect(),
            sources: vec![ChipSource::default(); n],
            truth: Vec::new(),
            weights: Vec::new(),
            friction_min: Vec::new(),
        };
        let bank = ExemplarBank::build(&training, &params.bank_params(), Default::default())
            .map_err(PipelineError::from)?;
        let mut sums = [(0.0f64, 0u64); 3];
        let mut preds = Vec::new();
        for m in std::iter::once(self.raw).chain(self.relit) {
            let mut y = m.select(Axis(0), &self.check).select(Axis(1), cols);
            norm.apply(y.view_mut()).map_err(PipelineError::from)?;
            bank.predict_batch(y.view(), &mut preds);
            self.add_errors(&preds, &mut sums);
        }
        let held_out = sums.map(|(s, n)| (n > 0).then(|| s / n as f64));
        let present: Vec<f64> = held_out.iter().flatten().copied().collect();
        let score = if present.is_empty() {
            f64::INFINITY
        } else {
            present.iter().sum::<f64>() / present.len() as f64
        };
        Ok(Step {
            feature: String::new(),
            weight: 1.0,
            held_out,
            score,
        })
    }

    /// Adds the contract errors of `preds` (one per checked chip) to `sums`.
    fn add_errors(&self, preds: &[crate::bank::ChipPrediction], sums: &mut [(f64, u64); 3]) {
        for (p, &i) in preds.iter().zip(&self.check) {
            let l = &self.labels[i];
            for (k, (pv, lv)) in [
                (p.vti.resistance, l.resistance),
                (p.vti.roughness, l.roughness),
                (p.vti.friction, l.friction),
            ]
            .into_iter()
            .enumerate()
            {
                if let (Some(a), Some(b)) = (pv, lv) {
                    sums[k].0 += relative_error(a, b);
                    sums[k].1 += 1;
                }
            }
        }
    }
}

/// Every `step`-th of `idx`, so that at most `cap` remain, evenly spread in time.
fn thin(idx: Vec<usize>, cap: usize) -> Vec<usize> {
    let step = idx.len().div_ceil(cap.max(1)).max(1);
    idx.into_iter().step_by(step).collect()
}

/// Forward selection over the columns of `raw` (`(n_chips, n_candidates)`, raw features of
/// `candidates`), fitted on the chips not `held_out`, scored on those held out, as they are
/// and as in `relit` (the same shape, the chips relit).
#[allow(clippy::too_many_arguments)]
pub fn forward(
    raw: &Array2<f32>,
    relit: &[Array2<f32>],
    labels: &[ChipLabels],
    held_out: &[bool],
    candidates: &FeatureConfig,
    sel: &SelectParams,
    params: &ReplayParams,
    stop: &AtomicBool,
) -> Result<Selection, PipelineError> {
    let (mut fit, mut check) = (Vec::new(), Vec::new());
    for (i, &h) in held_out.iter().enumerate() {
        if h {
            check.push(i)
        } else {
            fit.push(i)
        }
    }
    if fit.is_empty() || check.len() < 20 {
        return Err(PipelineError::SelectionNeedsLabels {
            fit: fit.len(),
            check: check.len(),
        });
    }
    let split = Split {
        raw,
        relit,
        labels,
        fit: thin(fit, sel.max_chips),
        check: thin(check, sel.max_chips),
    };
    let names = candidates.feature_names();
    let mut chosen: Vec<usize> = Vec::new();
    let mut weights: Vec<f32> = Vec::new();
    let mut steps: Vec<Step> = Vec::new();
    let mut best = f64::INFINITY;
    while chosen.len() < sel.max_features.min(names.len()) {
        if stop.load(Ordering::Relaxed) {
            return Err(PipelineError::Stopped("during the feature selection"));
        }
        let trials: Vec<Result<(usize, Step), PipelineError>> = (0..names.len())
            .into_par_iter()
            .filter(|c| !chosen.contains(c))
            .map(|c| {
                let mut cols = chosen.clone();
                cols.push(c);
                let mut w = weights.clone();
                w.push(1.0);
                split.score(&cols, &w, params).map(|s| (c, s))
            })
            .collect();
        let mut trials = trials.into_iter().collect::<Result<Vec<_>, _>>()?;
        trials.sort_by(|a, b| a.1.score.total_cmp(&b.1.score).then(a.0.cmp(&b.0)));
        let Some((c, mut step)) = trials.into_iter().next() else {
            break;
        };
        if step.score > best - sel.min_gain {
            break;
        }
        best = step.score;
        step.feature = names[c].clone();
        tracing::info!(feature = %step.feature, score = step.score, "feature chosen");
        chosen.push(c);
        weights.push(1.0);
        steps.push(step);
    }
    if chosen.is_empty() {
        return Err(PipelineError::SelectionFoundNothing);
    }
    // one pass of weights: ½ or 2 where that lowers the error
    for k in 0..chosen.len() {
        for w in [0.5f32, 2.0] {
            if stop.load(Ordering::Relaxed) {
                return Err(PipelineError::Stopped("during the feature selection"));
            }
            let mut trial = weights.clone();
            trial[k] = w;
            let mut step = split.score(&chosen, &trial, params)?;
            if step.score < best - sel.min_gain {
                best = step.score;
                weights = trial;
                step.feature = names[chosen[k]].clone();
                step.weight = w;
                steps.push(step);
            }
        }
    }
    let picked: Vec<String> = chosen.iter().map(|&c| names[c].clone()).collect();
    let weighted: Vec<String> = picked
        .iter()
        .zip(&weights)
        .map(|(n, &w)| {
            if w == 1.0 {
                n.clone()
            } else {
                format!("{n}*{w}")
            }
        })
        .collect();
    let config = FeatureParams::clone(candidates.params())
        .feature_names(&weighted)
        .check()
        .map_err(PipelineError::from)?;
    Ok(Selection {
        config,
        cols: chosen,
        names: weighted,
        weights,
        steps,
    })
}
