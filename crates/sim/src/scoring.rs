//! Route scoring exactly as the CARLA Leaderboard 1.0 (`leaderboard/utils/statistics_manager.py`
//! and the scenario-runner criteria it reads), SPEC §2 "Scoring".
//!
//! * **Route completion** (RC, 0–100): the share of the route's length up to the last route
//!   waypoint the ego has passed (`RouteCompletionTest`: a waypoint is passed when the ego is
//!   ahead of it along its heading, searching a window of the next two waypoints). The route is
//!   *completed* — RC becomes exactly 100 and the route ends — once RC exceeds 99 % and the ego is
//!   within 10 m of the last waypoint. The route is resampled to 1 m spacing first, as the
//!   Leaderboard interpolates its routes at a 1 m hop resolution.
//! * **Infraction penalty** (IS, 0–1): the product of one factor per infraction event —
//!   pedestrian collision 0.50, vehicle 0.60, static ("layout") 0.65, red light 0.70, stop sign
//!   0.80 — and, when the ego drove outside the route lanes, `1 − percent/100` where percent is the
//!   route length passed while outside divided by the route length passed (`OutsideRouteLanesTest`,
//!   one event at the end; outside means off the road or in a lane against the direction of
//!   travel, see the outside-lanes test in `mechanics`). Route deviation, blocking and timeout
//!   carry no factor: they end the route early.
//! * **Driving score** `DS = max(RC · IS, 0)`.
//! * **Ends**: timeout after `int(0.8 s/m · length + 5 s)` of simulated time; blocked when the
//!   speed stays below 0.1 m/s for more than 180 s (`ActorSpeedAboveThresholdTest`); route
//!   deviation when the nearest of the next route waypoints is 30 m away or more (`InRouteTest`).
//! * **Infractions per km**: the count of each kind divided by the kilometres completed,
//!   `max(RC/100 · length_km, 0.001)`, as in `compute_global_statistics`.
//!
//! The thesis's own protocol — halt at the first collision — is a flag of the caller (see
//! [`RouteMonitor`]'s users), not a different score.

use std::fmt;
use std::ops::Index;

use serde::de::{self, Deserializer, MapAccess, Visitor};
use serde::ser::{SerializeMap, Serializer};
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::collision::ObjectKind;

/// Penalty factor for a collision with a pedestrian.
pub const PENALTY_COLLISION_PEDESTRIAN: f64 = 0.50;
/// Penalty factor for a collision with a vehicle.
pub const PENALTY_COLLISION_VEHICLE: f64 = 0.60;
/// Penalty factor for a collision with a static object ("layout").
pub const PENALTY_COLLISION_STATIC: f64 = 0.65;
/// Penalty factor for running a red light.
pub const PENALTY_TRAFFIC_LIGHT: f64 = 0.70;
/// Penalty factor for not stopping at a stop sign.
pub const PENALTY_STOP: f64 = 0.80;
/// Seconds allowed per metre of route.
pub const SECONDS_PER_METRE: f64 = 0.8;
/// Seconds allowed on top of the per-metre budget.
pub const INITIAL_SECONDS: f64 = 5.0;
/// Below this speed (m/s) the ego counts as not moving.
pub const BLOCKED_SPEED: f64 = 0.1;
/// Not moving for longer than this (s) ends the route as blocked.
pub const BLOCKED_TIME: f64 = 180.0;
/// At or beyond this distance (m) from the route the ego has deviated.
pub const DEVIATION_DISTANCE: f64 = 30.0;
/// Completion rounds to 100 % only within this distance (m) of the route's end...
pub const COMPLETION_DISTANCE: f64 = 10.0;
/// ... and above this completion (%).
pub const COMPLETION_PERCENT: f64 = 99.0;
/// Waypoints ahead searched for passing (Leaderboard 1.0 `RouteCompletionTest`).
const COMPLETION_WINDOW: usize = 2;
/// Waypoints ahead searched for the route distance (Leaderboard 1.0 `InRouteTest`).
const DEVIATION_WINDOW: usize = 3;

