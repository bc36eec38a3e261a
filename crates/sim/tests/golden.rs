//! Determinism golden: recorded hashes of the road views and of whole episodes on Town01, Town03,
//! Town07 and Town10HD (regular and dense traffic, pedestrians and jaywalkers, the expert or a
//! blind driver on sampled routes, a world without ego). Any change to the floating-point order
//! or the RNG call order of the simulator changes them; a refactor must leave them as they are.
//!
//! On a mismatch the test prints the whole table as it is now; after an intended behaviour
//! change, paste it over [`GOLDEN`] (and say so in the commit).

use std::fmt::Write as _;
use std::sync::Arc;

use tarmac_map::RoadNetwork;
use tarmac_route::RoutePlanner;
use tarmac_sim::Control;
use tarmac_sim::agent::{Agent, Observation};
use tarmac_sim::expert::Expert;
use tarmac_sim::hash::Fnv1a;
use tarmac_sim::roads::Roads;
use tarmac_sim::scenario::{RouteSpec, Scenario, TrafficLevel};
use tarmac_sim::world::World;

/// Steps after which the hashes are recorded; the last is the episode length.
const CHECKPOINTS: [u64; 6] = [1, 10, 100, 500, 1000, 3000];

/// How far the quick tests run (the `#[ignore]`d full ones run every checkpoint).
const QUICK_STEPS: u64 = 1000;

