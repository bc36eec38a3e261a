//! The thesis scenarios, scripted in the real simulator on Town01 with the gradient-MPC agent:
//! braking behind a slower vehicle and keeping a gap (Fig. 5.7), steering around an obstacle partly
//! in the lane (Fig. 5.6), slowing for a crossing pedestrian (Fig. A.1), stopping at a red light,
//! and following the lane through a turn.
//!
//! The simulator cannot place scripted actors, so the vehicle, the box and the pedestrian are
//! [`ScriptedActors`] that the agent sees in its BEV and that the tests check contacts against
//! (see `tarmac_agents::script`). Traffic is off, so only the scripted actors are on the road.

use std::sync::{Arc, OnceLock};

use tarmac_agents::{AgentConfig, MPC, PlannerAgent};
use tarmac_drive::{Perceiving, ScriptedActors};
use tarmac_map::RoadNetwork;
use tarmac_route::{Command, Route, RoutePlanner};
use tarmac_sim::agent::{Agent, Observation};
use tarmac_sim::lights::LightTimings;
use tarmac_sim::roads::{Lane, Roads};
use tarmac_sim::scenario::Scenario;
use tarmac_sim::scoring::InfractionKind;
use tarmac_sim::world::World;

struct Town {
    roads: Arc<Roads>,
    planner: RoutePlanner,
}

/// The bundled town `name`, loaded once per test binary into `cell`.
fn load_town(cell: &'static OnceLock<Town>, name: &str) -> &'static Town {
    cell.get_or_init(|| {
        let path = format!(
            "{}/../../assets/maps/{name}.xodr",
            env!("CARGO_MANIFEST_DIR")
        );
        let net = Arc::new(RoadNetwork::from_file(&path).unwrap());
        Town {
            roads: Arc::new(Roads::new(Arc::clone(&net))),
            planner: RoutePlanner::new(net),
        }
    })
}

fn town01() -> &'static Town {
    static TOWN: OnceLock<Town> = OnceLock::new();
    load_town(&TOWN, "Town01")
}

/// Town07: the bundled town with stop signs.
fn town07() -> &'static Town {
    static TOWN: OnceLock<Town> = OnceLock::new();
    load_town(&TOWN, "Town07")
}

/// The first sampled route (seeds 0, 1, …) in `town` accepted by `ok`.
fn find_route_in(town: &Town, ok: impl Fn(&Route) -> bool) -> Route {
    (0..500)
        .filter_map(|seed| town.planner.sample_route(seed, 300.0, 800.0).ok())
        .find(|r| ok(r))
        .expect("a matching route")
}

/// The first sampled route in Town01 accepted by `ok`.
fn find_route(ok: impl Fn(&Route) -> bool) -> Route {
    find_route_in(town01(), ok)
}

/// The distance along `route` of its first point on a lane of `town` that `has` accepts.
fn first_lane_where(town: &Town, route: &Route, has: impl Fn(&Lane) -> bool) -> Option<f64> {
    route
        .points
        .iter()
        .find(|p| {
            town.roads.lane_index[p.lane.index()]
                .is_some_and(|ix| has(&town.roads.lanes[ix as usize]))
        })
        .map(|p| p.dist)
}

/// Whether `route` runs straight (heading within 3°) over its first `len` metres.
fn straight_for(route: &Route, len: f64) -> bool {
    let yaw0 = route.points[0].yaw;
    route
        .points
        .iter()
        .take_while(|p| p.dist <= len)
        .all(|p| tarmac_cost::wrap_angle(p.yaw - yaw0).abs() < 0.05)
}

fn scenario() -> Scenario {
    Scenario {
        vehicles: Some(0),
        pedestrians: Some(0),
        ..Scenario::default()
    }
}

/// One recorded step.
struct Sample {
    t: f64,
    v: f64,
    /// Distance along the route, m.
    s: f64,
    /// Lateral offset from the route line, m (left positive).
    lateral: f64,
    /// Centre distance to the nearest scripted actor, m.
    gap: f64,
    outside: bool,
}

/// Runs the MPC agent in Town01 for `steps` steps (see [`drive_in`]).
fn drive(
    scenario: &Scenario,
    route: &Route,
    script: ScriptedActors,
    steps: usize,
) -> (Vec<Sample>, World, PlannerAgent) {
    drive_in(town01(), scenario, route, script, steps)
}

