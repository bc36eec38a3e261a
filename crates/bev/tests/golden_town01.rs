//! Golden tests of the BEV renderer on CARLA's Town01 (issue 4, "Must show").

use std::sync::{Arc, OnceLock};

use tarmac_bev::compare::{downsample_any, not_within_one_pixel};
use tarmac_bev::raster::{Affine, BitPlane, Rasterizer};
use tarmac_bev::{
    BevConfig, BevFrame, BevRenderer, Channel, Ego, FrameInput, LightState, MapLayers, Pedestrian,
    VehicleBox,
};
use tarmac_map::{LaneId, LaneType, RoadMarkType, RoadNetwork, Side, Surface};

const TOWN01: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../assets/maps/Town01.xodr");

struct Fixture {
    net: RoadNetwork,
    layers: Arc<MapLayers>,
    layers_coarse: Arc<MapLayers>,
}

fn fixture() -> &'static Fixture {
    static F: OnceLock<Fixture> = OnceLock::new();
    F.get_or_init(|| {
        let net = RoadNetwork::from_file(TOWN01).expect("Town01 loads");
        let layers = Arc::new(MapLayers::build(&net, 0.2).unwrap());
        let layers_coarse = Arc::new(MapLayers::build(&net, 0.4).unwrap());
        Fixture {
            net,
            layers,
            layers_coarse,
        }
    })
}

/// A pose on a long straight driving lane outside junctions, with at least 45 m of the same lane
/// ahead, one lane per direction: `(lane, x, y, yaw)`.
fn straight_pose(net: &RoadNetwork) -> (LaneId, f64, f64, f64) {
    for lane in net.driving_lanes() {
        let info = net.lane(lane);
        if info.junction.is_some() || info.length < 60.0 {
            continue;
        }
        // One lane per direction: the left neighbour is the oncoming lane.
        let oncoming_left = net
            .neighbor(lane, Side::Left)
            .is_some_and(|nb| !nb.same_direction && net.lane(nb.lane).kind == LaneType::Driving);
        if !oncoming_left
            || net
                .neighbor(lane, Side::Right)
                .is_some_and(|nb| net.lane(nb.lane).kind == LaneType::Driving)
        {
            continue;
        }
        let c = net.centerline(lane);
        let straight = c.iter().all(|p| (p.yaw - c[0].yaw).abs() < 1e-6);
        if straight {
            let p = c.iter().find(|p| p.dist >= 5.0).unwrap();
            return (lane, p.x, p.y, p.yaw);
        }
    }
    panic!("Town01 has a straight lane");
}

fn render(
    layers: &Arc<MapLayers>,
    config: BevConfig,
    input: &FrameInput<'_>,
    route: Option<&[LaneId]>,
) -> BevFrame {
    let mut r = BevRenderer::new(layers.clone(), config).unwrap();
    if let Some(route) = route {
        r.set_route_lanes(&fixture().net, route);
    }
    let mut f = BevFrame::for_config(r.config());
    r.render(input, &mut f).unwrap();
    f
}

fn input(ego: Ego) -> FrameInput<'static> {
    FrameInput {
        ego,
        vehicles: &[],
        pedestrians: &[],
        lights: &[],
    }
}

/// The exact (polygon-filled) view of `shapes` with a one-pixel margin, for
/// [`not_within_one_pixel`].
fn exact_with_margin(
    ego: &Ego,
    config: &BevConfig,
    draw: impl Fn(&mut Rasterizer, &mut BitPlane, &Affine),
) -> BevFrame {
    let (h, w) = (config.height + 2, config.width + 2);
    let mut f = BevFrame::new(1, h, w);
    let map = Affine::ego_bev(ego.x, ego.y, ego.yaw, h - 1, w, config.meters_per_pixel);
    let mut plane = BitPlane::new(f.channel_words_mut(0), h, w);
    draw(&mut Rasterizer::new(), &mut plane, &map);
    f
}

fn world_of_pixel(ego: &Ego, config: &BevConfig, i: usize, j: usize) -> (f64, f64) {
    let (fwd, left) = config.pixel_center(i, j);
    let (s, c) = ego.yaw.sin_cos();
    (ego.x + fwd * c - left * s, ego.y + fwd * s + left * c)
}