/// `(case, hashes)`: a town's roads digest, or an episode's `state_hash()` and event digest at
/// each checkpoint in turn.
const GOLDEN: &[(&str, &[u64])] = &[
    (
        "Town01/dense/blind/3",
        &[
            0x24a1d60f9fb7686f,
            0xf27dc37af46debb0,
            0x3234ce37d5a8ca33,
            0x3a5f949514d8aead,
            0x9d39f4e22b3b6a7f,
            0x7de86eb44ca5df12,
            0xae7c687ec2290a4f,
            0x1949a518a51ac191,
            0xdee624c35759a98a,
            0x1a5f317c5b4d579a,
            0x33fff5a6f2b2b857,
            0xae6c34286949a89b,
        ],
    ),
    (
        "Town01/dense/expert/2",
        &[
            0x633b646a42777ae3,
            0xe69dd58f45759955,
            0xb5b19922cf91790d,
            0x923656222544ed2d,
            0xa6eb92fbcd3bed03,
            0xaf053616bebded38,
            0xc7f973ffcb6598a0,
            0x3912d89bae96b3a9,
            0x79018d7beb750cf7,
            0x55d408c3626da7b5,
            0xa2d4fd26809ffe7f,
            0x0c3a8665ef9dc25a,
        ],
    ),
    (
        "Town01/regular/expert/1",
        &[
            0x0066ca209728e9fa,
            0xb4fcd4bfca52a717,
            0x1863dcf75802f0ea,
            0x74c149e463aca368,
            0x32816e3b9ec9c6a7,
            0xb6bc2042d81eec24,
            0x08dcaf230e8a1fa8,
            0xd60b95aea2026d72,
            0x7227b9b65eaf1f78,
            0x0012b50bf229532e,
            0x53edfc6a86c31700,
            0x2bbbfc4c14556632,
        ],
    ),
    ("Town01/roads", &[0xdbebef08a9b44d55]),
    (
        "Town03/crowded/expert/5",
        &[
            0x8546210d2b09f4e3,
            0x8ee142aca083f33a,
            0x4caa061e360b16ca,
            0x837d4ae29e5f8d69,
            0xae61530b73571e88,
            0x0695aa165d9b0e5e,
            0x1cf719429514e95e,
            0x8b50f07ebfc26ed2,
            0x122edbb19ee79f4d,
            0x72615b1b5e6e38cb,
            0x58a338ebcfca4987,
            0xb6b4f2a3f9e35633,
        ],
    ),
    (
        "Town03/dense/blind/3",
        &[
            0x3397c2fc1df0115e,
            0x37c840a16371c6a4,
            0x8fd82d86c168c51f,
            0xb7f5440b8070c7c8,
            0x5124c79be29ceb73,
            0x1af9f60ac72c6ff3,
            0xb8c5aed7120a4724,
            0x96391c250d4ea48b,
            0x93ec1b746c22bd7e,
            0x4e30c2e5c2b9c985,
            0x8b9b9b977863f509,
            0xa9a5c8c1d2ed9f4c,
        ],
    ),
    (
        "Town03/dense/expert/2",
        &[
            0x9c6431806cbcaf02,
            0x08ee445d69c2b1b6,
            0xa5fe3e27826971ad,
            0xd8175b837447c079,
            0x3c9cd36f0946a59a,
            0x1d336f3f7da475b6,
            0x89e5fcab768e0ec1,
            0xa798775012322759,
            0xb5ad0a1d3a8852cf,
            0x1e1dc011d49c17fd,
            0x50641b44f848608d,
            0x7d35af3aa259c9c2,
        ],
    ),
    (
        "Town03/dense/no-ego/4",
        &[
            0x52fb4957e644f381,
            0x26c90468d0233055,
            0xae65a6c4209ff577,
            0xcc30555ece94d3b3,
            0xbdb72e3119bb0a3f,
            0x64c70c515e99ad5e,
            0x65ee72567eb0bfa0,
            0x13ca3389b4ab9a53,
            0x6cf7c94c8a161a57,
            0x21b84903af860336,
            0x6098e949cd18784b,
            0xe6ac381fd87a4e4a,
        ],
    ),
    (
        "Town03/regular/expert/1",
        &[
            0xcad330badc412b63,
            0x5d06f79ecc8dcfe7,
            0x933f60aa28c6c4e0,
            0x5137ce71950a33d6,
            0x5219efdeb10e9731,
            0x94867cc6148b0c53,
            0xff235758ae3ca991,
            0x641b6f96956607ca,
            0x310e133b70beda76,
            0xa81b8ac66821e9fb,
            0xef8dc0968c3c7188,
            0xe778d5fc25ad4128,
        ],
    ),
    ("Town03/roads", &[0x74461db95bf6200d]),
    (
        "Town07/dense/blind/3",
        &[
            0x9ff1e4600ba3ef6b,
            0xa0b414f74a7ab97d,
            0x553ff2af9791ce7e,
            0xca0fb6b0c1cfca4c,
            0x437cd3313d291282,
            0x4e771d6e68afae07,
            0xe3a11cb38ae4f959,
            0xfdb7b017192de031,
            0xe262507eca3c6600,
            0xc60f4cc9b0a2e4ac,
            0x6d8c69704c158e2a,
            0x91b413e9583d1654,
        ],
    ),
    (
        "Town07/dense/expert/2",
        &[
            0x00bc43a0c194b6f6,
            0xf8bf4cfa17df83bb,
            0x011b539340ad8ef1,
            0x97228f3b994c0b82,
            0x43de645cc47db86f,
            0xfdb143f170a9cd38,
            0x1159f721719c65f0,
            0x86006bb8db62fdea,
            0x55cae68869e4d21f,
            0x92058de44bf9be4a,
            0xfa9ac29a0f3fef4e,
            0x543ab44e6c4b9f68,
        ],
    ),
    (
        "Town07/regular/expert/1",
        &[
            0x78c90d1426c8ad76,
            0xbd50c4bf2c8d4505,
            0xc8f2d32b09777508,
            0x92aadd4e7af95ae3,
            0x167bf8f5f7b83d69,
            0x5e046887544bf540,
            0x8771eb6fdc9fb532,
            0x42210eb0fd39e388,
            0xb8adf2a712666314,
            0xb8121962f987f185,
            0xc4c85f73f99d20f6,
            0x55b91bd9dc74c64d,
        ],
    ),
    ("Town07/roads", &[0x1923682133bea4f3]),
    (
        "Town10HD/crowded/blind/6",
        &[
            0x4dc6bca6aef5d6f8,
            0x1625c5fbf3f4b979,
            0x1a54ce89df73b41e,
            0x0a104c214b47ac6d,
            0x8aec3f07fd8d3d67,
            0x88ebfb4e1f4b6311,
            0x3d19e4c205703787,
            0x9c0aee9952c87488,
            0x89302e2fe91c5280,
            0x89e0e86497461e0c,
            0x764dc17bb1b005e1,
            0xc579d7a75d99144d,
        ],
    ),
    (
        "Town10HD/dense/blind/3",
        &[
            0x57e34c2b2a8dde4c,
            0x17c02578a876a740,
            0x4ec9cd46f67d02e5,
            0x9f1fcfe6ac72b858,
            0xcbab42a222780fcf,
            0xbacb04cd6c8ebde7,
            0xa2f0a777f92ab2f8,
            0x75f56a285ef7cdb3,
            0x15d9a1d7a1011fc6,
            0xa567db5362f4744f,
            0x9c5f84eca93f5e55,
            0x75a71250390a72d3,
        ],
    ),
    (
        "Town10HD/dense/expert/2",
        &[
            0xacd3d35488892d6d,
            0x922a18a5a4f5206a,
            0xccd2a6c3974ec02b,
            0xda81400e6649efde,
            0xa89fe12d9e9f193a,
            0x6d187598a4945659,
            0x7da4aa0c4a8c2fc0,
            0x3a087de2cf567082,
            0x44bc7ebe525bffc3,
            0xed9b9d04d71d5fee,
            0xb2d96e0f4623f391,
            0x20cf027917a781b6,
        ],
    ),
    (
        "Town10HD/regular/expert/1",
        &[
            0x9ce5f680905f3659,
            0x36171b3e8c76f736,
            0xc0dd74c0989f6c9e,
            0x9a6171d709725668,
            0x8caf157fc75d5168,
            0xea3185add36b022d,
            0xc1049b42d385f76e,
            0xf2a025dc04c97a62,
            0xcc70ba31475798ae,
            0x28ef760ee85181b9,
            0xbb24c65a113eeb1e,
            0x838427a57d42e9ac,
        ],
    ),
    ("Town10HD/roads", &[0x1a666d9e456f73ab]),
];

