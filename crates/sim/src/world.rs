//! The simulated world: the ego on its dynamic model, NPC vehicles on a rule-based autopilot,
//! pedestrians, traffic lights, collisions and infractions, stepped at [`crate::DT`].
//!
//! # NPC vehicles
//! NPCs use a **path-constrained kinematic model**: each drives along the centrelines of a
//! planned sequence of lanes (its current lane and the next few, chosen at random among the
//! successors: random turns at junctions), its position the centreline point at its distance
//! `s` plus a lateral offset that is non-zero only during a lane change (it decays exponentially,
//! τ = 0.9 s). Speed follows the Intelligent Driver Model (IDM) towards a per-vehicle desired
//! speed (the scenario's `npc_speed` × 0.85–1.1, capped by the curvature of the lanes ahead at
//! 2 m/s² lateral), with the leader being the nearest vehicle (NPC or ego) on the planned lanes
//! ahead — the ego counts as on every lane its box covers — or a pedestrian on the road in the
//! path, or a stop line.
//! * **Lights**: a red light, or a yellow one that can still be stopped for at 3.5 m/s², makes
//!   the stop line (the start of the junction lane) a standing obstacle.
//! * **Junctions**: before entering, a vehicle requests its junction lanes; a request is granted
//!   when no conflicting lane (see [`crate::roads`]) is held by another vehicle or covered by the
//!   ego, no earlier-made conflicting request is still waiting (first come, first served), and
//!   the exit lane has room for it (no blocking the box). Until granted, the stop line is an
//!   obstacle. Lanes are released once the vehicle has left them. This is what keeps NPCs from
//!   colliding inside junctions.
//! * **Lane changes**: on lanes with a same-direction neighbour whose marking allows it, at a
//!   rate of about one per minute per vehicle, when the target lane has a gap (12 m behind the
//!   vehicle's projection, 10 m + 1 s ahead) and room to finish.
//! * **Despawn/respawn**: an NPC reaching a dead end reappears at a random free place on a lane
//!   outside junctions at least 50 m from the ego, so the density holds.
//!
//! * **Stop signs**: the stop line is an obstacle until the vehicle has stood still within 4 m
//!   of it; then it asks the junction manager like everyone else.
//!
//! # Parked cars
//! Static obstacles on parking lanes and shoulders wide enough that a car there stays off the
//! driving lanes (see [`crate::roads::Roads::parking_spots`]). Hitting one is Leaderboard 1.0's
//! `collisions_layout`; pedestrians are taken to step around them (their contacts are not
//! simulated).
//!
//! # Pedestrians
//! They walk sidewalk lanes (both directions, with an offset inside the sidewalk) at 1.0–1.6
//! m/s and continue onto connected sidewalks. None of the bundled towns' files has crosswalk
//! objects, so pedestrians cross at the ends of sidewalk lanes (lane sections end at junctions):
//! with probability ½ they cross to the sidewalk on the other side of the road, within 30° of
//! perpendicular to it. Sidewalk lanes that run across the carriageway (inside Town03's
//! junctions) count as crossings too. Jaywalkers (the scenario's `jaywalk_probability`) also cross
//! mid-block, about once every 30 s. Everyone waits for a gap: no moving vehicle within 20 m of
//! the crossing (12 m for jaywalkers) and none standing on it; they give up after 40 s. On the
//! road they never walk into a vehicle, and turn back if one that waits for them blocks them for
//! 5 s.
//!
//! # Determinism
//! One `ChaCha8` RNG per world, seeded from the seed, drawn in a fixed order (NPCs by index, then
//! pedestrians by index); no hash maps; NPC accelerations are computed from the state at the
//! start of the step before anyone moves, so the update is order-independent. The step is
//! single-threaded: parallelism across worlds (one per thread) cannot change a world's results.

use std::sync::Arc;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tarmac_map::LaneType;
use tarmac_route::Route;

use crate::collision::{ContactTracker, Disc, Obb, ObjectKind, Shape};
use crate::control::{Control, ControlWarning};
use crate::dynamics::Vehicle;
use crate::lights::{LightController, LightState};
use crate::roads::{LaneIx, Roads, pose_on};
use crate::scenario::{Scenario, ScenarioError};
use crate::scoring::{Infraction, InfractionKind, OtherActor, RouteEnd, RouteMonitor};

mod queries;

/// The ego's actor id.
pub const EGO_ID: u32 = 0;
const NONE: u32 = u32::MAX;
/// Marker for the ego in lane occupancy lists.
const EGO_SLOT: u32 = u32::MAX - 1;
const PATH_LEN: usize = 24;
/// Most junction lanes one vehicle reserves (Town03's widest junction paths chain 11 lanes).
const MAX_RUN: usize = 16;
/// How many non-ego contacts [`World::npc_contacts`] keeps.
pub const CONTACT_LOG_LEN: usize = 1000;
const PED_RADIUS: f64 = 0.3;
const GRID_CELL: f64 = 16.0;
// IDM parameters (NPCs).
const IDM_ACCEL: f64 = 1.5;
const IDM_DECEL: f64 = 2.5;
const IDM_GAP: f64 = 2.0;
const MAX_DECEL: f64 = 9.0;
const YELLOW_STOP_DECEL: f64 = 3.5;

/// The ego's observable state `s_ego = (x, y, yaw, v)` (SPEC §1).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EgoState {
    /// Centre of gravity x (m).
    pub x: f64,
    /// Centre of gravity y (m).
    pub y: f64,
    /// Heading (rad).
    pub yaw: f64,
    /// Speed (m/s).
    pub v: f64,
}

/// A vehicle as the renderer and sensors see it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VehicleView {
    /// Actor id.
    pub id: u32,
    /// Its box.
    pub obb: Obb,
    /// Speed (m/s).
    pub speed: f64,
}

/// A pedestrian as the renderer and sensors see it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PedestrianView {
    /// Actor id.
    pub id: u32,
    /// Its disc.
    pub disc: Disc,
    /// Walking heading (rad).
    pub yaw: f64,
    /// Speed (m/s).
    pub speed: f64,
    /// Whether it is on the road (crossing).
    pub on_road: bool,
}

/// What one step produced.
#[derive(Debug, Clone, PartialEq)]
pub struct StepResult {
    /// Simulation time after the step (s).
    pub t: f64,
    /// The ego's state after the step (`None` in a traffic-only world).
    pub ego: Option<EgoState>,
    /// Set when the control had to be repaired (NaN or out of range).
    pub warning: ControlWarning,
    /// Infractions that happened in this step (collisions begin, red lights, route ends).
    pub events: Vec<Infraction>,
    /// Whether the ego's centre is outside the route lanes (off-road, wrong lane).
    pub outside_route_lanes: bool,
    /// Set on the step the route ends (completed, deviated, blocked, timed out).
    pub route_end: Option<RouteEnd>,
}

/// Running counters about the traffic (for tests and benchmarks).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TrafficStats {
    /// NPC–NPC and NPC–parked-car contacts begun.
    pub npc_collisions: u64,
    /// NPC–pedestrian contacts begun.
    pub npc_pedestrian_collisions: u64,
    /// Respawns (dead ends).
    pub respawns: u64,
    /// Lane changes started.
    pub lane_changes: u64,
    /// Pedestrian road crossings started.
    pub crossings: u64,
    /// Longest time any NPC has stood still so far (s).
    pub max_npc_still_s: f64,
}

