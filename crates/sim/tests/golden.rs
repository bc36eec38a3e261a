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
            0x25e95ba05786313a,
            0x7de86eb44ca5df12,
            0xe73d61fd824d664b,
            0x1949a518a51ac191,
            0xfdf2a05e237dbc05,
            0x7b2d0ee741eb3add,
            0xbb31e4f8eff657a6,
            0x2dfc012bcae61c0d,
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
            0x295feda539674a1b,
            0x3912d89bae96b3a9,
            0xe6cdd00468c064fb,
            0x05237caff0c2bbe9,
            0x26c49730619b5436,
            0x77ac1b2ccbcfb153,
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
            0x13fdd5bce2b78a4a,
            0xd60b95aea2026d72,
            0x3603b894c63d28bd,
            0x6b75f99528776627,
            0x32ac1c277a5c45a3,
            0xb349c7e5ef9150bd,
        ],
    ),
    ("Town01/roads", &[0xd4e742622b805b8a]),
    (
        "Town03/crowded/expert/5",
        &[
            0x8546210d2b09f4e3,
            0x8ee142aca083f33a,
            0x4caa061e360b16ca,
            0x837d4ae29e5f8d69,
            0xae61530b73571e88,
            0x0695aa165d9b0e5e,
            0x526e49c7289979eb,
            0xacb7dc7aea087cdb,
            0x938a12e2e275b49c,
            0x4c84e377f58f626a,
            0x537dddc01035ef6f,
            0xcb51bd58322d58e6,
        ],
    ),
    (
        "Town03/dense/blind/3",
        &[
            0x3397c2fc1df0115e,
            0x37c840a16371c6a4,
            0x8fd82d86c168c51f,
            0xb7f5440b8070c7c8,
            0xe4ad149cace47f37,
            0x1af9f60ac72c6ff3,
            0x9937a2f5a32f8663,
            0x2e22f46cfe999cf5,
            0x0f1fc0a93e159a96,
            0x6252e580489eb93b,
            0x5b19b31ec3cef095,
            0x53b731e42a80bfdf,
        ],
    ),
    (
        "Town03/dense/expert/2",
        &[
            0x9c6431806cbcaf02,
            0x08ee445d69c2b1b6,
            0xa5fe3e27826971ad,
            0xd8175b837447c079,
            0x613904d0198d38ab,
            0x1d336f3f7da475b6,
            0xb3d7e5f711013ba4,
            0x1965f138d52c93f4,
            0xc34a4e38c4b951d7,
            0x54262816e0294806,
            0x09629fb567e7389d,
            0xdcf0f85a2f3a0835,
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
            0x56f7822a330f8f3b,
            0x5a3032b9eeaafeb4,
            0x67543da32800eadf,
            0xaa03f6d9f3c19204,
            0xd50c2c1dbb333f7e,
            0x4f40f6ec650d44ff,
        ],
    ),
    (
        "Town03/regular/expert/1",
        &[
            0xcad330badc412b63,
            0x5d06f79ecc8dcfe7,
            0x933f60aa28c6c4e0,
            0x5137ce71950a33d6,
            0x58360b399fb0b620,
            0x94867cc6148b0c53,
            0x7ca336a616ed8fc0,
            0xba5d6bd165e46269,
            0x36584c2a1f54e740,
            0xe631ded9843459b8,
            0x5c5ccd982ef0d5ca,
            0x244f3d541d5ddd5f,
        ],
    ),
    ("Town03/roads", &[0x603eb94a2be92546]),
    (
        "Town07/dense/blind/3",
        &[
            0x9ff1e4600ba3ef6b,
            0xa0b414f74a7ab97d,
            0x553ff2af9791ce7e,
            0xca0fb6b0c1cfca4c,
            0xf9e957046abfeaff,
            0x4e771d6e68afae07,
            0x587b4785af613949,
            0xc02fe38322ed5f12,
            0x19972e4e74f20af7,
            0xdc927fc034df7620,
            0x5eb1de801e920008,
            0x1cd39735d00c4471,
        ],
    ),
    (
        "Town07/dense/expert/2",
        &[
            0x00bc43a0c194b6f6,
            0xf8bf4cfa17df83bb,
            0x011b539340ad8ef1,
            0x97228f3b994c0b82,
            0x1aa4a0b6a76d53ca,
            0xfdb143f170a9cd38,
            0xbf6f73928e026817,
            0x5b34b0073e2c7cfd,
            0x0d30a6c0c49cdd23,
            0xa3f5d842ce288173,
            0xcf2faa9f4b109a03,
            0xe6bd9974c2b430a3,
        ],
    ),
    (
        "Town07/regular/expert/1",
        &[
            0x78c90d1426c8ad76,
            0xbd50c4bf2c8d4505,
            0xc8f2d32b09777508,
            0x92aadd4e7af95ae3,
            0x9481f115fe694c54,
            0x5e046887544bf540,
            0xe11a1643da044529,
            0x42210eb0fd39e388,
            0x3dd80816940f1ca5,
            0xb8121962f987f185,
            0xf1974e26cebf13c4,
            0x160e26ba5bfa41bc,
        ],
    ),
    ("Town07/roads", &[0x8594aed4113ac7a6]),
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
            0x0df058e0ceaeea60,
            0x54f8ce8f24cac5ea,
            0x0392ed16763efe50,
            0x2d66365b93d28798,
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
            0x4c409a1e04e5f5ed,
            0xc24b86043d5a9960,
            0xa9c93a4424995136,
            0xe691cb0ff8f9467b,
            0xba21869561041c15,
            0x5ba5f3999722a9ce,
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
            0x83a78e94848654e0,
            0x8865636a7395f7b5,
            0xa5234c6532ddf34c,
            0x05cf621bfb2df872,
            0x5467187ed1012b6a,
            0x7ccf03d84efd69dd,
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
            0xfe601ea99755d460,
            0x447c7d9319380a51,
            0xa39f8c60df5dbdc0,
            0xdf73c5eb5330cd9c,
            0x941e534796766f37,
            0xede285799e5e7c1e,
        ],
    ),
    ("Town10HD/roads", &[0x0d1482ad30f2a0a9]),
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
        opt(&mut h, l.change_targets[0]);
        opt(&mut h, l.change_targets[1]);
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