fn town(name: &str) -> (Arc<Roads>, RoutePlanner) {
    let path = format!(
        "{}/../../assets/maps/{name}.xodr",
        env!("CARGO_MANIFEST_DIR")
    );
    let net = Arc::new(RoadNetwork::from_file(path).expect("bundled town loads"));
    (
        Arc::new(Roads::new(Arc::clone(&net))),
        RoutePlanner::new(net),
    )
}

/// Everything `Roads::new` computes, by exact bits.
fn roads_digest(r: &Roads) -> u64 {
    let mut h = Fnv1a::new();
    let points = |h: &mut Fnv1a, pts: &[tarmac_sim::roads::PathPoint]| {
        h.u64(pts.len() as u64);
        for p in pts {
            for v in [p.x, p.y, p.yaw, p.dist, p.width, p.z] {
                h.f64(v);
            }
        }
    };
    let ixs = |h: &mut Fnv1a, v: &[u32]| {
        h.u64(v.len() as u64);
        v.iter().for_each(|&x| h.u64(u64::from(x)));
    };
    let opt = |h: &mut Fnv1a, v: Option<u32>| h.u64(v.map_or(u64::MAX, u64::from));
    let line = |h: &mut Fnv1a, sl: &tarmac_sim::roads::StopLine| {
        h.u64(u64::from(sl.lane));
        for v in [sl.left[0], sl.left[1], sl.right[0], sl.right[1], sl.yaw] {
            h.f64(v);
        }
    };
    for l in &r.lanes {
        h.u64(l.id.index() as u64);
        points(&mut h, &l.points);
        h.f64(l.length);
        ixs(&mut h, &l.successors);
        ixs(&mut h, &l.predecessors);
        h.u64(l.junction.map_or(u64::MAX, |j| j as u64));
        h.f64(l.speed_cap);
        opt(&mut h, l.light);
        opt(&mut h, l.stop_sign);
        ixs(&mut h, &l.conflicts);
        for &end in &l.conflict_ends {
            h.f64(end);
        }
        opt(&mut h, l.change_targets[0]);
        opt(&mut h, l.change_targets[1]);
        h.f64(l.drop_end.unwrap_or(-1.0));
        h.u64(l.road as u64);
        h.u64(u64::from(l.forward));
    }
    for ix in &r.lane_index {
        opt(&mut h, *ix);
    }
    for light in &r.lights {
        h.bytes(light.id.as_bytes());
        h.u64(u64::from(light.controller) << 32 | u64::from(light.group));
        light.stop_lines.iter().for_each(|sl| line(&mut h, sl));
        light.signal_ids.iter().for_each(|s| h.bytes(s.as_bytes()));
    }
    for c in &r.controllers {
        h.u64(c.junction as u64);
        ixs(&mut h, &c.lights);
    }
    for s in &r.stop_signs {
        h.bytes(s.id.as_bytes());
        s.stop_lines.iter().for_each(|sl| line(&mut h, sl));
    }
    for w in &r.sidewalks {
        h.u64(w.id.index() as u64);
        points(&mut h, &w.points);
        h.f64(w.length);
        ixs(&mut h, &w.next);
        ixs(&mut h, &w.prev);
        opt(&mut h, w.opposite);
        w.on_road.iter().for_each(|&b| h.u64(u64::from(b)));
    }
    h.f64(r.lane_km);
    for s in &r.parking_spots {
        s.iter().for_each(|&v| h.f64(v));
    }
    r.bounds.iter().for_each(|&v| h.f64(v));
    h.finish()
}

