//! The ego: its dynamic vehicle, the lanes under its box, its route progress and junction
//! reservation, and the monitoring that reports its infractions (red lights, stop signs, route
//! ends) for scoring.

use std::sync::Arc;

use tarmac_geom::segments_cross;
use tarmac_route::Route;

use super::intersections::Intersections;
use super::outside_lanes::OutsideLanesTest;
use super::{EventHandler, LaneRun, MAX_RUN, NONE, StepCtx};
use crate::collision::Obb;
use crate::control::{Control, ControlWarning};
use crate::dynamics::{Vehicle, VehicleState};
use crate::lights::LightState;
use crate::roads::{LaneIx, Roads, same_level};
use crate::scenario::{Scenario, ScenarioError};
use crate::scoring::{Infraction, InfractionKind, RouteEnd, RouteMonitor};

/// The ego vehicle and what the world tracks about it.
#[derive(Debug, Clone)]
pub(crate) struct Ego {
    pub vehicle: Vehicle,
    pub route: Option<Arc<Route>>,
    pub monitor: Option<RouteMonitor>,
    pub progress: usize,
    /// The driving lanes under the box at the ego's level, with its distance along each.
    pub occupancy: [(LaneIx, f64); 8],
    pub n_occ: usize,
    /// Height (m) of the lane under it, followed from lane to lane: which level it is on where
    /// a bridge crosses a road.
    pub z: f64,
    pub front: [f64; 2],
    pub ended: Option<RouteEnd>,
    pub held: LaneRun,
    pub n_held: usize,
    pub exit: LaneIx,
    pub request_since: f64,
    /// Where the ego's front was when it last stood still (< 0.1 m/s), for stop signs.
    pub last_stop_front: Option<[f64; 2]>,
    /// Leaderboard 1.0's outside-route-lanes test.
    pub lanes_test: OutsideLanesTest,
}

/// What the ego's step gives the world's step result.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct EgoStep {
    /// Set when the control had to be repaired.
    pub warning: ControlWarning,
    /// Whether the ego is outside the route lanes (off the road or in a wrong lane).
    pub outside_route_lanes: bool,
    /// Set on the step the route ends.
    pub route_end: Option<RouteEnd>,
}

/// The box of vehicle `v`.
pub(crate) fn ego_obb(v: &Vehicle) -> Obb {
    let s = &v.state;
    Obb::new(s.x, s.y, s.yaw, v.params.length, v.params.width)
}

impl Ego {
    /// The ego at the start of `route`, standing, with the scenario's vehicle.
    pub(crate) fn new(
        roads: &Roads,
        scenario: &Scenario,
        route: Route,
    ) -> Result<Ego, ScenarioError> {
        let first = route
            .points
            .first()
            .copied()
            .ok_or(ScenarioError::Invalid {
                field: "route",
                value: 0.0,
                rule: "a route with waypoints",
            })?;
        if roads.index_of(first.lane).is_none() {
            return Err(ScenarioError::SpawnOffRoad {
                x: first.x,
                y: first.y,
                reason: "the route does not start on a driving lane".into(),
            });
        }
        let points: Vec<[f64; 2]> = route.points.iter().map(|p| [p.x, p.y]).collect();
        let monitor = RouteMonitor::new(&points).map_err(|e| ScenarioError::SpawnOffRoad {
            x: first.x,
            y: first.y,
            reason: e.to_string(),
        })?;
        let vehicle = Vehicle::new(scenario.ego.clone(), first.x, first.y, first.yaw, 0.0);
        let z = roads.net.height_on(first.lane, first.x, first.y);
        let (s, c) = first.yaw.sin_cos();
        let half = 0.5 * scenario.ego.length;
        Ok(Ego {
            front: [first.x + c * half, first.y + s * half],
            vehicle,
            route: Some(Arc::new(route)),
            monitor: Some(monitor),
            progress: 0,
            occupancy: [(NONE, 0.0); 8],
            n_occ: 0,
            z,
            ended: None,
            held: [NONE; MAX_RUN],
            n_held: 0,
            exit: NONE,
            request_since: -1.0,
            last_stop_front: None,
            lanes_test: OutsideLanesTest::default(),
        })
    }

    /// The ego's centre `(x, y)`.
    pub(crate) fn position(&self) -> (f64, f64) {
        (self.vehicle.state.x, self.vehicle.state.y)
    }

