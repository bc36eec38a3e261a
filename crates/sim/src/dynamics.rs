//! The ego vehicle's "truth": a dynamic single-track (bicycle) model.
//!
//! SPEC §2 requires that the simulated ego is *not* the kinematic bicycle the learned ego model
//! uses (thesis §4.2.1), so that the fitted model's accuracy means something. This model differs
//! from it in the ways a real car does:
//!
//! * **Tyres that saturate.** Each axle's lateral force follows a simplified Pacejka "magic
//!   formula" `F = D·sin(C·atan(B·α))` with peak `D = μ·F_z` and initial slope `B·C·D` equal to the
//!   axle's cornering stiffness, reduced by a friction ellipse when the axle also transmits a
//!   longitudinal force. Lateral acceleration therefore levels off near `μ·g`, and the car
//!   understeers (rear axle stiffer per unit load than the front).
//! * **Load transfer.** Axle loads shift with the longitudinal acceleration of the previous
//!   sub-step (`ΔF_z = m·a_x·h_cg / L`), so hard braking lightens the rear axle.
//! * **Actuators with lag and rate limits.** Road-wheel angle, throttle and brake each follow
//!   their command through a first-order lag `u̇ = (u_cmd − u)/τ`, clipped to a maximum rate.
//! * **Powertrain.** Front-wheel drive; the tractive force is `throttle · min(F_max, P_max / v)`
//!   (constant force at low speed, constant power above `P_max / F_max` ≈ 18 m/s), limited by
//!   traction. Brakes act on both axles (70 % front), each limited by its axle's grip (ABS).
//! * **Resistances.** Rolling resistance `C_rr·m·g` and aerodynamic drag `½·ρ·C_dA·v²`.
//! * **Low-speed blend.** Slip angles are singular as `v → 0`, so below [`VehicleParams::blend_low`]
//!   the lateral velocity and yaw rate are those of the kinematic bicycle, above
//!   [`VehicleParams::blend_high`] those of the dynamic model, with a smoothstep blend in between.
//!
//! Brakes and rolling resistance can stop the car but never push it back. Only the reverse gear
//! ([`Control::reverse`]) drives it backwards, at manoeuvring speeds (up to
//! [`VehicleParams::max_reverse_speed`]), where its lateral motion is the kinematic bicycle's:
//! the low-speed blend's regime, which holds in either direction.
//!
//! The reference point `(x, y)` is the centre of gravity, which is also the centre of the
//! vehicle's box (front overhang 1.10 m, rear overhang 0.95 m with the default parameters).
//! One call to [`Vehicle::step`] advances [`crate::DT`] = 0.05 s in
//! [`VehicleParams::substeps`] explicit-Euler sub-steps (5 ms with the default 10), which keeps the
//! lateral dynamics stable down to the blend speed.

use serde::{Deserialize, Serialize};
use tarmac_geom::wrap_angle;

use crate::control::{Control, ControlWarning};

/// Standard gravity, m/s².
pub const GRAVITY: f64 = 9.81;

