//! `sim.step` benchmark: world steps per second on one core, regular traffic on Town03, ego
//! present (on a random route, holding the brake so that the timing is the simulator's alone),
//! no rendering; and `sim_bev.step`: the same world step followed by the ego's full
//! 12 × 192 × 192 bit-packed BEV, as data collection pays for it (a planner agent also unpacks
//! the frame to its dense raster, which this leaves out).

use std::time::Instant;

use anyhow::Result;
use serde_json::{Value, json};
use std::sync::Arc;

use tarmac_bev::BevConfig;
use tarmac_drive::SimView;
use tarmac_sim::Control;
use tarmac_sim::scenario::{Scenario, TrafficLevel};
use tarmac_sim::world::World;

use crate::cmd::drive::load_town;

/// Steps timed after the warm-up.
const STEPS: u64 = 20_000;
/// Steps run before timing (traffic settles, caches warm).
const WARMUP: u64 = 400;
/// Steps timed with the BEV rendered after each.
const BEV_STEPS: u64 = 5_000;

/// Runs the benchmark and returns its JSON records.
pub fn run() -> Result<Vec<Value>> {
    let (_net, roads, planner) = load_town("Town03")?;
    let scenario = Scenario {
        traffic: TrafficLevel::Regular,
        ..Scenario::default()
    };
    let route = scenario.plan_route(&planner, 1)?;
    let mut world = World::new(Arc::clone(&roads), &scenario, 1, route)?;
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

    let mut view = SimView::new(&roads, BevConfig::default())?;
    view.render_frame(&world, None)?;
    let start = Instant::now();
    for _ in 0..BEV_STEPS {
        world.step(Control::BRAKE);
        view.render_frame(&world, None)?;
    }
    let bev_secs = start.elapsed().as_secs_f64();
    Ok(vec![
        json!({
            "bench": "sim.step",
            "value": STEPS as f64 / secs,
            "unit": "steps/s",
            "town": "Town03",
            "traffic": "regular",
            "threads": 1,
            "vehicles": vehicles,
            "pedestrians": pedestrians,
            "steps": STEPS,
        }),
        json!({
            "bench": "sim_bev.step",
            "value": BEV_STEPS as f64 / bev_secs,
            "unit": "steps/s",
            "town": "Town03",
            "traffic": "regular",
            "threads": 1,
            "channels": 12,
            "size": 192,
            "steps": BEV_STEPS,
        }),
    ])
}