/// The kinds of infraction, named by Leaderboard 1.0's record keys. What each kind means for the
/// score and the tables is its row of [`InfractionKind::TABLE`]; serialised as its key.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum InfractionKind {
    /// Collision with a pedestrian.
    CollisionsPedestrian,
    /// Collision with a vehicle.
    CollisionsVehicle,
    /// Collision with a static object.
    CollisionsLayout,
    /// Crossed a stop line while its light was red.
    RedLight,
    /// Passed a stop sign without stopping.
    StopInfraction,
    /// Drove outside the route's lanes (one summary event with a percentage).
    OutsideRouteLanes,
    /// Left the route by [`DEVIATION_DISTANCE`] or more (ends the route).
    RouteDev,
    /// Ran out of time (ends the route).
    RouteTimeout,
    /// Stood still too long (ends the route).
    VehicleBlocked,
}

/// One row of [`InfractionKind::TABLE`]: everything scoring, result files and result tables know
/// of a kind, so that adding a kind is one row.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KindSpec {
    /// The kind this row describes.
    pub kind: InfractionKind,
    /// Leaderboard 1.0's record key: the serialised kind, the key in `infractions_per_km` and the
    /// stem of the `KEY_per_km` columns of `eval merge`.
    pub key: &'static str,
    /// The penalty factor of each event, if fixed (outside-route-lanes depends on its percentage;
    /// the route-ending kinds have none).
    pub penalty: Option<f64>,
    /// Whether an event of this kind ends the route.
    pub ends_route: bool,
    /// Whether it is a collision (the `collisions` group of the per-km tables, and `collided`).
    pub collision: bool,
    /// Heading of its per-km column in short summary tables (`eval merge`'s Markdown), or `None`
    /// to leave it to the full tables (CSV, JSON).
    pub heading: Option<&'static str>,
}

impl InfractionKind {
    /// Number of kinds.
    pub const COUNT: usize = 9;

    /// Every kind with its key, penalty and role, in Leaderboard 1.0's order (the declaration
    /// order of the enum, which a compile-time check holds it to).
    pub const TABLE: [KindSpec; InfractionKind::COUNT] = {
        use InfractionKind::*;
        [
            KindSpec {
                kind: CollisionsPedestrian,
                key: "collisions_pedestrian",
                penalty: Some(PENALTY_COLLISION_PEDESTRIAN),
                ends_route: false,
                collision: true,
                heading: None,
            },
            KindSpec {
                kind: CollisionsVehicle,
                key: "collisions_vehicle",
                penalty: Some(PENALTY_COLLISION_VEHICLE),
                ends_route: false,
                collision: true,
                heading: None,
            },
            KindSpec {
                kind: CollisionsLayout,
                key: "collisions_layout",
                penalty: Some(PENALTY_COLLISION_STATIC),
                ends_route: false,
                collision: true,
                heading: None,
            },
            KindSpec {
                kind: RedLight,
                key: "red_light",
                penalty: Some(PENALTY_TRAFFIC_LIGHT),
                ends_route: false,
                collision: false,
                heading: Some("red lights/km"),
            },
            KindSpec {
                kind: StopInfraction,
                key: "stop_infraction",
                penalty: Some(PENALTY_STOP),
                ends_route: false,
                collision: false,
                heading: None,
            },
            KindSpec {
                kind: OutsideRouteLanes,
                key: "outside_route_lanes",
                penalty: None,
                ends_route: false,
                collision: false,
                heading: Some("off-route/km"),
            },
            KindSpec {
                kind: RouteDev,
                key: "route_dev",
                penalty: None,
                ends_route: true,
                collision: false,
                heading: None,
            },
            KindSpec {
                kind: RouteTimeout,
                key: "route_timeout",
                penalty: None,
                ends_route: true,
                collision: false,
                heading: None,
            },
            KindSpec {
                kind: VehicleBlocked,
                key: "vehicle_blocked",
                penalty: None,
                ends_route: true,
                collision: false,
                heading: None,
            },
        ]
    };

    /// Every kind, in Leaderboard 1.0's order.
    pub const ALL: [InfractionKind; InfractionKind::COUNT] = {
        let mut all = [InfractionKind::CollisionsPedestrian; InfractionKind::COUNT];
        let mut i = 0;
        while i < InfractionKind::COUNT {
            assert!(
                InfractionKind::TABLE[i].kind as usize == i,
                "TABLE must list the kinds in declaration order"
            );
            all[i] = InfractionKind::TABLE[i].kind;
            i += 1;
        }
        all
    };

