//! Tests of the pictures: colour code, reconstruction, maps, layout, sheet, plots, PNG.

use super::frame::{COLOUR_BAR_WIDTH as BAR_W, MAP_MIN_HEIGHT as MIN_H};
use super::sheet::{cell_size, sheet_order};
use super::text::{draw_text, Align};
use super::*;
use crate::bank::{BankMeta, BankParams, ChipLabels, ChipSource, ExemplarBank, TrainingSet};
use crate::features::{chip_grid, ChipBox, Roi};
use image::{Rgb, RgbImage};
use ndarray::{Array1, Array2};

/// Solid chip colour of cluster `c`.
const CLUSTER_RGB: [[u8; 3]; 3] = [[200, 30, 30], [30, 200, 30], [30, 30, 200]];
/// Cluster `c`'s resistance, roughness, friction (cluster 2 has no friction).
const CLUSTER_VTI: [(f64, f64, Option<f64>); 3] = [
    (0.02, 0.3, Some(0.85)),
    (0.12, 1.2, Some(0.5)),
    (0.24, 2.4, None),
];

/// Feature centre of cluster `c` in 2-D.
fn centre(c: usize) -> [f32; 2] {
    [[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]][c]
}

/// Three tight clusters, cluster c with 4 + 4c chips (so their coverage differs), each chip a
/// solid 24x24 image of its cluster colour.
fn training() -> TrainingSet {
    let mut rows = Vec::new();
    let mut chips = Vec::new();
    let mut labels = Vec::new();
    let mut sources = Vec::new();
    for c in 0..3 {
        for k in 0..(4 + 4 * c) {
            let jitter = 0.05 * (k as f32 - 2.0);
            let [a, b] = centre(c);
            rows.extend_from_slice(&[a + jitter, b - jitter]);
            chips.push(RgbImage::from_pixel(24, 24, Rgb(CLUSTER_RGB[c])));
            let (r, g, f) = CLUSTER_VTI[c];
            labels.push(ChipLabels {
                resistance: Some(r),
                roughness: Some(g),
                friction: f,
            });
            sources.push(ChipSource::default());
        }
    }
    let n = chips.len();
    TrainingSet {
        features: Array2::from_shape_vec((n, 2), rows).unwrap(),
        chips,
        labels,
        sources,
        truth: Vec::new(),
        weights: Vec::new(),
        friction_min: Vec::new(),
    }
}

fn bank() -> ExemplarBank {
    ExemplarBank::build(&training(), &BankParams::new(3), BankMeta::default()).unwrap()
}

/// The exemplar index whose chip has cluster `c`'s colour.
fn exemplar_of(bank: &ExemplarBank, c: usize) -> usize {
    bank.exemplars()
        .iter()
        .position(|e| e.chip.get_pixel(0, 0).0 == CLUSTER_RGB[c])
        .unwrap()
}

fn frame(w: u32, h: u32) -> RgbImage {
    RgbImage::from_fn(w, h, |x, y| {
        Rgb([(x * 3 % 256) as u8, (y * 5 % 256) as u8, 100])
    })
}

fn score(c: Rgb<u8>) -> i32 {
    c[1] as i32 - c[0] as i32
}

#[test]
fn colour_is_monotonic_in_desirability() {
    for kind in VtiKind::ALL {
        let (good, bad) = kind.range();
        let mut prev = i32::MIN;
        for i in 0..100 {
            // From the undesirable end to the desirable end.
            let v = bad + (good - bad) * i as f64 / 99.0;
            let c = colour(kind, Some(v), true);
            assert_eq!(c[2], 0, "{kind:?} known colours have no blue");
            assert!(score(c) >= prev, "{kind:?} at {v}: {c:?}");
            prev = score(c);
        }
        assert_eq!(colour(kind, Some(bad), true), Rgb([255, 0, 0]));
        assert_eq!(colour(kind, Some(good), true), Rgb([0, 255, 0]));
        assert_eq!(
            colour(kind, Some((good + bad) / 2.0), true),
            Rgb([255, 255, 0])
        );
        // Clamped beyond the range.
        let beyond_bad = bad + (bad - good);
        let beyond_good = good + (good - bad);
        assert_eq!(colour(kind, Some(beyond_bad), true), Rgb([255, 0, 0]));
        assert_eq!(colour(kind, Some(beyond_good), true), Rgb([0, 255, 0]));
    }
    // The desirable directions as documented.
    let r = |k, v| score(colour(k, Some(v), true));
    assert!(r(VtiKind::Resistance, 0.03) > r(VtiKind::Resistance, 0.2));
    assert!(r(VtiKind::Roughness, 0.5) > r(VtiKind::Roughness, 2.0));
    assert!(r(VtiKind::Friction, 0.8) > r(VtiKind::Friction, 0.2));
    assert_eq!(VtiKind::Roughness.unit(), "1/s");
    assert_eq!(VtiKind::Resistance.unit(), "–");
    assert_eq!(VtiKind::Friction.unit(), "–");
}

