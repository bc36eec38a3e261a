//! Read-only queries of the world: time, the ego and its route, the actors as the renderer
//! and sensors see them, lights, infractions and counters, the radar, the score and the state
//! hash.

use std::sync::Arc;

use tarmac_route::Route;

use super::{EGO_ID, EgoState, PedestrianView, TrafficStats, VehicleView, World};
use crate::collision::{Disc, Obb};
use crate::dynamics::{Vehicle, VehicleState};
use crate::hash::Fnv1a;
use crate::lights::LightState;
use crate::mechanics::PED_RADIUS;
use crate::mechanics::ego::ego_obb;
use crate::mechanics::walking::PedMode;
use crate::radar::RadarConfig;
use crate::roads::{LaneIx, Roads, pose_on, same_level};
use crate::scenario::Scenario;
use crate::scoring::{Infraction, RouteEnd, RouteMonitor, RouteScore, score_route};

impl World {
    /// The road view the world runs on.
    pub fn roads(&self) -> &Arc<Roads> {
        &self.roads
    }

    /// The scenario.
    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    /// Simulation time (s).
    pub fn time(&self) -> f64 {
        self.t
    }

    /// Steps taken.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// The ego's observable state (`None` without ego).
    pub fn ego_state(&self) -> Option<EgoState> {
        self.ego.as_ref().map(|e| {
            let s = &e.vehicle.state;
            EgoState {
                x: s.x,
                y: s.y,
                yaw: s.yaw,
                v: s.signed_speed(),
            }
        })
    }

    /// The ego's full dynamic state.
    pub fn ego_vehicle(&self) -> Option<&Vehicle> {
        self.ego.as_ref().map(|e| &e.vehicle)
    }

    /// The ego's box.
    pub fn ego_box(&self) -> Option<Obb> {
        self.ego.as_ref().map(|e| ego_obb(&e.vehicle))
    }

    /// The ego's route.
    pub fn route(&self) -> Option<&Arc<Route>> {
        self.ego.as_ref().and_then(|e| e.route.as_ref())
    }

    /// The index of the route point the ego has reached (its progress along the route).
    pub fn ego_route_progress(&self) -> Option<usize> {
        self.ego.as_ref().map(|e| e.progress)
    }

    /// The ego's route monitor (completion, outside distance, timeout).
    pub fn monitor(&self) -> Option<&RouteMonitor> {
        self.ego.as_ref().and_then(|e| e.monitor.as_ref())
    }

    /// How the route ended, once it has.
    pub fn route_end(&self) -> Option<RouteEnd> {
        self.ego.as_ref().and_then(|e| e.ended)
    }

    /// Every infraction so far.
    pub fn infractions(&self) -> &[Infraction] {
        &self.recorder.infractions
    }

    /// Traffic counters.
    pub fn stats(&self) -> TrafficStats {
        self.recorder.stats
    }

    /// Contacts begun between actors other than the ego, `(t, id_a, id_b)` with `id_a < id_b`
    /// (the first [`CONTACT_LOG_LEN`](crate::world::CONTACT_LOG_LEN)), for checking the traffic's own safety.
    pub fn npc_contacts(&self) -> &[(f64, u32, u32)] {
        &self.recorder.contact_log
    }

