//! Why a vehicle moves as it does: the obstacle its speed answers to, and, for a vehicle held at
//! a junction, who keeps it out. The explainer (`tarmac explain`) follows these from the ego to
//! the end of the chain or round a wait-for cycle. Read-only: nothing here changes the world or
//! its state hash.

use super::{EGO_ID, World};
use crate::expert::{EgoHold, ego_hold};
use crate::lights::LightState;
use crate::mechanics::EGO_SLOT;
use crate::mechanics::driving::{HoldCause, StopWhy};
use crate::mechanics::intersections::{Blocking, EgoNotAsking};
use crate::roads::LaneIx;

/// What a vehicle's speed answers to at the current step.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Cause {
    /// Nothing within its look-ahead.
    Free,
    /// The vehicle (or parked car) ahead, by actor id.
    Vehicle {
        /// Its actor id (0: the ego).
        id: u32,
    },
    /// A pedestrian near its path (by actor id where known).
    Pedestrian {
        /// Its actor id; `None` for an NPC, which reacts to any pedestrian on the road.
        id: Option<u32>,
    },
    /// A light that says stop at the line ahead.
    Light {
        /// The light's id (`"<junction>/<road>"`).
        light: String,
        /// Its state.
        state: LightState,
        /// Seconds until it changes, and to what (`None`: it never does).
        changes_in_s: Option<f64>,
        /// The state it changes to.
        next: Option<LightState>,
    },
    /// A stop sign's line not yet stopped at.
    StopSign,
    /// The end of a lane that narrows into its neighbour: it waits for a gap there.
    LaneEnds {
        /// The lane (`road R lane L`, OpenDRIVE ids).
        lane: String,
    },
    /// The junction manager has not granted the junction lane ahead.
    Junction {
        /// The junction lane (`road R lane L`, OpenDRIVE ids).
        lane: String,
        /// Whether the vehicle is asking now (near enough, first of its queue, no light or
        /// sign making it stop).
        asking: bool,
        /// For the ego not asking: why not.
        not_asking: Option<NotAsking>,
        /// The vehicle ahead of it before the junction, whom only the first of a queue lets
        /// ask (actor id).
        queue_ahead: Option<u32>,
        /// Who keeps it out, by the grant rules.
        blockers: Vec<Blocker>,
    },
}

/// Why the ego does not ask the junction manager for the junction ahead.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum NotAsking {
    /// It holds another junction run and asks for one at a time.
    HoldsRun {
        /// The lanes it holds (`road R lane L`).
        lanes: Vec<String>,
    },
    /// Its route has no junction lane within 40 m.
    NoJunctionAhead,
    /// The junction is beyond its asking distance (braking distance plus 12 m).
    TooFar {
        /// How far ahead the junction is (m).
        distance_m: f64,
    },
    /// The junction's light is red.
    RedLight,
    /// A vehicle is ahead of it before the junction (`queue_ahead`).
    QueueAhead,
}

/// How a [`Blocker`] keeps a vehicle out of its junction run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum BlockHow {
    /// It holds a conflicting junction lane.
    Holds,
    /// Its earlier waiting request wants a conflicting lane.
    AskedFirst,
    /// Its box (the ego's) covers a conflicting lane.
    Covers,
    /// It stands at, or has claimed, the start of the run's exit lane.
    ExitFull,
}

/// A vehicle keeping another out of its junction run.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Blocker {
    /// Its actor id (0: the ego).
    pub id: u32,
    /// How.
    pub how: BlockHow,
    /// The lane concerned (`road R lane L`, OpenDRIVE ids).
    pub lane: String,
}

/// One vehicle's state and what its speed answers to.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Why {
    /// Actor id (0: the ego).
    pub id: u32,
    /// Position (m) and heading (rad).
    pub pose: [f64; 3],
    /// Speed (m/s).
    pub speed: f64,
    /// Seconds it has stood still (NPCs; `None` for the ego).
    pub still_s: Option<f64>,
    /// Gap to the obstacle (m; `None` when free).
    pub gap_m: Option<f64>,
    /// The obstacle.
    pub cause: Cause,
}

