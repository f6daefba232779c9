//! Reading speed: a 20 s 640×480 simulated drive (made once, outside the timing) read and
//! decoded message by message through `Drive` (images left compressed), in MB/s of file: as
//! MCAP, and as rosbag2 sqlite3 storage (the same messages in a `.db3`).

#[path = "../tests/db3_common/mod.rs"]
mod db3_common;

use criterion::{criterion_group, Criterion, Throughput};
use std::hint::black_box;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};
use terramem::log::{Drive, DriveOptions};
use terramem::sim::drive::{simulate, SimParams};

fn read_all(path: &str, robot: Option<&std::path::Path>) -> u64 {
    let options = DriveOptions {
        robot: robot.map(|p| p.to_path_buf()),
        ..Default::default()
    };
    let mut drive = Drive::open(path, &options).expect("open");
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
    let n = read_all(&path, None);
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
    g.bench_function("drive_20s_640x480", |b| b.iter(|| read_all(&path, None)));
    g.finish();

    // the same messages in sqlite3 storage
    let db3 = dir.path().join("bench.db3");
    let mut reader = terramem::log::reader::MergedReader::new(
        terramem::log::open_sources(&path, Default::default()).expect("open"),
    );
    let mut msgs = Vec::new();
    while let Some(m) = reader.next_message().expect("message") {
        msgs.push(m);
    }
    db3_common::write_db3(&db3, &msgs, false);
    let robot = dir.path().join("robot.toml");
    std::fs::write(&robot, terramem::robot::Robot::builtin().to_toml()).expect("robot file");
    let db3_len = std::fs::metadata(&db3).expect("stat").len();
    let db3_path = db3.to_str().expect("utf-8 path").to_string();
    let mut g = c.benchmark_group("log_read");
    g.sample_size(10)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(5))
        .throughput(Throughput::Bytes(db3_len));
    g.bench_function("drive_20s_640x480_sqlite3", |b| {
        b.iter(|| read_all(&db3_path, Some(&robot)))
    });
    g.finish();
}

criterion_group!(benches, bench);

fn main() {
    benches();
    Criterion::default().configure_from_args().final_summary();
}
