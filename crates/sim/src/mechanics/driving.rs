//! The NPC autopilot: path-constrained kinematics along planned lanes, IDM speed control behind
//! the nearest obstacle (vehicle, pedestrian on the road, stop line), lane changes and respawns
//! (see the [`crate::world`] docs).

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use tarmac_geom::segment_distance_2;

use super::intersections::{Intersections, next_entry};
use super::occupancy::Occupancy;
use super::{EventHandler, LaneRun, MAX_RUN, NONE, PED_RADIUS, StepCtx};
use crate::lights::LightState;
use crate::roads::{LaneIx, Roads, height_on, pose_on, same_level};
use crate::scenario::Scenario;

/// Lanes an NPC plans ahead (its current lane included).
const PATH_LEN: usize = 24;
// IDM parameters (NPCs).
const IDM_ACCEL: f64 = 1.5;
const IDM_DECEL: f64 = 2.5;
const IDM_GAP: f64 = 2.0;
const MAX_DECEL: f64 = 9.0;
/// How far along a pedestrian's remaining way across the road NPCs look (m).
const PED_WAY_MAX: f64 = 30.0;
/// The deceleration (m/s²) up to which an NPC stops for a yellow light.
pub(crate) const YELLOW_STOP_DECEL: f64 = 3.5;

/// One NPC vehicle.
#[derive(Debug, Clone)]
pub(crate) struct Npc {
    pub id: u32,
    pub active: bool,
    pub path: [LaneIx; PATH_LEN],
    pub n_path: usize,
    pub s: f64,
    pub v: f64,
    pub cursor: u32,
    pub x: f64,
    pub y: f64,
    pub yaw: f64,
    /// Height of its lane here (m), which tells its level.
    pub z: f64,
    pub length: f64,
    pub width: f64,
    pub v0: f64,
    pub headway: f64,
    pub lat: f64,
    pub change_from: LaneIx,
    pub change_offset: f64,
    pub held: LaneRun,
    pub n_held: usize,
    /// How many of the first `held` lanes the vehicle has driven through (popped off its path).
    pub n_passed: usize,
    pub exits: [LaneIx; 2],
    pub n_exits: usize,
    pub request_since: f64,
    pub still_since: f64,
    /// Has stopped at the stop sign of the next junction entry.
    pub sign_ok: bool,
}

/// What an NPC adjusted its speed to in the last step: the nearest obstacle on its path (read by
/// [`crate::world::Why`]; the driving itself needs only the gap and speed).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum HoldCause {
    /// Nothing within its look-ahead: it drives at its desired speed.
    Free,
    /// The vehicle ahead on its path (an NPC index, or [`super::EGO_SLOT`]).
    Vehicle(u32),
    /// The stop line before junction lane `lane`, for `why`.
    StopLine(LaneIx, StopWhy),
    /// A pedestrian on the road ahead.
    Pedestrian,
    /// The end of lane drop `lane` ([`crate::roads::Lane::drop_end`]): it waits there for a
    /// gap in the lane that goes on.
    LaneEnds(LaneIx),
}

/// Why a vehicle stops at a junction's stop line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum StopWhy {
    /// The junction manager has not granted the lane.
    NotGranted,
    /// A stop sign it has not stopped at yet.
    StopSign,
    /// The light is red, or yellow and it can still stop.
    Light,
}

/// The NPC vehicles, their accelerations for the current step and where they may spawn.
#[derive(Debug, Clone)]
pub(crate) struct Driving {
    /// Every NPC, active or waiting for a free place.
    pub npcs: Vec<Npc>,
    accel: Vec<f64>,
    /// Per NPC: the gap to what its acceleration of the last step answered, and what that was.
    pub holds: Vec<(f64, HoldCause)>,
    /// Lanes outside junctions longer than 12 m with the cumulative spawnable length.
    spawn_cum: Vec<(LaneIx, f64)>,
    /// The pedestrians on the road this step: where each is, the kerb it walks to, its height.
    road_peds: Vec<[f64; 5]>,
}

