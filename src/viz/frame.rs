//! Per-frame pictures: the exemplar reconstruction (paper Fig. 5) and the colour-coded VTI map
//! with its colour bar (Fig. 7–9).

use super::text::{draw_text, Align};
use super::VizError;
use crate::bank::{ChipPrediction, ExemplarBank};
use crate::geometry::chips::ChipBox;
use crate::predict::colour::{colour, VtiKind};
use image::imageops::{self, FilterType};
use image::{Rgb, RgbImage};

/// Factor the frame outside the chips is dimmed by in the reconstruction.
pub const RECONSTRUCTION_DIM: f32 = 0.4;
/// Outline colour of unknown chips in the reconstruction (1 px, inside the chip).
pub const UNKNOWN_OUTLINE: Rgb<u8> = Rgb([255, 0, 255]);
/// Factor the grey frame under a VTI map is dimmed by.
pub const MAP_DIM: f32 = 0.6;
/// Opacity of a chip's colour over the grey frame in a VTI map.
pub const MAP_ALPHA: f32 = 0.7;
/// Width of the colour bar appended to the right of a VTI map.
pub const COLOUR_BAR_WIDTH: u32 = 72;
/// A VTI map is at least this high, so that its colour bar stays readable.
pub const MAP_MIN_HEIGHT: u32 = 120;

const BAR_TOP: u32 = 20;
const BAR_BOTTOM_MARGIN: u32 = 10;
const KNOWN_X: u32 = 6;
const KNOWN_W: u32 = 14;
const UNKNOWN_X: u32 = 22;
const UNKNOWN_W: u32 = 7;
const TICK_X: u32 = 29;
const TICK_W: u32 = 4;
const LABEL_X: u32 = 35;
const LABEL_PX: f64 = 11.0;
const BAR_TEXT: Rgb<u8> = Rgb([235, 235, 235]);

/// Copies `src` into `dst` with its top-left corner at `(x, y)`, clipped to `dst`.
pub(crate) fn blit(dst: &mut RgbImage, src: &RgbImage, x: i64, y: i64) {
    imageops::replace(dst, src, x, y);
}

/// Clips chip `b` to a `w x h` frame: `(x0, y0, x1, y1)`, half-open.
fn clip(b: &ChipBox, w: u32, h: u32) -> (u32, u32, u32, u32) {
    (
        b.x.min(w),
        b.y.min(h),
        b.x.saturating_add(b.w).min(w),
        b.y.saturating_add(b.h).min(h),
    )
}

fn scale(p: Rgb<u8>, f: f32) -> Rgb<u8> {
    Rgb(p.0.map(|c| (c as f32 * f).round().clamp(0.0, 255.0) as u8))
}

/// The exemplar reconstruction of a `frame_w x frame_h` frame: every chip replaced by the
/// chip image of its nearest exemplar (`preds[i].exemplar` for `chips[i]`; resized with a
/// triangle filter when the sizes differ), each unknown chip outlined 1 px in
/// [`UNKNOWN_OUTLINE`] just inside its box, and everything outside the chips taken from `base`
/// dimmed by [`RECONSTRUCTION_DIM`] (black without a base). Chips are clipped to the frame.
pub fn reconstruction(
    frame_w: u32,
    frame_h: u32,
    chips: &[ChipBox],
    preds: &[ChipPrediction],
    bank: &ExemplarBank,
    base: Option<&RgbImage>,
) -> Result<RgbImage, VizError> {
    if preds.len() != chips.len() {
        return Err(VizError::Length {
            what: "predictions",
            got: preds.len(),
            expected: chips.len(),
        });
    }
    let mut out = match base {
        Some(b) if b.dimensions() != (frame_w, frame_h) => {
            return Err(VizError::BaseSize {
                got_w: b.width(),
                got_h: b.height(),
                w: frame_w,
                h: frame_h,
            })
        }
        Some(b) => {
            let mut o = b.clone();
            o.pixels_mut()
                .for_each(|p| *p = scale(*p, RECONSTRUCTION_DIM));
            o
        }
        None => RgbImage::new(frame_w, frame_h),
    };
    let exemplars = bank.exemplars();
    for (i, (b, p)) in chips.iter().zip(preds).enumerate() {
        let ex = exemplars.get(p.exemplar).ok_or(VizError::NoSuchExemplar {
            chip: i,
            exemplar: p.exemplar,
            len: exemplars.len(),
        })?;
        if b.w == 0 || b.h == 0 || ex.chip.width() == 0 || ex.chip.height() == 0 {
            continue;
        }
        if ex.chip.dimensions() == (b.w, b.h) {
            blit(&mut out, &ex.chip, b.x as i64, b.y as i64);
        } else {
            let r = imageops::resize(&ex.chip, b.w, b.h, FilterType::Triangle);
            blit(&mut out, &r, b.x as i64, b.y as i64);
        }
        if !p.known {
            outline(&mut out, b, UNKNOWN_OUTLINE);
        }
    }
    Ok(out)
}

/// Draws the 1-px border just inside chip `b` (clipped to the image).
fn outline(img: &mut RgbImage, b: &ChipBox, c: Rgb<u8>) {
    let (x0, y0, x1, y1) = clip(b, img.width(), img.height());
    if x0 >= x1 || y0 >= y1 {
        return;
    }
    let right = b.x.saturating_add(b.w) - 1;
    let bottom = b.y.saturating_add(b.h) - 1;
    for y in y0..y1 {
        for x in x0..x1 {
            if x == b.x || y == b.y || x == right || y == bottom {
                img.put_pixel(x, y, c);
            }
        }
    }
}

