//! The drive rules every non-privileged driver shares: where to aim on the route, how fast to
//! go, and the safety layers between a driver's action and the car.
//!
//! # Frames and signs
//! Drivers work in the BEV's ego frame: the ego's reference point (the box centre, which is also
//! the simulator's centre of gravity) at the origin, x forward, y left, so the state is
//! `(0, 0, 0, v)` and a world target `(x*, y*, ψ*)` becomes `R(−ψ)·(x* − x, y* − y)` with heading
//! `wrap(ψ* − ψ)`. A model action `(acc, steer)` maps to the simulator's control by SPEC §1
//! ([`Control::from_action`]: `acc > 0` throttle, `acc < 0` brake); both the cost crate's ego
//! model and the simulator take `steer > 0` as a left (counter-clockwise) turn.
//!
//! # Targets
//! - [`TargetMode::Sparse`] (the thesis): the route's next sparse target (§3.1), with its heading.
//! - [`TargetMode::Lookahead`] (default): the dense route's point `max(min_lookahead,
//!   lookahead_time · v_des)` metres ahead of the ego's progress, with its heading.
//!
//! The cost's target pull has the same magnitude at any distance (SPEC §4), so with a far sparse
//! target nothing in the cost limits speed or holds the ego on the lane line; a near look-ahead
//! point steers like pure pursuit and keeps the ego on its lane, which is why it is the default.
//!
//! # Safety layers
//! - **Speed governor**: above the desired speed `v_des = min(cruise_speed, √(lateral_accel /
//!   κ))` (κ the route's largest curvature within the braking distance ahead) the throttle is cut
//!   (braking stays).
//! - **Steer limit**: the executed steer is clamped to the kinematic lateral acceleration
//!   [`DriveRules::max_lateral_accel`]; full lock at town speeds saturates the simulated car's
//!   front tyres and it ploughs straight on.
//!
//! Each of these hand rules around the cost (the curvature cap of `v_des`, the throttle cut, the
//! steer limit) can be switched off ([`HandRules`]) to measure what it does: an agent name
//! followed by `@no-curve-speed,no-throttle-cut,no-steer-limit` (or any of them) drives without
//! them ([`crate::Registry::get`]).

use tarmac_cost::{KinematicBicycle, SituationRule, Target};
use tarmac_geom::{Pose2, wrap_angle};
use tarmac_route::Route;
use tarmac_sim::Control;
use tarmac_sim::agent::{Observation, RouteTarget};
use tarmac_sim::world::EgoState;

use crate::error::DriveError;

/// How the target on the route is chosen (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TargetMode {
    /// The route's next sparse target (thesis §3.1).
    Sparse,
    /// A point on the dense route a speed-dependent distance ahead.
    Lookahead,
}

/// Which hand rules around the cost are on (module docs); all are by default. Switching one off
/// is an ablation: it measures whether the cost's weights make that rule unnecessary.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HandRules {
    /// The desired speed is capped by the route's curvature ahead (`√(lateral_accel / κ)`); off,
    /// it is the cruise speed everywhere.
    pub curve_speed: bool,
    /// The throttle is cut above the desired speed.
    pub throttle_cut: bool,
    /// The executed steer is clamped to [`DriveRules::steer_limit`].
    pub steer_limit: bool,
    /// Before a stop sign's line on the route the target moves to a stopping point just before
    /// it and the desired speed falls to a stop there, until the ego has stood still within 4 m
    /// of the line (the Leaderboard's rule; the BEV has no stop-sign channel, so the cost alone
    /// cannot stop there).
    pub stop_signs: bool,
    /// A planner agent left standing with its way ahead shut (a car against its bumper, or the
    /// route far off its heading) backs up a few metres in the reverse gear
    /// ([`crate::Recovery`]): the cost's forward-only plans cannot leave such a dead end.
    pub recovery: bool,
}

impl Default for HandRules {
    fn default() -> Self {
        HandRules {
            curve_speed: true,
            throttle_cut: true,
            steer_limit: true,
            stop_signs: true,
            recovery: true,
        }
    }
}

/// The switch words of [`HandRules::parse`], in [`HandRules::switches`] order.
const HAND_RULE_SWITCHES: [&str; 5] = [
    "no-curve-speed",
    "no-throttle-cut",
    "no-steer-limit",
    "no-stop-signs",
    "no-recovery",
];

