//! Closed-loop checks of the world on the bundled towns: determinism, traffic safety, the
//! expert, infractions and bad input.

use std::sync::Arc;

use tarmac_map::RoadNetwork;
use tarmac_route::RoutePlanner;
use tarmac_sim::Control;
use tarmac_sim::agent::{Agent, Observation};
use tarmac_sim::collision::Shape;
use tarmac_sim::episode::{EpisodeOptions, run_episode};
use tarmac_sim::expert::Expert;
use tarmac_sim::hash::Fnv1a;
use tarmac_sim::roads::Roads;
use tarmac_sim::scenario::{RouteSpec, Scenario, ScenarioError, TrafficLevel};
use tarmac_sim::scoring::InfractionKind;
use tarmac_sim::world::World;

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

/// Hash of every state of a 2,000-step episode of the expert in regular traffic.
fn episode_hash(roads: &Arc<Roads>, planner: &RoutePlanner, seed: u64) -> u64 {
    let scenario = Scenario {
        route: RouteSpec::Random {
            min_length_m: 800.0,
            max_length_m: 2000.0,
        },
        ..Scenario::default()
    };
    let route = scenario.plan_route(planner, seed).unwrap();
    let mut world = World::new(Arc::clone(roads), &scenario, seed, route).unwrap();
    let mut expert = Expert::new();
    let mut h = Fnv1a::new();
    for _ in 0..2000 {
        let control = expert.act(&Observation::of(&world).unwrap());
        world.step(control);
        h.u64(world.state_hash());
    }
    h.finish()
}

#[test]
fn same_seed_gives_a_bit_identical_episode_whatever_the_thread_count() {
    let (roads, planner) = town("Town03");
    let reference: Vec<u64> = (0..2).map(|s| episode_hash(&roads, &planner, s)).collect();
    assert_ne!(reference[0], reference[1], "different seeds should differ");
    for threads in [1, 2] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let hashes: Vec<u64> = pool.install(|| {
            use rayon::prelude::*;
            (0..2u64)
                .into_par_iter()
                .map(|s| episode_hash(&roads, &planner, s))
                .collect()
        });
        assert_eq!(hashes, reference, "{threads} threads");
    }
}

/// A world of dense traffic on `name` with no ego.
fn dense_world_without_ego(name: &str, seed: u64) -> World {
    let (roads, _) = town(name);
    let scenario = Scenario {
        traffic: TrafficLevel::Dense,
        route: RouteSpec::None,
        ..Scenario::default()
    };
    World::new(roads, &scenario, seed, None).unwrap()
}

/// 10,000 NPC-only steps of dense traffic on Town03: no NPC–NPC contact, nobody stands still
/// for more than 60 s (red lights included).
#[test]
fn dense_town03_traffic_is_collision_free_and_keeps_moving() {
    let mut world = dense_world_without_ego("Town03", 7);
    assert_eq!(world.vehicles().count(), 80);
    // Parked cars line Town03's parking lanes; NPCs must not touch them either.
    assert!(world.static_obstacles().count() > 10);
    for _ in 0..10_000 {
        world.step(Control::BRAKE);
    }
    let stats = world.stats();
    let vehicle_contacts = world
        .npc_contacts()
        .iter()
        .filter(|&&(_, a, b)| a <= 80 && b <= 80)
        .count();
    assert_eq!(vehicle_contacts, 0, "{stats:?}");
    assert_eq!(stats.npc_collisions, 0, "{stats:?}");
    assert!(stats.max_npc_still_s <= 60.0, "{stats:?}");
    assert!(stats.lane_changes > 0 && stats.crossings > 0, "{stats:?}");
}

/// Town04's highway crosses its roads on bridges: vehicles pass over and under each other in the
/// plan without touching (they are on different levels), and that did happen in the run.
#[test]
fn vehicles_on_a_bridge_and_under_it_never_touch() {
    let mut world = dense_world_without_ego("Town04", 3);
    let n_vehicles = world.vehicles().count() as u32;
    let mut crossed = 0;
    for step in 0..6_000 {
        world.step(Control::BRAKE);
        if step % 10 == 0 {
            let vs: Vec<_> = world.vehicles().collect();
            for (i, a) in vs.iter().enumerate() {
                for b in &vs[i + 1..] {
                    if (a.z - b.z).abs() > tarmac_map::LEVEL_SEPARATION
                        && Shape::Box(a.obb).overlaps(&Shape::Box(b.obb))
                    {
                        crossed += 1;
                    }
                }
            }
        }
    }
    let stats = world.stats();
    assert!(
        crossed > 0,
        "no vehicles met across levels: the test proves nothing"
    );
    let vehicle_contacts = world
        .npc_contacts()
        .iter()
        .filter(|&&(_, a, b)| a <= n_vehicles && b <= n_vehicles)
        .count();
    assert_eq!(vehicle_contacts, 0, "{stats:?}");
}

