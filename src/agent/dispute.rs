//! Disputed exemplars: for each exemplar, the recent error between its tags and the labels its
//! chips get in this drive. An exemplar whose recent error exceeds what its tags' own spread
//! allows is *disputed*: its appearance is familiar, but the ground under it behaves otherwise.
//! It is re-tagged at once from this drive's labels, and its chips are reported unknown
//! (reason `disputed`, low confidence) until new labels confirm the new tags.
//!
//! Pure bookkeeping over values: the agent feeds it each labelled chip of a known exemplar and
//! applies what it returns to the bank and to the predictions.

use crate::bank::{Exemplar, Tag};
use crate::vti::{relative_error, Vti, VtiKind};
use std::collections::VecDeque;

/// Errors kept per exemplar and value: the dispute is decided on their median.
pub const DISPUTE_WINDOW: usize = 8;
/// Labels an exemplar's value needs (in the window) before it can be disputed or confirmed.
pub const DISPUTE_MIN_LABELS: usize = 3;
/// The least recent error that disputes a tag (the contract's relative error), however narrow
/// its spread, per value (resistance, roughness, friction): labels scatter about their
/// ground's value by about half this much. Roughness comes from the one IMU, whose chips mix
/// the ground under both sides (median label error 25 % against the simulator's truth on
/// mixed drives, against 1 % for resistance and friction), so it needs more to be disputed.
pub const DISPUTE_FLOOR: [f64; 3] = [0.3, 0.5, 0.3];
/// A tag is disputed when the recent median error exceeds this many times the error its own
/// spread implies for a chip of its ground ...
pub const DISPUTE_SPREAD_FACTOR: f64 = 2.0;
/// ... and always past this error, however wide its spread (a median error of 0.6 is a
/// value off by a factor of 1.9: a tag of mixed ground is no reason to trust it that far),
/// per value as [`DISPUTE_FLOOR`].
pub const DISPUTE_CEILING: [f64; 3] = [0.6, 0.8, 0.6];
/// Labels of this drive kept per exemplar and value for a re-tag.
pub const RETAG_LABELS: usize = 64;

/// The error a chip of a tag's ground is expected to have against the tag's value: the mean
/// absolute deviation of a normal spread (0.8 σ), relative to the value.
pub fn expected_error(t: &Tag) -> f64 {
    0.8 * t.spread / t.value.abs().max(1e-9)
}

/// The recent error that disputes tag `t` of value `kind`.
pub fn allowed_error(t: &Tag, kind: VtiKind) -> f64 {
    let k = kind as usize;
    (DISPUTE_SPREAD_FACTOR * expected_error(t)).clamp(DISPUTE_FLOOR[k], DISPUTE_CEILING[k])
}

/// The error of a tag's value against a lower bound: none when the value is above the bound.
fn bound_error(value: f64, bound: f64) -> f64 {
    if value >= bound {
        0.0
    } else {
        relative_error(value, bound)
    }
}

/// One exemplar's record in this drive.
#[derive(Debug, Clone, Default)]
struct Record {
    /// Recent errors per value, against the tags as they were when each label came.
    errors: [VecDeque<f64>; 3],
    /// This drive's labels per value, and friction's lower bounds.
    labels: [Vec<f64>; 3],
    bounds: Vec<f64>,
    /// Values re-tagged whose new tags the labels have not confirmed yet: the exemplar is
    /// disputed while any is.
    pending: [bool; 3],
    disputed: bool,
    /// The last median error over the allowed one, of the worst value (for the confidence).
    excess: f64,
}

/// What the agent should do after a label.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Verdict {
    /// The values to re-tag from this drive's labels, with those labels (and for friction
    /// the bounds).
    pub retag: Vec<(VtiKind, Vec<f64>, Vec<f64>)>,
    /// Whether the exemplar became disputed with this label.
    pub disputed_now: bool,
    /// Whether its new tags were confirmed with this label.
    pub confirmed_now: bool,
}

/// Every exemplar's record; indices follow the bank's exemplars (cleared when a refit
/// renumbers them).
#[derive(Debug, Clone, Default)]
pub struct Disputes {
    records: Vec<Record>,
}

impl Disputes {
    /// Forgets everything (the exemplars were renumbered).
    pub fn clear(&mut self) {
        self.records.clear();
    }