impl HandRules {
    /// All rules on except those named in `list`: comma-separated words of
    /// `no-curve-speed`, `no-throttle-cut`, `no-steer-limit`, `no-stop-signs`, `no-recovery` (an
    /// unknown word is an error that lists the known ones).
    pub fn parse(list: &str) -> Result<HandRules, DriveError> {
        let mut on = [true; 5];
        for word in list.split(',').map(str::trim).filter(|w| !w.is_empty()) {
            let k = HAND_RULE_SWITCHES
                .iter()
                .position(|&w| w == word)
                .ok_or_else(|| DriveError::Rule {
                    field: "hand rules",
                    reason: format!(
                        "unknown switch `{word}`; known: {}",
                        HAND_RULE_SWITCHES.join(", ")
                    ),
                })?;
            on[k] = false;
        }
        let [curve_speed, throttle_cut, steer_limit, stop_signs, recovery] = on;
        Ok(HandRules {
            curve_speed,
            throttle_cut,
            steer_limit,
            stop_signs,
            recovery,
        })
    }

    /// The switch words of the rules that are off, in a fixed order (empty when all are on):
    /// what [`HandRules::parse`] reads back.
    pub fn switches(&self) -> Vec<&'static str> {
        [
            self.curve_speed,
            self.throttle_cut,
            self.steer_limit,
            self.stop_signs,
            self.recovery,
        ]
        .iter()
        .zip(HAND_RULE_SWITCHES)
        .filter(|(on, _)| !**on)
        .map(|(_, w)| w)
        .collect()
    }
}

/// The drive rules (module docs). Defaults: see each field.
#[derive(Debug, Clone, PartialEq)]
pub struct DriveRules {
    /// How the target is chosen (default [`TargetMode::Lookahead`]).
    pub target: TargetMode,
    /// Desired speed on straight roads, m/s (7.0, a little under the NPCs' town speed).
    pub cruise_speed: f64,
    /// Lateral acceleration allowed in bends, m/s² (2.0, the NPCs' comfort value).
    pub lateral_accel: f64,
    /// Lateral acceleration the steering is limited to, m/s² (4.0: the simulator's front tyres
    /// saturate well above it, and a plan that asks for more makes the car plough straight on).
    pub max_lateral_accel: f64,
    /// Look-ahead time of [`TargetMode::Lookahead`], s (0.8).
    pub lookahead_time: f64,
    /// Smallest look-ahead distance, m (6.0: from a standstill a nearer point at a junction's turn
    /// lies inside the ego's turning circle and cannot be reached).
    pub min_lookahead: f64,
    /// The situation rule's parameters (stop corridor, look-ahead, turn bearing): the cost
    /// crate's defaults.
    pub situation: SituationRule,
    /// Which hand rules around the cost are on (default: all).
    pub hand: HandRules,
}

impl Default for DriveRules {
    fn default() -> Self {
        DriveRules {
            target: TargetMode::Lookahead,
            cruise_speed: 7.0,
            lateral_accel: 2.0,
            max_lateral_accel: 4.0,
            lookahead_time: 0.8,
            min_lookahead: 6.0,
            situation: SituationRule::default(),
            hand: HandRules::default(),
        }
    }
}

