//! The hot path allocates nothing after warm-up: a full 12 × 192 × 192 frame with ~40 vehicles,
//! pedestrians and cycling traffic lights on Town03, counted by a counting global allocator.

use std::sync::Arc;

use tarmac_bev::bench::{CountingAllocator, FrameBench, thread_allocations};
use tarmac_bev::{BevConfig, MapLayers};
use tarmac_map::RoadNetwork;

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

#[test]
fn rendering_allocates_nothing_after_warm_up() {
    let net = RoadNetwork::from_file(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../assets/maps/Town03.xodr"
    ))
    .expect("Town03 loads");
    let layers = Arc::new(MapLayers::build(&net, 0.2).unwrap());
    let mut bench = FrameBench::new(&net, layers, BevConfig::default(), 40, 10).unwrap();
    assert!(bench.len() > 500, "a long route: {} frames", bench.len());
    let r = bench.run(0.0, &thread_allocations).unwrap();
    assert!(r.frames >= bench.len());
    assert!(
        r.vehicles_in_view > 30.0,
        "{} vehicles in view",
        r.vehicles_in_view
    );
    assert_eq!(r.allocations, 0, "allocations in {} frames", r.frames);
}
