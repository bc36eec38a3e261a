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
/// each checkpoint in turn. Recorded on the code before the simulator was split by subsystem.
const GOLDEN: &[(&str, &[u64])] = &[
    (
        "Town01/dense/blind/3",
        &[
            0xb5d336ed478e0379,
            0xb15ced67a1a13ac0,
            0x7c44dcbb4a9ee974,
            0x880b272f9ada0e4b,
            0xfdd2ed2deba113cc,
            0xa3d7d9b088e73bee,
            0x8e8eae049131f7ef,
            0x6a6c005d7c3710b9,
            0x8cb312ebffc62735,
            0xc95202cc84745f50,
            0x45cb4454265faa77,
            0xaabed7692c35aeb9,
        ],
    ),
    (
        "Town01/dense/expert/2",
        &[
            0x2d975d137f59b7fe,
            0x0285e561d154d573,
            0xbc14cbc78d81b7f4,
            0x2a1c2fc4695c9dcb,
            0xd8aca8d57337e42a,
            0x983c0dbbeba86c88,
            0xbee8db30cec52214,
            0xd26e6b694972ed27,
            0x9d8d02aeced52a60,
            0xfde78b39bfc468c6,
            0x357fe15e5f8f0148,
            0x0e5081eebac0b1ef,
        ],
    ),
    (
        "Town01/regular/expert/1",
        &[
            0x2e46fefa581b03ad,
            0x7cba38ef7808a1d5,
            0x69d73648193c0a47,
            0x617f752a59630498,
            0x26b8921f18739816,
            0xd25a9de7613df324,
            0x88c42d86b3aaf954,
            0xa6beca97a05b01aa,
            0x72bd3335f1037aec,
            0xcd11f28315a6efae,
            0x07bf900b22aff80b,
            0x202f61ab63229966,
        ],
    ),
    ("Town01/roads", &[0x96a20cbaa7026721]),
    (
        "Town03/crowded/expert/5",
        &[
            0x1e8558e299f8a4f3,
            0x23dd8774b02dea32,
            0x1063512a1843255e,
            0x9535ec0fc7ecb367,
            0x621fc428e3f6ff87,
            0x0b5dee4c35fadf0b,
            0x9f68b777ba58e7a6,
            0x533e946f15a9a9f7,
            0x86288ca7e08749e8,
            0x8a859b29f35f459a,
            0x3a10804ae10375d0,
            0x5de21d0d9b58263e,
        ],
    ),
    (
        "Town03/dense/blind/3",
        &[
            0x51aa1efdb7703033,
            0xd43718f8de5636a4,
            0x5edf806bb2ea1a6d,
            0xc6a88e361af4f5f8,
            0x504e21cf4205be69,
            0x00aecec5c5990782,
            0xa50f0909550f651f,
            0x235e78f19ef013b7,
            0x936ecd6a702b9f67,
            0x102acb6b4b17af23,
            0xf1a74f284e2063de,
            0xfe8d696111f16a8b,
        ],
    ),
    (
        "Town03/dense/expert/2",
        &[
            0x19f647b44f911843,
            0xe1534bd63ef868dc,
            0x8c541ed61b9ab7bc,
            0x14486078a9250484,
            0x432412d6039550e7,
            0x9f8c49809d747d24,
            0x7958fc041c7130d7,
            0x7a63f55a4d1617e4,
            0x80b26700e60f0efa,
            0x0f2b36706c24050d,
            0x9bfab684b3116cb4,
            0xa34e3de4230d1cdd,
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
            0xc861700d1c5b9e85,
            0x98f55fa03485015a,
            0xbd15f2b74808d7ce,
            0xea167b848d9a2995,
            0x75d4d0ddaed54301,
            0xb9a660f236b5ca0b,
            0x7f2cf3883e36ac0b,
            0x0adb7dc7f2068e48,
            0xc35371473a9654a1,
            0xd851cacb06cc91c0,
            0xd51a9371782f4b1a,
        ],
    ),
    ("Town03/roads", &[0x33aa2627361057c3]),
    (
        "Town07/dense/blind/3",
        &[
            0x9589b30418559490,
            0xe45c1da878c0e485,
            0xad7fdd81d41919b6,
            0x444040bef73916bd,
            0x83068eab2456d923,
            0xd722f5372a5218c9,
            0xfb590219616f44d3,
            0xef8287a35eb4ef97,
            0x8e0c6efdded499cc,
            0xc5330ee1b8d3025e,
            0xa956d6431eae0aed,
            0xbf97b219ad4a5baf,
        ],
    ),
    (
        "Town07/dense/expert/2",
        &[
            0x24c5f4cc7481ad2b,
            0x69832eb2ff144269,
            0x2fd4662a1409b6c8,
            0x85cb148591f7621a,
            0x5b0fe7c8d1d60ac8,
            0xf3b2dc575d730c88,
            0xf93f610e8244b0d0,
            0xee66c7e7ff498486,
            0x5a25ea28bab7d560,
            0x62ad4966f585c891,
            0x59e47b4f295aef64,
            0x49c92c0ad5630b93,
        ],
    ),
    (
        "Town07/regular/expert/1",
        &[
            0x88cc866167c562eb,
            0x6c81296b87895743,
            0xd7da39bab9796da3,
            0xb93ab5c1413e2fb1,
            0xb1efc8ec030e14d2,
            0x5d0bee3e4f1e9ee0,
            0x69699fa3016c7ce3,
            0xe77b8cf1dfae8a54,
            0xa1670d0a6a264499,
            0xc753cc9892a150a4,
            0x669b6ebcde818a70,
            0xd130f5d2bb57bf16,
        ],
    ),
    ("Town07/roads", &[0x01a69cfc608d189f]),
    (
        "Town10HD/crowded/blind/6",
        &[
            0x6ee3f1bf87e065ca,
            0xb0b14a5222c29c45,
            0xd351d07e7bd31b9c,
            0x6456d21de51e3e9f,
            0x232fd45764feba57,
            0x7cd1468447d62ffc,
            0xbf06e8d06b3f7848,
            0x641a727a9793eb6d,
            0xcf978a7a570f41d2,
            0xae9036b7f343e40f,
            0xb4a5b9c994d6ff1f,
            0x285bdaf01b72eb05,
        ],
    ),
    (
        "Town10HD/dense/blind/3",
        &[
            0x809979105ccb0568,
            0x4944d778c642ef70,
            0xe6049c62f8bfb607,
            0xcb78fd424052b393,
            0x4e8ec1087d6a7ca6,
            0x374d1a4dbafb2a72,
            0x65e3438c91891454,
            0x35a3dad19c020b13,
            0x512633bf2c5b171d,
            0x45663d639f1c73e1,
            0x48757bcb8cd4d003,
            0xac92e7e0e445556c,
        ],
    ),
    (
        "Town10HD/dense/expert/2",
        &[
            0x070c910751f74aeb,
            0x67c8d93cc1deb902,
            0xdb77d8c7ed49c5eb,
            0x57f64323dd91b5d6,
            0x7f052cf2c7e2a3c3,
            0xe1bfd8c6b09c95b3,
            0x320b16a638aca757,
            0xf836766d9c70e1f1,
            0x5cfb79899596061f,
            0x8f1441e4e0adac5f,
            0xc952adf74d58d8ad,
            0xbd3cead9ca506a7a,
        ],
    ),
    (
        "Town10HD/regular/expert/1",
        &[
            0x1b09fca2bbb24f4d,
            0xd27dc8ce14f8492e,
            0xf1f141e601bf36d6,
            0x1992e34cb22df598,
            0x200871b716f22944,
            0x6725b79a7b1944cb,
            0x47869ffbbe7d927b,
            0x44fd3ae92792af0f,
            0x50c3d8bafadf7dd6,
            0x9e51047ee90dad98,
            0xe210d534d9332f25,
            0xa624e56b08579b4a,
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
