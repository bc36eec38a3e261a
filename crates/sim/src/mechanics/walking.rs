//! Pedestrians: they walk sidewalk lanes both ways, continue onto connected sidewalks and cross
//! the road at sidewalk ends (or mid-block, for jaywalkers) when there is a gap in the traffic,
//! never walking into a vehicle nor through a parked car (see the [`crate::world`] docs).

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use tarmac_geom::wrap_angle;

use super::driving::Npc;
use super::ego::ego_obb;
use super::{EventHandler, PED_RADIUS, StepCtx};
use crate::collision::{Disc, Obb};
use crate::dynamics::Vehicle;
use crate::roads::{Roads, height_on, pose_on, same_level};

/// How far (m) a planned crossing keeps a pedestrian's disc from every parked car.
const PARKED_CLEARANCE: f64 = 0.2;

/// What a pedestrian is doing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum PedMode {
    /// Walking along a sidewalk.
    Walk,
    /// Waiting at the kerb for a gap to cross.
    Wait,
    /// Crossing the road.
    Cross,
}

/// One pedestrian.
#[derive(Debug, Clone)]
pub(crate) struct Ped {
    pub id: u32,
    pub walk: u32,
    pub s: f64,
    pub dir: f64,
    pub offset: f64,
    pub speed: f64,
    pub x: f64,
    pub y: f64,
    pub yaw: f64,
    /// Height of the sidewalk it walks (or last walked) on (m), which tells its level.
    pub z: f64,
    pub cursor: u32,
    pub mode: PedMode,
    pub jaywalker: bool,
    pub from: [f64; 2],
    pub to: [f64; 2],
    pub target_walk: u32,
    pub target_s: f64,
    pub since: f64,
    pub on_road: bool,
    pub blocked_since: f64,
}

/// The vehicles pedestrians keep clear of, where they are after this step's moves.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Traffic<'a> {
    /// The NPCs (inactive ones are ignored).
    pub npcs: &'a [Npc],
    /// The ego's vehicle, if any.
    pub ego: Option<&'a Vehicle>,
    /// The ego's height (m).
    pub ego_z: f64,
    /// The parked cars, which no crossing is planned through.
    pub parked: &'a [Obb],
}

/// Every pedestrian.
#[derive(Debug, Clone, Default)]
pub(crate) struct Walking {
    /// The pedestrians, by index.
    pub peds: Vec<Ped>,
}

impl Walking {
    /// Adds `count` pedestrians with ids from `first_id` at random places on the sidewalks
    /// (jaywalkers with probability `jaywalk_probability`).
    pub(crate) fn spawn(
        &mut self,
        roads: &Roads,
        jaywalk_probability: f64,
        first_id: u32,
        count: usize,
        rng: &mut ChaCha8Rng,
    ) {
        for j in 0..count {
            let ped = spawn_ped(roads, jaywalk_probability, first_id + j as u32, rng);
            self.peds.push(ped);
        }
    }

    /// Where the pedestrians on the road (crossing or on a sidewalk across the carriageway) are
    /// and where they walk to, and their height: `[x, y, to_x, to_y, z]`.
    pub(crate) fn on_road(&self) -> impl Iterator<Item = [f64; 5]> + '_ {
        self.peds
            .iter()
            .filter(|p| p.mode == PedMode::Cross || p.on_road)
            .map(|p| [p.x, p.y, p.to[0], p.to[1], p.z])
    }

    /// Moves every pedestrian by one step among `traffic`.
    pub(crate) fn step(
        &mut self,
        ctx: &StepCtx<'_>,
        traffic: Traffic<'_>,
        rng: &mut ChaCha8Rng,
        events: &mut impl EventHandler,
    ) {
        for p in &mut self.peds {
            match p.mode {
                PedMode::Walk => walk(ctx, traffic, rng, events, p),
                PedMode::Wait => {
                    if ctx.t - p.since > 40.0 {
                        p.mode = PedMode::Walk;
                        p.dir = -p.dir;
                    } else if traffic.gap_clear(p) {
                        p.mode = PedMode::Cross;
                        events.on_crossing();
                        p.yaw = (p.to[1] - p.from[1]).atan2(p.to[0] - p.from[0]);
                    }
                }
                PedMode::Cross => cross(ctx, traffic, rng, p),
            }
        }
    }
}

