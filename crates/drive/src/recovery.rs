//! The recovery manoeuvre: backing out of a dead end that forward-only plans cannot leave.
//!
//! The cost's planners only plan forwards (the ego models' speed is clamped at 0). Two dead ends
//! then hold a planner agent until the Leaderboard's blocked timeout:
//! - after running into a car that crossed its lane, the ego stands against it; that car waits
//!   for the ego, which blocks its path, and the ego will not drive into it;
//! - after going wide in a sharp turn, the ego stands at the road's edge facing off-road, with
//!   its route far to one side and no forward path back to it.
//!
//! [`Recovery`] watches the percept. When the ego has stood still for [`STUCK_AFTER_S`] with no
//! light or stop sign to wait for, and its way ahead is shut (the front parking sensor reads an
//! obstacle within [`FRONT_SHUT_M`], or the route target lies more than [`OFF_HEADING_RAD`] off
//! its heading) while the rear parking sensor sees nothing within [`REAR_CLEAR_M`], it takes
//! over. With the brake held while the wheels turn, it backs up in the reverse gear for
//! [`REVERSE_M`] (straight, or, with nothing behind, steering so that the nose turns towards the
//! target), stopping early when something comes near behind; then it brakes to a standstill and
//! hands the car back to the planner. A hand rule: [`crate::HandRules::recovery`] switches it
//! off.

use tarmac_sim::Control;

use crate::percept::Percept;

/// How long the ego must have stood still, with nothing to wait for, before it backs up, s. Long
/// enough for a pedestrian to cross or a stopped leader to go again, far below the Leaderboard's
/// 180 s blocked timeout.
pub const STUCK_AFTER_S: f64 = 20.0;

/// A front parking-sensor reading within this distance shuts the way ahead, m (a car against the
/// bumper, or one facing the ego nose to nose).
pub const FRONT_SHUT_M: f64 = 2.5;

/// A route target further than this off the ego's heading shuts the way ahead, rad (35°): the
/// ego faces away from its route.
pub const OFF_HEADING_RAD: f64 = 0.61;

/// The rear parking sensor must see nothing within this distance for the manoeuvre to start, m.
pub const REAR_CLEAR_M: f64 = 2.2;

/// The manoeuvre stops when the rear parking sensor reads something within this distance, m. The
/// sensor sits at the middle of the bumper, and an obstacle behind a rear corner reads up to the
/// half width farther than it is from the corner.
const REAR_STOP_M: f64 = 1.2;

/// How far the manoeuvre backs up, m.
pub const REVERSE_M: f64 = 3.0;

/// How long the manoeuvre holds the brake at its start while the wheels turn to its steering, s
/// (the steering actuator turns lock to centre in half a second): backing up on the planner's
/// last steering would swing the nose into what the ego stands against.
const STEER_SETTLE_S: f64 = 0.5;

/// The longest the manoeuvre backs up, s (it also ends when the car cannot move).
const REVERSE_MAX_S: f64 = 6.0;

/// Throttle in the reverse gear: a walking pace within a second or two with the default vehicle.
const REVERSE_THROTTLE: f64 = 0.4;

/// How long the ego stays braked at a standstill after backing up, s: time for the car it stood
/// against to go.
const SETTLE_S: f64 = 1.0;

/// Below this speed the ego stands still, m/s.
const STILL: f64 = 0.1;

/// Where the manoeuvre stands.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    /// Driving; the ego has stood still for `still_s` seconds (of which those with a light or a
    /// stop sign to wait for do not count) since it last moved, until `last_t`.
    Watching { still_s: f64, last_t: f64 },
    /// Backing up from `from` since `since`, steering `steer`.
    Reversing {
        since: f64,
        from: [f64; 2],
        steer: f64,
    },
    /// Braked since `since`.
    Settling { since: f64 },
}

/// Watching, with nothing counted yet.
const WATCHING: Phase = Phase::Watching {
    still_s: 0.0,
    last_t: f64::INFINITY,
};

/// The recovery manoeuvre's state for one episode (module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct Recovery {
    phase: Phase,
    manoeuvres: u64,
}

impl Default for Recovery {
    fn default() -> Self {
        Recovery {
            phase: WATCHING,
            manoeuvres: 0,
        }
    }
}

impl Recovery {
    /// How many times the manoeuvre has started this episode.
    pub fn manoeuvres(&self) -> u64 {
        self.manoeuvres
    }

    /// Forgets the episode (a new town or route).
    pub fn reset(&mut self) {
        *self = Recovery::default();
    }

    /// Whether the manoeuvre holds the car: the driver must send [`Recovery::step`]'s control.
    pub fn active(&self) -> bool {
        !matches!(self.phase, Phase::Watching { .. })
    }

