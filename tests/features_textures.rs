//! Real photos: do the chip features tell terrain kinds apart?
//!
//! Reads the texture photos under `$TERRAMEM_TEXTURES/<kind>/*.png` (skipped when the variable
//! is unset). Each photo is halved twice (2x2 box averages, 512 px -> 128 px, so a close-up
//! texture looks more like ground seen by a camera a few metres away; override with
//! `TERRAMEM_TEXTURE_HALVINGS`) and cut into 24x24 chips over the whole photo.
//! Extra feature sets to score can be given as `TERRAMEM_FEATURE_SETS="a_mean,L_mean;..."`. A
//! z-scored nearest-centroid classifier is scored leave-one-photo-out: for each photo, the
//! normalisation and the class centroids are fitted on the chips of all *other* photos and
//! the held-out photo's chips are classified. Photos are the unit of the split, so no chip is
//! judged by centroids that saw its own photo. A within-photo split (left-half chips train,
//! right-half chips test) and a nearest-photo-centroid variant are printed for comparison.
//!
//! Also scored: "alternate photos", two folds of whole photos per kind (the 1st, 3rd, ...
//! photo of each kind against the 2nd, 4th, ...), the split the project issue words as
//! "trained on some photos of each kind and tested on the other photos".
//!
//! Measured on /work/shared/textures (76 photos, 9 kinds), nearest kind centroid, chip accuracy:
//!
//! | scale (halvings)        | split               | default 5 | + a_mean,b_mean |
//! |-------------------------|---------------------|-----------|-----------------|
//! | 1/4 (2), 1648 chips     | leave-one-photo-out | 42.6%     | 61.2%           |
//! | 1/4 (2)                 | alternate photos    | 34.4%     | 53.3%           |
//! | 1/4 (2)                 | left/right halves   | 47.5%     | 65.4%           |
//! | 1/8 (3), 268 chips      | leave-one-photo-out | 40.7%     | 54.9%           |
//! | 1/8 (3)                 | alternate photos    | 31.7%     | 49.3%           |
//! | 1/2 (1) / 1 (0)         | leave-one-photo-out | 35.8% / 28.7% | 54.1% / 45.9% |
//!
//! Nearest kind centroid in the pooled within-kind covariance metric (Mahalanobis, the linear
//! discriminant's metric, fitted on the training photos) instead of z-scored Euclidean: 48.5%
//! leave-one-photo-out and 38.7% alternate photos for the default 5; 66.3% and 60.7% with
//! a_mean, b_mean.
//!
//! (The table above is of the paper's five, `--features paper`.) No principled variant reaches
//! 60% with the paper's five: the photos of one kind come from different sources and
//! exposures, so the mean L* of a kind is broad, and grey-level texture alone confuses
//! asphalt/grass, concrete/dirt/snow and sand/brick (see the printed confusion matrices).
//! Alternate photos is harder than leave-one-photo-out because each fold trains on only half
//! the photos. Colour (a*, b*) adds about 19 points.
//!
//! The default set (colour and texture divided by the chip's L*, entropy, L* at half weight)
//! scores 43.2% leave-one-photo-out and 42.3% on alternate photos here (49.9% on halves): it
//! gives up part of what absolute brightness and colour tell apart on photos all taken in
//! their own fixed light, and gains it back on drives, where the light changes between the
//! training and the companion drives (README: how the default features were chosen).
//!
//! The test asserts at quarter scale: the default set's regression floors (measured 43.2% and
//! 42.3%: >= 40% and >= 38%), and for the paper's five >= 40% leave-one-photo-out and >= 30%
//! alternate photos, >= 60% leave-one-photo-out with colour added.

use image::RgbImage;
use ndarray::{Array2, Axis};
use std::path::{Path, PathBuf};
use terramem::features::{FeatureExtractor, FeatureParams, Normalization, Roi};

struct Photo {
    kind: usize,
    /// per chip: true if it lies in the left half of the photo
    left: Vec<bool>,
    /// `(n_chips, n_features)`
    features: Array2<f32>,
    /// `(n_features,)`: the weights of the feature set (`NAME*W`), applied after z-scoring
    /// as a bank applies them.
    weights: Vec<f32>,
}

