//! Feature configuration, linfa style: `FeatureParams` (setters, documented defaults) ->
//! `check()` -> `FeatureConfig` (validated, serde, getters), plus parsing of feature names
//! such as `std11_mean` into a `FeatureSpec`.

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// The paper's five features (Karlson & Witus, section II.B): the `paper` preset.
pub const PAPER_FEATURES: [&str; 5] =
    ["L_mean", "std5_mean", "std11_mean", "ent5_std", "ent11_std"];

/// The default features: L\*a\*b\* colour divided by the chip's L\* (it stays put when the
/// exposure or the light level changes), std texture at three window sizes divided likewise,
/// local entropy, and the brightness itself at half weight (it moves with the light, but it
/// tells snow from asphalt, which look alike once divided by L\*: without it a bright kind
/// absent from training is not called unknown). Chosen by `replay --select-features` on the paper's training drives
/// (320×240 and 640×480, real photos) and checked on their companion drives, over the same
/// site and over new worlds (README, "How the default features were chosen").
pub const DEFAULT_FEATURES: [&str; 7] = [
    "a_mean/L",
    "b_mean/L",
    "std5_mean/L",
    "std11_mean/L",
    "std21_mean/L",
    "ent11_mean",
    "L_mean*0.5",
];

/// Named feature sets, for `--features NAME`.
pub const PRESETS: [(&str, &[&str]); 2] =
    [("paper", &PAPER_FEATURES), ("default", &DEFAULT_FEATURES)];

/// The feature names a list stands for: each entry is a feature name or a preset
/// ([`PRESETS`]), expanded in place.
pub fn expand_presets<S: AsRef<str>>(names: &[S]) -> Vec<String> {
    let mut out = Vec::new();
    for n in names {
        let n = n.as_ref().trim();
        match PRESETS.iter().find(|(p, _)| *p == n) {
            Some((_, list)) => out.extend(list.iter().map(|s| s.to_string())),
            None => out.push(n.to_string()),
        }
    }
    out
}

/// Largest window size accepted in a feature name.
pub const MAX_WINDOW: u32 = 255;

/// The valid name patterns, for error messages.
pub const VALID_PATTERNS: &str = "<image>_<stat>[/L] with <stat> one of mean|std|median and <image> one of \
L | a | b (CIE L*a*b*), std<N> (NxN std of L*), stdh<N> (Nx1), stdv<N> (1xN), ent<N> (NxN entropy of L*), \
bright (equalised blurred grey), grad (Sobel magnitude); N odd, 3..=255; a trailing /L divides the value \
by the chip's mean L* (brightness-invariant, e.g. a_mean/L); or a preset: paper, default";

/// A per-pixel feature image.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum FeatureImage {
    /// CIE L* (0..100).
    L,
    /// CIE a*.
    A,
    /// CIE b*.
    B,
    /// Local std of L* over a `wx x wy` window (odd sizes; `stdN` is `N x N`, `stdhN` is
    /// `N x 1` (horizontal), `stdvN` is `1 x N`). Strong edges are suppressed in chip stats.
    Std { wx: u32, wy: u32 },
    /// Local Shannon entropy (bits) of quantised L* over an `N x N` window.
    Entropy { w: u32 },
    /// Histogram-equalised, Gaussian-blurred grey level (0..255), two-stage paper eq. (4).
    Bright,
    /// Sobel gradient magnitude of the grey image, two-stage paper eq. (5).
    Grad,
}

/// Statistic of a feature image over one chip.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ChipStat {
    Mean,
    /// Population standard deviation (divisor n).
    Std,
    /// Median (mean of the two middle values for an even count).
    Median,
}

/// One entry of the feature vector: a statistic of an image, optionally divided by the chip's
/// mean L*.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct FeatureSpec {
    pub image: FeatureImage,
    pub stat: ChipStat,
    /// Divided by the chip's mean L* (floored at 1): name suffix `/L`. A change of exposure
    /// or light level scales L*, a* and b* and the L* textures roughly alike, so the ratio
    /// stays put where the value itself moves.
    pub per_l: bool,
}

/// The chip's mean L*, by which `/L` features are divided.
pub const L_MEAN: FeatureSpec = FeatureSpec {
    image: FeatureImage::L,
    stat: ChipStat::Mean,
    per_l: false,
};

