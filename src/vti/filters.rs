//! Plain filters over series on one uniform clock (contract section 3): resampling raw
//! readings onto the clock, wheel-speed spike removal, Hamming smoothing, a derivative filter
//! and a Hamming-weighted standard deviation.
//!
//! A missing sample is `None` everywhere. Every output at index `i` is computed directly from
//! the inputs inside its window around `i` (no running sums, no state carried along the
//! series), so a block computed with margins at least as wide as the support gives bit-for-bit
//! the same values as the same range computed over the whole series. The streaming processor
//! relies on this.
//!
//! Windows are centred: a `window_len` of N uses the N samples `i - N/2 ..= i + N/2`. An even
//! `window_len` is rounded up to the next odd number; 0 counts as 1. Samples past either end
//! of the slice count as missing.

use serde::{Deserialize, Serialize};

/// A uniform clock: sample `i` is at `t0_ns + i * dt_ns` (log time, nanoseconds).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Clock {
    /// Time of sample 0 (ns).
    pub t0_ns: i64,
    /// Spacing (ns); 10_000_000 for the 100 Hz default. A clock with `dt_ns <= 0` yields no
    /// values.
    pub dt_ns: i64,
    /// Number of samples.
    pub len: usize,
}

impl Clock {
    /// Time of sample `i` (ns), saturating at the ends of `i64`.
    pub fn time_ns(&self, i: usize) -> i64 {
        let i = i64::try_from(i).unwrap_or(i64::MAX);
        self.t0_ns.saturating_add(self.dt_ns.saturating_mul(i))
    }

    /// Spacing in seconds.
    pub fn dt_s(&self) -> f64 {
        self.dt_ns as f64 * 1e-9
    }
}

/// Normalising constant of the robust σ estimate: σ ≈ 1.4826 · MAD for Gaussian noise.
pub const MAD_TO_SIGMA: f64 = 1.4826;

/// Floor of the robust σ in [`remove_spikes`]: `σ ≥ SPIKE_SIGMA_FLOOR · (1 + |median|)`.
/// It keeps a flat (or quantised) signal, whose MAD is 0, from flagging every tiny wiggle.
pub const SPIKE_SIGMA_FLOOR: f64 = 1e-3;

/// Seconds to whole nanoseconds; NaN and negative become 0, huge values saturate.
pub(crate) fn seconds_to_ns(s: f64) -> i64 {
    if s.is_nan() || s <= 0.0 {
        0
    } else {
        (s * 1e9).round() as i64
    }
}

/// The finite readings with strictly increasing times, as `(t_ns, value)`. A reading whose
/// time does not move forward is dropped (the first one at a time is kept).
fn clean_samples(t_ns: &[i64], v: &[f64]) -> Vec<(i64, f64)> {
    let mut out: Vec<(i64, f64)> = Vec::with_capacity(t_ns.len().min(v.len()));
    for (&t, &x) in t_ns.iter().zip(v) {
        if !x.is_finite() {
            continue;
        }
        if out.last().is_some_and(|&(tl, _)| t <= tl) {
            continue;
        }
        out.push((t, x));
    }
    out
}

/// How a grid time relates to the raw samples around it.
enum Bracket {
    /// A raw sample lies exactly on the grid time.
    Exact(f64),
    /// Raw samples `(t_a, v_a)` before and `(t_b, v_b)` after, at most `max_gap` apart.
    Between((i64, f64), (i64, f64)),
    /// Outside the data or across a gap longer than `max_gap`.
    Missing,
}