#[test]
fn straight_road_matches_the_map() {
    let fx = fixture();
    let (_, x, y, yaw) = straight_pose(&fx.net);
    let ego = Ego::new(x, y, yaw);
    let config = BevConfig::default();
    let f = render(&fx.layers, config.clone(), &input(ego), None);
    let road = Channel::Road.index();
    assert!(f.count(road) > 2000, "a road is in view");
    assert!(f.count(Channel::Offroad.index()) > 2000, "so is offroad");

    // Road equals exact filling of the driving-lane polygons, within one pixel.
    let exact = exact_with_margin(&ego, &config, |rz, plane, map| {
        for lane in fx.net.driving_lanes() {
            rz.fill_polygon_mapped(plane, map, &fx.net.lane_polygon(lane));
        }
    });
    assert_eq!(not_within_one_pixel(&exact, 0, &f, road), vec![]);

    // ... and equals the map's own point query (`surface_at`) within one pixel.
    let mut truth = BevFrame::new(1, config.height, config.width);
    for i in 0..config.height {
        for j in 0..config.width {
            let (wx, wy) = world_of_pixel(&ego, &config, i, j);
            truth.set(
                0,
                i,
                j,
                matches!(fx.net.surface_at(wx, wy), Surface::Driving(_)),
            );
        }
    }
    assert_eq!(not_within_one_pixel(&truth, 0, &f, road), vec![]);

    // Markings equal exact strokes of the map's painted lines, within one pixel, and every
    // marking pixel lies on a lane border.
    let marks = Channel::LaneMarkings.index();
    assert!(
        f.count(marks) > 40,
        "the broken centre line is painted here"
    );
    let exact = exact_with_margin(&ego, &config, |rz, plane, map| {
        for m in fx.net.road_marks() {
            if !matches!(
                m.kind,
                RoadMarkType::Curb | RoadMarkType::None | RoadMarkType::Grass | RoadMarkType::Other
            ) {
                rz.stroke_polyline_mapped(plane, map, &m.points, m.width.max(0.2));
            }
        }
    });
    assert_eq!(not_within_one_pixel(&exact, 0, &f, marks), vec![]);
    let borders: Vec<[f64; 2]> = fx
        .net
        .lane_ids()
        .flat_map(|l| {
            let (a, b) = fx.net.lane_border_polylines(l);
            a.iter().chain(b).copied().collect::<Vec<_>>()
        })
        .collect();
    for i in 0..config.height {
        for j in 0..config.width {
            if f.get(marks, i, j) {
                let (wx, wy) = world_of_pixel(&ego, &config, i, j);
                let d = borders
                    .iter()
                    .map(|p| (p[0] - wx).hypot(p[1] - wy))
                    .fold(f64::INFINITY, f64::min);
                assert!(
                    d < 0.45,
                    "marking pixel ({i}, {j}) is {d} m from any lane border sample"
                );
            }
        }
    }

    // Offroad is exactly NOT road.
    for i in 0..config.height {
        for j in 0..config.width {
            assert_ne!(f.get(road, i, j), f.get(Channel::Offroad.index(), i, j));
        }
    }
}

