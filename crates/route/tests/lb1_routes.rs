//! Every Leaderboard 1.0 route of the bundled files plans into a connected dense route through its
//! waypoints.

use std::collections::HashMap;
use std::sync::Arc;

mod common;

use tarmac_route::RoutePlanner;
use tarmac_route::lb1::{RouteSpec, load_routes};

use common::ASSETS;

/// The only file waypoints farther than the 1.5 m tolerance from every driving-lane centreline,
/// with that measured distance (m): (file, route id, waypoint index, distance). Routes pass through
/// the waypoints' projections onto the lanes, so these lie that far from the route; every other
/// waypoint must be within 1.5 m.
const FAR_FROM_LANES: &[(&str, &str, usize, f64)] = &[
    ("lb1_routes_training.xml", "35", 30, 9.346), // Town04, beside a junction
    ("lb1_routes_training.xml", "47", 36, 1.554), // Town06
];

fn check_file(name: &str) {
    let specs: Vec<RouteSpec> = load_routes(format!("{ASSETS}/routes/{name}")).unwrap();
    assert!(!specs.is_empty());
    let mut planners: HashMap<String, RoutePlanner> = HashMap::new();
    for spec in &specs {
        let planner = planners.entry(spec.town.clone()).or_insert_with(|| {
            let net = common::town(&spec.town);
            RoutePlanner::new(Arc::new(net))
        });
        let what = format!("{name} route {} ({})", spec.id, spec.town);
        let route = spec.plan(planner).unwrap_or_else(|e| panic!("{what}: {e}"));
        common::assert_connected(planner.net(), &route, &what);
        for (i, w) in spec.waypoints.iter().enumerate() {
            let offset = route.locate(w.x, w.y, 0, usize::MAX).unwrap().offset;
            match FAR_FROM_LANES
                .iter()
                .find(|e| e.0 == name && e.1 == spec.id && e.2 == i)
            {
                Some(&(_, _, _, measured)) => {
                    let to_lane = planner.snap(w.x, w.y, None).unwrap().offset;
                    assert!(
                        (to_lane - measured).abs() < 0.01,
                        "{what} waypoint {i}: {to_lane} m off lanes"
                    );
                    assert!(
                        offset <= measured + 0.01,
                        "{what} waypoint {i}: {offset} m from the route"
                    );
                }
                None => assert!(
                    offset <= 1.5,
                    "{what} waypoint {i}: {offset:.3} m from the route"
                ),
            }
        }
        // The waypoints are visited in file order: each one's first pass comes after the previous one's.
        let mut from = 0;
        for (i, w) in spec.waypoints.iter().enumerate() {
            let tol = FAR_FROM_LANES
                .iter()
                .find(|e| e.0 == name && e.1 == spec.id && e.2 == i)
                .map_or(1.5, |e| e.3 + 0.01);
            let first = (from..route.points.len()).find(|&k| {
                route
                    .locate(w.x, w.y, k, 1)
                    .is_some_and(|l| l.offset <= tol)
            });
            from = first.unwrap_or_else(|| {
                panic!(
                    "{what} waypoint {i} not passed after waypoint {}",
                    i.saturating_sub(1)
                )
            });
        }
    }
}

#[test]
fn devtest_routes_plan() {
    check_file("lb1_routes_devtest.xml");
}

#[test]
fn training_routes_plan() {
    check_file("lb1_routes_training.xml");
}