/// Walks the grid of `clock` over `pts` and calls `f` with each grid time's bracket.
fn for_each_bracket(
    pts: &[(i64, f64)],
    clock: &Clock,
    max_gap_ns: i64,
    mut f: impl FnMut(usize, i64, Bracket),
) {
    let mut b = 0usize; // first raw sample with time >= grid time
    for i in 0..clock.len {
        let t = clock.time_ns(i);
        while pts.get(b).is_some_and(|&(tb, _)| tb < t) {
            b += 1;
        }
        let bracket = match (b.checked_sub(1).and_then(|a| pts.get(a)), pts.get(b)) {
            (_, Some(&(tb, vb))) if tb == t => Bracket::Exact(vb),
            (Some(&pa), Some(&pb)) if pb.0.saturating_sub(pa.0) <= max_gap_ns => {
                Bracket::Between(pa, pb)
            }
            _ => Bracket::Missing,
        };
        f(i, t, bracket);
    }
}

/// Linear interpolation of raw readings `(t_ns[k], v[k])` onto `clock`.
///
/// Raw readings that are NaN or infinite are dropped first, so they are bridged like any other
/// missing reading. Readings must come in time order; one whose time does not move forward is
/// dropped. A grid sample that falls exactly on a raw reading takes its value; one between two
/// raw readings more than `max_gap_s` apart (or before the first / after the last reading)
/// stays `None`. A gap of exactly `max_gap_s` is bridged.
///
/// `t_ns`: `(n_raw,)`, `v`: `(n_raw,)` (extra entries of the longer slice are ignored);
/// output: `(clock.len,)`.
pub fn resample(t_ns: &[i64], v: &[f64], clock: &Clock, max_gap_s: f64) -> Vec<Option<f64>> {
    let mut out = vec![None; clock.len];
    if clock.dt_ns <= 0 {
        return out;
    }
    let pts = clean_samples(t_ns, v);
    for_each_bracket(&pts, clock, seconds_to_ns(max_gap_s), |i, t, br| {
        let value = match br {
            Bracket::Exact(x) => Some(x),
            Bracket::Between((ta, va), (tb, vb)) => {
                let f = (t - ta) as f64 / (tb - ta) as f64;
                Some(va + (vb - va) * f)
            }
            Bracket::Missing => None,
        };
        if let Some(o) = out.get_mut(i) {
            *o = value;
        }
    });
    out
}

/// Like [`resample`], but each grid sample takes the value of the nearer raw reading (the
/// earlier one on a tie) instead of interpolating. Same gap rule.
///
/// This is what a standard deviation wants: interpolating halfway between two independent
/// noise samples halves their variance, so [`resample`] would bias a disturbance estimate
/// low whenever the sensor's samples do not sit on the grid.
pub fn resample_nearest(
    t_ns: &[i64],
    v: &[f64],
    clock: &Clock,
    max_gap_s: f64,
) -> Vec<Option<f64>> {
    let mut out = vec![None; clock.len];
    if clock.dt_ns <= 0 {
        return out;
    }
    let pts = clean_samples(t_ns, v);
    for_each_bracket(&pts, clock, seconds_to_ns(max_gap_s), |i, t, br| {
        let value = match br {
            Bracket::Exact(x) => Some(x),
            Bracket::Between((ta, va), (tb, vb)) => Some(if t - ta <= tb - t { va } else { vb }),
            Bracket::Missing => None,
        };
        if let Some(o) = out.get_mut(i) {
            *o = value;
        }
    });
    out
}

/// Median of `buf` (reordered in place); the mean of the two middle values for an even count.
fn median_in_place(buf: &mut [f64]) -> Option<f64> {
    if buf.is_empty() {
        return None;
    }
    // Selection, not a full sort: O(n) per window.
    let n = buf.len();
    let (below, hi, _) = buf.select_nth_unstable_by(n / 2, f64::total_cmp);
    let hi = *hi;
    if n % 2 == 1 {
        Some(hi)
    } else {
        // The lower middle is the largest of the elements below the upper middle.
        let lo = below.iter().copied().max_by(f64::total_cmp)?;
        Some(0.5 * (lo + hi))
    }
}

