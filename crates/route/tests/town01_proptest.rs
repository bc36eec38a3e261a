//! Random A* routes between random driving-lane points on Town01 are connected and densely
//! sampled.

mod common;

use std::sync::{Arc, OnceLock};

use proptest::prelude::*;
use tarmac_map::LaneId;
use tarmac_route::{Command, RoutePlanner};

fn planner() -> &'static RoutePlanner {
    static P: OnceLock<RoutePlanner> = OnceLock::new();
    P.get_or_init(|| RoutePlanner::new(Arc::new(common::town("Town01"))))
}

/// A point on a driving lane, chosen by lane rank and fraction of its length, with its heading.
fn lane_point(rank: usize, frac: f64) -> (f64, f64, Option<f64>) {
    let net = planner().net();
    let lanes: Vec<LaneId> = net.driving_lanes().collect();
    let lane = lanes[rank % lanes.len()];
    let c = net.centerline(lane);
    let p = c[((c.len() - 1) as f64 * frac) as usize];
    (p.x, p.y, Some(p.yaw))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    #[test]
    fn random_routes_are_connected(a in 0usize..1000, fa in 0.0f64..1.0, b in 0usize..1000, fb in 0.0f64..1.0) {
        let (from, to) = (lane_point(a, fa), lane_point(b, fb));
        // Town01's lane graph is strongly connected: every pair has a route.
        let route = planner().plan(from, to).unwrap();
        common::assert_connected(planner().net(), &route, "random Town01 route");
        let first = route.points.first().unwrap();
        let last = route.points.last().unwrap();
        prop_assert!((first.x - from.0).hypot(first.y - from.1) <= tarmac_route::SNAP_SLACK + 1e-9);
        prop_assert!((last.x - to.0).hypot(last.y - to.1) <= tarmac_route::SNAP_SLACK + 1e-9);
        // Never shorter than the straight line between its own ends (the ends are the snapped
        // poses, up to SNAP_SLACK from the asked ones, checked above).
        prop_assert!(route.length_m + 1e-6 >= (last.x - first.x).hypot(last.y - first.y));
        // Targets: first and last waypoint, in order, at most TARGET_SPACING apart within a segment.
        prop_assert_eq!(route.targets.first().unwrap().index, 0);
        prop_assert_eq!(route.targets.last().unwrap().index, route.points.len() - 1);
        for w in route.targets.windows(2) {
            prop_assert!(w[0].index < w[1].index);
            prop_assert!(w[1].dist - w[0].dist <= tarmac_route::TARGET_SPACING + 1.0);
        }
        // Town01 has single-lane roads: no lane changes.
        prop_assert!(route.points.iter().all(|p| !matches!(p.command, Command::ChangeLaneLeft | Command::ChangeLaneRight)));
    }
}
