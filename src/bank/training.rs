//! Chips to build a bank from: their labels, where each was seen, and the training set prepared
//! from them.

use crate::bank::BankError;
use crate::features::Normalization;
use image::RgbImage;
use ndarray::Array2;
use serde::{Deserialize, Serialize};
/// The VTI labels of one chip; `None` where nothing was measured.
pub type ChipLabels = crate::vti::Vti<Option<f64>>;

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
    /// `(n_chips,)` or empty for all 1: how many chips each one stands for (a chip sampled
    /// from a larger set, or an exemplar folded in from another bank).
    pub weights: Vec<f32>,
    /// `(n_chips,)` or empty for none: each chip's lower bound of friction where its wheels
    /// pulled without measurable slip and its friction label is missing (a censored
    /// observation; see [`TrainingRow::friction_min`]).
    pub friction_min: Vec<Option<f64>>,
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
    /// How many chips it stands for (1 for a chip as gathered).
    pub weight: f32,
    /// A lower bound of its friction where the wheels pulled without measurable slip and the
    /// friction label is missing: the true value lies above it. The friction tags treat it as
    /// a censored observation (see `censored_median`).
    pub friction_min: Option<f64>,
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
        let any_weight = rows.iter().any(|r| r.weight != 1.0);
        let any_bound = rows.iter().any(|r| r.friction_min.is_some());
        let mut set = TrainingSet {
            features,
            chips: Vec::with_capacity(rows.len()),
            labels: Vec::with_capacity(rows.len()),
            sources: Vec::with_capacity(rows.len()),
            truth: Vec::new(),
            weights: Vec::new(),
            friction_min: Vec::new(),
        };
        for r in rows {
            if !(r.weight.is_finite() && r.weight > 0.0) {
                return Err(BankError::ChipWeight(r.weight));
            }
            if any_weight {
                set.weights.push(r.weight);
            }
            set.chips.push(r.chip);
            set.labels.push(r.labels);
            set.sources.push(r.source);
            if any_truth {
                set.truth.push(r.truth);
            }
            if any_bound {
                set.friction_min
                    .push(r.friction_min.filter(|_| r.labels.friction.is_none()));
            }
        }
        Ok(set)
    }

    /// Number of chips.
    pub fn len(&self) -> usize {
        self.features.nrows()
    }

    /// How many chips chip `i` stands for (1 without weights).
    pub fn weight(&self, i: usize) -> f32 {
        self.weights.get(i).copied().unwrap_or(1.0)
    }

    /// Chip `i`'s lower bound of friction, where it has one.
    pub fn friction_min(&self, i: usize) -> Option<f64> {
        self.friction_min.get(i).copied().flatten()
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
            weights: if self.weights.is_empty() {
                Vec::new()
            } else {
                idx.iter().map(|&i| self.weights[i]).collect()
            },
            friction_min: if self.friction_min.is_empty() {
                Vec::new()
            } else {
                idx.iter().map(|&i| self.friction_min[i]).collect()
            },
        }
    }

    pub(super) fn validate(&self) -> Result<(), BankError> {
        let n = self.features.nrows();
        if !self.truth.is_empty() && self.truth.len() != n {
            return Err(BankError::TrainingSetShape {
                what: "truth classes",
                got: self.truth.len(),
                expected: n,
            });
        }
        if !self.friction_min.is_empty() && self.friction_min.len() != n {
            return Err(BankError::TrainingSetShape {
                what: "friction bounds",
                got: self.friction_min.len(),
                expected: n,
            });
        }
        if !self.weights.is_empty() && self.weights.len() != n {
            return Err(BankError::TrainingSetShape {
                what: "chip weights",
                got: self.weights.len(),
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