/// A pedestrian walking along its sidewalk: it waits for a gap before a stretch across the
/// carriageway, keeps clear of vehicles on it, and at the sidewalk's end crosses the road (with
/// probability ½), continues onto a connected sidewalk or turns back. Jaywalkers also start
/// crossings mid-block.
fn walk(
    ctx: &StepCtx<'_>,
    traffic: Traffic<'_>,
    rng: &mut ChaCha8Rng,
    events: &mut impl EventHandler,
    p: &mut Ped,
) {
    let dt = crate::DT;
    let roads = ctx.roads;
    let sw = &roads.sidewalks[p.walk as usize];
    let len = sw.length;
    let next_s = (p.s + p.dir * p.speed * dt).clamp(0.0, len);
    let mut c = p.cursor;
    pose_on(&sw.points, next_s, &mut c);
    let cur_on = sw.on_road[p.cursor as usize];
    let next_on = sw.on_road[c as usize];
    if next_on && !cur_on {
        // About to step onto the carriageway: wait for a gap.
        let mut k = c as usize;
        while k + 1 < sw.points.len() && k > 0 && sw.on_road[k] {
            k = if p.dir > 0.0 { k + 1 } else { k - 1 };
        }
        p.from = [p.x, p.y];
        p.to = [sw.points[k].x, sw.points[k].y];
        if !traffic.gap_clear(p) {
            if p.blocked_since < 0.0 {
                p.blocked_since = ctx.t;
            } else if ctx.t - p.blocked_since > 40.0 {
                p.dir = -p.dir;
                p.blocked_since = -1.0;
            }
            return;
        }
        events.on_crossing();
    }
    // Stepping on to the road keeps clear of vehicles; once on it, a pedestrian
    // only avoids walking into one (vehicles wait for it at a distance).
    let margin = if cur_on { 0.05 } else { 0.7 };
    if next_on
        && traffic.vehicle_in_way(roads, p, next_s, margin)
        && !traffic.vehicle_near([p.x, p.y], p.z, PED_RADIUS + margin)
    {
        // On the road, held up for 5 s by a vehicle (which waits for it in turn): turn back,
        // as a crossing pedestrian does. Both stood still for good before (issue 19).
        if cur_on {
            if p.blocked_since < 0.0 {
                p.blocked_since = ctx.t;
            } else if ctx.t - p.blocked_since > 5.0 {
                p.dir = -p.dir;
                std::mem::swap(&mut p.from, &mut p.to);
                p.blocked_since = -1.0;
            }
        }
        return;
    }
    p.blocked_since = -1.0;
    p.on_road = next_on;
    p.s += p.dir * p.speed * dt;
    if p.s > len || p.s < 0.0 {
        let at_end = p.s > len;
        p.s = p.s.clamp(0.0, len);
        p.on_road = false;
        place_ped_on_walk(roads, p);
        let cross = rng.random::<bool>() && plan_crossing(roads, traffic.parked, ctx.t, p);
        if !cross {
            let next = if at_end { &sw.next } else { &sw.prev };
            if next.is_empty() {
                p.dir = -p.dir;
            } else {
                let k = rng.random_range(0..next.len());
                let nw = next[k];
                p.walk = nw;
                p.cursor = 0;
                let nl = roads.sidewalks[nw as usize].length;
                p.s = if at_end { 0.0 } else { nl };
            }
        }
    } else if p.jaywalker && !p.on_road && rng.random::<f64>() < dt / 30.0 {
        place_ped_on_walk(roads, p);
        plan_crossing(roads, traffic.parked, ctx.t, p);
    }
    if p.mode == PedMode::Walk {
        place_ped_on_walk(roads, p);
    }
}

