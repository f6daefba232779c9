//! Feature extraction benchmarks: the default five features on one frame (1 and 2 threads),
//! cost against window size, and cost against frame size.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use image::RgbImage;
use rand::{Rng, SeedableRng};
use std::time::Duration;
use terramem::features::{FeatureExtractor, FeatureParams, Roi};

/// A textured frame: smooth shading, a few strong edges and noise.
fn frame(w: u32, h: u32) -> RgbImage {
    let mut rng = rand_xoshiro::Xoshiro256Plus::seed_from_u64(42);
    RgbImage::from_fn(w, h, |x, y| {
        let base = 90.0
            + 50.0 * ((x as f32 * 0.05).sin() * (y as f32 * 0.07).cos())
            + if (x / 97 + y / 61) % 2 == 0 {
                40.0
            } else {
                0.0
            };
        let v = (base + rng.gen_range(-30.0..30.0f32)).clamp(0.0, 255.0) as u8;
        image::Rgb([v, v.saturating_sub(20), v / 2])
    })
}

fn pool(n: usize) -> rayon::ThreadPool {
    rayon::ThreadPoolBuilder::new()
        .num_threads(n)
        .build()
        .unwrap()
}

fn bench(c: &mut Criterion) {
    let f = frame(640, 480);
    let mut g = c.benchmark_group("default5_640x480");
    g.measurement_time(Duration::from_secs(2))
        .sample_size(20)
        .warm_up_time(Duration::from_millis(500));
    g.throughput(Throughput::Elements(640 * 480));
    for threads in [1usize, 2] {
        let p = pool(threads);
        for (name, roi) in [
            ("full_frame_520_chips", Roi::full(640, 480)),
            ("paper_crop_208_chips", Roi::paper_crop(640, 480)),
        ] {
            let mut fx = FeatureExtractor::new(FeatureParams::new().check().unwrap());
            g.bench_function(BenchmarkId::new(name, format!("{threads}_threads")), |b| {
                p.install(|| b.iter(|| fx.extract(&f, roi).map(|g| g.len()).unwrap()))
            });
        }
    }
    g.finish();

    let p1 = pool(1);
    let mut g = c.benchmark_group("window_size_640x480_1thread");
    g.measurement_time(Duration::from_secs(2))
        .sample_size(20)
        .warm_up_time(Duration::from_millis(500));
    g.throughput(Throughput::Elements(640 * 480));
    for win in [5u32, 11, 17, 33] {
        for kind in ["std", "ent"] {
            let name = format!("{kind}{win}_mean");
            let mut fx = FeatureExtractor::new(
                FeatureParams::new()
                    .feature_names(&[name.as_str()])
                    .check()
                    .unwrap(),
            );
            g.bench_function(BenchmarkId::new(kind, win), |b| {
                p1.install(|| {
                    b.iter(|| {
                        fx.extract(&f, Roi::full(640, 480))
                            .map(|g| g.len())
                            .unwrap()
                    })
                })
            });
        }
    }
    g.finish();

    let mut g = c.benchmark_group("frame_size_default5_1thread");
    g.measurement_time(Duration::from_secs(2))
        .sample_size(20)
        .warm_up_time(Duration::from_millis(500));
    for (w, h) in [(320u32, 240u32), (640, 480), (1280, 720)] {
        let f = frame(w, h);
        g.throughput(Throughput::Elements((w * h) as u64));
        let mut fx = FeatureExtractor::new(FeatureParams::new().check().unwrap());
        g.bench_function(BenchmarkId::from_parameter(format!("{w}x{h}")), |b| {
            p1.install(|| b.iter(|| fx.extract(&f, Roi::full(w, h)).map(|g| g.len()).unwrap()))
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
