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
//! Cost (thread CPU time, 1 thread, on the shared 2-core box while other builds ran; see
//! `benches/features.rs`): default five features, 640x480 frame, ground ROI rows 108..480
//! (390 chips) about 19 ms (was 25 ms), paper crop (208 chips) about 10 ms, whole frame (520
//! chips) about 27 ms. Entropy alone costs the same for windows 11..33 and about 0.7x that
//! for 5; the 4 ms target of the project issue is not met.

mod chips;
mod color;
mod entropy_avx512;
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