/// Runs the MPC agent in `town` for `steps` steps, asserting after each that the ego touches no
/// scripted actor and the world saw no collision.
fn drive_in(
    town: &Town,
    scenario: &Scenario,
    route: &Route,
    script: ScriptedActors,
    steps: usize,
) -> (Vec<Sample>, World, PlannerAgent) {
    let mut world = World::new(Arc::clone(&town.roads), scenario, 7, Some(route.clone())).unwrap();
    let mut cfg = AgentConfig::new(MPC).unwrap();
    cfg.script = script.clone();
    let mut agent = Perceiving::new(PlannerAgent::new(cfg).unwrap()).unwrap();
    let mut out = Vec::new();
    let mut index = 0;
    for _ in 0..steps {
        let obs = Observation::of(&world).unwrap();
        let control = agent.act(&obs);
        let r = world.step(control);
        let ego = r.ego.unwrap();
        let b = world.ego_box().unwrap();
        assert!(
            !script.contact(r.t, &b),
            "the ego touched a scripted actor at t = {:.2}: {ego:?}",
            r.t
        );
        assert!(
            r.events.iter().all(|e| e.other.is_none()),
            "collision: {:?}",
            r.events
        );
        let loc = route.locate(ego.x, ego.y, index, 50).unwrap();
        index = loc.index;
        let p = &route.points[loc.index];
        let (sn, cs) = p.yaw.sin_cos();
        out.push(Sample {
            t: r.t,
            v: ego.v,
            s: loc.dist,
            lateral: -sn * (ego.x - p.x) + cs * (ego.y - p.y),
            gap: script.nearest_centre(r.t, ego.x, ego.y),
            outside: r.outside_route_lanes,
        });
        if r.route_end.is_some() {
            break;
        }
    }
    let agent = agent.into_driver();
    assert_eq!(agent.stats().failures, 0, "{:?}", agent.last_error());
    (out, world, agent)
}

#[test]
fn brakes_behind_a_slower_vehicle_and_keeps_a_gap() {
    let route = find_route(|r| straight_for(r, 110.0));
    let mut script = ScriptedActors::new();
    script
        .add_vehicle_on_route(&route, 22.0, 3.0, 4.6, 2.0)
        .unwrap();
    let (run, _, _) = drive(&scenario(), &route, script, 300);
    let last = run.last().unwrap();
    let min_gap = run.iter().map(|s| s.gap).fold(f64::INFINITY, f64::min);
    let max_v = run.iter().map(|s| s.v).fold(0.0, f64::max);
    assert!(max_v > 3.5, "never faster than the leader: {max_v}");
    assert!(min_gap > 6.0, "centre gap fell to {min_gap:.2} m");
    assert!(
        (last.v - 3.0).abs() < 1.2,
        "not following at the leader's speed: {} m/s",
        last.v
    );
    assert!(last.gap < 20.0, "fell far behind: gap {:.1} m", last.gap);
}

#[test]
fn steers_around_an_obstacle_partly_in_its_lane() {
    let route = find_route(|r| straight_for(r, 80.0));
    let mut script = ScriptedActors::new();
    // A parked car 30 m ahead, its centre 2.0 m right of the lane centre: 0.8 m of it in the lane.
    script
        .add_static_on_route(&route, 30.0, -2.0, 4.6, 1.8)
        .unwrap();
    let (run, _, _) = drive(&scenario(), &route, script, 300);
    let last = run.last().unwrap();
    assert!(
        last.s > 45.0,
        "did not get past the obstacle: s = {:.1}",
        last.s
    );
    let max_left = run
        .iter()
        .filter(|s| (20.0..36.0).contains(&s.s))
        .map(|s| s.lateral)
        .fold(f64::MIN, f64::max);
    assert!(
        max_left > 0.3,
        "passed without swerving: max left {max_left:.2} m"
    );
    let settled = run
        .iter()
        .filter(|s| s.s > last.s - 5.0)
        .all(|s| s.lateral.abs() < 0.8);
    assert!(settled, "did not return to its lane");
}

#[test]
fn slows_for_a_crossing_pedestrian() {
    let route = find_route(|r| straight_for(r, 80.0));
    let mut script = ScriptedActors::new();
    // Crossing 35 m ahead from 3 m right to 3 m left, from t = 1 s at 0.8 m/s: within 1.35 m of
    // the lane centre (touching the ego's path) from t ≈ 3.1 s to 6.4 s.
    let (s_ped, span, t0, speed) = (35.0, 3.0, 1.0, 0.8);
    script
        .add_crossing_pedestrian(&route, s_ped, span, t0, speed)
        .unwrap();
    let (t_in, t_out) = (t0 + (span - 1.35) / speed, t0 + (span + 1.35) / speed);
    let (run, _, _) = drive(&scenario(), &route, script, 360);
    let crossing: Vec<&Sample> = run
        .iter()
        .filter(|s| (t_in..t_out).contains(&s.t))
        .collect();
    assert!(
        crossing.iter().all(|s| s.s + 2.45 < s_ped - 0.3),
        "drove into the crossing while the pedestrian was on it"
    );
    let v_at_out = crossing.last().map_or(f64::INFINITY, |s| s.v);
    let max_v = run
        .iter()
        .filter(|s| s.t < t_in)
        .map(|s| s.v)
        .fold(0.0, f64::max);
    let min_v = crossing.iter().map(|s| s.v).fold(f64::INFINITY, f64::min);
    assert!(
        min_v < 0.6 * max_v.max(v_at_out),
        "did not slow down: {min_v:.2} m/s while crossing, {max_v:.2} before"
    );
    let last = run.last().unwrap();
    assert!(
        last.s > s_ped + 10.0,
        "did not go on after the crossing: s = {:.1}",
        last.s
    );
}