#[derive(Debug, Clone)]
struct Npc {
    id: u32,
    active: bool,
    path: [LaneIx; PATH_LEN],
    n_path: usize,
    s: f64,
    v: f64,
    cursor: u32,
    x: f64,
    y: f64,
    yaw: f64,
    length: f64,
    width: f64,
    v0: f64,
    headway: f64,
    lat: f64,
    change_from: LaneIx,
    change_offset: f64,
    held: [LaneIx; MAX_RUN],
    n_held: usize,
    /// How many of the first `held` lanes the vehicle has driven through (popped off its path).
    n_passed: usize,
    exits: [LaneIx; 2],
    n_exits: usize,
    request_since: f64,
    still_since: f64,
    /// Has stopped at the stop sign of the next junction entry.
    sign_ok: bool,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum PedMode {
    Walk,
    Wait,
    Cross,
}

#[derive(Debug, Clone)]
struct Ped {
    id: u32,
    walk: u32,
    s: f64,
    dir: f64,
    offset: f64,
    speed: f64,
    x: f64,
    y: f64,
    yaw: f64,
    cursor: u32,
    mode: PedMode,
    jaywalker: bool,
    from: [f64; 2],
    to: [f64; 2],
    target_walk: u32,
    target_s: f64,
    since: f64,
    on_road: bool,
    blocked_since: f64,
}

#[derive(Debug, Clone, Copy)]
struct Occ {
    s: f64,
    v: f64,
    half: f64,
    who: u32,
}

#[derive(Debug, Clone, Copy)]
struct Request {
    since: f64,
    who: u32,
    first: usize,
}

#[derive(Debug, Clone)]
struct Ego {
    vehicle: Vehicle,
    route: Option<Arc<Route>>,
    monitor: Option<RouteMonitor>,
    progress: usize,
    occupancy: [(LaneIx, f64); 8],
    n_occ: usize,
    front: [f64; 2],
    ended: Option<RouteEnd>,
    held: [LaneIx; MAX_RUN],
    n_held: usize,
    exit: LaneIx,
    request_since: f64,
    /// Where the ego's front was when it last stood still (< 0.1 m/s), for stop signs.
    last_stop_front: Option<[f64; 2]>,
}

/// The simulated world (see the module docs).
#[derive(Debug, Clone)]
pub struct World {
    roads: Arc<Roads>,
    scenario: Scenario,
    rng: ChaCha8Rng,
    t: f64,
    steps: u64,
    ego: Option<Ego>,
    npcs: Vec<Npc>,
    peds: Vec<Ped>,
    controllers: Vec<LightController>,
    light_states: Vec<LightState>,
    held: Vec<u16>,
    exit_claims: Vec<u16>,
    occ_start: Vec<u32>,
    occ: Vec<Occ>,
    occ_count: Vec<u32>,
    accel: Vec<f64>,
    requests: Vec<Request>,
    pending: Vec<LaneIx>,
    road_peds: Vec<u32>,
    spawn_cum: Vec<(LaneIx, f64)>,
    bodies: Vec<(u32, ObjectKind, Shape)>,
    grid_start: Vec<u32>,
    grid_items: Vec<u32>,
    grid_cell_of: Vec<u32>,
    grid_dims: [usize; 2],
    contacts: ContactTracker,
    infractions: Vec<Infraction>,
    stats: TrafficStats,
    contact_log: Vec<(f64, u32, u32)>,
    parked: Vec<Obb>,
    parked_first_id: u32,
}

fn wrap(a: f64) -> f64 {
    (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI
}

pub(crate) fn segments_cross(p1: [f64; 2], p2: [f64; 2], q1: [f64; 2], q2: [f64; 2]) -> bool {
    let cross = |o: [f64; 2], a: [f64; 2], b: [f64; 2]| {
        (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
    };
    let d1 = cross(q1, q2, p1);
    let d2 = cross(q1, q2, p2);
    let d3 = cross(p1, p2, q1);
    let d4 = cross(p1, p2, q2);
    d1 * d2 < 0.0 && d3 * d4 < 0.0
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

impl World {
    /// Builds a world on `roads` for `scenario` (validated here), seeded by `seed`, with the ego
    /// on `route` (`None`: a traffic-only world without ego).
    pub fn new(
        roads: Arc<Roads>,
        scenario: &Scenario,
        seed: u64,
        route: Option<Route>,
    ) -> Result<World, ScenarioError> {
        scenario.validate()?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let n_lanes = roads.lanes.len();
        let controllers = roads
            .controllers
            .iter()
            .map(|c| LightController::with_random_offset(c.lights.len(), scenario.lights, &mut rng))
            .collect();
        let mut spawn_cum = Vec::new();
        let mut total = 0.0;
        for (i, lane) in roads.lanes.iter().enumerate() {
            if lane.junction.is_none() && lane.length > 12.0 {
                total += lane.length - 8.0;
                spawn_cum.push((i as LaneIx, total));
            }
        }
        let ego = match route {
            None => None,
            Some(route) => Some(Self::make_ego(&roads, scenario, route)?),
        };
        let width = ((roads.bounds[2] - roads.bounds[0]) / GRID_CELL)
            .ceil()
            .max(1.0) as usize;
        let height = ((roads.bounds[3] - roads.bounds[1]) / GRID_CELL)
            .ceil()
            .max(1.0) as usize;
        let mut world = World {
            light_states: vec![LightState::Red; roads.lights.len()],
            held: vec![0; n_lanes],
            exit_claims: vec![0; n_lanes],
            occ_start: vec![0; n_lanes + 1],
            occ_count: vec![0; n_lanes],
            occ: Vec::new(),
            accel: Vec::new(),
            requests: Vec::new(),
            pending: Vec::new(),
            road_peds: Vec::new(),
            spawn_cum,
            bodies: Vec::new(),
            grid_start: vec![0; width * height + 1],
            grid_items: Vec::new(),
            grid_cell_of: Vec::new(),
            grid_dims: [width, height],
            contacts: ContactTracker::new(),
            infractions: Vec::new(),
            stats: TrafficStats::default(),
            contact_log: Vec::new(),
            parked: Vec::new(),
            parked_first_id: 0,
            roads,
            scenario: scenario.clone(),
            rng: ChaCha8Rng::seed_from_u64(0),
            t: 0.0,
            steps: 0,
            ego,
            npcs: Vec::new(),
            peds: Vec::new(),
            controllers,
        };
        world.rng = rng;
        world.update_lights();
        let n_vehicles = scenario.vehicle_count(world.roads.lane_km);
        for i in 0..n_vehicles {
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
                length: 4.2 + 0.8 * world.rng.random::<f64>(),
                width: 1.8 + 0.3 * world.rng.random::<f64>(),
                v0: scenario.npc_speed * (0.85 + 0.25 * world.rng.random::<f64>()),
                headway: 1.0 + 0.5 * world.rng.random::<f64>(),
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
            world.place(&mut npc, 20.0);
            world.npcs.push(npc);
        }
        let n_peds = if world.roads.sidewalks.is_empty() {
            0
        } else {
            scenario.pedestrian_count(world.roads.lane_km)
        };
        for j in 0..n_peds {
            let ped = world.spawn_ped(1 + n_vehicles as u32 + j as u32);
            world.peds.push(ped);
        }
        // Parked cars: distinct random spots, clear of the ego's start.
        let spots = &world.roads.parking_spots;
        let n_parked = scenario.parked_count(spots.len());
        let mut order: Vec<usize> = (0..spots.len()).collect();
        for k in 0..n_parked {
            let pick = world.rng.random_range(k..order.len());
            order.swap(k, pick);
        }
        let ego_xy = world
            .ego
            .as_ref()
            .map(|e| (e.vehicle.state.x, e.vehicle.state.y));
        for &k in &order[..n_parked] {
            let [x, y, yaw] = world.roads.parking_spots[k];
            if ego_xy.is_some_and(|(ex, ey)| (ex - x).hypot(ey - y) < 6.0) {
                continue;
            }
            world.parked.push(Obb::new(x, y, yaw, 4.5, 1.9));
        }
        world.parked_first_id = 1 + (n_vehicles + n_peds) as u32;
        world.accel = vec![0.0; world.npcs.len()];
        world.rebuild_occupancy();
        world.rebuild_bodies();
        Ok(world)
    }

    fn make_ego(roads: &Roads, scenario: &Scenario, route: Route) -> Result<Ego, ScenarioError> {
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
            ended: None,
            held: [NONE; MAX_RUN],
            n_held: 0,
            exit: NONE,
            request_since: -1.0,
            last_stop_front: None,
        })
    }

    // ----------------------------------------------------------------------------------------
    // Stepping.

    /// Advances the world by [`crate::DT`]; the ego (if any) applies `control`.
    pub fn step(&mut self, control: Control) -> StepResult {
        let mut events = Vec::new();
        self.update_lights();
        self.rebuild_occupancy();
        self.process_requests();
        self.compute_npc_accelerations();
        self.move_npcs();
        let mut warning = ControlWarning::default();
        let mut outside = false;
        let mut route_end = None;
        if self.ego.is_some() {
            let (w, o, end) = self.step_ego(control, &mut events);
            warning = w;
            outside = o;
            route_end = end;
        }
        self.step_pedestrians();
        self.t += crate::DT;
        self.steps += 1;
        self.detect_collisions(&mut events);
        self.infractions.extend(events.iter().cloned());
        StepResult {
            t: self.t,
            ego: self.ego_state(),
            warning,
            events,
            outside_route_lanes: outside,
            route_end,
        }
    }

    fn update_lights(&mut self) {
        for (ci, c) in self.roads.controllers.iter().enumerate() {
            for (g, &light) in c.lights.iter().enumerate() {
                self.light_states[light as usize] = self.controllers[ci].state(g, self.t);
            }
        }
    }

    /// Lane occupancy lists (NPCs on their lanes, lane-changers on both, the ego on every lane
    /// its box touches), sorted by distance along the lane.
    fn rebuild_occupancy(&mut self) {
        let n_lanes = self.roads.lanes.len();
        self.occ_count.iter_mut().for_each(|c| *c = 0);
        let mut total = 0usize;
        for n in self.npcs.iter().filter(|n| n.active) {
            self.occ_count[n.path[0] as usize] += 1;
            total += 1;
            if n.change_from != NONE {
                self.occ_count[n.change_from as usize] += 1;
                total += 1;
            }
        }
        if let Some(e) = &self.ego {
            for &(lane, _) in &e.occupancy[..e.n_occ] {
                self.occ_count[lane as usize] += 1;
                total += 1;
            }
        }
        let mut acc = 0u32;
        for i in 0..n_lanes {
            self.occ_start[i] = acc;
            acc += self.occ_count[i];
        }
        self.occ_start[n_lanes] = acc;
        self.occ.clear();
        self.occ.resize(
            total,
            Occ {
                s: 0.0,
                v: 0.0,
                half: 0.0,
                who: NONE,
            },
        );
        self.occ_count.iter_mut().for_each(|c| *c = 0);
        let put = |occ: &mut Vec<Occ>, count: &mut Vec<u32>, lane: LaneIx, o: Occ| {
            let slot = self.occ_start[lane as usize] + count[lane as usize];
            count[lane as usize] += 1;
            occ[slot as usize] = o;
        };
        for (i, n) in self.npcs.iter().enumerate().filter(|(_, n)| n.active) {
            let o = Occ {
                s: n.s,
                v: n.v,
                half: 0.5 * n.length,
                who: i as u32,
            };
            put(&mut self.occ, &mut self.occ_count, n.path[0], o);
            if n.change_from != NONE {
                let o = Occ {
                    s: n.s + n.change_offset,
                    ..o
                };
                put(&mut self.occ, &mut self.occ_count, n.change_from, o);
            }
        }
        if let Some(e) = &self.ego {
            let v = e.vehicle.state.speed();
            let half = 0.5 * e.vehicle.params.length;
            for &(lane, s) in &e.occupancy[..e.n_occ] {
                put(
                    &mut self.occ,
                    &mut self.occ_count,
                    lane,
                    Occ {
                        s,
                        v,
                        half,
                        who: EGO_SLOT,
                    },
                );
            }
        }
        for i in 0..n_lanes {
            let (a, b) = (self.occ_start[i] as usize, self.occ_start[i + 1] as usize);
            if b - a > 1 {
                self.occ[a..b].sort_unstable_by(|x, y| x.s.total_cmp(&y.s).then(x.who.cmp(&y.who)));
            }
        }
    }

    fn occupants(&self, lane: LaneIx) -> &[Occ] {
        let i = lane as usize;
        &self.occ[self.occ_start[i] as usize..self.occ_start[i + 1] as usize]
    }

    /// Whether any lane conflicting with `lane` is held by someone, wanted by an earlier
    /// waiting request, or (unless the ego is asking) covered by the ego.
    fn conflict_busy(&self, lane: LaneIx, for_ego: bool) -> bool {
        let conflicts = &self.roads.lanes[lane as usize].conflicts;
        conflicts.iter().any(|&c| {
            self.held[c as usize] > 0
                || self.pending.binary_search(&c).is_ok()
                || (!for_ego
                    && self
                        .ego
                        .as_ref()
                        .is_some_and(|e| e.occupancy[..e.n_occ].iter().any(|o| o.0 == c)))
        })
    }

    /// Room at the start of `exit` for one more vehicle (no blocking the box).
    fn exit_has_room(&self, exit: LaneIx) -> bool {
        if exit == NONE {
            return true;
        }
        let need = 7.5 * (f64::from(self.exit_claims[exit as usize]) + 1.0);
        let first = self
            .occupants(exit)
            .iter()
            .map(|o| o.s - o.half)
            .fold(f64::INFINITY, f64::min);
        first >= need.min(self.roads.lanes[exit as usize].length)
    }

    /// Collects junction requests (NPCs and the ego approaching their next junction and allowed
    /// by its light) and grants them first come, first served.
    fn process_requests(&mut self) {
        self.requests.clear();
        self.pending.clear();
        for (i, n) in self.npcs.iter_mut().enumerate() {
            if !n.active {
                continue;
            }
            let half = 0.5 * n.length;
            let can_stop = |d: f64| d - half > n.v * n.v / (2.0 * YELLOW_STOP_DECEL);
            // Stopping for the light at a junction already reserved (it can still stop
            // comfortably): give that junction back. One that cannot stop any more keeps its
            // reservation and clears the junction during the all-red time.
            if let Some((k, d)) = next_entry(&self.roads, &n.path[..n.n_path], n.s)
                && n.held[..n.n_held].contains(&n.path[k])
                && self.roads.lanes[n.path[k] as usize]
                    .light
                    .is_some_and(|l| self.light_states[l as usize].is_stop())
                && can_stop(d)
            {
                let (run, len, exit) = junction_run_of(&self.roads, &n.path[..n.n_path], k);
                for &l in &run[..len] {
                    if let Some(pos) = n.held[..n.n_held].iter().position(|&h| h == l) {
                        self.held[l as usize] = self.held[l as usize].saturating_sub(1);
                        n.held.copy_within(pos + 1..n.n_held, pos);
                        n.n_held -= 1;
                    }
                }
                if let Some(pos) = n.exits[..n.n_exits].iter().position(|&x| x == exit) {
                    self.exit_claims[exit as usize] =
                        self.exit_claims[exit as usize].saturating_sub(1);
                    n.exits.copy_within(pos + 1..n.n_exits, pos);
                    n.n_exits -= 1;
                }
            }
            let Some((k, d)) =
                next_unheld_junction(&self.roads, &n.path[..n.n_path], n.s, &n.held[..n.n_held])
            else {
                n.request_since = -1.0;
                continue;
            };
            let is_entry = k > 0 && self.roads.lanes[n.path[k - 1] as usize].junction.is_none();
            let light = if is_entry {
                self.roads.lanes[n.path[k] as usize]
                    .light
                    .map(|l| self.light_states[l as usize])
            } else {
                None
            };
            let sign = is_entry && self.roads.lanes[n.path[k] as usize].stop_sign.is_some();
            let stop_needed = match light {
                Some(LightState::Red) => true,
                Some(LightState::Yellow) => can_stop(d),
                _ => false,
            } || (sign && !n.sign_ok);
            let reach = (2.5 * n.v + 10.0).max(15.0);
            // Only the first vehicle of a queue asks: a reservation held by someone stuck
            // behind a waiting leader would block that leader forever.
            let front = clear_ahead(&self.occ, &self.occ_start, &n.path[..k], n.s, i as u32);
            if d > reach || stop_needed || !front || n.n_held + 1 > MAX_RUN || n.n_exits >= 2 {
                n.request_since = -1.0;
                continue;
            }
            if n.request_since < 0.0 {
                n.request_since = self.t;
            }
            self.requests.push(Request {
                since: n.request_since,
                who: i as u32,
                first: k,
            });
        }
        if let Some(e) = self.ego.as_mut()
            && e.n_held == 0
            && let Some(route) = &e.route
            && let Some((lane, d)) = ego_next_junction(&self.roads, route, e.progress)
        {
            {
                let light = self.roads.lanes[lane as usize]
                    .light
                    .map(|l| self.light_states[l as usize]);
                let v = e.vehicle.state.speed();
                let mut before = [NONE; 4];
                let mut nb = 0;
                for p in route.points.iter().skip(e.progress) {
                    let Some(ix) = self.roads.index_of(p.lane) else {
                        continue;
                    };
                    if ix == lane || nb == before.len() {
                        break;
                    }
                    if nb == 0 || before[nb - 1] != ix {
                        before[nb] = ix;
                        nb += 1;
                    }
                }
                let s_first = e.occupancy[..e.n_occ]
                    .iter()
                    .find(|o| nb > 0 && o.0 == before[0])
                    .map_or(0.0, |o| o.1);
                let front =
                    clear_ahead(&self.occ, &self.occ_start, &before[..nb], s_first, EGO_SLOT);
                if d < (v * v / (2.0 * 3.0) + 12.0) && light != Some(LightState::Red) && front {
                    if e.request_since < 0.0 {
                        e.request_since = self.t;
                    }
                    self.requests.push(Request {
                        since: e.request_since,
                        who: EGO_SLOT,
                        first: 0,
                    });
                } else {
                    e.request_since = -1.0;
                }
            }
        }
        let mut requests = std::mem::take(&mut self.requests);
        requests.sort_unstable_by(|a, b| a.since.total_cmp(&b.since).then(a.who.cmp(&b.who)));
        for r in &requests {
            let (run, n, exit) = if r.who == EGO_SLOT {
                let Some(e) = self.ego.as_ref() else { continue };
                let Some(route) = &e.route else { continue };
                ego_junction_run(&self.roads, route, e.progress)
            } else {
                let npc = &self.npcs[r.who as usize];
                let (run, n, exit) = junction_run_of(&self.roads, &npc.path[..npc.n_path], r.first);
                let last = npc.path[npc.n_path - 1];
                let dead_end = self.roads.lanes[last as usize].successors.is_empty();
                if npc.n_held + n > MAX_RUN || (exit == NONE && !dead_end) {
                    continue;
                }
                (run, n, exit)
            };
            if n == 0 {
                continue;
            }
            let busy = run[..n]
                .iter()
                .any(|&l| self.conflict_busy(l, r.who == EGO_SLOT));
            let room = r.who == EGO_SLOT || self.exit_has_room(exit);
            if busy || !room {
                for &l in &run[..n] {
                    if let Err(pos) = self.pending.binary_search(&l) {
                        self.pending.insert(pos, l);
                    }
                }
                continue;
            }
            for &l in &run[..n] {
                self.held[l as usize] += 1;
            }
            if exit != NONE {
                self.exit_claims[exit as usize] += 1;
            }
            if r.who == EGO_SLOT {
                if let Some(e) = self.ego.as_mut() {
                    e.held = run;
                    e.n_held = n;
                    e.exit = exit;
                    e.request_since = -1.0;
                }
            } else {
                let npc = &mut self.npcs[r.who as usize];
                npc.held[npc.n_held..npc.n_held + n].copy_from_slice(&run[..n]);
                npc.n_held += n;
                if exit != NONE {
                    npc.exits[npc.n_exits] = exit;
                    npc.n_exits += 1;
                }
                npc.request_since = -1.0;
            }
        }
        self.requests = requests;
    }

    fn release(held: &mut [u16], claims: &mut [u16], lanes: &[LaneIx], exit: LaneIx) {
        for &l in lanes {
            held[l as usize] = held[l as usize].saturating_sub(1);
        }
        if exit != NONE {
            claims[exit as usize] = claims[exit as usize].saturating_sub(1);
        }
    }

    /// The nearest obstacle on NPC `i`'s path: `(gap, speed of the obstacle)`.
    fn npc_obstacle(&self, i: usize) -> (f64, f64) {
        let n = &self.npcs[i];
        let look = (10.0 + 4.0 * n.v).min(60.0);
        let half = 0.5 * n.length;
        let mut best = (f64::INFINITY, 0.0);
        let mut base = -n.s;
        let mut stopped = false;
        let check_lane = |lane: LaneIx, base: f64, after: f64, best: &mut (f64, f64)| {
            let occ = self.occupants(lane);
            let start = occ.partition_point(|o| o.s <= after);
            for o in &occ[start..] {
                if o.who == i as u32 {
                    continue;
                }
                let gap = base + o.s - half - o.half;
                if gap < best.0 {
                    *best = (gap, o.v);
                }
                break;
            }
        };
        for k in 0..n.n_path {
            let lane = n.path[k];
            // Stop lines: before a junction lane not reserved, or a reserved entry whose
            // light says stop while stopping is still comfortable.
            if k >= 1 && !stopped {
                let l = &self.roads.lanes[lane as usize];
                if l.junction.is_some() {
                    let d = base - half;
                    let is_entry = self.roads.lanes[n.path[k - 1] as usize].junction.is_none();
                    let held = n.held[..n.n_held].contains(&lane);
                    let light = l.light.map(|x| self.light_states[x as usize]);
                    let can_stop = d > n.v * n.v / (2.0 * YELLOW_STOP_DECEL);
                    let sign = is_entry && l.stop_sign.is_some() && !n.sign_ok;
                    let stop = !held
                        || sign
                        || (is_entry && light.is_some_and(LightState::is_stop) && can_stop);
                    if stop && d > -1.0 {
                        stopped = true;
                        if d < best.0 {
                            best = (d.max(0.0), 0.0);
                        }
                    }
                }
            }
            let after = if k == 0 { n.s } else { f64::NEG_INFINITY };
            check_lane(lane, base, after, &mut best);
            if best.0.is_finite() {
                break;
            }
            base += self.roads.lanes[lane as usize].length;
            if base > look {
                break;
            }
        }
        if n.change_from != NONE {
            let mut other = (f64::INFINITY, 0.0);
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
        // Pedestrians on the road.
        for &p in &self.road_peds {
            let ped = &self.peds[p as usize];
            if (ped.x - n.x).hypot(ped.y - n.y) > look + half {
                continue;
            }
            if let Some(d) = self.path_hit(n, ped.x, ped.y, 0.5 * n.width + PED_RADIUS + 0.6, look)
            {
                let gap = d - half - PED_RADIUS;
                if gap < best.0 {
                    best = (gap.max(0.0), 0.0);
                }
            }
        }
        best
    }

    /// Distance along NPC `n`'s path to the first path point within `radius` of `(x, y)`.
    fn path_hit(&self, n: &Npc, x: f64, y: f64, radius: f64, look: f64) -> Option<f64> {
        let mut base = -n.s;
        for k in 0..n.n_path {
            let lane = &self.roads.lanes[n.path[k] as usize];
            for p in lane.points.iter().step_by(2) {
                let along = base + p.dist;
                if along < 0.0 {
                    continue;
                }
                if along > look {
                    return None;
                }
                if (p.x - x).hypot(p.y - y) < radius {
                    return Some(along);
                }
            }
            base += lane.length;
        }
        None
    }

    fn npc_desired_speed(&self, n: &Npc) -> f64 {
        let mut v0 = n.v0.min(self.roads.lanes[n.path[0] as usize].speed_cap);
        let mut base = self.roads.lanes[n.path[0] as usize].length - n.s;
        for k in 1..n.n_path {
            if base > 40.0 {
                break;
            }
            let cap = self.roads.lanes[n.path[k] as usize].speed_cap;
            v0 = v0.min((cap * cap + 2.0 * 1.5 * base.max(0.0)).sqrt());
            base += self.roads.lanes[n.path[k] as usize].length;
        }
        v0
    }

    fn compute_npc_accelerations(&mut self) {
        self.road_peds.clear();
        for (j, p) in self.peds.iter().enumerate() {
            if p.mode == PedMode::Cross || p.on_road {
                self.road_peds.push(j as u32);
            }
        }
        for i in 0..self.npcs.len() {
            if !self.npcs[i].active {
                self.accel[i] = 0.0;
                continue;
            }
            let (gap, v_lead) = self.npc_obstacle(i);
            let n = &self.npcs[i];
            let v0 = self.npc_desired_speed(n);
            self.accel[i] = idm(n.v, v0, n.headway, gap, v_lead).clamp(-MAX_DECEL, IDM_ACCEL);
        }
    }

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

    fn move_npcs(&mut self) {
        let dt = crate::DT;
        for i in 0..self.npcs.len() {
            if !self.npcs[i].active {
                if self.steps.is_multiple_of(20) {
                    let mut n = self.npcs[i].clone();
                    self.place(&mut n, 50.0);
                    self.npcs[i] = n;
                }
                continue;
            }
            let a = self.accel[i];
            let roads = Arc::clone(&self.roads);
            let n = &mut self.npcs[i];
            let v_new = (n.v + a * dt).max(0.0);
            n.s += 0.5 * (n.v + v_new) * dt;
            n.v = v_new;
            if n.v > 0.1 {
                n.still_since = self.t;
            } else {
                self.stats.max_npc_still_s = self.stats.max_npc_still_s.max(self.t - n.still_since);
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
                    let x = n.exits[0];
                    self.exit_claims[x as usize] = self.exit_claims[x as usize].saturating_sub(1);
                    n.exits.copy_within(1..n.n_exits, 0);
                    n.n_exits -= 1;
                }
                n.cursor = 0;
                n.sign_ok = false;
                Self::extend_path(&roads, &mut self.rng, n);
            }
            // Release junction lanes once driven through and clear of them (in path order, so
            // a lane that comes round again on a loop is not mistaken), exit claims once on
            // the exit.
            let clear = n.s > 0.5 * n.length + 0.5;
            let release = if dead_end {
                n.n_held
            } else if clear {
                n.n_passed
            } else {
                0
            };
            for &l in &n.held[..release] {
                self.held[l as usize] = self.held[l as usize].saturating_sub(1);
            }
            n.held.copy_within(release..n.n_held, 0);
            n.n_held -= release;
            n.n_passed -= release.min(n.n_passed);
            while n.n_exits > 0 && dead_end {
                let x = n.exits[0];
                self.exit_claims[x as usize] = self.exit_claims[x as usize].saturating_sub(1);
                n.exits.copy_within(1..n.n_exits, 0);
                n.n_exits -= 1;
            }
            if dead_end {
                n.active = false;
                self.stats.respawns += 1;
                let mut m = self.npcs[i].clone();
                self.place(&mut m, 50.0);
                self.npcs[i] = m;
                continue;
            }
            let (x, y, yaw) = pose_on(&roads.lanes[n.path[0] as usize].points, n.s, &mut n.cursor);
            let (sn, cs) = yaw.sin_cos();
            n.x = x - sn * n.lat;
            n.y = y + cs * n.lat;
            n.yaw = yaw;
            // Standing at a stop sign's line: may go on (after the junction grants it).
            if n.v < 0.1
                && let Some((k, d)) = next_entry(&roads, &n.path[..n.n_path], n.s)
                && roads.lanes[n.path[k] as usize].stop_sign.is_some()
                && d - 0.5 * n.length < 4.0
            {
                n.sign_ok = true;
            }
            self.maybe_change_lane(i);
        }
    }

    fn maybe_change_lane(&mut self, i: usize) {
        let roads = Arc::clone(&self.roads);
        let n = &self.npcs[i];
        let lane = &roads.lanes[n.path[0] as usize];
        if n.change_from != NONE
            || n.n_held > 0
            || lane.junction.is_some()
            || n.v < 2.0
            || (lane.change_targets[0].is_none() && lane.change_targets[1].is_none())
        {
            return;
        }
        if self.rng.random::<f64>() > crate::DT / 60.0 {
            return;
        }
        let side = usize::from(self.rng.random::<bool>());
        let Some(target) = lane.change_targets[side].or(lane.change_targets[1 - side]) else {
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
        if best > 6.0 || t.length - s_t < 25.0 || n.s < 5.0 || lane.length - n.s < 20.0 {
            return;
        }
        let free = self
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
        Self::extend_path(&roads, &mut self.rng, n);
        self.stats.lane_changes += 1;
    }

    /// Puts `npc` at a random free place (≥ `ego_clearance` m from the ego); leaves it inactive
    /// if none is found.
    fn place(&mut self, npc: &mut Npc, ego_clearance: f64) {
        let Some(&(_, total)) = self.spawn_cum.last() else {
            npc.active = false;
            return;
        };
        let ego_pos = self
            .ego
            .as_ref()
            .map(|e| (e.vehicle.state.x, e.vehicle.state.y));
        for _ in 0..30 {
            let r = self.rng.random::<f64>() * total;
            let k = self
                .spawn_cum
                .partition_point(|&(_, c)| c <= r)
                .min(self.spawn_cum.len() - 1);
            let (lane, cum) = self.spawn_cum[k];
            let l = &self.roads.lanes[lane as usize];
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
            npc.lat = 0.0;
            npc.change_from = NONE;
            npc.held = [NONE; MAX_RUN];
            npc.n_held = 0;
            npc.n_passed = 0;
            npc.exits = [NONE; 2];
            npc.n_exits = 0;
            npc.request_since = -1.0;
            npc.still_since = self.t;
            npc.sign_ok = false;
            Self::extend_path(&self.roads, &mut self.rng, npc);
            return;
        }
        npc.active = false;
    }

    // ----------------------------------------------------------------------------------------
    // The ego.

    fn step_ego(
        &mut self,
        control: Control,
        events: &mut Vec<Infraction>,
    ) -> (ControlWarning, bool, Option<RouteEnd>) {
        let roads = Arc::clone(&self.roads);
        let t_next = self.t + crate::DT;
        let light_states = &self.light_states;
        let Some(e) = self.ego.as_mut() else {
            return (ControlWarning::default(), false, None);
        };
        if e.ended.is_some() {
            // The route is over: the ego stays where it is.
            return (control.sanitized().1, false, None);
        }
        let warning = e.vehicle.step(control).warning;
        let s = e.vehicle.state;
        let obb = ego_obb(&e.vehicle);
        let (sn, cs) = s.yaw.sin_cos();
        let front = [s.x + cs * obb.half_length, s.y + sn * obb.half_length];
        // Red lights: the front crossed a red stop line in its direction of travel.
        for (li, light) in roads.lights.iter().enumerate() {
            if light_states[li] != LightState::Red {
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
                if (s.yaw - sl.yaw).cos() > 0.0 && segments_cross(e.front, front, sl.left, sl.right)
                {
                    events.push(Infraction::new(InfractionKind::RedLight, t_next, s.x, s.y));
                    break;
                }
            }
        }
        // Stop signs: crossing a stop line is an infraction unless the ego last stood still
        // (< 0.1 m/s, Leaderboard 1.0's threshold) with its front within 4 m before that line.
        if s.speed() < 0.1 {
            e.last_stop_front = Some(front);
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
                    || !segments_cross(e.front, front, sl.left, sl.right)
                {
                    continue;
                }
                crossed_sign = true;
                let (sy, cy) = sl.yaw.sin_cos();
                let stopped = e.last_stop_front.is_some_and(|f| {
                    let ahead = (mid[0] - f[0]) * cy + (mid[1] - f[1]) * sy;
                    let across = (-(mid[0] - f[0]) * sy + (mid[1] - f[1]) * cy).abs();
                    (-0.5..4.0).contains(&ahead) && across < 2.5
                });
                ran_sign |= !stopped;
            }
        }
        if ran_sign {
            // One event per crossing, however many overlapping lanes' lines were crossed.
            events.push(Infraction::new(
                InfractionKind::StopInfraction,
                t_next,
                s.x,
                s.y,
            ));
        }
        if crossed_sign {
            e.last_stop_front = None;
        }
        e.front = front;
        // Lanes under the box.
        e.n_occ = 0;
        let corners = obb.corners();
        let probes = [[s.x, s.y], corners[0], corners[1], corners[2], corners[3]];
        let mut outside = true;
        let mut on_lanes: [LaneIx; 8] = [NONE; 8];
        let mut n_on = 0;
        for (pi, p) in probes.iter().enumerate() {
            for id in roads.net.lanes_at(p[0], p[1]) {
                let info = roads.net.lane(id);
                if pi == 0 {
                    let is_route = e.route.as_ref().is_some_and(|r| r.is_route_lane(id));
                    if info.kind == LaneType::Driving && (info.junction.is_some() || is_route) {
                        outside = false;
                    }
                }
                if let Some(ix) = roads.index_of(id)
                    && !on_lanes[..n_on].contains(&ix)
                    && n_on < on_lanes.len()
                {
                    on_lanes[n_on] = ix;
                    n_on += 1;
                }
            }
        }
        if e.route.is_none() {
            outside = false;
        }
        for &ix in &on_lanes[..n_on] {
            let pts = &roads.lanes[ix as usize].points;
            let (mut best, mut sd) = (f64::INFINITY, 0.0);
            for p in pts {
                let d = (p.x - s.x).powi(2) + (p.y - s.y).powi(2);
                if d < best {
                    best = d;
                    sd = p.dist;
                }
            }
            e.occupancy[e.n_occ] = (ix, sd);
            e.n_occ += 1;
        }
        // Route progress and monitor.
        let mut end = None;
        if let Some(route) = &e.route {
            if let Some(loc) = route.locate(s.x, s.y, e.progress.saturating_sub(2), 40) {
                e.progress = loc.index;
            }
            // Release the junction reservation once past it.
            if e.n_held > 0 {
                let lane_here = route
                    .points
                    .get(e.progress)
                    .and_then(|p| roads.index_of(p.lane));
                let inside_held = e.occupancy[..e.n_occ]
                    .iter()
                    .any(|o| e.held[..e.n_held].contains(&o.0));
                let past = lane_here.is_some_and(|l| roads.lanes[l as usize].junction.is_none())
                    && !inside_held
                    && route_passed(&roads, route, e.progress, &e.held[..e.n_held]);
                if past {
                    Self::release(
                        &mut self.held,
                        &mut self.exit_claims,
                        &e.held[..e.n_held],
                        e.exit,
                    );
                    e.n_held = 0;
                    e.exit = NONE;
                }
            }
        }
        if let Some(m) = e.monitor.as_mut() {
            let moved = if outside { s.speed() * crate::DT } else { 0.0 };
            end = m.update(t_next, s.x, s.y, s.speed(), moved);
            if let Some(kind) = end {
                let inf = match kind {
                    RouteEnd::Completed => None,
                    RouteEnd::Deviated => Some(InfractionKind::RouteDev),
                    RouteEnd::Blocked => Some(InfractionKind::VehicleBlocked),
                    RouteEnd::TimedOut => Some(InfractionKind::RouteTimeout),
                };
                if let Some(k) = inf {
                    events.push(Infraction::new(k, t_next, s.x, s.y));
                }
                e.ended = Some(kind);
            }
        }
        (warning, outside, end)
    }

    // ----------------------------------------------------------------------------------------
    // Pedestrians.

    fn spawn_ped(&mut self, id: u32) -> Ped {
        let total: f64 = self.roads.sidewalks.iter().map(|s| s.length).sum();
        let mut r = self.rng.random::<f64>() * total;
        let mut walk = 0;
        for (k, s) in self.roads.sidewalks.iter().enumerate() {
            walk = k;
            if r < s.length {
                break;
            }
            r -= s.length;
        }
        let sw = &self.roads.sidewalks[walk];
        let s = r.clamp(0.0, sw.length);
        let mut ped = Ped {
            id,
            walk: walk as u32,
            s,
            dir: if self.rng.random::<bool>() { 1.0 } else { -1.0 },
            offset: (self.rng.random::<f64>() - 0.5) * 0.5,
            speed: 1.0 + 0.6 * self.rng.random::<f64>(),
            x: 0.0,
            y: 0.0,
            yaw: 0.0,
            cursor: 0,
            mode: PedMode::Walk,
            jaywalker: self.rng.random::<f64>() < self.scenario.jaywalk_probability,
            from: [0.0; 2],
            to: [0.0; 2],
            target_walk: 0,
            target_s: 0.0,
            since: 0.0,
            on_road: false,
            blocked_since: -1.0,
        };
        self.place_ped_on_walk(&mut ped);
        ped
    }

    fn place_ped_on_walk(&self, p: &mut Ped) {
        let sw = &self.roads.sidewalks[p.walk as usize];
        let (x, y, yaw) = pose_on(&sw.points, p.s, &mut p.cursor);
        let (sn, cs) = yaw.sin_cos();
        let w = sw.points[p.cursor as usize].width;
        let off = p.offset * w;
        p.x = x - sn * off;
        p.y = y + cs * off;
        p.yaw = if p.dir > 0.0 {
            yaw
        } else {
            wrap(yaw + std::f64::consts::PI)
        };
    }

    /// Starts waiting to cross from the current place to the opposite sidewalk.
    fn plan_crossing(&self, p: &mut Ped) -> bool {
        let Some(opp) = self.roads.sidewalks[p.walk as usize].opposite else {
            return false;
        };
        let target = &self.roads.sidewalks[opp as usize];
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
        p.mode = PedMode::Wait;
        p.from = [p.x, p.y];
        p.to = [tx, ty];
        p.target_walk = opp;
        p.target_s = ts;
        p.since = self.t;
        true
    }

    fn gap_clear(&self, p: &Ped) -> bool {
        let radius = if p.jaywalker { 12.0 } else { 20.0 };
        let mid = [0.5 * (p.from[0] + p.to[0]), 0.5 * (p.from[1] + p.to[1])];
        let half = 0.5 * (p.to[0] - p.from[0]).hypot(p.to[1] - p.from[1]);
        let r = radius + half;
        let near = |x: f64, y: f64, v: f64| {
            (x - mid[0]).hypot(y - mid[1]) < r && v > 0.3
                || (x - mid[0]).hypot(y - mid[1]) < half + 5.0
        };
        let ego_near = self.ego.as_ref().is_some_and(|e| {
            let s = &e.vehicle.state;
            near(s.x, s.y, s.speed())
        });
        !ego_near && !self.npcs.iter().any(|n| n.active && near(n.x, n.y, n.v))
    }

    /// Whether a vehicle box (NPC or ego) comes within `radius` of `point`.
    fn vehicle_near(&self, point: [f64; 2], radius: f64) -> bool {
        let disc = Disc {
            x: point[0],
            y: point[1],
            radius,
        };
        let ego = self
            .ego
            .as_ref()
            .is_some_and(|e| ego_obb(&e.vehicle).overlaps_disc(&disc));
        ego || self.npcs.iter().any(|n| {
            n.active
                && (n.x - point[0]).abs() < 6.0
                && (n.y - point[1]).abs() < 6.0
                && Obb::new(n.x, n.y, n.yaw, n.length, n.width).overlaps_disc(&disc)
        })
    }

    /// Whether walking on to `next_s` of its sidewalk would bring `p` within `margin` of a
    /// vehicle.
    fn vehicle_in_way(&self, p: &Ped, next_s: f64, margin: f64) -> bool {
        let sw = &self.roads.sidewalks[p.walk as usize];
        let mut c = p.cursor;
        let (x, y, _) = pose_on(&sw.points, next_s, &mut c);
        self.vehicle_near([x, y], PED_RADIUS + margin)
    }

    fn step_pedestrians(&mut self) {
        let dt = crate::DT;
        for j in 0..self.peds.len() {
            let mut p = self.peds[j].clone();
            match p.mode {
                PedMode::Walk => {
                    let roads = Arc::clone(&self.roads);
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
                        if !self.gap_clear(&p) {
                            if p.blocked_since < 0.0 {
                                p.blocked_since = self.t;
                            } else if self.t - p.blocked_since > 40.0 {
                                p.dir = -p.dir;
                                p.blocked_since = -1.0;
                            }
                            self.peds[j] = p;
                            continue;
                        }
                        self.stats.crossings += 1;
                    }
                    // Stepping on to the road keeps clear of vehicles; once on it, a pedestrian
                    // only avoids walking into one (vehicles wait for it at a distance).
                    let margin = if cur_on { 0.05 } else { 0.7 };
                    if next_on
                        && self.vehicle_in_way(&p, next_s, margin)
                        && !self.vehicle_near([p.x, p.y], PED_RADIUS + margin)
                    {
                        self.peds[j] = p;
                        continue;
                    }
                    p.blocked_since = -1.0;
                    p.on_road = next_on;
                    p.s += p.dir * p.speed * dt;
                    if p.s > len || p.s < 0.0 {
                        let at_end = p.s > len;
                        p.s = p.s.clamp(0.0, len);
                        p.on_road = false;
                        self.place_ped_on_walk(&mut p);
                        let cross = self.rng.random::<bool>() && self.plan_crossing(&mut p);
                        if !cross {
                            let next = if at_end { &sw.next } else { &sw.prev };
                            if next.is_empty() {
                                p.dir = -p.dir;
                            } else {
                                let k = self.rng.random_range(0..next.len());
                                let nw = next[k];
                                p.walk = nw;
                                p.cursor = 0;
                                let nl = roads.sidewalks[nw as usize].length;
                                p.s = if at_end { 0.0 } else { nl };
                            }
                        }
                    } else if p.jaywalker && !p.on_road && self.rng.random::<f64>() < dt / 30.0 {
                        self.place_ped_on_walk(&mut p);
                        self.plan_crossing(&mut p);
                    }
                    if p.mode == PedMode::Walk {
                        self.place_ped_on_walk(&mut p);
                    }
                }
                PedMode::Wait => {
                    if self.t - p.since > 40.0 {
                        p.mode = PedMode::Walk;
                        p.dir = -p.dir;
                    } else if self.gap_clear(&p) {
                        p.mode = PedMode::Cross;
                        self.stats.crossings += 1;
                        p.yaw = (p.to[1] - p.from[1]).atan2(p.to[0] - p.from[0]);
                    }
                }
                PedMode::Cross => {
                    let (dx, dy) = (p.to[0] - p.x, p.to[1] - p.y);
                    let d = dx.hypot(dy);
                    let step = p.speed * dt;
                    let ahead = [p.x + dx / d * step, p.y + dy / d * step];
                    let started = (p.x - p.from[0]).hypot(p.y - p.from[1]) > 0.5;
                    let margin = if started { 0.05 } else { 0.7 };
                    // Never walk into a vehicle; one already touching is walked away from. Held
                    // up for 5 s by a vehicle that waits for it, it turns back.
                    if self.vehicle_near(ahead, PED_RADIUS + margin)
                        && !self.vehicle_near([p.x, p.y], PED_RADIUS + margin)
                    {
                        if p.blocked_since < 0.0 {
                            p.blocked_since = self.t;
                        } else if self.t - p.blocked_since > 5.0 {
                            std::mem::swap(&mut p.from, &mut p.to);
                            p.target_walk = p.walk;
                            p.target_s = p.s;
                            p.blocked_since = -1.0;
                        }
                        self.peds[j] = p;
                        continue;
                    }
                    p.blocked_since = -1.0;
                    if d <= step {
                        p.mode = PedMode::Walk;
                        p.walk = p.target_walk;
                        p.s = p.target_s;
                        p.cursor = 0;
                        p.dir = if self.rng.random::<bool>() { 1.0 } else { -1.0 };
                        self.place_ped_on_walk(&mut p);
                    } else {
                        p.x += dx / d * step;
                        p.y += dy / d * step;
                    }
                }
            }
            self.peds[j] = p;
        }
    }

    // ----------------------------------------------------------------------------------------
    // Collisions.

    /// The collision shapes of every actor (ego first), which the radar also reads.
    fn rebuild_bodies(&mut self) {
        self.bodies.clear();
        if let Some(e) = &self.ego {
            self.bodies
                .push((EGO_ID, ObjectKind::Vehicle, Shape::Box(ego_obb(&e.vehicle))));
        }
        for n in self.npcs.iter().filter(|n| n.active) {
            self.bodies.push((
                n.id,
                ObjectKind::Vehicle,
                Shape::Box(Obb::new(n.x, n.y, n.yaw, n.length, n.width)),
            ));
        }
        for p in &self.peds {
            self.bodies.push((
                p.id,
                ObjectKind::Pedestrian,
                Shape::Disc(Disc {
                    x: p.x,
                    y: p.y,
                    radius: PED_RADIUS,
                }),
            ));
        }
        for (k, o) in self.parked.iter().enumerate() {
            self.bodies.push((
                self.parked_first_id + k as u32,
                ObjectKind::Static,
                Shape::Box(*o),
            ));
        }
    }

    fn detect_collisions(&mut self, events: &mut Vec<Infraction>) {
        self.rebuild_bodies();
        // Uniform grid (counting sort into cells).
        let [gw, gh] = self.grid_dims;
        let b = self.roads.bounds;
        let cell = |x: f64, y: f64| -> (usize, usize) {
            let cx = (((x - b[0]) / GRID_CELL).floor().max(0.0) as usize).min(gw - 1);
            let cy = (((y - b[1]) / GRID_CELL).floor().max(0.0) as usize).min(gh - 1);
            (cx, cy)
        };
        let centre = |s: &Shape| match s {
            Shape::Box(o) => (o.x, o.y),
            Shape::Disc(d) => (d.x, d.y),
        };
        self.grid_start.iter_mut().for_each(|c| *c = 0);
        self.grid_cell_of.clear();
        for body in &self.bodies {
            let (x, y) = centre(&body.2);
            let (cx, cy) = cell(x, y);
            let k = cy * gw + cx;
            self.grid_cell_of.push(k as u32);
            self.grid_start[k + 1] += 1;
        }
        for k in 0..gw * gh {
            self.grid_start[k + 1] += self.grid_start[k];
        }
        self.grid_items.clear();
        self.grid_items.resize(self.bodies.len(), 0);
        let mut fill = self.grid_start.clone();
        for (i, &k) in self.grid_cell_of.iter().enumerate() {
            self.grid_items[fill[k as usize] as usize] = i as u32;
            fill[k as usize] += 1;
        }
        for (i, body) in self.bodies.iter().enumerate() {
            // Parked cars come last: their pairs are found from the moving side.
            if body.1 == ObjectKind::Static {
                break;
            }
            let (x, y) = centre(&body.2);
            let (cx, cy) = cell(x, y);
            for ny in cy.saturating_sub(1)..=(cy + 1).min(gh - 1) {
                for nx in cx.saturating_sub(1)..=(cx + 1).min(gw - 1) {
                    let k = ny * gw + nx;
                    for &j in &self.grid_items
                        [self.grid_start[k] as usize..self.grid_start[k + 1] as usize]
                    {
                        let j = j as usize;
                        if j <= i {
                            continue;
                        }
                        let other = &self.bodies[j];
                        // Pedestrians pass each other and step around parked cars (not
                        // simulated); parked cars never touch each other.
                        let kinds = (body.1, other.1);
                        if matches!(
                            kinds,
                            (ObjectKind::Pedestrian, ObjectKind::Pedestrian)
                                | (ObjectKind::Pedestrian, ObjectKind::Static)
                                | (ObjectKind::Static, ObjectKind::Pedestrian)
                                | (ObjectKind::Static, ObjectKind::Static)
                        ) {
                            continue;
                        }
                        if body.2.overlaps(&other.2) {
                            self.contacts.touch(body.0, other.0);
                        }
                    }
                }
            }
        }
        let bodies = &self.bodies;
        let kind_of = |id: u32| {
            bodies
                .iter()
                .find(|b| b.0 == id)
                .map_or(ObjectKind::Static, |b| b.1)
        };
        let (t, ego_pos) = (
            self.t,
            self.ego
                .as_ref()
                .map(|e| (e.vehicle.state.x, e.vehicle.state.y)),
        );
        let stats = &mut self.stats;
        let log = &mut self.contact_log;
        self.contacts.finish_step(|a, b| {
            if a == EGO_ID {
                let kind = kind_of(b);
                let (x, y) = ego_pos.unwrap_or((0.0, 0.0));
                events.push(Infraction {
                    other: Some(OtherActor { id: b, kind }),
                    ..Infraction::new(InfractionKind::collision_with(kind), t, x, y)
                });
            } else {
                let (ka, kb) = (kind_of(a), kind_of(b));
                if log.len() < CONTACT_LOG_LEN {
                    log.push((t, a, b));
                }
                if ka != ObjectKind::Pedestrian && kb != ObjectKind::Pedestrian {
                    stats.npc_collisions += 1;
                } else {
                    stats.npc_pedestrian_collisions += 1;
                }
            }
        });
    }
}

/// Whether no one but `me` occupies `lanes` ahead of distance `s` on the first of them.
fn clear_ahead(occ: &[Occ], start: &[u32], lanes: &[LaneIx], s: f64, me: u32) -> bool {
    lanes.iter().enumerate().all(|(k, &lane)| {
        let slice = &occ[start[lane as usize] as usize..start[lane as usize + 1] as usize];
        slice.iter().all(|o| o.who == me || (k == 0 && o.s <= s))
    })
}

fn ego_obb(v: &Vehicle) -> Obb {
    let s = &v.state;
    Obb::new(s.x, s.y, s.yaw, v.params.length, v.params.width)
}

/// The run of junction lanes starting at `path[first]` and the exit lane after it.
fn junction_run_of(
    roads: &Roads,
    path: &[LaneIx],
    first: usize,
) -> ([LaneIx; MAX_RUN], usize, LaneIx) {
    let mut run = [NONE; MAX_RUN];
    let mut n = 0;
    let mut exit = NONE;
    for &lane in &path[first..] {
        if roads.lanes[lane as usize].junction.is_some() {
            if n < MAX_RUN {
                run[n] = lane;
                n += 1;
            }
        } else {
            exit = lane;
            break;
        }
    }
    (run, n, exit)
}

/// The first junction lane on a path that `held` does not contain, and the distance from the
/// vehicle's centre (at `s` on `path[0]`) to its start.
fn next_unheld_junction(
    roads: &Roads,
    path: &[LaneIx],
    s: f64,
    held: &[LaneIx],
) -> Option<(usize, f64)> {
    let mut base = -s;
    for (k, &lane) in path.iter().enumerate() {
        if roads.lanes[lane as usize].junction.is_some() && !held.contains(&lane) {
            return Some((k, base));
        }
        base += roads.lanes[lane as usize].length;
    }
    None
}

/// The next junction entry ahead (a junction lane after an ordinary one) and its distance.
fn next_entry(roads: &Roads, path: &[LaneIx], s: f64) -> Option<(usize, f64)> {
    let mut base = -s;
    for (k, &lane) in path.iter().enumerate() {
        if k > 0
            && roads.lanes[lane as usize].junction.is_some()
            && roads.lanes[path[k - 1] as usize].junction.is_none()
        {
            return Some((k, base));
        }
        base += roads.lanes[lane as usize].length;
    }
    None
}

/// The ego route's next junction lane within 40 m after `progress`, and the distance to it.
fn ego_next_junction(roads: &Roads, route: &Route, progress: usize) -> Option<(LaneIx, f64)> {
    let start = route.points.get(progress)?;
    for p in &route.points[progress..] {
        let d = p.dist - start.dist;
        if d > 40.0 {
            return None;
        }
        let ix = roads.index_of(p.lane)?;
        if roads.lanes[ix as usize].junction.is_some() {
            if d < 0.5 {
                return None;
            }
            return Some((ix, d));
        }
    }
    None
}

/// The run of junction lanes on the ego's route ahead and the exit lane after it.
fn ego_junction_run(
    roads: &Roads,
    route: &Route,
    progress: usize,
) -> ([LaneIx; MAX_RUN], usize, LaneIx) {
    let mut run = [NONE; MAX_RUN];
    let mut n = 0;
    let mut exit = NONE;
    let mut started = false;
    for p in route.points.iter().skip(progress) {
        let Some(ix) = roads.index_of(p.lane) else {
            continue;
        };
        if roads.lanes[ix as usize].junction.is_some() {
            started = true;
            if !run[..n].contains(&ix) && n < MAX_RUN {
                run[n] = ix;
                n += 1;
            }
        } else if started {
            exit = ix;
            break;
        }
    }
    (run, n, exit)
}

/// Whether every lane in `held` appears on the route only before `progress`.
fn route_passed(roads: &Roads, route: &Route, progress: usize, held: &[LaneIx]) -> bool {
    route
        .points
        .iter()
        .skip(progress)
        .take(30)
        .all(|p| roads.index_of(p.lane).is_none_or(|ix| !held.contains(&ix)))
}