/// `seconds` of regular traffic with no ego on `name`: each stand-still over 60 s (counted once)
/// whose chain of waits ends anywhere but at a light, described; and the NPC–NPC contacts.
fn standstills_without_a_light(name: &str, seconds: f64) -> (Vec<String>, usize) {
    let (roads, _) = town(name);
    let scenario = Scenario {
        route: RouteSpec::None,
        ..Scenario::default()
    };
    let mut world = World::new(roads, &scenario, 19, None).unwrap();
    let n_vehicles = world.vehicles().count() as u32;
    let mut counted = std::collections::BTreeSet::new();
    let mut stuck = Vec::new();
    for step in 0..(seconds / tarmac_sim::DT) as u64 {
        world.step(Control::BRAKE);
        if step % 20 != 0 {
            continue;
        }
        let ids: Vec<u32> = world.vehicles().map(|v| v.id).collect();
        for id in ids {
            let still = world.why(id).and_then(|w| w.still_s).unwrap_or(0.0);
            if still < 60.0 {
                counted.remove(&id);
                continue;
            }
            if !counted.insert(id) {
                continue;
            }
            let chain = world.wait_chain(id, 64);
            let at_light = chain.cycle.is_none()
                && chain
                    .links
                    .last()
                    .is_some_and(|l| matches!(l.cause, tarmac_sim::world::Cause::Light { .. }));
            if !at_light {
                let last = chain.links.last().map(|l| format!("{:?}", l.cause));
                stuck.push(format!(
                    "t {:.0} s: vehicle {id}, cycle {:?}, chain ends at {last:?}",
                    world.time(),
                    chain.cycle
                ));
            }
        }
    }
    let contacts = world
        .npc_contacts()
        .iter()
        .filter(|&&(_, a, b)| a <= n_vehicles && b <= n_vehicles)
        .count();
    (stuck, contacts)
}

/// Two simulated hours of Town07, whose junctions are as little as 1.8 m apart: no vehicle
/// stands still for over a minute but at a light, and none touches another. (Its traffic locked
/// up for good within 90 minutes before issue 19's junction fixes: a reservation given back at a
/// yellow light and asked for again fell out of path order and was never released, and vehicles
/// stopped between two close junctions held a lane of each.)
#[test]
fn town07_traffic_never_locks_up() {
    let (stuck, contacts) = standstills_without_a_light("Town07", 7200.0);
    assert!(stuck.is_empty(), "{stuck:#?}");
    assert_eq!(contacts, 0);
}

/// Half an hour of Town06, whose road 48 drops a lane: vehicles leave the ending lane before it
/// narrows into its neighbour, so none touches another there (they did, and vanished at its
/// end, before issue 19).
#[test]
fn town06_lane_drops_merge_without_contact() {
    let (stuck, contacts) = standstills_without_a_light("Town06", 1800.0);
    assert!(stuck.is_empty(), "{stuck:#?}");
    assert_eq!(contacts, 0);
}

/// The long-run liveness check of issue 19 (`tarmac bench liveness` reports the same by town):
/// eight simulated hours of regular traffic in every bundled town, no stand-still over a minute
/// but at a light, no contact.
#[test]
#[ignore = "eight simulated hours per town: run in release"]
fn no_town_locks_up_in_eight_hours() {
    for name in [
        "Town01", "Town02", "Town03", "Town04", "Town05", "Town06", "Town07", "Town10HD",
    ] {
        let (stuck, contacts) = standstills_without_a_light(name, 8.0 * 3600.0);
        assert!(stuck.is_empty(), "{name}: {stuck:#?}");
        assert_eq!(contacts, 0, "{name}");
    }
}

/// The expert completes random Town01 routes in regular traffic without causing a collision.
#[test]
fn expert_completes_town01_routes_in_regular_traffic() {
    let (roads, planner) = town("Town01");
    for seed in 0..4 {
        let scenario = Scenario::default();
        let route = scenario.plan_route(&planner, seed).unwrap();
        let mut world = World::new(Arc::clone(&roads), &scenario, seed, route).unwrap();
        let summary = run_episode(
            &mut world,
            &mut Expert::new(),
            EpisodeOptions::default(),
            |_, _| {},
        )
        .unwrap();
        assert_eq!(summary.route_completion, 100.0, "seed {seed}: {summary:?}");
        assert!(!summary.collided, "seed {seed}: {:?}", summary.infractions);
        assert!(
            summary
                .infractions
                .iter()
                .all(|i| i.kind != InfractionKind::RedLight),
            "seed {seed}: {:?}",
            summary.infractions
        );
    }
}

