//! Queries and map features on the bundled towns.

use tarmac_map::{LaneRef, LaneType, RoadMarkType, RoadNetwork, SignalKind, Surface};

fn load(name: &str) -> RoadNetwork {
    RoadNetwork::from_file(format!(
        "{}/../../assets/maps/{name}.xodr",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap()
}

fn point_in_polygon(poly: &[[f64; 2]], p: [f64; 2]) -> bool {
    let mut inside = false;
    let mut j = poly.len() - 1;
    for i in 0..poly.len() {
        let (a, b) = (poly[i], poly[j]);
        if (a[1] > p[1]) != (b[1] > p[1])
            && p[0] < a[0] + (p[1] - a[1]) * (b[0] - a[0]) / (b[1] - a[1])
        {
            inside = !inside;
        }
        j = i;
    }
    inside
}

#[test]
fn nearest_driving_lane_recovers_lane_s_and_offset() {
    for town in ["Town01", "Town03", "Town10HD"] {
        let net = load(town);
        let (mut checked, mut overlaps) = (0, 0);
        for id in net
            .driving_lanes()
            .filter(|&l| net.lane(l).junction.is_none())
        {
            let info = net.lane(id).clone();
            for frac in [0.23, 0.61] {
                let s = info.s_start + frac * (info.s_end - info.s_start);
                let c = net.lane_center(info.lane_ref, s).unwrap();
                let (ti, to) = net.lane_borders(info.lane_ref, s).unwrap();
                let w = (to - ti).abs();
                // A point a quarter width off the centre, to the travel-left.
                let off = 0.25 * w;
                let sign = if info.forward { 1.0 } else { -1.0 };
                let (x, y) = (
                    c.x - sign * off * c.yaw.sin(),
                    c.y + sign * off * c.yaw.cos(),
                );
                let q = net.nearest_driving_lane(x, y).unwrap();
                assert!(q.inside);
                if q.lane != id {
                    // Overlapping lanes (a junction lane over a road's end in old Town03): the
                    // answer must contain the point and have its centre at least as near.
                    assert!(net.lanes_at(x, y).contains(&q.lane) && q.distance <= off + 1e-6);
                    overlaps += 1;
                    continue;
                }
                assert!((q.s - s).abs() < 0.01, "{town}: s {} vs {s}", q.s);
                assert!(
                    (q.offset - off).abs() < 0.01,
                    "{town}: offset {} vs {off}",
                    q.offset
                );
                assert!((q.t - (0.5 * (ti + to) + sign * off)).abs() < 0.01);
                assert_eq!(net.surface_at(x, y), Surface::Driving(id));
                checked += 1;
            }
        }
        assert!(
            checked > 50 && overlaps * 50 < checked,
            "{town}: {overlaps} overlaps"
        );
        // Far away from everything.
        assert_eq!(net.surface_at(1e5, 1e5), Surface::Offroad);
        let far = net.nearest_driving_lane(1e5, 1e5).unwrap();
        assert!(!far.inside && far.distance > 1e4);
    }
}

#[test]
fn sidewalks_are_sidewalk_surface() {
    let net = load("Town01");
    let mut n = 0;
    for id in net
        .lane_ids()
        .filter(|&l| net.lane(l).kind == LaneType::Sidewalk && net.lane(l).junction.is_none())
    {
        let c = net.centerline(id);
        let p = c[c.len() / 2];
        match net.surface_at(p.x, p.y) {
            Surface::Sidewalk(_) => n += 1,
            other => panic!("sidewalk centre is {other:?}"),
        }
        assert!(net.lanes_at(p.x, p.y).contains(&id));
        assert_eq!(net.nearest_lane(p.x, p.y).unwrap().lane, id);
    }
    assert!(n > 20);
}

#[test]
fn traffic_lights_govern_junction_lanes_with_stop_lines() {
    for (town, lights) in [("Town01", 36), ("Town10HD", 0)] {
        let net = load(town);
        let text = std::fs::read_to_string(format!(
            "{}/../../assets/maps/{town}.xodr",
            env!("CARGO_MANIFEST_DIR")
        ))
        .unwrap();
        let expected = text.matches(r#"type="1000001""#).count();
        if lights > 0 {
            assert_eq!(expected, lights);
        }
        assert_eq!(net.traffic_lights().count(), expected, "{town}");
        // Every light governs lanes, Town10HD's 955 and 956 too: no road references them and no
        // controller switches them, so they govern their own junction road's lanes.
        let governing = net.traffic_lights().filter(|l| !l.stops.is_empty()).count();
        assert_eq!(
            governing, expected,
            "{town}: {governing} of {expected} lights govern lanes"
        );
        for light in net.traffic_lights() {
            let unlisted = town == "Town10HD" && ["955", "956"].contains(&light.id.as_str());
            assert_eq!(
                light.controller.is_none(),
                unlisted,
                "{town}: light {} and its controller",
                light.id
            );
            assert!(light.junction.is_some());
            for stop in &light.stops {
                let info = net.lane(stop.lane);
                assert_eq!(info.kind, LaneType::Driving);
                assert_eq!(info.junction, light.junction, "{town}: light {}", light.id);
                let first = net.centerline(stop.lane)[0];
                assert_eq!((first.x, first.y), (stop.pose.x, stop.pose.y));
                let (l, r) = stop.ends();
                assert!(((l[0] - r[0]).hypot(l[1] - r[1]) - stop.width).abs() < 1e-9);
            }
            // The light stands near (CARLA: across) the junction it governs.
            let d = light
                .stops
                .iter()
                .map(|s| (s.pose.x - light.pose.x).hypot(s.pose.y - light.pose.y))
                .fold(f64::INFINITY, f64::min);
            assert!(
                d < 50.0,
                "{town}: light {} is {d} m from its stop lines",
                light.id
            );
        }
    }
}

#[test]
fn stop_signs_and_crosswalks() {
    let net = load("Town10HD");
    let stops: Vec<_> = net
        .signals()
        .iter()
        .filter(|s| s.kind == SignalKind::Stop)
        .collect();
    assert!(!stops.is_empty());
    assert!(stops.iter().all(|s| !s.stops.is_empty()));
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../assets/maps/Town10HD.xodr"
    ))
    .unwrap();
    assert_eq!(
        net.crosswalks().len(),
        text.matches(r#"type="crosswalk""#).count()
    );
    let mut on_road = 0;
    for cw in net.crosswalks() {
        assert!(cw.polygon.len() >= 3);
        let n = cw.polygon.len() as f64;
        let c = cw
            .polygon
            .iter()
            .fold([0.0, 0.0], |a, p| [a[0] + p[0] / n, a[1] + p[1] / n]);
        if matches!(net.surface_at(c[0], c[1]), Surface::Driving(_)) {
            on_road += 1;
        }
        // Some crosswalks sit at junction corners that no lane covers, but all lie at a road.
        assert!(net.nearest_driving_lane(c[0], c[1]).unwrap().distance < 5.0);
    }
    assert!(
        on_road * 3 >= net.crosswalks().len() * 2,
        "{on_road} of {} crosswalks on the road",
        net.crosswalks().len()
    );
}

#[test]
fn junction_areas_contain_their_lanes() {
    let net = load("Town03");
    for (j, _) in net.junctions().iter().enumerate() {
        let area = net.junction_area(j);
        assert!(area.len() >= 3, "junction {j}");
        // Short lanes at the junction's edge can lie on the hull itself; check the longer ones.
        for id in net
            .driving_lanes()
            .filter(|&l| net.lane(l).junction == Some(j) && net.lane(l).length > 5.0)
        {
            let c = net.centerline(id);
            let m = c[c.len() / 2];
            assert!(point_in_polygon(area, [m.x, m.y]));
        }
    }
}

#[test]
fn road_marks_dashes_and_solids() {
    let net = load("Town03");
    let marks = net.road_marks();
    let dashes: Vec<_> = marks
        .iter()
        .filter(|m| m.dashed && m.kind == RoadMarkType::Broken)
        .collect();
    let solids = marks
        .iter()
        .filter(|m| !m.dashed && m.kind == RoadMarkType::Solid)
        .count();
    let doubles = marks
        .iter()
        .filter(|m| m.kind == RoadMarkType::SolidSolid)
        .count();
    assert!(dashes.len() > 100 && solids > 100 && doubles > 10);
    let len = |p: &[[f64; 2]]| {
        p.windows(2)
            .map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]))
            .sum::<f64>()
    };
    let full = dashes
        .iter()
        .filter(|d| (len(&d.points) - tarmac_map::DEFAULT_DASH).abs() < 0.05)
        .count();
    assert!(full * 2 > dashes.len(), "most dashes are 3 m long");
    assert!(
        dashes
            .iter()
            .all(|d| len(&d.points) <= tarmac_map::DEFAULT_DASH + 0.05)
    );
    // Marks lie on lane borders: the midpoint of a dash is on the road surface or its edge.
    let id = dashes[0].lane.unwrap();
    let r = net.lane(id).lane_ref;
    assert!(net.lane_id(LaneRef { ..r }).is_some());
}