/// A pedestrian crossing the road towards `p.to`: it never walks into a vehicle (one already
/// touching is walked away from) and, held up for 5 s by a vehicle that waits for it, turns
/// back. On arrival it walks on along the target sidewalk in a random direction.
fn cross(ctx: &StepCtx<'_>, traffic: Traffic<'_>, rng: &mut ChaCha8Rng, p: &mut Ped) {
    let (dx, dy) = (p.to[0] - p.x, p.to[1] - p.y);
    let d = dx.hypot(dy);
    let step = p.speed * crate::DT;
    let ahead = [p.x + dx / d * step, p.y + dy / d * step];
    let started = (p.x - p.from[0]).hypot(p.y - p.from[1]) > 0.5;
    let margin = if started { 0.05 } else { 0.7 };
    if traffic.vehicle_near(ahead, p.z, PED_RADIUS + margin)
        && !traffic.vehicle_near([p.x, p.y], p.z, PED_RADIUS + margin)
    {
        if p.blocked_since < 0.0 {
            p.blocked_since = ctx.t;
        } else if ctx.t - p.blocked_since > 5.0 {
            std::mem::swap(&mut p.from, &mut p.to);
            p.target_walk = p.walk;
            p.target_s = p.s;
            p.blocked_since = -1.0;
        }
        return;
    }
    p.blocked_since = -1.0;
    if d <= step {
        p.mode = PedMode::Walk;
        p.walk = p.target_walk;
        p.s = p.target_s;
        p.cursor = 0;
        p.dir = if rng.random::<bool>() { 1.0 } else { -1.0 };
        place_ped_on_walk(ctx.roads, p);
    } else {
        p.x += dx / d * step;
        p.y += dy / d * step;
    }
}

/// A pedestrian with id `id` at a random place on the sidewalks (uniform by length).
fn spawn_ped(roads: &Roads, jaywalk_probability: f64, id: u32, rng: &mut ChaCha8Rng) -> Ped {
    let total: f64 = roads.sidewalks.iter().map(|s| s.length).sum();
    let mut r = rng.random::<f64>() * total;
    let mut walk = 0;
    for (k, s) in roads.sidewalks.iter().enumerate() {
        walk = k;
        if r < s.length {
            break;
        }
        r -= s.length;
    }
    let sw = &roads.sidewalks[walk];
    let s = r.clamp(0.0, sw.length);
    let mut ped = Ped {
        id,
        walk: walk as u32,
        s,
        dir: if rng.random::<bool>() { 1.0 } else { -1.0 },
        offset: (rng.random::<f64>() - 0.5) * 0.5,
        speed: 1.0 + 0.6 * rng.random::<f64>(),
        x: 0.0,
        y: 0.0,
        yaw: 0.0,
        z: 0.0,
        cursor: 0,
        mode: PedMode::Walk,
        jaywalker: rng.random::<f64>() < jaywalk_probability,
        from: [0.0; 2],
        to: [0.0; 2],
        target_walk: 0,
        target_s: 0.0,
        since: 0.0,
        on_road: false,
        blocked_since: -1.0,
    };
    place_ped_on_walk(roads, &mut ped);
    ped
}

/// Puts `p` at its distance along its sidewalk, at its offset inside it, facing its direction.
fn place_ped_on_walk(roads: &Roads, p: &mut Ped) {
    let sw = &roads.sidewalks[p.walk as usize];
    let (x, y, yaw) = pose_on(&sw.points, p.s, &mut p.cursor);
    p.z = height_on(&sw.points, p.s, p.cursor);
    let (sn, cs) = yaw.sin_cos();
    let w = sw.points[p.cursor as usize].width;
    let off = p.offset * w;
    p.x = x - sn * off;
    p.y = y + cs * off;
    p.yaw = if p.dir > 0.0 {
        yaw
    } else {
        wrap_angle(yaw + std::f64::consts::PI)
    };
}