    /// Watches one percept; returns the control to send in place of the driver's while the
    /// manoeuvre runs, `None` while the driver drives.
    pub fn step(&mut self, percept: &Percept<'_>) -> Option<Control> {
        if percept.new_map {
            self.reset();
        }
        let t = percept.t;
        let ego = percept.ego;
        match self.phase {
            Phase::Watching { still_s, last_t } => {
                let dt = (t - last_t).clamp(0.0, 1.0);
                let still_s = if ego.v.abs() >= STILL {
                    0.0
                } else if has_a_reason_to_wait(percept) {
                    still_s
                } else {
                    still_s + dt
                };
                self.phase = Phase::Watching { still_s, last_t: t };
                let stuck = still_s >= STUCK_AFTER_S;
                let bearing = target_bearing(percept);
                let shut = sensed(percept.parking[0]).is_some_and(|d| d <= FRONT_SHUT_M)
                    || bearing.is_some_and(|b| b.abs() > OFF_HEADING_RAD);
                let rear_clear = sensed(percept.parking[1]).is_none_or(|d| d > REAR_CLEAR_M);
                if !(stuck && shut && rear_clear) {
                    return None;
                }
                self.manoeuvres += 1;
                // Backing up (v < 0), a wheel turned right turns the nose left: steer against
                // the target's side, but only with nothing at all behind: turning swings a rear
                // corner out, ahead of what the bumper's sensor reads.
                let steer = if sensed(percept.parking[1]).is_none() {
                    -(bearing.unwrap_or(0.0) / 0.5).clamp(-1.0, 1.0)
                } else {
                    0.0
                };
                self.phase = Phase::Reversing {
                    since: t,
                    from: [ego.x, ego.y],
                    steer,
                };
                Some(reverse(steer, false))
            }
            Phase::Reversing { since, from, steer } => {
                let backed = (ego.x - from[0]).hypot(ego.y - from[1]);
                let blocked_behind = sensed(percept.parking[1]).is_some_and(|d| d <= REAR_STOP_M);
                let timed_out = t - since >= REVERSE_MAX_S;
                if backed >= REVERSE_M || blocked_behind || timed_out {
                    self.phase = Phase::Settling { since: t };
                    return Some(Control::BRAKE);
                }
                Some(reverse(steer, t - since >= STEER_SETTLE_S))
            }
            Phase::Settling { since } => {
                if ego.v.abs() < STILL && t - since >= SETTLE_S {
                    self.phase = WATCHING;
                    return None;
                }
                Some(Control::BRAKE)
            }
        }
    }
}

/// The reverse gear steering `steer`: braked while the wheels turn to it, then backing up.
fn reverse(steer: f64, go: bool) -> Control {
    Control {
        throttle: if go { REVERSE_THROTTLE } else { 0.0 },
        brake: if go { 0.0 } else { 1.0 },
        steer,
        reverse: true,
    }
}

/// A red or yellow light ahead on the route, or a stop sign not yet stopped at: standing still
/// is then the rule, not a dead end.
fn has_a_reason_to_wait(percept: &Percept<'_>) -> bool {
    let light = percept.light.is_some_and(|l| l.state.is_stop());
    let stop_sign = percept.route.is_some_and(|r| r.stop_in_m.is_some());
    light || stop_sign
}

/// The route target's bearing from the ego's heading, rad (`> 0`: to the left).
fn target_bearing(percept: &Percept<'_>) -> Option<f64> {
    let target = percept.route?.target;
    (target.x.hypot(target.y) > 0.5).then(|| target.y.atan2(target.x))
}