    /// Every kind's key, in the order of [`InfractionKind::ALL`].
    pub const KEYS: [&'static str; InfractionKind::COUNT] = {
        let mut keys = [""; InfractionKind::COUNT];
        let mut i = 0;
        while i < InfractionKind::COUNT {
            keys[i] = InfractionKind::TABLE[i].key;
            i += 1;
        }
        keys
    };

    /// This kind's row of [`InfractionKind::TABLE`].
    pub const fn spec(self) -> &'static KindSpec {
        &InfractionKind::TABLE[self as usize]
    }

    /// Leaderboard 1.0's record key of this kind (e.g. `collisions_vehicle`).
    pub const fn key(self) -> &'static str {
        self.spec().key
    }

    /// The kind whose key is `key`.
    pub fn from_key(key: &str) -> Option<InfractionKind> {
        InfractionKind::ALL.into_iter().find(|k| k.key() == key)
    }

    /// The fixed penalty factor of this kind, if it has one (outside-route-lanes depends on its
    /// percentage; the route-ending kinds have none).
    pub const fn penalty(self) -> Option<f64> {
        self.spec().penalty
    }

    /// Whether an event of this kind ends the route.
    pub const fn ends_route(self) -> bool {
        self.spec().ends_route
    }

    /// Whether this kind is a collision.
    pub const fn is_collision(self) -> bool {
        self.spec().collision
    }

    /// The collision kind for hitting an object of `kind`.
    pub fn collision_with(kind: ObjectKind) -> InfractionKind {
        match kind {
            ObjectKind::Pedestrian => InfractionKind::CollisionsPedestrian,
            ObjectKind::Vehicle => InfractionKind::CollisionsVehicle,
            ObjectKind::Static => InfractionKind::CollisionsLayout,
        }
    }
}

impl Serialize for InfractionKind {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.serialize_str(self.key())
    }
}

impl<'de> Deserialize<'de> for InfractionKind {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<InfractionKind, D::Error> {
        struct Key;
        impl Visitor<'_> for Key {
            type Value = InfractionKind;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a Leaderboard 1.0 infraction key")
            }
            fn visit_str<E: de::Error>(self, v: &str) -> Result<InfractionKind, E> {
                InfractionKind::from_key(v)
                    .ok_or_else(|| E::unknown_variant(v, &InfractionKind::KEYS))
            }
        }
        deserializer.deserialize_str(Key)
    }
}

/// The other party of a collision.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct OtherActor {
    /// The actor's id in the world.
    pub id: u32,
    /// What it is.
    pub kind: ObjectKind,
}

/// One infraction event (an element of `summary.json`'s `infractions`, SPEC §9).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Infraction {
    /// What happened.
    pub kind: InfractionKind,
    /// Simulation time, s.
    pub t: f64,
    /// Where the ego was, world x (m).
    pub x: f64,
    /// Where the ego was, world y (m).
    pub y: f64,
    /// The other party of a collision.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub other: Option<OtherActor>,
    /// For [`InfractionKind::OutsideRouteLanes`]: percent of the route length driven outside.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub percentage: Option<f64>,
}

impl Infraction {
    /// An infraction without another party or percentage.
    pub fn new(kind: InfractionKind, t: f64, x: f64, y: f64) -> Infraction {
        Infraction {
            kind,
            t,
            x,
            y,
            other: None,
            percentage: None,
        }
    }

    /// This event's penalty factor (1 for the kinds without one).
    pub fn factor(&self) -> f64 {
        match (self.kind, self.percentage) {
            (InfractionKind::OutsideRouteLanes, Some(p)) => 1.0 - p / 100.0,
            (kind, _) => kind.penalty().unwrap_or(1.0),
        }
    }
}

/// The kilometres a route counts as completed, the denominator of its per-km figures:
/// `max(RC/100 · length_km, 0.001)`, as Leaderboard 1.0's `compute_global_statistics`.
pub fn km_completed(route_completion: f64, route_length_m: f64) -> f64 {
    (route_completion / 100.0 * route_length_m / 1000.0).max(0.001)
}

