use super::*;
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256Plus;

fn row(log: &str, i: u32, rng: &mut Xoshiro256Plus, nf: usize) -> TrainingRow {
    TrainingRow {
        features: (0..nf).map(|_| rng.gen_range(-3.0..3.0f32)).collect(),
        chip: RgbImage::from_fn(24, 24, |x, y| image::Rgb([x as u8, y as u8, i as u8])),
        labels: ChipLabels {
            resistance: Some(rng.gen_range(0.01..0.3)),
            roughness: rng.gen_bool(0.5).then(|| rng.gen_range(0.1..2.0)),
            friction: None,
        },
        source: ChipSource {
            log: log.to_string(),
            stamp_ns: i64::from(i / 10) * 66_000_000,
            x: (i % 10) * 24,
            y: 100,
        },
        truth: i.is_multiple_of(3).then(|| "sand".to_string()),
        weight: 1.0,
        // a censored friction on some chips, so that the files carry it
        friction_min: (i % 4 == 1).then_some(0.4 + f64::from(i % 7) * 0.05),
    }
}

fn part(log: &str, n: u32, cap: usize, seed: u64) -> PartialBank {
    let config = FeatureConfig::default();
    let nf = config.n_features();
    let mut p = PartialBank::new(config, cap, 7, 6.0);
    let mut rng = Xoshiro256Plus::seed_from_u64(seed);
    for i in 0..n {
        p.offer(row(log, i, &mut rng, nf), 1.0);
    }
    p.add_drive(PartialDrive {
        log: log.to_string(),
        seconds: 20.0,
        frames: 60,
        chips_labelled: u64::from(n),
    });
    p.finish();
    p
}

/// What identifies a sample: its rows (by source and priority) and its threshold.
fn key(p: &PartialBank) -> (Vec<(ChipSource, u64)>, u64, u64) {
    (
        p.rows()
            .iter()
            .map(|s| (s.row.source.clone(), s.priority.to_bits()))
            .collect(),
        p.header.threshold.to_bits(),
        p.header.chips_seen,
    )
}

fn merged(parts: &[&PartialBank]) -> PartialBank {
    let mut acc = parts[0].clone();
    for p in &parts[1..] {
        acc.merge((*p).clone(), "part").unwrap();
    }
    acc
}

#[test]
fn bytes_round_trip() {
    let p = part("a.mcap", 300, 1000, 1);
    let bytes = p.to_bytes().unwrap();
    let q = PartialBank::from_bytes(&bytes, "a.tmpart").unwrap();
    assert_eq!(q.header.rows, 300);
    assert_eq!(key(&p), key(&q));
    for (a, b) in p.rows().iter().zip(q.rows()) {
        assert_eq!(a.row.features, b.row.features);
        assert_eq!(a.row.labels, b.row.labels);
        assert_eq!(a.row.chip, b.row.chip);
        assert_eq!(a.row.truth, b.row.truth);
        assert_eq!(a.row.friction_min, b.row.friction_min);
        assert_eq!(a.weight, b.weight);
    }
    assert!(q.rows().iter().any(|r| r.row.friction_min.is_some()));
    // the same partial always gives the same bytes
    assert_eq!(bytes, q.to_bytes().unwrap());
}

/// Merging is the same top-capacity selection however the parts are grouped or ordered, and
/// the same as one sample over all the chips.
#[test]
fn merge_is_associative_and_commutative() {
    let cap = 150;
    let (a, b, c) = (
        part("a.mcap", 200, cap, 1),
        part("b.mcap", 90, cap, 2),
        part("c.mcap", 310, cap, 3),
    );
    let ab_c = merged(&[&merged(&[&a, &b]), &c]);
    let a_bc = merged(&[&a, &merged(&[&b, &c])]);
    let cb_a = merged(&[&merged(&[&c, &b]), &a]);
    assert_eq!(key(&ab_c), key(&a_bc));
    assert_eq!(key(&ab_c), key(&cb_a));
    assert_eq!(ab_c.rows().len(), cap);
    assert_eq!(ab_c.header.chips_seen, 600);
    // one sample over the three drives' chips keeps the same rows
    let config = FeatureConfig::default();
    let nf = config.n_features();
    let mut one = PartialBank::new(config, cap, 7, 6.0);
    for (log, n, seed) in [("a.mcap", 200, 1), ("b.mcap", 90, 2), ("c.mcap", 310, 3)] {
        let mut rng = Xoshiro256Plus::seed_from_u64(seed);
        for i in 0..n {
            one.offer(row(log, i, &mut rng, nf), 1.0);
        }
    }
    one.finish();
    assert_eq!(key(&one), key(&ab_c));
}