/// Physical parameters of the ego vehicle. The defaults describe a mid-size front-wheel-drive
/// sedan (the size of CARLA's Lincoln MKZ, the thesis's ego); each field says its unit and why.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VehicleParams {
    /// Box length, m (4.9: SPEC §1, the thesis code's value).
    pub length: f64,
    /// Box width, m (2.1: SPEC §1, the thesis code's value, mirrors included).
    pub width: f64,
    /// Mass, kg (1700: kerb weight of a mid-size sedan plus a driver).
    pub mass: f64,
    /// Yaw moment of inertia about the centre of gravity, kg·m² (2900: `m·k²` with a radius of
    /// gyration `k ≈ 1.3 m`, typical for sedans).
    pub yaw_inertia: f64,
    /// Distance from the centre of gravity to the front axle, m (1.35).
    pub lf: f64,
    /// Distance from the centre of gravity to the rear axle, m (1.50; wheelbase 2.85 m like the
    /// MKZ, slightly front-heavy as front-wheel-drive cars are).
    pub lr: f64,
    /// Height of the centre of gravity, m (0.55), for longitudinal load transfer.
    pub cg_height: f64,
    /// Front axle cornering stiffness, N/rad (100 000: two tyres of ~50 kN/rad).
    pub cornering_stiffness_front: f64,
    /// Rear axle cornering stiffness, N/rad (140 000). Stiffer per unit load than the front,
    /// which makes the car understeer (≈ 1.8°/g with the defaults), as production cars do.
    pub cornering_stiffness_rear: f64,
    /// Front tyre–road friction coefficient μ (0.9: dry asphalt).
    pub friction: f64,
    /// Rear tyre–road friction coefficient (1.0). Production cars are tuned to understeer at the
    /// limit (tyre widths, compounds, suspension); with equal coefficients both axles would
    /// saturate together and lift-off load transfer would spin the car in any hard turn.
    pub friction_rear: f64,
    /// Pacejka shape factor `C` (1.4: lateral-force curve with a mild fall-off past the peak).
    pub pacejka_shape: f64,
    /// Road-wheel angle at full steering lock, rad (35° = 0.611: typical of sedans, giving a
    /// turning circle of about 10 m at the kerb).
    pub max_steer: f64,
    /// Steering actuator time constant, s (0.1).
    pub steer_tau: f64,
    /// Maximum road-wheel angle rate, rad/s (1.2: lock to centre in half a second).
    pub steer_rate: f64,
    /// Throttle (engine response) time constant, s (0.2).
    pub throttle_tau: f64,
    /// Maximum throttle rate, 1/s (5).
    pub throttle_rate: f64,
    /// Brake (hydraulic) time constant, s (0.08).
    pub brake_tau: f64,
    /// Maximum brake rate, 1/s (8).
    pub brake_rate: f64,
    /// Maximum tractive force at the wheels, N (6000: ≈ 3.5 m/s² at full throttle from rest).
    pub max_drive_force: f64,
    /// Maximum power at the wheels, W (110 000: drivetrain losses taken off a ~150 kW engine).
    pub max_power: f64,
    /// Total brake force at full pedal, N (14 200: ≈ 0.85 g).
    pub max_brake_force: f64,
    /// Share of the brake force on the front axle (0.7).
    pub brake_front_share: f64,
    /// Rolling resistance coefficient (0.012: car tyres on asphalt).
    pub rolling_resistance: f64,
    /// Drag area `C_d·A`, m² (0.67: `C_d` 0.29 × frontal area 2.3 m²).
    pub drag_area: f64,
    /// Air density, kg/m³ (1.2).
    pub air_density: f64,
    /// Below this speed (m/s) the lateral motion is purely kinematic (1.5).
    pub blend_low: f64,
    /// Above this speed (m/s) the lateral motion is purely dynamic (3.0).
    pub blend_high: f64,
    /// Explicit-Euler sub-steps per [`crate::DT`] (10).
    pub substeps: u32,
    /// Top speed in the reverse gear, m/s (2.5: the tractive force fades to 0 there). Reversing is
    /// for manoeuvring, at speeds where the kinematic bicycle describes the lateral motion.
    pub max_reverse_speed: f64,
}

impl Default for VehicleParams {
    fn default() -> Self {
        VehicleParams {
            length: 4.9,
            width: 2.1,
            mass: 1700.0,
            yaw_inertia: 2900.0,
            lf: 1.35,
            lr: 1.50,
            cg_height: 0.55,
            cornering_stiffness_front: 100_000.0,
            cornering_stiffness_rear: 140_000.0,
            friction: 0.9,
            friction_rear: 1.0,
            pacejka_shape: 1.4,
            max_steer: 35f64.to_radians(),
            steer_tau: 0.1,
            steer_rate: 1.2,
            throttle_tau: 0.2,
            throttle_rate: 5.0,
            brake_tau: 0.08,
            brake_rate: 8.0,
            max_drive_force: 6000.0,
            max_power: 110_000.0,
            max_brake_force: 14_200.0,
            brake_front_share: 0.7,
            rolling_resistance: 0.012,
            drag_area: 0.67,
            air_density: 1.2,
            blend_low: 1.5,
            blend_high: 3.0,
            substeps: 10,
            max_reverse_speed: 2.5,
        }
    }
}

