//! The simulated world: the ego on its dynamic model, NPC vehicles on a rule-based autopilot,
//! pedestrians, traffic lights, collisions and infractions, stepped at [`crate::DT`].
//!
//! Each subsystem keeps its own state in the crate's `mechanics` modules (lights, lane
//! occupancy, junction manager, NPC driving, walking, the ego, contacts); [`World::step`] runs
//! them as a fixed sequence of stages that borrow only what they read or update, and their
//! events reach the world's recorder through one handler trait. The read-only queries live in
//! `world/queries.rs`.
//!
//! # NPC vehicles
//! NPCs use a **path-constrained kinematic model**: each drives along the centrelines of a
//! planned sequence of lanes (its current lane and the next few, chosen at random among the
//! successors: random turns at junctions), its position the centreline point at its distance
//! `s` plus a lateral offset that is non-zero only during a lane change (it decays exponentially,
//! τ = 0.9 s). Speed follows the Intelligent Driver Model (IDM) towards a per-vehicle desired
//! speed (the scenario's `npc_speed` × 0.85–1.1, capped by the curvature of the lanes ahead at
//! 2 m/s² lateral), with the leader being the nearest vehicle (NPC or ego) on the planned lanes
//! ahead — the ego counts as on every lane its box covers — or a vehicle that has just turned off
//! into another successor of its lane with its rear still over it, or the vehicle ahead by
//! distance to the merge on another junction lane merging with its own, or a pedestrian on the
//! road whose remaining way across it (to the kerb it walks to) meets the path, or a stop line.
//! * **Lights**: a red light, or a yellow one that can still be stopped for at 3.5 m/s², makes
//!   the stop line (the start of the junction lane) a standing obstacle.
//! * **Junctions**: before entering, a vehicle requests its junction lanes; a request is granted
//!   when no conflicting lane (see [`crate::roads`]) is held by another vehicle or covered by the
//!   ego, no earlier-made conflicting request is still waiting (first come, first served), and
//!   the exit lane has room for it (no blocking the box: the ego's requests too, until its box
//!   is in the junction). A held lane stops keeping out a conflicting one once its holder's rear
//!   is past the zone where the two conflict (an NPC that stopped just past a crossing, its front
//!   at the next junction's line, held every crossing lane before); an NPC may enter a lane that
//!   merges with a held one behind the holder (a zip merge) and follows it there, and it does not
//!   ask for the junction after the merge before the vehicle ahead of it there has. Lanes held by
//!   vehicles queued behind the ego do not keep the ego out. A request kept out only by earlier
//!   waiting requests defers to them for 15 s, then goes: those may wait for someone who waits
//!   for it. Until granted, the stop line is an obstacle. Lanes are released once the vehicle
//!   has left them (the ego: once the middle of its rear is off them and its route has passed
//!   them, each lane as it goes). An NPC that stops for a light at a junction it holds gives back
//!   that run and every later one. This is what keeps NPCs from colliding inside junctions, and
//!   traffic from locking up (`tarmac bench liveness`).
//! * **Lane changes**: on lanes with a same-direction neighbour whose marking allows it, at a
//!   rate of about one per minute per vehicle, when the target lane has a gap (12 m behind the
//!   vehicle's projection, 10 m + 1 s ahead) and room to finish. On a lane drop (a lane that
//!   ends beside one that goes on, [`crate::roads::Lane::drop_end`]) the change is tried every
//!   step, at any speed, and the point where the lane narrows into its neighbour is a standing
//!   obstacle until it has changed.
//! * **Despawn/respawn**: an NPC reaching a dead end reappears at a random free place on a lane
//!   outside junctions at least 50 m from the ego, so the density holds.
//!
//! * **Stop signs**: the stop line is an obstacle until the vehicle has stood still within 4 m
//!   of it; then it asks the junction manager like everyone else.
//!
//! # Parked cars
//! Static obstacles on parking lanes and shoulders wide enough that a car there stays off the
//! driving lanes (see [`crate::roads::Roads::parking_spots`]). Hitting one is Leaderboard 1.0's
//! `collisions_layout`. Pedestrians never plan a crossing whose straight way passes within
//! 0.2 m of one (they cross elsewhere); pedestrian–parked-car contacts are not simulated.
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
//! # Levels
//! The plan is 2-D, but bridges cross roads (Town03, Town04, Town05): every actor carries the
//! height of the lane or sidewalk it is on (from the map's elevation profiles; the ego follows
//! its height from lane to lane), and actors whose heights differ by more than
//! [`tarmac_map::LEVEL_SEPARATION`] neither touch, nor wait for, nor see each other: contacts,
//! NPCs' leaders and pedestrians, pedestrians' gaps, the ego's lanes under the box, the
//! expert's obstacles, the radar and the rendered view all keep to one level.
//!
//! # Determinism
//! One `ChaCha8` RNG per world, seeded from the seed, drawn in a fixed order (NPCs by index, then
//! pedestrians by index); no hash maps; NPC accelerations are computed from the state at the
//! start of the step before anyone moves, so the update is order-independent. The step is
//! single-threaded: parallelism across worlds (one per thread) cannot change a world's results.

use std::sync::Arc;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tarmac_route::Route;

use crate::collision::{Disc, Obb};
use crate::control::{Control, ControlWarning};
use crate::mechanics::StepCtx;
use crate::mechanics::contacts::Contacts;
use crate::mechanics::driving::Driving;
use crate::mechanics::ego::{Ego, EgoStep};
use crate::mechanics::intersections::Intersections;
use crate::mechanics::occupancy::Occupancy;
use crate::mechanics::signals::Signals;
use crate::mechanics::walking::{Traffic, Walking};
use crate::roads::Roads;
use crate::scenario::{Scenario, ScenarioError};
use crate::scoring::{Infraction, RouteEnd};
use recorder::Recorder;