/// The VTI map of `kind` over `frame`: the frame turned grey (Rec. 601 luma) and dimmed by
/// [`MAP_DIM`], every chip `chips[i]` filled with [`colour`]`(kind, values[i].0, values[i].1)`
/// at opacity [`MAP_ALPHA`], and a colour bar of [`COLOUR_BAR_WIDTH`] px appended on the right.
///
/// Size: `(frame.width() + COLOUR_BAR_WIDTH) x max(frame.height(), MAP_MIN_HEIGHT)`; the frame
/// sits at the top left, padded with black below when it is lower than [`MAP_MIN_HEIGHT`].
/// The colour bar runs from the high end of the range at the top to the low end at the bottom:
/// a wide strip of known colours, a narrow strip of unknown colours (magenta to cyan) marked
/// "?", tick labels, and the unit above.
pub fn vti_map(
    kind: VtiKind,
    frame: &RgbImage,
    chips: &[ChipBox],
    values: &[(Option<f64>, bool)],
) -> Result<RgbImage, VizError> {
    if values.len() != chips.len() {
        return Err(VizError::Length {
            what: "values",
            got: values.len(),
            expected: chips.len(),
        });
    }
    let (fw, fh) = frame.dimensions();
    let h = fh.max(MAP_MIN_HEIGHT);
    let mut out = RgbImage::new(fw + COLOUR_BAR_WIDTH, h);
    for (x, y, p) in frame.enumerate_pixels() {
        let l = 0.299 * p[0] as f32 + 0.587 * p[1] as f32 + 0.114 * p[2] as f32;
        let g = (l * MAP_DIM).round().clamp(0.0, 255.0) as u8;
        out.put_pixel(x, y, Rgb([g, g, g]));
    }
    for (b, &(v, known)) in chips.iter().zip(values) {
        let c = colour(kind, v, known);
        let (x0, y0, x1, y1) = clip(b, fw, fh);
        for y in y0..y1 {
            for x in x0..x1 {
                let p = out.get_pixel_mut(x, y);
                for k in 0..3 {
                    let mixed = MAP_ALPHA * c[k] as f32 + (1.0 - MAP_ALPHA) * p[k] as f32;
                    p[k] = mixed.round().clamp(0.0, 255.0) as u8;
                }
            }
        }
    }
    colour_bar(&mut out, fw, kind);
    Ok(out)
}

/// Tick values of the colour bar of each kind.
fn ticks(kind: VtiKind) -> &'static [f64] {
    match kind {
        VtiKind::Resistance => &[0.01, 0.05, 0.10, 0.15, 0.20, 0.25],
        VtiKind::Roughness => &[0.2, 0.5, 1.0, 1.5, 2.0, 2.5],
        VtiKind::Friction => &[0.1, 0.3, 0.5, 0.7, 0.9],
    }
}

fn tick_label(kind: VtiKind, v: f64) -> String {
    match kind {
        VtiKind::Resistance => format!("{v:.2}"),
        VtiKind::Roughness | VtiKind::Friction => format!("{v:.1}"),
    }
}

/// Row of the colour bar (in `out`) of value `v`; the top row is the high bound.
fn bar_row(kind: VtiKind, v: f64, top: u32, bottom: u32) -> u32 {
    let (lo, hi) = kind.bounds();
    let t = ((hi - v) / (hi - lo)).clamp(0.0, 1.0);
    top + (t * (bottom - top) as f64).round() as u32
}

/// Draws the colour bar into columns `x_off..x_off + COLOUR_BAR_WIDTH` of `out`.
fn colour_bar(out: &mut RgbImage, x_off: u32, kind: VtiKind) {
    let h = out.height();
    let top = BAR_TOP;
    let bottom = h.saturating_sub(BAR_BOTTOM_MARGIN + 1).max(top + 1);
    let (lo, hi) = kind.bounds();
    for y in top..=bottom.min(h - 1) {
        let t = (y - top) as f64 / (bottom - top) as f64;
        let v = hi - t * (hi - lo);
        let known = colour(kind, Some(v), true);
        let unknown = colour(kind, Some(v), false);
        for x in 0..KNOWN_W {
            out.put_pixel(x_off + KNOWN_X + x, y, known);
        }
        for x in 0..UNKNOWN_W {
            out.put_pixel(x_off + UNKNOWN_X + x, y, unknown);
        }
    }
    for &v in ticks(kind) {
        let y = bar_row(kind, v, top, bottom).min(h - 1);
        for x in 0..TICK_W {
            out.put_pixel(x_off + TICK_X + x, y, BAR_TEXT);
        }
        draw_text(
            out,
            (x_off + LABEL_X) as i32,
            y as i32 - (LABEL_PX / 2.0) as i32,
            LABEL_PX,
            &tick_label(kind, v),
            BAR_TEXT,
            Align::Left,
        );
    }
    draw_text(
        out,
        (x_off + KNOWN_X + KNOWN_W / 2) as i32,
        3,
        LABEL_PX,
        kind.unit(),
        BAR_TEXT,
        Align::Centre,
    );
    draw_text(
        out,
        (x_off + UNKNOWN_X + UNKNOWN_W / 2) as i32,
        3,
        LABEL_PX,
        "?",
        BAR_TEXT,
        Align::Centre,
    );
}
