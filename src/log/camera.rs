//! Camera images as drivers publish them, to RGB: `sensor_msgs/CompressedImage` format strings
//! in image_transport's forms, and the raw `sensor_msgs/Image` encodings of colour, Bayer,
//! YUV 4:2:2 and 16-bit cameras.
//!
//! - Compressed: `jpeg`, `png`, and `"<enc>; jpeg compressed <enc>"` /
//!   `"<enc>; png compressed <enc>"` (image_transport's compressed plugin). `compressedDepth`
//!   (depth maps) is refused: it is not a camera image.
//! - Raw: `rgb8`, `bgr8`, `rgba8`, `bgra8`, `mono8`, `mono16`, `rgb16`, `bgr16` (16-bit: the
//!   high byte, `v >> 8`, of each value in the message's byte order), `bayer_rggb8`,
//!   `bayer_bggr8`, `bayer_gbrg8`, `bayer_grbg8` (demosaiced bilinearly: each pixel keeps its
//!   own colour, the other two are the mean of the nearest pixels of that colour), and
//!   `yuv422` (`uyvy`: U Y0 V Y1) and `yuv422_yuy2` (`yuyv`: Y0 U Y1 V), BT.601 limited range:
//!   `R = 1.164 (Y−16) + 1.596 (V−128)`, `G = 1.164 (Y−16) − 0.391 (U−128) − 0.813 (V−128)`,
//!   `B = 1.164 (Y−16) + 2.018 (U−128)`, rounded and clamped.

use super::msg::Image;

/// The raw encodings read, for messages.
/// The largest image side terramem takes (pixels): a CameraInfo or image claiming more is a
/// damaged message, not a camera (the chip grid of one would not fit in memory).
pub const MAX_IMAGE_SIDE: u32 = 16_384;

pub const RAW_ENCODINGS: &str = "rgb8, bgr8, rgba8, bgra8, mono8, mono16, rgb16, bgr16, bayer_rggb8, bayer_bggr8, bayer_gbrg8, bayer_grbg8, yuv422 (uyvy) and yuv422_yuy2 (yuyv)";

/// How a compressed image is stored.
pub fn compressed_format(format: &str) -> Result<image::ImageFormat, String> {
    let f = format.to_ascii_lowercase();
    if f.contains("compresseddepth") {
        return Err(format!(
            "`{format}` is a compressedDepth image (a depth map, not a camera image): point [topics] image at the colour camera's compressed topic"
        ));
    }
    // image_transport: "<enc>; jpeg compressed <enc>" or "<enc>; png compressed <enc>"
    let codec = match f.split_once(';') {
        Some((_, rest)) => rest.split_whitespace().next().unwrap_or(""),
        None => f.trim(),
    };
    match codec {
        "jpeg" | "jpg" => Ok(image::ImageFormat::Jpeg),
        "png" => Ok(image::ImageFormat::Png),
        _ => Err(format!(
            "unknown compressed format `{format}`: jpeg, png, and image_transport's `<enc>; jpeg compressed <enc>` and `<enc>; png compressed <enc>` are read"
        )),
    }
}

/// The layout of a raw encoding: bytes per pixel (per pair of pixels for YUV, 2 pixels).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Layout {
    Rgb8 {
        bgr: bool,
        alpha: bool,
    },
    Mono8,
    Mono16,
    Rgb16 {
        bgr: bool,
    },
    /// The colour of the top-left 2×2 cell, row-major: 0 red, 1 green, 2 blue.
    Bayer([u8; 4]),
    /// Byte offsets within each 4-byte pair of Y0, U, Y1, V.
    Yuv422 {
        y0: usize,
        u: usize,
        y1: usize,
        v: usize,
    },
}

