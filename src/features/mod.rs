//! Chip appearance features (exemplar paper section II.B; two-stage paper section 2.3):
//! a chip grid over a caller-given ROI, CIE L*a*b*, local std and entropy textures with
//! Canny edge suppression, brightness/gradient features, per-chip mean/std/median, and
//! z-score normalisation.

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
