//! Clustering a pool of chips into exemplars: weighted tag statistics, the FCM fit, snapping
//! the centres to real chips, each exemplar's unknown radius.

use crate::bank::{
    memberships_from_d2, sq_dist, BankError, BankParams, ChipLabels, ChipSource, Exemplar,
    FcmError, FitReport, Tag, TagWeighting, TrainingSet, TAG_SAMPLES,
};
use image::RgbImage;
use ndarray::Array2;
use std::collections::BTreeMap;
/// Running statistics (Welford / Chan) of one VTI value, weighted.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(super) struct Stat {
    pub(super) count: u64,
    pub(super) weight: f64,
    pub(super) mean: f64,
    pub(super) m2: f64,
}

impl Stat {
    pub(super) fn from_value(v: Option<f64>) -> Self {
        match v.filter(|v| v.is_finite()) {
            Some(v) => Self {
                count: 1,
                weight: 1.0,
                mean: v,
                m2: 0.0,
            },
            None => Self::default(),
        }
    }

    /// The statistics of one value standing for `w` chips.
    pub(super) fn weighted(mut self, w: f32) -> Self {
        if self.count > 0 && w != 1.0 {
            self.count = (w.round() as u64).max(1);
            self.weight = f64::from(w);
        }
        self
    }

    pub(super) fn from_tag(t: Option<Tag>) -> Self {
        match t {
            Some(t) if t.count > 0 => Self {
                count: t.count,
                weight: t.count as f64,
                mean: t.mean,
                m2: t.spread * t.spread * t.count as f64,
            },
            _ => Self::default(),
        }
    }

    pub(super) fn tag(&self) -> Option<Tag> {
        (self.count > 0 && self.weight > 0.0).then(|| Tag {
            value: self.mean,
            mean: self.mean,
            spread: (self.m2 / self.weight).max(0.0).sqrt(),
            count: self.count,
        })
    }

    pub(super) fn scaled(mut self, u: f64) -> Self {
        self.weight *= u;
        self.m2 *= u;
        self
    }

    /// Chan et al.'s parallel merge.
    pub(super) fn merge(&mut self, o: &Stat) {
        if o.count == 0 || o.weight <= 0.0 {
            return;
        }
        if self.count == 0 || self.weight <= 0.0 {
            *self = *o;
            return;
        }
        let w = self.weight + o.weight;
        let delta = o.mean - self.mean;
        self.mean += delta * o.weight / w;
        self.m2 += o.m2 + delta * delta * self.weight * o.weight / w;
        self.weight = w;
        self.count += o.count;
    }

    /// Welford's update with one new value of weight 1.
    pub(super) fn push(&mut self, v: f64) {
        self.merge(&Stat::from_value(Some(v)));
    }
}

/// The smallest value whose cumulative weight reaches half the total, of `(value, weight)`
/// pairs (sorted here); `None` when empty.
pub(super) fn weighted_median(vw: &mut [(f64, f64)]) -> Option<f64> {
    vw.sort_by(|a, b| a.0.total_cmp(&b.0));
    let total: f64 = vw.iter().map(|p| p.1).sum();
    let mut acc = 0.0;
    for &(v, w) in vw.iter() {
        acc += w;
        if acc >= total / 2.0 * (1.0 - 1e-12) {
            return Some(v);
        }
    }
    vw.last().map(|p| p.0)
}

/// Share of the weight below the value a censored median falls back on when the median is not
/// reached (more than half the weight lies above every measured value).
pub(super) const CENSORED_FALLBACK_QUANTILE: f64 = 0.9;