#[test]
fn vehicle_ten_ahead_two_left_lands_on_expected_pixels() {
    let fx = fixture();
    let (_, x, y, yaw0) = straight_pose(&fx.net);
    // Any heading: the box is placed in the ego frame, so the pixels must not depend on it.
    for yaw in [yaw0, yaw0 + std::f64::consts::FRAC_PI_6, -2.0] {
        let (s, c) = f64::sin_cos(yaw);
        let (fwd, left) = (10.0, 2.0);
        let v = VehicleBox {
            x: x + fwd * c - left * s,
            y: y + fwd * s + left * c,
            yaw,
            length: 4.0,
            width: 2.0,
        };
        let ego = Ego::new(x, y, yaw);
        let inp = FrameInput {
            ego,
            vehicles: &[v],
            pedestrians: &[],
            lights: &[],
        };
        let f = render(&fx.layers, BevConfig::default(), &inp, None);
        // fwd ∈ (8, 12) ⇔ rows 132..=151; left ∈ (1, 3) ⇔ columns 81..=90.
        let veh = Channel::Vehicles.index();
        for i in 0..192 {
            for j in 0..192 {
                let want = (132..=151).contains(&i) && (81..=90).contains(&j);
                assert_eq!(
                    f.get(veh, i, j),
                    want,
                    "vehicle pixel ({i}, {j}) at yaw {yaw}"
                );
            }
        }
        // The agent: the ego box centred on the reference point, front half in view:
        // fwd ∈ (0, 2.45) ⇔ rows 180..=191; left ∈ (-1.05, 1.05) ⇔ columns 91..=100.
        let agent = Channel::Agent.index();
        for i in 0..192 {
            for j in 0..192 {
                let want = (180..=191).contains(&i) && (91..=100).contains(&j);
                assert_eq!(f.get(agent, i, j), want, "agent pixel ({i}, {j})");
            }
        }
    }
}

#[test]
fn rotated_ego_gives_the_rotated_picture() {
    let fx = fixture();
    let (_, x, y, yaw) = straight_pose(&fx.net);
    let rot = 30f64.to_radians();
    let config = BevConfig::default();
    let peds = [Pedestrian {
        x: x + 6.0 * yaw.cos(),
        y: y + 6.0 * yaw.sin(),
        radius: 0.5,
    }];
    let frame_at = |yaw: f64| {
        let inp = FrameInput {
            ego: Ego::new(x, y, yaw),
            vehicles: &[],
            pedestrians: &peds,
            lights: &[],
        };
        render(&fx.layers, config.clone(), &inp, None)
    };
    let a = frame_at(yaw);
    let b = frame_at(yaw + rot);
    let (h, w) = (config.height, config.width);
    let mut compared = 0;
    let mut road_b = 0;
    for ch in [Channel::Road, Channel::LaneMarkings, Channel::Pedestrians] {
        let c = ch.index();
        for i in 0..h {
            for j in 0..w {
                // Pixel (i, j) of `b` seen from `a`: rotate its ego-frame centre by +30°.
                let (fwd, left) = config.pixel_center(i, j);
                let (s, co) = rot.sin_cos();
                let (fa, la) = (fwd * co - left * s, fwd * s + left * co);
                let (u, v) = config.ego_to_pixel(fa, la);
                let (ja, ia) = (u.floor() as i64, v.floor() as i64);
                if ia < 1 || ja < 1 || ia >= h as i64 - 1 || ja >= w as i64 - 1 {
                    continue;
                }
                compared += 1;
                road_b += usize::from(ch == Channel::Road && b.get(c, i, j));
                let want = b.get(c, i, j);
                let near = (ia - 1..=ia + 1)
                    .any(|p| (ja - 1..=ja + 1).any(|q| a.get(c, p as usize, q as usize) == want));
                assert!(
                    near,
                    "{ch:?} pixel ({i}, {j}) of the rotated frame has no match"
                );
            }
        }
    }
    assert!(compared > 20_000 && road_b > 1000);
    // The rotation is real: the frames differ.
    assert_ne!(a.channel_words(0), b.channel_words(0));
}