/// The chain of [`Why`]s from a vehicle through the vehicles it waits for.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct WaitChain {
    /// The vehicles in order: the first is the one asked about, each next one the vehicle the
    /// previous waits for (its leader, or the first blocker of its junction run).
    pub links: Vec<Why>,
    /// Set when the chain comes back to a vehicle already in it: the ids of the wait-for cycle.
    pub cycle: Option<Vec<u32>>,
}

impl World {
    /// Actor id of an occupancy / request slot.
    fn slot_id(&self, slot: u32) -> u32 {
        if slot == EGO_SLOT {
            EGO_ID
        } else {
            self.driving.npcs[slot as usize].id
        }
    }

    /// `road R lane L` in the map's OpenDRIVE ids.
    fn lane_name(&self, lane: LaneIx) -> String {
        let r = self
            .roads
            .net
            .lane(self.roads.lanes[lane as usize].id)
            .lane_ref;
        let road = self
            .roads
            .net
            .roads()
            .get(r.road)
            .map_or("?", |x| x.id.as_str());
        format!("road {road} lane {}", r.lane)
    }

    fn light_cause(&self, light: usize) -> Cause {
        let state = self.signals.states()[light];
        let next = self.signals.next_change(&self.roads, light, self.t);
        Cause::Light {
            light: self.roads.lights[light].id.clone(),
            state,
            changes_in_s: next.map(|n| n.0),
            next: next.map(|n| n.1),
        }
    }

    fn junction_cause(&self, slot: u32, lane: LaneIx) -> Cause {
        let h = self.intersections.holdup(
            (&self.roads, self.signals.states(), self.t),
            &self.occupancy,
            &self.driving.npcs,
            self.ego.as_ref(),
            slot,
        );
        let not_asking = h.not_asking.filter(|_| !h.asking).map(|n| match n {
            EgoNotAsking::HoldsRun => NotAsking::HoldsRun {
                lanes: self.ego.as_ref().map_or_else(Vec::new, |e| {
                    e.held[..e.n_held]
                        .iter()
                        .map(|&l| self.lane_name(l))
                        .collect()
                }),
            },
            EgoNotAsking::NoJunctionAhead => NotAsking::NoJunctionAhead,
            EgoNotAsking::TooFar(distance_m) => NotAsking::TooFar { distance_m },
            EgoNotAsking::RedLight => NotAsking::RedLight,
            EgoNotAsking::QueueAhead(_) => NotAsking::QueueAhead,
        });
        Cause::Junction {
            lane: self.lane_name(lane),
            asking: h.asking,
            not_asking,
            queue_ahead: h.queue_ahead.map(|who| self.slot_id(who)),
            blockers: h
                .blockers
                .into_iter()
                .map(|(who, how)| {
                    let (how, lane) = match how {
                        Blocking::Holds(l) => (BlockHow::Holds, l),
                        Blocking::AskedFirst(l) => (BlockHow::AskedFirst, l),
                        Blocking::Covers(l) => (BlockHow::Covers, l),
                        Blocking::ExitFull(l) => (BlockHow::ExitFull, l),
                    };
                    Blocker {
                        id: self.slot_id(who),
                        how,
                        lane: self.lane_name(lane),
                    }
                })
                .collect(),
        }
    }

