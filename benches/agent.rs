//! Benchmark of the agent's per-frame prediction (the shared `FramePredictor` path): one
//! decoded 640×480 frame → chips → features → normalisation → VTI from a bank of 200
//! exemplars, on one thread; and the same with the frame's chips fused into the terrain map
//! (their footprints through the simulator's camera, the map's window moved with the
//! vehicle). Target: ≤ 5 ms median over the ground band the default range gives
//! (`ground_6m`). Before criterion's figures it prints the median and least wall time of
//! `TERRAMEM_BENCH_N` (default 100) single frames per region; `TERRAMEM_BENCH_TABLE_ONLY=1`
//! stops there.

use criterion::{criterion_group, criterion_main, Criterion};
use image::{Rgb, RgbImage};
use ndarray::Array2;
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256Plus;
use std::hint::black_box;
use std::time::Duration;
use terramem::bank::{BankMeta, BankParams, ChipLabels, ChipSource, ExemplarBank, TrainingSet};
use terramem::features::{Normalization, Roi};
use terramem::pipeline::replay::ReplayParams;
use terramem::predict::{FramePredictor, Learner};

/// A bank of 200 exemplars from random (already normalised) features.
fn bank() -> ExemplarBank {
    let config = ReplayParams::default().features;
    let nf = config.n_features();
    let n = 2000;
    let mut rng = Xoshiro256Plus::seed_from_u64(7);
    let features = Array2::from_shape_fn((n, nf), |_| rng.gen_range(-2.0f32..2.0));
    let training = TrainingSet {
        features,
        chips: vec![RgbImage::new(1, 1); n],
        labels: (0..n)
            .map(|_| ChipLabels {
                resistance: Some(rng.gen_range(0.01..0.3)),
                roughness: Some(rng.gen_range(0.2..2.5)),
                friction: Some(rng.gen_range(0.1..0.9)),
            })
            .collect(),
        sources: vec![ChipSource::default(); n],
        truth: Vec::new(),
        weights: Vec::new(),
        friction_min: Vec::new(),
    };
    // Identity normalisation over the raw features would leave them unscaled; take the
    // frame's own statistics instead so chips land among the exemplars.
    let frame = frame();
    let mut fx = terramem::features::FeatureExtractor::new(config.clone());
    let grid = fx.extract(&frame, Roi::full(640, 480)).expect("features");
    let norm = Normalization::fit(grid.features().view());
    let meta = BankMeta {
        feature_config: config.clone(),
        normalization: norm,
        provenance: Vec::new(),
    };
    // Centres that snap to the same chip merge, so ask for a few more until at least 200
    // exemplars remain.
    for k in 200..300 {
        let params = BankParams::new(k).with_max_iterations(20);
        let b = ExemplarBank::build(&training, &params, meta.clone()).expect("bank");
        if b.exemplars().len() >= 200 {
            return b;
        }
    }
    panic!("no bank of 200 exemplars");
}

/// A deterministic textured 640×480 frame: smooth colour fields plus noise.
fn frame() -> RgbImage {
    let mut rng = Xoshiro256Plus::seed_from_u64(3);
    RgbImage::from_fn(640, 480, |x, y| {
        let (fx, fy) = (x as f32 / 640.0, y as f32 / 480.0);
        let n: f32 = rng.gen_range(-30.0..30.0);
        let r = 90.0 + 60.0 * (fx * 7.0).sin() + n;
        let g = 110.0 + 50.0 * (fy * 5.0).cos() + n;
        let b = 70.0 + 40.0 * ((fx + fy) * 9.0).sin() + n;
        Rgb([
            r.clamp(0.0, 255.0) as u8,
            g.clamp(0.0, 255.0) as u8,
            b.clamp(0.0, 255.0) as u8,
        ])
    })
}