/// A route follower blind to lights and traffic: it runs red lights and stop signs and hits
/// things, which exercises the infraction and collision paths the expert avoids.
struct Blind;

impl Agent for Blind {
    fn name(&self) -> &str {
        "blind"
    }
    fn act(&mut self, obs: &Observation<'_>) -> Control {
        let route = obs.world.route().unwrap();
        let Some(loc) = route.locate(obs.ego.x, obs.ego.y, 0, usize::MAX) else {
            return Control::BRAKE;
        };
        let target = route
            .points
            .iter()
            .find(|p| p.dist > loc.dist + 6.0)
            .unwrap_or(route.points.last().unwrap());
        let heading = (target.y - obs.ego.y).atan2(target.x - obs.ego.x);
        let err = tarmac_geom::wrap_angle(heading - obs.ego.yaw);
        Control {
            throttle: if obs.ego.v < 7.0 { 0.6 } else { 0.0 },
            brake: 0.0,
            steer: (2.0 * err).clamp(-1.0, 1.0),
            reverse: false,
        }
    }
}

#[derive(Clone, Copy)]
enum Driver {
    Expert,
    Blind,
    NoEgo,
}

/// Runs one episode for `steps`; returns, at each of [`CHECKPOINTS`] up to there, the state hash
/// and a digest of every step's result so far and of the infractions, traffic counters, NPC
/// contacts and score then.
fn episode(
    roads: &Arc<Roads>,
    planner: &RoutePlanner,
    scenario: &Scenario,
    seed: u64,
    driver: Driver,
    steps: u64,
) -> Vec<u64> {
    let scenario = match driver {
        Driver::NoEgo => Scenario {
            route: RouteSpec::None,
            ..scenario.clone()
        },
        _ => scenario.clone(),
    };
    let route = scenario.plan_route(planner, seed).unwrap();
    let mut world = World::new(Arc::clone(roads), &scenario, seed, route).unwrap();
    let mut expert = Expert::new();
    let mut events = Fnv1a::new();
    let mut out = Vec::new();
    let mut text = String::new();
    for step in 1..=steps {
        let control = match (driver, Observation::of(&world)) {
            (Driver::Expert, Some(obs)) => expert.act(&obs),
            (Driver::Blind, Some(obs)) => Blind.act(&obs),
            _ => Control::BRAKE,
        };
        let result = world.step(control);
        text.clear();
        write!(text, "{result:?}").unwrap();
        events.bytes(text.as_bytes());
        if CHECKPOINTS.contains(&step) {
            out.push(world.state_hash());
            text.clear();
            write!(
                text,
                "{:?} {:?} {:?} {:?} {:?}",
                world.infractions(),
                world.stats(),
                world.npc_contacts(),
                world.score(),
                world.route_end()
            )
            .unwrap();
            let mut digest = events;
            digest.bytes(text.as_bytes());
            out.push(digest.finish());
        }
    }
    out
}