fn idm(v: f64, v0: f64, headway: f64, gap: f64, v_lead: f64) -> f64 {
    let v0 = v0.max(0.1);
    let free = 1.0 - (v / v0).powi(4);
    if !gap.is_finite() {
        return IDM_ACCEL * free;
    }
    let s_star = IDM_GAP
        + (v * headway + v * (v - v_lead) / (2.0 * (IDM_ACCEL * IDM_DECEL).sqrt())).max(0.0);
    let gap = gap.max(0.05);
    IDM_ACCEL * (free - (s_star / gap).powi(2))
}

impl Driving {
    /// No NPCs yet on `roads`.
    pub(crate) fn new(roads: &Roads) -> Driving {
        let mut spawn_cum = Vec::new();
        let mut total = 0.0;
        for (i, lane) in roads.lanes.iter().enumerate() {
            if lane.junction.is_none() && lane.length > 12.0 {
                total += lane.length - 8.0;
                spawn_cum.push((i as LaneIx, total));
            }
        }
        Driving {
            npcs: Vec::new(),
            accel: Vec::new(),
            holds: Vec::new(),
            spawn_cum,
            road_peds: Vec::new(),
        }
    }

    /// Adds `count` NPCs with ids from 1, each with random dimensions and manners, at random free
    /// places at least 20 m from the ego at `ego_pos`.
    pub(crate) fn spawn(
        &mut self,
        roads: &Roads,
        scenario: &Scenario,
        count: usize,
        ego_pos: Option<(f64, f64)>,
        rng: &mut ChaCha8Rng,
    ) {
        for i in 0..count {
            let mut npc = Npc {
                id: 1 + i as u32,
                active: false,
                path: [0; PATH_LEN],
                n_path: 0,
                s: 0.0,
                v: 0.0,
                cursor: 0,
                x: 0.0,
                y: 0.0,
                yaw: 0.0,
                z: 0.0,
                length: 4.2 + 0.8 * rng.random::<f64>(),
                width: 1.8 + 0.3 * rng.random::<f64>(),
                v0: scenario.npc_speed * (0.85 + 0.25 * rng.random::<f64>()),
                headway: 1.0 + 0.5 * rng.random::<f64>(),
                lat: 0.0,
                change_from: NONE,
                change_offset: 0.0,
                held: [NONE; MAX_RUN],
                n_held: 0,
                n_passed: 0,
                exits: [NONE; 2],
                n_exits: 0,
                request_since: -1.0,
                still_since: 0.0,
                sign_ok: false,
            };
            self.place(roads, rng, ego_pos, 0.0, &mut npc, 20.0);
            self.npcs.push(npc);
        }
        self.accel = vec![0.0; self.npcs.len()];
        self.holds = vec![(f64::INFINITY, HoldCause::Free); self.npcs.len()];
    }

    /// Computes every NPC's acceleration from the state at the start of the step (so that the
    /// update does not depend on the order NPCs move in); `peds_on_road` are the positions of
    /// the pedestrians on the road.
    pub(crate) fn accelerate(
        &mut self,
        ctx: &StepCtx<'_>,
        occ: &Occupancy,
        peds_on_road: impl Iterator<Item = [f64; 5]>,
    ) {
        self.road_peds.clear();
        self.road_peds.extend(peds_on_road);
        for i in 0..self.npcs.len() {
            if !self.npcs[i].active {
                self.accel[i] = 0.0;
                self.holds[i] = (f64::INFINITY, HoldCause::Free);
                continue;
            }
            let (gap, v_lead, cause) = self.npc_obstacle(ctx, occ, i);
            self.holds[i] = (gap, cause);
            let n = &self.npcs[i];
            let v0 = npc_desired_speed(ctx.roads, n);
            self.accel[i] = idm(n.v, v0, n.headway, gap, v_lead).clamp(-MAX_DECEL, IDM_ACCEL);
        }
    }