#[test]
fn unknown_chips_are_blue_tinted_cyan_good_magenta_bad() {
    for kind in VtiKind::ALL {
        let (good, bad) = kind.range();
        assert_eq!(colour(kind, Some(good), false), Rgb([0, 255, 255]));
        assert_eq!(colour(kind, Some(bad), false), Rgb([255, 0, 255]));
        let mut prev = i32::MIN;
        for i in 0..100 {
            let v = bad + (good - bad) * i as f64 / 99.0;
            let c = colour(kind, Some(v), false);
            assert_eq!(c[2], 255, "unknown chips are blue-tinted");
            assert_ne!(c, colour(kind, Some(v), true));
            assert!(score(c) >= prev);
            prev = score(c);
        }
        assert_eq!(colour(kind, None, true), NO_VALUE);
        assert_eq!(colour(kind, None, false), NO_VALUE);
        assert_eq!(colour(kind, Some(f64::NAN), true), NO_VALUE);
    }
}

#[test]
fn reconstruction_puts_each_exemplar_chip_in_place() {
    let bank = bank();
    assert_eq!(bank.exemplars().len(), 3);
    let (w, h) = (90, 60);
    let roi = Roi {
        x0: 5,
        y0: 4,
        x1: 5 + 72,
        y1: 4 + 48,
    };
    let chips = chip_grid(roi, 24); // 3 x 2
    assert_eq!(chips.len(), 6);
    // Chip i looks like cluster i % 3; chip 5 is far from everything (unknown).
    let preds: Vec<_> = (0..6)
        .map(|i| {
            let [a, b] = if i == 5 { [60.0, 60.0] } else { centre(i % 3) };
            bank.predict(Array1::from(vec![a, b]).view())
        })
        .collect();
    assert!(preds[..5].iter().all(|p| p.known));
    assert!(!preds[5].known);
    let base = frame(w, h);
    let img = reconstruction(w, h, &chips, &preds, &bank, Some(&base)).unwrap();
    assert_eq!(img.dimensions(), (w, h));
    for (i, b) in chips.iter().enumerate() {
        let expect = bank.exemplars()[preds[i].exemplar].chip.get_pixel(0, 0).0;
        if i < 5 {
            assert_eq!(expect, CLUSTER_RGB[i % 3]);
            assert_eq!(preds[i].exemplar, exemplar_of(&bank, i % 3));
        }
        for y in b.y..b.y + b.h {
            for x in b.x..b.x + b.w {
                let edge = x == b.x || y == b.y || x == b.x + b.w - 1 || y == b.y + b.h - 1;
                let want = if i == 5 && edge {
                    UNKNOWN_OUTLINE.0
                } else {
                    expect
                };
                assert_eq!(img.get_pixel(x, y).0, want, "chip {i} at ({x},{y})");
            }
        }
    }
    // Outside the chips: the base, dimmed.
    for (x, y) in [(0, 0), (4, 30), (80, 10), (50, 55)] {
        let p = base.get_pixel(x, y).0;
        let want = p.map(|c| (c as f32 * RECONSTRUCTION_DIM).round() as u8);
        assert_eq!(img.get_pixel(x, y).0, want);
    }
    // Without a base: black outside.
    let img = reconstruction(w, h, &chips, &preds, &bank, None).unwrap();
    assert_eq!(img.get_pixel(0, 0).0, [0, 0, 0]);
    assert_eq!(img.get_pixel(6, 6).0, CLUSTER_RGB[0]);
}