impl Layout {
    fn of(encoding: &str) -> Option<Layout> {
        Some(match encoding {
            "rgb8" => Layout::Rgb8 {
                bgr: false,
                alpha: false,
            },
            "bgr8" => Layout::Rgb8 {
                bgr: true,
                alpha: false,
            },
            "rgba8" => Layout::Rgb8 {
                bgr: false,
                alpha: true,
            },
            "bgra8" => Layout::Rgb8 {
                bgr: true,
                alpha: true,
            },
            "mono8" | "8UC1" => Layout::Mono8,
            "mono16" | "16UC1" => Layout::Mono16,
            "rgb16" => Layout::Rgb16 { bgr: false },
            "bgr16" => Layout::Rgb16 { bgr: true },
            "bayer_rggb8" => Layout::Bayer([0, 1, 1, 2]),
            "bayer_bggr8" => Layout::Bayer([2, 1, 1, 0]),
            "bayer_gbrg8" => Layout::Bayer([1, 2, 0, 1]),
            "bayer_grbg8" => Layout::Bayer([1, 0, 2, 1]),
            "yuv422" | "uyvy" => Layout::Yuv422 {
                y0: 1,
                u: 0,
                y1: 3,
                v: 2,
            },
            "yuv422_yuy2" | "yuyv" => Layout::Yuv422 {
                y0: 0,
                u: 1,
                y1: 2,
                v: 3,
            },
            _ => return None,
        })
    }

    /// Bytes a row of `width` pixels needs at least.
    fn row_bytes(self, width: usize) -> usize {
        match self {
            Layout::Rgb8 { alpha, .. } => width * if alpha { 4 } else { 3 },
            Layout::Mono8 | Layout::Bayer(_) => width,
            Layout::Mono16 => 2 * width,
            Layout::Rgb16 { .. } => 6 * width,
            Layout::Yuv422 { .. } => 2 * width,
        }
    }
}

/// Checks a raw image's encoding and size (what a reader can check without converting).
pub fn check_raw(raw: &Image<'_>) -> Result<(), String> {
    let layout = Layout::of(&raw.encoding).ok_or_else(|| {
        format!(
            "unknown encoding `{}`: {RAW_ENCODINGS} are read",
            raw.encoding
        )
    })?;
    if raw.width > MAX_IMAGE_SIDE || raw.height > MAX_IMAGE_SIDE {
        return Err(format!(
            "{}×{} pixels is more than the {MAX_IMAGE_SIDE} a side of any camera",
            raw.width, raw.height
        ));
    }
    let (w, h, step) = (raw.width as usize, raw.height as usize, raw.step as usize);
    let expected = h.checked_mul(step).ok_or("height × step overflows")?;
    if raw.data.len() != expected {
        return Err(format!(
            "data is {} bytes, but height × step = {h} × {step} = {expected}",
            raw.data.len()
        ));
    }
    let need = layout.row_bytes(w);
    if step < need {
        return Err(format!(
            "step {step} is less than the {need} bytes a row of {w} `{}` pixels takes",
            raw.encoding
        ));
    }
    if let Layout::Yuv422 { .. } = layout {
        if w % 2 != 0 {
            return Err(format!(
                "a `{}` image must have an even width, not {w}",
                raw.encoding
            ));
        }
    }
    Ok(())
}

/// BT.601 limited-range YUV to RGB, rounded and clamped (the module's formula).
pub fn yuv_to_rgb(y: u8, u: u8, v: u8) -> [u8; 3] {
    let (c, d, e) = (
        f32::from(y) - 16.0,
        f32::from(u) - 128.0,
        f32::from(v) - 128.0,
    );
    let q = |x: f32| (x + 0.5).floor().clamp(0.0, 255.0) as u8;
    [
        q(1.164 * c + 1.596 * e),
        q(1.164 * c - 0.391 * d - 0.813 * e),
        q(1.164 * c + 2.018 * d),
    ]
}

