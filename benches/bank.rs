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
use terramem::bank::{BankMeta, BankParams, ChipLabels, ChipSource, ExemplarBank, TrainingSet};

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
    for max_it in [100usize, 20] {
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

fn predict(c: &mut Criterion) {
    // 200 exemplars from 4,000 chips (max 20 FCM iterations to keep setup short).
    let n = 4_000;
    let features = data(n, 5, n, 2);
    let training = TrainingSet {
        features,
        chips: (0..n).map(|_| image::RgbImage::new(2, 2)).collect(),
        labels: (0..n)
            .map(|i| ChipLabels {
                resistance: Some(0.01 + (i % 7) as f64 * 0.02),
                roughness: Some(0.5 + (i % 3) as f64),
                friction: None,
            })
            .collect(),
        sources: vec![ChipSource::default(); n],
        truth: Vec::new(),
        weights: Vec::new(),
        friction_min: Vec::new(),
    };
    // FCM with m = 2 on unstructured data merges many centres, so build 40 and add the rest
    // online to reach exactly 200 exemplars.
    let mut bank = ExemplarBank::build(
        &training,
        &BankParams::new(40).with_max_iterations(20),
        BankMeta::default(),
    )
    .expect("build");
    let extra = data(200, 5, 200, 4);
    let mut i = 0;
    while bank.exemplars().len() < 200 {
        bank.add_exemplar(
            extra.row(i),
            image::RgbImage::new(2, 2),
            &training.labels[i],
            ChipSource::default(),
        )
        .expect("add");
        i += 1;
    }
    eprintln!("bank: {} exemplars", bank.exemplars().len());
    let xs = data(500, 5, 500, 3);
    let mut out = Vec::with_capacity(500);
    let mut g = c.benchmark_group("bank_predict");
    g.measurement_time(Duration::from_secs(2)).sample_size(30);
    g.throughput(Throughput::Elements(500));
    g.bench_function(format!("500x{}x5", bank.exemplars().len()), |b| {
        b.iter(|| {
            bank.predict_batch(xs.view(), &mut out);
            black_box(out.len())
        })
    });
    g.finish();
}

criterion_group!(benches, fcm, predict);
criterion_main!(benches);