    /// Whether exemplar `j` is disputed.
    pub fn is_disputed(&self, j: usize) -> bool {
        self.records.get(j).is_some_and(|r| r.disputed)
    }

    /// How far a disputed exemplar's error exceeds what its tags allow (≥ 1), else 1.
    pub fn excess(&self, j: usize) -> f64 {
        self.records
            .get(j)
            .filter(|r| r.disputed)
            .map_or(1.0, |r| r.excess.max(1.0))
    }

    /// Exemplars disputed now.
    pub fn n_disputed(&self) -> usize {
        self.records.iter().filter(|r| r.disputed).count()
    }

    /// A labelled chip of exemplar `j` (`e` as it is now, before learning from the chip):
    /// `labels` measured, `bound` friction's lower bound where it was not measured.
    pub fn observe(
        &mut self,
        j: usize,
        e: &Exemplar,
        labels: &Vti<Option<f64>>,
        bound: Option<f64>,
    ) -> Verdict {
        if self.records.len() <= j {
            self.records.resize_with(j + 1, Record::default);
        }
        let r = &mut self.records[j];
        let tags = e.tags();
        for (k, m) in labels.to_array().into_iter().enumerate() {
            let Some(m) = m.filter(|m| m.is_finite()) else {
                continue;
            };
            push_capped(&mut r.labels[k], m, RETAG_LABELS);
            if let Some(t) = tags[k] {
                push_window(&mut r.errors[k], relative_error(t.value, m));
            }
        }
        if let Some(b) = bound.filter(|b| b.is_finite() && labels.friction.is_none()) {
            push_capped(&mut r.bounds, b, RETAG_LABELS);
            if let Some(t) = tags[2] {
                push_window(&mut r.errors[2], bound_error(t.value, b));
            }
        }
        // per value: Some(median error / allowed) once the window holds enough labels
        let ratio: [Option<f64>; 3] = std::array::from_fn(|k| {
            let t = tags[k]?;
            (r.errors[k].len() >= DISPUTE_MIN_LABELS)
                .then(|| median(&r.errors[k]) / allowed_error(&t, VtiKind::ALL[k]))
        });
        let worst = ratio.iter().flatten().fold(0.0f64, |a, &b| a.max(b));
        let mut v = Verdict::default();
        let over: Vec<usize> = (0..3)
            .filter(|&k| ratio[k].is_some_and(|x| x > 1.0))
            .collect();
        if !over.is_empty() {
            // the tags disagree with the ground: take this drive's labels at once
            v.disputed_now = !r.disputed;
            r.disputed = true;
            r.excess = worst;
            for &k in &over {
                let kind = VtiKind::ALL[k];
                let bounds = if k == 2 { r.bounds.clone() } else { Vec::new() };
                v.retag.push((kind, r.labels[k].clone(), bounds));
                // the new tags are judged on the labels that come after them
                r.errors[k].clear();
            }
            for &k in &over {
                r.pending[k] = true;
            }
        } else if r.disputed {
            // a re-tagged value is confirmed once a full enough window lies within what it
            // allows; a value whose tag is gone has nothing left to confirm
            for k in 0..3 {
                if tags[k].is_none() || ratio[k].is_some() {
                    r.pending[k] = false;
                }
            }
            if !r.pending.iter().any(|&p| p) {
                r.disputed = false;
                r.excess = 1.0;
                v.confirmed_now = true;
            }
        }
        v
    }
}

fn push_capped(v: &mut Vec<f64>, x: f64, cap: usize) {
    if v.len() >= cap {
        v.remove(0);
    }
    v.push(x);
}

fn push_window(w: &mut VecDeque<f64>, x: f64) {
    if w.len() >= DISPUTE_WINDOW {
        w.pop_front();
    }
    w.push_back(x);
}