/// Events of any of `kinds` per `km`: the one per-km count, which a route's score (over its
/// [`km_completed`]) and `eval merge` (over the runs' summed km) both use.
pub fn per_km<'a>(
    infractions: impl IntoIterator<Item = &'a Infraction>,
    kinds: &[InfractionKind],
    km: f64,
) -> f64 {
    infractions
        .into_iter()
        .filter(|i| kinds.contains(&i.kind))
        .count() as f64
        / km
}

/// Infractions per completed kilometre, one figure per kind. Serialised as an object keyed by
/// the kinds' Leaderboard 1.0 keys in [`InfractionKind::TABLE`]'s order.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct InfractionsPerKm([f64; InfractionKind::COUNT]);

impl InfractionsPerKm {
    /// The events of each kind among `infractions`, per `km` (see [`per_km`]).
    pub fn count<'a>(
        infractions: impl IntoIterator<Item = &'a Infraction> + Clone,
        km: f64,
    ) -> InfractionsPerKm {
        InfractionsPerKm(InfractionKind::ALL.map(|k| per_km(infractions.clone(), &[k], km)))
    }

    /// Every kind with its figure, in [`InfractionKind::TABLE`]'s order.
    pub fn iter(&self) -> impl Iterator<Item = (InfractionKind, f64)> + '_ {
        InfractionKind::ALL.into_iter().zip(self.0)
    }
}

impl Index<InfractionKind> for InfractionsPerKm {
    type Output = f64;
    fn index(&self, kind: InfractionKind) -> &f64 {
        &self.0[kind as usize]
    }
}

impl Serialize for InfractionsPerKm {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        let mut map = serializer.serialize_map(Some(InfractionKind::COUNT))?;
        for (kind, v) in self.iter() {
            map.serialize_entry(kind.key(), &v)?;
        }
        map.end()
    }
}

/// Reads the object [`Serialize`] writes. Keys that are no kind are skipped, as the named fields
/// of earlier versions did; a kind left out is 0 (a file written before that kind existed).
impl<'de> Deserialize<'de> for InfractionsPerKm {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<InfractionsPerKm, D::Error> {
        struct PerKm;
        impl<'de> Visitor<'de> for PerKm {
            type Value = InfractionsPerKm;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("an object of infractions per km keyed by Leaderboard 1.0 kind")
            }
            fn visit_map<A: MapAccess<'de>>(
                self,
                mut map: A,
            ) -> Result<InfractionsPerKm, A::Error> {
                let mut per_km = InfractionsPerKm::default();
                while let Some(key) = map.next_key::<String>()? {
                    match InfractionKind::from_key(&key) {
                        Some(kind) => per_km.0[kind as usize] = map.next_value()?,
                        None => {
                            map.next_value::<de::IgnoredAny>()?;
                        }
                    }
                }
                Ok(per_km)
            }
        }
        deserializer.deserialize_map(PerKm)
    }
}

/// The score of one route.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RouteScore {
    /// Route completion, 0–100.
    pub route_completion: f64,
    /// Infraction penalty, 0–1.
    pub infraction_penalty: f64,
    /// Driving score, 0–100.
    pub driving_score: f64,
    /// Infractions per completed km.
    pub infractions_per_km: InfractionsPerKm,
}

/// Scores a route as `compute_route_statistics` does: `completion` is the completion percentage
/// reached, `target_reached` whether the route was completed (then RC = 100), `infractions` every
/// event (including the outside-route-lanes summary), `route_length_m` the route's length.
pub fn score_route(
    completion: f64,
    target_reached: bool,
    infractions: &[Infraction],
    route_length_m: f64,
) -> RouteScore {
    let route_completion = if target_reached { 100.0 } else { completion };
    let infraction_penalty = infractions.iter().map(Infraction::factor).product::<f64>();
    RouteScore {
        route_completion,
        infraction_penalty,
        driving_score: (route_completion * infraction_penalty).max(0.0),
        infractions_per_km: InfractionsPerKm::count(
            infractions,
            km_completed(route_completion, route_length_m),
        ),
    }
}

