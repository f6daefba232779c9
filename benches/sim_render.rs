//! Camera simulator speed: one 640×480 frame rendered over a generated world, and its JPEG
//! encoding. Throughput is one element per frame, so criterion reports frames/s.

use std::hint::black_box;
use std::time::Duration;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use nalgebra::Point3;
use terramem::log::camera::encode_jpeg;
use terramem::sim::render::{camera_pose, Renderer};
use terramem::sim::texture::TextureSet;
use terramem::truth::world::World;

fn bench_render(c: &mut Criterion) {
    let world = World::generate(1, &[], 150.0);
    let procedural = TextureSet::procedural(1);
    let photos = TextureSet::from_dir(std::path::Path::new("/work/shared/textures"), 2).ok();
    let mut renderer = Renderer::new(640, 480, 500.0, 500.0, 319.5, 239.5);
    let pose = camera_pose(Point3::new(3.0, 1.0, 0.8), 0.3, 20f64.to_radians());

    let mut g = c.benchmark_group("sim_render");
    g.throughput(Throughput::Elements(1));
    g.sample_size(20);
    g.warm_up_time(Duration::from_millis(500));
    g.measurement_time(Duration::from_secs(3));
    let mut seed = 0u64;
    g.bench_function("render_640x480_procedural", |b| {
        b.iter(|| {
            seed += 1;
            black_box(renderer.render(&world, &procedural, &pose, 1.0, seed))
        })
    });
    if let Some(photos) = &photos {
        g.bench_function("render_640x480_photos", |b| {
            b.iter(|| {
                seed += 1;
                black_box(renderer.render(&world, photos, &pose, 1.0, seed))
            })
        });
    }
    let img = renderer.render(&world, &procedural, &pose, 1.0, 0);
    g.bench_function("jpeg_640x480_q90", |b| {
        b.iter(|| black_box(encode_jpeg(&img, 90)))
    });
    g.bench_function("jpeg_640x480_q80", |b| {
        b.iter(|| black_box(encode_jpeg(&img, 80)))
    });
    g.bench_function("world_generate_150m", |b| {
        b.iter(|| black_box(World::generate(2, &[], 150.0)))
    });
    g.finish();
}

criterion_group!(benches, bench_render);
criterion_main!(benches);