#[test]
fn red_light_lanes_switch_channels_when_green() {
    let fx = fixture();
    let layers = &fx.layers;
    let (k, light) = layers
        .lights()
        .iter()
        .enumerate()
        .find(|(_, l)| !l.lanes.is_empty())
        .expect("Town01 has traffic lights with stop lines");
    let stop = fx.net.signal(&light.signal_id).unwrap().stops[0];
    // Ego 8 m before the stop line, facing along the governed lane.
    let (s, c) = stop.pose.yaw.sin_cos();
    let ego = Ego::new(stop.pose.x - 8.0 * c, stop.pose.y - 8.0 * s, stop.pose.yaw);
    let mut states = vec![LightState::Off; layers.lights().len()];
    let mut r = BevRenderer::new(layers.clone(), BevConfig::default()).unwrap();
    let mut red = BevFrame::for_config(r.config());
    states[k] = LightState::Red;
    r.render(
        &FrameInput {
            lights: &states,
            ..input(ego)
        },
        &mut red,
    )
    .unwrap();
    let mut green = BevFrame::for_config(r.config());
    states[k] = LightState::Green;
    r.render(
        &FrameInput {
            lights: &states,
            ..input(ego)
        },
        &mut green,
    )
    .unwrap();

    let (ry, g) = (Channel::RedYellowLanes.index(), Channel::GreenLanes.index());
    let (ryl, gl) = (
        Channel::RedYellowLights.index(),
        Channel::GreenLights.index(),
    );
    assert!(
        red.count(ry) > 200,
        "the red light's lanes are drawn: {}",
        red.count(ry)
    );
    assert_eq!(red.count(g), 0);
    assert!(red.count(ryl) > 10 && red.count(gl) == 0);
    assert_eq!(green.count(ry), 0);
    assert_eq!(
        green.channel_words(g),
        red.channel_words(ry),
        "same area, other channel"
    );
    assert_eq!(green.channel_words(gl), red.channel_words(ryl));
    // Yellow draws like red; everything else is untouched by the switch.
    states[k] = LightState::Yellow;
    let mut yellow = BevFrame::for_config(r.config());
    r.render(
        &FrameInput {
            lights: &states,
            ..input(ego)
        },
        &mut yellow,
    )
    .unwrap();
    assert_eq!(yellow, red);
    for ch in [
        Channel::Road,
        Channel::LaneMarkings,
        Channel::Offroad,
        Channel::OtherLanes,
    ] {
        assert_eq!(
            red.channel_words(ch.index()),
            green.channel_words(ch.index())
        );
    }
}

#[test]
fn offroad_is_the_exact_complement_of_road_everywhere() {
    let fx = fixture();
    let config = BevConfig::default();
    let mut r = BevRenderer::new(fx.layers.clone(), config.clone()).unwrap();
    let mut f = BevFrame::for_config(&config);
    let lanes: Vec<LaneId> = fx.net.driving_lanes().collect();
    for (n, lane) in lanes.iter().step_by(7).enumerate() {
        let c = fx.net.centerline(*lane);
        let p = c[c.len() / 2];
        let ego = Ego::new(p.x + (n % 3) as f64, p.y, p.yaw + n as f64 * 0.37);
        r.render(&input(ego), &mut f).unwrap();
        let (road, off) = (f.channel_words(0), f.channel_words(11));
        for (k, (a, b)) in road.iter().zip(off).enumerate() {
            assert_eq!(a & b, 0);
            assert_eq!(a | b, f.row_tail_mask(k % f.words_per_row()));
        }
    }
}

#[test]
fn non_finite_ego_is_an_error_and_bad_actors_are_skipped() {
    let fx = fixture();
    let mut r = BevRenderer::new(fx.layers.clone(), BevConfig::default()).unwrap();
    let mut f = BevFrame::for_config(r.config());
    assert!(
        r.render(&input(Ego::new(f64::NAN, 0.0, 0.0)), &mut f)
            .is_err()
    );
    let (_, x, y, yaw) = straight_pose(&fx.net);
    let bad = [VehicleBox {
        x: f64::NAN,
        y,
        yaw,
        length: 4.0,
        width: 2.0,
    }];
    let inp = FrameInput {
        vehicles: &bad,
        ..input(Ego::new(x, y, yaw))
    };
    r.render(&inp, &mut f).unwrap();
    assert_eq!(f.count(Channel::Vehicles.index()), 0);
}

