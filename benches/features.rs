//! Feature extraction benchmarks: the default features and the paper's five (`paper`) on one
//! 640x480 frame (realistic below-horizon ROI rows 108..480 with 26x15 = 390 chips, and the
//! paper crop, 1 and 2 threads), cost against window size (std and entropy, 5/11/17/33, 1
//! thread), and cost against frame size (320x240, 640x480, 1280x720, 1 thread, rows below
//! 22.5% of the height).
//!
//! Throughput is in pixels of the frame. Run with `cargo bench --bench features`; set
//! `TERRAMEM_BENCH_QUICK=1` for shorter measurement. The thread-CPU table printed first is the
//! mean of `TERRAMEM_BENCH_N` runs (default 30), or with `TERRAMEM_BENCH_STAT=min` the least
//! wall time of single runs on one thread, which interference on a shared machine cannot lower.
//! `TERRAMEM_BENCH_PROFILE=L_mean,std5_mean,...` times only those features (over the ground
//! band, or the whole frame with `TERRAMEM_BENCH_ROI=full`, on `TERRAMEM_BENCH_THREADS`
//! workers), for a profiler or an interleaved comparison of two builds.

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

/// An extractor of the one feature `name` (such as `std11_mean`).
fn single_feature(name: &str) -> FeatureExtractor {
    FeatureExtractor::new(FeatureParams::new().feature_names(&[name]).check().unwrap())
}

/// The ground band of a `w x h` frame: rows from 22.5% of the height (108 of 480) down.
fn ground_roi(w: u32, h: u32) -> Roi {
    Roi {
        x0: 0,
        y0: h * 9 / 40,
        x1: w,
        y1: h,
    }
}

fn configure(g: &mut criterion::BenchmarkGroup<'_, criterion::measurement::WallTime>) {
    let quick = std::env::var("TERRAMEM_BENCH_QUICK").is_ok();
    g.measurement_time(Duration::from_millis(if quick { 700 } else { 2000 }))
        .sample_size(if quick { 10 } else { 20 })
        .warm_up_time(Duration::from_millis(if quick { 200 } else { 500 }));
}

/// On-CPU time of the calling thread in ns (`/proc/thread-self/schedstat`, Linux), so the
/// figures below do not count time the thread waited while other processes ran.
fn thread_cpu_ns() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    s.split_whitespace().next()?.parse().ok()
}

/// Mean thread CPU ms of `run` over `n` calls (inside `pool`, whose worker does the work when
/// it has one thread). The clock ticks coarsely on some kernels, so the calls are timed
/// together.
fn cpu_ms(pool: &rayon::ThreadPool, n: usize, mut run: impl FnMut() + Send) -> f64 {
    pool.install(|| {
        run();
        let Some(t0) = thread_cpu_ns() else {
            return f64::NAN;
        };
        if std::env::var("TERRAMEM_BENCH_STAT").is_ok_and(|s| s == "min") {
            // the least wall time of n single runs (the thread CPU clock is too coarse for
            // one run here): interference on a shared machine only adds time
            let mut best = f64::INFINITY;
            for _ in 0..n {
                let t = std::time::Instant::now();
                run();
                best = best.min(t.elapsed().as_secs_f64() * 1e3);
            }
            return best;
        }
        for _ in 0..n {
            run();
        }
        thread_cpu_ns().map_or(f64::NAN, |t1| (t1 - t0) as f64 * 1e-6 / n as f64)
    })
}

