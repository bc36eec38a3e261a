//! Helpers shared by the integration tests.

use tarmac_map::{LaneId, RoadNetwork, Side};
use tarmac_route::Route;

/// The bundled assets directory.
pub const ASSETS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../assets");

/// Loads a bundled town.
pub fn town(name: &str) -> RoadNetwork {
    RoadNetwork::from_file(format!("{ASSETS}/maps/{name}.xodr")).unwrap()
}

/// Whether `b` follows `a` through successors, the lanes in between (some of CARLA's lane
/// sections are millimetres long and hold no waypoint) adding up to at most `max_len` m.
fn reachable_within(net: &RoadNetwork, a: LaneId, b: LaneId, max_len: f64) -> bool {
    net.successors(a).iter().any(|&n| {
        n == b
            || (net.lane(n).length <= max_len
                && reachable_within(net, n, b, max_len - net.lane(n).length))
    })
}

/// Asserts that consecutive waypoints are at most 1 m apart, their lanes are linked (same lane,
/// successor, or lane-change neighbour), and `dist` accumulates the spacing.
pub fn assert_connected(net: &RoadNetwork, route: &Route, what: &str) {
    assert!(!route.points.is_empty(), "{what}: empty route");
    for w in route.points.windows(2) {
        let gap = (w[1].x - w[0].x).hypot(w[1].y - w[0].y);
        assert!(gap <= 1.0, "{what}: waypoints {gap} m apart at {:?}", w[0]);
        let (a, b) = (w[0].lane, w[1].lane);
        let linked = a == b
            || reachable_within(net, a, b, 1.0)
            || [Side::Left, Side::Right]
                .iter()
                .any(|&s| net.neighbor(a, s).is_some_and(|n| n.lane == b));
        assert!(
            linked,
            "{what}: lanes {a:?} -> {b:?} are not linked at {:?}",
            w[0]
        );
        assert!(
            (w[1].dist - w[0].dist - gap).abs() < 1e-9,
            "{what}: cumulative distance"
        );
    }
    let last = route.points.last().unwrap();
    assert!(
        (route.length_m - last.dist).abs() < 1e-9,
        "{what}: length_m"
    );
    for p in &route.points {
        assert!(
            route.is_route_lane(p.lane),
            "{what}: waypoint lane {:?} not a route lane",
            p.lane
        );
    }
}