/// The weighted median of values of which some are exact (`exact`) and some right-censored
/// (`bounds`: the true value lies above each), by the Kaplan–Meier estimate of their
/// distribution: the least exact value at which the estimated share above falls to one half.
/// Where it never does (most of the weight is censored above every exact value, as on ground
/// whose grip the wheels never tested), the median lies above all that was measured: the
/// estimate is the larger of the [`CENSORED_FALLBACK_QUANTILE`] of all the values, exact and
/// bounds (the tightest lower bound the data give robustly), and `above`, the prior for such
/// ground ([`BankParams::high_grip_friction`]). Without bounds this is [`weighted_median`].
/// `(value, weight)` pairs; sorts `exact`; `None` when both are empty.
pub(super) fn censored_median(
    exact: &mut [(f64, f64)],
    bounds: &[(f64, f64)],
    above: f64,
) -> Option<f64> {
    if bounds.is_empty() {
        return weighted_median(exact);
    }
    // (value, weight, exact); at a tie an exact value comes first, the bound still at risk
    let mut all: Vec<(f64, f64, bool)> = exact
        .iter()
        .map(|&(v, w)| (v, w, true))
        .chain(bounds.iter().map(|&(v, w)| (v, w, false)))
        .filter(|p| p.0.is_finite() && p.1 > 0.0)
        .collect();
    all.sort_by(|a, b| a.0.total_cmp(&b.0).then(b.2.cmp(&a.2)));
    let total: f64 = all.iter().map(|p| p.1).sum();
    if all.is_empty() || total <= 0.0 {
        return None;
    }
    let (mut at_risk, mut survival) = (total, 1.0f64);
    let mut i = 0;
    while i < all.len() {
        let v = all[i].0;
        let (mut events, mut group) = (0.0, 0.0);
        while i < all.len() && all[i].0 == v {
            if all[i].2 {
                events += all[i].1;
            }
            group += all[i].1;
            i += 1;
        }
        if events > 0.0 && at_risk > 0.0 {
            survival *= 1.0 - events / at_risk;
            if survival <= 0.5 + 1e-12 {
                return Some(v);
            }
        }
        at_risk -= group;
    }
    let target = total * CENSORED_FALLBACK_QUANTILE;
    let mut acc = 0.0;
    let mut bound = all.last().map_or(above, |p| p.0);
    for &(v, w, _) in &all {
        acc += w;
        if acc >= target * (1.0 - 1e-12) {
            bound = v;
            break;
        }
    }
    Some(bound.max(above))
}

/// The friction tag of censored values alone (no exact friction): the censored median as its
/// value and mean, the bounds' weighted spread, and a count of 0 (no chip measured it: the
/// training mean, which is the mean of the measured labels, leaves it out).
pub(super) fn bound_tag(bounds: &[(f64, f64)], above: f64) -> Option<Tag> {
    let mut exact: [(f64, f64); 0] = [];
    let value = censored_median(&mut exact, bounds, above)?;
    let w: f64 = bounds.iter().map(|p| p.1).sum();
    let mean = bounds.iter().map(|p| p.0 * p.1).sum::<f64>() / w.max(1e-300);
    let var = bounds
        .iter()
        .map(|p| p.1 * (p.0 - mean).powi(2))
        .sum::<f64>()
        / w.max(1e-300);
    Some(Tag {
        value,
        mean: value,
        spread: var.max(0.0).sqrt(),
        count: 0,
    })
}

/// [`TAG_SAMPLES`] (or fewer, for fewer values) evenly spaced weighted quantiles of sorted
/// `(value, weight)` pairs: a summary of their distribution for later online updates.
pub(super) fn quantile_summary(sorted: &[(f64, f64)]) -> Vec<f32> {
    let n = sorted.len().min(TAG_SAMPLES);
    if n == 0 {
        return Vec::new();
    }
    let total: f64 = sorted.iter().map(|p| p.1).sum();
    let mut out = Vec::with_capacity(n);
    let (mut acc, mut i) = (0.0, 0usize);
    for q in 0..n {
        let target = total * (q as f64 + 0.5) / n as f64;
        while i + 1 < sorted.len() && acc + sorted[i].1 < target {
            acc += sorted[i].1;
            i += 1;
        }
        out.push(sorted[i].0 as f32);
    }
    out
}

/// The median of the recent values, as f64; `None` when empty.
pub(super) fn recent_median(values: &[f32]) -> Option<f64> {
    let mut vw: Vec<(f64, f64)> = values.iter().map(|&v| (f64::from(v), 1.0)).collect();
    weighted_median(&mut vw)
}

