//! Scoring: the contract's error measure (section 5) and its summaries, as pure functions.

pub mod curve;
pub mod protocol;
pub mod run;

pub use crate::vti::relative_error;

/// Median of a slice (NaNs dropped); `None` when empty.
pub fn median(xs: &[f64]) -> Option<f64> {
    let mut v: Vec<f64> = xs.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 {
        v[n / 2]
    } else {
        (v[n / 2 - 1] + v[n / 2]) / 2.0
    })
}

/// Mean of a slice; `None` when empty.
pub fn mean(xs: &[f64]) -> Option<f64> {
    (!xs.is_empty()).then(|| xs.iter().sum::<f64>() / xs.len() as f64)
}

/// The `q`-quantile (0..=1) by linear interpolation; `None` when empty.
pub fn quantile(xs: &[f64], q: f64) -> Option<f64> {
    let mut v: Vec<f64> = xs.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let pos = q.clamp(0.0, 1.0) * (v.len() - 1) as f64;
    let (i, f) = (pos.floor() as usize, pos.fract());
    let hi = v.get(i + 1).copied().unwrap_or(v[i]);
    Some(v[i] + f * (hi - v[i]))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn contract_error_by_hand() {
        assert_eq!(relative_error(0.0, 0.0), 0.0);
        assert!((relative_error(0.11, 0.09) - 0.2).abs() < 1e-12);
        assert!((relative_error(1.0, 0.0) - 2.0).abs() < 1e-12);
        assert_eq!(relative_error(-1.0, 1.0), 2.0);
    }

    #[test]
    fn summaries() {
        assert_eq!(median(&[3.0, 1.0, 2.0]), Some(2.0));
        assert_eq!(median(&[4.0, 1.0, 2.0, 3.0]), Some(2.5));
        assert_eq!(median(&[]), None);
        assert_eq!(quantile(&[0.0, 10.0], 0.25), Some(2.5));
        assert_eq!(mean(&[1.0, 2.0]), Some(1.5));
    }
}
