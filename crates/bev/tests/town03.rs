//! Town03: lights on a map without traffic-light signals (one inferred light per incoming road of
//! each junction, with the simulator's ids), scene JSON rendering with light ids, and route lanes
//! on multi-lane roads.

use std::path::Path;
use std::sync::Arc;

use tarmac_bev::{BevConfig, BevFrame, BevRenderer, Channel, MapLayers, Scene, default_lights};
use tarmac_map::{LaneType, RoadNetwork, Side};

#[test]
fn town03_lights_are_inferred_per_incoming_road() {
    let net = RoadNetwork::from_file(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../assets/maps/Town03.xodr"
    ))
    .unwrap();
    assert_eq!(
        net.traffic_lights().count(),
        0,
        "this Town03 revision has no light signals"
    );
    let specs = default_lights(&net);
    assert!(specs.len() >= 20, "{} lights", specs.len());
    for s in &specs {
        let (junction, road) = s.id.split_once('/').expect("'<junction>/<road>' id");
        assert!(net.junctions().iter().any(|j| j.id == junction));
        assert!(net.road_index(road).is_some());
        assert!(!s.lanes.is_empty());
        for &l in &s.lanes {
            assert!(
                net.lane(l).junction.is_some(),
                "{} governs junction lanes",
                s.id
            );
        }
    }

    // A scene with that light red, the ego 6 m before its first stop line.
    let layers = Arc::new(MapLayers::build(&net, 0.2).unwrap());
    let light = &layers.lights()[0];
    let start = net.centerline(light.lanes[0])[0];
    let (sn, cs) = start.yaw.sin_cos();
    let json = format!(
        r#"{{"town": "Town03", "ego": {{"x": {}, "y": {}, "yaw": {}}}, "lights": {{"{}": "red"}}}}"#,
        start.x - 6.0 * cs,
        start.y - 6.0 * sn,
        start.yaw,
        light.signal_id
    );
    let scene = Scene::from_json(&json, Path::new("scene.json")).unwrap();
    let mut r = BevRenderer::new(layers.clone(), BevConfig::default()).unwrap();
    let mut f = BevFrame::for_config(r.config());
    r.render_scene(&net, &scene, Path::new("scene.json"), &mut f)
        .unwrap();
    assert!(f.count(Channel::RedYellowLanes.index()) > 100);
    assert!(f.count(Channel::RedYellowLights.index()) > 5);
    assert_eq!(f.count(Channel::GreenLanes.index()), 0);

    // An unknown id is an error naming the file and the key.
    let bad = Scene::from_json(
        r#"{"town": "Town03", "ego": {"x": 0, "y": 0, "yaw": 0}, "lights": {"nope": "green"}}"#,
        Path::new("bad.json"),
    )
    .unwrap();
    let e = r
        .render_scene(&net, &bad, Path::new("bad.json"), &mut f)
        .unwrap_err()
        .to_string();
    assert!(e.contains("bad.json") && e.contains("lights.nope"), "{e}");
}

#[test]
fn route_lanes_include_lane_change_targets() {
    let net = RoadNetwork::from_file(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../assets/maps/Town03.xodr"
    ))
    .unwrap();
    // A non-junction driving lane with a same-direction driving neighbour it may change into.
    let (lane, target) = net
        .driving_lanes()
        .filter(|&l| net.lane(l).junction.is_none())
        .find_map(|l| {
            let nb = net.neighbor(l, Side::Left)?;
            let ok = nb.same_direction
                && net.lane(nb.lane).kind == LaneType::Driving
                && nb.marks.iter().any(|m| m.crossing_allowed);
            ok.then_some((l, nb.lane))
        })
        .expect("Town03 has multi-lane carriageways");
    let layers = Arc::new(MapLayers::build(&net, 0.2).unwrap());
    let mut r = BevRenderer::new(layers, BevConfig::default()).unwrap();
    r.set_route_lanes(&net, &[lane]);
    assert!(r.route_lanes().contains(&lane) && r.route_lanes().contains(&target));
    for &l in r.route_lanes() {
        assert_eq!(net.lane(l).kind, LaneType::Driving);
    }
    r.set_route_lane_set(&[lane]);
    assert_eq!(r.route_lanes(), &[lane]);

    // Rendered from the lane's middle: the neighbour's pixels are route lanes when it is a target.
    let c = net.centerline(lane);
    let p = c[c.len() / 2];
    let ego = tarmac_bev::Ego::new(p.x, p.y, p.yaw);
    let input = tarmac_bev::FrameInput {
        ego,
        vehicles: &[],
        pedestrians: &[],
        lights: &[],
    };
    let mut only = BevFrame::for_config(r.config());
    r.render(&input, &mut only).unwrap();
    r.set_route_lanes(&net, &[lane]);
    let mut with = BevFrame::for_config(r.config());
    r.render(&input, &mut with).unwrap();
    let route = Channel::RouteLanes.index();
    assert!(
        with.count(route) > only.count(route) + 500,
        "{} vs {}",
        with.count(route),
        only.count(route)
    );
}