#[test]
fn coarse_render_equals_fine_render_downsampled() {
    let fx = fixture();
    let (lane, x, y, yaw) = straight_pose(&fx.net);
    let (s, c) = yaw.sin_cos();
    let vehicles = [
        VehicleBox {
            x: x + 12.0 * c,
            y: y + 12.0 * s,
            yaw: yaw + 0.3,
            length: 4.5,
            width: 1.9,
        },
        VehicleBox {
            x: x + 25.0 * c - 3.5 * s,
            y: y + 25.0 * s + 3.5 * c,
            yaw: yaw + 3.1,
            length: 4.0,
            width: 1.8,
        },
    ];
    let peds = [Pedestrian {
        x: x + 18.0 * c + 6.0 * s,
        y: y + 18.0 * s - 6.0 * c,
        radius: 0.4,
    }];
    let lights = vec![LightState::Red; fx.layers.lights().len()];
    for ego_yaw in [yaw, yaw + 0.4] {
        let inp = FrameInput {
            ego: Ego::new(x, y, ego_yaw),
            vehicles: &vehicles,
            pedestrians: &peds,
            lights: &lights,
        };
        let fine = render(&fx.layers, BevConfig::default(), &inp, Some(&[lane]));
        let coarse = render(
            &fx.layers_coarse,
            BevConfig::full_at(96).unwrap(),
            &inp,
            Some(&[lane]),
        );
        let down = downsample_any(&fine, 2);
        for ch in Channel::ALL {
            let k = ch.index();
            let a = not_within_one_pixel(&down, k, &coarse, k);
            let b = not_within_one_pixel(&coarse, k, &down, k);
            assert!(
                a.is_empty() && b.is_empty(),
                "{ch:?} at yaw {ego_yaw}: {a:?} / {b:?}"
            );
        }
        assert!(coarse.count(Channel::Vehicles.index()) > 20);
        assert!(coarse.count(Channel::RouteLanes.index()) > 200);
    }
}

#[test]
fn route_lanes_and_other_lanes_split_the_road() {
    let fx = fixture();
    let (lane, x, y, yaw) = straight_pose(&fx.net);
    let config = BevConfig::default();
    let mut r = BevRenderer::new(fx.layers.clone(), config.clone()).unwrap();
    // The lane's centreline as a route polyline finds that lane.
    let route: Vec<[f64; 2]> = fx.net.centerline(lane).iter().map(|p| [p.x, p.y]).collect();
    let found = r.set_route_polyline(&fx.net, &route);
    assert_eq!(found, vec![lane]);
    assert!(r.route_lanes().contains(&lane));
    let mut f = BevFrame::for_config(&config);
    r.render(&input(Ego::new(x, y, yaw)), &mut f).unwrap();
    let (route_c, other_c, road_c) = (
        Channel::RouteLanes.index(),
        Channel::OtherLanes.index(),
        Channel::Road.index(),
    );
    // Straight ahead (10 m, centre column) is the route lane; across the centre line (one lane
    // width to the left, the oncoming lane) is another lane.
    let width = fx.net.centerline(lane)[0].width;
    let (i, j) = (141, 95);
    assert!(f.get(route_c, i, j) && !f.get(other_c, i, j));
    let jl = (95.5 - width / 0.2).round() as usize;
    assert!(
        f.get(other_c, i, jl) && !f.get(route_c, i, jl),
        "oncoming lane at column {jl}"
    );
    // Every route or other pixel is road.
    for i in 0..192 {
        for j in 0..192 {
            if f.get(route_c, i, j) || f.get(other_c, i, j) {
                assert!(f.get(road_c, i, j));
            }
        }
    }
}

/// A route segment far longer than the map (`[[0, 0], [1e10, 1e10]]` in a scene file) is probed
/// only where it crosses the map: one off the map returns at once with no lanes, and one 2e10 m
/// long through a lane, along it, still finds that lane. (Probing all of it took minutes.)
#[test]
fn a_route_segment_far_longer_than_the_map_is_probed_only_over_the_map() {
    let fx = fixture();
    let (lane, x, y, yaw) = straight_pose(&fx.net);
    let mut r = BevRenderer::new(fx.layers.clone(), BevConfig::default()).unwrap();
    assert!(
        r.set_route_polyline(&fx.net, &[[1e9, 1e9], [1e10, 1e10]])
            .is_empty()
    );
    let (c, s) = (yaw.cos(), yaw.sin());
    let far = [[x - 1e10 * c, y - 1e10 * s], [x + 1e10 * c, y + 1e10 * s]];
    assert!(r.set_route_polyline(&fx.net, &far).contains(&lane));
}
