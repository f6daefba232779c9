//! [`super::l_row`] in plain Rust that the compiler vectorises.

use super::{fast_cbrt, lab_f, DELTA, EPSILON, KAPPA};

crate::features::kernels::vectorised! {
/// [`l_row`] without vector intrinsics, in blocks of 8 with the cube root taken branch-free
/// (so the compiler can vectorise it; compiled for AVX2 and AVX-512 too).
pub(crate) fn l_row_portable(t: &[[f32; 256]; 3], rgb: &[u8], out: &mut [f64]) {
    let (t0, t1, t2) = (&t[0], &t[1], &t[2]);
    let mut px = rgb.chunks_exact(24);
    let mut blocks = out.chunks_exact_mut(8);
    for (p8, o8) in (&mut px).zip(&mut blocks) {
        let mut y = [0.0f32; 8];
        for (yk, p) in y.iter_mut().zip(p8.chunks_exact(3)) {
            *yk = t0[p[0] as usize] + t1[p[1] as usize] + t2[p[2] as usize];
        }
        let mut f = [0.0f32; 8];
        for (fk, &yk) in f.iter_mut().zip(&y) {
            let c = fast_cbrt(yk.max(EPSILON));
            let lin = KAPPA * yk + DELTA;
            *fk = if yk > EPSILON { c } else { lin };
        }
        for (o, &fk) in o8.iter_mut().zip(&f) {
            *o = (116.0 * fk - 16.0) as f64;
        }
    }
    for (o, p) in blocks
        .into_remainder()
        .iter_mut()
        .zip(px.remainder().chunks_exact(3))
    {
        let y = t0[p[0] as usize] + t1[p[1] as usize] + t2[p[2] as usize];
        *o = (116.0 * lab_f(y) - 16.0) as f64;
    }
}
}
