//! `sim.step` benchmark: world steps per second on one core, regular traffic on Town03, ego
//! present (on a random route, holding the brake so that the timing is the simulator's alone),
//! no rendering.

use std::time::Instant;

use anyhow::Result;
use serde_json::{Value, json};
use tarmac_sim::Control;
use tarmac_sim::scenario::{Scenario, TrafficLevel};
use tarmac_sim::world::World;

use crate::cmd::drive::load_town;

/// Steps timed after the warm-up.
const STEPS: u64 = 20_000;
/// Steps run before timing (traffic settles, caches warm).
const WARMUP: u64 = 400;

/// Runs the benchmark and returns its JSON records.
pub fn run() -> Result<Vec<Value>> {
    let (_net, roads, planner) = load_town("Town03")?;
    let scenario = Scenario {
        traffic: TrafficLevel::Regular,
        ..Scenario::default()
    };
    let route = scenario.plan_route(&planner, 1)?;
    let mut world = World::new(roads, &scenario, 1, route)?;
    for _ in 0..WARMUP {
        world.step(Control::BRAKE);
    }
    let start = Instant::now();
    for _ in 0..STEPS {
        world.step(Control::BRAKE);
    }
    let secs = start.elapsed().as_secs_f64();
    let vehicles = world.vehicles().count();
    let pedestrians = world.pedestrians().count();
    Ok(vec![json!({
        "bench": "sim.step",
        "value": STEPS as f64 / secs,
        "unit": "steps/s",
        "town": "Town03",
        "traffic": "regular",
        "threads": 1,
        "vehicles": vehicles,
        "pedestrians": pedestrians,
        "steps": STEPS,
    })])
}
