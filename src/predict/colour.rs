//! The VTI colour code of the paper's Fig. 7–9: red at the least desirable end of each value's
//! documented range, yellow in the middle, green at the most desirable end; chips the bank does
//! not know are blue-tinted, cyan when their value is desirable and magenta when it is not.

use crate::bank::{ChipPrediction, Exemplar, Tag};
use crate::labels::ChipLabel;
pub use crate::vti::VtiKind;
use image::Rgb;

/// Colour of a chip without a value.
pub const NO_VALUE: Rgb<u8> = Rgb([64, 64, 64]);
/// Unknown chip at the undesirable end.
pub const UNKNOWN_BAD: Rgb<u8> = Rgb([255, 0, 255]);
/// Unknown chip at the desirable end.
pub const UNKNOWN_GOOD: Rgb<u8> = Rgb([0, 255, 255]);

impl VtiKind {
    /// Unit: "–" for the dimensionless resistance and friction, "1/s" for roughness.
    pub fn unit(self) -> &'static str {
        match self {
            VtiKind::Roughness => "1/s",
            VtiKind::Resistance | VtiKind::Friction => "–",
        }
    }

    /// Short symbol for compact labels ("C_rr", "ρ", "μ").
    pub fn symbol(self) -> &'static str {
        match self {
            VtiKind::Resistance => "Crr",
            VtiKind::Roughness => "ρ",
            VtiKind::Friction => "μ",
        }
    }

    /// The colour range `(desirable, undesirable)`: the value drawn green and the value drawn
    /// red. Resistance 0.01 .. 0.25, roughness 0.2 .. 2.5 1/s, friction 0.9 .. 0.1.
    pub fn range(self) -> (f64, f64) {
        match self {
            VtiKind::Resistance => (0.01, 0.25),
            VtiKind::Roughness => (0.2, 2.5),
            VtiKind::Friction => (0.9, 0.1),
        }
    }

    /// The range as `(low, high)` values, whichever end is desirable.
    pub fn bounds(self) -> (f64, f64) {
        let (a, b) = self.range();
        (a.min(b), a.max(b))
    }

    /// Desirability of `value` in [0, 1]: 0 at (and beyond) the red end, 1 at (and beyond) the
    /// green end, linear in between. `None` for a non-finite value.
    pub fn desirability(self, value: f64) -> Option<f64> {
        if !value.is_finite() {
            return None;
        }
        let (good, bad) = self.range();
        Some(((value - bad) / (good - bad)).clamp(0.0, 1.0))
    }

    /// This value of a prediction.
    pub fn of_prediction(self, p: &ChipPrediction) -> Option<f64> {
        p.vti.get(self)
    }

    /// This tag of an exemplar.
    pub fn of_exemplar(self, e: &Exemplar) -> Option<Tag> {
        e.tags.get(self)
    }

    /// The measured mean of this value in a chip label.
    pub fn of_label(self, l: &ChipLabel) -> Option<f64> {
        l.vti.get(self).map(|s| s.mean)
    }
}

fn lerp(a: u8, b: u8, t: f64) -> u8 {
    (a as f64 + (b as f64 - a as f64) * t)
        .round()
        .clamp(0.0, 255.0) as u8
}

/// The colour of a chip with `value` of `kind`.
///
/// Known chips: the value is clamped to [`VtiKind::range`] and mapped linearly by its
/// desirability `d` onto red (255,0,0) → yellow (255,255,0) → green (0,255,0), so green rises
/// and red falls as the value gets more desirable. Unknown chips: magenta (255,0,255) → cyan
/// (0,255,255) by `d` (blue channel always 255). No value (or a non-finite one): dark grey.
pub fn colour(kind: VtiKind, value: Option<f64>, known: bool) -> Rgb<u8> {
    let Some(d) = value.and_then(|v| kind.desirability(v)) else {
        return NO_VALUE;
    };
    if !known {
        return Rgb([
            lerp(UNKNOWN_BAD[0], UNKNOWN_GOOD[0], d),
            lerp(UNKNOWN_BAD[1], UNKNOWN_GOOD[1], d),
            255,
        ]);
    }
    if d <= 0.5 {
        Rgb([255, lerp(0, 255, 2.0 * d), 0])
    } else {
        Rgb([lerp(255, 0, 2.0 * d - 1.0), 255, 0])
    }
}

/// Per-chip `(value, known)` of `kind` from the bank's predictions.
pub fn predicted_values(kind: VtiKind, preds: &[ChipPrediction]) -> Vec<(Option<f64>, bool)> {
    preds
        .iter()
        .map(|p| (kind.of_prediction(p), p.known))
        .collect()
}

/// Per-chip `(value, true)` of `kind` from measured labels (`None` where nothing was measured).
pub fn measured_values(kind: VtiKind, labels: &[Option<ChipLabel>]) -> Vec<(Option<f64>, bool)> {
    labels
        .iter()
        .map(|l| (l.as_ref().and_then(|l| kind.of_label(l)), true))
        .collect()
}
