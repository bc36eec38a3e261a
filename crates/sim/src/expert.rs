//! The expert: a privileged autopilot for the ego (CARLA's Autopilot / the thesis's data
//! collector). It reads the world directly — route, vehicles, pedestrians, light states, the
//! junction manager — and drives the dynamic ego model with:
//!
//! * **Lateral**: pure pursuit on the dense route from the rear axle, look-ahead
//!   `clamp(3 + 0.35·v, 4, 10)` m, converted to the steering command through the car's maximum
//!   road-wheel angle.
//! * **Speed limit**: 8 m/s on straight road, capped by the route's curvature at 2.5 m/s²
//!   lateral and reached with ≤ 2 m/s² of braking ahead of each curve.
//! * **Obstacles**: IDM (time gap 1 s, jam gap 2 m) behind the nearest of: a vehicle on the
//!   ego's level whose box comes within the ego's half width + 0.5 m of the route ahead
//!   (crossing traffic in the junction included, its speed projected on the route; at speed,
//!   one alongside where the route leads into its lane is let pass, looked for also where it
//!   will be; one that waits for the ego is passed);
//!   a pedestrian within the half width plus 0.7 m of it, now or (on the road) where it walks
//!   to by the time the ego arrives; the stop line of the next junction while its light is
//!   red, or yellow and stoppable at 3.5 m/s²; the same stop line while the junction manager
//!   has not let the ego in (first come, first served with the NPCs).
//! * **Pedals**: the IDM acceleration is turned into throttle or brake through the vehicle's own
//!   force map (drive force limit, power limit, rolling resistance, drag, brake force): privileged
//!   feed-forward, with the actuator lags left to the vehicle.

use std::sync::Arc;

use tarmac_geom::wrap_angle;
use tarmac_route::{Route, RoutePoint};

use crate::agent::{Agent, Observation};
use crate::collision::Disc;
use crate::control::Control;
use crate::dynamics::{GRAVITY, VehicleParams};
use crate::lights::LightState;
use crate::roads::{LaneIx, StopLine};
use crate::world::{EGO_ID, EgoState, World};

/// Cruising speed on straight road (m/s).
pub const EXPERT_SPEED: f64 = 8.0;
const LATERAL_ACCEL: f64 = 2.5;
const BRAKE_PLAN: f64 = 2.0;
const HEADWAY: f64 = 1.0;
const ACCEL: f64 = 1.5;
const DECEL: f64 = 2.5;
const JAM_GAP: f64 = 2.0;
/// Above this speed (m/s) the expert lets a vehicle alongside pass before it merges into its
/// lane; below it, it noses in.
const MERGE_SPEED: f64 = 3.0;

/// The privileged expert (see the module docs).
#[derive(Debug, Clone, Default)]
pub struct Expert {
    route: Option<Arc<Route>>,
    speed_cap: Vec<f64>,
    progress: usize,
    /// The stop sign (index into `Roads::stop_signs`) it has already stopped for.
    sign_done: Option<u32>,
}

impl Expert {
    /// A fresh expert; it picks up the world's route at its first step.
    pub fn new() -> Expert {
        Expert::default()
    }

    fn prepare(&mut self, route: &Arc<Route>) {
        if self.route.as_ref().is_some_and(|r| Arc::ptr_eq(r, route)) {
            return;
        }
        let pts = &route.points;
        let mut cap = vec![EXPERT_SPEED; pts.len()];
        for (i, c) in cap.iter_mut().enumerate() {
            // Curvature from the heading change over ±2 points.
            let (a, b) = (i.saturating_sub(2), (i + 2).min(pts.len() - 1));
            let ds = pts[b].dist - pts[a].dist;
            if ds > 0.5 {
                let dyaw = wrap_angle(pts[b].yaw - pts[a].yaw).abs();
                let kappa = dyaw / ds;
                if kappa > 1e-6 {
                    *c = c.min((LATERAL_ACCEL / kappa).sqrt());
                }
            }
        }
        self.speed_cap = cap;
        self.route = Some(Arc::clone(route));
        self.progress = 0;
    }
}

