//! Fuzzes the OpenDRIVE loader: any bytes must give a network or a `MapError`, never a panic,
//! and a network that loads must answer queries and build its derived features without one.
//!
//! Run: `cd fuzz && cargo +nightly fuzz run load_xodr corpus/load_xodr seeds -- -max_len=8192`
#![no_main]

use libfuzzer_sys::fuzz_target;
use tarmac_map::RoadNetwork;

fuzz_target!(|data: &[u8]| {
    let Ok(net) = RoadNetwork::from_bytes(data, "fuzz.xodr") else {
        return;
    };
    for id in net.lane_ids().take(16) {
        if let Some(p) = net.centerline(id).first() {
            let _ = net.nearest_lane(p.x + 0.3, p.y - 0.2);
            let _ = net.surface_at(p.x, p.y);
        }
        for side in [tarmac_map::Side::Left, tarmac_map::Side::Right] {
            let _ = net.neighbor(id, side);
        }
        let _ = net.successors(id);
    }
    let _ = net.road_marks().len();
    let _ = net.signals().len();
});