fn halve(img: &RgbImage) -> RgbImage {
    let (w, h) = (img.width() / 2, img.height() / 2);
    RgbImage::from_fn(w, h, |x, y| {
        let mut acc = [0u32; 3];
        for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
            let p = img.get_pixel(2 * x + dx, 2 * y + dy);
            for c in 0..3 {
                acc[c] += p[c] as u32;
            }
        }
        image::Rgb(acc.map(|v| ((v + 2) / 4) as u8))
    })
}

fn list_photos(root: &Path) -> (Vec<String>, Vec<(usize, PathBuf)>) {
    let mut kinds: Vec<String> = std::fs::read_dir(root)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.path().is_dir())
        .map(|e| e.file_name().to_string_lossy().to_string())
        .filter(|n| !n.starts_with('_'))
        .collect();
    kinds.sort();
    let mut photos = Vec::new();
    for (k, kind) in kinds.iter().enumerate() {
        let mut files: Vec<PathBuf> = std::fs::read_dir(root.join(kind))
            .unwrap()
            .filter_map(|e| e.ok())
            .map(|e| e.path())
            .filter(|p| p.extension().is_some_and(|x| x.eq_ignore_ascii_case("png")))
            .collect();
        files.sort();
        photos.extend(files.into_iter().map(|f| (k, f)));
    }
    (kinds, photos)
}

fn features_of(photos: &[(usize, RgbImage)], names: &[&str]) -> Vec<Photo> {
    let config = FeatureParams::new().feature_names(names).check().unwrap();
    let weights = config.weights();
    let mut fx = FeatureExtractor::new(config);
    photos
        .iter()
        .map(|(kind, img)| {
            let g = fx
                .extract(img, Roi::full(img.width(), img.height()))
                .unwrap();
            let left = g
                .boxes()
                .iter()
                .map(|b| 2 * (b.x + b.w) <= img.width())
                .collect();
            Photo {
                kind: *kind,
                left,
                features: g.features().clone(),
                weights: weights.clone(),
            }
        })
        .collect()
}

/// How the classifier represents a kind.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Protos {
    /// one centroid per kind (nearest centroid)
    Kind,
    /// one centroid per training photo, labelled with its kind (nearest photo centroid; closer
    /// to the exemplar method, where a kind is spread over several exemplars)
    Photo,
}

/// How distances to prototypes are measured.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Metric {
    /// Euclidean on the z-scored features
    Euclidean,
    /// Mahalanobis with the pooled within-prototype covariance of the training chips (the
    /// linear discriminant's metric)
    PooledCovariance,
}

/// Leave-one-photo-out nearest prototype; returns the confusion matrix `[truth][predicted]`.
fn leave_one_photo_out(
    photos: &[Photo],
    n_kinds: usize,
    protos: Protos,
    metric: Metric,
) -> Vec<Vec<usize>> {
    let folds: Vec<usize> = (0..photos.len()).collect();
    by_photo_folds(photos, n_kinds, protos, metric, &folds)
}

/// Two folds of whole photos: within each kind (photos in file-name order) the 1st, 3rd, ...
/// photo form fold 0 and the 2nd, 4th, ... fold 1; each fold is classified by prototypes
/// fitted on the other ("trained on some photos of each kind, tested on the other photos").
fn alternate_photos(
    photos: &[Photo],
    n_kinds: usize,
    protos: Protos,
    metric: Metric,
) -> Vec<Vec<usize>> {
    let mut seen = vec![0usize; n_kinds];
    let folds: Vec<usize> = photos
        .iter()
        .map(|p| {
            seen[p.kind] += 1;
            (seen[p.kind] - 1) % 2
        })
        .collect();
    by_photo_folds(photos, n_kinds, protos, metric, &folds)
}

