//! Steps per second of the world (Town03, regular traffic, ego holding the brake), the same
//! measurement as `tarmac bench sim`, without the CLI: `cargo run --release -p tarmac-sim
//! --example sim_step`.

use std::sync::Arc;
use std::time::Instant;

use tarmac_map::RoadNetwork;
use tarmac_route::RoutePlanner;
use tarmac_sim::Control;
use tarmac_sim::roads::Roads;
use tarmac_sim::scenario::{Scenario, TrafficLevel};
use tarmac_sim::world::World;

fn main() {
    let path = format!(
        "{}/../../assets/maps/Town03.xodr",
        env!("CARGO_MANIFEST_DIR")
    );
    let net = Arc::new(RoadNetwork::from_file(path).unwrap());
    let roads = Arc::new(Roads::new(Arc::clone(&net)));
    let planner = RoutePlanner::new(net);
    for traffic in [TrafficLevel::Regular, TrafficLevel::Dense] {
        let scenario = Scenario {
            traffic,
            ..Scenario::default()
        };
        let route = scenario.plan_route(&planner, 1).unwrap();
        let mut world = World::new(Arc::clone(&roads), &scenario, 1, route).unwrap();
        for _ in 0..400 {
            world.step(Control::BRAKE);
        }
        let steps = 20_000;
        let start = Instant::now();
        for _ in 0..steps {
            world.step(Control::BRAKE);
        }
        let rate = steps as f64 / start.elapsed().as_secs_f64();
        println!(
            "{{\"bench\": \"sim.step\", \"value\": {rate:.0}, \"unit\": \"steps/s\", \"town\": \"Town03\", \"traffic\": \"{traffic:?}\", \"vehicles\": {}, \"pedestrians\": {}, \"threads\": 1}}",
            world.vehicles().count(),
            world.pedestrians().count()
        );
    }
}
