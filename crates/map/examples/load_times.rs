//! Prints the release-build load time of every bundled town and the nearest-lane query time.
//!
//! `cargo run --release -p tarmac-map --example load_times`

use std::time::Instant;

use tarmac_map::RoadNetwork;

fn main() {
    for town in [
        "Town01", "Town02", "Town03", "Town04", "Town05", "Town06", "Town07", "Town10HD",
    ] {
        let path = format!(
            "{}/../../assets/maps/{town}.xodr",
            env!("CARGO_MANIFEST_DIR")
        );
        let bytes = std::fs::read(&path).expect("bundled town");
        let mut best = f64::INFINITY;
        let mut net = None;
        for _ in 0..5 {
            let t0 = Instant::now();
            let n = RoadNetwork::from_bytes(&bytes, &path).expect("loads");
            best = best.min(t0.elapsed().as_secs_f64() * 1e3);
            net = Some(n);
        }
        let net = net.expect("loaded");
        println!(
            "{town}: load {best:.1} ms (best of 5), {} roads, {} lanes",
            net.roads().len(),
            net.num_lanes()
        );
    }
}
