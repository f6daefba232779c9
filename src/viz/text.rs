//! Text on `RgbImage` buffers with the embedded DejaVu Sans font (`assets/fonts/`), through
//! plotters' `ab_glyph` renderer: no system font, no fontconfig.

use image::{Rgb, RgbImage};
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::sync::OnceLock;

/// The font family name every viz drawing uses.
pub(crate) const FAMILY: &str = "sans-serif";

static FONT_BYTES: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");

/// Registers the embedded font with plotters once; true when it is usable.
pub(crate) fn ensure_font() -> bool {
    static OK: OnceLock<bool> = OnceLock::new();
    *OK.get_or_init(|| {
        let ok = plotters::style::register_font(FAMILY, FontStyle::Normal, FONT_BYTES).is_ok();
        if !ok {
            tracing::warn!("embedded font could not be parsed; images will have no text");
        }
        ok
    })
}

/// Horizontal anchor of a text run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Align {
    Left,
    Centre,
}

/// Draws `text` with its top edge at `y` and anchored at `x`, `size_px` pixels high.
/// Failures (which only a broken embedded font could cause) are logged, not raised.
pub(crate) fn draw_text(
    img: &mut RgbImage,
    x: i32,
    y: i32,
    size_px: f64,
    text: &str,
    colour: Rgb<u8>,
    align: Align,
) {
    if !ensure_font() || text.is_empty() || img.width() == 0 || img.height() == 0 {
        return;
    }
    let (w, h) = img.dimensions();
    let h_pos = match align {
        Align::Left => HPos::Left,
        Align::Centre => HPos::Center,
    };
    let fill = RGBColor(colour[0], colour[1], colour[2]);
    let style = TextStyle::from((FAMILY, size_px).into_font())
        .color(&fill)
        .pos(Pos::new(h_pos, VPos::Top));
    let buf: &mut [u8] = img;
    let root = BitMapBackend::with_buffer(buf, (w, h)).into_drawing_area();
    let result = root
        .draw_text(text, &style, (x, y))
        .and_then(|_| root.present());
    if let Err(e) = result {
        tracing::warn!(error = %e, "text drawing failed");
    }
}

/// Width in pixels `text` takes at `size_px` (0 without a font).
pub(crate) fn text_width(size_px: f64, text: &str) -> u32 {
    if !ensure_font() {
        return 0;
    }
    let style = TextStyle::from((FAMILY, size_px).into_font());
    let mut scratch = [0u8; 3];
    let root = BitMapBackend::with_buffer(&mut scratch, (1, 1)).into_drawing_area();
    root.estimate_text_size(text, &style)
        .map(|(w, _)| w)
        .unwrap_or(0)
}