#[test]
fn reconstruction_resizes_and_clips_and_rejects_bad_input() {
    let bank = bank();
    let p = bank.predict(Array1::from(vec![10.0f32, 0.0]).view());
    // A 12x12 box gets the (solid) 24x24 chip shrunk; a box past the frame edge is clipped.
    let chips = [
        ChipBox {
            x: 0,
            y: 0,
            w: 12,
            h: 12,
        },
        ChipBox {
            x: 30,
            y: 10,
            w: 24,
            h: 24,
        },
    ];
    let img = reconstruction(40, 20, &chips, &[p, p], &bank, None).unwrap();
    assert_eq!(img.dimensions(), (40, 20));
    assert_eq!(img.get_pixel(11, 11).0, CLUSTER_RGB[1]);
    assert_eq!(img.get_pixel(12, 12).0, [0, 0, 0]);
    assert_eq!(img.get_pixel(39, 19).0, CLUSTER_RGB[1]);
    assert!(matches!(
        reconstruction(40, 20, &chips, &[p], &bank, None),
        Err(VizError::Length { .. })
    ));
    let mut bad = p;
    bad.exemplar = 99;
    assert!(matches!(
        reconstruction(40, 20, &chips[..1], &[bad], &bank, None),
        Err(VizError::NoSuchExemplar { .. })
    ));
    assert!(matches!(
        reconstruction(40, 20, &chips[..1], &[p], &bank, Some(&frame(10, 10))),
        Err(VizError::BaseSize { .. })
    ));
}

fn grey(p: Rgb<u8>) -> u8 {
    let l = 0.299 * p[0] as f32 + 0.587 * p[1] as f32 + 0.114 * p[2] as f32;
    (l * MAP_DIM).round() as u8
}

#[test]
fn vti_map_fills_chips_and_has_a_colour_bar() {
    let f = frame(96, 144);
    let chips = chip_grid(Roi::full(96, 144), 24); // 4 x 6
    let values: Vec<(Option<f64>, bool)> = (0..chips.len())
        .map(|i| match i % 4 {
            0 => (Some(0.01), true),
            1 => (Some(0.25), true),
            2 => (Some(0.01), false),
            _ => (None, true),
        })
        .collect();
    // Leave the last chip out so some frame shows through.
    let n = chips.len() - 1;
    let m = vti_map(VtiKind::Resistance, &f, &chips[..n], &values[..n]).unwrap();
    assert_eq!(m.dimensions(), (96 + BAR_W, 144));
    for (i, b) in chips[..n].iter().enumerate() {
        let c = colour(VtiKind::Resistance, values[i].0, values[i].1);
        for (x, y) in [(b.x, b.y), (b.x + 13, b.y + 7)] {
            let g = grey(*f.get_pixel(x, y)) as f32;
            let want =
                c.0.map(|c| (MAP_ALPHA * c as f32 + (1.0 - MAP_ALPHA) * g).round() as u8);
            assert_eq!(m.get_pixel(x, y).0, want, "chip {i}");
        }
    }
    let last = chips[n];
    let g = grey(*f.get_pixel(last.x + 3, last.y + 3));
    assert_eq!(m.get_pixel(last.x + 3, last.y + 3).0, [g, g, g]);
    // Colour bar: known strip from the high value (red for resistance) at the top to the low
    // value (green) at the bottom, unknown strip magenta to cyan.
    let bx = 96 + 6 + 7;
    let ux = 96 + 22 + 3;
    let top = 20;
    let bottom = 144 - 11;
    assert_eq!(m.get_pixel(bx, top).0, [255, 0, 0]);
    assert_eq!(m.get_pixel(bx, bottom).0, [0, 255, 0]);
    assert_eq!(m.get_pixel(ux, top).0, [255, 0, 255]);
    assert_eq!(m.get_pixel(ux, bottom).0, [0, 255, 255]);
    // Tick labels: light text pixels right of the ticks.
    let text = (96 + 35..96 + BAR_W)
        .flat_map(|x| (0..144).map(move |y| (x, y)))
        .filter(|&(x, y)| m.get_pixel(x, y)[0] > 128)
        .count();
    assert!(text > 60, "tick labels drawn ({text} px)");
    // Friction is the other way round: green (desirable, high) at the top.
    let m = vti_map(VtiKind::Friction, &f, &[], &[]).unwrap();
    assert_eq!(m.get_pixel(bx, top).0, [0, 255, 0]);
    // Low frames are padded to the minimum height.
    let m = vti_map(VtiKind::Roughness, &frame(48, 24), &[], &[]).unwrap();
    assert_eq!(m.dimensions(), (48 + BAR_W, MIN_H));
    assert!(matches!(
        vti_map(VtiKind::Roughness, &f, &chips, &values[..1]),
        Err(VizError::Length { .. })
    ));
}