/// Starts waiting (at time `t`) to cross from the current place to the opposite sidewalk, unless
/// the way there passes a parked car closer than [`PARKED_CLEARANCE`] (a pedestrian crosses
/// elsewhere rather than through it).
fn plan_crossing(roads: &Roads, parked: &[Obb], t: f64, p: &mut Ped) -> bool {
    let Some(opp) = roads.sidewalks[p.walk as usize].opposite else {
        return false;
    };
    let target = &roads.sidewalks[opp as usize];
    let (mut best, mut ts) = (f64::INFINITY, 0.0);
    for q in &target.points {
        let d = (q.x - p.x).hypot(q.y - p.y);
        if d < best {
            best = d;
            ts = q.dist;
        }
    }
    if !(3.0..30.0).contains(&best) {
        return false;
    }
    let mut c = 0;
    let (tx, ty, _) = pose_on(&target.points, ts, &mut c);
    // Cross the road, do not walk along it: within 30° of perpendicular to the sidewalk.
    let (dx, dy) = ((tx - p.x) / best, (ty - p.y) / best);
    let (sy, cy) = p.yaw.sin_cos();
    if (dx * cy + dy * sy).abs() > 0.5 {
        return false;
    }
    let (from, to) = ([p.x, p.y], [tx, ty]);
    if parked
        .iter()
        .any(|car| car.swept_disc_touches(from, to, PED_RADIUS + PARKED_CLEARANCE))
    {
        return false;
    }
    p.mode = PedMode::Wait;
    p.from = [p.x, p.y];
    p.to = [tx, ty];
    p.target_walk = opp;
    p.target_s = ts;
    p.since = t;
    true
}

impl Traffic<'_> {
    /// Whether `p` may cross from `p.from` to `p.to`: no moving vehicle on its level within 20 m
    /// (12 m for jaywalkers) of the crossing and none standing on it.
    fn gap_clear(&self, p: &Ped) -> bool {
        let radius = if p.jaywalker { 12.0 } else { 20.0 };
        let mid = [0.5 * (p.from[0] + p.to[0]), 0.5 * (p.from[1] + p.to[1])];
        let half = 0.5 * (p.to[0] - p.from[0]).hypot(p.to[1] - p.from[1]);
        let r = radius + half;
        let near = |x: f64, y: f64, v: f64| {
            (x - mid[0]).hypot(y - mid[1]) < r && v > 0.3
                || (x - mid[0]).hypot(y - mid[1]) < half + 5.0
        };
        let ego_near = self.ego.is_some_and(|e| {
            let s = &e.state;
            same_level(self.ego_z, p.z) && near(s.x, s.y, s.speed())
        });
        !ego_near
            && !self
                .npcs
                .iter()
                .any(|n| n.active && same_level(n.z, p.z) && near(n.x, n.y, n.v))
    }

    /// Whether a vehicle box (NPC or ego) at the level of height `z` comes within `radius` of
    /// `point`.
    fn vehicle_near(&self, point: [f64; 2], z: f64, radius: f64) -> bool {
        let disc = Disc {
            x: point[0],
            y: point[1],
            radius,
        };
        let ego = self
            .ego
            .is_some_and(|e| same_level(self.ego_z, z) && ego_obb(e).overlaps_disc(&disc));
        ego || self.npcs.iter().any(|n| {
            n.active
                && same_level(n.z, z)
                && (n.x - point[0]).abs() < 6.0
                && (n.y - point[1]).abs() < 6.0
                && Obb::new(n.x, n.y, n.yaw, n.length, n.width).overlaps_disc(&disc)
        })
    }

    /// Whether walking on to `next_s` of its sidewalk would bring `p` within `margin` of a
    /// vehicle.
    fn vehicle_in_way(&self, roads: &Roads, p: &Ped, next_s: f64, margin: f64) -> bool {
        let sw = &roads.sidewalks[p.walk as usize];
        let mut c = p.cursor;
        let (x, y, _) = pose_on(&sw.points, next_s, &mut c);
        self.vehicle_near([x, y], p.z, PED_RADIUS + margin)
    }
}
