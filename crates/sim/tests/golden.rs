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
/// each checkpoint in turn. State hashes recorded on the code before the simulator was split by
/// subsystem; event digests re-recorded when infractions per km became a table keyed by kind (the
/// digest covers the score's representation; every state hash stayed the same).
const GOLDEN: &[(&str, &[u64])] = &[
    (
        "Town01/dense/blind/3",
        &[
            0xb5d336ed478e0379,
            0xf27dc37af46debb0,
            0x7c44dcbb4a9ee974,
            0x3a5f949514d8aead,
            0xfdd2ed2deba113cc,
            0x9bb01e0f536262fa,
            0x8e8eae049131f7ef,
            0xe1e749dde8b83f0b,
            0x8cb312ebffc62735,
            0x73222690f35b4dea,
            0x45cb4454265faa77,
            0x429c33536c22886d,
        ],
    ),
    (
        "Town01/dense/expert/2",
        &[
            0x2d975d137f59b7fe,
            0xe69dd58f45759955,
            0xbc14cbc78d81b7f4,
            0x923656222544ed2d,
            0xd8aca8d57337e42a,
            0xaf053616bebded38,
            0xbee8db30cec52214,
            0x3912d89bae96b3a9,
            0x9d8d02aeced52a60,
            0x5d76aa318eb39aee,
            0x357fe15e5f8f0148,
            0xf9e9e9e1269eac31,
        ],
    ),
    (
        "Town01/regular/expert/1",
        &[
            0x2e46fefa581b03ad,
            0xb4fcd4bfca52a717,
            0x69d73648193c0a47,
            0x74c149e463aca368,
            0x26b8921f18739816,
            0xb6bc2042d81eec24,
            0x88c42d86b3aaf954,
            0xd60b95aea2026d72,
            0x72bd3335f1037aec,
            0xb7fcda4f45b99ab6,
            0x07bf900b22aff80b,
            0x7a4aa9b24c38300e,
        ],
    ),
    ("Town01/roads", &[0x96a20cbaa7026721]),
    (
        "Town03/crowded/expert/5",
        &[
            0x1e8558e299f8a4f3,
            0x8ee142aca083f33a,
            0x1063512a1843255e,
            0x837d4ae29e5f8d69,
            0x621fc428e3f6ff87,
            0x8636b4d691bcb6ed,
            0x9f68b777ba58e7a6,
            0xbe5a6b11aba8ec19,
            0x86288ca7e08749e8,
            0x66c29c1b1c79c602,
            0x3a10804ae10375d0,
            0x49f25e0f24a7a926,
        ],
    ),
    (
        "Town03/dense/blind/3",
        &[
            0x51aa1efdb7703033,
            0x37c840a16371c6a4,
            0x5edf806bb2ea1a6d,
            0xb7f5440b8070c7c8,
            0x504e21cf4205be69,
            0x23072694e65dbbea,
            0xa50f0909550f651f,
            0x33a99d5f13d8b355,
            0x936ecd6a702b9f67,
            0xe0b087cda93ddebb,
            0xf1a74f284e2063de,
            0x155e9c82477cf195,
        ],
    ),
    (
        "Town03/dense/expert/2",
        &[
            0x19f647b44f911843,
            0x6d9a56ca79ccccdc,
            0x8c541ed61b9ab7bc,
            0x624666c79ef33384,
            0x432412d6039550e7,
            0xbf930c43beef4a24,
            0x7958fc041c7130d7,
            0x291ee91da8afd164,
            0x80b26700e60f0efa,
            0x6d7697f4860d86cf,
            0x9bfab684b3116cb4,
            0x90129a74a91762ff,
        ],
    ),
    (
        "Town03/dense/no-ego/4",
        &[
            0x89cc15bddddba5fc,
            0x26c90468d0233055,
            0xac30469c98f19ce1,
            0xcc30555ece94d3b3,
            0x9d0f8b5360185d00,
            0x64c70c515e99ad5e,
            0x707081c49fc2ae90,
            0x7fc85c63c1055d4c,
            0x2643b0c4ba617042,
            0xa1cb4ff0febd3c4e,
            0xd4b52a10b7df3a91,
            0x4af1873738234818,
        ],
    ),
    (
        "Town03/regular/expert/1",
        &[
            0x732c1e2e529baf5c,
            0x5d06f79ecc8dcfe7,
            0x98f55fa03485015a,
            0x5137ce71950a33d6,
            0xea167b848d9a2995,
            0x94867cc6148b0c53,
            0xb9a660f236b5ca0b,
            0xaa6079a7708d7ded,
            0x0adb7dc7f2068e48,
            0x606661e49031d373,
            0xd851cacb06cc91c0,
            0x92843b081921a682,
        ],
    ),
    ("Town03/roads", &[0x33aa2627361057c3]),
    (
        "Town07/dense/blind/3",
        &[
            0x9589b30418559490,
            0xfeac02e32286e1e7,
            0xad7fdd81d41919b6,
            0x84cd75789ae3bbdf,
            0x83068eab2456d923,
            0x7d6cf9c4dd8f549b,
            0xfb590219616f44d3,
            0xddab09b1a4bab9b9,
            0x8e0c6efdded499cc,
            0x4aaa382bdc696d46,
            0xa956d6431eae0aed,
            0x38e0aac2ef27e4ef,
        ],
    ),
    (
        "Town07/dense/expert/2",
        &[
            0x24c5f4cc7481ad2b,
            0xf8bf4cfa17df83bb,
            0x2fd4662a1409b6c8,
            0x97228f3b994c0b82,
            0x5b0fe7c8d1d60ac8,
            0xfdb143f170a9cd38,
            0xf93f610e8244b0d0,
            0x38609740030fa92e,
            0x5a25ea28bab7d560,
            0x2b78889f6f14c943,
            0x59e47b4f295aef64,
            0x7eb72ca72330eef5,
        ],
    ),
    (
        "Town07/regular/expert/1",
        &[
            0x88cc866167c562eb,
            0xbd50c4bf2c8d4505,
            0xd7da39bab9796da3,
            0x92aadd4e7af95ae3,
            0xb1efc8ec030e14d2,
            0xfca27cd9f57a01d0,
            0x69699fa3016c7ce3,
            0x2cddaeeda0eddf34,
            0xa1670d0a6a264499,
            0x389a4f16549dd4a4,
            0x669b6ebcde818a70,
            0xe0ab1ced62d8b39e,
        ],
    ),
    ("Town07/roads", &[0x01a69cfc608d189f]),
    (
        "Town10HD/crowded/blind/6",
        &[
            0x6ee3f1bf87e065ca,
            0xdd40b3f1aae4fd27,
            0xd351d07e7bd31b9c,
            0x66b56e8670cb3101,
            0x232fd45764feba57,
            0x64e5c1a81151cd7c,
            0xbf06e8d06b3f7848,
            0x195e9b5a15bcebaf,
            0xcf978a7a570f41d2,
            0x6eaf663295740951,
            0xb4a5b9c994d6ff1f,
            0xd20dad1b540f04b9,
        ],
    ),
    (
        "Town10HD/dense/blind/3",
        &[
            0x809979105ccb0568,
            0x17c02578a876a740,
            0xe6049c62f8bfb607,
            0x05b691685282e6f5,
            0x4e8ec1087d6a7ca6,
            0x4f682b5904c211fa,
            0x65e3438c91891454,
            0x403e366bf6b47d75,
            0x512633bf2c5b171d,
            0x0275b063c8346621,
            0x48757bcb8cd4d003,
            0x7c652b59a4dcb744,
        ],
    ),
    (
        "Town10HD/dense/expert/2",
        &[
            0x070c910751f74aeb,
            0x922a18a5a4f5206a,
            0xdb77d8c7ed49c5eb,
            0xda81400e6649efde,
            0x7f052cf2c7e2a3c3,
            0x0792e6754215cf15,
            0x320b16a638aca757,
            0x3f4f10afc601a7a3,
            0x5cfb79899596061f,
            0x369728662b847141,
            0xc952adf74d58d8ad,
            0x26d6ceb1dceebc62,
        ],
    ),
    (
        "Town10HD/regular/expert/1",
        &[
            0x1b09fca2bbb24f4d,
            0x36171b3e8c76f736,
            0xf1f141e601bf36d6,
            0x9a6171d709725668,
            0x200871b716f22944,
            0xea3185add36b022d,
            0x47869ffbbe7d927b,
            0x447c7d9319380a51,
            0x50c3d8bafadf7dd6,
            0x360005571dc27e68,
            0xe210d534d9332f25,
            0x6d113ae869848612,
        ],
    ),
    ("Town10HD/roads", &[0x011c51308d4d8bbc]),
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
        let err = (heading - obs.ego.yaw + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
            - std::f64::consts::PI;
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