#[test]
fn panel_layout_sizes_and_positions() {
    let f = RgbImage::from_pixel(100, 80, Rgb([10, 20, 30]));
    let rec = RgbImage::from_pixel(100, 80, Rgb([40, 50, 60]));
    let map = |v: u8, w: u32| RgbImage::from_pixel(w, 90, Rgb([v, v, 0]));
    let pred = vec![
        (VtiKind::Resistance, map(200, 172)),
        (VtiKind::Roughness, map(210, 172)),
    ];
    let p = panel(&f, &rec, &pred, None, None);
    assert_eq!(
        p.dimensions(),
        (100 + 100 + 172 + 172 + 5 * GAP, 90 + TITLE_HEIGHT + 2 * GAP)
    );
    // Tiles below their titles, left to right.
    let y = GAP + TITLE_HEIGHT;
    assert_eq!(p.get_pixel(GAP, y).0, [10, 20, 30]);
    assert_eq!(p.get_pixel(2 * GAP + 100, y).0, [40, 50, 60]);
    assert_eq!(p.get_pixel(3 * GAP + 200, y).0, [200, 200, 0]);
    assert_eq!(p.get_pixel(4 * GAP + 372, y + 89).0, [210, 210, 0]);
    // The frame column is 90 high but the frame 80: background below it.
    assert_eq!(p.get_pixel(GAP, y + 85).0, BACKGROUND.0);
    // Titles are drawn.
    let ink = (GAP..GAP + 100)
        .flat_map(|x| (GAP..GAP + TITLE_HEIGHT).map(move |y| (x, y)))
        .filter(|&(x, y)| p.get_pixel(x, y)[0] > 128)
        .count();
    assert!(ink > 20, "title 'frame' drawn ({ink} px)");

    // Measured (roughness only) and truth (both) rows, aligned by kind.
    let meas = vec![(VtiKind::Roughness, map(150, 172))];
    let truth = vec![
        (VtiKind::Roughness, map(120, 172)),
        (VtiKind::Resistance, map(110, 172)),
    ];
    let p = panel(&f, &rec, &pred, Some(&meas), Some(&truth));
    let row = TITLE_HEIGHT + 90 + GAP;
    assert_eq!(
        p.dimensions(),
        (100 + 100 + 172 + 172 + 5 * GAP, GAP + 3 * row)
    );
    let col2 = 3 * GAP + 200;
    let col3 = 4 * GAP + 372;
    assert_eq!(p.get_pixel(col3, GAP + row + TITLE_HEIGHT).0, [150, 150, 0]);
    assert_eq!(p.get_pixel(col2, GAP + row + TITLE_HEIGHT).0, BACKGROUND.0);
    assert_eq!(p.get_pixel(GAP, GAP + row + TITLE_HEIGHT).0, BACKGROUND.0);
    assert_eq!(
        p.get_pixel(col3, GAP + 2 * row + TITLE_HEIGHT).0,
        [120, 120, 0]
    );
    assert_eq!(
        p.get_pixel(col2, GAP + 2 * row + TITLE_HEIGHT).0,
        [110, 110, 0]
    );
    // A kind only in the truth row gets its own column.
    let extra = vec![(VtiKind::Friction, map(90, 50))];
    let p = panel(&f, &rec, &pred, None, Some(&extra));
    assert_eq!(p.width(), 100 + 100 + 172 + 172 + 50 + 6 * GAP);
    assert_eq!(
        p.get_pixel(5 * GAP + 544, GAP + row + TITLE_HEIGHT).0,
        [90, 90, 0]
    );
}

