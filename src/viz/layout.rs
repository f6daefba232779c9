//! Titled images in a grid: the generic [`grid`] and the frame / reconstruction / VTI maps
//! [`panel`] built on it.

use super::frame::blit;
use super::text::{draw_text, text_width, Align};
use crate::vti::VtiKind;
use image::{Rgb, RgbImage};

/// Space between cells and around the border, px.
pub const GAP: u32 = 6;
/// Height of the title strip above every cell, px.
pub const TITLE_HEIGHT: u32 = 18;
/// Background of panels and sheets.
pub const BACKGROUND: Rgb<u8> = Rgb([24, 24, 24]);

const TITLE_PX: f64 = 13.0;
const TITLE_TEXT: Rgb<u8> = Rgb([235, 235, 235]);

/// One titled image of a grid.
#[derive(Clone, Copy, Debug)]
pub struct Tile<'a> {
    pub title: &'a str,
    pub image: &'a RgbImage,
}

/// Lays out `rows` of optional tiles (a `None` leaves its cell empty).
///
/// Column `c` is as wide as its widest tile, row `r` as high as its highest tile plus
/// [`TITLE_HEIGHT`]; cells are separated and bordered by [`GAP`]. So the image is
/// `GAP + Σ_c (col_w[c] + GAP)` wide and `GAP + Σ_r (TITLE_HEIGHT + row_h[r] + GAP)` high.
/// Each tile sits at the top left of its cell below its title, which is cut with "…" when it
/// is wider than the column.
pub fn grid(rows: &[Vec<Option<Tile>>]) -> RgbImage {
    let n_cols = rows.iter().map(Vec::len).max().unwrap_or(0);
    let mut col_w = vec![0u32; n_cols];
    let mut row_h = vec![0u32; rows.len()];
    for (r, row) in rows.iter().enumerate() {
        for (c, t) in row.iter().enumerate() {
            if let Some(t) = t {
                col_w[c] = col_w[c].max(t.image.width());
                row_h[r] = row_h[r].max(t.image.height());
            }
        }
    }
    let w = GAP + col_w.iter().map(|w| w + GAP).sum::<u32>();
    let h = GAP + row_h.iter().map(|h| TITLE_HEIGHT + h + GAP).sum::<u32>();
    let mut out = RgbImage::from_pixel(w, h, BACKGROUND);
    let mut y = GAP;
    for (r, row) in rows.iter().enumerate() {
        let mut x = GAP;
        for (c, &cw) in col_w.iter().enumerate() {
            if let Some(Some(t)) = row.get(c) {
                let title = fit_text(t.title, TITLE_PX, cw.max(t.image.width()));
                draw_text(
                    &mut out,
                    x as i32,
                    y as i32 + 2,
                    TITLE_PX,
                    &title,
                    TITLE_TEXT,
                    Align::Left,
                );
                blit(&mut out, t.image, x as i64, (y + TITLE_HEIGHT) as i64);
            }
            x += cw + GAP;
        }
        y += TITLE_HEIGHT + row_h[r] + GAP;
    }
    out
}

/// `text`, shortened with "…" until it fits in `max_w` px.
pub(crate) fn fit_text(text: &str, size_px: f64, max_w: u32) -> String {
    if text_width(size_px, text) <= max_w {
        return text.to_string();
    }
    let chars: Vec<char> = text.chars().collect();
    for n in (0..chars.len()).rev() {
        let s: String = chars[..n].iter().chain(std::iter::once(&'…')).collect();
        if text_width(size_px, &s) <= max_w {
            return s;
        }
    }
    String::new()
}

/// Maps of one panel row with their `(column, title)`.
type Group<'m> = (&'m [(VtiKind, RgbImage)], Vec<(usize, String)>);

/// The frame, its reconstruction and the VTI maps in one picture.
///
/// Layout ([`grid`]): row 0 holds "frame", "exemplar reconstruction" and one
/// "`<kind> (predicted)`" cell per entry of `predicted`, in order. When `measured` is given, row 1
/// holds its maps titled "`<kind> (measured)`", each in the column of the predicted map of the
/// same kind (kinds missing from `predicted` get new columns on the right); its first two
/// cells are empty. `truth` likewise makes the next row, titled "`<kind> (truth)`".
pub fn panel(
    frame: &RgbImage,
    reconstruction: &RgbImage,
    predicted: &[(VtiKind, RgbImage)],
    measured: Option<&[(VtiKind, RgbImage)]>,
    truth: Option<&[(VtiKind, RgbImage)]>,
) -> RgbImage {
    let mut kinds: Vec<VtiKind> = predicted.iter().map(|(k, _)| *k).collect();
    for (k, _) in measured.into_iter().chain(truth).flatten() {
        if !kinds.contains(k) {
            kinds.push(*k);
        }
    }
    let titles = |suffix: &str, maps: &[(VtiKind, RgbImage)]| -> Vec<(usize, String)> {
        maps.iter()
            .map(|(k, _)| {
                let col = 2 + kinds.iter().position(|x| x == k).unwrap_or(0);
                (col, format!("{} ({suffix})", k.name()))
            })
            .collect()
    };
    let mut groups: Vec<Group> = vec![(predicted, titles("predicted", predicted))];
    if let Some(m) = measured {
        groups.push((m, titles("measured", m)));
    }
    if let Some(t) = truth {
        groups.push((t, titles("truth", t)));
    }
    let mut rows: Vec<Vec<Option<Tile>>> = Vec::new();
    for (g, (maps, titles)) in groups.iter().enumerate() {
        let mut row: Vec<Option<Tile>> = vec![None; 2 + kinds.len()];
        if g == 0 {
            row[0] = Some(Tile {
                title: "frame",
                image: frame,
            });
            row[1] = Some(Tile {
                title: "exemplar reconstruction",
                image: reconstruction,
            });
        }
        for ((_, img), (col, title)) in maps.iter().zip(titles) {
            // Two maps of one kind in a group: the later one wins its column.
            row[*col] = Some(Tile {
                title: title.as_str(),
                image: img,
            });
        }
        rows.push(row);
    }
    grid(&rows)
}