    /// The nearest obstacle on NPC `i`'s path: `(gap, speed of the obstacle, what it is)`.
    fn npc_obstacle(&self, ctx: &StepCtx<'_>, occ: &Occupancy, i: usize) -> (f64, f64, HoldCause) {
        let roads = ctx.roads;
        let n = &self.npcs[i];
        let look = (10.0 + 4.0 * n.v).min(60.0);
        let half = 0.5 * n.length;
        let mut best = (f64::INFINITY, 0.0, HoldCause::Free);
        let mut base = -n.s;
        let mut stopped = false;
        let check_lane = |lane: LaneIx, base: f64, after: f64, best: &mut (f64, f64, HoldCause)| {
            let occ = occ.occupants(lane);
            let start = occ.partition_point(|o| o.s <= after);
            for o in &occ[start..] {
                if o.who == i as u32 {
                    continue;
                }
                let gap = base + o.s - half - o.half;
                if gap < best.0 {
                    *best = (gap, o.v, HoldCause::Vehicle(o.who));
                }
                break;
            }
        };
        for k in 0..n.n_path {
            let lane = n.path[k];
            // Stop lines: before a junction lane not reserved, or a reserved entry whose
            // light says stop while stopping is still comfortable.
            if k >= 1 && !stopped {
                let l = &roads.lanes[lane as usize];
                if l.junction.is_some() {
                    let d = base - half;
                    let is_entry = roads.lanes[n.path[k - 1] as usize].junction.is_none();
                    let held = n.held[..n.n_held].contains(&lane);
                    let light = l.light.map(|x| ctx.lights[x as usize]);
                    let can_stop = d > n.v * n.v / (2.0 * YELLOW_STOP_DECEL);
                    let sign = is_entry && l.stop_sign.is_some() && !n.sign_ok;
                    let red = is_entry && light.is_some_and(LightState::is_stop) && can_stop;
                    let stop = !held || sign || red;
                    if stop && d > -1.0 {
                        stopped = true;
                        if d < best.0 {
                            let why = if red {
                                StopWhy::Light
                            } else if sign {
                                StopWhy::StopSign
                            } else {
                                StopWhy::NotGranted
                            };
                            best = (d.max(0.0), 0.0, HoldCause::StopLine(lane, why));
                        }
                    }
                }
            }
            let after = if k == 0 { n.s } else { f64::NEG_INFINITY };
            check_lane(lane, base, after, &mut best);
            let len = roads.lanes[lane as usize].length;
            if let Some(end) = roads.lanes[lane as usize].drop_end {
                let gap = base + end - half - 1.0;
                if gap < best.0 && gap > -half {
                    best = (gap.max(0.0), 0.0, HoldCause::LaneEnds(lane));
                }
            }
            // A vehicle that has just turned off into another successor of this lane, its rear
            // still over this lane's end: it is on that lane only, and the path does not go
            // there (issue 19: a queue at a Town04 fork ran into the rear of the car ahead).
            let next = if k + 1 < n.n_path {
                n.path[k + 1]
            } else {
                NONE
            };
            for &other in &roads.lanes[lane as usize].successors {
                if other == next {
                    continue;
                }
                if let Some(o) = occ.occupants(other).first()
                    && o.who != i as u32
                    && o.s - o.half < 0.0
                {
                    let gap = base + len + o.s - half - o.half;
                    if gap < best.0 {
                        best = (gap, o.v, HoldCause::Vehicle(o.who));
                    }
                }
            }
            // At a merge of junction lanes, the nearest vehicle ahead on the other lanes into
            // it: the junction manager lets a vehicle into a merging lane behind one already on
            // the other (see `intersections::ahead_at_merge`).
            if let Some((o, d)) = occ.merge_leader(roads, lane, base + len, i as u32) {
                let gap = base + len - d - half - o.half;
                if gap < best.0 {
                    best = (gap, o.v, HoldCause::Vehicle(o.who));
                }
            }
            if best.0.is_finite() {
                break;
            }
            base += len;
            if base > look {
                break;
            }
        }
        if n.change_from != NONE {
            let mut other = (f64::INFINITY, 0.0, HoldCause::Free);
            check_lane(
                n.change_from,
                -(n.s + n.change_offset),
                n.s + n.change_offset,
                &mut other,
            );
            if other.0 < best.0 {
                best = other;
            }
        }
        // Pedestrians on the road, and the way they still have to walk across it: an NPC stops
        // short of that way, so it never stands where the pedestrian must pass (the two waited
        // for each other for good before, issue 19).
        for &[px, py, tx, ty, pz] in &self.road_peds {
            if !same_level(pz, n.z) {
                continue;
            }
            // At most the next PED_WAY_MAX m of the way.
            let way = (tx - px).hypot(ty - py);
            let f = if way > PED_WAY_MAX {
                PED_WAY_MAX / way
            } else {
                1.0
            };
            let to = [px + f * (tx - px), py + f * (ty - py)];
            let reach = look + half;
            if segment_distance_2([px, py], to, [n.x, n.y]) > reach * reach {
                continue;
            }
            let radius = 0.5 * n.width + PED_RADIUS + 0.6;
            if let Some(d) = path_hit(roads, n, [px, py], to, radius, look) {
                let gap = d - half - PED_RADIUS;
                if gap < best.0 {
                    best = (gap.max(0.0), 0.0, HoldCause::Pedestrian);
                }
            }
        }
        best
    }

