//! `liveness`: hours of simulated traffic per town with no ego, counting the NPCs that stand
//! still for more than a minute, by what the chain of what they wait for ends at
//! ([`tarmac_sim::world::World::wait_chain`]): a red light, a pedestrian, a wait-for cycle, a
//! junction, a parked car, the end of a lane drop, or nothing at all. Liveness is the count of these stand-stills that
//! end at anything but a light that will change (issue 19).

use std::collections::BTreeMap;
use std::time::Instant;

use anyhow::Result;
use serde_json::{Value, json};

use tarmac_sim::Control;
use tarmac_sim::scenario::{Scenario, TrafficLevel};
use tarmac_sim::world::{Cause, World};

use crate::cmd::drive::load_town;

/// Simulated hours per town.
const HOURS: f64 = 8.0;
/// A stand-still counts once it has lasted this long (s).
const STILL_S: f64 = 60.0;
/// The towns checked.
const TOWNS: [&str; 8] = [
    "Town01", "Town02", "Town03", "Town04", "Town05", "Town06", "Town07", "Town10HD",
];

/// What the chain from a still NPC ends at.
fn root(world: &World, id: u32) -> &'static str {
    let chain = world.wait_chain(id, 64);
    if chain.cycle.is_some() {
        return "cycle";
    }
    let Some(last) = chain.links.last() else {
        return "other";
    };
    match &last.cause {
        Cause::Light { .. } => "light",
        Cause::Pedestrian { .. } => "pedestrian",
        Cause::StopSign => "stop_sign",
        Cause::LaneEnds { .. } => "lane_end",
        Cause::Junction { .. } => "junction",
        // The chain ends at a vehicle that is not a driving NPC: a parked car.
        Cause::Vehicle { .. } => "parked",
        Cause::Free => "free",
    }
}

/// Runs the check and returns one record per town.
pub fn run() -> Result<Vec<Value>> {
    let steps = (HOURS * 3600.0 / tarmac_sim::DT) as u64;
    let mut records = Vec::new();
    for town in TOWNS {
        let (_net, roads, _planner) = load_town(town)?;
        let scenario = Scenario {
            traffic: TrafficLevel::Regular,
            ..Scenario::default()
        };
        let mut world = World::new(roads, &scenario, 19, None)?;
        let start = Instant::now();
        // Per NPC: whether its current stand-still has been counted.
        let mut counted: BTreeMap<u32, bool> = BTreeMap::new();
        let mut by_root: BTreeMap<&'static str, u64> = BTreeMap::new();
        let mut longest: f64 = 0.0;
        for step in 0..steps {
            world.step(Control::BRAKE);
            if step % 20 != 0 {
                continue;
            }
            let ids: Vec<u32> = world.vehicles().map(|v| v.id).collect();
            for id in ids {
                let Some(why) = world.why(id) else { continue };
                let still = why.still_s.unwrap_or(0.0);
                longest = longest.max(still);
                let seen = counted.entry(id).or_insert(false);
                if still < STILL_S {
                    *seen = false;
                } else if !*seen {
                    *seen = true;
                    *by_root.entry(root(&world, id)).or_insert(0) += 1;
                }
            }
        }
        let stuck: u64 = by_root
            .iter()
            .filter(|(k, _)| **k != "light")
            .map(|(_, v)| v)
            .sum();
        records.push(json!({
            "bench": format!("liveness.{town}"),
            "value": stuck,
            "unit": "stand-stills over 60 s not at a light",
            "hours": HOURS,
            "vehicles": world.vehicles().count(),
            "by_root": by_root,
            "longest_still_s": longest,
            "wall_s": start.elapsed().as_secs_f64(),
        }));
    }
    Ok(records)
}