/// The cases of one town: `(name, scenario, seed, driver)`.
fn cases(town: &str) -> Vec<(String, Scenario, u64, Driver)> {
    let regular = Scenario {
        route: RouteSpec::Random {
            min_length_m: 800.0,
            max_length_m: 2000.0,
        },
        ..Scenario::default()
    };
    let dense = Scenario {
        traffic: TrafficLevel::Dense,
        jaywalk_probability: 0.5,
        ..regular.clone()
    };
    let crowded = Scenario {
        pedestrians: Some(120),
        jaywalk_probability: 0.8,
        ..regular.clone()
    };
    let mut out = vec![
        (
            format!("{town}/regular/expert/1"),
            regular.clone(),
            1,
            Driver::Expert,
        ),
        (
            format!("{town}/dense/expert/2"),
            dense.clone(),
            2,
            Driver::Expert,
        ),
        (
            format!("{town}/dense/blind/3"),
            dense.clone(),
            3,
            Driver::Blind,
        ),
    ];
    match town {
        "Town03" => {
            out.push((format!("{town}/dense/no-ego/4"), dense, 4, Driver::NoEgo));
            out.push((
                format!("{town}/crowded/expert/5"),
                crowded,
                5,
                Driver::Expert,
            ));
        }
        "Town10HD" => {
            out.push((format!("{town}/crowded/blind/6"), crowded, 6, Driver::Blind));
        }
        _ => {}
    }
    out
}

/// Checks a town's roads and episodes, run for `steps`, against the prefix of [`GOLDEN`] that
/// covers the checkpoints up to there.
fn check_town(name: &str, steps: u64) {
    let (roads, planner) = town(name);
    let mut actual = vec![(format!("{name}/roads"), vec![roads_digest(&roads)])];
    for (case, scenario, seed, driver) in cases(name) {
        actual.push((
            case,
            episode(&roads, &planner, &scenario, seed, driver, steps),
        ));
    }
    let mut table = String::new();
    for (case, hashes) in &actual {
        let list: Vec<String> = hashes.iter().map(|h| format!("0x{h:016x}")).collect();
        writeln!(table, "    (\"{case}\", &[{}]),", list.join(", ")).unwrap();
    }
    let mismatched: Vec<&str> = actual
        .iter()
        .filter(|(case, hashes)| {
            GOLDEN
                .iter()
                .find(|(c, _)| c == case)
                .is_none_or(|(_, want)| !want.starts_with(hashes))
        })
        .map(|(case, _)| case.as_str())
        .collect();
    assert!(
        mismatched.is_empty(),
        "golden hashes differ for {mismatched:?}; now:\n{table}"
    );
}

#[test]
fn town01_matches_the_golden_hashes() {
    check_town("Town01", QUICK_STEPS);
}

#[test]
#[ignore = "the full golden (3,000 steps per episode): run in release after each refactor step"]
fn town01_matches_the_golden_hashes_in_full() {
    check_town("Town01", CHECKPOINTS[CHECKPOINTS.len() - 1]);
}

#[test]
fn town03_matches_the_golden_hashes() {
    check_town("Town03", QUICK_STEPS);
}

#[test]
#[ignore = "the full golden (3,000 steps per episode): run in release after each refactor step"]
fn town03_matches_the_golden_hashes_in_full() {
    check_town("Town03", CHECKPOINTS[CHECKPOINTS.len() - 1]);
}

#[test]
fn town07_matches_the_golden_hashes() {
    check_town("Town07", QUICK_STEPS);
}

#[test]
#[ignore = "the full golden (3,000 steps per episode): run in release after each refactor step"]
fn town07_matches_the_golden_hashes_in_full() {
    check_town("Town07", CHECKPOINTS[CHECKPOINTS.len() - 1]);
}

#[test]
fn town10hd_matches_the_golden_hashes() {
    check_town("Town10HD", QUICK_STEPS);
}

#[test]
#[ignore = "the full golden (3,000 steps per episode): run in release after each refactor step"]
fn town10hd_matches_the_golden_hashes_in_full() {
    check_town("Town10HD", CHECKPOINTS[CHECKPOINTS.len() - 1]);
}