/// What one pool item brings to the tags of the exemplar it is assigned.
pub(super) enum ItemLabels<'a> {
    /// A training chip: its labels, its lower bound of friction, its truth class.
    Chip(&'a ChipLabels, Option<f64>, Option<&'a str>),
    /// An old exemplar: its recent values and truth histogram.
    Exemplar(&'a Exemplar),
}

/// Items to cluster: `(n_items, n_features)` features plus a weight, a chip, a source and
/// label statistics per item.
pub(super) struct Pool<'a> {
    pub(super) features: Array2<f32>,
    pub(super) weights: Vec<f32>,
    pub(super) chips: Vec<&'a RgbImage>,
    pub(super) sources: Vec<&'a ChipSource>,
    pub(super) stats: Vec<[Stat; 3]>,
    pub(super) items: Vec<ItemLabels<'a>>,
    /// Per item, the distance within which its own chips lay (0 for a chip; an old
    /// exemplar's radius).
    pub(super) spreads: Vec<f32>,
}

impl<'a> Pool<'a> {
    pub(super) fn new(features: Array2<f32>, capacity: usize) -> Self {
        Pool {
            features,
            weights: Vec::with_capacity(capacity),
            chips: Vec::with_capacity(capacity),
            sources: Vec::with_capacity(capacity),
            stats: Vec::with_capacity(capacity),
            items: Vec::with_capacity(capacity),
            spreads: Vec::with_capacity(capacity),
        }
    }

    pub(super) fn with_training(mut self, t: &'a TrainingSet) -> Self {
        for i in 0..t.len() {
            let (l, w) = (&t.labels[i], t.weight(i));
            self.weights.push(w);
            self.chips.push(&t.chips[i]);
            self.sources.push(&t.sources[i]);
            self.stats.push([
                Stat::from_value(l.resistance).weighted(w),
                Stat::from_value(l.roughness).weighted(w),
                Stat::from_value(l.friction).weighted(w),
            ]);
            let truth = t.truth.get(i).and_then(|c| c.as_deref());
            self.items
                .push(ItemLabels::Chip(l, t.friction_min(i), truth));
            self.spreads.push(0.0);
        }
        self
    }

    pub(super) fn with_exemplar(&mut self, e: &'a Exemplar) {
        self.weights.push(e.n_chips.max(1) as f32);
        self.chips.push(&e.chip);
        self.sources.push(&e.source);
        self.stats.push([
            Stat::from_tag(e.tags.resistance),
            Stat::from_tag(e.tags.roughness),
            Stat::from_tag(e.tags.friction),
        ]);
        self.items.push(ItemLabels::Exemplar(e));
        self.spreads.push(e.radius);
    }
}

/// The outcome of clustering a pool.
pub(super) struct Clustered {
    pub(super) exemplars: Vec<Exemplar>,
    pub(super) threshold: f32,
    pub(super) report: FitReport,
}

/// Per exemplar, what its assigned pool items add up to.
#[derive(Default)]
pub(super) struct Assigned {
    pub(super) stats: [Stat; 3],
    /// `(value, weight)` per VTI
    pub(super) values: [Vec<(f64, f64)>; 3],
    /// `(bound, weight)` of the friction lower bounds (chips without a friction label)
    pub(super) friction_min: Vec<(f64, f64)>,
    /// `(distance, weight)` of the items
    pub(super) dists: Vec<(f32, f32)>,
    /// weighted mean of the items' own spreads
    pub(super) spread_sum: f64,
    pub(super) weight: f64,
    pub(super) truth: BTreeMap<String, u64>,
}