    /// Moves every NPC by its acceleration along its path: lanes passed are popped (junction
    /// reservations given back once clear of them), dead ends respawn, inactive NPCs retry a
    /// place every second, and some start a lane change. `ego_pos` keeps respawns 50 m away.
    pub(crate) fn advance(
        &mut self,
        ctx: &StepCtx<'_>,
        occ: &Occupancy,
        junctions: &mut Intersections,
        ego_pos: Option<(f64, f64)>,
        rng: &mut ChaCha8Rng,
        events: &mut impl EventHandler,
    ) {
        let dt = crate::DT;
        let roads = ctx.roads;
        for i in 0..self.npcs.len() {
            if !self.npcs[i].active {
                if ctx.steps.is_multiple_of(20) {
                    let mut n = self.npcs[i].clone();
                    self.place(roads, rng, ego_pos, ctx.t, &mut n, 50.0);
                    self.npcs[i] = n;
                }
                continue;
            }
            let a = self.accel[i];
            let n = &mut self.npcs[i];
            let v_new = (n.v + a * dt).max(0.0);
            n.s += 0.5 * (n.v + v_new) * dt;
            n.v = v_new;
            if n.v > 0.1 {
                n.still_since = ctx.t;
            } else {
                events.on_npc_still(ctx.t - n.still_since);
            }
            // Lateral offset of a lane change.
            if n.change_from != NONE {
                n.lat *= (-dt / 0.9f64).exp();
                if n.lat.abs() < 0.3
                    || n.s + n.change_offset > roads.lanes[n.change_from as usize].length
                {
                    n.change_from = NONE;
                }
            } else {
                n.lat *= (-dt / 0.9f64).exp();
            }
            if follow_path(roads, junctions, rng, n) {
                n.active = false;
                events.on_respawn();
                let mut m = self.npcs[i].clone();
                self.place(roads, rng, ego_pos, ctx.t, &mut m, 50.0);
                self.npcs[i] = m;
                continue;
            }
            let (x, y, yaw) = pose_on(&roads.lanes[n.path[0] as usize].points, n.s, &mut n.cursor);
            let (sn, cs) = yaw.sin_cos();
            n.x = x - sn * n.lat;
            n.y = y + cs * n.lat;
            n.yaw = yaw;
            n.z = height_on(&roads.lanes[n.path[0] as usize].points, n.s, n.cursor);
            // Standing at a stop sign's line: may go on (after the junction grants it).
            if n.v < 0.1
                && let Some((k, d)) = next_entry(roads, &n.path[..n.n_path], n.s)
                && roads.lanes[n.path[k] as usize].stop_sign.is_some()
                && d - 0.5 * n.length < 4.0
            {
                n.sign_ok = true;
            }
            self.maybe_change_lane(roads, occ, rng, i, events);
        }
    }

