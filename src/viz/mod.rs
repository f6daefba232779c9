//! Pictures of what the bank sees and predicts (Karlson & Witus, Fig. 5 and 7–9): the exemplar
//! reconstruction of a frame, colour-coded VTI maps with a colour bar, panels of several of
//! them, a contact sheet of the bank's exemplars and a few plots.
//!
//! Everything here is a pure function from data to an [`image::RgbImage`]; the only I/O is
//! [`save_png`]. Text is drawn with the DejaVu Sans font embedded from `assets/fonts/`, so no
//! system font or fontconfig is needed.

mod frame;
mod layout;
mod plots;
mod sheet;
mod text;

pub use crate::predict::colour::{
    colour, measured_values, predicted_values, VtiKind, NO_VALUE, UNKNOWN_BAD, UNKNOWN_GOOD,
};
pub use frame::{
    reconstruction, vti_map, COLOUR_BAR_WIDTH, MAP_ALPHA, MAP_DIM, MAP_MIN_HEIGHT,
    RECONSTRUCTION_DIM, UNKNOWN_OUTLINE,
};
pub use layout::{grid, panel, Tile, BACKGROUND, GAP, TITLE_HEIGHT};
pub use plots::{
    plot_coverage, plot_error_by_clusters, plot_eval_errors, plot_learning_curve,
    plot_vti_distribution, ErrorRow, COVERAGE_SIZE, ERROR_BY_CLUSTERS_SIZE, EVAL_ERRORS_SIZE,
    LEARNING_CURVE_SIZE, VTI_DISTRIBUTION_SIZE,
};
pub use sheet::{bank_sheet, SheetSort, SHEET_SCALE};

use image::RgbImage;
use std::path::Path;
use thiserror::Error;

/// Errors of drawing and saving pictures.
#[derive(Error, Debug)]
pub enum VizError {
    #[error("{what} has {got} entries for {expected} chips")]
    Length {
        what: &'static str,
        got: usize,
        expected: usize,
    },
    #[error("chip {chip} refers to exemplar {exemplar}, the bank has {len}")]
    NoSuchExemplar {
        chip: usize,
        exemplar: usize,
        len: usize,
    },
    #[error("base image is {got_w}x{got_h}, the frame is {w}x{h}")]
    BaseSize {
        got_w: u32,
        got_h: u32,
        w: u32,
        h: u32,
    },
    #[error("plot drawing failed: {0}")]
    Draw(String),
    #[error("PNG encoding failed: {0}")]
    Encode(#[from] image::ImageError),
    #[error("{path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
}

/// The image as PNG bytes (8-bit RGB), compressed hard (pictures are written once and kept).
pub fn encode_png(img: &RgbImage) -> Result<Vec<u8>, VizError> {
    use image::codecs::png::{CompressionType, FilterType, PngEncoder};
    use image::ImageEncoder;
    let mut out = Vec::new();
    PngEncoder::new_with_quality(&mut out, CompressionType::Best, FilterType::Adaptive)
        .write_image(
            img.as_raw(),
            img.width(),
            img.height(),
            image::ExtendedColorType::Rgb8,
        )?;
    Ok(out)
}

/// Encodes `img` as PNG in memory, then writes it atomically to `path`
/// (see [`crate::fsio::write`]).
pub fn save_png(path: &Path, img: &RgbImage) -> Result<(), VizError> {
    let bytes = encode_png(img)?;
    crate::fsio::write(path, &bytes).map_err(|source| VizError::Io {
        path: path.display().to_string(),
        source,
    })
}

#[cfg(test)]
mod tests;