impl Assigned {
    /// Adds pool item `i`, of membership `u` and distance `d` to the exemplar.
    pub(super) fn add(&mut self, pool: &Pool, i: usize, u: f32, d: f32, tw: TagWeighting) {
        let (item, stats, w, spread) = (
            &pool.items[i],
            &pool.stats[i],
            pool.weights[i],
            pool.spreads[i],
        );
        let scale = match tw {
            TagWeighting::Hard => 1.0,
            TagWeighting::Membership => f64::from(u),
        };
        for (s, o) in self.stats.iter_mut().zip(stats) {
            s.merge(&o.scaled(scale));
        }
        match item {
            ItemLabels::Chip(l, bound, truth) => {
                for (vals, v) in self.values.iter_mut().zip(l.to_array()) {
                    if let Some(v) = v.filter(|v| v.is_finite()) {
                        vals.push((v, scale * f64::from(w)));
                    }
                }
                if let Some(b) = bound.filter(|b| b.is_finite() && l.friction.is_none()) {
                    self.friction_min.push((b, scale * f64::from(w)));
                }
                if let Some(t) = truth {
                    *self.truth.entry((*t).to_string()).or_default() += (w.round() as u64).max(1);
                }
            }
            ItemLabels::Exemplar(e) => {
                for (vals, (rec, tag)) in self.values.iter_mut().zip(e.recent.iter().zip(e.tags()))
                {
                    let count = tag.map_or(0, |t| t.count) as f64;
                    if rec.is_empty() || count == 0.0 {
                        continue;
                    }
                    let each = scale * count / rec.len() as f64;
                    vals.extend(rec.iter().map(|&v| (f64::from(v), each)));
                }
                if !e.friction_min.is_empty() {
                    // the exemplar's chips without a friction label stand behind its bounds
                    let behind = e
                        .n_chips
                        .saturating_sub(e.tags.friction.map_or(0, |t| t.count))
                        .max(1);
                    let each = scale * behind as f64 / e.friction_min.len() as f64;
                    self.friction_min
                        .extend(e.friction_min.iter().map(|&v| (f64::from(v), each)));
                }
                for (k, n) in &e.truth {
                    *self.truth.entry(k.clone()).or_default() += n;
                }
            }
        }
        self.dists.push((d, w));
        self.spread_sum += f64::from(spread) * f64::from(w);
        self.weight += f64::from(w);
    }

    /// The tag of VTI `k`: statistics from the merged stats, the value the weighted median.
    pub(super) fn tag(&mut self, k: usize, high_grip: f64) -> (Option<Tag>, Vec<f32>) {
        let bounds: &[(f64, f64)] = if k == 2 { &self.friction_min } else { &[] };
        let Some(mut t) = self.stats[k].tag() else {
            return (bound_tag(bounds, high_grip), Vec::new());
        };
        let vals = &mut self.values[k];
        if let Some(m) = censored_median(vals, bounds, high_grip) {
            t.value = m;
        }
        (Some(t), quantile_summary(vals))
    }

    /// A summary of the friction bounds, as [`Self::tag`]'s of the values.
    pub(super) fn friction_min_summary(&mut self) -> Vec<f32> {
        self.friction_min.sort_by(|a, b| a.0.total_cmp(&b.0));
        quantile_summary(&self.friction_min)
    }
}

/// Chips an exemplar needs before its own radius is trusted; below, the bank's threshold.
pub(super) const MIN_CHIPS_FOR_RADIUS: f64 = 10.0;

