//! The vector kernels behind one wall: for each op, its portable code, its x86 intrinsics
//! and the dispatch to the fastest path this CPU has (and `TERRAMEM_SIMD` allows); every
//! path gives the same values. `unsafe` is allowed here and nowhere else in the crate: the
//! rest of `features` calls safe functions.
#![allow(unsafe_code)]
// Off x86-64 only the portable code runs: the x86 paths' dispatch, buffers and test hooks are
// left unused there (CI checks the aarch64 build).
#![cfg_attr(
    not(target_arch = "x86_64"),
    allow(dead_code, unused_variables, unused_imports)
)]

pub(crate) mod chip_sums;
pub mod entropy;
pub(crate) mod integral;
pub(crate) mod lab;
pub(crate) mod quantize;

/// The widest vector path this CPU has and `TERRAMEM_SIMD` allows, for [`vectorised!`]
/// functions (chosen once).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum VectorPath {
    Portable,
    Avx2,
    Avx512,
}

/// [`VectorPath`] of this run.
pub(crate) fn vector_path() -> VectorPath {
    static PATH: std::sync::OnceLock<VectorPath> = std::sync::OnceLock::new();
    *PATH.get_or_init(|| {
        #[cfg(target_arch = "x86_64")]
        {
            use crate::features::simd::has;
            if has!("avx512f") && has!("avx512bw") && has!("avx512vl") && has!("avx512dq") {
                return VectorPath::Avx512;
            }
            if has!("avx2") && has!("fma") {
                return VectorPath::Avx2;
            }
        }
        VectorPath::Portable
    })
}

/// A plain function (loops the compiler vectorises), compiled three times: as it is, for
/// AVX2 + FMA and for AVX-512; each call takes the path of [`vector_path`], so
/// `TERRAMEM_SIMD` decides it as it decides the hand-written kernels'. No intrinsics: the
/// same source, the same operations, so every path gives the same values (the compiler does
/// not contract a multiply and an add into an FMA on its own).
macro_rules! vectorised {
    ($(#[$meta:meta])* $vis:vis fn $name:ident($($arg:tt : $ty:ty),* $(,)?) $(-> $ret:ty)? $body:block) => {
        $(#[$meta])*
        $vis fn $name($($arg: $ty),*) $(-> $ret)? {
            #[inline(always)]
            fn portable($($arg: $ty),*) $(-> $ret)? $body
            #[cfg(target_arch = "x86_64")]
            #[allow(unsafe_code)]
            {
                #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512dq,avx2,fma")]
                unsafe fn avx512($($arg: $ty),*) $(-> $ret)? {
                    portable($($arg),*)
                }
                #[target_feature(enable = "avx2,fma")]
                unsafe fn avx2($($arg: $ty),*) $(-> $ret)? {
                    portable($($arg),*)
                }
                match $crate::features::kernels::vector_path() {
                    // SAFETY: `vector_path` chose it only where the CPU has these features.
                    $crate::features::kernels::VectorPath::Avx512 => {
                        return unsafe { avx512($($arg),*) }
                    }
                    // SAFETY: as above.
                    $crate::features::kernels::VectorPath::Avx2 => {
                        return unsafe { avx2($($arg),*) }
                    }
                    $crate::features::kernels::VectorPath::Portable => {}
                }
            }
            portable($($arg),*)
        }
    };
}
pub(crate) use vectorised;

#[cfg(test)]
mod tests {
    use super::{vector_path, VectorPath};
    use crate::features::simd::{level, SimdLevel};

    #[test]
    fn terramem_simd_decides_the_vectorised_functions_path() {
        match level() {
            SimdLevel::Portable => assert_eq!(vector_path(), VectorPath::Portable),
            SimdLevel::Avx2 => assert_ne!(vector_path(), VectorPath::Avx512),
            SimdLevel::Native => {}
        }
        #[cfg(target_arch = "x86_64")]
        if level() != SimdLevel::Portable && std::arch::is_x86_feature_detected!("avx2") {
            assert_ne!(vector_path(), VectorPath::Portable);
        }
    }
}