    fn maybe_change_lane(
        &mut self,
        roads: &Roads,
        occ: &Occupancy,
        rng: &mut ChaCha8Rng,
        i: usize,
        events: &mut impl EventHandler,
    ) {
        let n = &self.npcs[i];
        let lane = &roads.lanes[n.path[0] as usize];
        if n.change_from != NONE
            || n.n_held > 0
            || lane.junction.is_some()
            || (n.v < 2.0 && lane.drop_end.is_none())
            || (lane.change_targets[0].is_none() && lane.change_targets[1].is_none())
        {
            return;
        }
        // A lane drop (Town06's road 48) must be left before it narrows into its neighbour, at
        // any speed (a vehicle waits at its end for a gap); otherwise changes are random.
        let dropped = lane.drop_end.is_some();
        if !dropped && rng.random::<f64>() > crate::DT / 60.0 {
            return;
        }
        let side = usize::from(rng.random::<bool>());
        let target = if dropped {
            let leads_on =
                |t: Option<LaneIx>| t.filter(|&t| !roads.lanes[t as usize].successors.is_empty());
            leads_on(lane.change_targets[side]).or(leads_on(lane.change_targets[1 - side]))
        } else {
            lane.change_targets[side].or(lane.change_targets[1 - side])
        };
        let Some(target) = target else {
            return;
        };
        let t = &roads.lanes[target as usize];
        // Projection on the target lane.
        let (mut best, mut s_t) = (f64::INFINITY, 0.0);
        for p in &t.points {
            let d = (p.x - n.x).hypot(p.y - n.y);
            if d < best {
                best = d;
                s_t = p.dist;
            }
        }
        let (room_left, target_left) = if dropped { (0.0, 5.0) } else { (20.0, 25.0) };
        if best > 6.0 || t.length - s_t < target_left || n.s < 5.0 || lane.length - n.s < room_left
        {
            return;
        }
        let free = occ
            .occupants(target)
            .iter()
            .all(|o| o.s + o.half < s_t - 12.0 || o.s - o.half > s_t + 10.0 + n.v);
        if !free {
            return;
        }
        let mut cursor = 0;
        let (cx, cy, cyaw) = pose_on(&t.points, s_t, &mut cursor);
        let lat = -cyaw.sin() * (n.x - cx) + cyaw.cos() * (n.y - cy);
        let n = &mut self.npcs[i];
        n.change_from = n.path[0];
        n.change_offset = n.s - s_t;
        n.path[0] = target;
        n.n_path = 1;
        n.s = s_t;
        n.cursor = cursor;
        n.lat = lat;
        extend_path(roads, rng, n);
        events.on_lane_change();
    }

    /// Puts `npc` at a random free place (≥ `ego_clearance` m from the ego at `ego_pos`) at time
    /// `t`; leaves it inactive if none is found.
    fn place(
        &self,
        roads: &Roads,
        rng: &mut ChaCha8Rng,
        ego_pos: Option<(f64, f64)>,
        t: f64,
        npc: &mut Npc,
        ego_clearance: f64,
    ) {
        let Some(&(_, total)) = self.spawn_cum.last() else {
            npc.active = false;
            return;
        };
        for _ in 0..30 {
            let r = rng.random::<f64>() * total;
            let k = self
                .spawn_cum
                .partition_point(|&(_, c)| c <= r)
                .min(self.spawn_cum.len() - 1);
            let (lane, cum) = self.spawn_cum[k];
            let l = &roads.lanes[lane as usize];
            let s = 4.0 + (l.length - 8.0) - (cum - r);
            let s = s.clamp(4.0, l.length - 4.0);
            let mut cursor = 0;
            let (x, y, yaw) = pose_on(&l.points, s, &mut cursor);
            if let Some((ex, ey)) = ego_pos
                && (ex - x).hypot(ey - y) < ego_clearance
            {
                continue;
            }
            let clear = self
                .npcs
                .iter()
                .filter(|o| o.active && o.id != npc.id)
                .all(|o| (o.x - x).hypot(o.y - y) > 12.0);
            if !clear {
                continue;
            }
            npc.active = true;
            npc.path = [NONE; PATH_LEN];
            npc.path[0] = lane;
            npc.n_path = 1;
            npc.s = s;
            npc.v = npc.v0.min(l.speed_cap) * 0.5;
            npc.cursor = cursor;
            npc.x = x;
            npc.y = y;
            npc.yaw = yaw;
            npc.z = height_on(&l.points, s, cursor);
            npc.lat = 0.0;
            npc.change_from = NONE;
            npc.held = [NONE; MAX_RUN];
            npc.n_held = 0;
            npc.n_passed = 0;
            npc.exits = [NONE; 2];
            npc.n_exits = 0;
            npc.request_since = -1.0;
            npc.still_since = t;
            npc.sign_ok = false;
            extend_path(roads, rng, npc);
            return;
        }
        npc.active = false;
    }
}