/// Converts a raw image (checked by [`check_raw`]) to RGB.
pub fn raw_to_rgb(raw: &Image<'_>) -> Result<image::RgbImage, String> {
    check_raw(raw)?;
    let layout = Layout::of(&raw.encoding).ok_or("unknown encoding")?;
    let (w, h, step) = (raw.width as usize, raw.height as usize, raw.step as usize);
    let row = |y: usize| &raw.data[y * step..y * step + layout.row_bytes(w)];
    let big = raw.is_bigendian != 0;
    let hi16 = |p: &[u8]| if big { p[0] } else { p[1] };
    let mut out = image::RgbImage::new(raw.width, raw.height);
    let buf: &mut [u8] = &mut out;
    match layout {
        Layout::Rgb8 { bgr, alpha } => {
            let n = if alpha { 4 } else { 3 };
            for y in 0..h {
                for (o, p) in buf[3 * w * y..3 * w * (y + 1)]
                    .chunks_exact_mut(3)
                    .zip(row(y).chunks_exact(n))
                {
                    o.copy_from_slice(&if bgr {
                        [p[2], p[1], p[0]]
                    } else {
                        [p[0], p[1], p[2]]
                    });
                }
            }
        }
        Layout::Mono8 => {
            for y in 0..h {
                for (o, &g) in buf[3 * w * y..3 * w * (y + 1)]
                    .chunks_exact_mut(3)
                    .zip(row(y))
                {
                    o.fill(g);
                }
            }
        }
        Layout::Mono16 => {
            for y in 0..h {
                for (o, p) in buf[3 * w * y..3 * w * (y + 1)]
                    .chunks_exact_mut(3)
                    .zip(row(y).chunks_exact(2))
                {
                    o.fill(hi16(p));
                }
            }
        }
        Layout::Rgb16 { bgr } => {
            for y in 0..h {
                for (o, p) in buf[3 * w * y..3 * w * (y + 1)]
                    .chunks_exact_mut(3)
                    .zip(row(y).chunks_exact(6))
                {
                    let (r, g, b) = (hi16(&p[0..2]), hi16(&p[2..4]), hi16(&p[4..6]));
                    o.copy_from_slice(&if bgr { [b, g, r] } else { [r, g, b] });
                }
            }
        }
        Layout::Yuv422 { y0, u, y1, v } => {
            for y in 0..h {
                for (o, p) in buf[3 * w * y..3 * w * (y + 1)]
                    .chunks_exact_mut(6)
                    .zip(row(y).chunks_exact(4))
                {
                    o[..3].copy_from_slice(&yuv_to_rgb(p[y0], p[u], p[v]));
                    o[3..].copy_from_slice(&yuv_to_rgb(p[y1], p[u], p[v]));
                }
            }
        }
        Layout::Bayer(cell) => demosaic(raw, step, cell, buf),
    }
    Ok(out)
}

/// Bilinear demosaicing: each pixel keeps its own colour; each missing colour is the mean of
/// the pixels of that colour among its 8 neighbours (those inside the image).
fn demosaic(raw: &Image<'_>, step: usize, cell: [u8; 4], out: &mut [u8]) {
    let (w, h) = (raw.width as usize, raw.height as usize);
    let colour = |x: usize, y: usize| cell[(y % 2) * 2 + (x % 2)] as usize;
    let at = |x: usize, y: usize| raw.data[y * step + x];
    for y in 0..h {
        for x in 0..w {
            let own = colour(x, y);
            let mut sum = [0u32; 3];
            let mut cnt = [0u32; 3];
            for dy in -1i64..=1 {
                for dx in -1i64..=1 {
                    let (xx, yy) = (x as i64 + dx, y as i64 + dy);
                    if xx < 0 || yy < 0 || xx >= w as i64 || yy >= h as i64 || (dx, dy) == (0, 0) {
                        continue;
                    }
                    let (xx, yy) = (xx as usize, yy as usize);
                    let c = colour(xx, yy);
                    sum[c] += u32::from(at(xx, yy));
                    cnt[c] += 1;
                }
            }
            let o = &mut out[3 * (y * w + x)..3 * (y * w + x) + 3];
            for (c, (o, (&s, &n))) in o.iter_mut().zip(sum.iter().zip(&cnt)).enumerate() {
                *o = match (s + n / 2).checked_div(n) {
                    Some(mean) if c != own => mean as u8,
                    _ => at(x, y),
                };
            }
        }
    }
}

