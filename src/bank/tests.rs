//! Tests of the exemplar bank: build, predict, online updates, storage.

use super::*;
use image::Rgb;
use ndarray::{Array1, Array2};
use rand::{Rng, SeedableRng};

const NF: usize = 5;
const N_PER: usize = 50;

/// Blob `b`'s true labels: resistance, roughness, friction (friction missing for blob 3).
fn blob_labels(b: usize) -> (f64, f64, Option<f64>) {
    let r = [0.01, 0.05, 0.12, 0.25][b];
    let g = [0.3, 0.9, 1.8, 2.6][b];
    let f = [Some(0.9), Some(0.6), Some(0.35), None][b];
    (r, g, f)
}

/// 4 well-separated blobs in 5-D, `N_PER` chips each, labels with noise; every fifth chip of
/// a blob lacks a roughness label.
fn training(seed: u64) -> TrainingSet {
    let mut rng = Xoshiro256Plus::seed_from_u64(seed);
    let n = 4 * N_PER;
    let mut features = Array2::<f32>::zeros((n, NF));
    let mut chips = Vec::new();
    let mut labels = Vec::new();
    let mut sources = Vec::new();
    for b in 0..4 {
        let (r, g, f) = blob_labels(b);
        for k in 0..N_PER {
            let i = b * N_PER + k;
            for d in 0..NF {
                let centre = if d == b { 8.0 } else { 0.0 };
                features[[i, d]] = centre + rng.gen_range(-1.0f32..1.0);
            }
            chips.push(RgbImage::from_fn(4, 3, |x, y| {
                Rgb([(i % 256) as u8, (b * 60) as u8, (x * 10 + y) as u8])
            }));
            labels.push(ChipLabels {
                resistance: Some(r + rng.gen_range(-0.004..0.004)),
                roughness: (k % 5 != 0).then(|| g + rng.gen_range(-0.2..0.2)),
                friction: f.map(|f| f + rng.gen_range(-0.05..0.05)),
            });
            sources.push(ChipSource {
                log: format!("drive{b}.mcap"),
                stamp_ns: 1_700_000_000_000_000_000 + i as i64,
                x: (k * 24) as u32,
                y: 240,
            });
        }
    }
    TrainingSet {
        features,
        chips,
        labels,
        sources,
        truth: Vec::new(),
        weights: Vec::new(),
        friction_min: Vec::new(),
    }
}

fn meta() -> BankMeta {
    BankMeta {
        feature_config: crate::features::FeatureConfig::default(),
        normalization: crate::features::Normalization {
            mean: vec![0.0; 5],
            std: vec![1.0; 5],
            weight: Vec::new(),
        },
        provenance: vec![ProvenanceEntry {
            log: "drive0.mcap".into(),
            added: "2026-01-01T00:00:00Z".into(),
            n_chips: 200,
        }],
    }
}

/// Brute-force mean and population std of `vals`.
fn mean_std(vals: &[f64]) -> (f64, f64) {
    let n = vals.len() as f64;
    let mean = vals.iter().sum::<f64>() / n;
    let var = vals.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n;
    (mean, var.sqrt())
}

fn blob_of(t: &TrainingSet, e: &Exemplar) -> usize {
    (0..t.len())
        .find(|&i| t.features.row(i).to_vec() == e.features)
        .expect("exemplar is a training row")
        / N_PER
}

fn check_tag(tag: Option<Tag>, vals: &[f64]) {
    if vals.is_empty() {
        assert!(tag.is_none());
        return;
    }
    let t = tag.expect("tag");
    let (mean, std) = mean_std(vals);
    // the value is the median: the lower middle one of the sorted values
    let mut sorted = vals.to_vec();
    sorted.sort_by(f64::total_cmp);
    let median = sorted[(sorted.len() - 1) / 2];
    assert_eq!(t.value, median);
    assert!((t.mean - mean).abs() < 1e-9, "{} vs {mean}", t.mean);
    assert!((t.spread - std).abs() < 1e-9, "{} vs {std}", t.spread);
    assert_eq!(t.count, vals.len() as u64);
}

