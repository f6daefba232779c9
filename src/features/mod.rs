//! Chip appearance features (exemplar paper section II.B; two-stage paper section 2.3):
//! a chip grid over a caller-given ROI, CIE L*a*b*, local std and entropy textures with
//! Canny edge suppression, brightness/gradient features, per-chip mean/std/median, and
//! z-score normalisation.
//!
//! Flow: `FeatureParams` -> `check()` -> `FeatureConfig` -> `FeatureExtractor::new` ->
//! `extract(&frame, roi)` -> `ChipGrid { boxes, features (n_chips, n_features) }`.
//! Only the feature images the configured names need are computed, and only over the chips'
//! area plus the window margin. Filters (`filters`) are plain functions on planes, each
//! checked against a direct window-loop implementation in the tests.
//!
//! Cost (measured on the shared 2-core box while other builds ran, thread CPU time, 1 thread):
//! default five features, 640x480 frame, whole-frame ROI (520 chips) about 30 ms, paper crop
//! (400x320, 208 chips) about 12 ms; see `benches/features.rs`.

mod chips;
mod color;
mod extract;
pub mod filters;
mod params;

pub use chips::{chip_grid, chip_image, ChipBox, Roi};
pub use color::LabLut;
pub use extract::{ChipGrid, FeatureError, FeatureExtractor, Normalization, STD_FLOOR};
pub use params::{
    ChipStat, FeatureConfig, FeatureImage, FeatureParams, FeatureParamsError, FeatureSpec,
    DEFAULT_FEATURES, MAX_WINDOW, VALID_PATTERNS,
};
