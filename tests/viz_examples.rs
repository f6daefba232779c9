//! The viz pictures of a simulated scene, rendered with fontconfig pointed at nothing (so only
//! the embedded font can be used). Set `TERRAMEM_VIZ_EXAMPLES=DIR` to also write the PNGs.

use image::RgbImage;
use nalgebra::Point3;
use terramem::bank::{BankMeta, BankParams, ChipLabels, ChipSource, ExemplarBank, TrainingSet};
use terramem::features::{FeatureConfig, FeatureExtractor, Roi};
use terramem::sim::render::{camera_pose, Renderer};
use terramem::sim::texture::TextureSet;
use terramem::truth::world::{TerrainKind, World};
use terramem::viz::{self, SheetSort, VtiKind};

/// Non-background pixels in the rectangle.
fn ink(img: &RgbImage, x0: u32, y0: u32, x1: u32, y1: u32, background: [u8; 3]) -> usize {
    (x0..x1)
        .flat_map(|x| (y0..y1).map(move |y| (x, y)))
        .filter(|&(x, y)| img.get_pixel(x, y).0 != background)
        .count()
}

#[test]
fn pictures_of_a_simulated_scene_render_with_the_embedded_font_only() {
    // No system fonts reachable: an empty fontconfig file and empty font folders.
    let empty = tempfile::tempdir().unwrap();
    let conf = empty.path().join("fonts.conf");
    std::fs::write(&conf, "<?xml version=\"1.0\"?><fontconfig></fontconfig>").unwrap();
    std::env::set_var("FONTCONFIG_FILE", &conf);
    std::env::set_var("FONTCONFIG_PATH", empty.path());
    std::env::set_var("HOME", empty.path());
    std::env::set_var("XDG_DATA_HOME", empty.path());
    std::env::set_var("XDG_DATA_DIRS", empty.path());

    let (w, h) = (320u32, 240u32);
    let world = World::split(TerrainKind::Grass, TerrainKind::Gravel);
    let textures = TextureSet::procedural(7);
    let mut renderer = Renderer::new(w, h, 260.0, 260.0, 160.0, 120.0);
    let mut extractor = FeatureExtractor::new(FeatureConfig::default());
    let roi = Roi::paper_crop(w, h);

    // Training: chips of a few frames labelled with the true VTI under their centres.
    let mut rows: Vec<f32> = Vec::new();
    let mut t = TrainingSet::default();
    let mut nf = 0;
    let shot = |renderer: &mut Renderer, x_m: f64, y_m: f64, yaw: f64, seed: u64| {
        let pose = camera_pose(Point3::new(x_m, y_m, 1.0), yaw, 25f64.to_radians());
        (renderer.render(&world, &textures, &pose, 1.0, seed), pose)
    };
    for (k, (x, y, yaw)) in [(-6.0, -1.0, 0.3), (-4.0, 1.0, -0.3), (-8.0, 0.0, 0.0)]
        .into_iter()
        .enumerate()
    {
        let (frame, pose) = shot(&mut renderer, x, y, yaw, k as u64);
        let grid = extractor.extract(&frame, roi).unwrap();
        nf = grid.features().ncols();
        for (b, f) in grid.boxes().iter().zip(grid.features().rows()) {
            let c = (b.x as f64 + b.w as f64 / 2.0, b.y as f64 + b.h as f64 / 2.0);
            let Some(p) = renderer.ground_point(c.0, c.1, &pose) else {
                continue;
            };
            let v = world.vti_at(p.x, p.y);
            rows.extend(f.iter());
            t.chips.push(terramem::features::chip_image(&frame, *b));
            t.labels.push(ChipLabels {
                resistance: Some(v.resistance),
                roughness: Some(v.roughness),
                friction: Some(v.friction),
            });
            t.sources.push(ChipSource::default());
        }
    }
    let n = t.chips.len();
    t.features = ndarray::Array2::from_shape_vec((n, nf), rows).unwrap();
    // Z-score normalisation with the training columns' mean and standard deviation.
    let norm: Vec<(f32, f32)> = t
        .features
        .columns()
        .into_iter()
        .map(|c| (c.mean().unwrap_or(0.0), c.std(0.0).max(1e-6)))
        .collect();
    let normalise = |x: &mut ndarray::Array2<f32>| {
        for (mut col, &(m, s)) in x.columns_mut().into_iter().zip(&norm) {
            col.mapv_inplace(|v| (v - m) / s);
        }
    };
    normalise(&mut t.features);
    let params = BankParams::new(16).with_unknown_percentile(90.0);
    let bank = ExemplarBank::build(&t, &params, BankMeta::default()).unwrap();

    // A test frame, predicted.
    let (frame, pose) = shot(&mut renderer, -5.0, 0.5, 0.1, 99);
    let grid = extractor.extract(&frame, roi).unwrap();
    let chips = grid.boxes().to_vec();
    let mut feats = grid.features().clone();
    normalise(&mut feats);
    let mut preds = Vec::new();
    bank.predict_batch(feats.view(), &mut preds);
    let rec = viz::reconstruction(w, h, &chips, &preds, &bank, Some(&frame)).unwrap();
    let truth_of = |kind: VtiKind| -> Vec<(Option<f64>, bool)> {
        chips
            .iter()
            .map(|b| {
                let c = (b.x as f64 + b.w as f64 / 2.0, b.y as f64 + b.h as f64 / 2.0);
                let v = renderer.ground_point(c.0, c.1, &pose).map(|p| {
                    let v = world.vti_at(p.x, p.y);
                    match kind {
                        VtiKind::Resistance => v.resistance,
                        VtiKind::Roughness => v.roughness,
                        VtiKind::Friction => v.friction,
                    }
                });
                (v, true)
            })
            .collect()
    };
    let mut predicted = Vec::new();
    let mut truth = Vec::new();
    for kind in VtiKind::ALL {
        let vals = viz::predicted_values(kind, &preds);
        predicted.push((kind, viz::vti_map(kind, &frame, &chips, &vals).unwrap()));
        truth.push((
            kind,
            viz::vti_map(kind, &frame, &chips, &truth_of(kind)).unwrap(),
        ));
    }
    let panel = viz::panel(&frame, &rec, &predicted, None, Some(&truth));
    let map_w = w + viz::COLOUR_BAR_WIDTH;
    assert_eq!(
        panel.dimensions(),
        (
            2 * w + 3 * map_w + 6 * viz::GAP,
            viz::GAP + 2 * (viz::TITLE_HEIGHT + h + viz::GAP)
        )
    );
    // Titles and tick labels were drawn with the embedded font.
    let bg = viz::BACKGROUND.0;
    let gap = viz::GAP;
    assert!(ink(&panel, gap, gap, gap + 200, gap + viz::TITLE_HEIGHT, bg) > 50);
    let m = &predicted[0].1;
    assert!(ink(m, w + 35, 0, map_w, h, [0, 0, 0]) > 60);

    let sheet = viz::bank_sheet(&bank, SheetSort::Coverage);
    let dist = viz::plot_vti_distribution(&bank).unwrap();
    let cov = viz::plot_coverage(&bank).unwrap();
    let lc = viz::plot_learning_curve(
        &[
            (5.0, 0.09),
            (10.0, 0.06),
            (20.0, 0.045),
            (40.0, 0.03),
            (80.0, 0.028),
        ],
        Some(0.07),
        "resistance error (median abs.)",
    )
    .unwrap();
    let ebc = viz::plot_error_by_clusters(&[
        (5, 0.06, 0.8),
        (10, 0.045, 0.6),
        (20, 0.035, 0.45),
        (40, 0.033, 0.42),
        (80, 0.036, 0.44),
    ])
    .unwrap();
    // Every plot's caption (top 30 rows, middle half) has text in it.
    for p in [&dist, &cov, &lc, &ebc] {
        let (pw, _) = p.dimensions();
        assert!(ink(p, pw / 4, 0, 3 * pw / 4, 30, [255, 255, 255]) > 80);
    }
    if let Some(dir) = std::env::var_os("TERRAMEM_VIZ_EXAMPLES") {
        let dir = std::path::PathBuf::from(dir);
        std::fs::create_dir_all(&dir).unwrap();
        for (name, img) in [
            ("panel", &panel),
            ("sheet", &sheet),
            ("vti_distribution", &dist),
            ("coverage", &cov),
            ("learning_curve", &lc),
            ("error_by_clusters", &ebc),
            ("resistance_map", &predicted[0].1),
        ] {
            viz::save_png(&dir.join(format!("{name}.png")), img).unwrap();
        }
    }
}