#[test]
fn tags_are_blob_label_means() {
    let t = training(1);
    let bank = ExemplarBank::build(&t, &BankParams::new(4), meta()).unwrap();
    assert_eq!(bank.exemplars().len(), 4);
    let mut blobs: Vec<usize> = Vec::new();
    for e in bank.exemplars() {
        let b = blob_of(&t, e);
        blobs.push(b);
        let rows = b * N_PER..(b + 1) * N_PER;
        let pick = |f: fn(&ChipLabels) -> Option<f64>| -> Vec<f64> {
            rows.clone().filter_map(|i| f(&t.labels[i])).collect()
        };
        check_tag(e.tags.resistance, &pick(|l| l.resistance));
        check_tag(e.tags.roughness, &pick(|l| l.roughness));
        check_tag(e.tags.friction, &pick(|l| l.friction));
        assert_eq!(e.n_chips, N_PER as u64);
    }
    blobs.sort();
    assert_eq!(blobs, vec![0, 1, 2, 3]);
    assert!(bank.fit_report().converged);
}

#[test]
fn membership_weighting_on_separated_blobs_is_close_to_hard() {
    let t = training(1);
    let bank = ExemplarBank::build(
        &t,
        &BankParams::new(4).with_tag_weighting(TagWeighting::Membership),
        meta(),
    )
    .unwrap();
    for e in bank.exemplars() {
        let b = blob_of(&t, e);
        let (r, _, _) = blob_labels(b);
        let tag = e.tags.resistance.unwrap();
        assert!((tag.mean - r).abs() < 0.002);
        assert_eq!(tag.count, N_PER as u64);
    }
}

#[test]
fn exemplars_are_real_chips() {
    let t = training(2);
    let bank = ExemplarBank::build(&t, &BankParams::new(12), meta()).unwrap();
    assert!(bank.exemplars().len() <= 12);
    let mut seen = Vec::new();
    for e in bank.exemplars() {
        let i = (0..t.len())
            .find(|&i| t.features.row(i).to_vec() == e.features)
            .expect("exemplar vector equals a training row");
        assert_eq!(e.chip, t.chips[i]);
        assert_eq!(e.source, t.sources[i]);
        assert!(!seen.contains(&i), "duplicate exemplar");
        seen.push(i);
    }
    let total: u64 = bank.exemplars().iter().map(|e| e.n_chips).sum();
    assert_eq!(total, t.len() as u64);
}

#[test]
fn unknown_threshold_is_the_floor_percentile() {
    let t = training(3);
    for p in [99.0, 90.0, 50.0] {
        let bank = ExemplarBank::build(
            &t,
            &BankParams::new(8).with_unknown_floor_percentile(p),
            meta(),
        )
        .unwrap();
        let mut d: Vec<f32> = (0..t.len())
            .map(|i| {
                bank.exemplars()
                    .iter()
                    .map(|e| {
                        e.features
                            .iter()
                            .zip(t.features.row(i))
                            .map(|(a, b)| (a - b) * (a - b))
                            .sum::<f32>()
                            .sqrt()
                    })
                    .fold(f32::INFINITY, f32::min)
            })
            .collect();
        d.sort_by(f32::total_cmp);
        let rank = ((p / 100.0) * d.len() as f64).ceil() as usize - 1;
        assert!(
            (bank.unknown_threshold() - d[rank]).abs() < 1e-5,
            "p={p}: {} vs {}",
            bank.unknown_threshold(),
            d[rank]
        );
    }
}

#[test]
fn far_vector_is_unknown_with_nearest_values_and_lower_confidence() {
    let t = training(4);
    let bank = ExemplarBank::build(&t, &BankParams::new(4), meta()).unwrap();
    let near = bank.predict(t.features.row(3));
    assert!(near.known);
    let mut far = t.features.row(3).to_owned();
    far[3] += 40.0; // far along blob 3's axis beyond it: nearest is blob 3's exemplar
    let p = bank.predict(far.view());
    assert!(!p.known);
    assert!(p.distance > bank.exemplars()[p.exemplar].radius);
    let e = &bank.exemplars()[p.exemplar];
    assert_eq!(blob_of(&t, e), 3);
    assert_eq!(p.vti.resistance, e.tags.resistance.map(|t| t.value));
    assert_eq!(p.vti.roughness, e.tags.roughness.map(|t| t.value));
    assert_eq!(p.vti.friction, None); // blob 3 has no friction label
    assert!(p.confidence < near.confidence * 0.5);
    assert!((0.0..=1.0).contains(&p.confidence) && near.confidence > 0.0);
    // wrong length: no panic, no values
    let bad = bank.predict(Array1::<f32>::zeros(3).view());
    assert_eq!(bad.confidence, 0.0);
    assert!(bad.vti.resistance.is_none() && !bad.known);
}