/// Thread-CPU-time table (1 thread), printed before the criterion groups.
fn cpu_table() {
    let p1 = pool(1);
    let n: usize = std::env::var("TERRAMEM_BENCH_N")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(30);
    let f = frame(640, 480);
    if let Ok(names) = std::env::var("TERRAMEM_BENCH_PROFILE") {
        // for a profiler or an A/B run: only `names` (comma-separated features) over the
        // ground band, or the whole frame with `TERRAMEM_BENCH_ROI=full`, of a 640x480 frame
        // or of `TERRAMEM_BENCH_SIZE` (such as 1280x720)
        let names: Vec<&str> = names.split(',').collect();
        let (w, h) = std::env::var("TERRAMEM_BENCH_SIZE")
            .ok()
            .and_then(|s| {
                let (w, h) = s.split_once('x')?;
                Some((w.parse().ok()?, h.parse().ok()?))
            })
            .unwrap_or((640, 480));
        let f = frame(w, h);
        let mut fx =
            FeatureExtractor::new(FeatureParams::new().feature_names(&names).check().unwrap());
        let full = std::env::var("TERRAMEM_BENCH_ROI").is_ok_and(|r| r == "full");
        let (roi, region) = if full {
            (Roi::full(w, h), "the whole frame")
        } else {
            (ground_roi(w, h), "the ground band")
        };
        // `TERRAMEM_BENCH_THREADS` workers (1 unless set): with more, give
        // `TERRAMEM_BENCH_STAT=min`, since the thread CPU time would count one worker only
        let threads = std::env::var("TERRAMEM_BENCH_THREADS")
            .ok()
            .and_then(|t| t.parse().ok())
            .unwrap_or(1);
        let ms = cpu_ms(&pool(threads), n, || {
            fx.extract(&f, roi).unwrap();
        });
        println!("  {names:?} over {region} of {w}x{h}, {threads} thread(s): {ms:.2} ms");
        return;
    }
    println!("thread CPU ms per frame, 1 thread, mean of {n}:");
    for (set, names) in [
        ("default", terramem::features::DEFAULT_FEATURES.to_vec()),
        ("paper", terramem::features::PAPER_FEATURES.to_vec()),
    ] {
        for (name, roi) in [
            (
                "640x480 ground rows 108..480 (390 chips)",
                ground_roi(640, 480),
            ),
            ("640x480 paper crop (208 chips)", Roi::paper_crop(640, 480)),
            ("640x480 full frame (520 chips)", Roi::full(640, 480)),
        ] {
            let config = FeatureParams::new().feature_names(&names).check().unwrap();
            let mut fx = FeatureExtractor::new(config);
            let ms = cpu_ms(&p1, n, || {
                fx.extract(&f, roi).unwrap();
            });
            println!("  {set} {name}: {ms:.2} ms");
        }
    }
    for kind in ["std", "ent"] {
        print!("  {kind}N_mean alone, ground ROI:");
        for win in [5u32, 11, 17, 33] {
            let mut fx = single_feature(&format!("{kind}{win}_mean"));
            let ms = cpu_ms(&p1, n, || {
                fx.extract(&f, ground_roi(640, 480)).unwrap();
            });
            print!(" {win}: {ms:.2} ms");
        }
        println!();
    }
    // the entropy filter alone over the ground band, both paths (the vector path is taken for
    // windows of at most 127 pixels on CPUs with AVX-512 VBMI)
    {
        use terramem::features::filters::{
            local_entropy, local_entropy_portable, EntropyScratch, QuantPlane, Rect,
        };
        let (w, h) = (640usize, 372usize);
        let q: Vec<u8> = (0..w * h)
            .map(|i| ((i % w) as f64 * 0.05).sin().mul_add(12.0, 16.0) as u8 % 32)
            .collect();
        let plane = QuantPlane {
            q: &q,
            w,
            h,
            levels: 32,
        };
        let rect = Rect::full(w, h);
        let mut out = vec![0.0; rect.area()];
        for (name, portable) in [("dispatch", false), ("portable", true)] {
            print!("  entropy filter alone, 640x372, {name}:");
            for win in [5usize, 11, 17, 33] {
                let mut sc = EntropyScratch::new();
                let ms = cpu_ms(&p1, n, || {
                    if portable {
                        local_entropy_portable(plane, win / 2, rect, &mut sc, &mut out);
                    } else {
                        local_entropy(plane, win / 2, rect, &mut sc, &mut out);
                    }
                });
                print!(" {win}: {ms:.2} ms");
            }
            println!();
        }
    }
    print!("  default by frame size, ground ROI:");
    for (w, h) in [(320u32, 240u32), (640, 480), (1280, 720)] {
        let f = frame(w, h);
        let mut fx = FeatureExtractor::new(FeatureParams::new().check().unwrap());
        let ms = cpu_ms(&p1, n, || {
            fx.extract(&f, ground_roi(w, h)).unwrap();
        });
        print!(
            " {w}x{h}: {ms:.2} ms ({:.1} ns/px)",
            ms * 1e6 / (w * h) as f64
        );
    }
    println!();
}

fn bench(c: &mut Criterion) {
    cpu_table();
    if std::env::var("TERRAMEM_BENCH_CPU_ONLY").is_ok() {
        return;
    }
    let f = frame(640, 480);
    for (group, names) in [
        (
            "default_640x480",
            terramem::features::DEFAULT_FEATURES.to_vec(),
        ),
        ("paper_640x480", terramem::features::PAPER_FEATURES.to_vec()),
    ] {
        let mut g = c.benchmark_group(group);
        configure(&mut g);
        g.throughput(Throughput::Elements(640 * 480));
        for threads in [1usize, 2] {
            let p = pool(threads);
            for (name, roi) in [
                ("ground_rows108_390chips", ground_roi(640, 480)),
                ("paper_crop_208chips", Roi::paper_crop(640, 480)),
            ] {
                let config = FeatureParams::new().feature_names(&names).check().unwrap();
                let mut fx = FeatureExtractor::new(config);
                g.bench_function(BenchmarkId::new(name, format!("{threads}_threads")), |b| {
                    p.install(|| b.iter(|| fx.extract(&f, roi).map(|g| g.len()).unwrap()))
                });
            }
        }
        g.finish();
    }

    let p1 = pool(1);
    let mut g = c.benchmark_group("window_size_640x480_ground_1thread");
    configure(&mut g);
    g.throughput(Throughput::Elements(640 * 480));
    for win in [5u32, 11, 17, 33] {
        for kind in ["std", "ent"] {
            let mut fx = single_feature(&format!("{kind}{win}_mean"));
            g.bench_function(BenchmarkId::new(kind, win), |b| {
                p1.install(|| {
                    b.iter(|| {
                        fx.extract(&f, ground_roi(640, 480))
                            .map(|g| g.len())
                            .unwrap()
                    })
                })
            });
        }
    }
    g.finish();

    let mut g = c.benchmark_group("frame_size_default_ground_1thread");
    configure(&mut g);
    for (w, h) in [(320u32, 240u32), (640, 480), (1280, 720)] {
        let f = frame(w, h);
        g.throughput(Throughput::Elements((w * h) as u64));
        let mut fx = FeatureExtractor::new(FeatureParams::new().check().unwrap());
        g.bench_function(BenchmarkId::from_parameter(format!("{w}x{h}")), |b| {
            p1.install(|| b.iter(|| fx.extract(&f, ground_roi(w, h)).map(|g| g.len()).unwrap()))
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