impl VehicleParams {
    /// Wheelbase `lf + lr`, m.
    pub fn wheelbase(&self) -> f64 {
        self.lf + self.lr
    }

    /// Linear-range understeer gradient `K = m/L·(lr/C_f − lf/C_r)` in rad per m/s² of lateral
    /// acceleration: in steady cornering `δ = L/R + K·a_y`.
    pub fn understeer_gradient(&self) -> f64 {
        self.mass / self.wheelbase()
            * (self.lr / self.cornering_stiffness_front - self.lf / self.cornering_stiffness_rear)
    }
}

/// The full dynamic state of the vehicle.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct VehicleState {
    /// Centre of gravity, world x (m).
    pub x: f64,
    /// Centre of gravity, world y (m).
    pub y: f64,
    /// Heading, rad, counter-clockwise from +x, wrapped to `(-π, π]`.
    pub yaw: f64,
    /// Longitudinal velocity in the body frame, m/s (negative only in the reverse gear).
    pub vx: f64,
    /// Lateral velocity in the body frame, m/s (+ is to the left).
    pub vy: f64,
    /// Yaw rate, rad/s (+ is counter-clockwise).
    pub yaw_rate: f64,
    /// Actual road-wheel angle, rad (+ is left).
    pub steer_angle: f64,
    /// Actual throttle after the actuator lag, `[0, 1]`.
    pub throttle: f64,
    /// Actual brake after the actuator lag, `[0, 1]`.
    pub brake: f64,
    /// Longitudinal acceleration of the last sub-step, m/s² (drives the load transfer).
    pub long_accel: f64,
}

impl VehicleState {
    /// Speed, the magnitude of the velocity, m/s.
    pub fn speed(&self) -> f64 {
        self.vx.hypot(self.vy)
    }

    /// The speed with the sign of the longitudinal velocity: negative while reversing.
    pub fn signed_speed(&self) -> f64 {
        if self.vx < 0.0 {
            -self.speed()
        } else {
            self.speed()
        }
    }
}

/// The ego vehicle: its parameters and state.
#[derive(Debug, Clone, PartialEq)]
pub struct Vehicle {
    /// Physical parameters.
    pub params: VehicleParams,
    /// Current state.
    pub state: VehicleState,
}

/// What one [`Vehicle::step`] reports besides the new state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DynamicsStep {
    /// Set when the control had NaN or out-of-range fields that were repaired.
    pub warning: ControlWarning,
}