#[test]
fn predict_batch_equals_predict_and_confidence_formula() {
    let t = training(5);
    let bank = ExemplarBank::build(&t, &BankParams::new(6), meta()).unwrap();
    let mut out = Vec::new();
    bank.predict_batch(t.features.view(), &mut out);
    assert_eq!(out.len(), t.len());
    for (i, p) in out.iter().enumerate() {
        let q = bank.predict(t.features.row(i));
        assert_eq!(*p, q);
        // the confidence written out independently: u · L · K
        let x = t.features.row(i);
        let d2: Vec<f64> = bank
            .exemplars()
            .iter()
            .map(|e| {
                e.features
                    .iter()
                    .zip(x)
                    .map(|(a, b)| f64::from(a - b).powi(2))
                    .sum()
            })
            .collect();
        let j = p.exemplar;
        let u = if d2[j] == 0.0 {
            1.0
        } else {
            1.0 / d2.iter().map(|d| d2[j] / d).sum::<f64>()
        };
        let e = &bank.exemplars()[j];
        let fs: Vec<f64> = e
            .tags
            .to_array()
            .iter()
            .flatten()
            .map(|t| {
                let n = t.count as f64;
                n / (n + 5.0) / (1.0 + t.spread / t.mean.abs())
            })
            .collect();
        let l = fs.iter().sum::<f64>() / fs.len() as f64;
        let k = if p.known {
            1.0
        } else {
            0.5 * f64::from(e.radius) / f64::from(p.distance)
        };
        assert!(
            (p.confidence - u * l * k).abs() < 1e-4,
            "{} vs {}",
            p.confidence,
            u * l * k
        );
    }
}

#[test]
fn update_tags_matches_batch_mean_and_variance() {
    let t = training(6);
    let mut bank = ExemplarBank::build(&t, &BankParams::new(4), meta()).unwrap();
    let j = 0;
    let b = blob_of(&t, &bank.exemplars()[j]);
    let mut vals: Vec<f64> = (b * N_PER..(b + 1) * N_PER)
        .filter_map(|i| t.labels[i].resistance)
        .collect();
    let mut frs: Vec<f64> = (b * N_PER..(b + 1) * N_PER)
        .filter_map(|i| t.labels[i].friction)
        .collect();
    let mut rng = Xoshiro256Plus::seed_from_u64(9);
    for _ in 0..30 {
        let v = rng.gen_range(0.0..0.4);
        let f = rng.gen_bool(0.5).then(|| rng.gen_range(0.1..1.0));
        bank.update_tags(
            j,
            &ChipLabels {
                resistance: Some(v),
                roughness: None,
                friction: f,
            },
        )
        .unwrap();
        vals.push(v);
        frs.extend(f);
    }
    let e = &bank.exemplars()[j];
    // mean, spread and count over all; the value is the median of the recent values
    let (mean, std) = mean_std(&vals);
    let r = e.tags.resistance.unwrap();
    assert!((r.mean - mean).abs() < 1e-9 && (r.spread - std).abs() < 1e-9);
    assert_eq!(r.count, vals.len() as u64);
    assert_eq!(e.recent[0].len(), TAG_SAMPLES);
    let mut recent: Vec<f64> = e.recent[0].iter().map(|&v| f64::from(v)).collect();
    recent.sort_by(f64::total_cmp);
    assert_eq!(r.value, recent[(recent.len() - 1) / 2]);
    // the 30 new values are the last 30 recent ones, in order
    let tail: Vec<f32> = vals[vals.len() - 30..].iter().map(|&v| v as f32).collect();
    assert_eq!(&e.recent[0][TAG_SAMPLES - 30..], &tail[..]);
    assert_eq!(e.tags.friction.unwrap().count, frs.len() as u64);
    assert_eq!(e.n_chips, (N_PER + 30) as u64);
    assert!(matches!(
        bank.update_tags(99, &ChipLabels::default()),
        Err(BankError::NoSuchExemplar { index: 99, .. })
    ));
}

#[test]
fn add_exemplar_then_predict_finds_it() {
    let t = training(7);
    let mut bank = ExemplarBank::build(&t, &BankParams::new(4), meta()).unwrap();
    let x = Array1::from(vec![-20.0f32; NF]);
    let labels = ChipLabels {
        resistance: Some(0.2),
        roughness: None,
        friction: None,
    };
    let j = bank
        .add_exemplar(x.view(), t.chips[0].clone(), &labels, ChipSource::default())
        .unwrap();
    assert_eq!(j, 4);
    let p = bank.predict(x.view());
    assert_eq!(p.exemplar, j);
    assert_eq!(p.distance, 0.0);
    assert_eq!(p.vti.resistance, Some(0.2));
    assert!(bank
        .add_exemplar(
            Array1::zeros(2).view(),
            t.chips[0].clone(),
            &labels,
            ChipSource::default()
        )
        .is_err());
}

