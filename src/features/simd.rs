//! Which vector paths the feature kernels may take: the CPU's features, narrowed by
//! `TERRAMEM_SIMD` (`portable`: none, `avx2`: nothing beyond AVX2, `native` or unset: all the
//! CPU has). Tests and benchmarks set it to run the portable path on any machine and each
//! vector path the CPU has; the values are the same bits on every path.

use std::sync::OnceLock;

/// The widest instruction set the kernels may use.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SimdLevel {
    /// Plain Rust only (what the compiler vectorises by itself).
    Portable,
    /// AVX2 and below.
    Avx2,
    /// Everything the CPU reports.
    Native,
}

impl SimdLevel {
    /// Parses `TERRAMEM_SIMD`'s value.
    pub fn parse(s: &str) -> Option<SimdLevel> {
        match s.trim().to_ascii_lowercase().as_str() {
            "portable" | "none" | "scalar" => Some(SimdLevel::Portable),
            "avx2" => Some(SimdLevel::Avx2),
            "native" | "" => Some(SimdLevel::Native),
            _ => None,
        }
    }
}

/// The level set by `TERRAMEM_SIMD`, read once. An unknown value is reported once and read as
/// `native`.
pub fn level() -> SimdLevel {
    static LEVEL: OnceLock<SimdLevel> = OnceLock::new();
    *LEVEL.get_or_init(|| match std::env::var("TERRAMEM_SIMD") {
        Err(_) => SimdLevel::Native,
        Ok(v) => SimdLevel::parse(&v).unwrap_or_else(|| {
            tracing::warn!(
                "TERRAMEM_SIMD={v:?} is not one of portable, avx2, native: using native"
            );
            SimdLevel::Native
        }),
    })
}

/// Whether the level lets the kernels use a CPU feature named as `is_x86_feature_detected!`
/// names it (the CPU must have it too: see [`has`]).
pub fn allowed(feature: &str) -> bool {
    match level() {
        SimdLevel::Portable => false,
        SimdLevel::Avx2 => !feature.starts_with("avx512"),
        SimdLevel::Native => true,
    }
}

/// `has!("avx2")`: the CPU has the feature and `TERRAMEM_SIMD` allows it.
#[cfg(target_arch = "x86_64")]
macro_rules! has {
    ($feature:tt) => {
        $crate::features::simd::allowed($feature) && std::arch::is_x86_feature_detected!($feature)
    };
}
#[cfg(target_arch = "x86_64")]
pub(crate) use has;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn levels_parse() {
        assert_eq!(SimdLevel::parse("portable"), Some(SimdLevel::Portable));
        assert_eq!(SimdLevel::parse(" AVX2 "), Some(SimdLevel::Avx2));
        assert_eq!(SimdLevel::parse("native"), Some(SimdLevel::Native));
        assert_eq!(SimdLevel::parse("sse9"), None);
    }

    #[test]
    fn the_level_narrows_what_is_allowed() {
        // whatever the level of this run, portable allows nothing and avx2 nothing wider
        match level() {
            SimdLevel::Portable => assert!(!allowed("avx2") && !allowed("avx512f")),
            SimdLevel::Avx2 => assert!(allowed("avx2") && !allowed("avx512bw")),
            SimdLevel::Native => assert!(allowed("avx2") && allowed("avx512f")),
        }
    }
}
