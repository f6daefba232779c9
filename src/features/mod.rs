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
//! Cost: see `benches/features.rs` and the README's speed table, which keeps the current
//! figures; on CPUs without AVX-512 the portable local entropy is most of it.

mod color;
mod extract;
pub mod filters;
mod kernels;
mod params;
pub mod simd;

pub use crate::geometry::chips::{chip_grid, chip_image, ChipBox, Roi};
pub use color::LabLut;
pub use extract::{ChipGrid, FeatureError, FeatureExtractor, Normalization, STD_FLOOR};
pub use params::{
    expand_presets, ChipStat, FeatureConfig, FeatureImage, FeatureParams, FeatureParamsError,
    FeatureSpec, DEFAULT_FEATURES, MAX_WINDOW, PAPER_FEATURES, PRESETS, VALID_PATTERNS,
};