#[test]
fn refit_keeps_bank_small_and_counts_every_chip() {
    let t = training(8);
    let mut bank = ExemplarBank::build(&t, &BankParams::new(20), meta()).unwrap();
    let recent = training(80);
    let before: u64 = bank.exemplars().iter().map(|e| e.n_chips).sum();
    let old_threshold = bank.unknown_threshold();
    let mut rng = Xoshiro256Plus::seed_from_u64(5);
    let report = bank.refit(&recent, 6, &mut rng).unwrap();
    assert!(bank.exemplars().len() <= 6);
    assert_eq!(report.n_exemplars, bank.exemplars().len());
    let after: u64 = bank.exemplars().iter().map(|e| e.n_chips).sum();
    assert_eq!(after, before + recent.len() as u64);
    assert!(bank.unknown_threshold() >= old_threshold);
    // every exemplar is still a real chip: an old exemplar or a recent chip
    for e in bank.exemplars() {
        let in_recent = (0..recent.len()).any(|i| recent.features.row(i).to_vec() == e.features);
        let in_old = (0..t.len()).any(|i| t.features.row(i).to_vec() == e.features);
        assert!(in_recent || in_old);
    }
    // labelled-chip counts are conserved through the merge
    let res_before = t.labels.iter().filter(|l| l.resistance.is_some()).count()
        + recent
            .labels
            .iter()
            .filter(|l| l.resistance.is_some())
            .count();
    let res_after: u64 = bank
        .exemplars()
        .iter()
        .filter_map(|e| e.tags.resistance.map(|t| t.count))
        .sum();
    assert_eq!(res_after, res_before as u64);
    assert!(matches!(
        bank.refit(&recent, 0, &mut rng),
        Err(BankError::MaxExemplars)
    ));
}

/// The chips assigned to each exemplar, by nearest exemplar (the blobs are far apart, so
/// highest membership and nearest agree).
fn members(bank: &ExemplarBank, t: &TrainingSet) -> Vec<Vec<usize>> {
    let mut m = vec![Vec::new(); bank.exemplars().len()];
    for i in 0..t.len() {
        m[bank.predict(t.features.row(i)).exemplar].push(i);
    }
    m
}

#[test]
fn a_mixed_cluster_takes_the_median_not_the_mean() {
    // one cluster, 60 % of its chips at 0.015 and 40 % at 0.2: the mean (0.089) is wrong for
    // all of them by the contract's measure; the median is right for most
    let mut t = training(21);
    for (i, l) in t.labels.iter_mut().enumerate() {
        l.resistance = Some(if i % 5 < 3 { 0.015 } else { 0.2 });
    }
    let bank = ExemplarBank::build(&t, &BankParams::new(1), meta()).unwrap();
    let tag = bank.exemplars()[0].tags.resistance.unwrap();
    assert_eq!(tag.value, 0.015);
    assert!((tag.mean - (0.6 * 0.015 + 0.4 * 0.2)).abs() < 1e-9);
    let err = |p: f64| -> f64 {
        t.labels
            .iter()
            .filter_map(|l| l.resistance)
            .map(|q| crate::vti::relative_error(p, q))
            .sum::<f64>()
    };
    assert!(err(tag.value) < err(tag.mean));
    // the recent values are the distribution's quantiles: 60 % of them at 0.015
    let recent = &bank.exemplars()[0].recent[0];
    assert_eq!(recent.len(), TAG_SAMPLES);
    let low = recent.iter().filter(|&&v| v == 0.015).count();
    assert!((38..=39).contains(&low), "{low}");
}

#[test]
fn each_exemplar_knows_chips_within_its_own_radius() {
    let t = training(22);
    for (p, scale) in [(50.0, 1.0), (90.0, 1.5), (100.0, 2.0)] {
        let params = BankParams::new(4)
            .with_unknown_percentile(p)
            .with_unknown_scale(scale)
            .with_unknown_floor_percentile(1.0);
        let bank = ExemplarBank::build(&t, &params, meta()).unwrap();
        for (j, idx) in members(&bank, &t).iter().enumerate() {
            let e = &bank.exemplars()[j];
            let mut d: Vec<f32> = idx
                .iter()
                .map(|&i| {
                    e.features
                        .iter()
                        .zip(t.features.row(i))
                        .map(|(a, b)| (a - b) * (a - b))
                        .sum::<f32>()
                        .sqrt()
                })
                .collect();
            d.sort_by(f32::total_cmp);
            let rank = ((p / 100.0) * d.len() as f64).ceil() as usize - 1;
            let want = (scale * d[rank]).max(bank.unknown_threshold());
            assert!((e.radius - want).abs() < 1e-5, "p={p} exemplar {j}");
            let known = idx
                .iter()
                .filter(|&&i| bank.predict(t.features.row(i)).known)
                .count();
            assert!(known > rank, "p={p}: {known} of {} known", idx.len());
        }
    }
}