impl DriveRules {
    /// Checks that every speed, acceleration and distance is a positive number.
    pub fn validate(&self) -> Result<(), DriveError> {
        let positive = |field: &'static str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(DriveError::Rule {
                    field,
                    reason: format!("{v} must be a positive number"),
                })
            }
        };
        positive("cruise_speed", self.cruise_speed)?;
        positive("lateral_accel", self.lateral_accel)?;
        positive("max_lateral_accel", self.max_lateral_accel)?;
        positive("lookahead_time", self.lookahead_time)?;
        positive("min_lookahead", self.min_lookahead)
    }

    /// The desired speed at route distance `dist` for the ego now at speed `v` (module docs).
    pub fn desired_speed(&self, route: &Route, dist: f64, v: f64) -> f64 {
        if !self.hand.curve_speed {
            return self.cruise_speed;
        }
        let pts = &route.points;
        let reach = 10.0 + v * v / (2.0 * 3.0);
        let start = pts.partition_point(|p| p.dist < dist);
        let mut kappa: f64 = 0.0;
        let mut k = start;
        while k + 4 < pts.len() && pts[k].dist < dist + reach {
            let ds = pts[k + 4].dist - pts[k].dist;
            if ds > 1.0 {
                kappa = kappa.max(wrap_angle(pts[k + 4].yaw - pts[k].yaw).abs() / ds);
            }
            k += 1;
        }
        let cap = if kappa > 1e-6 {
            (self.lateral_accel / kappa).sqrt()
        } else {
            f64::INFINITY
        };
        self.cruise_speed.min(cap).max(1.5)
    }

    /// The world-frame target `(x, y, yaw)` and the desired speed of this step for the ego at
    /// speed `v` whose progress along `route` is `dist` metres; `sparse` is the route's next sparse
    /// target (`None` at its end, where [`TargetMode::Sparse`] has no target).
    pub fn route_target(
        &self,
        route: &Route,
        dist: f64,
        v: f64,
        sparse: Option<RouteTarget>,
    ) -> Option<([f64; 3], f64)> {
        let v_des = self.desired_speed(route, dist, v);
        let target = match self.target {
            TargetMode::Sparse => {
                let t = sparse?;
                [t.x, t.y, t.yaw]
            }
            TargetMode::Lookahead => {
                let ahead = (self.lookahead_time * v_des).max(self.min_lookahead);
                let pts = &route.points;
                // Progress is the last passed waypoint; measure the look-ahead from the ego's own
                // projection, which is within a waypoint spacing of it.
                let s = dist + ahead;
                let k = pts.partition_point(|p| p.dist < s).min(pts.len() - 1);
                let p = &pts[k];
                [p.x, p.y, p.yaw]
            }
        };
        Some((target, v_des))
    }

    /// [`DriveRules::route_target`] for the ego of `obs` on its world's route, at the route
    /// monitor's progress; `None` without a route. For privileged tools that read the world
    /// anyway (data collection); drivers get the same from the percept.
    pub fn target_of(&self, obs: &Observation<'_>) -> Option<([f64; 3], f64)> {
        let world = obs.world;
        let route = world.route()?;
        let dist = world.monitor().map_or(0.0, |m| m.progress().1);
        self.route_target(route, dist, obs.ego.v, obs.target)
    }

    /// The steer magnitude whose kinematic lateral acceleration `v²·tan(δ)/L` under `model` is
    /// [`DriveRules::max_lateral_accel`] at speed `v` (full lock at low speed).
    pub fn steer_limit(&self, model: &KinematicBicycle, v: f64) -> f64 {
        if v < 0.5 {
            return 1.0;
        }
        let delta = (model.wheelbase * self.max_lateral_accel / (v * v)).atan();
        (delta / model.steer_gain).clamp(0.05, 1.0)
    }

    /// The safety layers (module docs) applied to a model action `(acc, steer)` at speed `v` with
    /// desired speed `v_des`: the throttle is cut above `v_des` (braking stays), the steer is
    /// clamped to [`DriveRules::steer_limit`] (each unless [`DriveRules::hand`] switches it off),
    /// and, with `stop_in_m` metres left to a stop sign's stopping point
    /// ([`crate::RoutePercept::stop_in_m`]), the car brakes at least enough to stop there once it
    /// is faster than a stop at [`STOP_SIGN_DECEL`] would allow; the result maps to the
    /// simulator's control.
    pub fn governed_control(
        &self,
        model: &KinematicBicycle,
        action: [f64; 2],
        v: f64,
        v_des: f64,
        stop_in_m: Option<f64>,
    ) -> Control {
        let [mut acc, mut steer] = action;
        if self.hand.throttle_cut && v > v_des {
            acc = acc.min(0.0);
        }
        if self.hand.steer_limit {
            let limit = self.steer_limit(model, v);
            steer = steer.clamp(-limit, limit);
        }
        if let Some(left) = stop_in_m.filter(|_| self.hand.stop_signs) {
            acc = acc.min(stop_sign_brake(v, left));
        }
        Control::from_action(acc, steer)
    }
}

/// The deceleration the stop-sign rule plans its stop with, m/s².
pub const STOP_SIGN_DECEL: f64 = 2.5;