mod queries;
mod recorder;
mod why;

pub use why::{BlockHow, Blocker, Cause, NotAsking, WaitChain, Why};

/// The ego's actor id.
pub const EGO_ID: u32 = 0;
/// How many non-ego contacts [`World::npc_contacts`] keeps.
pub const CONTACT_LOG_LEN: usize = 1000;

/// The ego's observable state `s_ego = (x, y, yaw, v)` (SPEC §1).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EgoState {
    /// Centre of gravity x (m).
    pub x: f64,
    /// Centre of gravity y (m).
    pub y: f64,
    /// Heading (rad).
    pub yaw: f64,
    /// Speed (m/s), negative while the ego reverses ([`crate::Control::reverse`]).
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
    /// Height (m): on another level than the ego's (see [`World::on_ego_level`]), it is on a
    /// bridge above or a road below.
    pub z: f64,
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
    /// Height (m), as [`VehicleView::z`].
    pub z: f64,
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

/// The simulated world (see the module docs): the subsystems' states and what they share.
#[derive(Debug, Clone)]
pub struct World {
    roads: Arc<Roads>,
    scenario: Scenario,
    rng: ChaCha8Rng,
    t: f64,
    steps: u64,
    signals: Signals,
    occupancy: Occupancy,
    intersections: Intersections,
    driving: Driving,
    walking: Walking,
    ego: Option<Ego>,
    contacts: Contacts,
    recorder: Recorder,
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
        let mut signals = Signals::new(&roads, scenario.lights, &mut rng);
        let mut driving = Driving::new(&roads);
        let ego = match route {
            None => None,
            Some(route) => Some(Ego::new(&roads, scenario, route)?),
        };
        let mut contacts = Contacts::new(&roads);
        signals.update(&roads, 0.0);
        // Draw order: NPCs (each its manners, then its place), pedestrians, parked cars.
        let ego_pos = ego.as_ref().map(Ego::position);
        let n_vehicles = scenario.vehicle_count(roads.lane_km);
        driving.spawn(&roads, scenario, n_vehicles, ego_pos, &mut rng);
        let n_peds = if roads.sidewalks.is_empty() {
            0
        } else {
            scenario.pedestrian_count(roads.lane_km)
        };
        let mut walking = Walking::default();
        let first_ped = 1 + n_vehicles as u32;
        walking.spawn(
            &roads,
            scenario.jaywalk_probability,
            first_ped,
            n_peds,
            &mut rng,
        );
        let first_parked = 1 + (n_vehicles + n_peds) as u32;
        contacts.park(&roads, scenario, ego_pos, first_parked, &mut rng);
        let mut occupancy = Occupancy::new(n_lanes);
        occupancy.rebuild(&driving.npcs, ego.as_ref());
        contacts.rebuild_bodies(ego.as_ref(), &driving.npcs, &walking.peds);
        Ok(World {
            roads,
            scenario: scenario.clone(),
            rng,
            t: 0.0,
            steps: 0,
            signals,
            occupancy,
            intersections: Intersections::new(n_lanes),
            driving,
            walking,
            ego,
            contacts,
            recorder: Recorder::default(),
        })
    }

    /// Advances the world by [`crate::DT`]; the ego (if any) applies `control`. The stages run
    /// in a fixed order, each over the state the earlier ones left: lights, lane occupancy,
    /// junction requests, NPC accelerations (all from the state at the start of the step), NPC
    /// motion, the ego, pedestrians, then time and contacts.
    pub fn step(&mut self, control: Control) -> StepResult {
        self.recorder.begin_step();
        self.signals.update(&self.roads, self.t);
        self.occupancy
            .rebuild(&self.driving.npcs, self.ego.as_ref());
        let ctx = StepCtx {
            roads: &self.roads,
            t: self.t,
            steps: self.steps,
            lights: self.signals.states(),
        };
        self.intersections.process_requests(
            &ctx,
            &self.occupancy,
            &mut self.driving.npcs,
            &self.driving.holds,
            self.ego.as_mut(),
        );
        self.driving
            .accelerate(&ctx, &self.occupancy, self.walking.on_road());
        self.driving.advance(
            &ctx,
            &self.occupancy,
            &mut self.intersections,
            self.ego.as_ref().map(Ego::position),
            &mut self.rng,
            &mut self.recorder,
        );
        let ego = match self.ego.as_mut() {
            Some(e) => e.step(&ctx, control, &mut self.intersections, &mut self.recorder),
            None => EgoStep::default(),
        };
        let traffic = Traffic {
            npcs: &self.driving.npcs,
            ego: self.ego.as_ref().map(|e| &e.vehicle),
            ego_z: self.ego.as_ref().map_or(0.0, |e| e.z),
            parked: &self.contacts.parked,
        };
        self.walking
            .step(&ctx, traffic, &mut self.rng, &mut self.recorder);
        self.t += crate::DT;
        self.steps += 1;
        self.contacts.detect(
            &self.roads,
            self.t,
            self.ego.as_ref(),
            &self.driving.npcs,
            &self.walking.peds,
            &mut self.recorder,
        );
        StepResult {
            t: self.t,
            ego: self.ego_state(),
            warning: ego.warning,
            events: self.recorder.take_step_events(),
            outside_route_lanes: ego.outside_route_lanes,
            route_end: ego.route_end,
        }
    }
}