#[test]
fn truth_classes_are_counted_per_exemplar() {
    let mut t = training(23);
    t.truth = (0..t.len())
        .map(|i| Some(format!("blob{}", i / N_PER)))
        .collect();
    // one chip of blob 0 says otherwise
    t.truth[1] = Some("other".into());
    let bank = ExemplarBank::build(&t, &BankParams::new(4), meta()).unwrap();
    for e in bank.exemplars() {
        let b = blob_of(&t, e);
        assert_eq!(e.majority_truth(), Some(format!("blob{b}").as_str()));
        let total: u64 = e.truth.values().sum();
        assert_eq!(total, N_PER as u64);
    }
    t.truth.pop();
    assert!(matches!(
        ExemplarBank::build(&t, &BankParams::new(4), meta()),
        Err(BankError::TrainingSetShape { .. })
    ));
}

#[test]
fn calibrated_confidence_is_one_minus_the_measured_error() {
    let t = training(24);
    let mut bank = ExemplarBank::build(&t, &BankParams::new(4), meta()).unwrap();
    // held-out chips: the same features, labels off by a known factor per blob
    let mut held = training(25);
    for (i, l) in held.labels.iter_mut().enumerate() {
        let f = [1.0, 1.5, 1.0, 3.0][i / N_PER];
        l.resistance = l.resistance.map(|r| r * f);
        l.roughness = None;
        l.friction = None;
    }
    let n = bank.calibrate(held.features.view(), &held.labels).unwrap();
    assert_eq!(n, held.len());
    let c = bank.calibration().unwrap().clone();
    let mut out = Vec::new();
    bank.predict_batch(held.features.view(), &mut out);
    for p in &out {
        assert!((0.0..=1.0).contains(&p.confidence));
        if p.known {
            let e = &bank.exemplars()[p.exemplar];
            let want = 1.0
                - f64::from(c.expected_error(
                    p.membership,
                    e.dispersion() as f32,
                    p.distance / e.radius,
                ));
            assert!((p.confidence - want.clamp(0.0, 1.0)).abs() < 1e-6);
        }
    }
    // the chips whose labels were tripled are predicted worse, and trusted less, on average
    let mean_conf = |b: usize| -> f64 {
        (b * N_PER..(b + 1) * N_PER)
            .map(|i| out[i].confidence)
            .sum::<f64>()
            / N_PER as f64
    };
    assert!(
        mean_conf(3) < mean_conf(0),
        "{} vs {}",
        mean_conf(3),
        mean_conf(0)
    );
    // the table is kept through save and load
    let dir = tempfile::tempdir().unwrap();
    bank.save(dir.path()).unwrap();
    assert_eq!(
        ExemplarBank::load(dir.path()).unwrap().calibration(),
        Some(&c)
    );
    // shape errors
    assert!(bank
        .calibrate(held.features.view(), &held.labels[1..])
        .is_err());
}

#[test]
fn blending_takes_the_weighted_median_of_the_nearest_tags() {
    let t = training(26);
    let one = ExemplarBank::build(&t, &BankParams::new(4), meta()).unwrap();
    let all = ExemplarBank::build(&t, &BankParams::new(4).with_blend(4), meta()).unwrap();
    // on a blob the nearest exemplar dominates the membership: the same values
    for i in [0, N_PER, 2 * N_PER] {
        let (a, b) = (
            one.predict(t.features.row(i)),
            all.predict(t.features.row(i)),
        );
        assert_eq!(a.vti.resistance, b.vti.resistance);
    }
    // half way between blobs 0 and 1 the blend is one of their two values
    let mid: Vec<f32> = (0..NF).map(|d| if d < 2 { 4.0 } else { 0.0 }).collect();
    let p = all.predict(ndarray::ArrayView1::from(&mid));
    let vals: Vec<f64> = all
        .exemplars()
        .iter()
        .filter_map(|e| e.tags.resistance.map(|t| t.value))
        .collect();
    assert!(vals.contains(&p.vti.resistance.unwrap()));
    assert!(matches!(
        ExemplarBank::build(&t, &BankParams::new(4).with_blend(0), meta()),
        Err(BankError::Blend)
    ));
}

