//! Golden and consistency tests on the bundled CARLA towns.

use tarmac_map::{LaneRef, LaneType, RoadNetwork};

const TOWNS: [&str; 8] = [
    "Town01", "Town02", "Town03", "Town04", "Town05", "Town06", "Town07", "Town10HD",
];

fn town_path(name: &str) -> String {
    format!(
        "{}/../../assets/maps/{name}.xodr",
        env!("CARGO_MANIFEST_DIR")
    )
}

fn load(name: &str) -> RoadNetwork {
    RoadNetwork::from_file(town_path(name)).unwrap_or_else(|e| panic!("{e}"))
}

#[test]
fn every_town_loads_with_the_files_element_counts() {
    for town in TOWNS {
        let text = std::fs::read_to_string(town_path(town)).unwrap();
        let net = load(town);
        assert_eq!(
            net.roads().len(),
            text.matches("<road ").count(),
            "{town} roads"
        );
        assert_eq!(
            net.junctions().len(),
            text.matches("<junction ").count(),
            "{town} junctions"
        );
        assert!(net.driving_lanes().count() > 50, "{town} driving lanes");
        if town != "Town06" {
            // Town06 is a highway town without sidewalks.
            assert!(
                net.lane_ids()
                    .any(|l| net.lane(l).kind == LaneType::Sidewalk),
                "{town} sidewalks"
            );
        }
    }
}

/// Every row of the libOpenDRIVE reference (Town01) within 1 cm.
#[test]
fn town01_lane_centres_match_libopendrive() {
    let net = load("Town01");
    let csv = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../assets/reference/Town01_lane_centers_libOpenDRIVE.csv"
    ))
    .unwrap();
    let (mut max_xy, mut max_t, mut max_hdg, mut rows) = (0.0f64, 0.0f64, 0.0f64, 0);
    for line in csv.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let num = |i: usize| f[i].parse::<f64>().unwrap();
        let road = net.road_index(f[0]).expect("road");
        let s0 = num(2);
        let section = net.roads()[road]
            .sections
            .iter()
            .position(|s| (s.s - s0).abs() < 1e-6)
            .expect("section");
        let lane = LaneRef {
            road,
            section,
            lane: f[3].parse().unwrap(),
        };
        let id = net.lane_id(lane).expect("lane");
        assert_eq!(net.lane(id).kind.as_str(), f[4]);
        let s = num(5);
        let (ti, to) = net.lane_borders(lane, s).unwrap();
        max_t = max_t.max((ti - num(6)).abs()).max((to - num(7)).abs());
        let c = net.lane_center(lane, s).unwrap();
        max_xy = max_xy.max((c.x - num(9)).hypot(c.y - num(10)));
        let rp = net.reference_point(road, s).unwrap();
        max_hdg = max_hdg.max((rp.hdg - num(12)).sin().abs());
        rows += 1;
    }
    println!(
        "{rows} rows: max |xy| error {max_xy:.3e} m, max |t| error {max_t:.3e} m, max hdg error {max_hdg:.3e}"
    );
    assert!(rows > 4000);
    assert!(max_xy < 0.01 && max_t < 0.01 && max_hdg < 1e-6);
}

#[test]
fn geometries_and_lane_links_join_up() {
    for town in TOWNS {
        let net = load(town);
        let mut worst_geom = 0.0f64;
        for road in net.roads() {
            for w in road.geometries.windows(2) {
                let end = tarmac_map::geometry::geometry_at(&w[0], w[0].length);
                worst_geom = worst_geom.max((end.x - w[1].x).hypot(end.y - w[1].y));
            }
        }
        let (mut worst_link, mut links) = (0.0f64, 0);
        for id in net.driving_lanes() {
            let last = *net.centerline(id).last().unwrap();
            for &n in net.successors(id) {
                let first = net.centerline(n)[0];
                worst_link = worst_link.max((last.x - first.x).hypot(last.y - first.y));
                links += 1;
            }
        }
        println!(
            "{town}: worst geometry gap {worst_geom:.2e} m, worst lane link gap {worst_link:.2e} m over {links} links"
        );
        assert!(worst_geom < 0.01, "{town} geometry gap {worst_geom}");
        assert!(worst_link < 0.01, "{town} lane link gap {worst_link}");
        assert!(links > 100);
    }
}

#[test]
fn driving_lanes_are_finely_sampled_and_mostly_connected() {
    for town in TOWNS {
        let net = load(town);
        let mut dead_ends = 0;
        let mut total = 0;
        for id in net.driving_lanes() {
            let c = net.centerline(id);
            assert!(c.len() >= 2);
            for w in c.windows(2) {
                let d = (w[1].x - w[0].x).hypot(w[1].y - w[0].y);
                assert!(d <= tarmac_map::SAMPLE_STEP + 1e-9, "{town}: spacing {d}");
                assert!((w[1].dist - w[0].dist - d).abs() < 1e-9);
            }
            // Heading points along the polyline.
            let (a, b) = (c[0], c[1]);
            if (b.x - a.x).hypot(b.y - a.y) > 0.05 {
                let dir = (b.y - a.y).atan2(b.x - a.x);
                assert!(
                    (dir - a.yaw).cos() > 0.99,
                    "{town}: lane {:?} heading",
                    net.lane(id).lane_ref
                );
            }
            total += 1;
            if net.successors(id).is_empty() || net.predecessors(id).is_empty() {
                dead_ends += 1;
            }
        }
        println!("{town}: {dead_ends} of {total} driving lanes lack a successor or predecessor");
        assert!(
            dead_ends * 10 < total,
            "{town}: {dead_ends} dead ends of {total}"
        );
    }
}

/// Town04's road 39 (heading east at y −37.5) passes over road 47 (heading south at x −5.6)
/// on a bridge: the two cross in the plan, and their heights, from the elevation profiles, put
/// them on different levels; a query at one level sees only its own lane.
#[test]
fn town04_bridge_and_the_road_under_it_are_on_different_levels() {
    let net = load("Town04");
    let (x, y) = (-5.6, -37.5);
    let on_road = |id: &str| {
        let road = net.road_index(id).expect("road in Town04");
        net.lanes_at(x, y)
            .into_iter()
            .find(|&l| net.lane(l).lane_ref.road == road && net.lane(l).kind == LaneType::Driving)
            .unwrap_or_else(|| panic!("a driving lane of road {id} at the crossing"))
    };
    let (under, over) = (on_road("47"), on_road("39"));
    let (z_under, z_over) = (net.height_on(under, x, y), net.height_on(over, x, y));
    assert!(
        z_over - z_under > 2.0 * tarmac_map::LEVEL_SEPARATION,
        "heights {z_under} and {z_over}"
    );
    let low = net.lanes_at_level(x, y, z_under);
    let high = net.lanes_at_level(x, y, z_over);
    assert!(low.contains(&under) && !low.contains(&over));
    assert!(high.contains(&over) && !high.contains(&under));
    // A flat town stays at height 0.
    let flat = load("Town01");
    for id in flat.driving_lanes().take(50) {
        assert!(flat.centerline(id).iter().all(|c| c.z == 0.0));
    }
}
