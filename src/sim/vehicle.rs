//! The simulated vehicle: a seeded route (straight runs, turns, speed changes with firm
//! accelerations) and the contract's physics per wheel: rolling resistance, the exponential
//! tyre-slip model with the ground's friction, and a vertical disturbance proportional to
//! speed × roughness. Pure functions of the terrain lookup; no rendering, no I/O.

use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

/// Gravity, m/s².
pub const G: f64 = 9.81;

/// True terrain values under a point.
pub type Ground = crate::vti::Vti<f64>;

/// The vehicle's parameters (from the robot file).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VehicleParams {
    pub mass_kg: f64,
    pub wheel_radius_m: f64,
    pub track_width_m: f64,
    pub wheelbase_m: f64,
    pub tire_slip_constant: f64,
}

impl VehicleParams {
    pub fn from_robot(r: &crate::robot::Robot) -> Self {
        Self {
            mass_kg: r.vehicle.mass_kg,
            wheel_radius_m: r.vehicle.wheel_radius_m,
            track_width_m: r.vehicle.track_width_m,
            wheelbase_m: r.vehicle.wheelbase_m,
            tire_slip_constant: r.vehicle.tire_slip_constant,
        }
    }

    /// Wheel positions in base_footprint (x forward, y left), in the order front-left,
    /// front-right, rear-left, rear-right (the robot file's joint order).
    pub fn wheel_offsets(&self) -> [(f64, f64); 4] {
        let (hx, hy) = (self.wheelbase_m / 2.0, self.track_width_m / 2.0);
        [(hx, hy), (hx, -hy), (-hx, hy), (-hx, -hy)]
    }
}

/// What kind of route to drive.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum RouteKind {
    /// Straight runs, turns and speed changes, turning back towards the origin when far out.
    #[default]
    Mixed,
    /// Straight along the heading at a steady speed after the start.
    Straight { speed_mps: f64 },
    /// A circle of the given radius (positive: to the left).
    Circle { radius_m: f64, speed_mps: f64 },
}

/// A commanded segment.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Segment {
    duration_s: f64,
    speed_mps: f64,
    yaw_rate: f64,
    max_accel: f64,
}

/// The vehicle's true state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct State {
    pub t_s: f64,
    pub x: f64,
    pub y: f64,
    pub yaw: f64,
    /// Ground speed, m/s.
    pub speed: f64,
    pub accel: f64,
    pub yaw_rate: f64,
}

/// One physics step's measurements, noise-free.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Wheels {
    /// rad/s, per wheel.
    pub velocity: [f64; 4],
    /// N·m at the wheel, per wheel.
    pub effort: [f64; 4],
    /// The ground under each wheel.
    pub ground: [Ground; 4],
    /// Slip per wheel.
    pub slip: [f64; 4],
}

/// Inverts the tyre model ψ = μ(1 − exp(−s/s0)) for the slip; braking (ψ < 0) is symmetric.
/// Beyond 98 % of the available grip the wheel spins (s = 0.3).
pub fn slip_for(psi: f64, mu: f64, s0: f64) -> f64 {
    let mag = psi.abs();
    let s = if mu <= 0.0 || mag >= 0.98 * mu {
        0.3
    } else {
        -s0 * (1.0 - mag / mu).ln()
    };
    s.copysign(psi)
}

/// The route and the vehicle moving along it.
pub struct Vehicle {
    params: VehicleParams,
    kind: RouteKind,
    rng: Xoshiro256PlusPlus,
    segment: Segment,
    segment_left_s: f64,
    state: State,
    wheel_angle: [f64; 4],
    start_s: f64,
    half_extent_m: f64,
}

impl Vehicle {
    /// A vehicle at rest at the origin facing +x. It waits `start_s` seconds before moving.
    pub fn new(params: VehicleParams, kind: RouteKind, seed: u64, half_extent_m: f64) -> Self {
        Self {
            params,
            kind,
            rng: Xoshiro256PlusPlus::seed_from_u64(seed ^ 0x5eed_0fd2_1e00),
            segment: Segment {
                duration_s: 0.0,
                speed_mps: 0.0,
                yaw_rate: 0.0,
                max_accel: 0.5,
            },
            segment_left_s: 0.0,
            state: State::default(),
            wheel_angle: [0.0; 4],
            start_s: 1.0,
            half_extent_m,
        }
    }