/// Removes spikes: a present sample more than `n_sigma` σ away from the median of the present
/// samples in `i - half_window ..= i + half_window` (itself included) is set to `None`.
///
/// σ is the robust estimate `1.4826 · MAD` over the same window (MAD = median absolute
/// deviation from that median), floored at `SPIKE_SIGMA_FLOOR · (1 + |median|)`. A window with
/// fewer than 3 present samples is left alone. Removed samples become `None` (not the median)
/// so that the smoothing after it simply renormalises over the remaining samples. All
/// medians are taken over the input as given, so removing one spike never changes the
/// decision at its neighbours. Returns the number of samples removed.
///
/// `x`: `(n,)`, modified in place.
pub fn remove_spikes(x: &mut [Option<f64>], half_window: usize, n_sigma: f64) -> usize {
    let orig = x.to_vec();
    let n = orig.len();
    let mut removed = 0;
    let mut buf: Vec<f64> = Vec::with_capacity(2 * half_window + 1);
    for (i, xi) in x.iter_mut().enumerate() {
        let Some(value) = orig.get(i).copied().flatten() else {
            continue;
        };
        let lo = i.saturating_sub(half_window);
        let hi = i.saturating_add(half_window).min(n.saturating_sub(1));
        buf.clear();
        buf.extend(orig.get(lo..=hi).unwrap_or(&[]).iter().flatten().copied());
        if buf.len() < 3 {
            continue;
        }
        let Some(med) = median_in_place(&mut buf) else {
            continue;
        };
        for b in buf.iter_mut() {
            *b = (*b - med).abs();
        }
        let Some(mad) = median_in_place(&mut buf) else {
            continue;
        };
        let sigma = (MAD_TO_SIGMA * mad).max(SPIKE_SIGMA_FLOOR * (1.0 + med.abs()));
        if (value - med).abs() > n_sigma * sigma {
            *xi = None;
            removed += 1;
        }
    }
    removed
}

/// The odd window length actually used for a requested `window_len`.
pub fn odd_window_len(window_len: usize) -> usize {
    window_len.max(1) | 1
}

/// Hamming weights `w_k = 0.54 − 0.46 · cos(2π k / (N − 1))`, `k = 0..N`, for the odd
/// `N = odd_window_len(window_len)`; `[1.0]` for N = 1. Output `(N,)`.
pub fn hamming_window(window_len: usize) -> Vec<f64> {
    let n = odd_window_len(window_len);
    if n == 1 {
        return vec![1.0];
    }
    let denom = (n - 1) as f64;
    (0..n)
        .map(|k| 0.54 - 0.46 * (2.0 * std::f64::consts::PI * k as f64 / denom).cos())
        .collect()
}

/// Calls `f(weight, value)` for the present samples of the window centred on `i`.
fn for_window(x: &[Option<f64>], i: usize, weights: &[f64], mut f: impl FnMut(usize, f64, f64)) {
    let half = weights.len() / 2;
    for (k, &w) in weights.iter().enumerate() {
        let Some(j) = (i + k).checked_sub(half) else {
            continue;
        };
        if let Some(Some(v)) = x.get(j) {
            f(k, w, *v);
        }
    }
}

/// Weighted sums of the present samples in the window at `i`: `(V1 = Σw, Σw·x)`.
fn weighted_sums(x: &[Option<f64>], i: usize, weights: &[f64]) -> (f64, f64) {
    let (mut sw, mut swx) = (0.0, 0.0);
    for_window(x, i, weights, |_, w, v| {
        sw += w;
        swx += w * v;
    });
    (sw, swx)
}

/// Normalised Hamming-weighted mean: `y_i = Σ w_k x_{i+k−N/2} / Σ w_k` over the present
/// samples of the window only. `None` where the present weight is below half the window's
/// total weight.
///
/// `x`: `(n,)`, output `(n,)`.
pub fn hamming_smooth(x: &[Option<f64>], window_len: usize) -> Vec<Option<f64>> {
    let weights = hamming_window(window_len);
    let total: f64 = weights.iter().sum();
    (0..x.len())
        .map(|i| {
            let (sw, swx) = weighted_sums(x, i, &weights);
            (sw > 0.0 && sw >= 0.5 * total).then(|| swx / sw)
        })
        .collect()
}

