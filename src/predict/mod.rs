//! The per-frame prediction path, shared by `eval`, `run` and `show` (one code path): a
//! decoded frame → chips over the region of interest → features → the bank's normalisation →
//! each chip's VTI from its exemplar (or from the decision tree), with confidence and a
//! known/unknown flag.

pub mod colour;
pub mod fusion;

use crate::bank::{ChipPrediction, ExemplarBank};
use crate::features::{ChipBox, FeatureConfig, FeatureExtractor, Normalization, Roi};
use crate::vti::Vti;
use image::RgbImage;
use ndarray::Array2;
use serde::{Deserialize, Serialize};
use thiserror::Error;

#[derive(Debug, Error)]
pub enum PredictError {
    #[error("features: {0}")]
    Features(#[from] crate::features::FeatureError),
    #[error("the bank was built without a decision tree: rebuild it with `terramem replay --learner tree`")]
    NoTree,
}

pub use crate::bank::Learner;

/// One chip's prediction, in the contract's section 4 form.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ChipOut {
    pub x: u32,
    pub y: u32,
    pub w: u32,
    pub h: u32,
    /// The predicted values (the contract's `resistance`, `roughness`, `friction` keys).
    #[serde(flatten)]
    pub vti: Vti<Option<f64>>,
    pub confidence: f64,
    pub exemplar: usize,
    pub known: bool,
    /// Why a chip is not known (absent for a known chip).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reason: Option<UnknownReason>,
    /// The values of the terrain map over the chip's ground once this frame is fused in
    /// ([`crate::predict::fusion`]); absent where there is no map or the chip has no footprint.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fused: Option<Vti<Option<f64>>>,
}

/// Why a chip is reported `known: false`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum UnknownReason {
    /// It lies farther from its exemplar than that exemplar's own chips lie: its appearance is
    /// new to the bank.
    Far,
    /// Its exemplar is *disputed*: the labels its chips got in this drive disagree with its
    /// tags beyond their spread. The appearance is familiar; the behaviour is not (the online
    /// agent, until the tags are re-learnt and confirmed).
    Disputed,
    /// There is no bank yet (the online agent's cold start, before its first bank).
    NoBank,
}

impl ChipOut {
    pub fn chip(&self) -> ChipBox {
        ChipBox {
            x: self.x,
            y: self.y,
            w: self.w,
            h: self.h,
        }
    }
}

/// One frame's predictions: a line of the contract's JSON Lines output.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FramePrediction {
    pub stamp_ns: i64,
    pub frame: u64,
    pub width: u32,
    pub height: u32,
    pub chips: Vec<ChipOut>,
}

/// The model and the association settings to predict with: `learner` and `max_range_m`
/// where given, else the bank's own ([`ExemplarBank::learner`], the range it was built for).
pub fn bank_settings(
    bank: &ExemplarBank,
    learner: Option<Learner>,
    mut labels: crate::labels::LabelParams,
    max_range_m: Option<f64>,
) -> (Learner, crate::labels::LabelParams) {
    labels.max_range_m = max_range_m.unwrap_or(bank.params().max_range_m);
    (learner.unwrap_or(bank.learner()), labels)
}

/// The feature configuration and normalisation stored in a bank.
pub fn bank_features(bank: &ExemplarBank) -> Result<(FeatureConfig, Normalization), PredictError> {
    Ok((bank.feature_config().clone(), bank.normalization().clone()))
}

/// Predicts frames with a bank, reusing its buffers from frame to frame.
pub struct FramePredictor {
    extractor: FeatureExtractor,
    norm: Normalization,
    learner: Learner,
    features: Array2<f32>,
    preds: Vec<ChipPrediction>,
    tree_preds: Vec<crate::bank::levels::TreePrediction>,
}

impl FramePredictor {
    pub fn new(bank: &ExemplarBank, learner: Learner) -> Result<Self, PredictError> {
        let (config, norm) = bank_features(bank)?;
        if learner == Learner::Tree && bank.tree().is_none() {
            return Err(PredictError::NoTree);
        }
        Ok(Self {
            extractor: FeatureExtractor::new(config),
            norm,
            learner,
            features: Array2::zeros((0, 0)),
            preds: Vec::new(),
            tree_preds: Vec::new(),
        })
    }

    /// The normalised features of the last frame, `(n_chips, n_features)`.
    pub fn features(&self) -> &Array2<f32> {
        &self.features
    }

    /// The raw bank predictions of the last frame (one per chip).
    pub fn bank_predictions(&self) -> &[ChipPrediction] {
        &self.preds
    }

    pub fn learner(&self) -> Learner {
        self.learner
    }

    /// Predicts every chip of `frame` inside `roi`.
    pub fn predict(
        &mut self,
        bank: &ExemplarBank,
        frame: &RgbImage,
        roi: Roi,
        stamp_ns: i64,
        index: u64,
    ) -> Result<FramePrediction, PredictError> {
        let grid = self.extractor.extract(frame, roi)?;
        let boxes = grid.boxes().to_vec();
        self.features.clone_from(grid.features());
        self.norm.apply(self.features.view_mut())?;
        bank.predict_batch(self.features.view(), &mut self.preds);
        if self.learner == Learner::Tree {
            if let Some(tree) = bank.tree() {
                tree.predict_batch(self.features.view(), &mut self.tree_preds);
            }
        }
        let chips = boxes
            .iter()
            .enumerate()
            .map(|(i, b)| {
                let p = self.preds.get(i);
                let mut vti = p.map_or(Vti::default(), |p| p.vti);
                if self.learner == Learner::Tree {
                    if let Some(t) = self.tree_preds.get(i) {
                        vti = t.map(|l| l.map(|l| l.value));
                    }
                }
                ChipOut {
                    x: b.x,
                    y: b.y,
                    w: b.w,
                    h: b.h,
                    vti,
                    confidence: p.map_or(0.0, |p| p.confidence),
                    exemplar: p.map_or(0, |p| p.exemplar),
                    known: p.is_some_and(|p| p.known),
                    reason: (!p.is_some_and(|p| p.known)).then_some(UnknownReason::Far),
                    fused: None,
                }
            })
            .collect();
        Ok(FramePrediction {
            stamp_ns,
            frame: index,
            width: frame.width(),
            height: frame.height(),
            chips,
        })
    }
}
