//! Benchmarks for `geometry`: building the wheel-track index for a 10-minute drive (50 Hz
//! odometry, four wheels) and associating 500 chip footprints per frame over 9,000 frames.
//! Before the criterion groups, one full association pass is timed and printed.

use std::hint::black_box;
use std::time::{Duration, Instant};

use criterion::{criterion_group, Criterion, Throughput};
use terramem::geometry::{
    base_from_camera_fallback, chip_footprint, contact_patches, CameraModel, Contact, Footprint,
    Pose2, WheelGeometry, WheelTrackIndex, DEFAULT_CELL_SIZE_M,
};

/// The range the footprints are cut at (m).
const DEFAULT_MAX_RANGE_M: f64 = 12.0;

const ODOM_DT_NS: i64 = 20_000_000; // 50 Hz
const N_POSES: usize = 30_000; // 10 minutes
const FRAME_DT_NS: i64 = 66_666_667; // 15 Hz
const N_FRAMES: usize = 9_000;
const CHIPS_PER_FRAME: usize = 500;

/// A deterministic wandering drive at ~1.2 m/s: yaw rate a sum of slow sines.
fn drive() -> Vec<(i64, Pose2)> {
    let mut pose = Pose2::identity();
    let mut out = Vec::with_capacity(N_POSES);
    for k in 0..N_POSES {
        let t_s = k as f64 * 0.02;
        out.push((k as i64 * ODOM_DT_NS, pose));
        let yaw_rate = 0.3 * (0.05 * t_s).sin() + 0.2 * (0.13 * t_s + 1.0).sin();
        let speed = 1.2 + 0.4 * (0.02 * t_s).sin();
        pose = pose.compose(&Pose2::new(speed * 0.02, 0.0, yaw_rate * 0.02));
    }
    out
}

fn camera() -> CameraModel {
    let k = [500.0, 0.0, 319.5, 0.0, 500.0, 239.5, 0.0, 0.0, 1.0];
    CameraModel::from_intrinsics(640, 480, k, base_from_camera_fallback(0.8, 20.0, 0.25))
        .expect("camera")
}

fn wheels() -> WheelGeometry {
    WheelGeometry::new(0.45, 0.50, 0.12).expect("wheels")
}

fn build_index(poses: &[(i64, Pose2)], wheels: &WheelGeometry) -> WheelTrackIndex {
    let mut idx = WheelTrackIndex::new(DEFAULT_CELL_SIZE_M)
        .and_then(|i| i.with_contact_length_m(wheels.contact_length_m))
        .expect("index");
    for pair in poses.windows(2) {
        let (t0, p0) = pair[0];
        let (t1, p1) = pair[1];
        let a = contact_patches(wheels, &p0);
        let b = contact_patches(wheels, &p1);
        for ((side, pa), (_, pb)) in a.into_iter().zip(b) {
            idx.insert_span(t0, t1, side, pa, pb).expect("insert");
        }
    }
    idx
}

/// Chips of 20×20 px on a 20 px grid over the ground ROI, nearest rows first, up to 500.
fn chip_grid(cam: &CameraModel) -> Vec<(u32, u32, u32, u32)> {
    let (first, last) = cam.ground_roi_rows(DEFAULT_MAX_RANGE_M).expect("roi");
    let mut chips = Vec::new();
    let mut y = last.saturating_sub(20);
    while y >= first && chips.len() < CHIPS_PER_FRAME {
        for x in (0..cam.width() - 19).step_by(20) {
            if chips.len() < CHIPS_PER_FRAME {
                chips.push((x, y, 20, 20));
            }
        }
        if y < 20 {
            break;
        }
        y -= 20;
    }
    chips
}

/// Pose at a frame time by linear interpolation of the 50 Hz drive.
fn pose_at(poses: &[(i64, Pose2)], t_ns: i64) -> Pose2 {
    let i = ((t_ns / ODOM_DT_NS) as usize).min(poses.len() - 2);
    let s = (t_ns - poses[i].0) as f64 / ODOM_DT_NS as f64;
    Pose2::interpolate(&poses[i].1, &poses[i + 1].1, s.clamp(0.0, 1.0))
}