/// The kept chips' estimated weights add up to the chips offered (priority sampling is
/// unbiased), and each drive is represented about in proportion to its chips.
#[test]
fn sample_stands_for_the_chips_offered() {
    let parts: Vec<PartialBank> = (0..6)
        .map(|k| part(&format!("d{k}.mcap"), 400 + 200 * k, 500, k as u64))
        .collect();
    let all = merged(&parts.iter().collect::<Vec<_>>());
    let offered: u32 = (0..6).map(|k| 400 + 200 * k).sum();
    let rows = all.clone().into_training_rows();
    let total: f64 = rows.iter().map(|r| f64::from(r.weight)).sum();
    assert!(
        (total / f64::from(offered) - 1.0).abs() < 0.02,
        "{total} vs {offered}"
    );
    let from_last = rows.iter().filter(|r| r.source.log == "d5.mcap").count() as f64;
    let expect = 500.0 * 1400.0 / f64::from(offered);
    assert!(
        (from_last / expect - 1.0).abs() < 0.2,
        "{from_last} vs {expect}"
    );
}

/// An exemplar of weight 50 is kept 50 times as often as a chip, and stands for its weight.
#[test]
fn weighted_items_keep_their_weight() {
    let config = FeatureConfig::default();
    let nf = config.n_features();
    let mut p = PartialBank::new(config, 10_000, 7, 6.0);
    let mut rng = Xoshiro256Plus::seed_from_u64(5);
    for i in 0..20 {
        p.offer(row("bank/exemplars", i, &mut rng, nf), 50.0);
    }
    let rows = p.into_training_rows();
    assert_eq!(rows.len(), 20);
    assert!(rows.iter().all(|r| r.weight == 50.0));
}

/// Every cut of a file, and any flipped byte in its rows, gives an error naming the file,
/// never a panic or a silently shorter sample.
#[test]
fn truncated_and_corrupt_files_are_refused() {
    let bytes = part("a.mcap", 12, 100, 1).to_bytes().unwrap();
    for cut in 0..bytes.len() {
        let err = PartialBank::from_bytes(&bytes[..cut], "p.tmpart").unwrap_err();
        assert!(err.to_string().contains("p.tmpart"), "{err}");
    }
    let json_len = u32::from_le_bytes([bytes[12], bytes[13], bytes[14], bytes[15]]) as usize;
    for at in (16 + json_len..bytes.len()).step_by(97) {
        let mut bad = bytes.clone();
        bad[at] ^= 0x5a;
        let err = PartialBank::from_bytes(&bad, "p.tmpart").unwrap_err();
        assert!(matches!(err, PartialError::Corrupt { .. }), "{err}");
    }
    let mut old = bytes.clone();
    old[8] = 9;
    let err = PartialBank::from_bytes(&old, "p.tmpart").unwrap_err();
    assert!(
        matches!(err, PartialError::FormatVersion { found: 9, .. }),
        "{err}"
    );
    let mut huge = bytes.clone();
    huge[12..16].copy_from_slice(&u32::MAX.to_le_bytes());
    let err = PartialBank::from_bytes(&huge, "p.tmpart").unwrap_err();
    assert!(matches!(err, PartialError::Corrupt { .. }), "{err}");
    let err = PartialBank::from_bytes(b"{\"not\": \"a partial\"}", "bank.json").unwrap_err();
    assert!(matches!(err, PartialError::NotAPartial { .. }), "{err}");
}

/// Parts made with other features, another seed, or the same drive twice are refused, and
/// the message names the part.
#[test]
fn incompatible_parts_are_refused_by_name() {
    let a = part("a.mcap", 10, 100, 1);
    let mut acc = a.clone();
    let paper = crate::features::FeatureParams::new()
        .feature_names(&["paper"])
        .check()
        .unwrap();
    let other = PartialBank::new(paper, 100, 7, 6.0);
    let err = acc.merge(other, "fleet/x.tmpart").unwrap_err();
    assert!(
        err.to_string().contains("fleet/x.tmpart") && err.to_string().contains("features"),
        "{err}"
    );
    let other = PartialBank::new(FeatureConfig::default(), 100, 8, 6.0);
    let err = acc.merge(other, "y.tmpart").unwrap_err();
    assert!(err.to_string().contains("--seed 8"), "{err}");
    let err = acc.merge(a, "a-again.tmpart").unwrap_err();
    assert!(matches!(err, PartialError::DuplicateDrive { .. }), "{err}");
}
