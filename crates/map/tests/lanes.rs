//! The lane graph and neighbour relations.

use tarmac_map::{LaneType, RoadMarkType, RoadNetwork, Side};

fn load(name: &str) -> RoadNetwork {
    RoadNetwork::from_file(format!(
        "{}/../../assets/maps/{name}.xodr",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap()
}

#[test]
fn successors_continue_in_travel_direction() {
    for town in ["Town01", "Town03", "Town10HD"] {
        let net = load(town);
        let mut junction_links = 0;
        for id in net.driving_lanes() {
            let last = *net.centerline(id).last().unwrap();
            for &n in net.successors(id) {
                assert!(net.predecessors(n).contains(&id));
                let first = net.centerline(n)[0];
                assert!(
                    (last.yaw - first.yaw).cos() > 0.9,
                    "{town}: {:?} → {:?} turns back",
                    net.lane(id).lane_ref,
                    net.lane(n).lane_ref
                );
                if net.lane(n).junction.is_some() && net.lane(id).junction.is_none() {
                    junction_links += 1;
                }
            }
        }
        assert!(
            junction_links > 20,
            "{town}: {junction_links} links into junctions"
        );
    }
}

#[test]
fn neighbours_and_lane_change_rules() {
    let (mut legal, mut illegal, mut opposite) = (0, 0, 0);
    for town in ["Town03", "Town04", "Town05", "Town10HD"] {
        let net = load(town);
        for id in net.driving_lanes() {
            for side in [Side::Left, Side::Right] {
                let Some(nb) = net.neighbor(id, side) else {
                    continue;
                };
                // Neighbour relation is symmetric (left of A is B ⇔ right of B is A for same direction).
                if nb.same_direction {
                    let back = match side {
                        Side::Left => Side::Right,
                        Side::Right => Side::Left,
                    };
                    assert_eq!(net.neighbor(nb.lane, back).map(|b| b.lane), Some(id));
                }
                let s_mid = 0.5 * (net.lane(id).s_start + net.lane(id).s_end);
                if !nb.same_direction {
                    opposite += 1;
                    assert!(!nb.change_allowed_at(s_mid));
                } else if net.lane(nb.lane).kind == LaneType::Driving {
                    if nb.change_allowed_at(s_mid) {
                        legal += 1;
                        let m = nb.marks.iter().rev().find(|m| m.s_start <= s_mid).unwrap();
                        assert!(
                            matches!(m.kind, RoadMarkType::Broken | RoadMarkType::None),
                            "{:?}",
                            m.kind
                        );
                    } else {
                        illegal += 1;
                    }
                }
            }
        }
    }
    println!("legal {legal}, illegal {illegal}, opposite {opposite}");
    assert!(legal > 50 && illegal > 0 && opposite > 50);
    let net = load("Town10HD");
    // Travel-left of a right lane (forward) points to the larger t: its left border side.
    let id = net
        .driving_lanes()
        .find(|&l| net.lane(l).forward && net.neighbor(l, Side::Left).is_some())
        .unwrap();
    let nb = net.neighbor(id, Side::Left).unwrap().lane;
    let r = net.lane(id).lane_ref;
    assert!(net.lane(nb).lane_ref.lane > r.lane);
}

#[test]
fn left_hand_traffic_road_is_mirrored() {
    let text = include_str!("../../../assets/maps/small/Stencil.xodr");
    let rht = RoadNetwork::from_bytes(text.as_bytes(), "s.xodr").unwrap();
    let lht = RoadNetwork::from_bytes(
        text.replace(r#"junction="-1""#, r#"junction="-1" rule="LHT""#)
            .as_bytes(),
        "s.xodr",
    )
    .unwrap();
    let a = rht.driving_lanes().next().unwrap();
    let b = lht.driving_lanes().next().unwrap();
    assert!(rht.lane(a).forward && !lht.lane(b).forward);
    assert!(rht.centerline(a)[0].s < 1e-9 && lht.centerline(b)[0].s > 21.0);
    assert!((lht.centerline(b)[0].yaw.abs() - std::f64::consts::PI).abs() < 1e-9);
}

#[test]
fn crossing_rules_follow_lane_change_attribute_then_type() {
    use tarmac_map::crossing_allowed;
    use tarmac_map::model::{LaneChange, RoadMark, RoadMarkColor};
    let mark = |kind, lane_change| RoadMark {
        s_offset: 0.0,
        kind,
        weight: None,
        color: RoadMarkColor::White,
        width: None,
        lane_change,
        lines: Vec::new(),
    };
    assert!(crossing_allowed(&mark(RoadMarkType::Broken, None), -1, -2));
    assert!(!crossing_allowed(&mark(RoadMarkType::Solid, None), -1, -2));
    assert!(!crossing_allowed(
        &mark(RoadMarkType::Broken, Some(LaneChange::None)),
        -1,
        -2
    ));
    assert!(crossing_allowed(
        &mark(RoadMarkType::Solid, Some(LaneChange::Both)),
        -1,
        -2
    ));
    let inc = mark(RoadMarkType::SolidBroken, Some(LaneChange::Increase));
    assert!(crossing_allowed(&inc, -2, -1) && !crossing_allowed(&inc, -1, -2));
    let dec = mark(RoadMarkType::BrokenSolid, Some(LaneChange::Decrease));
    assert!(crossing_allowed(&dec, 2, 1) && !crossing_allowed(&dec, 1, 2));
}

#[test]
fn network_is_shareable_across_threads() {
    fn assert_send_sync<T: Send + Sync>() {}
    assert_send_sync::<RoadNetwork>();
    // Lazily built parts (query index, road marks) are built once even when raced.
    let net = std::sync::Arc::new(load("Town01"));
    let id = net.driving_lanes().next().unwrap();
    let p = net.centerline(id)[3];
    let handles: Vec<_> = (0..4)
        .map(|_| {
            let net = net.clone();
            std::thread::spawn(move || {
                (
                    net.nearest_driving_lane(p.x, p.y).unwrap().lane,
                    net.road_marks().len(),
                )
            })
        })
        .collect();
    let results: Vec<_> = handles.into_iter().map(|h| h.join().unwrap()).collect();
    assert!(results.iter().all(|r| *r == results[0] && r.0 == id));
}