fn idm(v: f64, v0: f64, gap: f64, v_lead: f64) -> f64 {
    let free = 1.0 - (v / v0.max(0.1)).powi(4);
    if !gap.is_finite() {
        return ACCEL * free;
    }
    let s_star =
        JAM_GAP + (v * HEADWAY + v * (v - v_lead) / (2.0 * (ACCEL * DECEL).sqrt())).max(0.0);
    ACCEL * (free - (s_star / gap.max(0.05)).powi(2))
}

impl Agent for Expert {
    fn name(&self) -> &str {
        "expert"
    }

    fn act(&mut self, obs: &Observation<'_>) -> Control {
        let world = obs.world;
        let (Some(route), Some(vehicle)) = (world.route(), world.ego_vehicle()) else {
            return Control::BRAKE;
        };
        self.prepare(route);
        let route = Arc::clone(route);
        let pts = &route.points;
        let p = &vehicle.params;
        let ego = obs.ego;
        let v = ego.v;
        let Some(loc) = route.locate(ego.x, ego.y, self.progress.saturating_sub(2), 40) else {
            return Control::BRAKE;
        };
        self.progress = loc.index;
        let here = loc.dist;
        let steer = pursuit_steer(pts, loc.index, here, &ego, p);
        let v_allowed = self.speed_limit(pts, loc.index, here, v);
        let ahead = Ahead::new(&pts[loc.index..], here, ego, p);
        let lead = self.nearest_obstacle(world, &ahead);
        let a = idm(v, v_allowed, lead.gap, lead.v).clamp(-8.0, ACCEL);
        let remaining = pts.last().map_or(0.0, |l| l.dist) - here;
        pedals(p, v, a, steer, remaining)
    }
}

/// The nearest obstacle found so far along the route: the gap to it (m), its speed along the
/// route (m/s) and what it is.
struct Lead {
    gap: f64,
    v: f64,
    cause: Option<EgoHold>,
}

impl Lead {
    const NONE: Lead = Lead {
        gap: f64::INFINITY,
        v: 0.0,
        cause: None,
    };

    /// Takes the obstacle `cause` at `gap` moving at `v` if it is nearer than the current one.
    fn offer(&mut self, gap: f64, v: f64, cause: EgoHold) {
        if gap < self.gap {
            *self = Lead {
                gap,
                v,
                cause: Some(cause),
            };
        }
    }
}

/// What the route ahead holds the ego back for, as the expert sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum EgoHold {
    /// A vehicle (or parked car) whose box comes near the route ahead: its actor id.
    Vehicle(u32),
    /// A pedestrian near the route ahead, now or where it walks to: its actor id.
    Pedestrian(u32),
    /// The stop line of the next junction: its light says stop (`light`), or the junction
    /// manager has not granted the ego junction lane `lane` (`granted == false`).
    Junction {
        /// The junction lane (driving-lane index) the route enters.
        lane: LaneIx,
        /// The light governing it, if any.
        light: Option<LightState>,
        /// Whether the ego holds the lane's reservation.
        granted: bool,
    },
    /// The stop line of light `light` (index into `Roads::lights`) that the route crosses.
    Light(usize),
    /// The line of stop sign `sign` (index into `Roads::stop_signs`) not yet stopped at.
    StopSign(u32),
}

/// The obstacle the expert would stop or slow for at the ego's place in `world` now: `(gap,
/// its speed along the route, what it is)`, `None` with a free road ahead, no ego or no route.
/// The stop sign the ego already stood at is not known here (it is the expert's memory), so a
/// sign just behind the stop is still named.
pub fn ego_hold(world: &World) -> Option<(f64, f64, EgoHold)> {
    let route = world.route()?;
    let vehicle = world.ego_vehicle()?;
    let ego = world.ego_state()?;
    let pts = &route.points;
    let loc = route.locate(
        ego.x,
        ego.y,
        world.ego_route_progress()?.saturating_sub(2),
        40,
    )?;
    let ahead = Ahead::new(&pts[loc.index..], loc.dist, ego, &vehicle.params);
    let lead = Expert::default().nearest_obstacle(world, &ahead);
    lead.cause.map(|c| (lead.gap, lead.v, c))
}