/// Why a route ended early, or that it was completed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RouteEnd {
    /// RC > 99 % and within 10 m of the end.
    Completed,
    /// 30 m or more from the route.
    Deviated,
    /// Below 0.1 m/s for more than 180 s.
    Blocked,
    /// Past the time budget.
    TimedOut,
}

/// A route that cannot be monitored.
#[derive(Debug, Error, PartialEq)]
pub enum RouteError {
    /// Fewer than two distinct waypoints.
    #[error("a route needs at least two distinct waypoints, got {0}")]
    TooShort(usize),
    /// A waypoint coordinate is NaN or infinite.
    #[error("route waypoint {index} is not finite: ({x}, {y})")]
    NonFinite {
        /// Index of the waypoint.
        index: usize,
        /// Its x.
        x: f64,
        /// Its y.
        y: f64,
    },
}

/// Follows the ego along a route, step by step, the way the Leaderboard 1.0 criteria do:
/// completion, deviation, blocking, timeout, and the distance driven outside the route lanes.
#[derive(Debug, Clone)]
pub struct RouteMonitor {
    /// Resampled waypoints (x, y, heading), 1 m apart.
    points: Vec<[f64; 3]>,
    /// Route length up to each point.
    accum: Vec<f64>,
    index: usize,
    completion: f64,
    completed: bool,
    last_moving: Option<f64>,
    outside_m: f64,
    timeout_s: f64,
}

