//! The VTI formulas of contract sections 3.1–3.3 for one instant, as plain functions of
//! already filtered values. Missing inputs and undefined results are `None`, never zero.

/// Slip below which friction is not measured (contract 3.3).
pub const MIN_SLIP: f64 = 0.01;
/// Traction coefficient below which friction is not measured (contract 3.3).
pub const MIN_TRACTION: f64 = 0.02;
/// Upper clamp of the friction coefficient (contract 3.3).
pub const MAX_FRICTION: f64 = 1.5;

/// Rolling-resistance coefficient (3.1):
/// `(F − m·a − m·g·sin θ) / (m·g·cos θ)`. `None` when `cos θ <= 0`.
pub fn resistance_coefficient(
    force_n: f64,
    mass_kg: f64,
    accel_mps2: f64,
    pitch_rad: f64,
    g_mps2: f64,
) -> Option<f64> {
    let normal_n = mass_kg * g_mps2 * pitch_rad.cos();
    (normal_n > 0.0)
        .then(|| (force_n - mass_kg * accel_mps2 - mass_kg * g_mps2 * pitch_rad.sin()) / normal_n)
}

/// Traction coefficient (3.3): `ψ = F / (m·g·cos θ)`. `None` when `cos θ <= 0`.
pub fn traction_coefficient(
    force_n: f64,
    mass_kg: f64,
    pitch_rad: f64,
    g_mps2: f64,
) -> Option<f64> {
    let normal_n = mass_kg * g_mps2 * pitch_rad.cos();
    (normal_n > 0.0).then(|| force_n / normal_n)
}

/// Slip (3.3): `s = (v_w − v_g) / v_w`. `None` when the rim speed is not positive.
pub fn slip_ratio(rim_speed_mps: f64, ground_speed_mps: f64) -> Option<f64> {
    (rim_speed_mps > 0.0).then(|| (rim_speed_mps - ground_speed_mps) / rim_speed_mps)
}

/// Peak friction coefficient (3.3): `μ = ψ / (1 − exp(−s / s0))`, only where `s >= 0.01` and
/// `ψ >= 0.02`, clamped to `[0, 1.5]`; `None` elsewhere.
pub fn friction_coefficient(traction: f64, slip: f64, slip_constant: f64) -> Option<f64> {
    if !(slip >= MIN_SLIP && traction >= MIN_TRACTION && slip_constant > 0.0) {
        return None;
    }
    let mobilised = 1.0 - (-slip / slip_constant).exp();
    (mobilised > 0.0).then(|| (traction / mobilised).clamp(0.0, MAX_FRICTION))
}

/// Lower bound of the peak friction coefficient where the wheels transmitted traction without
/// measurable slip (`s < 0.01`, `ψ >= 0.02`): the tyre model's mobilised share
/// `1 − exp(−s / s0)` grows with the slip, so a slip under the threshold means
/// `μ ≥ ψ / (1 − exp(−0.01 / s0))`, the friction formula at the threshold. A censored
/// observation (the true value lies above it), not a measurement: the contract's friction
/// label stays missing there. Clamped to `[0, 1.5]`; `None` where the slip is measurable
/// (then [`friction_coefficient`] applies), the traction too small, or `s0` not positive.
pub fn friction_lower_bound(traction: f64, slip: f64, slip_constant: f64) -> Option<f64> {
    if !(slip < MIN_SLIP && traction >= MIN_TRACTION && slip_constant > 0.0) {
        return None;
    }
    let mobilised = 1.0 - (-MIN_SLIP / slip_constant).exp();
    (mobilised > 0.0).then(|| (traction / mobilised).clamp(0.0, MAX_FRICTION))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn formulas_by_hand() {
        // flat: F = 0.05 m g -> 0.05
        let r = resistance_coefficient(0.05 * 50.0 * 9.81, 50.0, 0.0, 0.0, 9.81).unwrap();
        assert!((r - 0.05).abs() < 1e-12);
        // 10 % slope up, accelerating at 0.2: F = m a + m g sin + 0.1 m g cos
        let th: f64 = 0.1f64.atan();
        let f = 50.0 * 0.2 + 50.0 * 9.81 * th.sin() + 0.1 * 50.0 * 9.81 * th.cos();
        let r = resistance_coefficient(f, 50.0, 0.2, th, 9.81).unwrap();
        assert!((r - 0.1).abs() < 1e-12);
        assert!(resistance_coefficient(1.0, 1.0, 0.0, 2.0, 9.81).is_none());
        assert!((traction_coefficient(98.1, 10.0, 0.0, 9.81).unwrap() - 1.0).abs() < 1e-12);
        assert!((slip_ratio(2.0, 1.5).unwrap() - 0.25).abs() < 1e-12);
        assert!(slip_ratio(0.0, 1.0).is_none());
        // μ = 0.3, s0 = 0.08, s = 0.05: ψ = 0.3 (1 − e^(−0.625))
        let psi = 0.3 * (1.0 - (-0.625f64).exp());
        assert!((friction_coefficient(psi, 0.05, 0.08).unwrap() - 0.3).abs() < 1e-12);
        assert!(friction_coefficient(psi, 0.005, 0.08).is_none());
        assert!(friction_coefficient(0.01, 0.05, 0.08).is_none());
        assert_eq!(friction_coefficient(5.0, 0.05, 0.08), Some(1.5));
    }

    #[test]
    fn friction_bound_is_the_formula_at_the_slip_threshold() {
        // μ = 0.9 on asphalt-like ground, ψ = 0.05: the tyre model's slip is
        // s = −s0 ln(1 − ψ/μ) = 0.08 · 0.0572 = 0.0046, under the threshold
        let (mu, psi, s0) = (0.9f64, 0.05f64, 0.08f64);
        let s = -s0 * (1.0 - psi / mu).ln();
        assert!(s < MIN_SLIP);
        assert!(friction_coefficient(psi, s, s0).is_none(), "not measured");
        let b = friction_lower_bound(psi, s, s0).unwrap();
        // 0.05 / (1 − e^(−0.125)) = 0.05 / 0.117503 = 0.42552
        assert!((b - 0.05 / (1.0 - (-0.125f64).exp())).abs() < 1e-12);
        assert!((b - 0.42552).abs() < 1e-4);
        assert!(b <= mu, "a lower bound");
        // slip measurable: a measurement, not a bound; traction too small: nothing
        assert!(friction_lower_bound(psi, 0.02, s0).is_none());
        assert!(friction_lower_bound(0.01, 0.001, s0).is_none());
        assert!(friction_lower_bound(psi, 0.001, 0.0).is_none());
        // a wheel turning slower than the ground (s < 0) while pulling still bounds μ
        assert!(friction_lower_bound(psi, -0.002, s0).is_some());
        assert_eq!(friction_lower_bound(1.0, 0.0, s0), Some(MAX_FRICTION));
    }
}