#[test]
fn grid_of_nothing_is_just_the_border() {
    assert_eq!(grid(&[]).dimensions(), (GAP, GAP));
}

#[test]
fn bank_sheet_places_scaled_chips_in_sort_order() {
    let bank = bank();
    let ex = bank.exemplars();
    // Coverage: cluster 2 has 12 chips, 1 has 8, 0 has 4.
    let order = sheet_order(ex, SheetSort::Coverage);
    let clusters: Vec<usize> = order
        .iter()
        .map(|&i| {
            CLUSTER_RGB
                .iter()
                .position(|c| *c == ex[i].chip.get_pixel(0, 0).0)
                .unwrap()
        })
        .collect();
    assert_eq!(clusters, vec![2, 1, 0]);
    let order_r = sheet_order(ex, SheetSort::Resistance);
    let clusters_r: Vec<usize> = order_r
        .iter()
        .map(|&i| {
            CLUSTER_RGB
                .iter()
                .position(|c| *c == ex[i].chip.get_pixel(0, 0).0)
                .unwrap()
        })
        .collect();
    assert_eq!(clusters_r, vec![0, 1, 2]);
    // Friction: cluster 2 has none, so it goes last; 0.5 before 0.85.
    let order_f = sheet_order(ex, SheetSort::Friction);
    assert_eq!(order_f[2], exemplar_of(&bank, 2));
    assert_eq!(order_f[0], exemplar_of(&bank, 1));
    // Appearance: by the first feature (0, 10, 0 -> clusters 0 and 2 before 1).
    let order_a = sheet_order(ex, SheetSort::Appearance);
    assert_eq!(order_a[2], exemplar_of(&bank, 1));

    let sheet = bank_sheet(&bank, SheetSort::Coverage);
    let (cw, ch) = cell_size(24, 24);
    assert_eq!(
        sheet.dimensions(),
        (GAP + 3 * (cw + GAP), 22 + GAP + ch + GAP)
    );
    for (slot, &c) in clusters.iter().enumerate() {
        let x0 = GAP + slot as u32 * (cw + GAP);
        let y0 = 22 + GAP;
        assert_eq!(sheet.get_pixel(x0, y0).0, CLUSTER_RGB[c]);
        assert_eq!(sheet.get_pixel(x0 + 71, y0 + 71).0, CLUSTER_RGB[c]);
        assert_ne!(sheet.get_pixel(x0 + 72, y0 + 30).0, CLUSTER_RGB[c]);
        // Text below the chip.
        let ink = (x0..x0 + cw)
            .flat_map(|x| (y0 + 73..y0 + ch).map(move |y| (x, y)))
            .filter(|&(x, y)| sheet.get_pixel(x, y)[0] > 150 && sheet.get_pixel(x, y)[2] > 150)
            .count();
        assert!(ink > 100, "tag text drawn ({ink} px)");
    }
    // Swatch of the resistance tag: cluster 2 (0.24) is nearly red.
    let x0 = GAP;
    let swatch = sheet.get_pixel(x0 + 4, 22 + GAP + 72 + 3 + 14 + 6).0;
    assert_eq!(swatch, colour(VtiKind::Resistance, Some(0.24), true).0);
    // 20 exemplars wrap into rows of 8.
    let many = {
        let mut t = training();
        let n = t.len();
        t.features = Array2::from_shape_fn((n, 2), |(i, d)| (i * 7 + d * 3) as f32);
        ExemplarBank::build(&t, &BankParams::new(20), BankMeta::default()).unwrap()
    };
    let k = many.exemplars().len() as u32;
    let sheet = bank_sheet(&many, SheetSort::Appearance);
    let rows = k.div_ceil(8);
    assert_eq!(
        sheet.dimensions(),
        (GAP + k.min(8) * (cw + GAP), 22 + GAP + rows * (ch + GAP))
    );
}

#[test]
fn png_round_trip_gives_the_same_pixels() {
    let f = frame(50, 30);
    let m = vti_map(VtiKind::Friction, &f, &[], &[]).unwrap();
    for img in [&f, &m] {
        let bytes = encode_png(img).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
        let back = image::load_from_memory(&bytes).unwrap().to_rgb8();
        assert_eq!(&back, img);
    }
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("map.png");
    save_png(&path, &m).unwrap();
    let back = image::open(&path).unwrap().to_rgb8();
    assert_eq!(back, m);
    // Only the target file is left behind.
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    assert!(matches!(
        save_png(&dir.path().join("no/such/dir.png"), &m),
        Err(VizError::Io { .. })
    ));
}