/// The last metres before a stop sign's stopping point, in which the safety layers only brake, m.
const STOP_SIGN_FINAL: f64 = 2.0;

/// The car's deceleration at full brake, about (the brake pedal's scale in
/// [`stop_sign_brake`]), m/s².
const FULL_BRAKE_DECEL: f64 = 8.0;

/// The highest pedal (`acc`, `[-1, 1]`) at speed `v` with `left` metres to a stopping point: no
/// limit (1) while `v` is within a stop at [`STOP_SIGN_DECEL`] and more than
/// [`STOP_SIGN_FINAL`] is left, else the brake that stops the car there (at least a light one:
/// in the last metres a planner that creeps on would cross the line).
fn stop_sign_brake(v: f64, left: f64) -> f64 {
    if left > STOP_SIGN_FINAL && v <= (2.0 * STOP_SIGN_DECEL * left).sqrt() {
        return 1.0;
    }
    let needed = v * v / (2.0 * left.max(0.3));
    -(needed / FULL_BRAKE_DECEL).clamp(0.15, 1.0)
}

/// A world-frame target `(x, y, yaw)` in the ego frame of `ego` (module docs, "Frames and signs"):
/// `R(−ψ)·(x − x_ego, y − y_ego)` with heading `wrap(yaw − ψ)`.
pub fn target_in_ego_frame(ego: &EgoState, world_target: [f64; 3]) -> Target {
    let pose = Pose2::new(ego.x, ego.y, ego.yaw);
    let [x, y] = pose.to_local([world_target[0], world_target[1]]);
    Target {
        x,
        y,
        yaw: Some(pose.relative_yaw(world_target[2])),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A target ahead and to the left of a rotated ego lands at positive x and y in its frame.
    #[test]
    fn target_in_ego_frame_rotates_and_wraps() {
        let ego = EgoState {
            x: 10.0,
            y: 5.0,
            yaw: std::f64::consts::FRAC_PI_2,
            v: 3.0,
        };
        // 4 m along the ego's heading (+y in the world) and 1 m to its left (−x in the world).
        let t = target_in_ego_frame(&ego, [9.0, 9.0, -3.0]);
        assert!(
            (t.x - 4.0).abs() < 1e-12 && (t.y - 1.0).abs() < 1e-12,
            "{t:?}"
        );
        let yaw = t.yaw.expect("heading");
        assert!((yaw - wrap_angle(-3.0 - std::f64::consts::FRAC_PI_2)).abs() < 1e-12);
        assert!((-std::f64::consts::PI..=std::f64::consts::PI).contains(&yaw));
    }

    /// The governor cuts throttle above v_des but keeps brake, and the steer is clamped.
    #[test]
    fn governed_control_applies_both_layers() {
        let rules = DriveRules::default();
        let model = KinematicBicycle::default();
        let fast = rules.governed_control(&model, [0.8, 1.0], 8.0, 7.0, None);
        assert_eq!(fast.throttle, 0.0);
        let limit = rules.steer_limit(&model, 8.0);
        assert!(limit < 1.0);
        assert!((fast.steer - limit).abs() < 1e-12, "{fast:?}");
        assert_eq!(
            rules.governed_control(&model, [-0.5, 0.0], 8.0, 7.0, None),
            Control::from_action(-0.5, 0.0)
        );
        assert_eq!(
            rules.governed_control(&model, [0.8, -1.0], 3.0, 7.0, None),
            Control::from_action(0.8, -rules.steer_limit(&model, 3.0))
        );
        assert_eq!(rules.steer_limit(&model, 0.2), 1.0);
    }

    /// Each switched-off hand rule stops acting and the others keep acting; the switch words
    /// round-trip and an unknown one is named in the error.
    #[test]
    fn hand_rules_switch_off_one_by_one() {
        let model = KinematicBicycle::default();
        let off = |list: &str| DriveRules {
            hand: HandRules::parse(list).expect("known switches"),
            ..DriveRules::default()
        };
        let no_cut = off("no-throttle-cut");
        let c = no_cut.governed_control(&model, [0.8, 1.0], 8.0, 7.0, None);
        assert!(c.throttle > 0.0 && (c.steer - no_cut.steer_limit(&model, 8.0)).abs() < 1e-12);
        let no_limit = off("no-steer-limit");
        let c = no_limit.governed_control(&model, [0.8, 1.0], 8.0, 7.0, None);
        assert_eq!((c.throttle, c.steer), (0.0, 1.0));
        let both = off(" no-steer-limit , no-throttle-cut");
        assert_eq!(
            both.governed_control(&model, [0.8, 1.0], 8.0, 7.0, None),
            Control::from_action(0.8, 1.0)
        );
        assert_eq!(both.hand.switches(), ["no-throttle-cut", "no-steer-limit"]);
        assert_eq!(HandRules::parse("").unwrap(), HandRules::default());
        assert!(HandRules::default().switches().is_empty());
        let e = HandRules::parse("no-brakes").unwrap_err().to_string();
        assert!(
            e.contains("no-brakes") && e.contains("no-curve-speed"),
            "{e}"
        );
        // Before a stop sign's stopping point the layers brake, unless the rule is off.
        let rules = DriveRules::default();
        let c = rules.governed_control(&model, [0.8, 0.0], 7.0, 7.0, Some(5.0));
        assert!(c.brake > 0.5 && c.throttle == 0.0, "{c:?}");
        let no_signs = off("no-stop-signs");
        assert_eq!(no_signs.hand.switches(), ["no-stop-signs"]);
        let c = no_signs.governed_control(&model, [0.8, 0.0], 7.0, 7.0, Some(5.0));
        assert!(c.throttle > 0.0, "{c:?}");
        let no_recovery = off("no-recovery");
        assert!(!no_recovery.hand.recovery && no_recovery.hand.stop_signs);
        assert_eq!(no_recovery.hand.switches(), ["no-recovery"]);
    }

    /// The stop-sign brake leaves the pedal free within a stop at the planned deceleration,
    /// brakes harder the less room is left, and fully at the stopping point.
    #[test]
    fn stop_sign_brake_stops_at_the_point() {
        assert_eq!(stop_sign_brake(3.0, 10.0), 1.0);
        // Slow, but in the last metres: braking only.
        assert!(stop_sign_brake(0.8, 1.0) < 0.0);
        let (far, near) = (stop_sign_brake(7.0, 8.0), stop_sign_brake(7.0, 4.0));
        assert!(far < 0.0 && near < far, "{far} {near}");
        assert!(
            (far + 49.0 / 16.0 / FULL_BRAKE_DECEL).abs() < 1e-12,
            "{far}"
        );
        assert_eq!(stop_sign_brake(4.0, 0.0), -1.0);
        // Standing at the point: a light brake holds it there.
        assert_eq!(stop_sign_brake(0.0, 0.0), -0.15);
    }

    /// Without the curvature cap the desired speed is the cruise speed in a bend too.
    #[test]
    fn curve_speed_switch_removes_the_bend_cap() {
        use tarmac_route::{Command, RoutePoint};
        // A 20 m radius bend, a waypoint every 0.4 m.
        let points: Vec<RoutePoint> = (0..200)
            .map(|i| {
                let a = i as f64 * 0.02;
                RoutePoint {
                    x: 20.0 * a.sin(),
                    y: 20.0 * (1.0 - a.cos()),
                    yaw: a,
                    lane: tarmac_map::LaneId(0),
                    dist: i as f64 * 0.4,
                    command: Command::LaneFollow,
                }
            })
            .collect();
        let route = Route {
            length_m: points[199].dist,
            points,
            segments: Vec::new(),
            targets: Vec::new(),
            route_lanes: Vec::new(),
        };
        let rules = DriveRules::default();
        let capped = rules.desired_speed(&route, 0.0, 5.0);
        assert!(
            capped < rules.cruise_speed,
            "a 20 m bend caps the speed: {capped}"
        );
        let free = DriveRules {
            hand: HandRules::parse("no-curve-speed").unwrap(),
            ..rules.clone()
        };
        assert_eq!(free.desired_speed(&route, 0.0, 5.0), rules.cruise_speed);
    }

    #[test]
    fn rules_refuse_non_positive_values() {
        assert!(DriveRules::default().validate().is_ok());
        let bad = DriveRules {
            cruise_speed: f64::NAN,
            ..DriveRules::default()
        };
        assert!(
            bad.validate()
                .unwrap_err()
                .to_string()
                .contains("cruise_speed")
        );
    }
}