/// A sensor reading as a distance, `None` when it sees nothing.
fn sensed(reading: f64) -> Option<f64> {
    (reading > 0.0).then_some(reading)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::percept::{LightAhead, RoutePercept};
    use tarmac_cost::{Situation, Target};
    use tarmac_sim::lights::LightState;
    use tarmac_sim::world::EgoState;

    const DT: f64 = 0.05;

    fn route(target: Target) -> RoutePercept {
        RoutePercept {
            target_world: [target.x, target.y, 0.0],
            target,
            desired_speed: 7.0,
            situation: Situation::Drive,
            sparse: None,
            progress_m: 0.0,
            stop_in_m: None,
        }
    }

    const AHEAD: Target = Target {
        x: 8.0,
        y: 0.0,
        yaw: Some(0.0),
    };

    struct Scene {
        t: f64,
        ego: EgoState,
        parking: [f64; 2],
        target: Target,
        light: Option<LightAhead>,
    }

    impl Scene {
        fn new(front: f64) -> Scene {
            Scene {
                t: 0.0,
                ego: EgoState {
                    x: 0.0,
                    y: 0.0,
                    yaw: 0.0,
                    v: 0.0,
                },
                parking: [front, 0.0],
                target: AHEAD,
                light: None,
            }
        }

        /// One step: the recovery's control, the time advanced.
        fn step(&mut self, r: &mut Recovery) -> Option<Control> {
            let p = Percept::without_frames(
                self.t,
                self.ego,
                self.parking,
                Some(route(self.target)),
                self.light,
            );
            let out = r.step(&p);
            self.t += DT;
            out
        }

        /// Steps until the recovery takes over or `seconds` pass; the time it took over.
        fn wait(&mut self, r: &mut Recovery, seconds: f64) -> Option<(f64, Control)> {
            let end = self.t + seconds;
            while self.t < end {
                let t = self.t;
                if let Some(c) = self.step(r) {
                    return Some((t, c));
                }
            }
            None
        }
    }

    /// Against a car, with room behind: after [`STUCK_AFTER_S`] it backs up in the reverse gear
    /// for [`REVERSE_M`], brakes, stands for the settling time and hands back.
    #[test]
    fn backs_up_from_a_car_against_the_bumper_then_hands_back() {
        let mut r = Recovery::default();
        let mut scene = Scene::new(0.3);
        let (t0, c) = scene.wait(&mut r, 30.0).expect("takes over");
        assert!((t0 - STUCK_AFTER_S).abs() < 2.0 * DT, "took over at {t0}");
        // Braked in the reverse gear while the wheels straighten, then backing up.
        assert!(c.reverse && c.throttle == 0.0 && c.brake == 1.0 && c.steer == 0.0);
        assert!(r.active() && r.manoeuvres() == 1);
        while scene.t < t0 + STEER_SETTLE_S - 0.5 * DT {
            assert_eq!(scene.step(&mut r).map(|c| c.brake), Some(1.0));
        }
        let c = scene.step(&mut r).expect("backing up");
        assert!(c.reverse && c.throttle > 0.0 && c.brake == 0.0);
        scene.ego.v = -2.0;
        let mut backed_at = None;
        for _ in 0..100 {
            let c = scene.step(&mut r).expect("still in the manoeuvre");
            if !c.reverse {
                assert_eq!(c, Control::BRAKE);
                backed_at = Some(-scene.ego.x);
                break;
            }
            scene.ego.x -= 2.0 * DT;
        }
        let backed = backed_at.expect("stops backing up");
        assert!(
            (REVERSE_M..REVERSE_M + 0.2).contains(&backed),
            "backed {backed} m"
        );
        scene.ego.v = 0.0;
        let handed_back = (0..100).find(|_| scene.step(&mut r).is_none());
        let steps = handed_back.expect("hands back") as f64;
        assert!(
            (steps * DT - SETTLE_S).abs() < 2.0 * DT,
            "settled {steps} steps"
        );
        assert!(!r.active());
        // Standing again starts a fresh count.
        scene.parking = [0.3, 0.0];
        assert!(scene.wait(&mut r, STUCK_AFTER_S - 0.5).is_none());
    }

    /// A red light ahead pauses the count (a queue at a light is no dead end), moving resets
    /// it, and a free way ahead never triggers the manoeuvre.
    #[test]
    fn waits_for_lights_and_ignores_a_free_road() {
        let mut r = Recovery::default();
        let mut free = Scene::new(0.0);
        assert!(free.wait(&mut r, 60.0).is_none());

        let mut r = Recovery::default();
        let mut scene = Scene::new(0.3);
        scene.light = Some(LightAhead {
            state: LightState::Red,
            distance_m: 5,
        });
        assert!(scene.wait(&mut r, 60.0).is_none());
        scene.light = None;
        assert!(scene.wait(&mut r, 15.0).is_none());
        scene.light = Some(LightAhead {
            state: LightState::Red,
            distance_m: 5,
        });
        assert!(scene.wait(&mut r, 30.0).is_none());
        scene.light = Some(LightAhead {
            state: LightState::Green,
            distance_m: 5,
        });
        let (t, _) = scene.wait(&mut r, 10.0).expect("the green phases add up");
        assert!(
            (t - (105.0 + STUCK_AFTER_S - 15.0)).abs() < 2.0 * DT,
            "at {t}"
        );

        let mut r = Recovery::default();
        let mut scene = Scene::new(0.3);
        assert!(scene.wait(&mut r, STUCK_AFTER_S - 1.0).is_none());
        scene.ego.v = 0.5;
        scene.step(&mut r);
        scene.ego.v = 0.0;
        assert!(scene.wait(&mut r, STUCK_AFTER_S - 1.0).is_none());
    }

    /// Something close behind forbids the manoeuvre, and something coming near while it backs
    /// up ends it.
    #[test]
    fn never_backs_into_what_is_behind() {
        let mut r = Recovery::default();
        let mut scene = Scene::new(0.3);
        scene.parking[1] = REAR_CLEAR_M - 0.1;
        assert!(scene.wait(&mut r, 60.0).is_none());
        scene.parking[1] = REAR_CLEAR_M + 0.5;
        assert!(scene.step(&mut r).is_some_and(|c| c.reverse));
        scene.ego.v = -1.0;
        scene.parking[1] = REAR_STOP_M - 0.1;
        assert_eq!(scene.step(&mut r), Some(Control::BRAKE));
    }

    /// Facing away from the route (the target far to the left), it backs up with the wheel
    /// turned right, which swings the nose left, towards the route.
    #[test]
    fn facing_away_from_the_route_it_backs_up_turning_towards_it() {
        let mut r = Recovery::default();
        let mut scene = Scene::new(0.0);
        scene.target = Target {
            x: 1.0,
            y: 6.0,
            yaw: Some(1.5),
        };
        let (_, c) = scene.wait(&mut r, 30.0).expect("takes over");
        assert!(c.reverse && c.steer == -1.0, "{c:?}");
    }
}