/// The ego and the route ahead of it, as the obstacle checks see them.
struct Ahead<'a> {
    /// The route from the ego's place on it on.
    pts: &'a [RoutePoint],
    /// The ego's distance along the route (m).
    here: f64,
    ego: EgoState,
    half_len: f64,
    half_wid: f64,
}

impl<'a> Ahead<'a> {
    /// The ego (with the dimensions `p`) at distance `here` along the route, `pts` the route
    /// from its place on.
    fn new(pts: &'a [RoutePoint], here: f64, ego: EgoState, p: &VehicleParams) -> Ahead<'a> {
        Ahead {
            pts,
            here,
            ego,
            half_len: 0.5 * p.length,
            half_wid: 0.5 * p.width,
        }
    }

    /// How far ahead vehicles and pedestrians are looked for (m).
    fn look(&self) -> f64 {
        (3.0 * self.ego.v + 15.0).max(20.0)
    }
}

/// Lateral control: pure pursuit from the rear axle, as a steering command.
fn pursuit_steer(
    pts: &[RoutePoint],
    index: usize,
    here: f64,
    ego: &EgoState,
    p: &VehicleParams,
) -> f64 {
    let v = ego.v;
    let look = (3.0 + 0.35 * v).clamp(4.0, 10.0);
    let mut k = index;
    while k + 1 < pts.len() && pts[k].dist < here + look {
        k += 1;
    }
    let (sy, cy) = ego.yaw.sin_cos();
    let rear = [ego.x - cy * p.lr, ego.y - sy * p.lr];
    let (dx, dy) = (pts[k].x - rear[0], pts[k].y - rear[1]);
    let (fx, fy) = (dx * cy + dy * sy, -dx * sy + dy * cy);
    let ld = fx.hypot(fy).max(1.0);
    let alpha = fy.atan2(fx);
    let delta = (2.0 * p.wheelbase() * alpha.sin() / ld).atan();
    (delta / p.max_steer).clamp(-1.0, 1.0)
}

/// The nearest vehicle (NPC or parked car) on the ego's level whose box comes within the ego's
/// half width + 0.5 m of the route ahead, its speed projected on the route.
fn vehicles_ahead(world: &World, ahead: &Ahead<'_>, lead: &mut Lead) {
    let ego = &ahead.ego;
    let look_obs = ahead.look();
    let (sy, cy) = ego.yaw.sin_cos();
    for veh in world.vehicles().chain(world.static_obstacles()) {
        if !world.on_ego_level(veh.z) {
            continue;
        }
        let o = &veh.obb;
        if (o.x - ego.x).hypot(o.y - ego.y) > look_obs + ahead.half_len + o.bounding_radius() {
            continue;
        }
        // A vehicle alongside (the boxes overlap along the ego's heading) that comes near the
        // route ahead is where the route leads into its lane (a lane change, a merge). At speed
        // the ego lets it pass and merges behind it; it is also looked for where it will be
        // (along its own lanes) when the ego gets to each point. Slower (queues, a start from
        // standstill) the ego noses in past one whose centre is behind its own, which then
        // waits for it. One that waits for the ego (directly or down its chain of leaders) is
        // passed in any case: stopping for it too stood both still for good (issue 19:
        // Town03's and Town06's multi-lane roads).
        let along = (o.x - ego.x) * cy + (o.y - ego.y) * sy;
        let alongside = along < ahead.half_len + o.half_length;
        let merging = ego.v > MERGE_SPEED;
        if (along < 0.0 && !merging) || (alongside && waits_for_ego(world, veh.id)) {
            continue;
        }
        let predict = merging && alongside && veh.speed > 0.5 && (o.yaw - ego.yaw).cos() > 0.5;
        for pt in ahead.pts {
            let d = pt.dist - ahead.here;
            if d > look_obs {
                break;
            }
            let disc = Disc {
                x: pt.x,
                y: pt.y,
                radius: ahead.half_wid + 0.5,
            };
            let later = || {
                let t = (d / ego.v.max(2.0)).min(4.0);
                world
                    .vehicle_box_ahead(veh.id, veh.speed * t)
                    .is_some_and(|b| b.overlaps_disc(&disc))
            };
            if o.overlaps_disc(&disc) || (predict && later()) {
                let v = (veh.speed * (o.yaw - pt.yaw).cos()).max(0.0);
                lead.offer(d - ahead.half_len, v, EgoHold::Vehicle(veh.id));
                break;
            }
        }
    }
}

/// Whether vehicle `id` follows the ego, or a vehicle that does, and so on (a few links).
fn waits_for_ego(world: &World, id: u32) -> bool {
    let mut next = world.leader_of(id);
    for _ in 0..8 {
        match next {
            Some(EGO_ID) => return true,
            Some(v) => next = world.leader_of(v),
            None => return false,
        }
    }
    false
}

/// The nearest pedestrian on the ego's level within the ego's half width + 0.7 m of the route
/// ahead, now or (on the road) where it walks to by the time the ego arrives (at most 4 s
/// ahead).
fn pedestrians_ahead(world: &World, ahead: &Ahead<'_>, lead: &mut Lead) {
    let ego = &ahead.ego;
    let v = ego.v;
    let look_obs = ahead.look();
    for ped in world.pedestrians().filter(|p| world.on_ego_level(p.z)) {
        let c = &ped.disc;
        if (c.x - ego.x).hypot(c.y - ego.y) > look_obs + ahead.half_len {
            continue;
        }
        for pt in ahead.pts {
            let d = pt.dist - ahead.here;
            if d > look_obs {
                break;
            }
            let t_reach = (d / v.max(2.0)).min(4.0);
            let (vy_p, vx_p) = ped.yaw.sin_cos();
            let (px, py) = if ped.on_road {
                (
                    c.x + vx_p * ped.speed * t_reach,
                    c.y + vy_p * ped.speed * t_reach,
                )
            } else {
                (c.x, c.y)
            };
            let reach = ahead.half_wid + c.radius + 0.7;
            if (pt.x - c.x).hypot(pt.y - c.y) < reach || (pt.x - px).hypot(pt.y - py) < reach {
                lead.offer(
                    d - ahead.half_len - c.radius,
                    0.0,
                    EgoHold::Pedestrian(ped.id),
                );
                break;
            }
        }
    }
}

/// The stop line of the next junction within 50 m (unless the ego is in one already) while its
/// light is red, or yellow and stoppable at 3.5 m/s², or while the junction manager has not let
/// the ego in.
fn junction_ahead(world: &World, ahead: &Ahead<'_>, lead: &mut Lead) {
    let v = ahead.ego.v;
    let roads = world.roads();
    let current_in_junction = ahead
        .pts
        .first()
        .and_then(|pt| roads.index_of(pt.lane))
        .is_some_and(|l| roads.lanes[l as usize].junction.is_some());
    if current_in_junction {
        return;
    }
    for pt in ahead.pts {
        let d = pt.dist - ahead.here;
        if d > 50.0 {
            break;
        }
        let Some(lane) = roads.index_of(pt.lane) else {
            continue;
        };
        if roads.lanes[lane as usize].junction.is_none() {
            continue;
        }
        let stop_gap = d - ahead.half_len;
        let light = world.lane_light(lane);
        let light_stop = match light {
            Some(LightState::Red) => true,
            Some(LightState::Yellow) => stop_gap > v * v / (2.0 * 3.5),
            _ => false,
        };
        let granted = world.ego_may_enter(lane);
        // Compared before clamping, as the expert always has: a line just behind the front
        // (within 1 m) still holds it at a gap of 0.
        if (light_stop || !granted) && stop_gap > -1.0 && stop_gap < lead.gap {
            *lead = Lead {
                gap: stop_gap.max(0.0),
                v: 0.0,
                cause: Some(EgoHold::Junction {
                    lane,
                    light,
                    granted,
                }),
            };
        }
        break;
    }
}

/// Where the route ahead (within 50 m) makes the ego's front cross stop line `sl` in its
/// direction of travel, as the distance along the route of the first point past it.
fn crossing(ahead: &Ahead<'_>, sl: &StopLine) -> Option<f64> {
    let ego = &ahead.ego;
    sl.crossing_along(
        ahead.pts,
        ahead.here,
        (ego.x, ego.y, ego.yaw),
        ahead.half_len,
        50.0,
    )
    .map(|c| c.at_point)
}

impl Expert {
    /// The nearest of everything ahead it slows or stops for: vehicles, pedestrians, the next
    /// junction's line, light and stop-sign lines.
    fn nearest_obstacle(&mut self, world: &World, ahead: &Ahead<'_>) -> Lead {
        let mut lead = Lead::NONE;
        vehicles_ahead(world, ahead, &mut lead);
        pedestrians_ahead(world, ahead, &mut lead);
        junction_ahead(world, ahead, &mut lead);
        self.stop_lines_ahead(world, ahead, &mut lead);
        lead
    }