fn with_tree(t: &TrainingSet) -> ExemplarBank {
    let mut bank = ExemplarBank::build(t, &BankParams::new(6), meta()).unwrap();
    bank.fit_tree(t, &LevelTables::default(), TreeModel::DEFAULT_MAX_DEPTH)
        .unwrap();
    bank
}

#[test]
fn save_load_round_trip() {
    let t = training(9);
    let bank = with_tree(&t);
    let dir = tempfile::tempdir().unwrap();
    bank.save(dir.path()).unwrap();
    assert!(dir.path().join("contact_sheet.png").is_file());
    assert!(dir.path().join("exemplars/000.png").is_file());
    let back = ExemplarBank::load(dir.path()).unwrap();
    assert_eq!(back, bank);
    let x = t.features.row(17);
    assert_eq!(back.predict(x), bank.predict(x));
    let tree = back.tree().unwrap();
    assert_eq!(tree.predict(x), bank.tree().unwrap().predict(x));
    // the tree recovers the blob's resistance level
    let r = tree.predict(x).resistance.unwrap();
    assert_eq!(
        r.level,
        LevelTables::default().resistance.level_of(blob_labels(0).0)
    );
}

#[test]
fn rebuild_is_byte_identical() {
    let t = training(10);
    let a = tempfile::tempdir().unwrap();
    let b = tempfile::tempdir().unwrap();
    with_tree(&t).save(a.path()).unwrap();
    with_tree(&t).save(b.path()).unwrap();
    let mut files = vec!["bank.json".to_string(), "contact_sheet.png".to_string()];
    for e in std::fs::read_dir(a.path().join("exemplars")).unwrap() {
        files.push(format!(
            "exemplars/{}",
            e.unwrap().file_name().to_string_lossy()
        ));
    }
    assert!(files.len() > 3);
    for f in files {
        let x = std::fs::read(a.path().join(&f)).unwrap();
        let y = std::fs::read(b.path().join(&f)).unwrap();
        assert!(x == y, "{f} differs");
    }
    // no temporary files left behind
    for e in std::fs::read_dir(a.path()).unwrap() {
        assert!(!e.unwrap().file_name().to_string_lossy().ends_with(".tmp"));
    }
}

#[test]
fn load_errors_are_clear() {
    let t = training(11);
    let bank = ExemplarBank::build(&t, &BankParams::new(4), meta()).unwrap();
    let root = tempfile::tempdir().unwrap();

    let missing = root.path().join("nope");
    let e = ExemplarBank::load(&missing).unwrap_err();
    assert!(matches!(e, BankError::NotFound { .. }));
    assert!(e.to_string().contains("terramem replay LOG --bank"));

    let empty = root.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    assert!(matches!(
        ExemplarBank::load(&empty).unwrap_err(),
        BankError::MissingFile { .. }
    ));

    let dir = root.path().join("bank");
    bank.save(&dir).unwrap();
    let json_path = dir.join("bank.json");
    let good = std::fs::read_to_string(&json_path).unwrap();

    std::fs::write(&json_path, &good[..good.len() / 2]).unwrap();
    match ExemplarBank::load(&dir).unwrap_err() {
        BankError::Corrupt { line, column, .. } => assert!(line > 1 && column > 0),
        e => panic!("expected Corrupt, got {e}"),
    }

    std::fs::write(
        &json_path,
        good.replace(
            &format!("\"format_version\": {BANK_FORMAT_VERSION}"),
            "\"format_version\": 7",
        ),
    )
    .unwrap();
    match ExemplarBank::load(&dir).unwrap_err() {
        BankError::FormatVersion {
            found, expected, ..
        } => assert_eq!((found, expected), (7, BANK_FORMAT_VERSION)),
        e => panic!("expected FormatVersion, got {e}"),
    }

    std::fs::write(&json_path, &good).unwrap();
    std::fs::remove_file(dir.join("exemplars/002.png")).unwrap();
    match ExemplarBank::load(&dir).unwrap_err() {
        BankError::MissingChip { path } => assert!(path.ends_with("002.png")),
        e => panic!("expected MissingChip, got {e}"),
    }
}

