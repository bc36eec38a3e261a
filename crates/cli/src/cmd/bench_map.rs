//! Map and routing benchmarks (`tarmac bench map`): load time of every bundled town, the
//! nearest-driving-lane query, and a route across Town03 (SPEC §9 bench names).
//!
//! Goals (issue 2): Town10HD loads in under 200 ms, a nearest-lane query takes under 1 µs, a
//! route across Town03 plans in under 1 ms. Timings are wall-clock on the calling thread; each
//! number is the median of several repetitions (loads) or the mean over many calls (queries).

use std::sync::Arc;
use std::time::Instant;

use anyhow::Context;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::{Value, json};
use tarmac_map::RoadNetwork;
use tarmac_route::RoutePlanner;

use crate::town::{BUNDLED_TOWNS, resolve_town};

/// Loads per town; the median is reported.
const LOAD_REPS: usize = 5;
/// Nearest-lane queries timed.
const QUERIES: usize = 200_000;
/// Route plans timed.
const ROUTE_REPS: usize = 200;
/// Start and goal of the route across Town03 (world frame): the south-west corner by the
/// Town03 tunnel exit to the north-east, about 550 m apart as the crow flies.
const TOWN03_FROM: (f64, f64) = (-145.5, 12.1);
/// See [`TOWN03_FROM`].
const TOWN03_TO: (f64, f64) = (246.3, 30.5);

/// Runs the map benchmarks; one `{"bench", "value", "unit"}` object per measurement.
pub fn run() -> anyhow::Result<Vec<Value>> {
    let mut out = Vec::new();
    for town in BUNDLED_TOWNS {
        let path = resolve_town(town)?;
        let bytes = std::fs::read(&path).with_context(|| format!("reading {}", path.display()))?;
        let mut times = Vec::with_capacity(LOAD_REPS);
        for _ in 0..LOAD_REPS {
            let t = Instant::now();
            let net = RoadNetwork::from_bytes(&bytes, &path.display().to_string())?;
            times.push(t.elapsed().as_secs_f64() * 1e3);
            std::hint::black_box(&net);
        }
        times.sort_by(f64::total_cmp);
        out.push(json!({
            "bench": format!("map.load.{town}"),
            "value": times[LOAD_REPS / 2],
            "unit": "ms",
            "reps": LOAD_REPS,
            "note": "parse + lanes + lane graph from bytes in memory, median",
        }));
    }

    let path = resolve_town("Town03")?;
    let net = Arc::new(RoadNetwork::from_file(&path)?);
    // Query points: random places near the driving lanes (within a few metres of a centreline),
    // where the simulator and the BEV ask.
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let lanes: Vec<_> = net.driving_lanes().collect();
    let points: Vec<[f64; 2]> = (0..QUERIES)
        .map(|_| {
            let c = net.centerline(lanes[rng.random_range(0..lanes.len())]);
            let p = c[rng.random_range(0..c.len())];
            [
                p.x + rng.random_range(-4.0..4.0),
                p.y + rng.random_range(-4.0..4.0),
            ]
        })
        .collect();
    net.nearest_driving_lane(0.0, 0.0); // build the spatial index outside the timing
    let t = Instant::now();
    let mut found = 0usize;
    for p in &points {
        found += usize::from(net.nearest_driving_lane(p[0], p[1]).is_some());
    }
    let ns = t.elapsed().as_secs_f64() * 1e9 / QUERIES as f64;
    out.push(json!({
        "bench": "map.nearest_lane",
        "value": ns,
        "unit": "ns",
        "queries": QUERIES,
        "found": found,
        "note": "RoadNetwork::nearest_driving_lane on Town03, points within 4 m of lanes",
    }));

    let planner = RoutePlanner::new(net.clone());
    let from = (TOWN03_FROM.0, TOWN03_FROM.1, None);
    let to = (TOWN03_TO.0, TOWN03_TO.1, None);
    let route = planner.plan(from, to)?;
    let t = Instant::now();
    for _ in 0..ROUTE_REPS {
        std::hint::black_box(planner.plan(from, to)?);
    }
    let ms = t.elapsed().as_secs_f64() * 1e3 / ROUTE_REPS as f64;
    out.push(json!({
        "bench": "map.route.Town03",
        "value": ms,
        "unit": "ms",
        "length_m": route.length_m,
        "waypoints": route.points.len(),
        "note": "RoutePlanner::plan: snap both ends, A*, dense waypoints, commands, targets",
    }));
    Ok(out)
}
