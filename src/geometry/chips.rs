//! Chip layout: the region of interest (`Roi`), the chip grid that tiles it (`ChipBox`), and
//! cutting a chip out of a frame for display (`chip_image`).

use image::RgbImage;
use serde::{Deserialize, Serialize};

/// A region of interest in pixels, half-open: columns `x0..x1`, rows `y0..y1`.
///
/// The camera model (elsewhere) decides which part of the frame shows ground; the caller
/// passes that rectangle here. [`Roi::paper_crop`] is the fallback used by the exemplar paper.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Roi {
    pub x0: u32,
    pub y0: u32,
    pub x1: u32,
    pub y1: u32,
}

impl Roi {
    /// The whole frame.
    pub fn full(width: u32, height: u32) -> Self {
        Roi {
            x0: 0,
            y0: 0,
            x1: width,
            y1: height,
        }
    }

    /// The exemplar paper's crop, scaled to `width x height`: the paper cut its 320x240
    /// frames to 200x160 by taking 60 px off each side and 80 px off the bottom (none off the
    /// top). For other sizes the margins scale proportionally (`60/320` of the width on each
    /// side, `80/240` of the height at the bottom), rounded to the nearest pixel.
    pub fn paper_crop(width: u32, height: u32) -> Self {
        let side = ((width as u64 * 60 + 160) / 320) as u32;
        let bottom = ((height as u64 * 80 + 120) / 240) as u32;
        Roi {
            x0: side.min(width / 2),
            y0: 0,
            x1: width.saturating_sub(side).max(width / 2),
            y1: height.saturating_sub(bottom),
        }
    }

    /// Width in pixels (0 if inverted).
    pub fn width(&self) -> u32 {
        self.x1.saturating_sub(self.x0)
    }

    /// Height in pixels (0 if inverted).
    pub fn height(&self) -> u32 {
        self.y1.saturating_sub(self.y0)
    }

    /// True when the ROI lies inside a `width x height` frame and is not inverted.
    pub fn fits(&self, width: u32, height: u32) -> bool {
        self.x0 <= self.x1 && self.y0 <= self.y1 && self.x1 <= width && self.y1 <= height
    }
}

/// One chip: top-left corner `(x, y)` and size `w x h`, pixels in the frame as logged.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ChipBox {
    pub x: u32,
    pub y: u32,
    pub w: u32,
    pub h: u32,
}

/// Chips of `chip_size x chip_size` tiling `roi` from its top-left corner, row-major (left to
/// right, then top to bottom). Partial chips at the right and bottom edges are dropped.
pub fn chip_grid(roi: Roi, chip_size: u32) -> Vec<ChipBox> {
    let mut out = Vec::new();
    chip_grid_into(roi, chip_size, &mut out);
    out
}

/// [`chip_grid`] into a reused vector; returns `(n_cols, n_rows)`.
pub(crate) fn chip_grid_into(roi: Roi, chip_size: u32, out: &mut Vec<ChipBox>) -> (u32, u32) {
    out.clear();
    if chip_size == 0 {
        return (0, 0);
    }
    let nx = roi.width() / chip_size;
    let ny = roi.height() / chip_size;
    for j in 0..ny {
        for i in 0..nx {
            out.push(ChipBox {
                x: roi.x0 + i * chip_size,
                y: roi.y0 + j * chip_size,
                w: chip_size,
                h: chip_size,
            });
        }
    }
    (nx, ny)
}

/// Copy of the pixels of chip `b` (clipped to the frame; an empty image if `b` lies outside).
pub fn chip_image(frame: &RgbImage, b: ChipBox) -> RgbImage {
    let x0 = b.x.min(frame.width());
    let y0 = b.y.min(frame.height());
    let x1 = b.x.saturating_add(b.w).min(frame.width());
    let y1 = b.y.saturating_add(b.h).min(frame.height());
    let mut out = RgbImage::new(x1 - x0, y1 - y0);
    for y in y0..y1 {
        for x in x0..x1 {
            out.put_pixel(x - x0, y - y0, *frame.get_pixel(x, y));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_crop_of_paper_frame_is_200_by_160() {
        let r = Roi::paper_crop(320, 240);
        assert_eq!(
            r,
            Roi {
                x0: 60,
                y0: 0,
                x1: 260,
                y1: 160
            }
        );
        assert_eq!(chip_grid(r, 24).len(), 8 * 6); // the paper's 48 chips per frame
        let r = Roi::paper_crop(640, 480);
        assert_eq!(
            r,
            Roi {
                x0: 120,
                y0: 0,
                x1: 520,
                y1: 320
            }
        );
    }

    #[test]
    fn grid_tiles_roi_and_drops_partial_chips() {
        let roi = Roi {
            x0: 5,
            y0: 7,
            x1: 5 + 50,
            y1: 7 + 73,
        };
        let g = chip_grid(roi, 24);
        // 50/24 = 2 columns, 73/24 = 3 rows
        assert_eq!(g.len(), 6);
        assert_eq!(
            g[0],
            ChipBox {
                x: 5,
                y: 7,
                w: 24,
                h: 24
            }
        );
        assert_eq!(
            g[1],
            ChipBox {
                x: 29,
                y: 7,
                w: 24,
                h: 24
            }
        );
        assert_eq!(
            g[2],
            ChipBox {
                x: 5,
                y: 31,
                w: 24,
                h: 24
            }
        );
        assert_eq!(
            g[5],
            ChipBox {
                x: 29,
                y: 55,
                w: 24,
                h: 24
            }
        );
        for b in &g {
            assert!(b.x + b.w <= roi.x1 && b.y + b.h <= roi.y1);
        }
        assert!(chip_grid(
            Roi {
                x0: 0,
                y0: 0,
                x1: 23,
                y1: 100
            },
            24
        )
        .is_empty());
        assert!(chip_grid(roi, 0).is_empty());
    }

    #[test]
    fn chip_image_copies_pixels() {
        let frame = RgbImage::from_fn(10, 8, |x, y| image::Rgb([x as u8, y as u8, 7]));
        let c = chip_image(
            &frame,
            ChipBox {
                x: 2,
                y: 3,
                w: 4,
                h: 2,
            },
        );
        assert_eq!(c.dimensions(), (4, 2));
        assert_eq!(c.get_pixel(0, 0).0, [2, 3, 7]);
        assert_eq!(c.get_pixel(3, 1).0, [5, 4, 7]);
        let c = chip_image(
            &frame,
            ChipBox {
                x: 8,
                y: 6,
                w: 4,
                h: 4,
            },
        );
        assert_eq!(c.dimensions(), (2, 2));
    }
}
