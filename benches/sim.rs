//! Simulation speed: 10 s of 640×480 at 15 Hz, as frames per second and as simulated
//! seconds per wall second.

use criterion::{criterion_group, Criterion, Throughput};
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};
use terramem::sim::drive::{simulate, SimParams};

fn bench(c: &mut Criterion) {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("sim.mcap");
    let params = SimParams {
        seconds: 10.0,
        width: 640,
        height: 480,
        fps: 15.0,
        ..Default::default()
    };
    let run = || simulate(&params, &out, &AtomicBool::new(false), &mut |_| {}).expect("simulate");
    let t = Instant::now();
    let outcome = run();
    let wall = t.elapsed().as_secs_f64();
    eprintln!(
        "one run: {} frames, {} messages, {:.1} s simulated in {:.2} s wall = {:.1}x real time ({} threads)",
        outcome.frames,
        outcome.messages,
        outcome.seconds,
        wall,
        outcome.seconds / wall,
        rayon::current_num_threads()
    );
    let mut g = c.benchmark_group("sim");
    g.sample_size(10)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(20))
        .throughput(Throughput::Elements(outcome.frames));
    g.bench_function("10s_640x480_15hz", |b| b.iter(run));
    g.finish();
}

criterion_group!(benches, bench);

fn main() {
    benches();
    Criterion::default().configure_from_args().final_summary();
}