/// Nearest prototype with whole photos as the unit of the split: photo `i` is in fold
/// `folds[i]`, and each fold's chips are classified by the normalisation and prototypes fitted
/// on all other folds. Returns the confusion matrix `[truth][predicted]`.
fn by_photo_folds(
    photos: &[Photo],
    n_kinds: usize,
    protos: Protos,
    metric: Metric,
    folds: &[usize],
) -> Vec<Vec<usize>> {
    let mut confusion = vec![vec![0usize; n_kinds]; n_kinds];
    let n_folds = folds.iter().max().map_or(0, |m| m + 1);
    for fold in 0..n_folds {
        let train: Vec<&Photo> = photos
            .iter()
            .zip(folds)
            .filter(|(_, &f)| f != fold)
            .map(|(p, _)| p)
            .collect();
        let views: Vec<_> = train.iter().map(|p| p.features.view()).collect();
        let all = ndarray::concatenate(Axis(0), &views).unwrap();
        let norm = Normalization::fit(all.view()).with_weights(photos[0].weights.clone());
        let nf = all.ncols();
        let n_protos = if protos == Protos::Kind {
            n_kinds
        } else {
            train.len()
        };
        let mut sums = vec![vec![0.0f64; nf]; n_protos];
        let mut counts = vec![0usize; n_protos];
        let mut proto_kind = vec![0usize; n_protos];
        for (i, p) in train.iter().enumerate() {
            let j = if protos == Protos::Kind { p.kind } else { i };
            proto_kind[j] = p.kind;
            let mut z = p.features.clone();
            norm.apply(z.view_mut()).unwrap();
            for row in z.rows() {
                counts[j] += 1;
                for (s, v) in sums[j].iter_mut().zip(row) {
                    *s += *v as f64;
                }
            }
        }
        let mut centroids: Vec<Option<Vec<f64>>> = sums
            .iter()
            .zip(&counts)
            .map(|(s, &n)| (n > 0).then(|| s.iter().map(|v| v / n as f64).collect()))
            .collect();
        // whitening by the pooled within-prototype covariance (identity for Euclidean)
        let white = match metric {
            Metric::Euclidean => nalgebra::DMatrix::<f64>::identity(nf, nf),
            Metric::PooledCovariance => {
                let mut cov = nalgebra::DMatrix::<f64>::zeros(nf, nf);
                let mut n = 0usize;
                for (i, p) in train.iter().enumerate() {
                    let j = if protos == Protos::Kind { p.kind } else { i };
                    let Some(c) = &centroids[j] else { continue };
                    let mut z = p.features.clone();
                    norm.apply(z.view_mut()).unwrap();
                    for row in z.rows() {
                        let d = nalgebra::DVector::from_iterator(
                            nf,
                            row.iter().zip(c).map(|(v, c)| *v as f64 - c),
                        );
                        cov += &d * d.transpose();
                        n += 1;
                    }
                }
                cov /= (n.max(n_protos + 1) - n_protos) as f64;
                let chol = nalgebra::Cholesky::new(cov).expect("pooled covariance is singular");
                chol.l().try_inverse().expect("invertible Cholesky factor")
            }
        };
        let whiten = |v: &[f64]| -> Vec<f64> {
            (&white * nalgebra::DVector::from_column_slice(v))
                .iter()
                .copied()
                .collect()
        };
        for c in centroids.iter_mut().flatten() {
            *c = whiten(c);
        }
        for held in (0..photos.len()).filter(|&i| folds[i] == fold) {
            let mut z = photos[held].features.clone();
            norm.apply(z.view_mut()).unwrap();
            for row in z.rows() {
                let row: Vec<f64> = row.iter().map(|v| *v as f64).collect();
                let row = whiten(&row);
                let pred = centroids
                    .iter()
                    .enumerate()
                    .filter_map(|(k, c)| {
                        c.as_ref().map(|c| {
                            (
                                k,
                                c.iter()
                                    .zip(&row)
                                    .map(|(a, b)| (a - b).powi(2))
                                    .sum::<f64>(),
                            )
                        })
                    })
                    .min_by(|a, b| a.1.total_cmp(&b.1))
                    .map(|(k, _)| proto_kind[k])
                    .unwrap();
                confusion[photos[held].kind][pred] += 1;
            }
        }
    }
    confusion
}