    pub fn state(&self) -> &State {
        &self.state
    }
    pub fn wheel_angles(&self) -> &[f64; 4] {
        &self.wheel_angle
    }

    fn next_segment(&mut self) -> Segment {
        match self.kind {
            RouteKind::Straight { speed_mps } => Segment {
                duration_s: f64::INFINITY,
                speed_mps,
                yaw_rate: 0.0,
                max_accel: 0.6,
            },
            RouteKind::Circle {
                radius_m,
                speed_mps,
            } => Segment {
                duration_s: f64::INFINITY,
                speed_mps,
                yaw_rate: speed_mps / radius_m,
                max_accel: 0.6,
            },
            RouteKind::Mixed => {
                let r = &mut self.rng;
                let speed = r.gen_range(0.8..2.0);
                let firm = r.gen_bool(0.35);
                let max_accel = if firm {
                    r.gen_range(0.9..1.4)
                } else {
                    r.gen_range(0.2..0.45)
                };
                let s = &self.state;
                let far = s.x.hypot(s.y) > 0.5 * self.half_extent_m;
                let turn = far || r.gen_bool(0.4);
                let yaw_rate = if !turn {
                    0.0
                } else if far {
                    // Turn towards the origin.
                    let to_origin = (-s.y).atan2(-s.x);
                    let d = wrap(to_origin - s.yaw);
                    0.35 * d.signum()
                } else {
                    r.gen_range(0.15..0.45) * if r.gen_bool(0.5) { 1.0 } else { -1.0 }
                };
                Segment {
                    duration_s: if turn {
                        r.gen_range(2.0..5.0)
                    } else {
                        r.gen_range(4.0..10.0)
                    },
                    speed_mps: speed,
                    yaw_rate,
                    max_accel,
                }
            }
        }
    }

    /// Advances by `dt_s` and returns the wheels' true measurements.
    pub fn step(&mut self, dt_s: f64, ground_at: &impl Fn(f64, f64) -> Ground) -> Wheels {
        let p = self.params;
        let moving = self.state.t_s >= self.start_s;
        if moving {
            self.segment_left_s -= dt_s;
            if self.segment_left_s <= 0.0 {
                self.segment = self.next_segment();
                self.segment_left_s = self.segment.duration_s;
            }
        }
        let (v_cmd, w_cmd, a_max) = if moving {
            (
                self.segment.speed_mps,
                self.segment.yaw_rate,
                self.segment.max_accel,
            )
        } else {
            (0.0, 0.0, 0.5)
        };
        let s = &mut self.state;
        let a = ((v_cmd - s.speed) / 0.4).clamp(-a_max, a_max);
        s.speed = (s.speed + a * dt_s).max(0.0);
        s.accel = a;
        // Yaw rate follows its command with a short lag; no turning on the spot.
        let w_target = if s.speed > 0.05 { w_cmd } else { 0.0 };
        s.yaw_rate += (w_target - s.yaw_rate) * (dt_s / 0.3).min(1.0);
        s.yaw = wrap(s.yaw + s.yaw_rate * dt_s);
        s.x += s.speed * s.yaw.cos() * dt_s;
        s.y += s.speed * s.yaw.sin() * dt_s;
        s.t_s += dt_s;

        let (c, sn) = (s.yaw.cos(), s.yaw.sin());
        let normal = p.mass_kg * G / 4.0;
        let mut out = Wheels {
            velocity: [0.0; 4],
            effort: [0.0; 4],
            ground: [Ground {
                resistance: 0.0,
                roughness: 0.0,
                friction: 1.0,
            }; 4],
            slip: [0.0; 4],
        };
        for (i, (ox, oy)) in p.wheel_offsets().into_iter().enumerate() {
            let gx = s.x + c * ox - sn * oy;
            let gy = s.y + sn * ox + c * oy;
            let ground = ground_at(gx, gy);
            let force = if s.speed > 1e-3 || a > 0.0 {
                ground.resistance * normal + p.mass_kg * a / 4.0
            } else {
                0.0
            };
            let psi = force / normal;
            let slip = if s.speed > 1e-3 {
                slip_for(psi, ground.friction, p.tire_slip_constant)
            } else {
                0.0
            };
            let side_speed = s.speed - s.yaw_rate * oy;
            let rim = side_speed / (1.0 - slip);
            out.velocity[i] = rim / p.wheel_radius_m;
            out.effort[i] = force * p.wheel_radius_m;
            out.ground[i] = ground;
            out.slip[i] = slip;
            self.wheel_angle[i] += out.velocity[i] * dt_s;
        }
        out
    }
}