#[test]
fn bad_inputs_are_errors() {
    let mut t = training(12);
    t.labels.pop();
    assert!(matches!(
        ExemplarBank::build(&t, &BankParams::new(4), meta()),
        Err(BankError::TrainingSetShape { what: "labels", .. })
    ));
    let t = training(12);
    assert!(matches!(
        ExemplarBank::build(&t, &BankParams::new(4).with_unknown_percentile(0.0), meta()),
        Err(BankError::UnknownPercentile(_))
    ));
    assert!(matches!(
        ExemplarBank::build(&t, &BankParams::new(0), meta()),
        Err(BankError::Fcm(_))
    ));
    assert!(matches!(
        ExemplarBank::build(&TrainingSet::default(), &BankParams::new(4), meta()),
        Err(BankError::EmptyTrainingSet)
    ));
}

#[test]
fn autotraits() {
    fn has_autotraits<T: Send + Sync + Sized + Unpin>() {}
    has_autotraits::<ExemplarBank>();
    has_autotraits::<BankError>();
    has_autotraits::<TreeModel>();
}

/// The tree is fitted the same way every time, bit for bit, even on noisy overlapping data
/// where many splits are near ties (a HashMap's random order in linfa-trees used to change
/// the f32 impurity sums and with them the tree; see vendor/linfa-trees/PATCHED.md).
#[test]
fn tree_fit_is_reproducible_on_near_ties() {
    let mut t = training(12);
    let mut rng = Xoshiro256Plus::seed_from_u64(99);
    for v in t.features.iter_mut() {
        *v = rng.gen_range(0.0f32..1.0);
    }
    for l in &mut t.labels {
        l.resistance = Some([0.01, 0.03, 0.06, 0.12, 0.25][rng.gen_range(0..5)]);
        l.roughness = Some([0.2, 0.6, 1.2, 2.4][rng.gen_range(0..4)]);
        l.friction = Some([0.2, 0.5, 0.8][rng.gen_range(0..3)]);
    }
    let tree_json = || serde_json::to_string(with_tree(&t).tree().unwrap()).unwrap();
    let first = tree_json();
    for _ in 0..8 {
        assert!(tree_json() == first, "a refit gave another tree");
    }
}

/// The Kaplan–Meier median of exact and right-censored values, worked by hand.
#[test]
fn censored_median_by_hand() {
    use super::cluster::censored_median;
    let unit = |v: &[f64]| -> Vec<(f64, f64)> { v.iter().map(|&x| (x, 1.0)).collect() };
    // exact 1, 2, 3, 4; censored (true value above) 2.5, 5, 6, 7. Survival: after 1, 7/8;
    // after 2, 7/8 · 6/7 = 3/4; 2.5 leaves the risk set (5 left); after 3, 3/4 · 4/5 = 3/5;
    // after 4, 3/5 · 3/4 = 9/20 ≤ 1/2: the median is 4 (the exact values alone give 2).
    let mut exact = unit(&[4.0, 2.0, 1.0, 3.0]);
    let bounds = unit(&[2.5, 7.0, 5.0, 6.0]);
    assert_eq!(censored_median(&mut exact, &bounds, 0.0), Some(4.0));
    assert_eq!(
        censored_median(&mut unit(&[4.0, 2.0, 1.0, 3.0]), &[], 0.0),
        Some(2.0)
    );
    // a bound tied with an exact value is still at risk there: exact 1, 2; bounds 2, 2.
    // After 1: 3/4; after 2: 3/4 · (1 − 1/3) = 1/2: the median is 2.
    assert_eq!(
        censored_median(&mut unit(&[1.0, 2.0]), &unit(&[2.0, 2.0]), 0.0),
        Some(2.0)
    );
    // the median not reached (most weight censored above every measurement): the 90th
    // percentile of all six values, 0.9
    let mut exact = unit(&[0.3]);
    let bounds = unit(&[0.5, 0.6, 0.7, 0.8, 0.9]);
    assert_eq!(censored_median(&mut exact, &bounds, 0.0), Some(0.9));
    // bounds alone: the same fallback; of ten bounds 0.1 … 1.0, the ninth
    let bounds = unit(&(1..=10).map(|i| f64::from(i) / 10.0).collect::<Vec<_>>());
    assert_eq!(censored_median(&mut [], &bounds, 0.0), Some(0.9));
    // where the median is not reached, the prior for ground that never slipped stands,
    // unless the bounds reach above it
    assert_eq!(censored_median(&mut [], &bounds, 0.95), Some(0.95));
    assert_eq!(censored_median(&mut [], &bounds, 0.5), Some(0.9));
    // a median the data reach ignores the prior
    assert_eq!(
        censored_median(&mut unit(&[0.5, 0.6, 0.7]), &unit(&[0.1]), 0.95),
        Some(0.6)
    );
    // bounds below every exact value change nothing
    let mut exact = unit(&[0.5, 0.6, 0.7]);
    assert_eq!(
        censored_median(&mut exact, &unit(&[0.1, 0.2]), 0.0),
        Some(0.6)
    );
    assert_eq!(censored_median(&mut [], &[], 0.0), None);
}

