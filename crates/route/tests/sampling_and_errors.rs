//! Random route sampling is deterministic; bad poses and waypoints give clear errors; planned
//! routes survive export to a route file and back.

mod common;

use std::sync::{Arc, OnceLock};

use tarmac_route::lb1::{RouteSpec, parse_routes, routes_to_xml};
use tarmac_route::{DEFAULT_MAX_LEN, DEFAULT_MIN_LEN, RouteError, RoutePlanner};

fn planner() -> &'static RoutePlanner {
    static P: OnceLock<RoutePlanner> = OnceLock::new();
    P.get_or_init(|| RoutePlanner::new(Arc::new(common::town("Town01"))))
}

#[test]
fn sampled_routes_are_deterministic_and_in_range() {
    let p = planner();
    let a = p
        .sample_route(11, DEFAULT_MIN_LEN, DEFAULT_MAX_LEN)
        .unwrap();
    let b = p
        .sample_route(11, DEFAULT_MIN_LEN, DEFAULT_MAX_LEN)
        .unwrap();
    assert_eq!(a, b);
    let c = p
        .sample_route(12, DEFAULT_MIN_LEN, DEFAULT_MAX_LEN)
        .unwrap();
    assert_ne!(a.points[0], c.points[0]);
    for r in [&a, &c] {
        assert!((DEFAULT_MIN_LEN..=DEFAULT_MAX_LEN).contains(&r.length_m));
        common::assert_connected(p.net(), r, "sampled");
    }
    let e = p.sample_route(1, 1e6, 2e6).unwrap_err();
    assert!(matches!(e, RouteError::SamplingFailed { .. }), "{e}");
}

#[test]
fn off_map_poses_are_errors() {
    let e = planner()
        .plan((5000.0, 5000.0, None), (100.0, -2.0, None))
        .unwrap_err();
    assert_eq!(
        e.to_string(),
        "point (5000.00, 5000.00) is off the map: no driving lane within 10.0 m"
    );
}

#[test]
fn yaw_picks_the_lane_direction() {
    // A two-way Town01 street: the same point snaps to opposite lanes for opposite yaws.
    let lane = planner()
        .net()
        .driving_lanes()
        .find(|&l| planner().net().lane(l).length > 50.0)
        .unwrap();
    let c = planner().net().centerline(lane)[20];
    let with = planner().snap(c.x, c.y, Some(c.yaw)).unwrap();
    assert_eq!(with.lane, lane);
    let against = planner()
        .snap(c.x, c.y, Some(c.yaw + std::f64::consts::PI))
        .unwrap();
    assert_ne!(against.lane, lane);
    assert!(tarmac_route::wrap_angle(against.yaw - c.yaw).abs() > 2.5);
}

#[test]
fn file_waypoint_errors_name_file_line_and_waypoint() {
    let text = "<routes>\n<route id=\"3\" town=\"Town01\">\n<waypoint x=\"88.4\" y=\"250.0\" yaw=\"90\"/>\n<waypoint x=\"9000\" y=\"0\"/>\n</route>\n</routes>\n";
    let specs = parse_routes(text, "mine.xml").unwrap();
    let e = specs[0].plan(planner()).unwrap_err().to_string();
    assert!(
        e.starts_with("mine.xml:4: route '3', waypoint 1: point (9000.00, -0.00) is off the map"),
        "{e}"
    );
}

#[test]
fn exported_routes_plan_back_to_the_same_path() {
    let route = planner()
        .sample_route(5, DEFAULT_MIN_LEN, DEFAULT_MAX_LEN)
        .unwrap();
    let xml = routes_to_xml(&[RouteSpec::from_route("0", "Town01", &route)]);
    let back = parse_routes(&xml, "export.xml").unwrap();
    assert_eq!(back[0].waypoints.len(), route.targets.len());
    let again = back[0].plan(planner()).unwrap();
    assert!(
        (again.length_m - route.length_m).abs() < 1.0,
        "{} vs {}",
        again.length_m,
        route.length_m
    );
    for p in &again.points {
        assert!(route.locate(p.x, p.y, 0, usize::MAX).unwrap().offset < 0.05);
    }
}

#[test]
fn identical_waypoints_are_an_error_naming_file_and_lines() {
    let text = "<routes>\n<route id=\"9\" town=\"Town01\">\n<waypoint x=\"338.7\" y=\"226.7\"/>\n\
                <waypoint x=\"338.7\" y=\"226.7\"/>\n</route>\n</routes>\n";
    let specs = parse_routes(text, "same.xml").unwrap();
    let e = specs[0].plan(planner()).unwrap_err().to_string();
    assert_eq!(
        e,
        "same.xml:2: <route id=\"9\"> has no length: its 2 waypoints (lines 3, 4) are all at one place"
    );
}

/// Waypoints that keep turning back each plan a loop around the block: the route file is
/// refused by its planned length, not driven for hours.
#[test]
fn a_route_file_planning_past_the_length_limit_is_an_error() {
    let waypoints: String = (0..2000)
        .map(|i| {
            format!(
                "<waypoint x=\"{}\" y=\"-2\"/>",
                if i % 2 == 0 { 100 } else { 110 }
            )
        })
        .collect();
    let text = format!("<routes><route id=\"7\" town=\"Town01\">{waypoints}</route></routes>");
    let specs = parse_routes(&text, "back-and-forth.xml").unwrap();
    let e = specs[0].plan(planner()).unwrap_err().to_string();
    assert!(
        e.starts_with("back-and-forth.xml:1: <route id=\"7\"> plans to ")
            && e.contains("km through its 2000 waypoints; at most 100 km is allowed"),
        "{e}"
    );
}