/// Hamming-weighted standard deviation over the window centred on each sample:
/// `m = Σ w x / V1`, `var = Σ w (x − m)² / (V1 − V2 / V1)` with `V1 = Σ w`, `V2 = Σ w²` over
/// the present samples (the unbiased estimate for reliability weights, i.e. the
/// effective-sample-size correction `n_eff = V1² / V2`), `y = √var`. `None` where the present
/// weight is below half the total or fewer than 2 samples are present.
///
/// `x`: `(n,)`, output `(n,)`.
pub fn hamming_std(x: &[Option<f64>], window_len: usize) -> Vec<Option<f64>> {
    let weights = hamming_window(window_len);
    let total: f64 = weights.iter().sum();
    (0..x.len())
        .map(|i| {
            let (v1, swx) = weighted_sums(x, i, &weights);
            if v1 <= 0.0 || v1 < 0.5 * total {
                return None;
            }
            let m = swx / v1;
            let (mut v2, mut ss) = (0.0, 0.0);
            for_window(x, i, &weights, |_, w, v| {
                v2 += w * w;
                ss += w * (v - m) * (v - m);
            });
            let denom = v1 - v2 / v1;
            (denom > 0.0).then(|| (ss / denom).max(0.0).sqrt())
        })
        .collect()
}