impl FeatureSpec {
    /// A statistic of an image, not divided by L*.
    pub const fn new(image: FeatureImage, stat: ChipStat) -> Self {
        FeatureSpec {
            image,
            stat,
            per_l: false,
        }
    }

    /// The same statistic without the `/L` division.
    pub const fn base(self) -> Self {
        Self::new(self.image, self.stat)
    }

    /// Parses `<image>_<stat>[/L]`, e.g. `L_mean`, `std17_std`, `stdh11_mean`, `ent5_median`,
    /// `a_mean/L`.
    pub fn parse(name: &str) -> Result<Self, FeatureParamsError> {
        let unknown = || FeatureParamsError::UnknownFeature {
            name: name.to_string(),
            valid: VALID_PATTERNS,
        };
        let (base, per_l) = match name.strip_suffix("/L") {
            Some(b) => (b, true),
            None => (name, false),
        };
        let (img, stat) = base.rsplit_once('_').ok_or_else(unknown)?;
        let stat = match stat {
            "mean" => ChipStat::Mean,
            "std" => ChipStat::Std,
            "median" => ChipStat::Median,
            _ => return Err(unknown()),
        };
        let window = |digits: &str| -> Result<u32, FeatureParamsError> {
            if digits.is_empty() || !digits.bytes().all(|c| c.is_ascii_digit()) {
                return Err(unknown());
            }
            let n: u32 = digits.parse().map_err(|_| FeatureParamsError::BadWindow {
                name: name.to_string(),
            })?;
            if n < 3 || n.is_multiple_of(2) || n > MAX_WINDOW {
                return Err(FeatureParamsError::BadWindow {
                    name: name.to_string(),
                });
            }
            Ok(n)
        };
        let image = match img {
            "L" => FeatureImage::L,
            "a" => FeatureImage::A,
            "b" => FeatureImage::B,
            "bright" => FeatureImage::Bright,
            "grad" => FeatureImage::Grad,
            _ => {
                if let Some(d) = img.strip_prefix("stdh") {
                    FeatureImage::Std {
                        wx: window(d)?,
                        wy: 1,
                    }
                } else if let Some(d) = img.strip_prefix("stdv") {
                    FeatureImage::Std {
                        wx: 1,
                        wy: window(d)?,
                    }
                } else if let Some(d) = img.strip_prefix("std") {
                    let n = window(d)?;
                    FeatureImage::Std { wx: n, wy: n }
                } else if let Some(d) = img.strip_prefix("ent") {
                    FeatureImage::Entropy { w: window(d)? }
                } else {
                    return Err(unknown());
                }
            }
        };
        if per_l && image == FeatureImage::L && stat == ChipStat::Mean {
            // L_mean/L is 1 everywhere
            return Err(unknown());
        }
        Ok(FeatureSpec { image, stat, per_l })
    }
}

/// Why a `FeatureParams` was refused; one variant per rule.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum FeatureParamsError {
    #[error("feature config error: chip size must be at least 1 px")]
    ChipSizeZero,
    #[error("feature config error: no features configured")]
    NoFeatures,
    #[error("feature config error: unknown feature name {name:?}; valid names: {valid}")]
    UnknownFeature { name: String, valid: &'static str },
    #[error("feature config error: window size in {name:?} must be odd and in 3..=255")]
    BadWindow { name: String },
    #[error("feature config error: feature {name:?} listed twice")]
    DuplicateFeature { name: String },
    #[error("feature config error: entropy levels must be in 2..=256, got {levels}")]
    EntropyLevels { levels: u32 },
    #[error("feature config error: Canny thresholds must be finite with 0 <= low <= high, got low {low}, high {high}")]
    CannyThresholds { low: f32, high: f32 },
    #[error("feature config error: brightness blur sigma must be finite and > 0, got {sigma}")]
    BrightSigma { sigma: f32 },
    #[error("feature config error: weight in {name:?} must be a finite number > 0 (NAME*W, e.g. L_mean*0.5)")]
    BadWeight { name: String },
}