/// A route follower blind to lights and traffic: it runs red lights and hits things, and the
/// world reports both.
struct Blind;

impl Agent for Blind {
    fn name(&self) -> &str {
        "blind"
    }
    fn act(&mut self, obs: &Observation<'_>) -> Control {
        let route = obs.world.route().unwrap();
        let loc = route.locate(obs.ego.x, obs.ego.y, 0, usize::MAX).unwrap();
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

#[test]
fn running_red_lights_and_collisions_are_reported_and_scored() {
    let (roads, planner) = town("Town01");
    let mut reds = 0;
    let mut collisions = 0;
    for seed in 0..4 {
        let scenario = Scenario {
            traffic: TrafficLevel::Dense,
            ..Scenario::default()
        };
        let route = scenario.plan_route(&planner, seed).unwrap();
        let mut world = World::new(Arc::clone(&roads), &scenario, seed, route).unwrap();
        let s = run_episode(&mut world, &mut Blind, EpisodeOptions::default(), |_, _| {}).unwrap();
        let n_red = s
            .infractions
            .iter()
            .filter(|i| i.kind == InfractionKind::RedLight)
            .count();
        let n_col = s.infractions.iter().filter(|i| i.other.is_some()).count();
        reds += n_red;
        collisions += n_col;
        let expected: f64 = s.infractions.iter().map(|i| i.factor()).product();
        assert!((s.infraction_penalty - expected).abs() < 1e-12);
        assert!((s.driving_score - s.route_completion * s.infraction_penalty).abs() < 1e-9);
    }
    assert!(
        reds > 0,
        "a blind driver runs some red light in four routes"
    );
    assert!(
        collisions > 0,
        "a blind driver hits something in dense traffic"
    );
}

#[test]
fn halting_at_the_first_collision_stops_the_episode() {
    let (roads, planner) = town("Town01");
    let scenario = Scenario {
        traffic: TrafficLevel::Dense,
        ..Scenario::default()
    };
    for seed in 0..6 {
        let route = scenario.plan_route(&planner, seed).unwrap();
        let mut world = World::new(Arc::clone(&roads), &scenario, seed, route).unwrap();
        let options = EpisodeOptions {
            halt_on_collision: true,
            max_steps: None,
        };
        let s = run_episode(&mut world, &mut Blind, options, |_, _| {}).unwrap();
        if s.collided {
            assert!(s.halted_on_collision);
            let last = s
                .infractions
                .iter()
                .rev()
                .find(|i| i.other.is_some())
                .unwrap();
            assert!((last.t - s.sim_time_s).abs() < 1e-9);
            return;
        }
    }
    panic!("no seed produced a collision");
}

#[test]
fn spawn_off_road_is_a_clear_error() {
    let (_, planner) = town("Town01");
    let scenario = Scenario {
        route: RouteSpec::Waypoints {
            points: vec![vec![5000.0, 5000.0], vec![100.0, -2.0]],
        },
        ..Scenario::default()
    };
    let err = scenario.plan_route(&planner, 0).unwrap_err();
    assert!(matches!(err, ScenarioError::SpawnOffRoad { .. }), "{err}");
    assert!(err.to_string().contains("off-road"), "{err}");
}

#[test]
fn nan_controls_are_repaired_and_flagged() {
    let (roads, planner) = town("Town01");
    let scenario = Scenario {
        traffic: TrafficLevel::Empty,
        ..Scenario::default()
    };
    let route = scenario.plan_route(&planner, 3).unwrap();
    let mut world = World::new(roads, &scenario, 3, route).unwrap();
    let r = world.step(Control {
        throttle: f64::NAN,
        brake: -3.0,
        steer: f64::INFINITY,
        reverse: false,
    });
    assert!(r.warning.non_finite && r.warning.out_of_range);
    let e = r.ego.unwrap();
    assert!(e.x.is_finite() && e.y.is_finite() && e.yaw.is_finite() && e.v.is_finite());
}

/// Town07's stop signs: a blind driver runs some, the expert stops at every one.
#[test]
fn stop_signs_are_obeyed_by_the_expert_and_reported_for_others() {
    let (roads, planner) = town("Town07");
    assert!(!roads.stop_signs.is_empty());
    let scenario = Scenario {
        traffic: TrafficLevel::Empty,
        route: RouteSpec::Random {
            min_length_m: 500.0,
            max_length_m: 1500.0,
        },
        ..Scenario::default()
    };
    let mut blind_stops = 0;
    for seed in 0..6 {
        let route = scenario.plan_route(&planner, seed).unwrap();
        let mut world = World::new(Arc::clone(&roads), &scenario, seed, route.clone()).unwrap();
        let s = run_episode(&mut world, &mut Blind, EpisodeOptions::default(), |_, _| {}).unwrap();
        blind_stops += s
            .infractions
            .iter()
            .filter(|i| i.kind == InfractionKind::StopInfraction)
            .count();
        let mut world = World::new(Arc::clone(&roads), &scenario, seed, route).unwrap();
        let s = run_episode(
            &mut world,
            &mut Expert::new(),
            EpisodeOptions::default(),
            |_, _| {},
        )
        .unwrap();
        assert!(
            s.infractions
                .iter()
                .all(|i| i.kind != InfractionKind::StopInfraction
                    && i.kind != InfractionKind::RedLight),
            "seed {seed}: {:?}",
            s.infractions
        );
        assert_eq!(s.route_completion, 100.0, "seed {seed}: {s:?}");
    }
    assert!(blind_stops > 0, "six routes on Town07 pass some stop sign");
}

/// An agent that leaves the road: steering hard left at walking pace.
struct Leaver;

impl Agent for Leaver {
    fn name(&self) -> &str {
        "leaver"
    }
    fn act(&mut self, obs: &Observation<'_>) -> Control {
        Control {
            throttle: if obs.ego.v < 3.0 { 0.3 } else { 0.0 },
            brake: 0.0,
            steer: if obs.t > 3.0 { 1.0 } else { 0.0 },
            reverse: false,
        }
    }
}

#[test]
fn leaving_the_route_lanes_is_measured_and_ends_in_deviation_or_timeout() {
    let (roads, planner) = town("Town01");
    let scenario = Scenario {
        traffic: TrafficLevel::Empty,
        ..Scenario::default()
    };
    let route = scenario.plan_route(&planner, 5).unwrap();
    let mut world = World::new(roads, &scenario, 5, route).unwrap();
    let mut outside_steps = 0;
    let s = run_episode(
        &mut world,
        &mut Leaver,
        EpisodeOptions::default(),
        |_, r| {
            outside_steps += usize::from(r.outside_route_lanes);
        },
    )
    .unwrap();
    assert!(outside_steps > 0);
    let event = s
        .infractions
        .iter()
        .find(|i| i.kind == InfractionKind::OutsideRouteLanes)
        .expect("an outside-route-lanes summary");
    let pct = event.percentage.unwrap();
    assert!(pct > 0.0 && pct <= 100.0, "{pct}");
    assert!(
        (s.infraction_penalty - (1.0 - pct / 100.0)).abs() < 1e-9,
        "{s:?}"
    );
    assert!(s.route_completion < 100.0);
}

#[test]
fn radar_sees_the_vehicles_around_the_ego() {
    let (roads, planner) = town("Town03");
    let scenario = Scenario {
        traffic: TrafficLevel::Dense,
        ..Scenario::default()
    };
    let route = scenario.plan_route(&planner, 2).unwrap();
    let mut world = World::new(roads, &scenario, 2, route).unwrap();
    let mut expert = Expert::new();
    let mut hits = 0;
    for _ in 0..2000 {
        let obs = Observation::of(&world).unwrap();
        for &d in &obs.radar {
            assert!(d == 0.0 || (0.0..=10.0).contains(&d), "{d}");
            hits += usize::from(d > 0.0);
        }
        let c = expert.act(&obs);
        world.step(c);
    }
    assert!(hits > 0, "dense traffic passes within 10 m of some radar");
}

#[test]
fn pedestrians_never_walk_through_parked_cars() {
    // Town03 and Town05 have parking lanes between sidewalk and road; crowded, jaywalking
    // pedestrians cross past them for five simulated minutes without an ego.
    for name in ["Town03", "Town05"] {
        let (roads, _) = town(name);
        let scenario = Scenario {
            traffic: TrafficLevel::Dense,
            pedestrians: Some(150),
            jaywalk_probability: 0.8,
            ..Scenario::default()
        };
        let mut world = World::new(Arc::clone(&roads), &scenario, 7, None).unwrap();
        let parked: Vec<_> = world.static_obstacles().map(|v| v.obb).collect();
        assert!(parked.len() > 10, "{name}: {} parked cars", parked.len());
        let mut through = 0;
        let mut crossings = 0;
        for _ in 0..6000 {
            world.step(tarmac_sim::Control::default());
            through += world
                .pedestrians()
                .filter(|p| parked.iter().any(|car| car.overlaps_disc(&p.disc)))
                .count();
        }
        crossings += world.stats().crossings;
        assert!(crossings > 50, "{name}: {crossings} crossings");
        assert_eq!(through, 0, "{name}: pedestrian-steps inside a parked car");
    }
}