impl RouteMonitor {
    /// A monitor for the polyline `route` of world `(x, y)` points in driving order.
    pub fn new(route: &[[f64; 2]]) -> Result<RouteMonitor, RouteError> {
        if let Some((index, p)) = route
            .iter()
            .enumerate()
            .find(|(_, p)| !(p[0].is_finite() && p[1].is_finite()))
        {
            return Err(RouteError::NonFinite {
                index,
                x: p[0],
                y: p[1],
            });
        }
        let mut points: Vec<[f64; 3]> = Vec::new();
        let mut accum = Vec::new();
        let mut length = 0.0;
        for pair in route.windows(2) {
            let (a, b) = (pair[0], pair[1]);
            let seg = (b[0] - a[0]).hypot(b[1] - a[1]);
            if seg < 1e-9 {
                continue;
            }
            let heading = (b[1] - a[1]).atan2(b[0] - a[0]);
            let n = seg.ceil() as usize;
            for k in 0..n {
                let f = k as f64 / n as f64;
                points.push([a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1]), heading]);
                accum.push(length + f * seg);
            }
            length += seg;
        }
        let Some(&last) = route.last() else {
            return Err(RouteError::TooShort(0));
        };
        if points.is_empty() {
            return Err(RouteError::TooShort(route.len()));
        }
        let heading = points[points.len() - 1][2];
        points.push([last[0], last[1], heading]);
        accum.push(length);
        Ok(RouteMonitor {
            points,
            accum,
            index: 0,
            completion: 0.0,
            completed: false,
            last_moving: None,
            outside_m: 0.0,
            timeout_s: (SECONDS_PER_METRE * length + INITIAL_SECONDS).trunc(),
        })
    }

    /// The route's length, m.
    pub fn length(&self) -> f64 {
        self.accum[self.accum.len() - 1]
    }

    /// The time budget, s: `int(0.8·length + 5)`.
    pub fn timeout_s(&self) -> f64 {
        self.timeout_s
    }

    /// Completion so far, % (100 once completed).
    pub fn completion(&self) -> f64 {
        if self.completed {
            100.0
        } else {
            self.completion
        }
    }

    /// Whether the route was completed.
    pub fn completed(&self) -> bool {
        self.completed
    }

    /// Index of the last passed waypoint in the 1 m resampling and the distance along the route
    /// to it, m (for agents that want to know where they are on the route).
    pub fn progress(&self) -> (usize, f64) {
        (self.index, self.accum[self.index])
    }

    /// Feeds one step: time `t` (s), the ego's position and speed, and whether it is outside the
    /// route lanes at this step (the outside-route-lanes test's flag). The route length passed
    /// in a step taken outside counts as driven outside. Returns how the route ended, if it did;
    /// checks run in the order completion, deviation, blocked, timeout.
    pub fn update(
        &mut self,
        t: f64,
        x: f64,
        y: f64,
        speed: f64,
        outside: bool,
    ) -> Option<RouteEnd> {
        let last = self.points.len() - 1;
        let before = self.accum[self.index];
        for i in self.index..=(self.index + COMPLETION_WINDOW).min(last) {
            let [px, py, heading] = self.points[i];
            if heading.cos() * (x - px) + heading.sin() * (y - py) > 0.0 {
                self.index = i;
                self.completion = 100.0 * self.accum[i] / self.accum[last];
            }
        }
        if outside {
            self.outside_m += self.accum[self.index] - before;
        }
        let to_end = (x - self.points[last][0]).hypot(y - self.points[last][1]);
        if self.completion > COMPLETION_PERCENT && to_end < COMPLETION_DISTANCE {
            self.completed = true;
            return Some(RouteEnd::Completed);
        }
        let nearest = (self.index..=(self.index + DEVIATION_WINDOW).min(last))
            .map(|i| (x - self.points[i][0]).hypot(y - self.points[i][1]))
            .fold(f64::INFINITY, f64::min);
        if nearest >= DEVIATION_DISTANCE {
            return Some(RouteEnd::Deviated);
        }
        let last_moving = *self.last_moving.get_or_insert(t);
        if speed >= BLOCKED_SPEED {
            self.last_moving = Some(t);
        } else if t - last_moving > BLOCKED_TIME {
            return Some(RouteEnd::Blocked);
        }
        (t > self.timeout_s).then_some(RouteEnd::TimedOut)
    }

    /// The outside-route-lanes summary event that Leaderboard 1.0 emits at the end of a route, if
    /// any distance was driven outside: percent = route length passed outside / route length
    /// passed · 100 ("% of the completed route").
    pub fn outside_lanes_event(&self, t: f64, x: f64, y: f64) -> Option<Infraction> {
        let passed = self.accum[self.index];
        (self.outside_m > 0.0 && passed > 0.0).then(|| Infraction {
            percentage: Some((100.0 * self.outside_m / passed).min(100.0)),
            ..Infraction::new(InfractionKind::OutsideRouteLanes, t, x, y)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn event(kind: InfractionKind) -> Infraction {
        Infraction::new(kind, 1.0, 0.0, 0.0)
    }

    #[test]
    fn vehicle_collision_and_red_light_at_80_percent() {
        let events = [
            event(InfractionKind::CollisionsVehicle),
            event(InfractionKind::RedLight),
        ];
        let s = score_route(80.0, false, &events, 1000.0);
        assert!((s.infraction_penalty - 0.42).abs() < 1e-12);
        assert!((s.driving_score - 33.6).abs() < 1e-9);
        // 0.8 km completed: one of each per 0.8 km.
        assert!((s.infractions_per_km[InfractionKind::CollisionsVehicle] - 1.25).abs() < 1e-12);
        assert!((s.infractions_per_km[InfractionKind::RedLight] - 1.25).abs() < 1e-12);
        assert_eq!(
            s.infractions_per_km[InfractionKind::CollisionsPedestrian],
            0.0
        );
    }

    #[test]
    fn every_factor_multiplies_per_event() {
        use InfractionKind::*;
        let events = [
            event(CollisionsPedestrian),
            event(CollisionsLayout),
            event(StopInfraction),
            event(StopInfraction),
            event(RouteDev),
            Infraction {
                percentage: Some(10.0),
                ..event(OutsideRouteLanes)
            },
        ];
        let s = score_route(50.0, false, &events, 2000.0);
        let expected = 0.5 * 0.65 * 0.8 * 0.8 * 0.9;
        assert!((s.infraction_penalty - expected).abs() < 1e-12);
        assert!((s.driving_score - 50.0 * expected).abs() < 1e-9);
        assert!((s.infractions_per_km[InfractionKind::StopInfraction] - 2.0).abs() < 1e-12);
    }

    #[test]
    fn reaching_the_target_scores_full_completion_and_zero_km_is_guarded() {
        let s = score_route(99.5, true, &[], 500.0);
        assert_eq!((s.route_completion, s.driving_score), (100.0, 100.0));
        let s = score_route(
            0.0,
            false,
            &[event(InfractionKind::CollisionsVehicle)],
            500.0,
        );
        assert_eq!(s.driving_score, 0.0);
        assert!((s.infractions_per_km[InfractionKind::CollisionsVehicle] - 1000.0).abs() < 1e-9);
    }

    #[test]
    fn the_kind_table_is_consistent() {
        for (i, spec) in InfractionKind::TABLE.iter().enumerate() {
            assert_eq!(spec.kind as usize, i);
            assert_eq!(InfractionKind::from_key(spec.key), Some(spec.kind));
            assert_eq!(serde_json::to_value(spec.kind).unwrap(), spec.key);
            // Only the route-ending kinds and the percentage event carry no fixed factor.
            assert_eq!(
                spec.penalty.is_none(),
                spec.ends_route || spec.kind == InfractionKind::OutsideRouteLanes,
                "{}",
                spec.key
            );
        }
        let collisions: Vec<_> = [
            ObjectKind::Pedestrian,
            ObjectKind::Vehicle,
            ObjectKind::Static,
        ]
        .map(InfractionKind::collision_with)
        .into();
        let flagged: Vec<_> = InfractionKind::ALL
            .into_iter()
            .filter(|k| k.is_collision())
            .collect();
        assert_eq!(collisions, flagged);
        assert_eq!(InfractionKind::from_key("collisions"), None);
        assert!(serde_json::from_str::<InfractionKind>("\"collision\"").is_err());
    }

    #[test]
    fn per_kind_figures_add_up_to_the_event_counts() {
        use InfractionKind::*;
        let kinds = [
            CollisionsVehicle,
            CollisionsVehicle,
            CollisionsVehicle,
            RedLight,
            StopInfraction,
            StopInfraction,
            RouteTimeout,
        ];
        let events: Vec<_> = kinds.into_iter().map(event).collect();
        for (rc, length) in [(80.0, 1000.0), (37.3, 2719.0), (0.0, 500.0), (100.0, 0.5)] {
            let km = km_completed(rc, length);
            assert!(km >= 0.001);
            let s = score_route(rc, false, &events, length);
            for (kind, v) in s.infractions_per_km.iter() {
                let n = kinds.iter().filter(|&&k| k == kind).count();
                // Each figure is the count over the km, rounded once.
                assert_eq!(v, n as f64 / km, "{kind:?}");
                assert_eq!(v, per_km(&events, &[kind], km));
            }
            let total: f64 = s.infractions_per_km.iter().map(|(_, v)| v).sum();
            assert!((total * km - kinds.len() as f64).abs() < 1e-9, "{total}");
            assert_eq!(
                per_km(&events, &InfractionKind::ALL, km),
                kinds.len() as f64 / km
            );
        }
    }

    #[test]
    fn per_km_figures_read_and_write_the_named_fields_of_earlier_versions() {
        // `infractions_per_km` as written when it was a struct with one field per kind.
        let old = r#"{"collisions_pedestrian":0.0,"collisions_vehicle":1.25,"collisions_layout":0.0,"red_light":2.5,"stop_infraction":0.0,"outside_route_lanes":0.0,"route_dev":0.0,"route_timeout":1.25,"vehicle_blocked":0.0}"#;
        let v: InfractionsPerKm = serde_json::from_str(old).unwrap();
        assert_eq!(v[InfractionKind::CollisionsVehicle], 1.25);
        assert_eq!(v[InfractionKind::RedLight], 2.5);
        assert_eq!(v[InfractionKind::RouteTimeout], 1.25);
        assert_eq!(serde_json::to_string(&v).unwrap(), old);
        // Keys that are no kind are skipped; a kind left out is 0.
        let v: InfractionsPerKm =
            serde_json::from_str(r#"{"red_light": 3.0, "wrong_way": 1.0}"#).unwrap();
        assert_eq!(v[InfractionKind::RedLight], 3.0);
        assert_eq!(v.iter().map(|(_, x)| x).sum::<f64>(), 3.0);
        assert!(serde_json::from_str::<InfractionsPerKm>(r#"{"red_light": "x"}"#).is_err());
    }

    fn straight(length: f64) -> RouteMonitor {
        RouteMonitor::new(&[[0.0, 0.0], [length, 0.0]]).unwrap()
    }

    #[test]
    fn completion_follows_passed_waypoints_and_rounds_near_the_end() {
        let mut m = straight(200.0);
        assert_eq!(m.timeout_s(), 165.0);
        let mut t = 0.0;
        let mut end = None;
        let mut x = 0.0;
        while end.is_none() && x < 250.0 {
            t += 0.05;
            x += 0.5;
            end = m.update(t, x, 1.0, 10.0, false);
            if x == 100.0 {
                assert!((m.completion() - 49.5).abs() < 1.0, "{}", m.completion());
            }
        }
        assert_eq!(end, Some(RouteEnd::Completed));
        // Completed as soon as more than 99 % (198 m) was passed, 2 m before the end.
        assert!(x > 198.0 && x < 200.0, "{x}");
        assert_eq!(m.completion(), 100.0);
    }

    #[test]
    fn deviation_blocking_and_timeout_end_the_route() {
        let mut m = straight(100.0);
        assert_eq!(m.update(0.05, 5.0, 29.0, 5.0, false), None);
        assert_eq!(
            m.update(0.10, 5.0, 30.5, 5.0, false),
            Some(RouteEnd::Deviated)
        );

        let mut m = straight(1000.0);
        let mut end = None;
        let mut t = 0.0;
        while end.is_none() {
            t += 0.05;
            end = m.update(t, 1.0, 0.0, 0.05, false);
        }
        assert_eq!(end, Some(RouteEnd::Blocked));
        assert!((t - 180.05).abs() < 0.06, "{t}");

        let mut m = straight(10.0);
        assert_eq!(m.timeout_s(), 13.0);
        assert_eq!(m.update(13.0, -1.0, 0.0, 1.0, false), None);
        assert_eq!(
            m.update(13.05, -1.0, 0.0, 1.0, false),
            Some(RouteEnd::TimedOut)
        );
    }

    #[test]
    fn outside_lanes_distance_becomes_one_percentage_of_the_completed_route() {
        let mut m = straight(100.0);
        assert!(m.outside_lanes_event(1.0, 0.0, 0.0).is_none());
        // 40 m of the 100 m route passed, the waypoints 21..=25 of them while outside: 5 m of the
        // 40 m completed, 12.5 % (Leaderboard 1.0 divides by the distance completed, not the
        // route's length).
        for k in 1..=40 {
            let outside = (21..=25).contains(&k);
            m.update(0.05 * k as f64, k as f64 + 0.5, 0.0, 5.0, outside);
        }
        let e = m.outside_lanes_event(2.0, 0.0, 0.0).unwrap();
        assert_eq!(e.percentage, Some(12.5));
        assert!((e.factor() - 0.875).abs() < 1e-12);
        // Standing still outside passes no route: nothing more counts.
        for k in 41..=60 {
            m.update(0.05 * k as f64, 40.5, 0.0, 0.0, true);
        }
        assert_eq!(
            m.outside_lanes_event(3.0, 0.0, 0.0).unwrap().percentage,
            Some(12.5)
        );
    }

    #[test]
    fn bad_routes_are_errors() {
        assert_eq!(RouteMonitor::new(&[]).unwrap_err(), RouteError::TooShort(0));
        assert_eq!(
            RouteMonitor::new(&[[1.0, 1.0], [1.0, 1.0]]).unwrap_err(),
            RouteError::TooShort(2)
        );
        assert!(matches!(
            RouteMonitor::new(&[[0.0, 0.0], [f64::NAN, 1.0]]),
            Err(RouteError::NonFinite { index: 1, .. })
        ));
    }

    #[test]
    fn infractions_serialise_with_leaderboard_keys() {
        let e = Infraction {
            other: Some(OtherActor {
                id: 4,
                kind: ObjectKind::Vehicle,
            }),
            ..Infraction::new(InfractionKind::CollisionsVehicle, 2.5, 1.0, -3.0)
        };
        let json = serde_json::to_value(&e).unwrap();
        assert_eq!(json["kind"], "collisions_vehicle");
        assert_eq!(json["other"]["kind"], "vehicle");
        assert!(json.get("percentage").is_none());
    }
}