    /// Why actor `id` (the ego, 0, or an active NPC) moves as it does now; `None` for any other
    /// id. The ego's answer is what the privileged expert would slow or stop for at its place
    /// ([`ego_hold`]), whichever agent drives it.
    pub fn why(&self, id: u32) -> Option<Why> {
        if id == EGO_ID {
            let ego = self.ego_state()?;
            let hold = ego_hold(self);
            let cause = match hold.map(|h| h.2) {
                None => Cause::Free,
                Some(EgoHold::Vehicle(id)) => Cause::Vehicle { id },
                Some(EgoHold::Pedestrian(id)) => Cause::Pedestrian { id: Some(id) },
                Some(EgoHold::Light(light)) => self.light_cause(light),
                Some(EgoHold::StopSign(_)) => Cause::StopSign,
                Some(EgoHold::Junction {
                    lane,
                    light,
                    granted,
                }) => match self.roads.lanes[lane as usize].light {
                    Some(l) if light.is_some_and(LightState::is_stop) || granted => {
                        self.light_cause(l as usize)
                    }
                    _ => self.junction_cause(EGO_SLOT, lane),
                },
            };
            return Some(Why {
                id,
                pose: [ego.x, ego.y, ego.yaw],
                speed: ego.v,
                still_s: None,
                gap_m: hold.map(|h| h.0),
                cause,
            });
        }
        let i = self
            .driving
            .npcs
            .iter()
            .position(|n| n.id == id && n.active)?;
        let n = &self.driving.npcs[i];
        let (gap, hold) = self.driving.holds[i];
        let cause = match hold {
            HoldCause::Free => Cause::Free,
            HoldCause::Vehicle(slot) => Cause::Vehicle {
                id: self.slot_id(slot),
            },
            HoldCause::Pedestrian => Cause::Pedestrian { id: None },
            HoldCause::StopLine(lane, StopWhy::Light) => {
                match self.roads.lanes[lane as usize].light {
                    Some(l) => self.light_cause(l as usize),
                    None => Cause::Free,
                }
            }
            HoldCause::StopLine(_, StopWhy::StopSign) => Cause::StopSign,
            HoldCause::LaneEnds(lane) => Cause::LaneEnds {
                lane: self.lane_name(lane),
            },
            HoldCause::StopLine(lane, StopWhy::NotGranted) => self.junction_cause(i as u32, lane),
        };
        Some(Why {
            id,
            pose: [n.x, n.y, n.yaw],
            speed: n.v,
            still_s: Some(if n.v > 0.1 {
                0.0
            } else {
                self.t - n.still_since
            }),
            gap_m: gap.is_finite().then_some(gap),
            cause,
        })
    }

    /// The vehicle NPC `id` adjusted its speed to in the last step (its leader on its lanes;
    /// [`EGO_ID`] for the ego), if it followed one. Cheaper than [`World::why`], and safe to
    /// call from a driver of the ego.
    pub fn leader_of(&self, id: u32) -> Option<u32> {
        let i = self
            .driving
            .npcs
            .iter()
            .position(|n| n.id == id && n.active)?;
        match self.driving.holds[i].1 {
            HoldCause::Vehicle(slot) => Some(self.slot_id(slot)),
            _ => None,
        }
    }

    /// [`World::why`] of `id`, then of the vehicle it waits for, and so on (at most `max_links`),
    /// stopping at a cause that is not another vehicle or at a vehicle already in the chain (a
    /// wait-for cycle).
    pub fn wait_chain(&self, id: u32, max_links: usize) -> WaitChain {
        let mut links: Vec<Why> = Vec::new();
        let mut next = Some(id);
        while let Some(id) = next.take() {
            if let Some(k) = links.iter().position(|w| w.id == id) {
                let cycle = links[k..].iter().map(|w| w.id).collect();
                return WaitChain {
                    links,
                    cycle: Some(cycle),
                };
            }
            let Some(why) = self.why(id) else { break };
            next = match &why.cause {
                Cause::Vehicle { id } => Some(*id),
                Cause::Junction {
                    blockers,
                    queue_ahead,
                    ..
                } => queue_ahead.or_else(|| blockers.first().map(|b| b.id)),
                _ => None,
            };
            links.push(why);
            if links.len() >= max_links {
                break;
            }
        }
        WaitChain { links, cycle: None }
    }
}