fn frame_footprints(
    cam: &CameraModel,
    pose: &Pose2,
    chips: &[(u32, u32, u32, u32)],
    out: &mut Vec<Footprint>,
) {
    out.clear();
    out.extend(
        chips
            .iter()
            .filter_map(|&(x, y, w, h)| chip_footprint(cam, pose, x, y, w, h, DEFAULT_MAX_RANGE_M)),
    );
}

/// The whole association, once: build the index, then every frame's footprints and queries.
fn full_pass() {
    let (poses, cam, wheels) = (drive(), camera(), wheels());
    let chips = chip_grid(&cam);
    let t0 = Instant::now();
    let idx = build_index(&poses, &wheels);
    let t_insert = t0.elapsed();
    let (mut fps, mut contacts) = (Vec::new(), Vec::<Contact>::new());
    let (mut n_fp, mut n_contacts, mut n_labelled) = (0usize, 0usize, 0usize);
    let (mut t_fp, mut t_query) = (Duration::ZERO, Duration::ZERO);
    for f in 0..N_FRAMES {
        let pose = pose_at(&poses, f as i64 * FRAME_DT_NS);
        let t = Instant::now();
        frame_footprints(&cam, &pose, &chips, &mut fps);
        t_fp += t.elapsed();
        let t = Instant::now();
        for fp in &fps {
            idx.query_into(fp, &mut contacts);
            n_contacts += contacts.len();
            n_labelled += usize::from(!contacts.is_empty());
        }
        t_query += t.elapsed();
        n_fp += fps.len();
    }
    let total = t0.elapsed();
    eprintln!(
        "full 10-minute drive association: {:.3} s total (insert {} segments {:.3} s, {} footprints {:.3} s, \
         queries {:.3} s = {:.2} µs/footprint); {} footprints with contacts, {:.1} contacts per labelled footprint, {} cells",
        total.as_secs_f64(),
        idx.len(),
        t_insert.as_secs_f64(),
        n_fp,
        t_fp.as_secs_f64(),
        t_query.as_secs_f64(),
        t_query.as_secs_f64() * 1e6 / n_fp as f64,
        n_labelled,
        n_contacts as f64 / n_labelled.max(1) as f64,
        idx.cell_count(),
    );
}

fn benches(c: &mut Criterion) {
    let (poses, cam, wheels) = (drive(), camera(), wheels());
    let chips = chip_grid(&cam);

    let mut g = c.benchmark_group("geometry");
    g.sample_size(10)
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_secs(2));

    g.throughput(Throughput::Elements(4 * (N_POSES as u64 - 1)));
    g.bench_function("index_insert_10min_drive", |b| {
        b.iter(|| black_box(build_index(&poses, &wheels)))
    });

    g.throughput(Throughput::Elements(chips.len() as u64));
    let mut fps = Vec::new();
    let mut f = 0usize;
    g.bench_function("chip_footprints_per_frame", |b| {
        b.iter(|| {
            f = (f + 97) % N_FRAMES;
            frame_footprints(
                &cam,
                &pose_at(&poses, f as i64 * FRAME_DT_NS),
                &chips,
                &mut fps,
            );
            black_box(fps.len())
        })
    });

    // 90 frames spread over the drive, queried in turn.
    let idx = build_index(&poses, &wheels);
    let frames: Vec<Vec<Footprint>> = (0..N_FRAMES)
        .step_by(100)
        .map(|f| {
            let mut v = Vec::new();
            frame_footprints(
                &cam,
                &pose_at(&poses, f as i64 * FRAME_DT_NS),
                &chips,
                &mut v,
            );
            v
        })
        .collect();
    let per_frame = frames.iter().map(Vec::len).sum::<usize>() / frames.len();
    g.throughput(Throughput::Elements(per_frame as u64));
    let mut contacts = Vec::new();
    let mut k = 0usize;
    g.bench_function("index_query_per_frame", |b| {
        b.iter(|| {
            k = (k + 1) % frames.len();
            let mut n = 0;
            for fp in &frames[k] {
                idx.query_into(fp, &mut contacts);
                n += contacts.len();
            }
            black_box(n)
        })
    });
    g.finish();
}

criterion_group!(geometry_benches, benches);

fn main() {
    full_pass();
    geometry_benches();
    Criterion::default().configure_from_args().final_summary();
}
