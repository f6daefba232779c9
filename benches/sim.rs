//! Whole-drive simulator speed: `simulate` for 10 s of driving at 640×480 and 15 Hz (150
//! frames) with procedural and photo textures. Throughput is one element per frame; the
//! real-time factor (simulated seconds per wall second) is printed after each benchmark.

use std::hint::black_box;
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use terramem::sim::drive::{simulate, SimParams};

const SECONDS: f64 = 10.0;

fn run(params: &SimParams, out: &std::path::Path) -> f64 {
    let stop = AtomicBool::new(false);
    let t0 = Instant::now();
    let outcome = simulate(params, out, &stop, &mut |_| {}).expect("simulate");
    black_box(outcome.frames);
    t0.elapsed().as_secs_f64()
}

fn bench_sim(c: &mut Criterion) {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("bench.mcap");
    let photos = PathBuf::from("/work/shared/textures");
    let mut cases = vec![(
        "simulate_10s_640x480_procedural",
        SimParams {
            seconds: SECONDS,
            ..SimParams::default()
        },
    )];
    if photos.is_dir() {
        cases.push((
            "simulate_10s_640x480_photos",
            SimParams {
                seconds: SECONDS,
                textures: Some(photos),
                ..SimParams::default()
            },
        ));
    }
    let mut g = c.benchmark_group("sim");
    g.throughput(Throughput::Elements((SECONDS * 15.0) as u64));
    g.sample_size(10);
    g.warm_up_time(Duration::from_millis(100));
    g.measurement_time(Duration::from_secs(10));
    for (name, params) in &cases {
        let mut walls = Vec::new();
        g.bench_function(*name, |b| {
            b.iter(|| walls.push(run(params, &out)));
        });
        walls.sort_by(f64::total_cmp);
        if let Some(&median) = walls.get(walls.len() / 2) {
            eprintln!(
                "{name}: median {:.2} s wall for {SECONDS} s of driving: {:.2}× real time \
                 on {} threads",
                median,
                SECONDS / median,
                rayon::current_num_threads()
            );
        }
    }
    g.finish();
}

criterion_group!(benches, bench_sim);
criterion_main!(benches);