/// Unchecked feature settings. Defaults:
/// - `chip_size` 24 px (the paper's 24x24 chips),
/// - `feature_names` [`DEFAULT_FEATURES`] (`paper` names the paper's five, [`PAPER_FEATURES`]),
/// - `entropy_levels` 32 (L* 0..100 cut into 32 equal bins),
/// - `canny_low` 100, `canny_high` 200: imageproc's Canny thresholds, absolute gradient
///   magnitudes of the 8-bit L* image (`round(2.55 L*)`, after imageproc's own sigma 1.4
///   blur; the magnitude scale runs 0 to about 1140). Only strong object edges pass,
/// - `suppress_edges` true (std-texture chip statistics leave out pixels whose window touches
///   a Canny edge),
/// - `bright_sigma` 2.0 px (Gaussian blur of the equalised grey image for `bright`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FeatureParams {
    chip_size: u32,
    feature_names: Vec<String>,
    /// Per feature, its weight in the distances between chips; empty for all 1.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    feature_weights: Vec<f32>,
    entropy_levels: u32,
    canny_low: f32,
    canny_high: f32,
    suppress_edges: bool,
    bright_sigma: f32,
}

impl Default for FeatureParams {
    fn default() -> Self {
        FeatureParams {
            chip_size: 24,
            feature_names: Vec::new(),
            feature_weights: Vec::new(),
            entropy_levels: 32,
            canny_low: 100.0,
            canny_high: 200.0,
            suppress_edges: true,
            bright_sigma: 2.0,
        }
        .feature_names(&DEFAULT_FEATURES)
    }
}

impl FeatureParams {
    pub fn new() -> Self {
        Self::default()
    }
    pub fn chip_size(mut self, px: u32) -> Self {
        self.chip_size = px;
        self
    }
    /// The features, by name or preset (`paper`, `default`; see [`expand_presets`]), each
    /// with an optional weight in the distances between chips: `NAME*W` (1 when not given).
    /// A weight that does not parse is kept in the name, for [`Self::check`] to refuse.
    pub fn feature_names<S: AsRef<str>>(mut self, names: &[S]) -> Self {
        let (names, weights): (Vec<String>, Vec<f32>) = expand_presets(names)
            .into_iter()
            .map(|n| match n.rsplit_once('*') {
                Some((base, w)) => match w.trim().parse::<f32>() {
                    Ok(w) => (base.trim().to_string(), w),
                    Err(_) => (n.clone(), f32::NAN),
                },
                None => (n, 1.0),
            })
            .unzip();
        self.feature_weights = if weights.iter().all(|&w| w == 1.0) {
            Vec::new()
        } else {
            weights
        };
        self.feature_names = names;
        self
    }
    pub fn entropy_levels(mut self, levels: u32) -> Self {
        self.entropy_levels = levels;
        self
    }
    pub fn canny_thresholds(mut self, low: f32, high: f32) -> Self {
        self.canny_low = low;
        self.canny_high = high;
        self
    }
    pub fn suppress_edges(mut self, on: bool) -> Self {
        self.suppress_edges = on;
        self
    }
    pub fn bright_sigma(mut self, sigma_px: f32) -> Self {
        self.bright_sigma = sigma_px;
        self
    }

    /// Validates into a `FeatureConfig`.
    pub fn check(self) -> Result<FeatureConfig, FeatureParamsError> {
        if self.chip_size == 0 {
            return Err(FeatureParamsError::ChipSizeZero);
        }
        if self.feature_names.is_empty() {
            return Err(FeatureParamsError::NoFeatures);
        }
        for (i, &w) in self.feature_weights.iter().enumerate() {
            if !(w.is_finite() && w > 0.0) || self.feature_weights.len() != self.feature_names.len()
            {
                return Err(FeatureParamsError::BadWeight {
                    name: self.feature_names.get(i).cloned().unwrap_or_default(),
                });
            }
        }
        let mut specs = Vec::with_capacity(self.feature_names.len());
        for name in &self.feature_names {
            let s = FeatureSpec::parse(name)?;
            if specs.contains(&s) {
                return Err(FeatureParamsError::DuplicateFeature { name: name.clone() });
            }
            specs.push(s);
        }
        if !(2..=256).contains(&self.entropy_levels) {
            return Err(FeatureParamsError::EntropyLevels {
                levels: self.entropy_levels,
            });
        }
        let (low, high) = (self.canny_low, self.canny_high);
        if !(low.is_finite() && high.is_finite() && low >= 0.0 && low <= high) {
            return Err(FeatureParamsError::CannyThresholds { low, high });
        }
        if !(self.bright_sigma.is_finite() && self.bright_sigma > 0.0) {
            return Err(FeatureParamsError::BrightSigma {
                sigma: self.bright_sigma,
            });
        }
        Ok(FeatureConfig {
            params: self,
            specs,
        })
    }
}