/// Pops the lanes NPC `n` has driven off the end of (extending its path, giving back exit
/// claims on reaching the exit) and releases the junction lanes it is through and clear of (in
/// path order, so that a lane that comes round again on a loop is not mistaken). Returns whether
/// it reached a dead end, having given back everything it held.
fn follow_path(
    roads: &Roads,
    junctions: &mut Intersections,
    rng: &mut ChaCha8Rng,
    n: &mut Npc,
) -> bool {
    let mut dead_end = false;
    while n.s > roads.lanes[n.path[0] as usize].length {
        n.s -= roads.lanes[n.path[0] as usize].length;
        if n.n_path <= 1 {
            dead_end = true;
            break;
        }
        if n.n_passed < n.n_held && n.held[n.n_passed] == n.path[0] {
            n.n_passed += 1;
        }
        n.path.copy_within(1.., 0);
        n.n_path -= 1;
        // On the exit lane of a reserved run (even if it is crossed within this step).
        if n.n_exits > 0 && n.exits[0] == n.path[0] {
            junctions.release_exit(n.exits[0]);
            n.exits.copy_within(1..n.n_exits, 0);
            n.n_exits -= 1;
        }
        n.cursor = 0;
        n.sign_ok = false;
        extend_path(roads, rng, n);
    }
    let clear = n.s > 0.5 * n.length + 0.5;
    let release = if dead_end {
        n.n_held
    } else if clear {
        n.n_passed
    } else {
        0
    };
    for &l in &n.held[..release] {
        junctions.release_lane(l);
    }
    n.held.copy_within(release..n.n_held, 0);
    n.n_held -= release;
    n.n_passed -= release.min(n.n_passed);
    while n.n_exits > 0 && dead_end {
        junctions.release_exit(n.exits[0]);
        n.exits.copy_within(1..n.n_exits, 0);
        n.n_exits -= 1;
    }
    dead_end
}

/// Fills NPC `n`'s path up to [`PATH_LEN`] lanes with random successors.
fn extend_path(roads: &Roads, rng: &mut ChaCha8Rng, n: &mut Npc) {
    while n.n_path < PATH_LEN {
        let last = n.path[n.n_path - 1];
        let succ = &roads.lanes[last as usize].successors;
        if succ.is_empty() {
            break;
        }
        n.path[n.n_path] = succ[rng.random_range(0..succ.len())];
        n.n_path += 1;
    }
}

/// Distance along NPC `n`'s path to the first path point within `radius` of the segment `a b`
/// (a pedestrian and the way it still walks; `a == b` for a point).
fn path_hit(
    roads: &Roads,
    n: &Npc,
    a: [f64; 2],
    b: [f64; 2],
    radius: f64,
    look: f64,
) -> Option<f64> {
    let mut base = -n.s;
    for k in 0..n.n_path {
        let lane = &roads.lanes[n.path[k] as usize];
        for p in lane.points.iter().step_by(2) {
            let along = base + p.dist;
            if along < 0.0 {
                continue;
            }
            if along > look {
                return None;
            }
            if segment_distance_2(a, b, [p.x, p.y]) < radius * radius {
                return Some(along);
            }
        }
        base += lane.length;
    }
    None
}

/// NPC `n`'s desired speed: its own, capped by the curvature of its lane and of the lanes within
/// 40 m ahead (reached by braking at 1.5 m/s²).
fn npc_desired_speed(roads: &Roads, n: &Npc) -> f64 {
    let mut v0 = n.v0.min(roads.lanes[n.path[0] as usize].speed_cap);
    let mut base = roads.lanes[n.path[0] as usize].length - n.s;
    for k in 1..n.n_path {
        if base > 40.0 {
            break;
        }
        let cap = roads.lanes[n.path[k] as usize].speed_cap;
        v0 = v0.min((cap * cap + 2.0 * 1.5 * base.max(0.0)).sqrt());
        base += roads.lanes[n.path[k] as usize].length;
    }
    v0
}