/// Why a frame could not be encoded as JPEG.
#[derive(Debug, thiserror::Error)]
pub enum JpegError {
    #[error("JPEG encoding failed: {0}")]
    Encode(String),
    #[error("image {width}x{height} is too large for JPEG (at most 65535 a side)")]
    TooLarge { width: u32, height: u32 },
}

/// Encodes an image as baseline JPEG at `quality` (1–100, clamped) with standard Huffman
/// tables and 4:2:0 chroma subsampling below quality 90 (4:4:4 from 90), as libjpeg and
/// ROS `image_transport` do by default. Uses the `jpeg-encoder` crate (AVX2 DCT when the CPU
/// has it), several times faster than the `image` crate's encoder.
pub fn encode_jpeg(img: &image::RgbImage, quality: u8) -> Result<Vec<u8>, JpegError> {
    let (width, height) = img.dimensions();
    let too_large = || JpegError::TooLarge { width, height };
    let w16 = u16::try_from(width).map_err(|_| too_large())?;
    let h16 = u16::try_from(height).map_err(|_| too_large())?;
    let mut out = Vec::with_capacity(img.as_raw().len() / 8);
    let enc = jpeg_encoder::Encoder::new(&mut out, quality.clamp(1, 100));
    enc.encode(img.as_raw(), w16, h16, jpeg_encoder::ColorType::Rgb)
        .map_err(|e| JpegError::Encode(e.to_string()))?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::log::msg::Header;
    use proptest::prelude::*;

    fn image<'a>(w: u32, h: u32, enc: &str, step: u32, data: &'a [u8], big: bool) -> Image<'a> {
        Image {
            header: Header::default(),
            height: h,
            width: w,
            encoding: enc.into(),
            is_bigendian: u8::from(big),
            step,
            data,
        }
    }

    #[test]
    fn format_strings_as_image_transport_writes_them() {
        for (f, want) in [
            ("jpeg", image::ImageFormat::Jpeg),
            ("JPEG", image::ImageFormat::Jpeg),
            ("png", image::ImageFormat::Png),
            ("rgb8; jpeg compressed bgr8", image::ImageFormat::Jpeg),
            ("bgr8; png compressed bgr8", image::ImageFormat::Png),
            ("mono8; jpeg compressed mono8", image::ImageFormat::Jpeg),
        ] {
            assert_eq!(compressed_format(f), Ok(want), "{f}");
        }
        let e = compressed_format("16UC1; compressedDepth png").unwrap_err();
        assert!(e.contains("compressedDepth"), "{e}");
        assert!(compressed_format("theora").is_err());
    }

    /// The BT.601 formula written out independently, in f64.
    fn yuv_reference(y: f64, u: f64, v: f64) -> [f64; 3] {
        let (c, d, e) = (y - 16.0, u - 128.0, v - 128.0);
        [
            1.164 * c + 1.596 * e,
            1.164 * c - 0.391 * d - 0.813 * e,
            1.164 * c + 2.018 * d,
        ]
        .map(|x| x.clamp(0.0, 255.0))
    }

    proptest! {
        #[test]
        fn yuv_matches_the_formula(y in 0u8..=255, u in 0u8..=255, v in 0u8..=255) {
            let got = yuv_to_rgb(y, u, v);
            let want = yuv_reference(f64::from(y), f64::from(u), f64::from(v));
            for c in 0..3 {
                prop_assert!((f64::from(got[c]) - want[c]).abs() <= 0.5 + 1e-3, "{got:?} vs {want:?}");
            }
        }

        /// A Bayer mosaic of any image: each pixel's own colour comes back exactly, and the
        /// interpolated ones are the means of the neighbours written out.
        #[test]
        fn bayer_keeps_each_pixels_colour(
            pixels in prop::collection::vec(prop::array::uniform3(0u8..=255), 6 * 5),
            pattern in 0usize..4,
        ) {
            let (w, h) = (6usize, 5usize);
            let (enc, cell): (&str, [u8; 4]) = [
                ("bayer_rggb8", [0, 1, 1, 2]),
                ("bayer_bggr8", [2, 1, 1, 0]),
                ("bayer_gbrg8", [1, 2, 0, 1]),
                ("bayer_grbg8", [1, 0, 2, 1]),
            ][pattern];
            let colour = |x: usize, y: usize| cell[(y % 2) * 2 + (x % 2)] as usize;
            let mosaic: Vec<u8> = (0..h)
                .flat_map(|y| (0..w).map(move |x| (x, y)))
                .map(|(x, y)| pixels[y * w + x][colour(x, y)])
                .collect();
            let rgb = raw_to_rgb(&image(w as u32, h as u32, enc, w as u32, &mosaic, false)).unwrap();
            for y in 0..h {
                for x in 0..w {
                    let p = rgb.get_pixel(x as u32, y as u32).0;
                    prop_assert_eq!(p[colour(x, y)], pixels[y * w + x][colour(x, y)]);
                    for (c, &got) in p.iter().enumerate() {
                        if c == colour(x, y) { continue; }
                        let mut v = Vec::new();
                        for yy in y.saturating_sub(1)..(y + 2).min(h) {
                            for xx in x.saturating_sub(1)..(x + 2).min(w) {
                                if (xx, yy) != (x, y) && colour(xx, yy) == c {
                                    v.push(u32::from(mosaic[yy * w + xx]));
                                }
                            }
                        }
                        let want = (v.iter().sum::<u32>() + v.len() as u32 / 2) / v.len() as u32;
                        prop_assert_eq!(u32::from(got), want);
                    }
                }
            }
        }
    }

    #[test]
    fn yuv_byte_orders_and_16_bit() {
        // one pair of pixels: Y0 = 81, Y1 = 145, U = 90, V = 240 (a red-ish pair)
        let uyvy = [90u8, 81, 240, 145];
        let yuyv = [81u8, 90, 145, 240];
        let a = raw_to_rgb(&image(2, 1, "yuv422", 4, &uyvy, false)).unwrap();
        let b = raw_to_rgb(&image(2, 1, "yuv422_yuy2", 4, &yuyv, false)).unwrap();
        assert_eq!(a, b);
        assert_eq!(a.get_pixel(0, 0).0, yuv_to_rgb(81, 90, 240));
        assert_eq!(a.get_pixel(1, 0).0, yuv_to_rgb(145, 90, 240));
        // 16 bit: the high byte, in either byte order
        let le = [0x34u8, 0xab, 0x01, 0x10, 0xff, 0x7f];
        let be = [0xabu8, 0x34, 0x10, 0x01, 0x7f, 0xff];
        let c = raw_to_rgb(&image(1, 1, "rgb16", 6, &le, false)).unwrap();
        assert_eq!(c.get_pixel(0, 0).0, [0xab, 0x10, 0x7f]);
        let d = raw_to_rgb(&image(1, 1, "bgr16", 6, &be, true)).unwrap();
        assert_eq!(d.get_pixel(0, 0).0, [0x7f, 0x10, 0xab]);
        let m = raw_to_rgb(&image(1, 1, "mono16", 2, &[0x00, 0x80], false)).unwrap();
        assert_eq!(m.get_pixel(0, 0).0, [0x80; 3]);
        // sizes are checked
        assert!(check_raw(&image(3, 1, "yuv422", 6, &[0; 6], false)).is_err());
        assert!(check_raw(&image(2, 2, "rgb16", 12, &[0; 20], false)).is_err());
        let e = check_raw(&image(2, 2, "nv12", 2, &[0; 4], false)).unwrap_err();
        assert!(e.contains("bayer_rggb8"), "{e}");
    }
}
