//! Planes of f64 values to bytes: [`quantize`] for the entropy's grey levels, [`grey_levels`]
//! for Canny's 8-bit image. Clamped first, so the float-to-int conversion cannot overflow,
//! which lets the compiler vectorise it.

crate::features::kernels::vectorised! {
    /// Quantises values in `[lo, hi]` to `levels` equal bins `0..levels` (values outside clamp to
    /// the end bins): `bin = floor((v - lo) / (hi - lo) * levels)`, capped at `levels - 1`.
    pub fn quantize(plane: &[f64], lo: f64, hi: f64, levels: usize, out: &mut [u8]) {
        let scale = levels as f64 / (hi - lo);
        let top = (levels - 1) as f64;
        for (o, &v) in out.iter_mut().zip(plane) {
            // `max` maps NaN to 0 (as `clamp(..) as u8` did), so the value is in 0..=top
            let b = ((v - lo) * scale).max(0.0).min(top);
            // SAFETY: `b` is finite and within 0..=255, so it fits an i32 (no saturation needed,
            // which lets this vectorise)
            *o = unsafe { b.to_int_unchecked::<i32>() } as u8;
        }
    }
}

crate::features::kernels::vectorised! {
    /// 8-bit grey levels `round(2.55 L*)` of an L* plane (Canny's input). Rounds half up
    /// by truncation (values are >= 0): `f64::round` is a libm call on baseline x86-64.
    #[allow(clippy::manual_clamp)] // `clamp` keeps NaN; `max` maps it to 0, which the cast needs
    pub(crate) fn grey_levels(l: &[f64], out: &mut [u8]) {
        for (o, &v) in out.iter_mut().zip(l) {
            // `max` maps NaN to 0 (as `clamp(..) as u8` did), so the value is in 0.5..=255.5
            let g = (v * 2.55).max(0.0).min(255.0) + 0.5;
            // SAFETY: `g` is finite and within 0.5..=255.5, so it fits an i32 (no saturation
            // needed, which lets this vectorise)
            *o = unsafe { g.to_int_unchecked::<i32>() } as u8;
        }
    }
}