fn predict(c: &mut Criterion) {
    let bank = bank();
    eprintln!("bank: {} exemplars", bank.exemplars().len());
    let img = frame();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("pool");
    let mut p = FramePredictor::new(&bank, Learner::Fcm).expect("predictor");
    // the simulator's camera and the rows within the default range
    let sim = terramem::sim::drive::SimParams::default();
    let (fx, fy, cx, cy) = sim.intrinsics();
    let camera = terramem::geometry::CameraModel::new(
        640,
        480,
        fx,
        fy,
        cx,
        cy,
        terramem::sim::drive::base_from_camera(&sim.robot),
    )
    .expect("camera");
    let roi_6m = terramem::labels::RoiModel {
        camera: Some(camera.clone()),
        max_range_m: terramem::labels::DEFAULT_MAX_RANGE_M,
    }
    .roi(640, 480);
    let mut g = c.benchmark_group("agent_predict_640x480_200ex");
    g.measurement_time(Duration::from_secs(4)).sample_size(20);
    // prediction and fusion of one frame, the vehicle moving 0.1 m a frame
    {
        let mut map = terramem::predict::fusion::TerrainMap::new(
            terramem::predict::fusion::MapParams::default(),
        );
        let mut x = 0.0f64;
        let mut step = |p: &mut FramePredictor| {
            let mut pred = p.predict(&bank, &img, roi_6m, 0, 0).expect("predict");
            x += 0.1;
            let pose = terramem::geometry::Pose2::new(x, 0.0, 0.0);
            map.recentre(x, 0.0);
            let fps: Vec<_> = pred
                .chips
                .iter()
                .map(|c| {
                    terramem::geometry::chip_footprint(
                        &camera,
                        &pose,
                        c.x,
                        c.y,
                        c.w,
                        c.h,
                        terramem::labels::DEFAULT_MAX_RANGE_M,
                    )
                })
                .collect();
            map.add_frame(&mut pred.chips, &fps);
            pred.chips.len()
        };
        let n = step(&mut p);
        let mut ms: Vec<f64> = (0..100)
            .map(|_| {
                pool.install(|| {
                    let t = std::time::Instant::now();
                    black_box(step(&mut p));
                    t.elapsed().as_secs_f64() * 1e3
                })
            })
            .collect();
        ms.sort_by(f64::total_cmp);
        eprintln!(
            "ground_6m with fusion: {n} chips; {} single frames: median {:.2} ms, least {:.2} ms",
            ms.len(),
            ms[ms.len() / 2],
            ms[0]
        );
    }
    for (name, roi) in [
        ("ground_6m", roi_6m),
        ("paper_crop", Roi::paper_crop(640, 480)),
        // the band below the horizon and within labelling range that the simulator's camera
        // gives (rows 108..480, 390 chips): the agent's default ROI on the simulated drives
        (
            "ground_rows108",
            Roi {
                x0: 0,
                y0: 108,
                x1: 640,
                y1: 480,
            },
        ),
        ("full_frame", Roi::full(640, 480)),
    ] {
        let n = p
            .predict(&bank, &img, roi, 0, 0)
            .expect("predict")
            .chips
            .len();
        // single-frame wall times, as the issue states the target (the median), with the
        // least beside it (what interference from other work on the machine cannot raise)
        let runs: usize = std::env::var("TERRAMEM_BENCH_N")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(100);
        let mut ms: Vec<f64> = (0..runs.max(1))
            .map(|_| {
                pool.install(|| {
                    let t = std::time::Instant::now();
                    black_box(
                        p.predict(&bank, black_box(&img), roi, 0, 0)
                            .expect("predict"),
                    );
                    t.elapsed().as_secs_f64() * 1e3
                })
            })
            .collect();
        ms.sort_by(f64::total_cmp);
        eprintln!(
            "{name}: {n} chips; {} single frames: median {:.2} ms, least {:.2} ms",
            ms.len(),
            ms[ms.len() / 2],
            ms[0]
        );
        if std::env::var("TERRAMEM_BENCH_TABLE_ONLY").is_ok() {
            continue;
        }
        g.bench_function(name, |b| {
            b.iter(|| {
                pool.install(|| {
                    black_box(
                        p.predict(&bank, black_box(&img), roi, 0, 0)
                            .expect("predict"),
                    )
                })
            })
        });
    }
    if std::env::var("TERRAMEM_BENCH_TABLE_ONLY").is_ok() {
        return;
    }
    // The bank's share alone: 208 normalised chips against the exemplars.
    let roi = Roi::paper_crop(640, 480);
    p.predict(&bank, &img, roi, 0, 0).expect("predict");
    let feats = p.features().clone();
    let mut out = Vec::new();
    g.bench_function("bank_only_paper_crop", |b| {
        b.iter(|| {
            bank.predict_batch(black_box(feats.view()), &mut out);
            black_box(out.len())
        })
    });
    g.finish();
}

criterion_group!(benches, predict);
criterion_main!(benches);
