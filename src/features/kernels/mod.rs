//! The vector kernels behind one wall: for each op, its portable code, its x86 intrinsics
//! and the dispatch to the fastest path this CPU has (and `TERRAMEM_SIMD` allows); every
//! path gives the same values. `unsafe` is allowed here and nowhere else in the crate: the
//! rest of `features` calls safe functions.
#![allow(unsafe_code)]

pub(crate) mod chip_sums;
pub mod entropy;
pub(crate) mod integral;
pub(crate) mod lab;
pub(crate) mod quantize;
