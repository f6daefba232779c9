//! The contact sheet of an exemplar bank: every exemplar's chip, enlarged, with its index, its
//! coverage and its VTI tags.

use super::frame::blit;
use super::layout::{fit_text, BACKGROUND, GAP};
use super::text::{draw_text, Align};
use crate::bank::{Exemplar, ExemplarBank};
use crate::predict::colour::{colour, VtiKind};
use image::imageops::{self, FilterType};
use image::{Rgb, RgbImage};
use std::cmp::Ordering;

/// Chips are enlarged this many times (nearest neighbour).
pub const SHEET_SCALE: u32 = 3;

const COLUMNS: usize = 8;
const MIN_CELL_W: u32 = 128;
const TEXT_PX: f64 = 11.0;
const LINE_H: u32 = 14;
const HEADER_H: u32 = 22;
const SWATCH: u32 = 9;
const TEXT: Rgb<u8> = Rgb([235, 235, 235]);

/// The order of the exemplars on a sheet.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum SheetSort {
    /// By the first feature (e.g. mean lightness), ascending.
    #[default]
    Appearance,
    /// By the resistance tag mean, ascending; untagged exemplars last.
    Resistance,
    /// By the roughness tag mean, ascending; untagged exemplars last.
    Roughness,
    /// By the friction tag mean, ascending; untagged exemplars last.
    Friction,
    /// By the number of training chips, descending.
    Coverage,
}

impl SheetSort {
    fn name(self) -> &'static str {
        match self {
            SheetSort::Appearance => "appearance",
            SheetSort::Resistance => "resistance",
            SheetSort::Roughness => "roughness",
            SheetSort::Friction => "friction",
            SheetSort::Coverage => "coverage",
        }
    }
}

fn by_tag(kind: VtiKind, a: &Exemplar, b: &Exemplar) -> Ordering {
    match (kind.of_exemplar(a), kind.of_exemplar(b)) {
        (Some(x), Some(y)) => x.mean.total_cmp(&y.mean),
        (Some(_), None) => Ordering::Less,
        (None, Some(_)) => Ordering::Greater,
        (None, None) => Ordering::Equal,
    }
}

/// Exemplar indices in the order of `sort` (ties keep index order).
pub(crate) fn sheet_order(exemplars: &[Exemplar], sort: SheetSort) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..exemplars.len()).collect();
    idx.sort_by(|&i, &j| {
        let (a, b) = (&exemplars[i], &exemplars[j]);
        let o = match sort {
            SheetSort::Appearance => {
                let fa = a.features.first().copied().unwrap_or(f32::NAN);
                let fb = b.features.first().copied().unwrap_or(f32::NAN);
                fa.total_cmp(&fb)
            }
            SheetSort::Resistance => by_tag(VtiKind::Resistance, a, b),
            SheetSort::Roughness => by_tag(VtiKind::Roughness, a, b),
            SheetSort::Friction => by_tag(VtiKind::Friction, a, b),
            SheetSort::Coverage => b.n_chips.cmp(&a.n_chips),
        };
        o.then(i.cmp(&j))
    });
    idx
}

/// Cell size `(w, h)` of a sheet whose largest chip is `chip_w x chip_h`.
pub(crate) fn cell_size(chip_w: u32, chip_h: u32) -> (u32, u32) {
    (
        (chip_w * SHEET_SCALE).max(MIN_CELL_W),
        chip_h * SHEET_SCALE + 4 + 4 * LINE_H,
    )
}

/// Every exemplar of `bank` in a grid of up to 8 columns, in the order of `sort`: the chip
/// enlarged [`SHEET_SCALE`] times, below it "#index  n=chips" and one line per VTI value,
/// "symbol value ± spread (count)" (the value: the median it predicts) after a swatch of its colour (or "symbol –" when untagged).
/// A header line names the bank size and the order. Cells are `max(3·chip_w, 128)` px wide and
/// `3·chip_h + 60` px high, separated by [`GAP`].
pub fn bank_sheet(bank: &ExemplarBank, sort: SheetSort) -> RgbImage {
    let ex = bank.exemplars();
    let chip_w = ex.iter().map(|e| e.chip.width()).max().unwrap_or(0);
    let chip_h = ex.iter().map(|e| e.chip.height()).max().unwrap_or(0);
    let (cw, ch) = cell_size(chip_w, chip_h);
    let n_cols = ex.len().clamp(1, COLUMNS) as u32;
    let n_rows = ex.len().div_ceil(COLUMNS) as u32;
    let w = GAP + n_cols * (cw + GAP);
    let h = HEADER_H + GAP + n_rows * (ch + GAP);
    let mut out = RgbImage::from_pixel(w, h, BACKGROUND);
    let header = format!(
        "{} exemplars, {} chips, sorted by {}",
        ex.len(),
        ex.iter().map(|e| e.n_chips).sum::<u64>(),
        sort.name()
    );
    let header = fit_text(&header, 13.0, w - 2 * GAP);
    draw_text(&mut out, GAP as i32, 4, 13.0, &header, TEXT, Align::Left);
    for (slot, &i) in sheet_order(ex, sort).iter().enumerate() {
        let e = &ex[i];
        let x = GAP + (slot % COLUMNS) as u32 * (cw + GAP);
        let y = HEADER_H + GAP + (slot / COLUMNS) as u32 * (ch + GAP);
        if e.chip.width() > 0 && e.chip.height() > 0 {
            let big = imageops::resize(
                &e.chip,
                e.chip.width() * SHEET_SCALE,
                e.chip.height() * SHEET_SCALE,
                FilterType::Nearest,
            );
            blit(&mut out, &big, x as i64, y as i64);
        }
        let mut ty = y + chip_h * SHEET_SCALE + 3;
        let first = fit_text(&format!("#{i}  n={}", e.n_chips), TEXT_PX, cw);
        draw_text(
            &mut out,
            x as i32,
            ty as i32,
            TEXT_PX,
            &first,
            TEXT,
            Align::Left,
        );
        for kind in VtiKind::ALL {
            ty += LINE_H;
            let tag = kind.of_exemplar(e);
            let sw = colour(kind, tag.map(|t| t.value), true);
            for dy in 0..SWATCH {
                for dx in 0..SWATCH {
                    out.put_pixel(x + dx, ty + 2 + dy, sw);
                }
            }
            let line = match tag {
                Some(t) => format!(
                    "{} {} ± {} ({})",
                    kind.symbol(),
                    short(t.value),
                    short(t.spread),
                    t.count
                ),
                None => format!("{} –", kind.symbol()),
            };
            let line = fit_text(&line, TEXT_PX, cw - SWATCH - 3);
            let tx = (x + SWATCH + 3) as i32;
            draw_text(&mut out, tx, ty as i32, TEXT_PX, &line, TEXT, Align::Left);
        }
    }
    out
}

/// A value with three significant digits, compact.
fn short(v: f64) -> String {
    if !v.is_finite() {
        return format!("{v}");
    }
    let a = v.abs();
    if a == 0.0 {
        "0".to_string()
    } else if a >= 100.0 {
        format!("{v:.0}")
    } else if a >= 10.0 {
        format!("{v:.1}")
    } else if a >= 1.0 {
        format!("{v:.2}")
    } else if a >= 0.001 {
        format!("{v:.3}")
    } else {
        format!("{v:.1e}")
    }
}