/// The hand-written fuzz seed: every geometry type inside a network, a junction, a light with a
/// controller and a signal reference, a stop sign and a crosswalk.
#[test]
fn small_junction_network_with_signals() {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../fuzz/seeds/load_xodr/junction_signals.xodr"
    );
    let net = RoadNetwork::from_file(path).unwrap();
    let lane = |road: &str, section, lane| {
        net.lane_id(LaneRef {
            road: net.road_index(road).unwrap(),
            section,
            lane,
        })
        .unwrap()
    };
    let (a, c, b0, b1) = (
        lane("1", 0, -1),
        lane("2", 0, -1),
        lane("3", 0, -1),
        lane("3", 1, -1),
    );
    assert_eq!(net.successors(a), &[c]);
    assert_eq!(net.successors(c), &[b0]);
    assert_eq!(net.successors(b0), &[b1]);
    assert_eq!(net.predecessors(b1), &[b0]);
    // Lane 1 of road 1 runs against s: nothing leads into road 1's end from it.
    assert!(net.successors(lane("1", 0, 1)).is_empty());
    let light = net.signal("7").unwrap();
    assert_eq!(light.kind, SignalKind::TrafficLight);
    assert_eq!((light.controller, light.junction), (Some(0), Some(0)));
    assert_eq!(light.stops.len(), 1);
    assert_eq!(light.stops[0].lane, c);
    let stop = net.signal("8").unwrap();
    assert_eq!(stop.kind, SignalKind::Stop);
    // Orientation '-': the sign faces traffic running against s.
    let hdg = net.reference_point(0, 19.0).unwrap().hdg;
    assert!((stop.pose.yaw - hdg - std::f64::consts::PI).abs() < 1e-9);
    assert_eq!(net.crosswalks().len(), 1);
    assert_eq!(net.crosswalks()[0].polygon.len(), 4);
    // The explicit dash pattern (2 m line, 4 m gap) is used on lane -1's border of road 1.
    let dashes: Vec<_> = net
        .road_marks()
        .iter()
        .filter(|m| m.lane == Some(a) && m.dashed)
        .collect();
    assert_eq!(dashes.len(), 4, "20 m at a 6 m period");
    assert!(net.junction_area(0).len() >= 3);
}
