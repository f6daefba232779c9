//! Weighted z-score normalisation of chip features: fitted on a bank's training chips, applied
//! to every chip compared with its exemplars.

use crate::features::FeatureError;
use ndarray::{ArrayView2, ArrayViewMut2, Axis};
use serde::{Deserialize, Serialize};
/// Smallest std used by [`Normalization`] (a constant feature would otherwise divide by 0).
pub const STD_FLOOR: f32 = 1e-6;

/// Weighted z-score normalisation: `weight · (x − mean) / std`, per feature. The weights set
/// how much each feature counts in the distances between chips (1 for all unless a feature
/// selection chose others).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Normalization {
    /// `(n_features,)`
    pub mean: Vec<f32>,
    /// `(n_features,)`, population std, at least [`STD_FLOOR`].
    pub std: Vec<f32>,
    /// `(n_features,)`, or empty for all 1.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub weight: Vec<f32>,
}

impl Normalization {
    /// Fits mean and std of each column of `features` `(n_samples, n_features)` (computed in
    /// f64). With no samples: mean 0, std 1.
    pub fn fit(features: ArrayView2<f32>) -> Self {
        let (n, nf) = features.dim();
        let mut mean = vec![0.0f32; nf];
        let mut std = vec![1.0f32; nf];
        if n > 0 {
            for (k, col) in features.axis_iter(Axis(1)).enumerate() {
                let m = col.iter().map(|&v| v as f64).sum::<f64>() / n as f64;
                let var = col.iter().map(|&v| (v as f64 - m).powi(2)).sum::<f64>() / n as f64;
                mean[k] = m as f32;
                std[k] = (var.sqrt() as f32).max(STD_FLOOR);
            }
        }
        Normalization {
            mean,
            std,
            weight: Vec::new(),
        }
    }

    /// The same normalisation with feature weights `(n_features,)`.
    pub fn with_weights(mut self, weight: Vec<f32>) -> Self {
        self.weight = weight;
        self
    }

    /// The weight of feature `k` (1 without weights).
    pub fn weight_of(&self, k: usize) -> f32 {
        self.weight.get(k).copied().unwrap_or(1.0)
    }

    /// The raw features of a normalised row (the inverse of [`Self::apply`]); a feature of
    /// weight 0 comes back as its mean.
    pub fn invert(&self, z: &[f32]) -> Vec<f32> {
        z.iter()
            .enumerate()
            .map(|(k, &v)| {
                let (m, s, w) = (
                    self.mean.get(k).copied().unwrap_or(0.0),
                    self.std.get(k).copied().unwrap_or(1.0),
                    self.weight_of(k),
                );
                if w == 0.0 {
                    m
                } else {
                    v / w * s + m
                }
            })
            .collect()
    }

    /// Normalises `features` `(n_samples, n_features)` in place.
    pub fn apply(&self, mut features: ArrayViewMut2<f32>) -> Result<(), FeatureError> {
        let nf = features.ncols();
        if nf != self.mean.len()
            || nf != self.std.len()
            || !(self.weight.is_empty() || self.weight.len() == nf)
        {
            return Err(FeatureError::ShapeMismatch {
                expected: self.mean.len(),
                got: nf,
            });
        }
        for mut row in features.axis_iter_mut(Axis(0)) {
            for (k, v) in row.iter_mut().enumerate() {
                *v = (*v - self.mean[k]) / self.std[k] * self.weight_of(k);
            }
        }
        Ok(())
    }
}