    /// Applies `control` for one step and monitors the result: red lights and stop signs run,
    /// the lanes under the box, route progress (giving the junction reservation back once past
    /// it) and the route's end. Once the route is over the ego stays where it is.
    pub(crate) fn step(
        &mut self,
        ctx: &StepCtx<'_>,
        control: Control,
        junctions: &mut Intersections,
        events: &mut impl EventHandler,
    ) -> EgoStep {
        if self.ended.is_some() {
            return EgoStep {
                warning: control.sanitized().1,
                ..EgoStep::default()
            };
        }
        let roads = ctx.roads;
        let t_next = ctx.t + crate::DT;
        let warning = self.vehicle.step(control).warning;
        let s = self.vehicle.state;
        let obb = ego_obb(&self.vehicle);
        let (sn, cs) = s.yaw.sin_cos();
        let front = [s.x + cs * obb.half_length, s.y + sn * obb.half_length];
        self.check_red_lights(ctx, &s, front, t_next, events);
        self.check_stop_signs(roads, &s, front, t_next, events);
        self.front = front;
        self.update_lanes_under(roads, &s, &obb);
        let outside = self.route.is_some() && self.lanes_test.update(&roads.net, s.x, s.y, s.yaw);
        self.update_progress(roads, &s, junctions);
        let route_end = self.update_monitor(&s, outside, t_next, events);
        EgoStep {
            warning,
            outside_route_lanes: outside,
            route_end,
        }
    }

    /// Red lights: the front crossed (from `self.front` to `front`) a red stop line in its
    /// direction of travel.
    fn check_red_lights(
        &self,
        ctx: &StepCtx<'_>,
        s: &VehicleState,
        front: [f64; 2],
        t_next: f64,
        events: &mut impl EventHandler,
    ) {
        for (li, light) in ctx.roads.lights.iter().enumerate() {
            if ctx.lights[li] != LightState::Red {
                continue;
            }
            for sl in &light.stop_lines {
                let mid = [
                    0.5 * (sl.left[0] + sl.right[0]),
                    0.5 * (sl.left[1] + sl.right[1]),
                ];
                if (mid[0] - front[0]).abs() > 10.0 || (mid[1] - front[1]).abs() > 10.0 {
                    continue;
                }
                if (s.yaw - sl.yaw).cos() > 0.0
                    && segments_cross(self.front, front, sl.left, sl.right)
                {
                    events.on_infraction(Infraction::new(
                        InfractionKind::RedLight,
                        t_next,
                        s.x,
                        s.y,
                    ));
                    break;
                }
            }
        }
    }

    /// Stop signs: crossing a stop line is an infraction unless the ego last stood still
    /// (< 0.1 m/s, Leaderboard 1.0's threshold) with its front within 4 m before that line.
    fn check_stop_signs(
        &mut self,
        roads: &Roads,
        s: &VehicleState,
        front: [f64; 2],
        t_next: f64,
        events: &mut impl EventHandler,
    ) {
        if s.speed() < 0.1 {
            self.last_stop_front = Some(front);
        }
        let mut crossed_sign = false;
        let mut ran_sign = false;
        for sign in &roads.stop_signs {
            for sl in &sign.stop_lines {
                let mid = [
                    0.5 * (sl.left[0] + sl.right[0]),
                    0.5 * (sl.left[1] + sl.right[1]),
                ];
                if (mid[0] - front[0]).abs() > 10.0 || (mid[1] - front[1]).abs() > 10.0 {
                    continue;
                }
                if (s.yaw - sl.yaw).cos() <= 0.0
                    || !segments_cross(self.front, front, sl.left, sl.right)
                {
                    continue;
                }
                crossed_sign = true;
                let (sy, cy) = sl.yaw.sin_cos();
                let stopped = self.last_stop_front.is_some_and(|f| {
                    let ahead = (mid[0] - f[0]) * cy + (mid[1] - f[1]) * sy;
                    let across = (-(mid[0] - f[0]) * sy + (mid[1] - f[1]) * cy).abs();
                    (-0.5..4.0).contains(&ahead) && across < 2.5
                });
                ran_sign |= !stopped;
            }
        }
        if ran_sign {
            // One event per crossing, however many overlapping lanes' lines were crossed.
            events.on_infraction(Infraction::new(
                InfractionKind::StopInfraction,
                t_next,
                s.x,
                s.y,
            ));
        }
        if crossed_sign {
            self.last_stop_front = None;
        }
    }