/// Pixels that are not white, and distinct colours.
fn ink(img: &RgbImage) -> (usize, usize) {
    let n = img.pixels().filter(|p| p.0 != [255, 255, 255]).count();
    let mut colours: Vec<[u8; 3]> = img.pixels().map(|p| p.0).collect();
    colours.sort_unstable();
    colours.dedup();
    (n, colours.len())
}

#[test]
fn plots_have_their_size_and_content() {
    let bank = bank();
    let d = plot_vti_distribution(&bank).unwrap();
    assert_eq!(d.dimensions(), VTI_DISTRIBUTION_SIZE);
    // Bars in the colour code: resistance 0.02 (green end) and 0.24 (red end) exist as fills.
    assert!(d.pixels().any(|p| p[0] > 230 && p[1] < 60 && p[2] == 0));
    assert!(d.pixels().any(|p| p[0] < 60 && p[1] > 230 && p[2] == 0));
    let c = plot_coverage(&bank).unwrap();
    assert_eq!(c.dimensions(), COVERAGE_SIZE);
    let bar = c.pixels().filter(|p| p.0 == [70, 110, 180]).count();
    assert!(bar > 1000, "coverage bars ({bar} px)");
    let l = plot_learning_curve(
        &[(10.0, 0.08), (30.0, 0.05), (60.0, 0.03), (f64::NAN, 1.0)],
        Some(0.07),
        "resistance error",
    )
    .unwrap();
    assert_eq!(l.dimensions(), LEARNING_CURVE_SIZE);
    let e = plot_error_by_clusters(&[(10, 0.05, 0.6), (20, 0.04, 0.5), (40, 0.035, 0.45)]).unwrap();
    assert_eq!(e.dimensions(), ERROR_BY_CLUSTERS_SIZE);
    for img in [&d, &c, &l, &e] {
        let (n, k) = ink(img);
        assert!(n > 3000 && k > 10, "non-blank plot: {n} px, {k} colours");
    }
    // Empty inputs still make a (mostly blank) chart, not an error.
    let empty = ExemplarBank::build(
        &{
            let mut t = training();
            t.labels.iter_mut().for_each(|l| *l = ChipLabels::default());
            t
        },
        &BankParams::new(3),
        BankMeta::default(),
    )
    .unwrap();
    assert_eq!(
        plot_vti_distribution(&empty).unwrap().dimensions(),
        VTI_DISTRIBUTION_SIZE
    );
    assert_eq!(
        plot_learning_curve(&[], None, "nothing")
            .unwrap()
            .dimensions(),
        LEARNING_CURVE_SIZE
    );
    assert_eq!(
        plot_error_by_clusters(&[]).unwrap().dimensions(),
        ERROR_BY_CLUSTERS_SIZE
    );
}

#[test]
fn text_is_drawn_at_a_readable_size() {
    let mut img = RgbImage::new(80, 30);
    draw_text(
        &mut img,
        5,
        5,
        13.0,
        "0.25 1/s",
        Rgb([255, 255, 255]),
        Align::Left,
    );
    let lit: Vec<(u32, u32)> = img
        .enumerate_pixels()
        .filter(|(_, _, p)| p[0] > 128)
        .map(|(x, y, _)| (x, y))
        .collect();
    let (x0, x1) = (
        lit.iter().map(|p| p.0).min().unwrap(),
        lit.iter().map(|p| p.0).max().unwrap(),
    );
    let (y0, y1) = (
        lit.iter().map(|p| p.1).min().unwrap(),
        lit.iter().map(|p| p.1).max().unwrap(),
    );
    // Eight glyphs of a 13 px font: about 45 px wide, digits about 9-10 px high.
    assert!((35..=65).contains(&(x1 - x0)), "width {}", x1 - x0);
    assert!((7..=14).contains(&(y1 - y0)), "height {}", y1 - y0);
    assert!(
        (4..=9).contains(&x0) && (3..=10).contains(&y0),
        "at ({x0},{y0})"
    );
}