/// A cluster whose chips never slipped gets a friction tag from their bounds; online, bounds
/// above an exemplar's measured friction raise its tag.
#[test]
fn friction_bounds_tag_exemplars() {
    let mut t = training(3);
    // blob 3 has no friction label; its chips pulled without slipping: bounds of 0.8
    t.friction_min = t
        .features
        .rows()
        .into_iter()
        .map(|r| (r[3] > 4.0).then_some(0.8))
        .collect();
    // a prior below the bounds: the tag is the bounds' own
    let params = BankParams::new(4).with_seed(1).with_high_grip_friction(0.5);
    let bank = ExemplarBank::build(&t, &params, BankMeta::default()).unwrap();
    let of_blob = |bank: &ExemplarBank, b: usize| {
        bank.exemplars()
            .iter()
            .position(|e| e.features[b] > 4.0)
            .unwrap()
    };
    let e3 = &bank.exemplars()[of_blob(&bank, 3)];
    let tag = e3.tags.friction.expect("a friction tag from bounds alone");
    assert!((tag.value - 0.8).abs() < 1e-6, "{tag:?}");
    assert!(!e3.friction_min.is_empty());
    // the blobs with measured friction keep their measured tags
    let e2 = of_blob(&bank, 2);
    assert!(bank.exemplars()[e2].friction_min.is_empty());
    let before = bank.exemplars()[e2].tags.friction.unwrap().value;
    assert!((before - 0.35).abs() < 0.05, "{before}");

    // online: the exemplar measured at 0.35 meets chips that pulled without slipping, bounds
    // 0.7: once they outnumber the measurements, the tag rises to the bounds
    let mut bank = bank;
    for _ in 0..TAG_SAMPLES {
        bank.update_friction_bound(e2, 0.7).unwrap();
        bank.update_tags(e2, &ChipLabels::default()).unwrap();
    }
    let after = bank.exemplars()[e2].tags.friction.unwrap().value;
    assert!((after - 0.7).abs() < 1e-6, "{before} -> {after}");
    assert!(bank.update_friction_bound(999, 0.5).is_err());
    // saved and loaded, the bounds stay
    let dir = tempfile::tempdir().unwrap();
    save_bank(&bank, dir.path()).unwrap();
    let back = ExemplarBank::load(dir.path()).unwrap();
    assert_eq!(
        back.exemplars()[e2].friction_min,
        bank.exemplars()[e2].friction_min
    );
}

#[test]
fn save_bank_is_not_stopped_by_leftovers_of_killed_saves() {
    let bank = ExemplarBank::build(&training(3), &BankParams::new(4), meta()).unwrap();
    let parent = tempfile::tempdir().unwrap();
    let dir = parent.path().join("bank");
    save_bank(&bank, &dir).unwrap();
    // what a kill leaves, under this process's id (a container restarts with the same id)
    for left in [".bank.old-", ".bank.new-"] {
        let p = parent.path().join(format!("{left}{}", std::process::id()));
        std::fs::create_dir_all(&p).unwrap();
        std::fs::write(p.join("bank.json"), b"half").unwrap();
    }
    save_bank(&bank, &dir).unwrap();
    save_bank(&bank, &dir).unwrap();
    assert_eq!(ExemplarBank::load(&dir).unwrap(), bank);
}

#[test]
fn a_bank_with_a_non_finite_value_is_not_saved_and_the_saved_one_stays() {
    let bank = ExemplarBank::build(&training(3), &BankParams::new(4), meta()).unwrap();
    let parent = tempfile::tempdir().unwrap();
    let dir = parent.path().join("bank");
    save_bank(&bank, &dir).unwrap();
    let mut bad = bank.clone();
    let e = bad.exemplar_mut(0).unwrap();
    let mut tag = e.tags.resistance.expect("a resistance tag");
    tag.spread = f64::INFINITY;
    e.tags.resistance = Some(tag);
    let err = save_bank(&bad, &dir).unwrap_err().to_string();
    assert!(
        err.contains("non-finite resistance tag (exemplar 0)"),
        "{err}"
    );
    assert_eq!(ExemplarBank::load(&dir).unwrap(), bank);
}