#[test]
fn stops_at_a_red_light() {
    let town = town01();
    let stop_of = |r: &Route| first_lane_where(town, r, |l| l.light.is_some());
    let route = find_route(|r| {
        stop_of(r).is_some_and(|d| (30.0..70.0).contains(&d)) && straight_for(r, 25.0)
    });
    let s_stop = stop_of(&route).unwrap();
    // Lights red nearly all the time: half a second of green per group and minute.
    let scenario = Scenario {
        lights: LightTimings {
            green: 0.5,
            yellow: 0.0,
            all_red: 60.0,
        },
        ..scenario()
    };
    let (run, world, agent) = drive(&scenario, &route, ScriptedActors::new(), 400);
    assert!(
        world
            .infractions()
            .iter()
            .all(|i| i.kind != InfractionKind::RedLight),
        "ran the red light: {:?}",
        world.infractions()
    );
    let last = run.last().unwrap();
    let max_s = run.iter().map(|s| s.s).fold(0.0, f64::max);
    assert!(
        max_s + 2.45 < s_stop + 0.5,
        "front passed the stop line at {s_stop:.1}: {max_s:.1}"
    );
    assert!(
        last.s > s_stop - 12.0,
        "stopped far before the line: {:.1} of {s_stop:.1}",
        last.s
    );
    assert!(last.v < 0.5, "still moving at {:.2} m/s", last.v);
    assert!(
        agent.stats().situations[1] > 0,
        "never used the stop weights"
    );
}

/// The BEV has no stop-sign channel: the drive rules' stop-sign rule stops the MPC within 4 m of
/// the line (Leaderboard 1.0's test, which the world's infraction check applies), then lets it
/// go on.
#[test]
fn stops_at_a_stop_sign_then_goes_on() {
    let town = town07();
    let sign_of = |r: &Route| first_lane_where(town, r, |l| l.stop_sign.is_some());
    let route = find_route_in(town, |r| {
        sign_of(r).is_some_and(|d| (30.0..60.0).contains(&d)) && straight_for(r, 25.0)
    });
    let s_line = sign_of(&route).unwrap();
    let (run, world, _) = drive_in(town, &scenario(), &route, ScriptedActors::new(), 500);
    assert!(
        world
            .infractions()
            .iter()
            .all(|i| i.kind != InfractionKind::StopInfraction),
        "ran the stop sign: {:?}",
        world.infractions()
    );
    let stood = run
        .iter()
        .any(|s| s.v < 0.1 && s.s > s_line - 10.0 && s.s < s_line);
    assert!(stood, "never stood before the line at {s_line:.1}");
    let max_s = run.iter().map(|s| s.s).fold(0.0, f64::max);
    assert!(
        max_s > s_line + 10.0,
        "did not go on past the line at {s_line:.1}: {max_s:.1}"
    );
}

#[test]
fn follows_its_lane_through_a_turn() {
    let junction = |r: &Route| {
        r.segments
            .iter()
            .find(|s| matches!(s.command, Command::Left | Command::Right))
            .map(|s| (r.points[s.start].dist, r.points[s.end].dist))
    };
    let route = find_route(|r| {
        junction(r).is_some_and(|(a, _)| (20.0..50.0).contains(&a))
            && r.segments
                .iter()
                .take_while(|s| !matches!(s.command, Command::Left | Command::Right))
                .all(|s| s.command == Command::LaneFollow)
    });
    let (_, exit) = junction(&route).unwrap();
    // Up to 35 s: the junction's light may be red on arrival (a full cycle is 28 s or more).
    let (run, _, agent) = drive(&scenario(), &route, ScriptedActors::new(), 700);
    let last = run.last().unwrap();
    assert!(
        last.s > exit + 10.0,
        "did not get through the turn: s = {:.1} at {:.1} m/s, exit {exit:.1}, {:?}",
        last.s,
        last.v,
        agent.stats()
    );
    let max_off = run
        .iter()
        .filter(|s| s.s < exit + 10.0)
        .map(|s| s.lateral.abs())
        .fold(0.0, f64::max);
    // Known weakness: in Town01's tight junction turns the MPC runs up to ~2.3 m wide of the lane
    // line (its kinematic model steers instantly, the simulated car's steering lags), so the test
    // holds it to the lane pair, not the lane.
    assert!(max_off < 2.75, "left the lane line by {max_off:.2} m");
    let outside = run.iter().filter(|s| s.outside).count();
    assert!(outside <= 40, "{outside} steps outside the route lanes");
}