/// Validated feature settings. Serialises as its `FeatureParams` and is re-checked when read
/// back, so a stored config is always valid.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "FeatureParams", into = "FeatureParams")]
pub struct FeatureConfig {
    params: FeatureParams,
    specs: Vec<FeatureSpec>,
}

impl TryFrom<FeatureParams> for FeatureConfig {
    type Error = FeatureParamsError;
    fn try_from(p: FeatureParams) -> Result<Self, Self::Error> {
        p.check()
    }
}

impl From<FeatureConfig> for FeatureParams {
    fn from(c: FeatureConfig) -> Self {
        c.params
    }
}

impl Default for FeatureConfig {
    /// [`DEFAULT_FEATURES`] with the other defaults of [`FeatureParams`].
    fn default() -> Self {
        let params = FeatureParams::default();
        let specs = params
            .feature_names
            .iter()
            .filter_map(|n| FeatureSpec::parse(n).ok())
            .collect();
        FeatureConfig { params, specs }
    }
}

impl FeatureConfig {
    pub fn chip_size(&self) -> u32 {
        self.params.chip_size
    }
    /// Feature names in vector order.
    pub fn feature_names(&self) -> &[String] {
        &self.params.feature_names
    }
    /// Each feature's weight in the distances between chips (1 unless given).
    pub fn weights(&self) -> Vec<f32> {
        (0..self.n_features())
            .map(|k| self.params.feature_weights.get(k).copied().unwrap_or(1.0))
            .collect()
    }
    /// The names as `--features` takes them back: `NAME*W` where the weight is not 1.
    pub fn weighted_names(&self) -> Vec<String> {
        self.feature_names()
            .iter()
            .zip(self.weights())
            .map(|(n, w)| {
                if w == 1.0 {
                    n.clone()
                } else {
                    format!("{n}*{w}")
                }
            })
            .collect()
    }
    /// Parsed features in vector order.
    pub fn specs(&self) -> &[FeatureSpec] {
        &self.specs
    }
    /// Whether some feature is divided by the chip's mean L*.
    pub fn has_per_l(&self) -> bool {
        self.specs.iter().any(|s| s.per_l)
    }
    /// The features computed before the `/L` divisions: every feature's [`FeatureSpec::base`]
    /// once, plus `L_mean` when some feature is divided by it, with this config's other
    /// settings. Also, for each feature, its column there, and the column of `L_mean`.
    pub fn base_config(&self) -> (FeatureConfig, Vec<usize>, usize) {
        let mut specs: Vec<FeatureSpec> = Vec::new();
        let mut names: Vec<String> = Vec::new();
        let mut col = |spec: FeatureSpec, name: &str| match specs.iter().position(|s| *s == spec) {
            Some(i) => i,
            None => {
                specs.push(spec);
                names.push(name.to_string());
                specs.len() - 1
            }
        };
        let cols: Vec<usize> = self
            .specs
            .iter()
            .zip(&self.params.feature_names)
            .map(|(s, n)| col(s.base(), n.strip_suffix("/L").unwrap_or(n)))
            .collect();
        let l_col = col(L_MEAN, "L_mean");
        let mut params = self.params.clone();
        params.feature_names = names;
        params.feature_weights = Vec::new();
        (FeatureConfig { params, specs }, cols, l_col)
    }
    pub fn n_features(&self) -> usize {
        self.specs.len()
    }
    pub fn entropy_levels(&self) -> u32 {
        self.params.entropy_levels
    }
    pub fn canny_low(&self) -> f32 {
        self.params.canny_low
    }
    pub fn canny_high(&self) -> f32 {
        self.params.canny_high
    }
    pub fn suppress_edges(&self) -> bool {
        self.params.suppress_edges
    }
    pub fn bright_sigma(&self) -> f32 {
        self.params.bright_sigma
    }
    /// Back to editable params.
    pub fn params(&self) -> &FeatureParams {
        &self.params
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_paper_preset_is_the_papers_five() {
        let c = FeatureParams::default()
            .feature_names(&["paper"])
            .check()
            .unwrap();
        assert_eq!(c.n_features(), 5);
        assert_eq!(
            c.specs()[1],
            FeatureSpec::new(FeatureImage::Std { wx: 5, wy: 5 }, ChipStat::Mean)
        );
        assert_eq!(
            c.specs()[4],
            FeatureSpec::new(FeatureImage::Entropy { w: 11 }, ChipStat::Std)
        );
    }

    #[test]
    fn default_is_brightness_invariant_colour_and_texture() {
        let c = FeatureParams::default().check().unwrap();
        assert_eq!(c, FeatureConfig::default());
        assert_eq!(c.weighted_names(), DEFAULT_FEATURES);
        assert_eq!(c.weights(), [1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.5]);
        assert_eq!(
            c.specs()[0],
            FeatureSpec {
                image: FeatureImage::A,
                stat: ChipStat::Mean,
                per_l: true
            }
        );
        assert!(c.specs()[..5].iter().all(|s| s.per_l));
    }

    #[test]
    fn names_parse() {
        let cases = [
            ("L_mean", FeatureImage::L, ChipStat::Mean),
            ("a_median", FeatureImage::A, ChipStat::Median),
            ("b_std", FeatureImage::B, ChipStat::Std),
            (
                "std17_std",
                FeatureImage::Std { wx: 17, wy: 17 },
                ChipStat::Std,
            ),
            (
                "stdh11_mean",
                FeatureImage::Std { wx: 11, wy: 1 },
                ChipStat::Mean,
            ),
            (
                "stdv11_mean",
                FeatureImage::Std { wx: 1, wy: 11 },
                ChipStat::Mean,
            ),
            (
                "ent17_median",
                FeatureImage::Entropy { w: 17 },
                ChipStat::Median,
            ),
            ("ent33_std", FeatureImage::Entropy { w: 33 }, ChipStat::Std),
            ("bright_mean", FeatureImage::Bright, ChipStat::Mean),
            ("grad_mean", FeatureImage::Grad, ChipStat::Mean),
        ];
        for (name, image, stat) in cases {
            assert_eq!(
                FeatureSpec::parse(name).unwrap(),
                FeatureSpec::new(image, stat),
                "{name}"
            );
            let rel = FeatureSpec::parse(&format!("{name}/L"));
            if name == "L_mean" {
                assert!(rel.is_err(), "L_mean/L is constant");
            } else {
                assert_eq!(
                    rel.unwrap(),
                    FeatureSpec {
                        image,
                        stat,
                        per_l: true
                    },
                    "{name}/L"
                );
            }
        }
    }

    #[test]
    fn per_l_features_share_their_base_and_l_mean() {
        let c = FeatureParams::new()
            .feature_names(&["a_mean/L", "std3_mean", "std3_mean/L"])
            .check()
            .unwrap();
        assert!(c.has_per_l());
        let (base, cols, l) = c.base_config();
        assert_eq!(base.feature_names(), ["a_mean", "std3_mean", "L_mean"]);
        assert!(!base.has_per_l());
        assert_eq!(cols, [0, 1, 1]);
        assert_eq!(l, 2);
        // L_mean asked for itself is shared
        let c = FeatureParams::new()
            .feature_names(&["L_mean", "b_std/L"])
            .check()
            .unwrap();
        let (base, cols, l) = c.base_config();
        assert_eq!(base.feature_names(), ["L_mean", "b_std"]);
        assert_eq!((cols, l), (vec![0, 1], 0));
    }

    #[test]
    fn weights_parse_and_must_be_positive() {
        let c = FeatureParams::new()
            .feature_names(&["L_mean*0.25", "a_mean/L", "std5_mean * 2"])
            .check()
            .unwrap();
        assert_eq!(c.feature_names(), ["L_mean", "a_mean/L", "std5_mean"]);
        assert_eq!(c.weights(), [0.25, 1.0, 2.0]);
        assert_eq!(
            c.weighted_names(),
            ["L_mean*0.25", "a_mean/L", "std5_mean*2"]
        );
        // round trip through serde keeps them
        let back: FeatureConfig =
            serde_json::from_str(&serde_json::to_string(&c).unwrap()).unwrap();
        assert_eq!(back.weights(), c.weights());
        for bad in ["L_mean*0", "L_mean*-1", "L_mean*x", "L_mean*inf"] {
            assert!(
                matches!(
                    FeatureParams::new().feature_names(&[bad]).check(),
                    Err(FeatureParamsError::BadWeight { .. })
                        | Err(FeatureParamsError::UnknownFeature { .. })
                ),
                "{bad}"
            );
        }
    }

    #[test]
    fn presets_expand_in_place() {
        let c = FeatureParams::new()
            .feature_names(&["paper", "a_mean"])
            .check()
            .unwrap();
        let mut want: Vec<String> = PAPER_FEATURES.iter().map(|s| s.to_string()).collect();
        want.push("a_mean".into());
        assert_eq!(c.feature_names(), want);
        let d = FeatureParams::new()
            .feature_names(&["default"])
            .check()
            .unwrap();
        assert_eq!(d, FeatureConfig::default());
    }

    #[test]
    fn unknown_names_list_valid_patterns() {
        for bad in [
            "",
            "L",
            "L_max",
            "foo_mean",
            "std_mean",
            "stdx5_mean",
            "ent5",
            "l_mean",
            "std5x_mean",
            "std+5_mean",
        ] {
            let e = FeatureSpec::parse(bad).unwrap_err();
            assert!(
                matches!(e, FeatureParamsError::UnknownFeature { .. }),
                "{bad}: {e:?}"
            );
            assert!(e.to_string().contains("std<N>"), "{e}");
        }
    }

    #[test]
    fn window_must_be_odd_and_in_range() {
        for bad in [
            "std4_mean",
            "ent1_std",
            "stdh2_mean",
            "std257_mean",
            "ent99999999999_std",
        ] {
            assert!(
                matches!(
                    FeatureSpec::parse(bad),
                    Err(FeatureParamsError::BadWindow { .. })
                ),
                "{bad}"
            );
        }
    }

    #[test]
    fn chip_size_cannot_be_zero() {
        assert_eq!(
            FeatureParams::new().chip_size(0).check(),
            Err(FeatureParamsError::ChipSizeZero)
        );
    }

    #[test]
    fn features_cannot_be_empty() {
        let none: [&str; 0] = [];
        assert_eq!(
            FeatureParams::new().feature_names(&none).check(),
            Err(FeatureParamsError::NoFeatures)
        );
    }

    #[test]
    fn features_cannot_repeat() {
        let e = FeatureParams::new()
            .feature_names(&["L_mean", "std5_mean", "L_mean"])
            .check();
        assert!(matches!(
            e,
            Err(FeatureParamsError::DuplicateFeature { .. })
        ));
    }

    #[test]
    fn entropy_levels_in_range() {
        for l in [0, 1, 257] {
            assert_eq!(
                FeatureParams::new().entropy_levels(l).check(),
                Err(FeatureParamsError::EntropyLevels { levels: l })
            );
        }
        assert!(FeatureParams::new().entropy_levels(256).check().is_ok());
    }

    #[test]
    fn canny_thresholds_ordered() {
        for (lo, hi) in [
            (10.0, 5.0),
            (-1.0, 5.0),
            (f32::NAN, 5.0),
            (1.0, f32::INFINITY),
        ] {
            assert!(matches!(
                FeatureParams::new().canny_thresholds(lo, hi).check(),
                Err(FeatureParamsError::CannyThresholds { .. })
            ));
        }
    }

    #[test]
    fn bright_sigma_positive() {
        for s in [0.0, -1.0, f32::NAN] {
            assert!(matches!(
                FeatureParams::new().bright_sigma(s).check(),
                Err(FeatureParamsError::BrightSigma { .. })
            ));
        }
    }

    #[test]
    fn config_serde_round_trip_and_recheck() {
        let c = FeatureParams::new()
            .feature_names(&["L_mean", "stdh11_mean"])
            .check()
            .unwrap();
        let s = serde_json::to_string(&c).unwrap();
        let back: FeatureConfig = serde_json::from_str(&s).unwrap();
        assert_eq!(back, c);
        let bad = s.replace("stdh11_mean", "stdh12_mean");
        assert!(serde_json::from_str::<FeatureConfig>(&bad).is_err());
    }

    #[test]
    fn autotraits() {
        fn has<T: Send + Sync + Sized + Unpin>() {}
        has::<FeatureParams>();
        has::<FeatureConfig>();
        has::<FeatureParamsError>();
    }
}
