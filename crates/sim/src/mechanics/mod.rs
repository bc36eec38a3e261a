//! The world's subsystems, one state struct per file, in the manner of A/B Street's `sim`
//! mechanics and rapier's pipelines: the traffic lights ([`signals`]), the lane occupancy lists
//! ([`occupancy`]), the junction manager ([`intersections`]), the NPC autopilot ([`driving`]),
//! pedestrians ([`walking`]), the ego and its monitoring ([`ego`], with Leaderboard 1.0's
//! outside-route-lanes test in [`outside_lanes`]) and collision detection ([`contacts`]).
//!
//! No subsystem sees the whole world: each stage of [`crate::world::World::step`] hands it the
//! shared read-only [`StepCtx`], borrows of exactly the other subsystems' state it reads or
//! updates, and an [`EventHandler`] for what it reports.

pub(crate) mod contacts;
pub(crate) mod driving;
pub(crate) mod ego;
pub(crate) mod intersections;
pub(crate) mod occupancy;
pub(crate) mod outside_lanes;
pub(crate) mod signals;
pub(crate) mod walking;

use crate::collision::ObjectKind;
use crate::lights::LightState;
use crate::roads::{LaneIx, Roads};
use crate::scoring::Infraction;

/// "No lane" / "no actor" in fixed-size lane arrays.
pub(crate) const NONE: u32 = u32::MAX;
/// Marker for the ego in lane occupancy lists and junction requests.
pub(crate) const EGO_SLOT: u32 = u32::MAX - 1;
/// Most junction lanes one vehicle reserves (Town03's widest junction paths chain 11 lanes).
pub(crate) const MAX_RUN: usize = 16;
/// A pedestrian's collision radius (m).
pub(crate) const PED_RADIUS: f64 = 0.3;

/// A fixed-size run of lane indices (junction lanes reserved or to reserve).
pub(crate) type LaneRun = [LaneIx; MAX_RUN];

/// What every stage of one step reads: the roads, the time at the start of the step, the steps
/// taken before it and the light states of this step.
#[derive(Debug, Clone, Copy)]
pub(crate) struct StepCtx<'a> {
    /// The road view.
    pub roads: &'a Roads,
    /// Simulation time at the start of the step (s).
    pub t: f64,
    /// Steps taken before this one.
    pub steps: u64,
    /// The state of every light (index into `roads.lights`), updated at the start of the step.
    pub lights: &'a [LightState],
}

/// Receives what the subsystems report during a step, in the order it happens, so that stages
/// return plain results instead of threading vectors and closures through each other.
pub(crate) trait EventHandler {
    /// An infraction of the ego (collision begun, red light, stop sign, route end).
    fn on_infraction(&mut self, infraction: Infraction);
    /// A contact begun at time `t` between actors `a < b` other than the ego, of kinds `kinds`.
    fn on_npc_contact(&mut self, t: f64, a: u32, b: u32, kinds: (ObjectKind, ObjectKind));
    /// An NPC reached a dead end and is respawned.
    fn on_respawn(&mut self);
    /// An NPC started a lane change.
    fn on_lane_change(&mut self);
    /// A pedestrian started crossing a road.
    fn on_crossing(&mut self);
    /// An NPC has stood still for `seconds` so far.
    fn on_npc_still(&mut self, seconds: f64);
}