fn smoothstep(t: f64) -> f64 {
    let t = t.clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// First-order lag with a rate limit, one explicit sub-step of length `h`.
fn actuate(value: f64, command: f64, tau: f64, rate: f64, h: f64) -> f64 {
    let wanted = (command - value) / tau.max(h);
    value + wanted.clamp(-rate, rate) * h
}

impl Vehicle {
    /// A vehicle at `(x, y)` heading `yaw`, moving straight ahead at `speed` m/s with released
    /// pedals and straight wheels. A negative or non-finite speed is taken as 0.
    pub fn new(params: VehicleParams, x: f64, y: f64, yaw: f64, speed: f64) -> Vehicle {
        let vx = if speed.is_finite() {
            speed.max(0.0)
        } else {
            0.0
        };
        Vehicle {
            params,
            state: VehicleState {
                x,
                y,
                yaw: wrap_angle(yaw),
                vx,
                ..VehicleState::default()
            },
        }
    }

    /// Advances the vehicle by [`crate::DT`] under `control` (sanitised first: see
    /// [`Control::sanitized`]).
    pub fn step(&mut self, control: Control) -> DynamicsStep {
        let (control, warning) = control.sanitized();
        let p = &self.params;
        let n = p.substeps.max(1);
        let h = crate::DT / f64::from(n);
        let l = p.wheelbase();
        let (mu, mu_rear) = (p.friction, p.friction_rear);
        let steer_cmd = control.steer * p.max_steer;
        let s = &mut self.state;
        for _ in 0..n {
            s.steer_angle = actuate(s.steer_angle, steer_cmd, p.steer_tau, p.steer_rate, h)
                .clamp(-p.max_steer, p.max_steer);
            // In the reverse gear the engine cannot push a car that still rolls forwards.
            let throttle_cmd = if control.reverse && s.vx > 0.0 {
                0.0
            } else {
                control.throttle
            };
            s.throttle = actuate(s.throttle, throttle_cmd, p.throttle_tau, p.throttle_rate, h)
                .clamp(0.0, 1.0);
            s.brake = actuate(s.brake, control.brake, p.brake_tau, p.brake_rate, h).clamp(0.0, 1.0);
            if s.vx < 0.0 || (control.reverse && s.vx <= 0.0) {
                backward_substep(p, s, control.reverse, h);
                continue;
            }

            // Axle loads with longitudinal transfer, kept positive.
            let transfer = p.mass * s.long_accel * p.cg_height / l;
            let fz_front = (p.mass * GRAVITY * p.lr / l - transfer).max(0.1 * p.mass * GRAVITY);
            let fz_rear = (p.mass * GRAVITY * p.lf / l + transfer).max(0.1 * p.mass * GRAVITY);

            // Longitudinal tyre forces: drive on the front axle, brakes on both, each within grip.
            let drive = s.throttle * p.max_drive_force.min(p.max_power / s.vx.max(1.0));
            let brake_front = s.brake * p.max_brake_force * p.brake_front_share;
            let brake_rear = s.brake * p.max_brake_force * (1.0 - p.brake_front_share);
            let fx_front = (drive - brake_front).clamp(-mu * fz_front, mu * fz_front);
            let fx_rear = (-brake_rear).max(-mu_rear * fz_rear);

            // Lateral tyre forces: simplified Pacejka, friction ellipse with the longitudinal force.
            let vx_safe = s.vx.max(0.1);
            let alpha_front = s.steer_angle - (s.vy + p.lf * s.yaw_rate).atan2(vx_safe);
            let alpha_rear = -(s.vy - p.lr * s.yaw_rate).atan2(vx_safe);
            let lateral = |alpha: f64, peak: f64, stiffness: f64, fx: f64| -> f64 {
                let b = stiffness / (p.pacejka_shape * peak);
                let pure = peak * (p.pacejka_shape * (b * alpha).atan()).sin();
                let usable = (1.0 - (fx / peak).powi(2)).max(0.0).sqrt();
                pure * usable
            };
            let fy_front = lateral(
                alpha_front,
                mu * fz_front,
                p.cornering_stiffness_front,
                fx_front,
            );
            let fy_rear = lateral(
                alpha_rear,
                mu_rear * fz_rear,
                p.cornering_stiffness_rear,
                fx_rear,
            );

            // Below the blend speed slip angles mean nothing: the tyres' lateral forces then
            // neither drag the car back nor turn it (the kinematic model below does).
            let w_now = smoothstep((s.vx - p.blend_low) / (p.blend_high - p.blend_low));
            let (fy_front, fy_rear) = (w_now * fy_front, w_now * fy_rear);
            let (sin_d, cos_d) = s.steer_angle.sin_cos();
            let fx_body_front = fx_front * cos_d - fy_front * sin_d;
            let fy_body_front = fx_front * sin_d + fy_front * cos_d;
            let resist = p.rolling_resistance * p.mass * GRAVITY
                + 0.5 * p.air_density * p.drag_area * s.vx * s.vx;

            let ax = (fx_body_front + fx_rear - resist) / p.mass;
            let vx_dot = ax + s.vy * s.yaw_rate;
            let vy_dot = (fy_body_front + fy_rear) / p.mass - s.vx * s.yaw_rate;
            let r_dot = (p.lf * fy_body_front - p.lr * fy_rear) / p.yaw_inertia;

            // Brakes and rolling resistance can stop the car but never push it backwards.
            let vx_new = (s.vx + vx_dot * h).max(0.0);
            let vy_dyn = s.vy + vy_dot * h;
            let r_dyn = s.yaw_rate + r_dot * h;
            s.long_accel = (vx_new - s.vx) / h;

            // Kinematic bicycle at the same longitudinal speed, blended in at low speed.
            let (vy_kin, r_kin) = kinematic_lateral(p, vx_new, s.steer_angle);
            let w = smoothstep((vx_new - p.blend_low) / (p.blend_high - p.blend_low));
            s.vx = vx_new;
            s.vy = w * vy_dyn + (1.0 - w) * vy_kin;
            s.yaw_rate = w * r_dyn + (1.0 - w) * r_kin;
            advance_pose(s, h);
        }
        DynamicsStep { warning }
    }
}

/// One sub-step of a car that stands in the reverse gear or rolls backwards: the kinematic
/// bicycle, with the gear's push against brakes and resistances. A car rolling backwards is
/// stopped, not pushed forwards, by them; with the forward gear engaged the drive also slows it,
/// and the forward model takes over once it stands.
fn backward_substep(p: &VehicleParams, s: &mut VehicleState, reverse: bool, h: f64) {
    let push = if reverse {
        let fade = (1.0 + s.vx / p.max_reverse_speed.max(0.1)).clamp(0.0, 1.0);
        -s.throttle * p.max_drive_force * fade
    } else {
        s.throttle * p.max_drive_force
    };
    let resist = s.brake * p.max_brake_force
        + p.rolling_resistance * p.mass * GRAVITY
        + 0.5 * p.air_density * p.drag_area * s.vx * s.vx;
    let force = if s.vx < 0.0 {
        push + resist
    } else if push.abs() > resist {
        push - resist.copysign(push)
    } else {
        0.0
    };
    let mut vx_new = s.vx + force / p.mass * h;
    if s.vx < 0.0 && vx_new > 0.0 {
        vx_new = 0.0;
    }
    s.long_accel = (vx_new - s.vx) / h;
    s.vx = vx_new;
    (s.vy, s.yaw_rate) = kinematic_lateral(p, vx_new, s.steer_angle);
    advance_pose(s, h);
}

/// The kinematic bicycle's lateral velocity and yaw rate at longitudinal speed `vx` (either sign)
/// and road-wheel angle `steer_angle`.
fn kinematic_lateral(p: &VehicleParams, vx: f64, steer_angle: f64) -> (f64, f64) {
    let (l, tan_d) = (p.wheelbase(), steer_angle.tan());
    (vx * p.lr * tan_d / l, vx * tan_d / l)
}

/// Moves the pose one sub-step of length `h` along the body-frame velocity.
fn advance_pose(s: &mut VehicleState, h: f64) {
    let (sin_y, cos_y) = s.yaw.sin_cos();
    s.x += (s.vx * cos_y - s.vy * sin_y) * h;
    s.y += (s.vx * sin_y + s.vy * cos_y) * h;
    s.yaw = wrap_angle(s.yaw + s.yaw_rate * h);
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Runs at a held speed (a PI loop on the throttle) with the given steering for `seconds`,
    /// returning the vehicle.
    fn hold_speed(v_ref: f64, steer: impl Fn(f64) -> f64, seconds: f64) -> (Vehicle, f64) {
        let mut car = Vehicle::new(VehicleParams::default(), 0.0, 0.0, 0.0, v_ref);
        let mut integral = 0.0;
        let mut max_lat = 0.0f64;
        let steps = (seconds / crate::DT) as usize;
        for k in 0..steps {
            let err = v_ref - car.state.speed();
            integral += err * crate::DT;
            let u = 0.5 * err + 0.2 * integral;
            car.step(Control {
                throttle: u.clamp(0.0, 1.0),
                brake: (-u).clamp(0.0, 1.0),
                steer: steer(k as f64 * crate::DT),
                reverse: false,
            });
            max_lat = max_lat.max((car.state.speed() * car.state.yaw_rate).abs());
        }
        (car, max_lat)
    }

    /// Steady cornering in the linear tyre range: the yaw rate matches the single-track theory
    /// `r = v·δ / (L + K·v²)` within 5 % and is below the kinematic `v·tan δ / L` (understeer).
    #[test]
    fn steady_state_cornering_understeers_as_linear_theory_predicts() {
        let p = VehicleParams::default();
        let v = 10.0;
        let steer = 0.1;
        let (car, _) = hold_speed(v, |_| steer, 20.0);
        let delta = steer * p.max_steer;
        let speed = car.state.speed();
        let r = car.state.yaw_rate;
        let kinematic = speed * delta.tan() / p.wheelbase();
        let linear = speed * delta / (p.wheelbase() + p.understeer_gradient() * speed * speed);
        assert!((speed - v).abs() < 0.1, "speed {speed}");
        assert!(r < kinematic, "r {r} should be below kinematic {kinematic}");
        assert!(
            ((r - linear) / linear).abs() < 0.05,
            "r {r} vs linear theory {linear}"
        );
    }

    /// Ramping the steering up at 12 m/s: the lateral acceleration levels off between 0.8 and
    /// 1.02 of the front axle's `μ·g` (the car understeers at the limit, it does not spin)
    /// instead of growing as the kinematic model's `v²·tan δ / L` would.
    #[test]
    fn lateral_acceleration_saturates_near_mu_g() {
        let p = VehicleParams::default();
        let (car, max_lat) = hold_speed(12.0, |t| (t / 10.0).min(1.0), 14.0);
        assert!(
            car.state.vy.abs() < 1.0,
            "sliding sideways: vy {}",
            car.state.vy
        );
        let mu_g = p.friction * GRAVITY;
        assert!(
            max_lat > 0.8 * mu_g && max_lat < 1.02 * mu_g,
            "max lateral acceleration {max_lat} vs μg {mu_g}"
        );
        let kinematic = 12.0f64.powi(2) * p.max_steer.tan() / p.wheelbase();
        assert!(kinematic > 2.0 * mu_g);
    }

    /// Full brake from 10 m/s stops within 6–12 m (≈ 6 m at 0.85 g plus the brake lag) and the
    /// car stays stopped, never rolling backwards.
    #[test]
    fn braking_distance_from_10_mps() {
        let mut car = Vehicle::new(VehicleParams::default(), 0.0, 0.0, 0.0, 10.0);
        for _ in 0..200 {
            car.step(Control::BRAKE);
        }
        let d = car.state.x;
        assert!((6.0..=12.0).contains(&d), "braking distance {d}");
        assert_eq!(car.state.vx, 0.0);
        assert!(car.state.y.abs() < 1e-9);
    }

    /// Full throttle for five minutes reaches the top speed where wheel power balances drag and
    /// rolling resistance: 62 m/s (223 km/h) with the defaults, within 2 %.
    #[test]
    fn top_speed_is_where_power_balances_resistance() {
        let p = VehicleParams::default();
        let mut car = Vehicle::new(p.clone(), 0.0, 0.0, 0.0, 0.0);
        for _ in 0..6000 {
            car.step(Control {
                throttle: 1.0,
                brake: 0.0,
                steer: 0.0,
                reverse: false,
            });
        }
        // Solve P = (C_rr·m·g + ½ρC_dA·v²)·v by bisection.
        let (mut lo, mut hi) = (1.0, 200.0);
        for _ in 0..100 {
            let v: f64 = 0.5 * (lo + hi);
            let need = (p.rolling_resistance * p.mass * GRAVITY
                + 0.5 * p.air_density * p.drag_area * v * v)
                * v;
            if need > p.max_power { hi = v } else { lo = v }
        }
        let v = car.state.speed();
        assert!((45.0..=70.0).contains(&v), "top speed {v}");
        assert!((v - lo).abs() / lo < 0.02, "top speed {v} vs balance {lo}");
    }

    /// From rest at full lock, the low-speed motion is kinematic: the yaw rate is `v·tan δ / L`.
    #[test]
    fn low_speed_turning_is_kinematic() {
        let p = VehicleParams::default();
        let mut car = Vehicle::new(p.clone(), 0.0, 0.0, 0.0, 0.0);
        for _ in 0..40 {
            car.step(Control {
                throttle: 0.1,
                brake: 0.0,
                steer: 1.0,
                reverse: false,
            });
        }
        let v = car.state.vx;
        assert!(v > 0.2 && v < p.blend_low, "speed {v}");
        let expected = v * car.state.steer_angle.tan() / p.wheelbase();
        assert!((car.state.steer_angle - p.max_steer).abs() < 1e-3);
        assert!((car.state.yaw_rate - expected).abs() < 1e-9);
    }

    /// Actuators lag: one step after a full-lock command the wheels are far from full lock, and
    /// after a second they are there.
    #[test]
    fn steering_lags_and_is_rate_limited() {
        let p = VehicleParams::default();
        let mut car = Vehicle::new(p.clone(), 0.0, 0.0, 0.0, 5.0);
        let full = Control {
            throttle: 0.0,
            brake: 0.0,
            steer: -1.0,
            reverse: false,
        };
        car.step(full);
        assert!(car.state.steer_angle > -p.steer_rate * crate::DT - 1e-12);
        for _ in 0..20 {
            car.step(full);
        }
        assert!((car.state.steer_angle + p.max_steer).abs() < 0.01);
    }

    fn reverse(throttle: f64, steer: f64) -> Control {
        Control {
            throttle,
            brake: 0.0,
            steer,
            reverse: true,
        }
    }

    /// Full throttle in the reverse gear backs the car up straight, at no more than the reverse
    /// top speed, and reaches most of it.
    #[test]
    fn reverse_gear_backs_up_at_a_bounded_speed() {
        let p = VehicleParams::default();
        let mut car = Vehicle::new(p.clone(), 0.0, 0.0, 0.0, 0.0);
        for _ in 0..200 {
            car.step(reverse(1.0, 0.0));
            assert!(car.state.vx <= 0.0 && car.state.vx >= -p.max_reverse_speed);
        }
        assert!(
            car.state.vx < -0.8 * p.max_reverse_speed,
            "vx {}",
            car.state.vx
        );
        assert!(car.state.x < -10.0, "x {}", car.state.x);
        assert!(car.state.y.abs() < 1e-9 && car.state.yaw.abs() < 1e-12);
        assert!(car.state.signed_speed() < 0.0 && car.state.speed() > 0.0);
    }

    /// Engaged while rolling forwards, the reverse gear's throttle does nothing until the car has
    /// stopped (by rolling resistance and drag alone here); then it backs up.
    #[test]
    fn reverse_while_rolling_forwards_waits_for_the_stop() {
        let mut car = Vehicle::new(VehicleParams::default(), 0.0, 0.0, 0.0, 1.0);
        let mut last_vx = car.state.vx;
        let mut stopped_at = None;
        for k in 0..400 {
            car.step(reverse(1.0, 0.0));
            if stopped_at.is_none() {
                assert!(
                    car.state.vx <= last_vx + 1e-12,
                    "sped up forwards at step {k}"
                );
                if car.state.vx <= 0.0 {
                    stopped_at = Some(car.state.x);
                }
            }
            last_vx = car.state.vx;
        }
        let stop_x = stopped_at.expect("the car stops");
        assert!(stop_x > 0.0);
        assert!(car.state.x < stop_x - 1.0 && car.state.vx < 0.0);
    }

    /// Brakes (in either gear) stop a reversing car and never push it forwards.
    #[test]
    fn brakes_stop_a_reversing_car_without_pushing_it_forwards() {
        let mut car = Vehicle::new(VehicleParams::default(), 0.0, 0.0, 0.0, 0.0);
        for _ in 0..60 {
            car.step(reverse(1.0, 0.0));
        }
        assert!(car.state.vx < -1.0);
        for _ in 0..40 {
            car.step(Control::BRAKE);
            assert!(car.state.vx <= 0.0);
        }
        assert_eq!(car.state.vx, 0.0);
        let x = car.state.x;
        for _ in 0..20 {
            car.step(Control::BRAKE);
        }
        assert_eq!(car.state.x, x);
    }

    /// Backing up with the wheel turned left swings the nose to the right (clockwise), at the
    /// kinematic yaw rate `v·tan δ / L` with `v < 0`.
    #[test]
    fn reversing_with_left_lock_turns_the_nose_right() {
        let p = VehicleParams::default();
        let mut car = Vehicle::new(p.clone(), 0.0, 0.0, 0.0, 0.0);
        for _ in 0..40 {
            car.step(reverse(0.5, 1.0));
        }
        assert!(car.state.yaw < -0.05, "yaw {}", car.state.yaw);
        let expected = car.state.vx * car.state.steer_angle.tan() / p.wheelbase();
        assert!((car.state.yaw_rate - expected).abs() < 1e-12);
    }

    #[test]
    fn nan_control_is_flagged_and_state_stays_finite() {
        let mut car = Vehicle::new(VehicleParams::default(), 0.0, 0.0, 0.0, 5.0);
        let out = car.step(Control {
            throttle: f64::NAN,
            brake: 0.0,
            steer: f64::INFINITY,
            reverse: false,
        });
        assert!(out.warning.non_finite);
        assert!(car.state.x.is_finite() && car.state.yaw_rate.is_finite());
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        /// Random controls (including out-of-range and non-finite ones) never produce a
        /// non-finite state, wheels beyond full lock, or a backward speed beyond the reverse
        /// top speed; without the reverse gear the car never rolls backwards.
        #[test]
        fn random_controls_never_give_nan(
            controls in proptest::collection::vec(
                (prop_oneof![-2.0..2.0f64, Just(f64::NAN)], -2.0..2.0f64,
                 prop_oneof![-2.0..2.0f64, Just(f64::INFINITY)], proptest::bool::weighted(0.2)),
                1..300),
            v0 in 0.0..40.0f64,
            may_reverse in proptest::bool::ANY,
        ) {
            let mut car = Vehicle::new(VehicleParams::default(), 0.0, 0.0, 0.3, v0);
            for (throttle, brake, steer, reverse) in controls {
                let reverse = reverse && may_reverse;
                car.step(Control { throttle, brake, steer, reverse });
                let s = car.state;
                for value in [s.x, s.y, s.yaw, s.vx, s.vy, s.yaw_rate, s.steer_angle] {
                    prop_assert!(value.is_finite());
                }
                prop_assert!(may_reverse || s.vx >= 0.0);
                prop_assert!(s.vx >= -car.params.max_reverse_speed);
                prop_assert!(s.steer_angle.abs() <= car.params.max_steer + 1e-12);
            }
        }
    }
}
