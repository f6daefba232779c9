//! Reading speed: a 20 s 640×480 simulated drive (made once, outside the timing) read and
//! decoded message by message through `Drive` (images left compressed), in MB/s of file.

use criterion::{criterion_group, Criterion, Throughput};
use std::hint::black_box;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};
use terramem::log::{Drive, DriveOptions};
use terramem::sim::drive::{simulate, SimParams};

fn read_all(path: &str) -> u64 {
    let mut drive = Drive::open(path, &DriveOptions::default()).expect("open");
    let mut n = 0u64;
    while let Some(e) = drive.next_event().expect("read") {
        black_box(&e);
        n += 1;
    }
    n
}

fn bench(c: &mut Criterion) {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("bench.mcap");
    let params = SimParams {
        seconds: 20.0,
        ..Default::default()
    };
    let started = Instant::now();
    simulate(&params, &out, &AtomicBool::new(false), &mut |_| {}).expect("simulate");
    let len = std::fs::metadata(&out).expect("stat").len();
    let path = out.to_str().expect("utf-8 path").to_string();
    let t = Instant::now();
    let n = read_all(&path);
    let s = t.elapsed().as_secs_f64();
    eprintln!(
        "drive: {:.1} MB, {n} events, simulated in {:.1} s; one read: {:.3} s = {:.0} MB/s",
        len as f64 / 1e6,
        started.elapsed().as_secs_f64() - s,
        s,
        len as f64 / 1e6 / s
    );
    let mut g = c.benchmark_group("log_read");
    g.sample_size(10)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(5))
        .throughput(Throughput::Bytes(len));
    g.bench_function("drive_20s_640x480", |b| b.iter(|| read_all(&path)));
    g.finish();
}

criterion_group!(benches, bench);

fn main() {
    benches();
    Criterion::default().configure_from_args().final_summary();
}