    /// The speed limit: [`EXPERT_SPEED`], capped by the route's curvature ahead and reached
    /// with at most [`BRAKE_PLAN`] of braking.
    fn speed_limit(&self, pts: &[RoutePoint], index: usize, here: f64, v: f64) -> f64 {
        let mut v_allowed = EXPERT_SPEED;
        let horizon = v * v / (2.0 * BRAKE_PLAN) + 10.0;
        for (pt, &cap) in pts.iter().zip(&self.speed_cap).skip(index) {
            let d = pt.dist - here;
            if d > horizon {
                break;
            }
            v_allowed = v_allowed.min((cap * cap + 2.0 * BRAKE_PLAN * d.max(0.0)).sqrt());
        }
        v_allowed
    }

    /// Any red or yellow light's stop line, or stop sign's line, that the route crosses ahead
    /// (also those of overlapping lanes that are not the route's own: the infraction checks
    /// count them too). A stop sign is passed after standing still within 4 m of its line.
    fn stop_lines_ahead(&mut self, world: &World, ahead: &Ahead<'_>, lead: &mut Lead) {
        let v = ahead.ego.v;
        for (index, (light, state)) in world.lights().enumerate() {
            if !state.is_stop() {
                continue;
            }
            for sl in &light.stop_lines {
                if let Some(d) = crossing(ahead, sl) {
                    let stop = state == LightState::Red || d > v * v / (2.0 * 3.5);
                    if stop {
                        lead.offer(d, 0.0, EgoHold::Light(index));
                    }
                }
            }
        }
        for (k, sign) in world.roads().stop_signs.iter().enumerate() {
            let k = k as u32;
            for sl in &sign.stop_lines {
                if let Some(d) = crossing(ahead, sl) {
                    if v < 0.1 && d < 4.0 {
                        self.sign_done = Some(k);
                    }
                    if self.sign_done != Some(k) {
                        lead.offer(d, 0.0, EgoHold::StopSign(k));
                    }
                }
            }
        }
    }
}

/// The acceleration `a` at speed `v` as pedals, through the vehicle's force map; full brake
/// when standing with nothing to do or at the route's end (`remaining` m to go).
fn pedals(p: &VehicleParams, v: f64, a: f64, steer: f64, remaining: f64) -> Control {
    let resist =
        p.rolling_resistance * p.mass * GRAVITY + 0.5 * p.air_density * p.drag_area * v * v;
    let force = p.mass * a + if v > 0.05 { resist } else { 0.0 };
    if (v < 0.05 && a < 0.05) || remaining < 0.5 {
        return Control {
            throttle: 0.0,
            brake: 1.0,
            steer,
            reverse: false,
        };
    }
    if force >= 0.0 {
        let drive_max = p.max_drive_force.min(p.max_power / v.max(1.0));
        Control {
            throttle: (force / drive_max).clamp(0.0, 1.0),
            brake: 0.0,
            steer,
            reverse: false,
        }
    } else {
        Control {
            throttle: 0.0,
            brake: (-force / p.max_brake_force).clamp(0.0, 1.0),
            steer,
            reverse: false,
        }
    }
}