/// Within-photo split: centroids from the left-half chips of every photo, tested on the
/// right-half chips. Easier than leave-one-photo-out (same photo on both sides).
fn split_halves(photos: &[Photo], n_kinds: usize) -> Vec<Vec<usize>> {
    let nf = photos[0].features.ncols();
    let rows = |want_left: bool| -> (Vec<usize>, Array2<f32>) {
        let mut kinds = Vec::new();
        let mut data = Vec::new();
        for p in photos {
            for (row, &l) in p.features.rows().into_iter().zip(&p.left) {
                if l == want_left {
                    kinds.push(p.kind);
                    data.extend(row.iter().copied());
                }
            }
        }
        let n = kinds.len();
        (kinds, Array2::from_shape_vec((n, nf), data).unwrap())
    };
    let (train_k, mut train) = rows(true);
    let (test_k, mut test) = rows(false);
    let norm = Normalization::fit(train.view()).with_weights(photos[0].weights.clone());
    norm.apply(train.view_mut()).unwrap();
    norm.apply(test.view_mut()).unwrap();
    let mut cent = vec![vec![0.0f64; nf]; n_kinds];
    let mut cnt = vec![0usize; n_kinds];
    for (row, &k) in train.rows().into_iter().zip(&train_k) {
        cnt[k] += 1;
        for (c, v) in cent[k].iter_mut().zip(row) {
            *c += *v as f64;
        }
    }
    for (c, &n) in cent.iter_mut().zip(&cnt) {
        c.iter_mut().for_each(|v| *v /= n.max(1) as f64);
    }
    let mut confusion = vec![vec![0usize; n_kinds]; n_kinds];
    for (row, &k) in test.rows().into_iter().zip(&test_k) {
        let pred = (0..n_kinds)
            .filter(|&j| cnt[j] > 0)
            .min_by(|&a, &b| {
                let d = |j: usize| {
                    cent[j]
                        .iter()
                        .zip(row)
                        .map(|(c, v)| (c - *v as f64).powi(2))
                        .sum::<f64>()
                };
                d(a).total_cmp(&d(b))
            })
            .unwrap();
        confusion[k][pred] += 1;
    }
    confusion
}

/// (chip accuracy, mean per-kind accuracy)
fn accuracy(conf: &[Vec<usize>]) -> (f64, f64) {
    let total: usize = conf.iter().flatten().sum();
    let right: usize = (0..conf.len()).map(|k| conf[k][k]).sum();
    let per: Vec<f64> = conf
        .iter()
        .enumerate()
        .map(|(k, r)| r[k] as f64 / r.iter().sum::<usize>().max(1) as f64)
        .collect();
    (
        right as f64 / total as f64,
        per.iter().sum::<f64>() / per.len() as f64,
    )
}

fn print_confusion(kinds: &[String], conf: &[Vec<usize>]) {
    print!("{:>13}", "truth\\pred");
    for k in kinds {
        print!(" {:>6}", &k[..k.len().min(6)]);
    }
    println!();
    for (k, row) in conf.iter().enumerate() {
        print!("{:>13}", kinds[k]);
        for v in row {
            print!(" {v:>6}");
        }
        println!();
    }
}