fn median(w: &VecDeque<f64>) -> f64 {
    let v: Vec<f64> = w.iter().copied().collect();
    crate::vti::stats::median(&v).unwrap_or(0.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bank::ChipSource;
    use image::RgbImage;

    fn tag(value: f64, spread: f64) -> Tag {
        Tag {
            value,
            mean: value,
            spread,
            count: 50,
        }
    }

    fn exemplar(resistance: f64, friction: f64) -> Exemplar {
        Exemplar {
            features: vec![0.0; 3],
            chip: RgbImage::new(1, 1),
            tags: crate::vti::Vti {
                resistance: Some(tag(resistance, 0.1 * resistance)),
                roughness: None,
                friction: Some(tag(friction, 0.05 * friction)),
            },
            recent: Default::default(),
            friction_min: Vec::new(),
            source: ChipSource::default(),
            n_chips: 50,
            radius: 1.0,
            truth: Default::default(),
        }
    }

    fn labels(resistance: f64) -> Vti<Option<f64>> {
        Vti {
            resistance: Some(resistance),
            roughness: None,
            friction: None,
        }
    }

    #[test]
    fn allowed_error_from_the_spread_by_hand() {
        let r = VtiKind::Resistance;
        // spread 0.01 of 0.05: 0.8 · 0.01 / 0.05 = 0.16 expected; twice that
        assert!((allowed_error(&tag(0.05, 0.01), r) - 0.32).abs() < 1e-12);
        // a wide spread is held to the ceiling
        assert_eq!(allowed_error(&tag(0.05, 0.1), r), DISPUTE_CEILING[0]);
        // a narrow tag is held to the floor, higher for roughness
        assert_eq!(allowed_error(&tag(0.05, 0.001), r), DISPUTE_FLOOR[0]);
        assert_eq!(allowed_error(&tag(1.0, 0.001), VtiKind::Roughness), 0.5);
        assert_eq!(bound_error(0.8, 0.6), 0.0);
        assert!((bound_error(0.3, 0.6) - relative_error(0.3, 0.6)).abs() < 1e-12);
    }

    #[test]
    fn labels_that_agree_never_dispute() {
        let e = exemplar(0.05, 0.6);
        let mut d = Disputes::default();
        for i in 0..40 {
            let v = d.observe(3, &e, &labels(0.05 * (1.0 + 0.1 * f64::from(i % 3))), None);
            assert_eq!(v, Verdict::default());
        }
        assert!(!d.is_disputed(3));
    }

    #[test]
    fn disagreeing_labels_dispute_retag_then_confirm() {
        // tagged 0.05 (asphalt-like grass), the ground is sand: 0.2
        let mut e = exemplar(0.05, 0.6);
        let mut d = Disputes::default();
        let mut disputed_at = None;
        for i in 0..DISPUTE_MIN_LABELS {
            let v = d.observe(0, &e, &labels(0.2), None);
            if v.disputed_now {
                disputed_at = Some(i);
                assert_eq!(v.retag.len(), 1);
                let (kind, values, _) = &v.retag[0];
                assert_eq!(*kind, VtiKind::Resistance);
                assert_eq!(values.len(), i + 1);
                // the agent re-tags the bank; here, by hand
                e.tags.resistance = Some(tag(0.2, 0.02));
            }
        }
        // relative error of 0.05 against 0.2 is 1.2 > the floor: disputed on the fifth label
        assert_eq!(disputed_at, Some(DISPUTE_MIN_LABELS - 1));
        assert!(d.is_disputed(0));
        assert!(d.excess(0) > 1.0);
        // labels that agree with the new tag confirm it after a window's worth
        let mut confirmed = None;
        for i in 0..DISPUTE_MIN_LABELS {
            if d.observe(0, &e, &labels(0.2), None).confirmed_now {
                confirmed = Some(i);
            }
        }
        assert_eq!(confirmed, Some(DISPUTE_MIN_LABELS - 1));
        assert!(!d.is_disputed(0));
        assert_eq!(d.n_disputed(), 0);
    }

    #[test]
    fn friction_bounds_above_the_tag_dispute_it() {
        // tagged 0.3, but the wheels pulled without slipping: μ ≥ 0.6
        let e = exemplar(0.05, 0.3);
        let mut d = Disputes::default();
        let mut retag = None;
        for _ in 0..DISPUTE_MIN_LABELS {
            let v = d.observe(1, &e, &labels(0.05), Some(0.6));
            if !v.retag.is_empty() {
                retag = Some(v.retag);
            }
        }
        let retag = retag.expect("disputed");
        assert_eq!(retag[0].0, VtiKind::Friction);
        assert!(retag[0].1.is_empty(), "no friction measured");
        assert_eq!(retag[0].2, vec![0.6; DISPUTE_MIN_LABELS]);
        // bounds below the tag say nothing against it
        let mut d = Disputes::default();
        for _ in 0..20 {
            assert!(d.observe(1, &e, &labels(0.05), Some(0.2)).retag.is_empty());
        }
    }
}