/// Pixels of `frame` set in both channels `a` and `b`.
fn both(frame: &BevFrame, a: Channel, b: Channel) -> usize {
    let (h, w) = (frame.height(), frame.width());
    (0..h)
        .flat_map(|i| (0..w).map(move |j| (i, j)))
        .filter(|&(i, j)| frame.get(a.index(), i, j) && frame.get(b.index(), i, j))
        .count()
}

#[test]
fn on_the_route_only_the_route_lanes_own_light_is_drawn() {
    let net = RoadNetwork::from_file(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../assets/maps/Town03.xodr"
    ))
    .unwrap();
    let layers = Arc::new(MapLayers::build(&net, 0.2).unwrap());
    let items = layers.items();
    // A junction lane governed by light `own` whose polygon a lane of another light crosses: the
    // centre-line point where it does.
    let (own, lane, at) = layers
        .lights()
        .iter()
        .enumerate()
        .flat_map(|(k, light)| light.lanes.iter().map(move |&l| (k, l)))
        .find_map(|(k, l)| {
            net.centerline(l).iter().find_map(|p| {
                let class = layers.raster().class_at(p.x, p.y);
                let crossed = layers.raster().classes()[class as usize].iter().any(|&m| {
                    matches!(items[m as usize], tarmac_bev::Item::LightArea(o)
                        if o != k && !layers.lights()[o].lanes.contains(&l))
                });
                crossed.then_some((k, l, *p))
            })
        })
        .expect("Town03's junction lanes cross lanes of other lights");
    let mut r = BevRenderer::new(layers.clone(), BevConfig::default()).unwrap();
    r.set_route_lane_set(&[lane]);
    let ego = tarmac_bev::Ego::new(at.x, at.y, at.yaw);
    let render = |r: &mut BevRenderer, own_state, others| {
        let mut lights = vec![others; layers.lights().len()];
        lights[own] = own_state;
        let input = tarmac_bev::FrameInput {
            ego,
            vehicles: &[],
            pedestrians: &[],
            lights: &lights,
        };
        let mut f = BevFrame::for_config(r.config());
        r.render(&input, &mut f).unwrap();
        f
    };
    use tarmac_bev::LightState::{Green, Red};
    // The ego's light green, every other red: its route is green, the crossing lanes red off it.
    let f = render(&mut r, Green, Red);
    assert_eq!(both(&f, Channel::RouteLanes, Channel::RedYellowLanes), 0);
    assert!(both(&f, Channel::RouteLanes, Channel::GreenLanes) > 100);
    assert!(f.count(Channel::RedYellowLanes.index()) > 100);
    // And the other way round.
    let f = render(&mut r, Red, Green);
    assert_eq!(both(&f, Channel::RouteLanes, Channel::GreenLanes), 0);
    assert!(both(&f, Channel::RouteLanes, Channel::RedYellowLanes) > 100);
    assert!(f.count(Channel::GreenLanes.index()) > 100);
    // Without a route, the crossing is drawn in both colours.
    r.set_route_lane_set(&[]);
    let f = render(&mut r, Green, Red);
    assert!(both(&f, Channel::GreenLanes, Channel::RedYellowLanes) > 0);
}