#[test]
fn default_features_separate_real_terrain_photos() {
    let Ok(root) = std::env::var("TERRAMEM_TEXTURES") else {
        println!("skipped: TERRAMEM_TEXTURES is not set");
        return;
    };
    let (kinds, files) = list_photos(Path::new(&root));
    assert!(kinds.len() >= 2, "no kinds under {root}");
    let halvings: u32 = std::env::var("TERRAMEM_TEXTURE_HALVINGS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(2);
    let photos: Vec<(usize, RgbImage)> = files
        .iter()
        .map(|(k, f)| {
            let mut img = image::open(f)
                .unwrap_or_else(|e| panic!("{f:?}: {e}"))
                .to_rgb8();
            for _ in 0..halvings {
                img = halve(&img);
            }
            (*k, img)
        })
        .collect();
    println!("{} photos, {} kinds: {kinds:?}", photos.len(), kinds.len());

    let paper = terramem::features::PAPER_FEATURES;
    let configs: Vec<(&str, Vec<&str>)> = vec![
        ("paper's five", paper.to_vec()),
        (
            "paper's five + a_mean,b_mean",
            paper.iter().copied().chain(["a_mean", "b_mean"]).collect(),
        ),
        ("default", terramem::features::DEFAULT_FEATURES.to_vec()),
    ];
    let extra: Vec<String> = std::env::var("TERRAMEM_FEATURE_SETS")
        .unwrap_or_default()
        .split(';')
        .filter(|s| !s.is_empty())
        .map(String::from)
        .collect();
    let extra_names: Vec<Vec<&str>> = extra.iter().map(|s| s.split(',').collect()).collect();
    let mut configs = configs;
    for (s, n) in extra.iter().zip(&extra_names) {
        configs.push((s.as_str(), n.clone()));
    }
    let mut results = Vec::new();
    for (label, names) in &configs {
        let feats = features_of(&photos, names);
        let n_chips: usize = feats.iter().map(|p| p.features.nrows()).sum();
        let conf_p = leave_one_photo_out(&feats, kinds.len(), Protos::Photo, Metric::Euclidean);
        let (acc_p, macro_p) = accuracy(&conf_p);
        println!("[{label}] leave-one-photo-out, nearest photo centroid: chip accuracy {:.1}%, mean per-kind {:.1}%", 100.0 * acc_p, 100.0 * macro_p);
        let conf = leave_one_photo_out(&feats, kinds.len(), Protos::Kind, Metric::Euclidean);
        let (acc, macro_acc) = accuracy(&conf);
        println!("\n== {label}: {names:?}\n{n_chips} chips, leave-one-photo-out chip accuracy {:.1}%, mean per-kind {:.1}%", 100.0 * acc, 100.0 * macro_acc);
        print_confusion(&kinds, &conf);
        let conf_a = alternate_photos(&feats, kinds.len(), Protos::Kind, Metric::Euclidean);
        let (acc_a, macro_a) = accuracy(&conf_a);
        println!(
            "alternate photos (2 folds of whole photos per kind): chip accuracy {:.1}%, mean per-kind {:.1}%",
            100.0 * acc_a,
            100.0 * macro_a
        );
        print_confusion(&kinds, &conf_a);
        let conf_m =
            leave_one_photo_out(&feats, kinds.len(), Protos::Kind, Metric::PooledCovariance);
        let (acc_m, macro_m) = accuracy(&conf_m);
        println!("leave-one-photo-out, nearest kind centroid in the pooled within-kind covariance metric: chip accuracy {:.1}%, mean per-kind {:.1}%", 100.0 * acc_m, 100.0 * macro_m);
        print_confusion(&kinds, &conf_m);
        let conf_ma = alternate_photos(&feats, kinds.len(), Protos::Kind, Metric::PooledCovariance);
        let (acc_ma, _) = accuracy(&conf_ma);
        println!(
            "alternate photos, pooled covariance metric: chip accuracy {:.1}%",
            100.0 * acc_ma
        );
        let conf_h = split_halves(&feats, kinds.len());
        let (acc_h, macro_h) = accuracy(&conf_h);
        println!(
            "left/right halves split: chip accuracy {:.1}%, mean per-kind {:.1}%",
            100.0 * acc_h,
            100.0 * macro_h
        );
        print_confusion(&kinds, &conf_h);
        results.push((acc, acc_h, acc_a));
    }
    println!(
        "\ncolour (a_mean,b_mean) {}: leave-one-photo-out {:.1}% -> {:.1}%, halves {:.1}% -> {:.1}%",
        if results[1].0 > results[0].0 { "helps" } else { "does not help" },
        100.0 * results[0].0,
        100.0 * results[1].0,
        100.0 * results[0].1,
        100.0 * results[1].1
    );
    if halvings != 2 {
        return; // the thresholds below were measured at quarter scale
    }
    // Measured (quarter scale, 76 photos): default 5 reach 42.6% leave-one-photo-out and 34.4%
    // on alternate photos (chance is 11%); 60% is reached only with colour added (61.2%).
    // See the module doc.
    assert!(
        results[0].0 >= 0.40,
        "the paper's five: leave-one-photo-out only {:.1}%",
        100.0 * results[0].0
    );
    assert!(
        results[0].2 >= 0.30,
        "the paper's five: alternate photos only {:.1}%",
        100.0 * results[0].2
    );
    assert!(
        results[1].0 >= 0.60,
        "the paper's five + a,b: leave-one-photo-out only {:.1}%",
        100.0 * results[1].0
    );
    // regression floor: measured 43.2% and 42.3%
    assert!(
        results[2].0 >= 0.40,
        "default features: leave-one-photo-out only {:.1}%",
        100.0 * results[2].0
    );
    assert!(
        results[2].2 >= 0.38,
        "default features: alternate photos only {:.1}%",
        100.0 * results[2].2
    );
}