    /// NPC vehicles (active ones).
    pub fn vehicles(&self) -> impl Iterator<Item = VehicleView> + '_ {
        self.driving
            .npcs
            .iter()
            .filter(|n| n.active)
            .map(|n| VehicleView {
                id: n.id,
                obb: Obb::new(n.x, n.y, n.yaw, n.length, n.width),
                speed: n.v,
                z: n.z,
            })
    }

    /// NPC `id`'s box once it has driven `dist` m further along its planned lanes (on its
    /// lane's centreline: a lane change's offset is left out), `None` for no active NPC `id`
    /// or beyond its planned lanes: privileged prediction, for the expert.
    pub fn vehicle_box_ahead(&self, id: u32, dist: f64) -> Option<Obb> {
        let n = self.driving.npcs.iter().find(|n| n.id == id && n.active)?;
        let mut s = n.s + dist.max(0.0);
        for (k, &lane) in n.path[..n.n_path].iter().enumerate() {
            let l = &self.roads.lanes[lane as usize];
            if s <= l.length {
                // On its own lane, ahead of where it is: its cursor is the hint.
                let mut cursor = if k == 0 { n.cursor } else { 0 };
                let (x, y, yaw) = pose_on(&l.points, s, &mut cursor);
                return Some(Obb::new(x, y, yaw, n.length, n.width));
            }
            s -= l.length;
        }
        None
    }

    /// Static obstacles (parked cars, standing: speed 0).
    pub fn static_obstacles(&self) -> impl Iterator<Item = VehicleView> + '_ {
        let c = &self.contacts;
        c.parked
            .iter()
            .zip(&c.parked_z)
            .enumerate()
            .map(|(k, (o, &z))| VehicleView {
                id: c.parked_first_id + k as u32,
                obb: *o,
                speed: 0.0,
                z,
            })
    }

    /// The height (m) of the ego's level (`None` without ego).
    pub fn ego_height(&self) -> Option<f64> {
        self.ego.as_ref().map(|e| e.z)
    }

    /// Whether height `z` is on the ego's level: what is not (a bridge above, a road below)
    /// neither meets the ego nor shows in its view. `true` without ego.
    pub fn on_ego_level(&self, z: f64) -> bool {
        self.ego_height().is_none_or(|e| same_level(e, z))
    }

    /// Pedestrians.
    pub fn pedestrians(&self) -> impl Iterator<Item = PedestrianView> + '_ {
        self.walking.peds.iter().map(|p| PedestrianView {
            id: p.id,
            disc: Disc {
                x: p.x,
                y: p.y,
                radius: PED_RADIUS,
            },
            yaw: p.yaw,
            speed: if p.mode == PedMode::Wait {
                0.0
            } else {
                p.speed
            },
            on_road: p.mode == PedMode::Cross || p.on_road,
            z: p.z,
        })
    }

    /// Every light with its current state.
    pub fn lights(&self) -> impl Iterator<Item = (&crate::roads::Light, LightState)> + '_ {
        self.roads
            .lights
            .iter()
            .zip(self.signals.states().iter().copied())
    }

    /// The light governing entry into junction lane `lane`, if any.
    pub fn lane_light(&self, lane: LaneIx) -> Option<LightState> {
        self.roads.lanes[lane as usize]
            .light
            .map(|l| self.signals.states()[l as usize])
    }

    /// Whether the world currently lets the ego into junction lane `lane` (a driving-lane
    /// index): the ego holds a reservation for it. Privileged information for the expert.
    pub fn ego_may_enter(&self, lane: LaneIx) -> bool {
        self.ego
            .as_ref()
            .is_some_and(|e| e.held[..e.n_held].contains(&lane))
    }

    /// Radar readings of the ego (see [`crate::radar`]) into `out`; zeros without ego.
    pub fn radar(&self, config: &RadarConfig, out: &mut [f64]) {
        out.iter_mut().for_each(|v| *v = 0.0);
        if let Some(ego) = self.ego_box() {
            config.read(
                &ego,
                self.contacts
                    .bodies()
                    .iter()
                    .filter(|b| b.0 != EGO_ID && self.on_ego_level(b.3))
                    .map(|b| &b.2),
                out,
            );
        }
    }

    /// Every infraction so far plus the outside-route-lanes summary of now: what the route is
    /// scored on, and what a result file lists.
    pub fn scored_infractions(&self) -> Option<Vec<Infraction>> {
        let ego = self.ego.as_ref()?;
        let monitor = ego.monitor.as_ref()?;
        let mut infractions = self.recorder.infractions.clone();
        let s = &ego.vehicle.state;
        if let Some(e) = monitor.outside_lanes_event(self.t, s.x, s.y) {
            infractions.push(e);
        }
        Some(infractions)
    }

    /// Scores the route so far (Leaderboard 1.0), including the outside-route-lanes summary.
    pub fn score(&self) -> Option<RouteScore> {
        let monitor = self.ego.as_ref()?.monitor.as_ref()?;
        let infractions = self.scored_infractions()?;
        Some(score_route(
            monitor.completion(),
            monitor.completed(),
            &infractions,
            monitor.length(),
        ))
    }

    /// A hash of the whole dynamic state (ego, NPCs, pedestrians, lights, time), bit-exact.
    pub fn state_hash(&self) -> u64 {
        let mut h = Fnv1a::new();
        h.f64(self.t);
        if let Some(e) = &self.ego {
            let s: &VehicleState = &e.vehicle.state;
            for v in [
                s.x,
                s.y,
                s.yaw,
                s.vx,
                s.vy,
                s.yaw_rate,
                s.steer_angle,
                s.throttle,
                s.brake,
            ] {
                h.f64(v);
            }
        }
        for n in &self.driving.npcs {
            h.u64(u64::from(n.id) | (u64::from(n.path[0]) << 32));
            for v in [n.s, n.v, n.x, n.y, n.yaw, n.lat] {
                h.f64(v);
            }
        }
        for p in &self.walking.peds {
            for v in [p.x, p.y, p.s] {
                h.f64(v);
            }
        }
        for l in self.signals.states() {
            h.u64(*l as u64);
        }
        h.finish()
    }
}
