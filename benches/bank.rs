//! Benchmarks of the exemplar bank: fuzzy c-means at the paper's size (15,520 chips × 5
//! features × 40 clusters) and batch prediction (500 chips against 200 exemplars).

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use linfa::traits::Fit;
use linfa::DatasetBase;
use ndarray::Array2;
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256Plus;
use std::hint::black_box;
use std::time::Duration;
use terramem::bank::fcm::FuzzyCMeans;

/// `(n, nf)` points from `k` Gaussian-ish blobs (sum of uniforms).
fn data(n: usize, nf: usize, k: usize, seed: u64) -> Array2<f32> {
    let mut rng = Xoshiro256Plus::seed_from_u64(seed);
    let centres: Vec<f32> = (0..k * nf).map(|_| rng.gen_range(-3.0..3.0)).collect();
    Array2::from_shape_fn((n, nf), |(i, f)| {
        let c = centres[(i % k) * nf + f];
        c + (0..3).map(|_| rng.gen_range(-0.5f32..0.5)).sum::<f32>()
    })
}

fn fcm(c: &mut Criterion) {
    let x = data(15_520, 5, 12, 1);
    let ds = DatasetBase::from(x);
    let mut g = c.benchmark_group("fcm");
    g.measurement_time(Duration::from_secs(3)).sample_size(20);
    g.throughput(Throughput::Elements(15_520));
    for max_it in [100usize, 1] {
        let p = FuzzyCMeans::params(40).max_iterations(max_it);
        let m = p.fit(&ds).expect("fit");
        eprintln!(
            "fcm max_iterations={max_it}: {} iterations, converged={}, J={:.1}",
            m.n_iterations(),
            m.converged(),
            m.objective()
        );
        g.bench_function(format!("15520x5x40_maxit{max_it}"), |b| {
            b.iter(|| black_box(p.fit(&ds).expect("fit")))
        });
    }
    g.finish();
}

criterion_group!(benches, fcm);
criterion_main!(benches);