/// Wraps an angle to (−π, π].
pub fn wrap(a: f64) -> f64 {
    let mut a = a % std::f64::consts::TAU;
    if a > std::f64::consts::PI {
        a -= std::f64::consts::TAU;
    } else if a <= -std::f64::consts::PI {
        a += std::f64::consts::TAU;
    }
    a
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params() -> VehicleParams {
        VehicleParams::from_robot(&crate::robot::Robot::builtin())
    }

    #[test]
    fn slip_inverts_the_tyre_model() {
        for (psi, mu) in [(0.05, 0.3), (0.1, 0.12), (0.2, 0.9)] {
            let s = slip_for(psi, mu, 0.08);
            let back = mu * (1.0 - (-s / 0.08f64).exp());
            assert!((back - psi).abs() < 1e-12, "{psi} {mu} {s} {back}");
        }
        assert!(slip_for(-0.05, 0.3, 0.08) < 0.0);
    }

    #[test]
    fn steady_straight_drive_measures_the_contract_quantities() {
        let ground = Ground {
            resistance: 0.1,
            roughness: 1.0,
            friction: 0.3,
        };
        let mut v = Vehicle::new(params(), RouteKind::Straight { speed_mps: 1.5 }, 1, 100.0);
        let mut w = None;
        for _ in 0..2000 {
            w = Some(v.step(0.01, &|_, _| ground));
        }
        let w = w.unwrap();
        let p = params();
        let s = v.state();
        assert!((s.speed - 1.5).abs() < 1e-6 && s.accel.abs() < 1e-6);
        // Contract 3.1: resistance = F / (m g) on flat ground at constant speed.
        let f: f64 = w.effort.iter().sum::<f64>() / p.wheel_radius_m;
        assert!((f / (p.mass_kg * G) - 0.1).abs() < 1e-9);
        // Contract 3.3: μ = ψ / (1 − exp(−s/s0)) from the mean rim speed.
        let vw = p.wheel_radius_m * w.velocity.iter().sum::<f64>() / 4.0;
        let slip = (vw - s.speed) / vw;
        let psi = f / (p.mass_kg * G);
        let mu = psi / (1.0 - (-slip / p.tire_slip_constant).exp());
        assert!((mu - 0.3).abs() < 1e-9, "{mu}");
    }

    #[test]
    fn circle_keeps_its_radius() {
        let ground = Ground {
            resistance: 0.02,
            roughness: 0.3,
            friction: 0.9,
        };
        let mut v = Vehicle::new(
            params(),
            RouteKind::Circle {
                radius_m: 5.0,
                speed_mps: 1.0,
            },
            1,
            100.0,
        );
        for _ in 0..6000 {
            v.step(0.01, &|_, _| ground);
        }
        let s = v.state();
        assert!((s.yaw_rate - 0.2).abs() < 1e-6);
        // Outer (right-hand, in a left turn) wheels turn faster than inner ones.
        let w = v.step(0.01, &|_, _| ground);
        assert!(w.velocity[1] > w.velocity[0]);
    }

    #[test]
    fn mixed_route_stays_in_the_world_and_accelerates_firmly() {
        let ground = Ground {
            resistance: 0.02,
            roughness: 0.3,
            friction: 0.9,
        };
        let mut v = Vehicle::new(params(), RouteKind::Mixed, 7, 60.0);
        let mut max_a: f64 = 0.0;
        let mut max_r: f64 = 0.0;
        for _ in 0..60_000 {
            v.step(0.01, &|_, _| ground);
            max_a = max_a.max(v.state().accel.abs());
            max_r = max_r.max(v.state().x.hypot(v.state().y));
        }
        assert!(max_a > 0.8, "{max_a}");
        assert!(max_r < 60.0, "{max_r}");
    }
}