pub(super) fn cluster_pool(pool: &Pool, params: &BankParams) -> Result<Clustered, BankError> {
    params.validate()?;
    let (n, nf) = pool.features.dim();
    if n == 0 {
        return Err(BankError::EmptyTrainingSet);
    }
    let nc = params.n_exemplars.min(n);
    let mut p = params.clone();
    p.n_exemplars = nc;
    let fcm_params = linfa::ParamGuard::check(p.fcm_params()).map_err(FcmError::from)?;
    let model = fcm_params.fit_weighted(None, pool.features.view(), Some(&pool.weights))?;
    let x = pool.features.as_standard_layout();
    let xs = x.as_slice().unwrap_or(&[]);
    let rows = || xs.chunks_exact(nf.max(1));

    // Snap each centre to its nearest pool item; merge centres that snap to the same item.
    let mut chosen: Vec<usize> = Vec::with_capacity(nc);
    for c in model.centres().rows() {
        let c = c.to_vec();
        let best = rows()
            .enumerate()
            .map(|(i, r)| (i, sq_dist(r, &c)))
            .fold(
                (0usize, f32::INFINITY),
                |a, b| if b.1 < a.1 { b } else { a },
            )
            .0;
        if !chosen.contains(&best) {
            chosen.push(best);
        }
    }
    let k = chosen.len();
    let ex: Vec<f32> = chosen
        .iter()
        .flat_map(|&i| xs[i * nf..(i + 1) * nf].iter().copied())
        .collect();

    // Memberships from the exemplar positions; assign by highest membership.
    let mut d2 = vec![0.0f32; k];
    let mut u = vec![0.0f32; k];
    let mut assigned: Vec<Assigned> = (0..k).map(|_| Assigned::default()).collect();
    let mut dists: Vec<(f32, f32)> = Vec::with_capacity(n);
    for (i, r) in rows().enumerate().take(n) {
        for (dk, e) in d2.iter_mut().zip(ex.chunks_exact(nf.max(1))) {
            *dk = if nf == 0 { 0.0 } else { sq_dist(r, e) };
        }
        memberships_from_d2(&d2, params.fuzzifier, &mut u);
        let j = u
            .iter()
            .enumerate()
            .fold((0usize, f32::NEG_INFINITY), |a, (j, &v)| {
                if v > a.1 {
                    (j, v)
                } else {
                    a
                }
            })
            .0;
        let w = pool.weights[i];
        let d = d2[j].max(0.0).sqrt();
        dists.push((d, w));
        assigned[j].add(pool, i, u[j], d, params.tag_weighting);
    }
    let threshold = weighted_percentile(&mut dists, params.unknown_floor_percentile);
    let exemplars = chosen
        .iter()
        .zip(assigned.iter_mut())
        .map(|(&i, a)| {
            let high_grip = params.high_grip_friction;
            let (resistance, r0) = a.tag(0, high_grip);
            let (roughness, r1) = a.tag(1, high_grip);
            let (friction, r2) = a.tag(2, high_grip);
            let friction_min = a.friction_min_summary();
            let own = if a.weight >= MIN_CHIPS_FOR_RADIUS {
                params.unknown_scale * weighted_percentile(&mut a.dists, params.unknown_percentile)
            } else {
                threshold
            };
            let carried = if a.weight > 0.0 {
                (a.spread_sum / a.weight) as f32
            } else {
                0.0
            };
            Exemplar {
                features: xs[i * nf..(i + 1) * nf].to_vec(),
                chip: pool.chips[i].clone(),
                tags: crate::vti::Vti {
                    resistance,
                    roughness,
                    friction,
                },
                recent: [r0, r1, r2],
                friction_min,
                source: pool.sources[i].clone(),
                n_chips: a.weight.round() as u64,
                radius: own.max(carried).max(threshold),
                truth: std::mem::take(&mut a.truth),
            }
        })
        .collect();
    Ok(Clustered {
        exemplars,
        threshold,
        report: FitReport {
            n_iterations: model.n_iterations(),
            converged: model.converged(),
            objective: model.objective(),
            n_clusters: nc,
            n_exemplars: k,
        },
    })
}

/// Smallest `d` whose cumulative weight reaches `p`% of the total (nearest rank for unit
/// weights). Sorts `dw` (`(distance, weight)`).
pub(super) fn weighted_percentile(dw: &mut [(f32, f32)], p: f64) -> f32 {
    dw.sort_by(|a, b| a.0.total_cmp(&b.0));
    let total: f64 = dw.iter().map(|&(_, w)| f64::from(w)).sum();
    let target = total * p / 100.0;
    let mut acc = 0.0f64;
    for &(d, w) in dw.iter() {
        acc += f64::from(w);
        if acc >= target * (1.0 - 1e-12) {
            return d;
        }
    }
    dw.last().map_or(0.0, |&(d, _)| d)
}