/// Derivative filter: the least-squares slope of a straight line fitted to the present
/// samples of the window centred on each sample, with sample times `t_k = (k − N/2) · dt_s`:
/// `slope = Σ (t − t̄)(x − x̄) / Σ (t − t̄)²`. It is exact on a straight line and averages
/// noise over the whole window. `None` where fewer than half the window's samples
/// (`⌈N/2⌉`) are present.
///
/// `x`: `(n,)`, output `(n,)`, in units of x per second.
pub fn derivative(x: &[Option<f64>], window_len: usize, dt_s: f64) -> Vec<Option<f64>> {
    let n_win = odd_window_len(window_len);
    let half = n_win / 2;
    let ones = vec![1.0; n_win];
    let need = n_win.div_ceil(2).max(2);
    (0..x.len())
        .map(|i| {
            let (mut cnt, mut st, mut sx) = (0usize, 0.0, 0.0);
            for_window(x, i, &ones, |k, _, v| {
                cnt += 1;
                st += (k as f64 - half as f64) * dt_s;
                sx += v;
            });
            if cnt < need {
                return None;
            }
            let (tm, xm) = (st / cnt as f64, sx / cnt as f64);
            let (mut stt, mut stx) = (0.0, 0.0);
            for_window(x, i, &ones, |k, _, v| {
                let dt = (k as f64 - half as f64) * dt_s - tm;
                stt += dt * dt;
                stx += dt * (v - xm);
            });
            (stt > 0.0).then(|| stx / stt)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_xoshiro::Xoshiro256PlusPlus;

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol
    }

    fn gauss(rng: &mut Xoshiro256PlusPlus) -> f64 {
        let u1: f64 = rng.gen_range(1e-12..1.0);
        let u2: f64 = rng.gen();
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }

    #[test]
    fn clock_times() {
        let c = Clock {
            t0_ns: 5,
            dt_ns: 10,
            len: 3,
        };
        assert_eq!(c.time_ns(2), 25);
        assert!(close(c.dt_s(), 1e-8, 1e-20));
    }

    #[test]
    fn resample_interpolates_linearly() {
        // raw: (0 ns, 1.0), (100 ns, 3.0), (200 ns, 2.0); grid every 50 ns from -50
        let clock = Clock {
            t0_ns: -50,
            dt_ns: 50,
            len: 7,
        };
        let out = resample(&[0, 100, 200], &[1.0, 3.0, 2.0], &clock, 1.0);
        let want = [
            None,
            Some(1.0),
            Some(2.0),
            Some(3.0),
            Some(2.5),
            Some(2.0),
            None,
        ];
        assert_eq!(out.len(), want.len());
        for (o, w) in out.iter().zip(want) {
            match (o, w) {
                (Some(a), Some(b)) => assert!(close(*a, b, 1e-12), "{a} vs {b}"),
                (None, None) => {}
                _ => panic!("{out:?}"),
            }
        }
        // an uneven fraction: t = 30 between (0, 1) and (100, 3) -> 1 + 2 * 0.3
        let c2 = Clock {
            t0_ns: 30,
            dt_ns: 1000,
            len: 1,
        };
        let o2 = resample(&[0, 100], &[1.0, 3.0], &c2, 1.0);
        assert!(close(o2[0].unwrap(), 1.6, 1e-12));
    }

    #[test]
    fn resample_gap_rule() {
        let ms = 1_000_000i64;
        let clock = Clock {
            t0_ns: 0,
            dt_ns: 10 * ms,
            len: 60,
        };
        // samples at 0, 100 ms, then a 0.15 s gap to 250 ms, then a 0.3 s gap to 550 ms
        let t = [0, 100 * ms, 250 * ms, 550 * ms];
        let v = [0.0, 1.0, 2.5, 5.5];
        let out = resample(&t, &v, &clock, 0.2);
        // across the 0.15 s gap: bridged, value = t in units of 100 ms (a straight line)
        for (i, o) in out.iter().enumerate().take(26) {
            assert!(close(o.unwrap(), i as f64 * 0.1, 1e-9), "i={i}: {o:?}");
        }
        // inside the 0.3 s gap: missing; at the sample at 550 ms: present
        for o in &out[26..55] {
            assert!(o.is_none());
        }
        assert!(close(out[55].unwrap(), 5.5, 1e-12));
        assert!(out[56..].iter().all(Option::is_none));
        // exactly max_gap is bridged
        let c2 = Clock {
            t0_ns: 100 * ms,
            dt_ns: 10 * ms,
            len: 1,
        };
        assert!(resample(&[0, 200 * ms], &[0.0, 2.0], &c2, 0.2)[0].is_some());
    }

    #[test]
    fn resample_drops_nonfinite_and_bridges_short_gaps_only() {
        let ms = 1_000_000i64;
        let clock = Clock {
            t0_ns: 0,
            dt_ns: 10 * ms,
            len: 41,
        };
        let t: Vec<i64> = (0..9).map(|k| k * 50 * ms).collect();
        let line: Vec<f64> = (0..9).map(|k| k as f64).collect();
        let all_on_line = |v: &[f64]| {
            let out = resample(&t, v, &clock, 0.2);
            out.iter()
                .enumerate()
                .all(|(i, o)| o.is_some_and(|o| close(o, i as f64 / 5.0, 1e-9)))
        };
        // a NaN at 100 ms: 50 -> 150 ms bridged
        let mut v = line.clone();
        v[2] = f64::NAN;
        assert!(all_on_line(&v));
        // 150 and 200 ms infinite: 100 -> 250 ms (0.15 s) bridged
        let mut v = line.clone();
        v[3] = f64::INFINITY;
        v[4] = f64::NEG_INFINITY;
        assert!(all_on_line(&v));
        // also 250 ms NaN: 100 -> 300 ms = exactly 0.2 s, still bridged
        v[5] = f64::NAN;
        assert!(all_on_line(&v));
        // also 300 ms: 100 -> 350 ms = 0.25 s, not bridged
        v[6] = f64::NAN;
        let out = resample(&t, &v, &clock, 0.2);
        assert!(out[11..35].iter().all(Option::is_none));
        assert!(out[10].is_some() && out[35].is_some());
    }

    #[test]
    fn resample_nearest_picks_nearer_sample() {
        let clock = Clock {
            t0_ns: 0,
            dt_ns: 10,
            len: 4,
        };
        let out = resample_nearest(&[2, 17, 26], &[1.0, 2.0, 3.0], &clock, 1.0);
        // t=0 before data; t=10: 8 vs 7 away -> 2.0; t=20: 3 vs 6 -> 2.0; t=30 after data
        assert_eq!(out, vec![None, Some(2.0), Some(2.0), None]);
    }

    #[test]
    fn remove_spikes_hand_example() {
        let mut x = vec![
            Some(1.0),
            Some(1.0),
            Some(1.0),
            Some(10.0),
            Some(1.0),
            None,
            Some(1.0),
        ];
        // at i = 3: window all, median 1, MAD 0 -> σ = 1e-3 * 2, |10 - 1| > 5σ -> removed
        let n = remove_spikes(&mut x, 3, 5.0);
        assert_eq!(n, 1);
        assert_eq!(x[3], None);
        assert_eq!(x[5], None);
        assert!(x
            .iter()
            .enumerate()
            .all(|(i, v)| i == 3 || i == 5 || *v == Some(1.0)));
    }

    #[test]
    fn remove_spikes_removes_10_sigma_spike_and_keeps_ramp() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(7);
        let sigma = 0.1;
        let mut x: Vec<Option<f64>> = (0..400)
            .map(|_| Some(5.0 + sigma * gauss(&mut rng)))
            .collect();
        let clean = x.clone();
        x[200] = Some(5.0 + 10.0 * sigma);
        let n = remove_spikes(&mut x, 25, 5.0);
        assert_eq!(n, 1);
        assert_eq!(x[200], None);
        for (i, (a, b)) in x.iter().zip(&clean).enumerate() {
            if i != 200 {
                assert_eq!(a, b);
            }
        }
        // a ramp (and a steep one, and a step) stays exactly as it is
        for slope in [0.01, 1.0, 100.0] {
            let mut r: Vec<Option<f64>> = (0..300).map(|i| Some(slope * i as f64)).collect();
            let before = r.clone();
            assert_eq!(remove_spikes(&mut r, 25, 5.0), 0);
            assert_eq!(r, before);
        }
        let mut step: Vec<Option<f64>> = (0..100)
            .map(|i| Some(if i < 50 { 0.0 } else { 3.0 }))
            .collect();
        let before = step.clone();
        assert_eq!(remove_spikes(&mut step, 10, 5.0), 0);
        assert_eq!(step, before);
    }

    #[test]
    fn hamming_window_formula() {
        let w = hamming_window(5);
        let want = [0.08, 0.54, 1.0, 0.54, 0.08];
        for (a, b) in w.iter().zip(want) {
            assert!(close(*a, b, 1e-12));
        }
        assert_eq!(hamming_window(50).len(), 51);
        assert_eq!(hamming_window(0), vec![1.0]);
    }

    #[test]
    fn hamming_smooth_matches_written_formula() {
        // weights 0.08 0.54 1 0.54 0.08 (total 2.24)
        let x = vec![Some(1.0), Some(2.0), None, Some(4.0), Some(8.0), Some(16.0)];
        let y = hamming_smooth(&x, 5);
        // i=0: present k: x0 (w 1), x1 (0.54) [x2 None]; weight 1.54 >= 1.12
        let y0 = (1.0 * 1.0 + 0.54 * 2.0) / 1.54;
        // i=2: x0 .08, x1 .54, x3 .54, x4 .08 -> weight 1.24 >= 1.12
        let y2 = (0.08 * 1.0 + 0.54 * 2.0 + 0.54 * 4.0 + 0.08 * 8.0) / 1.24;
        // i=3: x1 .08, x3 1, x4 .54, x5 .08
        let y3 = (0.08 * 2.0 + 4.0 + 0.54 * 8.0 + 0.08 * 16.0) / 1.7;
        // i=5: x3 .08, x4 .54, x5 1 -> 1.62
        let y5 = (0.08 * 4.0 + 0.54 * 8.0 + 16.0) / 1.62;
        assert!(close(y[0].unwrap(), y0, 1e-12));
        assert!(close(y[2].unwrap(), y2, 1e-12));
        assert!(close(y[3].unwrap(), y3, 1e-12));
        assert!(close(y[5].unwrap(), y5, 1e-12));
        // too little weight at i = 2: only 0.08 + 0.54 < 1.12 present; at i = 0: 1 + 0.54
        let sparse = vec![Some(1.0), Some(1.0), None, None, None];
        assert_eq!(hamming_smooth(&sparse, 5)[2], None);
        assert!(hamming_smooth(&sparse, 5)[0].is_some());
        // a constant stays constant
        let c = vec![Some(3.5); 60];
        assert!(hamming_smooth(&c, 51)
            .iter()
            .all(|v| close(v.unwrap(), 3.5, 1e-12)));
    }

    #[test]
    fn hamming_std_matches_written_formula() {
        let x = vec![Some(1.0), Some(3.0), Some(2.0), Some(7.0), Some(4.0)];
        let w = [0.08, 0.54, 1.0, 0.54, 0.08];
        let v1: f64 = w.iter().sum();
        let v2: f64 = w.iter().map(|a| a * a).sum();
        let xs = [1.0, 3.0, 2.0, 7.0, 4.0];
        let m = w.iter().zip(xs).map(|(a, b)| a * b).sum::<f64>() / v1;
        let ss = w
            .iter()
            .zip(xs)
            .map(|(a, b)| a * (b - m) * (b - m))
            .sum::<f64>();
        let want = (ss / (v1 - v2 / v1)).sqrt();
        let y = hamming_std(&x, 5);
        assert!(close(y[2].unwrap(), want, 1e-12));
        // unit weights would reduce to the sample standard deviation (n - 1)
        let c = hamming_std(&[Some(2.0); 9], 9);
        assert!(c.iter().flatten().all(|v| v.abs() < 1e-12));
    }

    #[test]
    fn hamming_std_of_white_noise_is_close_to_sigma() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(3);
        let x: Vec<Option<f64>> = (0..20_000).map(|_| Some(2.0 * gauss(&mut rng))).collect();
        let y = hamming_std(&x, 51);
        let var_mean = y.iter().flatten().map(|s| s * s).sum::<f64>() / y.len() as f64;
        assert!(close(var_mean.sqrt(), 2.0, 0.04), "{}", var_mean.sqrt());
    }

    #[test]
    fn derivative_matches_least_squares_slope() {
        let dt = 0.01;
        // a straight line gives its slope exactly, even with a hole
        let mut x: Vec<Option<f64>> = (0..40).map(|i| Some(3.0 - 2.0 * i as f64 * dt)).collect();
        x[20] = None;
        let d = derivative(&x, 11, dt);
        for v in d.iter().flatten() {
            assert!(close(*v, -2.0, 1e-9));
        }
        assert!(d[20].is_some());
        // hand example on 5 samples: t = -2dt..2dt, x = 0 1 0 3 4 at i = 2
        let x2 = vec![Some(0.0), Some(1.0), Some(0.0), Some(3.0), Some(4.0)];
        // slope = Σ t x / Σ t² = (-2*0 - 1*1 + 0 + 1*3 + 2*4) dt / (10 dt²) = 10 / (10 dt)
        let want = 10.0 / (10.0 * dt);
        assert!(close(derivative(&x2, 5, dt)[2].unwrap(), want, 1e-9));
        // at i = 0 only t = 0, dt, 2dt present (3 of 5 >= 3): x = 0, 1, 0 -> slope 0
        assert!(close(derivative(&x2, 5, dt)[0].unwrap(), 0.0, 1e-9));
        // too few present samples
        let x3 = vec![None, None, Some(1.0), None, Some(2.0)];
        assert_eq!(derivative(&x3, 5, dt)[2], None);
    }
}
