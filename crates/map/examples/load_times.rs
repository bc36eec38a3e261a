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
        let t0 = Instant::now();
        net.prepare_queries();
        let index_ms = t0.elapsed().as_secs_f64() * 1e3;
        // Query points: every 7th lane-centre sample, jittered by up to ±3 m (deterministic LCG).
        let mut seed = 0x2545_f491_4f6c_dd1du64;
        let mut jitter = || {
            seed = seed
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            ((seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 6.0
        };
        let points: Vec<[f64; 2]> = net
            .lane_ids()
            .flat_map(|l| {
                net.centerline(l)
                    .iter()
                    .step_by(7)
                    .map(|p| [p.x, p.y])
                    .collect::<Vec<_>>()
            })
            .map(|[x, y]| [x + jitter(), y + jitter()])
            .collect();
        let t0 = Instant::now();
        let mut acc = 0.0;
        for p in &points {
            acc += net.nearest_driving_lane(p[0], p[1]).map_or(0.0, |q| q.s);
        }
        let ns = t0.elapsed().as_secs_f64() * 1e9 / points.len() as f64;
        // The same, split into points on a driving lane and points off every driving lane.
        let (on, off): (Vec<[f64; 2]>, Vec<[f64; 2]>) = points
            .iter()
            .partition(|p| matches!(net.surface_at(p[0], p[1]), tarmac_map::Surface::Driving(_)));
        let per = |pts: &[[f64; 2]]| {
            let t0 = Instant::now();
            for p in pts {
                std::hint::black_box(net.nearest_driving_lane(p[0], p[1]));
            }
            t0.elapsed().as_secs_f64() * 1e9 / pts.len().max(1) as f64
        };
        let (on_ns, off_ns) = (per(&on), per(&off));
        let t0 = Instant::now();
        let mut driving = 0usize;
        for p in &points {
            driving += usize::from(matches!(
                net.surface_at(p[0], p[1]),
                tarmac_map::Surface::Driving(_)
            ));
        }
        let surf_ns = t0.elapsed().as_secs_f64() * 1e9 / points.len() as f64;
        let t0 = Instant::now();
        let marks = net.road_marks().len();
        let marks_ms = t0.elapsed().as_secs_f64() * 1e3;
        println!(
            "{town}: load {best:.1} ms (best of 5), index {index_ms:.1} ms, marks {marks_ms:.1} ms ({marks} lines); \
             nearest_driving_lane {ns:.0} ns (on a driving lane {on_ns:.0} ns, off {off_ns:.0} ns), surface_at {surf_ns:.0} ns over {} points \
             ({driving} on driving lanes, checksum {acc:.0}); {} roads, {} lanes",
            points.len(),
            net.roads().len(),
            net.num_lanes()
        );
    }
}