    /// Records the driving lanes under the box (centre and corners) at its level with the
    /// ego's distance along each, and follows its height: that of the nearest of them (a lane
    /// on another level, a bridge over it or a road under it, is not under the box).
    fn update_lanes_under(&mut self, roads: &Roads, s: &VehicleState, obb: &Obb) {
        self.n_occ = 0;
        let corners = obb.corners();
        let probes = [[s.x, s.y], corners[0], corners[1], corners[2], corners[3]];
        let mut on_lanes: [LaneIx; 8] = [NONE; 8];
        let mut n_on = 0;
        for p in &probes {
            for id in roads.net.lanes_at(p[0], p[1]) {
                if let Some(ix) = roads.index_of(id)
                    && !on_lanes[..n_on].contains(&ix)
                    && n_on < on_lanes.len()
                {
                    on_lanes[n_on] = ix;
                    n_on += 1;
                }
            }
        }
        let mut nearest = (f64::INFINITY, self.z);
        for &ix in &on_lanes[..n_on] {
            let pts = &roads.lanes[ix as usize].points;
            let (mut best, mut sd, mut z) = (f64::INFINITY, 0.0, 0.0);
            for p in pts {
                let d = (p.x - s.x).powi(2) + (p.y - s.y).powi(2);
                if d < best {
                    best = d;
                    sd = p.dist;
                    z = p.z;
                }
            }
            if !same_level(z, self.z) {
                continue;
            }
            if best < nearest.0 {
                nearest = (best, z);
            }
            self.occupancy[self.n_occ] = (ix, sd);
            self.n_occ += 1;
        }
        self.z = nearest.1;
    }

    /// Route progress; the junction reservation is given back once the ego is past it.
    fn update_progress(&mut self, roads: &Roads, s: &VehicleState, junctions: &mut Intersections) {
        let Some(route) = &self.route else { return };
        if let Some(loc) = route.locate(s.x, s.y, self.progress.saturating_sub(2), 40) {
            self.progress = loc.index;
        }
        if self.n_held > 0 {
            let lane_here = route
                .points
                .get(self.progress)
                .and_then(|p| roads.index_of(p.lane));
            // Inside while the middle of its rear is on a held lane: a rear corner still over
            // the edge of a wide junction lane kept the run for good while the ego queued just
            // past it, and a vehicle waiting for that lane held up the ego's queue (issue 19:
            // Town03).
            let (sn, cs) = s.yaw.sin_cos();
            let half = 0.5 * self.vehicle.params.length;
            let rear = [s.x - cs * half, s.y - sn * half];
            // The lanes under the box are already those of its level.
            let under = &self.occupancy[..self.n_occ];
            let at_centre_or_rear: Vec<LaneIx> = [[s.x, s.y], rear]
                .iter()
                .flat_map(|p| roads.net.lanes_at(p[0], p[1]))
                .filter_map(|id| roads.index_of(id))
                .collect();
            let inside =
                |ix: LaneIx| at_centre_or_rear.contains(&ix) && under.iter().any(|o| o.0 == ix);
            // A held lane goes back once the route has passed it and the ego is not inside it:
            // all of them once the ego is out of the junctions, and in a junction those of
            // an earlier junction. (Before, none went back while the ego stood in the next
            // junction: a long one, as in Town04's centre, kept the last junction's lane held
            // while the ego queued in it, and the queue at that lane waited for good, issue 19.)
            let junction_here = lane_here.map(|l| roads.lanes[l as usize].junction);
            let mut k = 0;
            while k < self.n_held {
                let l = self.held[k];
                let earlier = match junction_here {
                    Some(None) => true,
                    Some(j) => roads.lanes[l as usize].junction != j,
                    None => false,
                };
                if earlier && !inside(l) && route_passed(roads, route, self.progress, &[l]) {
                    junctions.release_lane(l);
                    self.held.copy_within(k + 1..self.n_held, k);
                    self.n_held -= 1;
                } else {
                    k += 1;
                }
            }
            if self.n_held == 0 {
                if self.exit != NONE {
                    junctions.release_exit(self.exit);
                }
                self.exit = NONE;
            }
        }
    }

    /// Updates the route monitor (distance driven outside the route lanes, completion,
    /// deviation, blocking, timeout); reports and returns how the route ended, if it did now.
    fn update_monitor(
        &mut self,
        s: &VehicleState,
        outside: bool,
        t_next: f64,
        events: &mut impl EventHandler,
    ) -> Option<RouteEnd> {
        let m = self.monitor.as_mut()?;
        let end = m.update(t_next, s.x, s.y, s.speed(), outside);
        if let Some(kind) = end {
            let inf = match kind {
                RouteEnd::Completed => None,
                RouteEnd::Deviated => Some(InfractionKind::RouteDev),
                RouteEnd::Blocked => Some(InfractionKind::VehicleBlocked),
                RouteEnd::TimedOut => Some(InfractionKind::RouteTimeout),
            };
            if let Some(k) = inf {
                events.on_infraction(Infraction::new(k, t_next, s.x, s.y));
            }
            self.ended = Some(kind);
        }
        end
    }
}

/// Whether every lane in `held` appears on the route only before `progress`.
pub(crate) fn route_passed(roads: &Roads, route: &Route, progress: usize, held: &[LaneIx]) -> bool {
    route
        .points
        .iter()
        .skip(progress)
        .take(30)
        .all(|p| roads.index_of(p.lane).is_none_or(|ix| !held.contains(&ix)))
}
