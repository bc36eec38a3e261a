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
            0x70a9b4b14a80a94f,
            0x1949a518a51ac191,
            0x9d331300bebbe3dd,
            0x1a5f317c5b4d579a,
            0x341e784534e34a81,
            0x952018476a857315,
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
            0xb80ab16e7c24aafb,
            0x3912d89bae96b3a9,
            0x7af487396ce26523,
            0x24d67ba1f78435e2,
            0x59ff9ac64f60864b,
            0x5a673e9ad9525f7f,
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
            0xfddb4b899b7a5112,
            0xd60b95aea2026d72,
            0xa45cd2c76efbe08f,
            0x6b75f99528776627,
            0xec79ec2d3f3192fc,
            0x923da972a1993b8b,
        ],
    ),
    ("Town01/roads", &[0x7ffed4950062fe6a]),
    (
        "Town03/crowded/expert/5",
        &[
            0x8546210d2b09f4e3,
            0x8ee142aca083f33a,
            0x4caa061e360b16ca,
            0x837d4ae29e5f8d69,
            0xb32e18c32fb6eb6c,
            0x0695aa165d9b0e5e,
            0x36c25eca66fe7e66,
            0xacb7dc7aea087cdb,
            0x81d2b9d78326fcf3,
            0x9a29ce0213abbd87,
            0x634b2eaba3e4dccb,
            0xf7871e5d6c0482e4,
        ],
    ),
    (
        "Town03/dense/blind/3",
        &[
            0x3397c2fc1df0115e,
            0x37c840a16371c6a4,
            0x8fd82d86c168c51f,
            0xb7f5440b8070c7c8,
            0xe075a16837767e7f,
            0x1af9f60ac72c6ff3,
            0x3a897b233a48459a,
            0x3b4a4cb4d5cc085e,
            0x071edcadf331839a,
            0x8a835cd1edb3d1e2,
            0x075d92e79bf2ee2a,
            0x4342277d88ed4839,
        ],
    ),
    (
        "Town03/dense/expert/2",
        &[
            0x9c6431806cbcaf02,
            0x08ee445d69c2b1b6,
            0xa5fe3e27826971ad,
            0xd8175b837447c079,
            0x138987b76ecf940b,
            0x1d336f3f7da475b6,
            0xb4367aafca04b4a4,
            0x5fb36e455812334e,
            0x55640a84ca42f628,
            0xfa0ff71c36c0fd79,
            0x4fe96d32e57e0505,
            0xb2cd4ad3ad86ee28,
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
            0x356b20e0c68cf3e7,
            0x7fc85c63c1055d4c,
            0xa87b6feb7ca5e0ab,
            0xa1cb4ff0febd3c4e,
            0x474ced85c03559b7,
            0x67fdcc0561ef4ca2,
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
            0x777b9591e44b34c4,
            0xba5d6bd165e46269,
            0xf776e62eb13b1006,
            0x60c80a685e63b5ee,
            0x4ad17e2bd04454f7,
            0x58a8b0f9bf495715,
        ],
    ),
    ("Town03/roads", &[0x17c2cdbc7f59b7ed]),
    (
        "Town07/dense/blind/3",
        &[
            0x9ff1e4600ba3ef6b,
            0xa0b414f74a7ab97d,
            0x553ff2af9791ce7e,
            0xca0fb6b0c1cfca4c,
            0x873339c5a2946bb8,
            0x4e771d6e68afae07,
            0x66e04a651cb6e749,
            0x4ed06b2343f7eb60,
            0x5e81a647c24faa65,
            0x3116c59b72c2dfd7,
            0x70657db1cbf8ecdf,
            0xf9a51ce2161bdf17,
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
            0x61e45da37df9024c,
            0x5b34b0073e2c7cfd,
            0xc5d93e3166bbafa7,
            0x1acd58684f5ccb72,
            0x42b2e34cd094d6d0,
            0x280c5cbe716b19af,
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
    ("Town07/roads", &[0x7e0254ea8359a19b]),
    (
        "Town10HD/crowded/blind/6",
        &[
            0x4dc6bca6aef5d6f8,
            0x1625c5fbf3f4b979,
            0x1a54ce89df73b41e,
            0x0a104c214b47ac6d,
            0xc3e05af762836cda,
            0x8b99343719898570,
            0xe8d3ecafe5de6a96,
            0xe61cfc351447027c,
            0x869a1ac2421bafd5,
            0xebf17d9bc7af65ea,
            0x0264700f14fc9b19,
            0xe6a8be77298999d8,
        ],
    ),
    (
        "Town10HD/dense/blind/3",
        &[
            0x57e34c2b2a8dde4c,
            0x17c02578a876a740,
            0xa74daae455c6d7ec,
            0x9f1fcfe6ac72b858,
            0x223b528413e5ccc6,
            0xc76fa27566e8fe82,
            0xe76b8197aa7ca666,
            0x2ebbd9f410d83486,
            0xa6ff5b52bed60a58,
            0x562f9ea3572a6ea8,
            0xeca081077bb50f9c,
            0xa13e499b147de57b,
        ],
    ),
    (
        "Town10HD/dense/expert/2",
        &[
            0xacd3d35488892d6d,
            0x922a18a5a4f5206a,
            0xccd2a6c3974ec02b,
            0xda81400e6649efde,
            0x72729a538f5784e1,
            0x6d187598a4945659,
            0xbf774716595b0e9e,
            0x1ad6bdda0c4a3410,
            0xcf76c61a1a55657e,
            0x6331bf3d607c9afe,
            0x166c66446d6c6d7d,
            0x6c216a5e587fa0cd,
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
            0xe6da74ecda258f3c,
            0xdbb40ce0e2ac3c0f,
            0xef2a221ec8b231de,
            0x8f7677521326d0e0,
        ],
    ),
    ("Town10HD/roads", &[0x493ba0635fbf3f69]),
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
            for v in [p.x, p.y, p.yaw, p.dist, p.width] {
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
